# A fleet problem for `microdubins fleet` (format: `microdubins fleet --help`, docs/planners.md).
# Every robot has its own radius [m] and q/m [C/kg]; heading as alpha (the paper's angle) or
# yaw (REP 103); a robot without `target` is free. Limits are optional.
field_magnitude: 1.0                 # |B| [T]
robots:
  - {name: r1, x: 0.0, y: 0.0, alpha: 0.0, radius: 1.0, charge_to_mass: 1.0, target: [2.0, 1.0]}
  - {name: r2, x: 3.0, y: 1.0, yaw: 0.5, radius: 0.5, charge_to_mass: 1.3, target: [4.0, 0.0]}
  - {name: r3, x: 6.0, y: 0.0, alpha: 1.0, radius: 1.0, charge_to_mass: 0.7, target: [8.0, 2.0]}
limits: {min_dwell: 0.05, max_segments: 200, workspace: [-10, -10, 10, 10], min_distance: 0.1}

# microdubins launch configuration (format: docs/ros-interface.md, "Launch configuration").
#
# An arena: a wall across the workspace with one passage (config/passage_arena.yaml), three
# robots below it (R = 1 m, q/m 0.7, 1.0, 1.4 C/kg, bodies of 0.1 m), their targets above it.
# The simulator stops a robot's disc at the wall, the planner plans every robot around it (the
# arena planner) and publishes it on /map, the visualizer draws it.  `microdubins demo --config
# config/arena_passage.yaml` sends the fleet goal and prints every robot's final error.
launch:
  stop_timeout: 5.0
  respawn_delay: 0.5
  nodes:
    simulator:
      module: microdubins_ros.nodes.simulator
      enabled: true
      respawn: false
    planner:
      module: microdubins_ros.nodes.planner
      enabled: true
      respawn: true
    visualizer:
      module: microdubins_ros.nodes.visualizer
      enabled: true
      respawn: true
  demo:
    fleet: [[-3.0, 4.0], [0.0, 4.0], [3.0, 4.0]]   # m, map frame: robot1, robot2, robot3
    timeout: 180.0           # wall seconds (the arena planner's search takes up to fleet_time_limit)

/**:
  ros__parameters:
    robot_names: [robot1, robot2, robot3]
    robot_x: [-3.0, 0.0, 3.0]
    robot_y: [-4.0, -4.0, -4.0]
    robot_yaw: [-1.5707963267948966, -1.5707963267948966, -1.5707963267948966]   # alpha = 0
    robot_radius: [1.0, 1.0, 1.0]
    robot_charge_to_mass: [0.7, 1.0, 1.4]
    robot_body_radius: [0.1]       # m: each robot's disc, kept clear of the walls
    field_magnitude: 1.0
    arena_file: passage_arena.yaml # relative to this file

simulator:
  ros__parameters:
    publish_rate: 50.0
    real_time_factor: 10.0

planner:
  ros__parameters:
    use_sim_time: true
    goal_tolerance: 0.001
    command_lead_time: 0.5
    active_robot: robot1
    fleet_robots: [robot1, robot2, robot3]
    fleet_time_limit: 60.0         # s (wall): the search around the wall (about 21 s idle here; a loaded machine needs more)
    workspace: [-8.0, -8.0, 8.0, 8.0]
    closed_loop: true
    replan_threshold: 0.02

visualizer:
  ros__parameters:
    use_sim_time: true

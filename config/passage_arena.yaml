# An arena (format: docs/planners.md, "Arenas"): a wall along y = 0 with one passage, 4 m wide,
# between x = -2 and x = 2.  Read by config/arena_passage.yaml (arena_file).
obstacles:
  - {polygon: [[-8.0, -0.25], [-2.0, -0.25], [-2.0, 0.25], [-8.0, 0.25]], name: wall west}
  - {polygon: [[2.0, -0.25], [8.0, -0.25], [8.0, 0.25], [2.0, 0.25]], name: wall east}

# microdubins launch configuration (format: docs/ros-interface.md, "Launch configuration").
#
# A fleet: three robots with R = 1 m and distinct q/m (0.7, 1.0, 1.4 C/kg, so they turn at
# distinct rates under the one field, |B| = 1 T), all starting with alpha = 0 (yaw = -pi/2),
# 3 m apart.  `microdubins demo --config config/fleet3.yaml` sends each robot to its own
# target (launch.demo.fleet, one [x, y] per robot of the planner's fleet_robots) as one fleet
# goal on /robots/goals and prints every robot's final error.  Sim time runs 10x wall time.
launch:
  stop_timeout: 5.0          # s: SIGINT, then SIGKILL, for every child
  respawn_delay: 0.5         # s before a respawned node is started again
  nodes:
    simulator:
      module: microdubins_ros.nodes.simulator
      enabled: true
      respawn: false
    planner:
      module: microdubins_ros.nodes.planner
      enabled: true
      respawn: true
    recorder:
      module: microdubins_ros.nodes.recorder
      enabled: false
      respawn: false
      args: []               # extra command-line arguments before --ros-args
  demo:
    fleet: [[2.0, 2.0], [4.0, -2.0], [7.0, 2.5]]   # m, map frame: robot1, robot2, robot3
    timeout: 60.0            # wall seconds

/**:
  ros__parameters:
    robot_names: [robot1, robot2, robot3]
    robot_x: [0.0, 3.0, 6.0]
    robot_y: [0.0, 0.0, 0.0]
    robot_yaw: [-1.5707963267948966, -1.5707963267948966, -1.5707963267948966]   # alpha = 0
    robot_radius: [1.0, 1.0, 1.0]
    robot_charge_to_mass: [0.7, 1.0, 1.4]
    field_magnitude: 1.0

simulator:
  ros__parameters:
    publish_rate: 50.0
    real_time_factor: 10.0
    per_robot_pose_max: 100
    disturbance_turn_rate_std: 0.0
    disturbance_position_std: 0.0
    disturbance_seed: 0

planner:
  ros__parameters:
    use_sim_time: true
    goal_tolerance: 0.001
    command_lead_time: 0.5
    active_robot: robot1
    fleet_robots: [robot1, robot2, robot3]   # the order of a fleet goal's poses
    fleet_time_limit: 2.0                    # s (wall) for the schedule and its certified bound
    closed_loop: true
    replan_threshold: 0.02

# microdubins launch configuration (format: docs/ros-interface.md, "Launch configuration").
#
# The `launch:` block is read by `microdubins launch`; every other top-level key is an ordinary
# ROS 2 params-file block (`/**` for all nodes, or a node name) and is written, unchanged, to a
# temporary params file passed to each node as `--ros-args --params-file`.
#
# Default: the paper's example robot (Section IV-A): start (0, 0), alpha = 0 (yaw = -pi/2),
# R = 1 m, q/m = 1 C/kg, |B| = 1 T, p = 3.  Sim time runs 10x faster than wall time.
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
    visualizer:              # RViz markers on /robots/markers (config/microdubins.rviz)
      module: microdubins_ros.nodes.visualizer
      enabled: true          # ~3 % of a core with one robot (docs/benchmarks.md); false: no markers
      respawn: true          # a viewer that died is restarted, not a reason to stop the stack
    tracker_bridge:          # camera detections + /field/applied -> /robots/poses (docs/ros-interface.md)
      module: microdubins_ros.nodes.tracker_bridge
      enabled: false         # true with the simulator's camera_rate > 0, and a tracker_bridge block
      respawn: false         #   {ros__parameters: {use_sim_time: true, coil_time_constant: ...}}
    camera_detector:         # camera images -> /camera/detections for the tracker bridge (docs/ros-interface.md)
      module: microdubins_ros.nodes.camera_detector
      enabled: false         # true with a camera on /camera/image_raw (camera_* parameters or calibration_file)
      respawn: true
    camera_detector:         # camera images -> /camera/detections for the tracker bridge (docs/ros-interface.md)
      module: microdubins_ros.nodes.camera_detector
      enabled: false         # true with a camera on /camera/image_raw (camera_* parameters or calibration_file)
      respawn: true
  demo:
    goal: [4.0, 4.0]         # m, map frame
    robot: robot1
    timeout: 60.0            # wall seconds

/**:
  ros__parameters:
    robot_names: [robot1]
    robot_x: [0.0]
    robot_y: [0.0]
    robot_yaw: [-1.5707963267948966]   # alpha = 0
    robot_radius: [1.0]
    robot_charge_to_mass: [1.0]
    field_magnitude: 1.0

simulator:
  ros__parameters:
    publish_rate: 50.0
    real_time_factor: 10.0
    per_robot_pose_max: 100
    disturbance_turn_rate_std: 0.0
    disturbance_position_std: 0.0
    disturbance_seed: 0
    # realism (docs/ros-interface.md): coil_time_constant, charge_to_mass_error, camera_rate, ...
    # are all off; set them here or in /** (a key in this block wins over the same key in /**)

planner:
  ros__parameters:
    use_sim_time: true
    p: 3
    goal_tolerance: 0.001
    command_lead_time: 0.5
    active_robot: robot1
    closed_loop: true
    replan_threshold: 0.02

# microdubins launch configuration for a real coil rig (format: docs/ros-interface.md,
# "Launch configuration").  The starting point for your own rig: copy it, then change what the
# comments point at.  `microdubins launch config/rig.yaml` starts
#
#   planner         goals -> stamped /field commands (lag-compensated, min_dwell respected)
#   camera_detector /camera/image_raw (your camera driver) -> /camera/detections (robot positions)
#   camera_detector /camera/image_raw (your camera driver) -> /camera/detections (robot positions)
#   tracker_bridge  /camera/detections (positions only) + /field/applied -> /robots/poses
#   field_driver    /field -> text lines on the amplifier's serial port, field 0 on every stop
#
# and no simulator: nothing publishes /clock, so every node runs on system time
# (use_sim_time: false).  Your camera driver publishes sensor_msgs/Image on /camera/image_raw
# (header.stamp = exposure time); the camera detector turns them into geometry_msgs/PoseArray
# detections (positions in metres in the map frame) through your calibration file
# (`microdubins calibrate`).  A pipeline of your own that publishes such detections replaces it
# (camera_detector: enabled: false).  On two
# machines (camera/driver PC and planning PC) see README "A real rig: layout" for the DDS
# settings; the nodes can also be split across two copies of this file (enabled: false).
#
# The example robot: R = 2 mm, q/m = 100 C/kg, |B| = 10 mT (turns at 1 rad/s, 2 mm/s).
launch:
  stop_timeout: 5.0          # s: SIGINT, then SIGKILL, for every child
  respawn_delay: 0.5         # s before a respawned node is started again
  nodes:
    planner:
      module: microdubins_ros.nodes.planner
      enabled: true
      respawn: true          # a respawned planner reports the goal it died on as aborted
    camera_detector:         # your camera's images -> /camera/detections (the tracker bridge's input)
      module: microdubins_ros.nodes.camera_detector
      enabled: true          # false if your camera pipeline publishes PoseArray detections itself
      respawn: true
    camera_detector:         # your camera's images -> /camera/detections (the tracker bridge's input)
      module: microdubins_ros.nodes.camera_detector
      enabled: true          # false if your camera pipeline publishes PoseArray detections itself
      respawn: true
    tracker_bridge:
      module: microdubins_ros.nodes.tracker_bridge
      enabled: true
      respawn: true
    field_driver:
      module: microdubins_ros.nodes.field_driver
      enabled: true
      respawn: false         # a dead driver: the launcher writes field 0 to its port, then stops the stack
    recorder:
      module: microdubins_ros.nodes.recorder
      enabled: false         # true: record every topic of the run (docs/recording.md)
      respawn: false
      args: []
  demo:
    goal: [0.008, 0.008]     # m, map frame (4 R, 4 R)
    robot: robot1
    timeout: 60.0            # wall seconds

/**:
  ros__parameters:
    use_sim_time: false      # no simulator: system time (the driver writes each line at its stamp)
    robot_names: [robot1]
    robot_x: [0.0]           # where the robot starts [m]; the tracker's prior
    robot_y: [0.0]
    robot_yaw: [-1.5707963267948966]   # alpha = 0; the tracker fits the heading once it moves
    robot_radius: [0.002]    # m: measure it (one circle with the field on)
    robot_charge_to_mass: [100.0]      # C/kg: turn rate / |B|; the tracker estimates the ratio
    field_magnitude: 0.01    # T: |B| the planner commands (below the driver's max_field)

planner:
  ros__parameters:
    p: 3
    goal_tolerance: 0.0001   # m (0.05 R)
    replan_threshold: 0.0002 # m: deviation from the prediction that triggers a replan
    command_lead_time: 0.3   # s: planning + delivery to the driver must fit in it
    min_dwell: 0.1           # s: the shortest field-on segment your amplifier can switch
    coil_time_constant: 0.02 # s: the coil's L/R lag (step response to 63 %); 0 = no compensation
    use_charge_to_mass_estimate: true      # plan with the tracker bridge's q/m estimate once it has one
    max_replans: 10
    active_robot: robot1

tracker_bridge:
  ros__parameters:
    detections_topic: /camera/detections   # your camera pipeline's PoseArray topic (instead of a remap)
    field_topic: /field/applied            # the driver's record of each line written
    coil_time_constant: 0.02 # s: the same lag as the planner's
    detection_std: 0.00002   # m: your camera's position noise per axis (0.01 R)
    initial_position_std: 0.001            # m: how well robot_x/robot_y are known
    position_process_std: 0.00002          # m per sqrt(rad) turned
    frame_id: map

camera_detector:
  ros__parameters:
    image_topic: /camera/image_raw         # your camera driver's sensor_msgs/Image topic
    detections_topic: /camera/detections   # what the tracker bridge reads (its detections_topic)
    compressed: false        # true: <image_topic>/compressed (jpeg/png)
    calibration_file: ""     # your calibration.yaml from `microdubins calibrate` (pixel -> map; a missing or
                             # singular file: exit 2); "" = the camera model of the camera_* parameters:
    camera_image_width: 640  # px
    camera_image_height: 480
    camera_pixels_per_metre: 20000.0       # px/m of a camera looking straight down: 32 mm x 24 mm in view
    camera_view_center: [0.0, 0.0]         # m: the map point at the image centre
    polarity: dark           # dark robots on a light floor; light: the other way round
    # robot_body_radius: [0.0002]          # m: the body as the camera sees it (unset: 0.1 R)
    frame_id: map

camera_detector:
  ros__parameters:
    image_topic: /camera/image_raw         # your camera driver's sensor_msgs/Image topic
    detections_topic: /camera/detections   # what the tracker bridge reads (its detections_topic)
    compressed: false        # true: <image_topic>/compressed (jpeg/png)
    calibration_file: ""     # your calibration.yaml from `microdubins calibrate` (pixel -> map; a missing or
                             # singular file: exit 2); "" = the camera model of the camera_* parameters:
    camera_image_width: 640  # px
    camera_image_height: 480
    camera_pixels_per_metre: 20000.0       # px/m of a camera looking straight down: 32 mm x 24 mm in view
    camera_view_center: [0.0, 0.0]         # m: the map point at the image centre
    polarity: dark           # dark robots on a light floor; light: the other way round
    # robot_body_radius: [0.0002]          # m: the body as the camera sees it (unset: 0.1 R)
    frame_id: map

field_driver:
  ros__parameters:
    port: /dev/ttyACM0       # the amplifier's serial device (USB-serial Arduino, power supply, ...)
    baud: 115200
    line_format: "BZ {bz:.6e}\n"           # one line per command; {current} = bz x amps_per_tesla [A]
    amps_per_tesla: 100.0    # A/T: your coil constant (used by {current})
    max_field: 0.02          # T: commands above it are refused and reported (the coil's limit)
    ack_pattern: ""          # e.g. "OK": a reply the device sends per line; "" = none expected
    ack_timeout: 0.1         # s
    realtime_priority: 50    # SCHED_FIFO writer thread: p99 0.3 ms from the stamp, vs 0.9-3.5 ms on a busy
                             # normal scheduler (docs/benchmarks.md); needs root or CAP_SYS_NICE, else one
                             # warning and the normal scheduler; 0 = off

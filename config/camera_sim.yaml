# microdubins launch configuration: a simulated rig seen from pixels (issue 18).
#
#   simulator        the robots, a coil lag, 10 % q/m error, and a camera that renders mono8
#                    frames on /camera/image_raw (30 Hz, 640x480, 66 ms latency, exposure smear,
#                    grey-level noise, dust specks); no /robots/poses (ground truth apart)
#   camera_detector  /camera/image_raw -> /camera/detections (blobs, pixel -> map homography
#                    from the shared camera model below)
#   tracker_bridge   /camera/detections + /field/applied -> /robots/poses (and q/m estimates)
#   planner          goals -> lag-compensated /field commands, min_dwell 0.1 s, and the camera's
#                    view as its workspace: a robot is never steered out of sight
#   visualizer       RViz markers
#
# `microdubins demo --config config/camera_sim.yaml` runs its goal from pixels.  The camera
# model is shared under /** so that the simulator and the detector agree; a real rig replaces it
# by a calibration_file (`microdubins calibrate`).
launch:
  stop_timeout: 5.0
  respawn_delay: 0.5
  nodes:
    simulator:
      module: microdubins_ros.nodes.simulator
      enabled: true
      respawn: false
    camera_detector:
      module: microdubins_ros.nodes.camera_detector
      enabled: true
      respawn: true
    tracker_bridge:
      module: microdubins_ros.nodes.tracker_bridge
      enabled: true
      respawn: true
    planner:
      module: microdubins_ros.nodes.planner
      enabled: true
      respawn: true
    visualizer:
      module: microdubins_ros.nodes.visualizer
      enabled: true
      respawn: true
  demo:
    goal: [3.0, 3.0]         # m, map frame
    robot: robot1
    timeout: 120.0           # wall seconds

/**:
  ros__parameters:
    use_sim_time: true
    robot_names: [robot1]
    robot_x: [0.0]
    robot_y: [0.0]
    robot_yaw: [-1.5707963267948966]   # alpha = 0
    robot_radius: [1.0]
    robot_charge_to_mass: [1.0]
    field_magnitude: 1.0
    coil_time_constant: 0.02           # s: the simulated coil's lag, compensated by planner and bridge
    # the camera, seen by the simulator (rendering) and the detector (pixel -> map): 640 x 480 px
    # at 35 px/m looking straight down at the origin, a view of 18.3 x 13.7 m
    camera_image_width: 640
    camera_image_height: 480
    camera_pixels_per_metre: 35.0
    camera_view_center: [0.0, 0.0]
    camera_rotation: 0.0

simulator:
  ros__parameters:
    publish_rate: 100.0
    real_time_factor: 1.0              # rendering 30 frames per sim second costs ~8 ms each
    charge_to_mass_error: 0.1
    charge_to_mass_seed: 1
    camera_image_rate: 30.0
    camera_latency: 0.066
    camera_exposure: 0.005
    camera_pixel_noise: 5.0
    camera_specks: 5
    camera_seed: 1

tracker_bridge:
  ros__parameters:
    detection_std: 0.005               # m: the detector's error (~0.1 px at 35 px/m) with margin

planner:
  ros__parameters:
    p: 0
    goal_tolerance: 0.05               # m (0.05 R)
    replan_threshold: 0.1
    max_replans: 40
    command_lead_time: 1.0
    min_dwell: 0.1
    fleet_time_limit: 5.0              # s (wall): a fleet plan inside the view needs its walks mended
    workspace: [-6.0, -6.0, 6.0, 6.0]  # m: inside the camera's view
    active_robot: robot1

# A campaign (docs/campaigns.md): issue 11's single-robot rig trials (docs/benchmarks.md, "Goal
# trials on a simulated rig") on the ROS-free closed-loop runner:  microdubins trials config/campaign_rig.yaml
# The bundled default stack with the rig's realism set below: coil lag 20 ms, 10 % q/m error, a
# camera (30 Hz, 66 ms latency, sigma 0.01 R, 5 % dropout: positions only), the tracker bridge on
# its detections, the planner with min_dwell 0.1 s, lag compensation, tolerance 0.05 R.
name: campaign_rig
base: default
set:
  /**: {coil_time_constant: 0.02}
  simulator:
    real_time_factor: 10.0
    publish_rate: 100.0
    coil_time_constant: 0.02
    charge_to_mass_error: 0.1
    camera_rate: 30.0
    camera_latency: 0.066
    camera_position_std: 0.01
    camera_dropout: 0.05
  planner: {goal_tolerance: 0.05, min_dwell: 0.1, replan_threshold: 0.1, max_replans: 40, p: 0,
            command_lead_time: 1.0}
  tracker_bridge: {detection_std: 0.01, coil_time_constant: 0.02}
trials: 100          # per seed and sweep point
seeds: [1]
warmup_goals: 1      # one goal first: the tracker has the heading and q/m, as after the bench's previous goal
goals:
  random: {min: 2.0, max: 6.0, unit: R}   # 2-6 R from where the robot is, in a random direction
timeout: 300.0       # s of sim time per goal

# The trial of issue 21's targets (bench/bench_campaign.py): one robot, a 2-6 R goal, coil lag 20 ms,
# a 10 % q/m error, the detections camera (30 Hz, 66 ms latency, sigma 0.01 R, 5 % dropout) and the
# tracker bridge; config/campaign_rig.yaml's settings without the planner's min_dwell (the issue
# names lag, camera and q/m error; with min_dwell 0.1 s see campaign_rig).
name: campaign_target
base: default
set:
  /**: {coil_time_constant: 0.02}
  simulator:
    coil_time_constant: 0.02
    charge_to_mass_error: 0.1
    camera_rate: 30.0
    camera_latency: 0.066
    camera_position_std: 0.01
    camera_dropout: 0.05
  planner: {goal_tolerance: 0.05, replan_threshold: 0.1, max_replans: 40, p: 0, command_lead_time: 1.0}
  tracker_bridge: {detection_std: 0.01, coil_time_constant: 0.02}
trials: 1000
seeds: [1]
warmup_goals: 1
goals:
  random: {min: 2.0, max: 6.0, unit: R}
timeout: 300.0

# A swept campaign (docs/campaigns.md; the README's plot): how the camera's latency and a coil lag
# the stack does not know about hurt issue 11's simulated rig (config/campaign_rig.yaml's settings).
#   microdubins trials config/campaign_sweep.yaml --plot
# The planner and the tracker bridge compensate a 20 ms coil lag (coil_time_constant 0.02 in their
# blocks); the sweep sets the simulator's own (simulator.coil_time_constant: the coil as it is),
# and the camera's latency (camera_latency: the simulator's, the frames carry their exposure stamp).
name: campaign_sweep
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
  planner: {goal_tolerance: 0.05, min_dwell: 0.1, replan_threshold: 0.1, max_replans: 40, p: 0,
            command_lead_time: 1.0}
  tracker_bridge: {detection_std: 0.01, coil_time_constant: 0.02}
trials: 25           # per sweep point: 12 points, 300 trials
seeds: [1]
warmup_goals: 1
goals:
  random: {min: 2.0, max: 6.0, unit: R}
timeout: 300.0
sweep:
  camera_latency: [0.0, 0.066, 0.15, 0.3]
  simulator.coil_time_constant: [0.0, 0.02, 0.1]

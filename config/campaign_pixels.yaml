# A campaign (docs/campaigns.md): goal trials from pixels, issue 18's rendered rig
# (bench/bench_rig_trials.py --pixels) on the ROS-free closed-loop runner:
#   microdubins trials config/campaign_pixels.yaml
# config/camera_sim.yaml as shipped: the simulator renders mono8 frames (30 Hz, 640x480 at 35 px/m,
# 66 ms latency, 5 ms exposure smear, grey-level noise 5, dust specks), the camera detector finds the
# robot in each and maps it to the map, the tracker bridge and the planner (min_dwell 0.1 s, lag
# compensation, tolerance 0.05 R, the camera's view as its workspace) run on its detections; coil lag
# 20 ms, 10 % q/m error.  Each frame is rendered and detected on the virtual clock: a trial costs
# ~5 ms of CPU per frame (docs/campaigns.md, "Campaigns from pixels").
name: campaign_pixels
base: camera_sim
trials: 100          # per seed and sweep point
seeds: [1]
warmup_goals: 1      # one goal first: the tracker has the heading and q/m, as after the bench's previous goal
goals:
  random: {min: 2.0, max: 6.0, unit: R, box: 5.5}   # 2-6 R away, inside [-5.5, 5.5]^2 (the view is [-6, 6]^2)
timeout: 300.0       # s of sim time per goal

# A campaign (docs/campaigns.md): fleet goals from pixels, issue 18's three-robot target
# (bench/bench_rig_trials.py --pixels --fleet --box 4 --seed 2) on the ROS-free closed-loop runner:
#   microdubins trials config/campaign_fleet_pixels.yaml
# config/camera_sim.yaml as shipped (rendered mono8 frames, the camera detector, the tracker bridge,
# the planner with min_dwell 0.1 s, lag compensation, tolerance 0.05 R and the camera's view as its
# workspace), three robots with q/m 0.7, 1.0, 1.4 C/kg starting at x = -3, 0, 3 m.  Each fleet goal
# sends every robot 2-6 R from where it is, inside [-4, 4]^2 and 1 R from the others.  Fleet plans are
# searched for fleet_time_limit (5 s) of wall time: a row depends on the machine's speed and load.
name: campaign_fleet_pixels
base: camera_sim
trials: 30           # per seed
seeds: [2]
warmup_goals: 1      # one fleet goal first: the tracker has the headings and q/m, as after the bench's previous goal
set:
  /**:
    robot_names: [robot1, robot2, robot3]
    robot_x: [-3.0, 0.0, 3.0]
    robot_y: [0.0, 0.0, 0.0]
    robot_yaw: [-1.5707963267948966, -1.5707963267948966, -1.5707963267948966]
    robot_radius: [1.0, 1.0, 1.0]
    robot_charge_to_mass: [0.7, 1.0, 1.4]
goals:
  random: {min: 2.0, max: 6.0, unit: R, box: 4.0, fleet: true, separation: 1.0}
timeout: 300.0       # s of sim time per goal

"""The tracker: the arc Jacobian, association under dropouts, swaps and clutter, heading
acquisition from positions only, latency compensation; and the tracker bridge in a running stack
(simulator with coil lag, q/m errors and a camera; bridge; planner): its estimate against
/robots/ground_truth, and a goal reached through the closed loop on the estimate alone."""
from __future__ import annotations

import math
import subprocess
import sys
import threading

import numpy as np
import pytest

from helpers import PrivateNode, ready_stack, stack_config, wait_until
from microdubins_ros.core.camera import Camera, CameraModel
from microdubins_ros.core.coil import LaggedField
from microdubins_ros.core.model import wrap_angle
from microdubins_ros.core.sim_core import SimCore
from microdubins_ros.core.tracking import Tracker, TrackerSettings, arc_jacobian, associate, fit_heading
from microdubins_ros.core.units import NS_PER_S

S = NS_PER_S


# -- ROS-free ----------------------------------------------------------------------------------
def test_arc_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    state = np.column_stack([rng.normal(size=5), rng.normal(size=5), rng.uniform(-3, 3, 5), rng.uniform(0.8, 1.2, 5)])
    radius, nominal = rng.uniform(0.5, 2, 5), np.array([0.3, -0.7, 1e-3, -2.5, 4.0])
    _, jac = arc_jacobian(state, radius, nominal)
    for j in range(4):
        h = np.zeros(4)
        h[j] = 1e-6
        plus, _ = arc_jacobian(state + h, radius, nominal)
        minus, _ = arc_jacobian(state - h, radius, nominal)
        assert np.abs((plus - minus) / 2e-6 - jac[:, :, j]).max() < 1e-6, j


def test_association_with_dropouts_swaps_and_clutter():
    predicted = np.array([[0.0, 0.0], [0.3, 0.0], [3.0, 0.0], [3.0, 0.25]])
    cov = np.broadcast_to(0.05 ** 2 * np.eye(2), (4, 2, 2))
    truth = predicted + np.array([[0.02, 0.0], [-0.03, 0.01], [0.0, 0.04], [0.01, -0.02]])
    # robot 1 missing, the rest shuffled, plus a detection far from every robot
    dets = np.array([truth[3], [10.0, 10.0], truth[0], truth[2]])
    assert associate(predicted, cov, dets, gate=5.0).tolist() == [2, -1, 3, 0]
    # two robots crossing: each close detection goes to the nearest prediction, not in list order
    dets = np.array([truth[1], truth[0]])
    assert associate(predicted[:2], cov[:2], dets, gate=5.0).tolist() == [1, 0]
    # everything beyond the gate: nothing assigned
    assert associate(predicted, cov, predicted + 1.0, gate=5.0).tolist() == [-1] * 4
    assert associate(predicted, cov, np.zeros((0, 2)), gate=5.0).tolist() == [-1] * 4


def simulate(prior_error, commands, t_end, *, qm_true_factor=(1.0, 1.08, 0.93), tau=0.02, dropout=0.05,
             std=0.01, latency=0.066, seed=1, probe=None):
    """Three robots, a camera and a tracker fed as a bridge would be; ``probe(t, core, tracker)``
    is called after every released frame."""
    init = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0], [6.0, 0.0, 2.0]])
    qm = np.array([0.7, 1.0, 1.4])
    core = SimCore(init, 1.0, qm * np.asarray(qm_true_factor), t_ns=S, coil_time_constant=tau)
    cam = Camera(CameraModel(30.0, latency, std, dropout, seed), core.t_ns)
    field = LaggedField(tau)
    prior = init.copy()
    prior[:, 2] += prior_error
    tracker = Tracker(prior, 1.0, qm, field, core.t_ns, TrackerSettings(position_std=max(std, 1e-3)))
    for ts, bz in commands:
        core.command(int(ts * S), bz)
        field.applied(int(ts * S), bz)
    t = core.t_ns
    while t < int(t_end * S):
        t += 5_000_000
        for exposure in cam.exposures_until(t):
            core.advance(exposure)
            cam.expose(exposure, core.state)
        core.advance(t)
        for frame in cam.release(t):
            assert tracker.update(frame.stamp_ns, frame.positions) is not None
            if probe is not None:
                probe(t, core, tracker)
    return core, tracker


def test_heading_is_acquired_from_positions_after_the_robot_moves():
    prior_error = np.array([1.0, -0.8, 0.0])   # the configured headings of two robots are wrong
    before = {}

    def probe(t, core, tracker):
        if t < 1.4 * S:  # the field is off: nothing to see the heading by
            x, P = tracker.predicted(t)
            before["alpha"], before["var"] = x[:, 2].copy(), P[:, 2, 2].copy()
            before["pos"] = np.hypot(*(x[:, :2] - core.state[:, :2]).T)
    core, tracker = simulate(prior_error, [(1.5, 1.0), (4.0, -1.0), (6.0, 0.0)], 8.0, probe=probe)
    # before any motion: the configured heading, with the prior variance (unknown), never "measured"
    assert np.allclose(before["alpha"], np.array([0.0, 1.0, 2.0]) + prior_error)
    assert np.all(before["var"] >= math.pi ** 2) and not tracker.frames == 0
    assert before["pos"].max() < 0.02
    # after it: every heading within 0.02 rad and q/m within 2 %, field off since t = 6 s
    assert tracker.acquired.all()
    x, P = tracker.predicted(core.t_ns)
    heading = np.abs(wrap_angle(x[:, 2] - core.state[:, 2]))
    assert heading.max() < 0.02, heading
    assert np.abs(x[:, 3] - np.array([1.0, 1.08, 0.93])).max() < 0.02, x[:, 3]
    assert np.hypot(*(x[:, :2] - core.state[:, :2]).T).max() < 0.01
    assert np.all(np.sqrt(P[:, 2, 2]) < 0.05)  # and it says so: the heading variance collapsed


def test_heading_is_kept_while_the_robots_rest_and_motion_resumes_on_it():
    errors = []

    def probe(t, core, tracker):
        if tracker.acquired.all():
            x, _ = tracker.predicted(t)
            errors.append((t, np.abs(wrap_angle(x[:, 2] - core.state[:, 2])).max()))
    simulate(np.zeros(3), [(1.2, 1.0), (3.5, 0.0), (8.0, -1.0), (9.5, 0.0)], 11.0, probe=probe)
    rest = [e for t, e in errors if 4.0 * S < t < 8.0 * S]
    after = [e for t, e in errors if t > 9.0 * S]
    assert rest and max(rest) < 0.03 and after and max(after) < 0.03


def test_latency_is_compensated_by_prediction_to_now():
    gaps = []

    def probe(t, core, tracker):
        if tracker.acquired.all() and 3.0 * S < t < 6.0 * S:
            x, _ = tracker.predicted(t)
            stale = tracker.x[:, :2]                           # at the exposure, 66+ ms ago
            gaps.append((np.hypot(*(x[:, :2] - core.state[:, :2]).T).max(),
                         np.hypot(*(stale - core.state[:, :2]).T).max()))
    simulate(np.zeros(3), [(1.2, 1.0), (7.0, 0.0)], 7.0, probe=probe)
    now_err, stale_err = np.array(gaps).T
    assert np.median(now_err) < 0.01 and np.median(stale_err) > 0.05, (np.median(now_err), np.median(stale_err))


def test_twelve_robots_one_radius_apart_stay_assigned_through_dropouts():
    """12 robots 1 m (= R) apart, random headings with wrong priors (std 0.5 rad), distinct q/m,
    20 % dropout, shuffled frames: their paths overlap, and every track ends on its own robot."""
    rng = np.random.default_rng(2)
    n = 12
    init = np.column_stack([np.arange(n) % 4 * 1.0, np.arange(n) // 4 * 1.0, rng.uniform(-np.pi, np.pi, n)])
    qm = rng.uniform(0.7, 1.4, n)
    core = SimCore(init, 1.0, qm, t_ns=S, coil_time_constant=0.02)
    cam = Camera(CameraModel(30.0, 0.066, 0.01, 0.2, 4), core.t_ns)
    field = LaggedField(0.02)
    prior = init.copy()
    prior[:, 2] += rng.normal(0.0, 0.5, n)
    tracker = Tracker(prior, 1.0, qm, field, core.t_ns)
    for ts, bz in [(1.2, 1.0), (3.0, -1.0), (5.5, 1.0), (7.0, 0.0)]:
        core.command(int(ts * S), bz)
        field.applied(int(ts * S), bz)
    t, closest = core.t_ns, np.inf
    while t < 8 * S:
        t += 5_000_000
        for exposure in cam.exposures_until(t):
            core.advance(exposure)
            cam.expose(exposure, core.state)
            d = np.hypot(*(core.state[:, None, :2] - core.state[None, :, :2]).transpose(2, 0, 1))
            closest = min(closest, d[~np.eye(n, dtype=bool)].min())
        core.advance(t)
        for frame in cam.release(t):
            tracker.update(frame.stamp_ns, frame.positions)
    x, _ = tracker.predicted(core.t_ns)
    assert closest < 0.3  # the paths did come close (a real test of the gating)
    assert tracker.acquired.all()
    assert np.hypot(*(x[:, :2] - core.state[:, :2]).T).max() < 0.01
    assert np.abs(wrap_angle(x[:, 2] - core.state[:, 2])).max() < 0.03


def test_fit_heading_recovers_the_parameters_from_noiseless_positions():
    field = LaggedField(0.02)
    for ts, bz in [(0.1, 1.0), (0.6, -1.0), (0.9, 0.0)]:
        field.applied(int(ts * S), bz)
    core = SimCore(np.array([[1.0, 2.0, 2.5]]), [1.5], [0.8 * 1.07], coil_time_constant=0.02)
    for ts, bz in [(0.1, 1.0), (0.6, -1.0), (0.9, 0.0)]:
        core.command(int(ts * S), bz)
    times, pos = [], []
    for t in range(0, int(1.0 * S), 20_000_000):
        core.advance(t)
        times.append(t)
        pos.append(core.state[0, :2].copy())
    final, rms, cov = fit_heading(np.array(times), np.array(pos), field, 1.5, 0.8)
    assert rms < 1e-6 and abs(final[3] - 1.07) < 1e-3
    assert np.abs(final[:2] - core.state[0, :2]).max() < 1e-5
    assert abs(wrap_angle(final[2] - core.state[0, 2])) < 1e-4
    assert cov.shape == (4, 4) and np.all(np.linalg.eigvalsh(cov) >= -1e-12)


def test_parameters_reach_the_estimator_and_the_covariance_layout():
    from microdubins_ros.nodes.tracker_bridge import TrackerBridgeParameters, pose_covariance
    p = TrackerBridgeParameters(detection_std=0.02, gate=4.0, initial_position_std=0.3, initial_heading_std=1.0,
                                charge_to_mass_std=0.05, position_process_std=0.003, heading_process_std=0.02,
                                charge_to_mass_process_std=0.004, acquire_turn=0.7)
    assert p.settings() == TrackerSettings(position_std=0.02, gate=4.0, initial_position_std=0.3,
                                           initial_heading_std=1.0, charge_to_mass_std=0.05,
                                           position_process_std=0.003, heading_process_std=0.02,
                                           charge_to_mass_process_std=0.004, acquire_turn=0.7)
    P = np.arange(16.0).reshape(4, 4)
    P = P + P.T
    cov = pose_covariance(P)  # x, y, z, roll, pitch, yaw
    assert cov[0, 0] == P[0, 0] and cov[0, 1] == P[0, 1] and cov[5, 5] == P[2, 2] and cov[0, 5] == P[0, 2]
    assert cov[1, 5] == cov[5, 1] == P[1, 2] and not cov[2:5].any() and not cov[:, 2:5].any()


@pytest.mark.ros
def test_the_bridge_refuses_a_bad_configuration_with_one_line():
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.nodes.tracker_bridge", "--ros-args",
                          "-p", "robot_names:=[a, a]"], capture_output=True, text=True, timeout=60)
    lines = [line for line in (out.stdout + out.stderr).splitlines() if line.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0] and "robot_names" in lines[0], out


# -- the stack ---------------------------------------------------------------------------------
ROBOTS = [("robot1", 0.0, 0.0, 0.0), ("robot2", 3.0, 0.0, 0.0), ("robot3", 6.0, 0.0, 0.0)]
TAU = 0.02
GOAL = (2.0, 2.0)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Simulator (coil lag 20 ms, 1 % q/m errors, camera 30 Hz, 66 ms, σ 1 cm, 5 % dropout),
    tracker bridge, planner (lag-compensated) on the bridge's /robots/poses; a listener for the ground truth."""
    from microdubins_ros.nodes.client import spin_in_background
    cfg = stack_config(ROBOTS, robot_charge_to_mass=[0.7, 1.0, 1.4], coil_time_constant=TAU,  # planner, bridge
                       simulator={"real_time_factor": 10.0, "publish_rate": 100.0, "coil_time_constant": TAU,
                                  "charge_to_mass_error": 0.01, "charge_to_mass_seed": 3, "camera_rate": 30.0,
                                  "camera_latency": 0.066, "camera_position_std": 0.01, "camera_dropout": 0.05,
                                  "camera_seed": 5},
                       planner={"goal_tolerance": 0.05, "replan_threshold": 0.1, "max_replans": 40},
                       nodes={"tracker_bridge": {"module": "microdubins_ros.nodes.tracker_bridge", "enabled": True}})
    cfg["tracker_bridge"] = {"ros__parameters": {"use_sim_time": True, "detection_std": 0.01}}
    listener = PrivateNode("rig_listener")
    thread = spin_in_background(listener.executor, listener.context)
    try:
        with ready_stack(cfg, tmp_path_factory.mktemp("rig"), "rig_client") as (stack, client):
            yield stack, client, listener.node
    finally:
        listener.close()
        thread.join(5)


@pytest.mark.ros
def test_the_estimate_tracks_the_ground_truth_and_a_goal_is_reached(rig):
    from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
    from std_msgs.msg import Float64MultiArray

    from microdubins_ros.core.cdr import decode_pose_array, yaw_from_quaternion
    from microdubins_ros.nodes import qos
    stack, client, node = rig
    lock = threading.Lock()
    truth: dict[int, np.ndarray] = {}
    estimates: list[tuple[int, np.ndarray]] = []
    covariances: list[np.ndarray] = []

    def poses(data):
        t, _, p = decode_pose_array(data)
        return t, np.column_stack([p[:, :2], yaw_from_quaternion(p[:, 3:7])])

    def on_truth(data):
        t, s = poses(data)
        with lock:
            truth[t] = s

    def on_estimate(data):
        with lock:
            estimates.append(poses(data))

    def on_cov(msg):
        with lock:
            covariances.append(np.array(msg.pose.covariance).reshape(6, 6))
    node.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)
    node.create_subscription(PoseArray, "/robots/poses", on_estimate, qos.STATE, raw=True)
    node.create_subscription(PoseWithCovarianceStamped, "/robot1/pose_estimate", on_cov, qos.STATE)
    ratios: list[list[float]] = []
    node.create_subscription(Float64MultiArray, "/robots/charge_to_mass_estimate",
                             lambda m: ratios.append(list(m.data)), qos.STATE)
    assert wait_until(lambda: len(covariances) > 3 and len(truth) > 3 and ratios, 20.0), stack.log()[-3000:]
    with lock:
        unknown = covariances[-1]
    assert unknown[5, 5] >= math.pi ** 2 and unknown[0, 0] > 0  # at rest: heading not yet observed
    assert f"coil lag {TAU:g} s" in stack.log()  # the simulator's own block must not hide the lag
    assert ratios and all(math.isnan(v) for v in ratios[-1])  # no q/m estimate before motion

    goal_id = client.send_goal(*GOAL, robot="robot1")
    verdict = client.verdict(goal_id, 60.0)
    assert verdict is not None and verdict["state"] == "arrived", (verdict, stack.log()[-4000:])
    assert wait_until(lambda: "robot3: heading acquired" in stack.log(), 5.0), stack.log()[-3000:]
    # from 2 s (sim) after the first field change on, every robot is tracked tightly; the poses are
    # best effort, and a loaded machine drops some: wait until more than 50 of those are paired
    assert client.wait_for(lambda: any(bz != 0.0 for _, bz in client.applied), 10.0)   # its own queue
    t_move = min(t for t, bz in client.applied if bz != 0.0)

    def paired_late() -> list[tuple[np.ndarray, np.ndarray]]:
        with lock:
            return [(e, truth[t]) for t, e in estimates if t in truth and t > t_move + 2 * S]
    assert wait_until(lambda: len(paired_late()) > 50, 20.0), len(paired_late())
    late = paired_late()
    with lock:
        final_truth = truth[max(truth)]
        tracked = covariances[-1]
    pos_err = np.array([np.hypot(*(e[:, :2] - g[:, :2]).T).max() for e, g in late])
    yaw_err = np.array([np.abs(wrap_angle(e[:, 2] - g[:, 2])).max() for e, g in late])
    print(f"estimate vs ground truth over {len(late)} poses: position error median {np.median(pos_err):.4f} "
          f"max {pos_err.max():.4f} m; heading error median {np.median(yaw_err):.4f} max {yaw_err.max():.4f} rad; "
          f"replans {verdict.get('replans')}; robot1 final {np.hypot(*(final_truth[0, :2] - GOAL)):.4f} m")
    assert pos_err.max() < 0.05 and np.median(pos_err) < 0.015, (np.median(pos_err), pos_err.max())
    assert yaw_err.max() < 0.1 and np.median(yaw_err) < 0.03, (np.median(yaw_err), yaw_err.max())
    assert tracked[5, 5] < 0.05 ** 2  # the published covariance knows the heading now
    # the q/m estimates against the simulator's drawn true values (its start-up line)
    line = next(x for x in stack.log().splitlines() if "q/m error (true/configured)" in x)
    true_factor = np.array([float(v) for v in line.split("(true/configured) ")[1].split(";")[0].split(", ")])
    estimated = np.array(ratios[-1]) / np.array([0.7, 1.0, 1.4])
    print(f"q/m ratio estimated {np.round(estimated, 4)}, true {true_factor}")
    assert np.abs(estimated - true_factor).max() < 0.01, (estimated, true_factor)
    # the real robot (ground truth), not only the estimate, is at the goal
    assert np.hypot(*(final_truth[0, :2] - np.array(GOAL))) < 0.1


@pytest.mark.ros
def test_the_running_bridge_has_the_documented_topics(rig):
    from test_docs_reference import Graph, documented_endpoints
    stack, _, node = rig
    graph = Graph(node, [r[0] for r in ROBOTS], None)
    want = documented_endpoints(graph, "tracker_bridge")
    assert wait_until(lambda: graph.endpoints("tracker_bridge") == want, 10.0), \
        (graph.endpoints("tracker_bridge"), want)

"""Lost tracks (issue 23, item 1): a track no detection backs is lost, a restarted tracker
re-acquires from the unclaimed detections (only when the match is unambiguous), and in a rig
stack whose tracker bridge is SIGKILLed mid-plan and respawned the planner never reports an
arrival that the ground truth does not show."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from helpers import wait_until
from microdubins_ros.core.camera import Camera, CameraModel
from microdubins_ros.core.coil import LaggedField
from microdubins_ros.core.model import wrap_angle
from microdubins_ros.core.sim_core import SimCore
from microdubins_ros.core.tracking import Tracker, TrackerSettings
from microdubins_ros.core.units import NS_PER_S

S = NS_PER_S


class Rig:
    """Robots (R = 1 m, q/m = 1), a 30 Hz camera and the applied field, stepped in 5 ms."""

    def __init__(self, init, dropout=0.0, std=0.005, seed=1):
        self.init = np.asarray(init, dtype=float)
        self.core = SimCore(self.init, 1.0, np.ones(len(self.init)), t_ns=S)
        self.camera = Camera(CameraModel(30.0, 0.0, std, dropout, seed), self.core.t_ns)
        self.field = LaggedField(0.0)

    def command(self, t, bz):
        self.core.command(int(t * S), bz)
        self.field.applied(int(t * S), bz)

    def run(self, tracker, t_end, hide=(), extra=None):
        """Frames to ``tracker`` until ``t_end`` [s]: robots in ``hide`` not detected, ``extra(t)``
        more detections; returns [(stamp, assignment, lost)] per frame."""
        out = []
        t = self.core.t_ns
        while t < int(t_end * S):
            t += 5_000_000
            for exposure in self.camera.exposures_until(t):
                self.core.advance(exposure)
                self.camera.expose(exposure, self.core.state)
            self.core.advance(t)
            for frame in self.camera.release(t):
                dets = frame.positions
                if hide:
                    keep = [k for k, p in enumerate(dets)
                            if np.hypot(*(self.core.state[list(hide), :2] - p).T).min() > 0.05]
                    dets = dets[keep]
                if extra is not None:
                    dets = np.vstack([dets, extra(frame.stamp_ns)])
                if tracker is not None:
                    assign = tracker.update(frame.stamp_ns, dets)
                    out.append((frame.stamp_ns, assign, tracker.lost(frame.stamp_ns)))
        return out


def test_a_track_without_detections_is_lost_after_the_timeout_and_tracked_again():
    rig = Rig([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    tracker = Tracker(rig.init, 1.0, np.ones(2), rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    assert tracker.lost(rig.core.t_ns).all()  # no detection yet: nothing backs the prior
    rig.run(tracker, 1.5)
    assert not tracker.lost(rig.core.t_ns).any()
    frames = rig.run(tracker, 2.4, hide=(1,))  # robot2 unseen for 0.9 s
    lost = np.array([f[2] for f in frames])
    hidden_for = np.array([(f[0] - frames[0][0]) / S for f in frames])
    assert not lost[:, 0].any()
    assert not lost[hidden_for < 0.45, 1].any() and lost[hidden_for > 0.55, 1].all()
    rig.run(tracker, 2.6)  # seen again, within its gate: tracked at once
    assert not tracker.lost(rig.core.t_ns).any() and tracker.reacquired.tolist() == [0, 0]


def test_a_restarted_tracker_reacquires_the_robot_far_from_its_configured_start():
    """The issue's case: the tracker restarts with the configured start while the robot is 5 m
    away, outside the gate; it re-acquires after ``reacquire_frames`` frames, heading unknown,
    and fits the heading once the robot has turned."""
    rig = Rig([[5.0, 3.0, 1.0]])
    configured = np.array([[0.0, 0.0, 0.0]])
    rig.run(None, 1.2)
    settings = TrackerSettings(position_std=0.005)
    tracker = Tracker(configured, 1.0, [1.0], rig.field, rig.core.t_ns, settings)
    frames = rig.run(tracker, 1.4)
    # lost (NaN) for two frames; the third unambiguous match re-acquires it
    assert [bool(f[2][0]) for f in frames] == [True, True] + [False] * (len(frames) - 2)
    assert tracker.reacquired[0] == 1 and not tracker.lost(rig.core.t_ns)[0]
    x, P = tracker.predicted(rig.core.t_ns)
    assert np.hypot(*(x[0, :2] - rig.core.state[0, :2])) < 0.03
    assert P[0, 2, 2] >= math.pi ** 2 and not tracker.acquired[0]  # the heading is not pretended
    rig.command(1.5, 1.0)
    rig.command(3.0, 0.0)
    rig.run(tracker, 3.5)
    x, _ = tracker.predicted(rig.core.t_ns)
    assert tracker.acquired[0] and abs(wrap_angle(x[0, 2] - rig.core.state[0, 2])) < 0.05
    assert np.hypot(*(x[0, :2] - rig.core.state[0, :2])) < 0.02


def test_a_tracker_restarted_under_an_unknown_field_stays_lost_until_the_robot_rests():
    """Restarted while the field is on: the new tracker has not seen that change (the field in
    effect is unknown, its model says "at rest"), so the moving robot is not re-acquired from
    the model's view; once the field goes off (a change it sees) the robot rests and is."""
    rig = Rig([[5.0, 3.0, 1.0]])
    rig.command(1.1, 1.0)
    rig.run(None, 1.5)
    field = LaggedField(0.0)  # what the restarted tracker knows: nothing of the change at 1.1 s
    tracker = Tracker(np.array([[0.0, 0.0, 0.0]]), 1.0, [1.0], field, rig.core.t_ns,
                      TrackerSettings(position_std=0.005))
    tracker.field_known_ns = None
    frames = rig.run(tracker, 2.5)
    assert all(f[2][0] for f in frames) and tracker.reacquired[0] == 0  # moving: lost, never re-acquired
    assert "re-acquiring" in tracker.candidates.note(0, 3) or "no unclaimed" in tracker.candidates.note(0, 3)
    rig.command(2.5, 0.0)
    field.applied(int(2.5 * S), 0.0)
    tracker.field_known_ns = int(2.5 * S)
    rig.run(tracker, 3.5)
    x, _ = tracker.predicted(rig.core.t_ns)
    assert tracker.reacquired[0] == 1 and not tracker.lost(rig.core.t_ns)[0]
    assert np.hypot(*(x[0, :2] - rig.core.state[0, :2])) < 0.03


def test_a_tracker_restarted_while_the_robot_rests_reacquires_without_a_field_change():
    """Idle restart: no field change ever comes, the robot rests far from its configured start;
    it is re-acquired once it has been seen at rest for ``track_timeout``."""
    rig = Rig([[5.0, 3.0, 1.0]])
    rig.run(None, 1.2)
    tracker = Tracker(np.array([[0.0, 0.0, 0.0]]), 1.0, [1.0], rig.field, rig.core.t_ns,
                      TrackerSettings(position_std=0.005))
    tracker.field_known_ns = None
    frames = rig.run(tracker, 2.0)
    back = [f[0] for f in frames if not f[2][0]]
    assert tracker.reacquired[0] == 1 and back and (back[0] - frames[0][0]) / S >= 0.5


def test_two_restarted_tracks_with_an_ambiguous_match_stay_lost():
    """Two robots equally far from both configured starts: no match is better, both stay lost."""
    rig = Rig([[2.0, 5.0, 0.0], [-2.0, 5.0, 0.0]])
    configured = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]])
    tracker = Tracker(configured, 1.0, np.ones(2), rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    rig.run(tracker, 2.0)
    assert tracker.lost(rig.core.t_ns).all() and tracker.reacquired.tolist() == [0, 0]
    assert "ambiguous" in tracker.candidates.note(0, 3) and "ambiguous" in tracker.candidates.note(1, 3)


def test_a_clear_match_reacquires_both_tracks():
    """Two robots each near its own configured start but outside the gate (a prior 10 cm off
    with 1 cm std): the best matching is clearly better than the swap, both re-acquire."""
    rig = Rig([[0.5, 0.0, 0.0], [3.5, 0.0, 0.0]])
    configured = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    settings = TrackerSettings(position_std=0.005, initial_position_std=0.01)
    tracker = Tracker(configured, 1.0, np.ones(2), rig.field, rig.core.t_ns, settings)
    rig.run(tracker, 1.5)
    x, _ = tracker.predicted(rig.core.t_ns)
    assert tracker.reacquired.tolist() == [1, 1] and not tracker.lost(rig.core.t_ns).any()
    assert np.hypot(*(x[:, :2] - rig.core.state[:, :2]).T).max() < 0.03


def test_a_spurious_detection_that_does_not_persist_is_not_reacquired():
    """A lost robot (hidden) and clutter jumping about: never re-acquired at the clutter."""
    rig = Rig([[0.0, 0.0, 0.0]])
    tracker = Tracker(rig.init, 1.0, [1.0], rig.field, rig.core.t_ns, TrackerSettings(position_std=0.005))
    rng = np.random.default_rng(3)
    rig.run(tracker, 1.2)
    rig.run(tracker, 3.0, hide=(0,), extra=lambda t: rng.uniform(2.0, 9.0, (1, 2)))
    assert tracker.lost(rig.core.t_ns)[0] and tracker.reacquired[0] == 0


def test_unambiguous_match_is_the_best_assignment_with_a_gap_to_the_second_best():
    from microdubins_ros.core.reacquire import unambiguous_match
    tracks = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert unambiguous_match(tracks, np.array([[1.0, 0.0], [9.0, 0.0]]), 2.0) == [(0, 0), (1, 1)]
    assert unambiguous_match(tracks, np.array([[5.0, 1.0], [5.0, -1.0]]), 2.0) is None  # a tie
    assert unambiguous_match(tracks[:1], np.array([[7.0, 7.0]]), 2.0) == [(0, 0)]  # the only one
    assert unambiguous_match(tracks[:1], np.array([[1.0, 0.0], [1.5, 0.0]]), 2.0) is None
    assert unambiguous_match(tracks[:1], np.array([[1.0, 0.0], [3.0, 0.0]]), 2.0) == [(0, 0)]
    assert unambiguous_match(tracks, np.array([[1.0, 0.0]]), 2.0) == [(0, 0)]  # more tracks than detections


@pytest.mark.ros
@pytest.mark.slow
def test_the_bridge_reports_lost_robots_on_every_output():
    """The bridge alone (system time) and a test camera (before the rig stack of this module
    starts, whose bridge would answer too): before any frame every robot is lost
    (diagnostics, NaN poses); frames of robot1 only: robot1 tracking, robot2 still lost (never
    detected, NaN); frames stop: robot1 lost after track_timeout, its covariance infinite."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Pose, PoseArray, PoseWithCovarianceStamped
    from rclpy.qos import qos_profile_sensor_data

    from helpers import PYTHON, PrivateNode, Processes, stop
    from microdubins_ros.core.cdr import decode_pose_array
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.client import spin_in_background
    lock = threading.Lock()
    status: dict[str, dict[str, str]] = {}
    poses: list[np.ndarray] = []
    cov: list[np.ndarray] = []

    def on_diag(msg):
        with lock:
            for st in msg.status:
                if st.name.startswith("microdubins/tracker_bridge/"):
                    status[st.name.rsplit("/", 1)[1]] = {"message": st.message} | {kv.key: kv.value for kv in st.values}

    def on_poses(data):
        with lock:
            poses.append(decode_pose_array(data)[2][:, :2].copy())

    def on_cov(msg):
        with lock:
            cov.append(np.array(msg.pose.covariance).reshape(6, 6))
    listener = PrivateNode("lost_listener")
    node = listener.node
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
    node.create_subscription(PoseArray, "/robots/poses", on_poses, qos.STATE, raw=True)
    node.create_subscription(PoseWithCovarianceStamped, "/robot1/pose_estimate", on_cov, qos.STATE)
    camera = node.create_publisher(PoseArray, "/camera/detections", qos_profile_sensor_data)
    thread = spin_in_background(listener.executor, listener.context)
    frames = threading.Event()

    def publish_frames():
        while frames.is_set():
            msg = PoseArray()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = "map"
            msg.poses = [Pose()]  # robot1 at its configured (0, 0); robot2 never seen
            camera.publish(msg)
            time.sleep(1 / 30)

    def seen(robot, state, since=None):
        with lock:
            d = status.get(robot)
        return d is not None and d["state"] == state and (since is None or since(d["seconds_since_detection"]))
    try:
        with Processes() as procs:
            bridge = procs.start([PYTHON, "-m", "microdubins_ros.nodes.tracker_bridge", "--ros-args",
                                  "-p", "robot_names:=[robot1, robot2]", "-p", "robot_x:=[0.0, 1.0]",
                                  "-p", "robot_y:=[0.0, 0.0]", "-p", "robot_yaw:=[0.0, 0.0]"])
            try:
                assert wait_until(lambda: seen("robot1", "lost", lambda s: s == "never"), 30.0), status
                assert wait_until(lambda: poses and np.isnan(poses[-1]).all(), 10.0), poses[-1:]
                frames.set()
                pub = threading.Thread(target=publish_frames, daemon=True)
                pub.start()
                assert wait_until(lambda: seen("robot1", "tracking") and seen("robot2", "lost", lambda s: s == "never"),
                                  20.0), status
                assert status["robot2"]["message"].startswith("lost: "), status

                def tracked_pose():   # the poses come on their own queue: wait for them too
                    with lock:
                        last = poses[-1]
                    return np.abs(last[0]).max() < 0.05 and np.isnan(last[1]).all()
                assert wait_until(tracked_pose, 10.0), poses[-1:]
                assert wait_until(lambda: cov and np.isfinite(cov[-1][0, 0]), 10.0)
                frames.clear()
                pub.join(5)
                assert wait_until(lambda: seen("robot1", "lost", lambda s: s != "never" and float(s) >= 0.5), 20.0), \
                    status
                assert wait_until(lambda: np.isnan(poses[-1]).all() and math.isinf(cov[-1][0, 0])
                                  and math.isinf(cov[-1][5, 5]), 10.0), (poses[-1:], cov[-1:])
            finally:
                frames.clear()
                _, out, err = stop(bridge)
        assert "Traceback" not in out + err and "robot1: track lost" in out + err, (out, err)
    finally:
        listener.close()
        thread.join(5)


# -- the rig stack: the tracker bridge SIGKILLed mid-plan and respawned ------------------------
RTF = 2.0
POSE_TIMEOUT = 20.0  # s (sim): long enough for the respawn (a few wall seconds) to re-acquire first


def rig_with_simulator() -> dict:
    """config/rig.yaml as shipped (planner, tracker bridge with ``respawn: true``, their rig
    parameters), the field driver replaced by the simulator in camera mode (30 Hz, σ = the
    bridge's detection_std, the coil lag of the rig), all on sim time at 2× real time."""
    import yaml

    from helpers import ROOT
    cfg = yaml.safe_load((ROOT / "config" / "rig.yaml").read_text())
    nodes = cfg["launch"]["nodes"]
    assert nodes["tracker_bridge"]["respawn"] is True  # the case
    nodes["field_driver"]["enabled"] = False
    cfg["launch"]["nodes"] = {"simulator": {"module": "microdubins_ros.nodes.simulator", "enabled": True,
                                            "respawn": False}} | nodes
    cfg["/**"]["ros__parameters"]["use_sim_time"] = True
    tracker = cfg["tracker_bridge"]["ros__parameters"]
    cfg["simulator"] = {"ros__parameters": {
        "real_time_factor": RTF, "publish_rate": 100.0, "coil_time_constant": tracker["coil_time_constant"],
        "camera_rate": 30.0, "camera_latency": 0.033, "camera_position_std": tracker["detection_std"],
        "camera_dropout": 0.0, "camera_seed": 7}}
    cfg["planner"]["ros__parameters"]["pose_timeout"] = POSE_TIMEOUT
    return cfg


@pytest.fixture(scope="module")
def rig_stack(tmp_path_factory):
    """The rig stack, a client, and the simulator's ground truth (latest, under a lock)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray

    from helpers import PrivateNode, ready_stack
    from microdubins_ros.core.cdr import decode_pose_array
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.client import spin_in_background
    listener = PrivateNode("track_loss_listener")
    truth: dict[str, np.ndarray] = {}
    lock = threading.Lock()

    def on_truth(data):
        _, _, p = decode_pose_array(data)
        with lock:
            truth["xy"] = p[:, :2].copy()
    listener.node.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)
    statuses: list[dict[str, str]] = []

    def on_diagnostics(msg):
        with lock:
            statuses.extend({"message": st.message} | {kv.key: kv.value for kv in st.values} for st in msg.status
                            if st.name == "microdubins/tracker_bridge/robot1")
    listener.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, qos.DIAGNOSTICS)
    thread = spin_in_background(listener.executor, listener.context)

    def ground_truth() -> np.ndarray:
        with lock:
            return truth["xy"].copy()

    def tracker_statuses() -> list[dict[str, str]]:
        with lock:
            return list(statuses)
    try:
        with ready_stack(rig_with_simulator(), tmp_path_factory.mktemp("track_loss"), "track_loss_client") \
                as (stack, client):
            assert wait_until(lambda: "xy" in truth, 30.0), stack.log()[-3000:]
            yield stack, client, ground_truth, tracker_statuses
    finally:
        listener.close()
        thread.join(5)


def _wait_until_sim(client, t_ns: int, timeout: float) -> bool:
    return bool(wait_until(lambda: client.node.get_clock().now().nanoseconds >= t_ns, timeout))


@pytest.mark.ros
@pytest.mark.slow
def test_a_tracker_respawned_mid_plan_reacquires_and_no_false_arrival_is_reported(rig_stack):
    """The issue's case: SIGKILL the bridge mid-plan; the respawned one starts from the configured
    pose, 11 mm (two gates) from the robot. Before the fix it published that stale prior and the
    planner reported `arrived` to 1e-9 m with the robot far away; now the track is lost (NaN) until
    it re-acquires from the detection, and the verdict agrees with the ground truth."""
    import signal

    stack, client, ground_truth, tracker_statuses = rig_stack
    goal = (0.008, 0.008)
    tol = 1e-4  # rig.yaml's goal_tolerance
    gid = client.send_goal(*goal, robot="robot1")
    executing = client.verdict(gid, 60.0, ("executing", "failed"))
    assert executing is not None and executing["state"] == "executing", (executing, stack.log()[-3000:])
    t0, t1 = (int(float(executing[k]) * S) for k in ("t_start", "t_end"))
    assert _wait_until_sim(client, t0 + int(0.4 * (t1 - t0)), 60.0)
    old = stack.node_pid("tracker_bridge")
    import os
    os.kill(old, signal.SIGKILL)
    seen = len(tracker_statuses())
    respawned = wait_until(lambda: [p for p in stack.node_pids("microdubins_ros.nodes.tracker_bridge ")
                                    if p != old], 60.0)
    assert respawned, stack.log()[-3000:]
    verdict = client.verdict(gid, 120.0)
    assert verdict is not None, stack.log()[-4000:]
    truth = ground_truth()[0]
    miss = float(np.hypot(*(truth - goal)))
    print(f"verdict {verdict['state']} ({verdict.get('final_error', verdict.get('reason'))}); ground truth "
          f"{miss:.3g} m from the goal; replans {verdict.get('replans')}")
    if verdict["state"] == "arrived":
        assert miss < 3 * tol, (miss, verdict, stack.log()[-4000:])
    else:
        assert verdict["state"] == "failed" and "not backed by a detection (track lost)" in verdict["reason"], \
            (verdict, stack.log()[-4000:])
    assert wait_until(lambda: "robot1: re-acquired at" in stack.log(), 30.0), stack.log()[-4000:]
    log = stack.log()
    assert "robot1: track lost (no detection since start)" in log, log[-4000:]
    # /diagnostics says so: tracking again, re-acquired once (the lost interval is short, and the
    # new bridge's first statuses may go out before the listener has discovered it: if heard, lost
    # with no detection since its start)
    assert wait_until(lambda: any(d["state"] == "tracking" and d["reacquired"] == "1"
                                  for d in tracker_statuses()[seen:]), 20.0), tracker_statuses()[-3:]
    lost = [d for d in tracker_statuses()[seen:] if d["state"] == "lost"]
    assert not lost or lost[0]["seconds_since_detection"] == "never", lost
    assert "Traceback" not in log, log


@pytest.mark.ros
@pytest.mark.slow
def test_a_frozen_tracker_fails_the_goal_naming_the_robot(rig_stack):
    """SIGSTOP the bridge mid-plan: no pose comes after the plan's end; `pose_timeout` later the
    goal fails with the reason (before the fix the planner waited forever)."""
    import os
    import signal

    stack, client, _, _ = rig_stack
    gid = client.send_goal(0.0, 0.008, robot="robot1")
    executing = client.verdict(gid, 60.0, ("executing", "failed"))
    assert executing is not None and executing["state"] == "executing", (executing, stack.log()[-3000:])
    pid = stack.node_pid("tracker_bridge")
    os.kill(pid, signal.SIGSTOP)
    try:
        t1 = float(executing["t_end"])
        verdict = client.verdict(gid, 60.0 + (t1 - float(executing["t_start"]) + POSE_TIMEOUT) / RTF)
    finally:
        os.kill(pid, signal.SIGCONT)
    assert verdict is not None and verdict["state"] == "failed", (verdict, stack.log()[-3000:])
    assert verdict["reason"].startswith("robot1's pose is not backed by a detection (track lost)"), verdict
    assert "pose_timeout" in verdict["reason"], verdict


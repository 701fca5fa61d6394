"""Every parameter of every node either takes effect while the node runs or is refused as read-only.

One stack for the module (three robots with distinct q/m, simulator + planner + recorder).  The
test iterates over every parameter the running nodes declare (and checks that this is exactly
their dataclass), sets each through the node's SetParameters service and then:

* read-only (``read_only`` in its descriptor): the set is refused with a reason, the value
  stays, the node keeps answering;
* live: a value outside its range or of another type is refused (the node keeps running), and
  ``CHECKS[(node, name)]`` shows the behaviour changed: the next plan's p, T, t_start, replans
  or lower bound in /diagnostics, the tick period and sim/wall rate from the pose stamps, the
  frame of the poses, which field commands the simulator applies, the noise on the robots'
  arcs, the recorder's status rate, split files, discovery and chunk flushes.

A live parameter without a check fails, so a new one cannot slip through untested.  Every
check restores what it set.  Waits are on conditions (messages, verdicts), never fixed sleeps.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from helpers import ROOT, microdubins, ready_stack, wait_until
from microdubins_ros.commands.param import ParamClient
from microdubins_ros.core.cdr import decode_pose_array, yaw_from_quaternion
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.planner import PlannerParameters
from microdubins_ros.nodes.recorder import RecorderParameters
from microdubins_ros.nodes.simulator import SimulatorParameters

PARAMETERS = {"simulator": SimulatorParameters, "planner": PlannerParameters, "recorder": RecorderParameters}
STANDARD = {"use_sim_time", "start_type_description_service"}  # rclpy's own
RTF, RATE = 20.0, 100.0  # the stack's real-time factor and tick rate
PROBE = "/live_parameters_probe"  # a topic the recorder selects but nobody publishes until a check does
TIMEOUT = 30.0
TARGETS = ((2.0, 2.0), (4.0, -2.0), (7.0, 2.5))  # the fleet goal of config/fleet3.yaml


def config(tmp: Path) -> dict[str, Any]:
    cfg = yaml.safe_load((ROOT / "config" / "fleet3.yaml").read_text())
    cfg["simulator"]["ros__parameters"].update(real_time_factor=RTF, publish_rate=RATE)
    cfg["planner"]["ros__parameters"].update(p=3, command_lead_time=1.0, goal_tolerance=1e-3, max_replans=10)
    cfg["recorder"] = {"ros__parameters": {"output": str(tmp / "bag"), "topics": ["/clock", PROBE]}}
    cfg["launch"]["nodes"]["recorder"]["enabled"] = True
    cfg["launch"]["nodes"]["planner"]["respawn"] = False
    return cfg


class Live:
    """The stack, a client, the three nodes' parameter services and what the test listens to."""

    def __init__(self, stack: Any, client: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import MagneticField
        self.stack, self.client, node = stack, client, client.node
        self.params = {name: ParamClient(node, name, TIMEOUT) for name in PARAMETERS}
        self.cv = threading.Condition()
        self.poses: list[tuple[float, int, str, np.ndarray]] = []  # (wall, stamp, frame, (N, 7)), the latest
        self.pose_total = 0  # poses received so far
        self.status: list[tuple[float, dict[str, str]]] = []  # recorder ~/status: (wall, values), the latest
        self.status_total = 0
        node.create_subscription(PoseArray, "/robots/poses", self._on_poses,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        node.create_subscription(DiagnosticArray, "/recorder/status", self._on_status, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.field_pub = node.create_publisher(MagneticField, "/field", qos.FIELD)
        shared = yaml.safe_load(stack.config_path.read_text())["/**"]["ros__parameters"]
        self.initial = np.column_stack([shared["robot_x"], shared["robot_y"]])

    def _on_poses(self, data: bytes) -> None:
        t, frame, poses = decode_pose_array(data)
        with self.cv:
            self.poses.append((time.monotonic(), t, frame, poses.copy()))
            self.pose_total += 1
            del self.poses[:-2000]  # bounded: count with pose_total, not len(poses)
            self.cv.notify_all()

    def _on_status(self, msg: Any) -> None:
        with self.cv:
            for st in msg.status:
                self.status.append((time.monotonic(), {kv.key: kv.value for kv in st.values}))
                self.status_total += 1
            del self.status[:-500]  # bounded: count with status_total, not len(status)
            self.cv.notify_all()

    def wait(self, predicate: Callable[[], Any], timeout: float = TIMEOUT, what: str = "",
             fail: bool = True) -> Any:
        """``predicate()`` (under the lock) once truthy; after ``timeout`` seconds a failure (or
        None with ``fail=False``)."""
        deadline = time.monotonic() + timeout
        with self.cv:
            while not (value := predicate()):
                left = deadline - time.monotonic()
                if left <= 0 and not fail:
                    return None
                assert left > 0, f"timed out waiting for {what or predicate}\n{self.stack.log()[-3000:]}"
                self.cv.wait(min(left, 0.05))
            return value

    # -- parameters --------------------------------------------------------------------------
    def get(self, node: str, name: str) -> Any:
        from rclpy.parameter import parameter_value_to_python
        value = self.params[node].get(name)
        v = parameter_value_to_python(value)
        return list(v) if not isinstance(v, (bool, int, float, str)) else v

    def set(self, node: str, name: str, value: Any) -> tuple[bool, str]:
        return self.params[node].set(name, value)

    @contextlib.contextmanager
    def setting(self, node: str, **values: Any):
        """Set ``values`` on ``node`` (each must succeed); restore the old values afterwards."""
        old = {name: self.get(node, name) for name in values}
        try:
            for name, value in values.items():
                ok, reason = self.set(node, name, value)
                assert ok, f"{node}.{name} = {value!r} refused: {reason}"
            yield
        finally:
            for name, value in old.items():
                ok, reason = self.set(node, name, value)
                assert ok, f"restoring {node}.{name} = {value!r} refused: {reason}"

    # -- the planner -------------------------------------------------------------------------
    def verdict(self, gid: str, states: tuple[str, ...]) -> dict[str, str]:
        found = self.client.verdict(gid, TIMEOUT, states)
        assert found, f"no {states} for goal {gid}; last: {self.client.diagnostics[-3:]}\n{self.stack.log()[-3000:]}"
        return found

    def plan(self, state: str = "executing", x: float = 4.0, y: float = 4.0, robot: str = "robot1",
             ) -> dict[str, str]:
        """A goal for ``robot`` from the initial states: its first diagnostics in ``state`` (or
        ``arrived`` for ``"done"``), which must not be ``failed``; then field off and robots back
        (the next check starts from the same states)."""
        states = ("arrived", "failed") if state == "done" else (state, "failed")
        try:
            got = self.verdict(self.client.send_goal(x, y, robot=robot), states)
        finally:
            self.settle()
        assert got["state"] != "failed", got
        return got

    def settle(self, tries: int = 3) -> None:
        """Field off, robots back at their initial states, and the planner has seen that.

        /reset can overtake field commands of the cancelled plan still in flight to the
        simulator (another topic than the service): on a busy machine one of them may then
        move the robots again before the planner's "field off" lands, so the pair is repeated.
        """
        initial = self.initial
        for _ in range(tries):
            assert self.client.call("/cancel") is not None, "no /cancel"
            assert self.client.call("/reset") is not None, "no /reset"
            with self.cv:
                n = self.pose_total
            back = lambda n=n: self.pose_total >= n + 3 and all(  # noqa: E731
                np.allclose(p[3][:, :2], initial, atol=1e-9) for p in self.poses[-2:])
            if self.wait(back, TIMEOUT / tries, fail=False):
                return
        with self.cv:
            since, last = self.pose_total - n, self.poses[-1][3][:, :2].tolist() if self.poses else None
        raise AssertionError(f"robots not back at start after {tries} /cancel + /reset: {since} poses since the "
                             f"last, the latest at {last}, start {initial.tolist()}\n{self.stack.log()[-3000:]}")

    # -- the simulator -----------------------------------------------------------------------
    def field(self, bz: float) -> None:
        from sensor_msgs.msg import MagneticField
        msg = MagneticField()  # stamp 0: applied on receipt
        msg.header.frame_id = "map"
        msg.magnetic_field.z = float(bz)
        self.field_pub.publish(msg)

    def applied_after(self, n: int) -> list[float]:
        return [bz for _, bz in self.client.applied[n:]]

    def samples(self, count: int, after: float | None = None) -> list[tuple[float, int, str, np.ndarray]]:
        """The next ``count`` pose messages received after wall time ``after`` (default: now)."""
        after = time.monotonic() if after is None else after
        new = lambda: [p for p in self.poses if p[0] > after]  # noqa: E731
        self.wait(lambda: len(new()) >= count, what=f"{count} pose messages")
        with self.cv:
            return new()[:count]

    def arc(self, turn_rate_std: float = 0.0, position_std: float = 0.0) -> tuple[float, float]:
        """Field +1 T for 15 ticks: robot1's largest radial error from its circle [m] and phase
        error from its nominal turn (q/m = 0.7 rad/s) [rad]."""
        with self.setting("simulator", disturbance_turn_rate_std=turn_rate_std,
                          disturbance_position_std=position_std):
            n = len(self.client.applied)
            self.field(1.0)
            assert self.client.wait_for(lambda: 1.0 in self.applied_after(n), TIMEOUT), "field not applied"
            t0 = [s for s, bz in self.client.applied[n:] if bz == 1.0][0]
            start = self.client.wait_for(lambda: [p for p in self.client.event_poses if p.stamp_ns == t0], TIMEOUT)[-1]
            later = [p for p in self.samples(30) if p[1] > t0][:15]
            self.field(0.0)
        x0, y0 = start.xy[0]
        alpha0 = start.yaw[0] + math.pi / 2
        centre = np.array([x0 + math.cos(alpha0), y0 + math.sin(alpha0)])  # s = +1, R = 1
        xy = np.array([p[3][0, :2] for p in later])
        radial = float(np.abs(np.hypot(*(xy - centre).T) - 1.0).max())
        alpha = np.unwrap([alpha0] + [float(yaw_from_quaternion(p[3][:1, 3:7])[0]) + math.pi / 2 for p in later])
        nominal = 0.7 * np.array([0.0] + [(p[1] - t0) * 1e-9 for p in later])
        phase = float(np.abs(alpha - alpha[0] - nominal).max())
        self.settle()
        return radial, phase

    # -- the recorder ------------------------------------------------------------------------
    def statuses(self, count: int) -> list[dict[str, str]]:
        """The next ``count`` recorder status messages."""
        return [s for _, s in self.timed_statuses(count)]

    def timed_statuses(self, count: int) -> list[tuple[float, dict[str, str]]]:
        """The next ``count`` recorder status messages with their arrival (wall) times."""
        with self.cv:
            n = self.status_total
        self.wait(lambda: self.status_total >= n + count, what=f"{count} recorder status messages")
        with self.cv:
            return self.status[len(self.status) - (self.status_total - n):][:count]


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("live_parameters")
    with ready_stack(config(tmp), tmp, "live_parameters_test") as (stack, client):
        lv = Live(stack, client)
        lv.wait(lambda: lv.poses and lv.status, what="poses and recorder status")
        lv.settle()
        yield lv


# -- the checks of the live parameters ----------------------------------------------------------
CHECKS: dict[tuple[str, str], Callable[[Live], None]] = {}


def check(node: str, *names: str):
    def register(fn: Callable[[Live], None]) -> Callable[[Live], None]:
        for name in names:
            CHECKS[(node, name)] = fn
        return fn
    return register


def rate_from_stamps(samples) -> float:
    """The simulator's tick period [s wall]: the median step of the pose stamps over the real-time factor."""
    return float(np.median(np.diff([s[1] for s in samples]))) * 1e-9 / RTF


@check("simulator", "publish_rate")
def _publish_rate(lv: Live) -> None:
    for rate in (10.0, 40.0):
        with lv.setting("simulator", publish_rate=rate):
            period = rate_from_stamps(lv.samples(6)[1:])  # the first may still be of the old period
            assert period == pytest.approx(1.0 / rate, rel=0.15), (rate, period)


@check("simulator", "real_time_factor")
def _real_time_factor(lv: Live) -> None:
    for rtf in (5.0, 40.0):
        with lv.setting("simulator", real_time_factor=rtf):
            after = time.monotonic() + 0.05
            lv.wait(lambda after=after: lv.poses[-1][0] > after + 1.5, what="1.5 s of poses")
            with lv.cv:
                got = [(p[0], p[1] * 1e-9) for p in lv.poses if p[0] > after]
            wall, sim = np.array(got).T
            slope = np.polyfit(wall - wall[0], sim - sim[0], 1)[0]
            assert slope == pytest.approx(rtf, rel=0.2), (rtf, slope)


@check("simulator", "frame_id")
def _sim_frame(lv: Live) -> None:
    with lv.setting("simulator", frame_id="odom"):
        lv.wait(lambda: lv.poses[-1][2] == "odom", what="poses in frame odom")
    lv.wait(lambda: lv.poses[-1][2] == "map", what="poses in frame map again")


@check("simulator", "max_field")
def _max_field(lv: Live) -> None:
    with lv.setting("simulator", max_field=0.5):
        n = len(lv.client.applied)
        lv.field(0.9)   # above max_field: ignored
        lv.field(0.25)  # then one below it: applied (and ordered after the first)
        lv.client.wait_for(lambda: 0.25 in lv.applied_after(n), TIMEOUT)
        assert 0.9 not in lv.applied_after(n)
    n = len(lv.client.applied)
    lv.field(0.9)
    assert lv.client.wait_for(lambda: 0.9 in lv.applied_after(n), TIMEOUT), "0.9 T not applied with max_field 1000"
    lv.field(0.0)
    lv.settle()


@check("simulator", "disturbance_position_std")
def _position_noise(lv: Live) -> None:
    assert lv.arc()[0] < 1e-6
    assert lv.arc(position_std=0.05)[0] > 5e-3


@check("simulator", "disturbance_turn_rate_std")
def _turn_noise(lv: Live) -> None:
    radial, phase = lv.arc()
    assert phase < 1e-6, phase
    radial, phase = lv.arc(turn_rate_std=2.0)
    assert phase > 0.05, phase  # (a negative draw turns the other way: another circle)


@check("planner", "p")
def _p(lv: Live) -> None:
    for p in (2, 4):
        with lv.setting("planner", p=p):
            assert lv.plan()["p"] == str(p)


@check("planner", "field_magnitude")
def _field_magnitude(lv: Live) -> None:
    t1 = float(lv.plan()["T"])
    with lv.setting("planner", field_magnitude=2.0):
        t2 = float(lv.plan()["T"])
    assert t2 == pytest.approx(t1 / 2, rel=1e-3), (t1, t2)


@check("planner", "goal_tolerance")
def _goal_tolerance(lv: Live) -> None:
    assert float(lv.plan()["T"]) > 1.0
    with lv.setting("planner", goal_tolerance=100.0):
        got = lv.plan("done")
    assert float(got["T"]) == 0.0, got


@check("planner", "command_lead_time")
def _lead(lv: Live) -> None:
    for lead in (1.0, 4.0):
        with lv.setting("planner", command_lead_time=lead):
            got = lv.plan()
            ahead = float(got["t_start"]) - float(got["goal_id"])
            # stamps printed as decimal seconds; the margin is the goal's delivery and planning time
            # in sim seconds (0.15 s of wall time at this stack's real-time factor), below 4 - 1
            assert lead - 1e-9 <= ahead < lead + 3.0, (lead, got)


@check("planner", "min_dwell")
def _min_dwell(lv: Live) -> None:
    t1 = float(lv.plan()["T"])  # robot1 (q/m 0.7): the closed form's arcs last 1.3 s
    with lv.setting("planner", min_dwell=2.0):
        t2 = float(lv.plan()["T"])
    assert t2 > t1 + 1e-3, (t1, t2)


@check("planner", "coil_time_constant")
def _coil_time_constant(lv: Live) -> None:
    got = lv.plan()
    assert "t_field_off" not in got and float(got["t_end"]) - float(got["t_start"]) == pytest.approx(
        float(got["T"]), abs=1e-6), got
    with lv.setting("planner", coil_time_constant=0.05):
        got = lv.plan()
    on = float(got["t_field_off"]) - float(got["t_start"])  # compensated: each segment longer
    assert got["coil_time_constant"] == "0.05" and on > float(got["T"]) + 0.05, got
    assert float(got["t_end"]) > float(got["t_field_off"]), got


@contextlib.contextmanager
def _estimates(lv: Live, values: list[float]):
    """/robots/charge_to_mass_estimate = ``values`` every 20 ms (wall) on a thread, as the tracker
    bridge keeps it fresh; on exit NaN ("none") a few times, so that no later check sees it."""
    from std_msgs.msg import Float64MultiArray
    pub = lv.client.node.create_publisher(Float64MultiArray, "/robots/charge_to_mass_estimate", qos.STATE)
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            pub.publish(Float64MultiArray(data=values))
            time.sleep(0.02)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    # the planner matched (both sides: 1 s of copies) before the next plan
    assert wait_until(lambda: pub.get_subscription_count() > 0, 20), "no reader of the estimates"
    time.sleep(1.0)
    try:
        yield
    finally:
        stop.set()
        thread.join(5)
        for _ in range(20):
            pub.publish(Float64MultiArray(data=[math.nan] * len(values)))
            time.sleep(0.02)
        lv.client.node.destroy_publisher(pub)


@check("planner", "use_charge_to_mass_estimate")
def _qm_estimate(lv: Live) -> None:
    t1 = float(lv.plan()["T"])
    with _estimates(lv, [1.4, 2.0, 2.8]):  # twice the configured q/m
        got = lv.plan()
        assert got["charge_to_mass"] == "1.4" and float(got["T"]) == pytest.approx(t1 / 2, rel=1e-3), (t1, got)
        with lv.setting("planner", use_charge_to_mass_estimate=False):
            got = lv.plan()
        assert "charge_to_mass" not in got and float(got["T"]) == pytest.approx(t1, rel=1e-6), (t1, got)
    got = lv.plan()  # NaN: no estimate, the configured q/m again
    assert "charge_to_mass" not in got and float(got["T"]) == pytest.approx(t1, rel=1e-6), (t1, got)


@check("planner", "charge_to_mass_estimate_band")
def _qm_band(lv: Live) -> None:
    with _estimates(lv, [1.4, 2.0, 2.8]):  # twice the configured: inside the default band of 5
        assert lv.plan()["charge_to_mass"] == "1.4"
        with lv.setting("planner", charge_to_mass_estimate_band=1.5):
            got = lv.plan()
            assert lv.wait(lambda: "refused for robot1 1.4 C/kg" in lv.stack.log(), what="the refusal")
        assert "charge_to_mass" not in got, got


@check("planner", "charge_to_mass_estimate_timeout")
def _qm_timeout(lv: Live) -> None:
    def stale_for(seconds: float) -> None:  # sim seconds since the last estimate
        t = lv.client.node.get_clock().now().nanoseconds
        lv.wait(lambda: lv.client.node.get_clock().now().nanoseconds > t + int(seconds * 1e9), what="sim time")
    from std_msgs.msg import Float64MultiArray
    with lv.setting("planner", charge_to_mass_estimate_timeout=1e6):
        pub = lv.client.node.create_publisher(Float64MultiArray, "/robots/charge_to_mass_estimate", qos.STATE)
        lv.wait(lambda: pub.get_subscription_count() > 0, what="the planner subscribed")
        for _ in range(10):  # then no more: the estimate goes stale
            pub.publish(Float64MultiArray(data=[1.4, 2.0, 2.8]))
            time.sleep(0.02)
        lv.client.node.destroy_publisher(pub)
        stale_for(15.0)  # past the default 10 s
        assert lv.plan()["charge_to_mass"] == "1.4"  # a 1e6 s timeout: still used
    try:
        got = lv.plan()  # the default: expired
        assert "charge_to_mass" not in got, got
    finally:
        with _estimates(lv, [math.nan] * 3):
            pass  # no estimate left for the later checks, whatever their timeout


@check("planner", "pose_timeout")
def _pose_timeout(lv: Live) -> None:
    """robot1 unknown (NaN, as a tracker bridge publishes a lost track) for 8 s of sim time: a
    goal for it fails after pose_timeout = 0.5 s naming it (one for robot2 is planned meanwhile);
    with 60 s it waits and is planned."""
    from geometry_msgs.msg import PoseArray

    from microdubins_ros.core.cdr import encode_pose_array
    pub = lv.client.node.create_publisher(PoseArray, "/robots/poses", qos.STATE)
    node = lv.client.node
    readers = lambda: node.get_subscriptions_info_by_topic("/robots/poses")  # noqa: E731
    assert lv.wait(lambda: any(r.node_name == "planner" for r in readers())
                   and pub.get_subscription_count() >= len(readers()), what="the planner subscribed")
    time.sleep(0.5)   # and its side of the match settled (a new writer's first sample is lost before)

    def lose_robot1() -> int:
        with lv.cv:
            _, t, _, poses = lv.poses[-1]
        xy, yaw = poses[:, :2].copy(), yaw_from_quaternion(poses[:, 3:7])
        xy[0], yaw[0] = np.nan, np.nan
        stamp = t + 8 * 1_000_000_000  # ahead of the simulator's poses for 8 s (sim; within a 10 s stamp skew)
        pub.publish(encode_pose_array(stamp, "map", xy, yaw))
        return stamp

    def known_again(stamp: int) -> None:
        lv.wait(lambda: lv.poses[-1][1] > stamp and np.isfinite(lv.poses[-1][3]).all(), what="known poses")
    try:
        with lv.setting("planner", pose_timeout=0.5):
            stamp = lose_robot1()
            assert lv.plan(robot="robot2")["state"] == "executing"  # the other robots are still known
            known_again(stamp)
            stamp = lose_robot1()
            got = lv.verdict(lv.client.send_goal(4.0, 4.0, robot="robot1"), ("executing", "failed"))
            known_again(stamp)
        assert got["state"] == "failed" and got["reason"].startswith(
            "robot1's pose is not backed by a detection (track lost)"), got
        with lv.setting("planner", pose_timeout=60.0):
            stamp = lose_robot1()
            assert lv.plan()["state"] == "executing"
            known_again(stamp)
    finally:
        lv.client.node.destroy_publisher(pub)


def replans(lv: Live, **planner: Any) -> int:
    """Replans of a goal under position noise with a tight threshold (whatever ``planner`` overrides)."""
    settings = dict(closed_loop=True, replan_threshold=1e-3, replan_min_remaining=0.5, max_replans=2,
                    goal_tolerance=1.0) | planner
    with lv.setting("simulator", disturbance_position_std=0.02), lv.setting("planner", **settings):
        got = lv.plan("done")
    return int(got["replans"])


@check("planner", "closed_loop")
def _closed_loop(lv: Live) -> None:
    assert replans(lv) == 2
    assert replans(lv, closed_loop=False) == 0


@check("planner", "replan_threshold")
def _threshold(lv: Live) -> None:
    assert replans(lv, replan_threshold=1e6) == 0
    assert replans(lv, replan_threshold=1e-3) == 2


@check("planner", "replan_min_remaining")
def _min_remaining(lv: Live) -> None:
    assert replans(lv, replan_min_remaining=1e6) == 0
    assert replans(lv, replan_min_remaining=0.5) == 2


@check("planner", "max_replans")
def _max_replans(lv: Live) -> None:
    assert replans(lv, max_replans=1) == 1
    assert replans(lv, max_replans=3) == 3


@check("planner", "fleet_time_limit")
def _fleet_time_limit(lv: Live) -> None:
    got = {}
    for limit in (0.1, 10.0):   # 10 s: the bound is certified in time on a loaded machine too
        with lv.setting("planner", fleet_time_limit=limit):
            try:
                got[limit] = lv.verdict(lv.client.send_fleet_goal(TARGETS), ("executing", "failed"))
            finally:
                lv.settle()
    full = float(got[10.0]["lower_bound"])
    short = got[0.1]
    assert got[10.0]["state"] == "executing" and math.isfinite(full), got
    assert ("within 0.1 s" in short.get("reason", "")
            or not float(short["lower_bound"]) >= full - 1e-6), (short, full)  # nan: no bound in time


@check("planner", "fleet_robots")
def _fleet_robots(lv: Live) -> None:
    def reason() -> str:
        return lv.verdict(lv.client.send_fleet_goal([(1.0, 1.0)]), ("failed",))["reason"]
    assert "for 3 robots (robot1, robot2, robot3)" in reason()
    with lv.setting("planner", fleet_robots=["robot2", "robot3"]):
        assert "for 2 robots (robot2, robot3)" in reason()
    for bad in (["robot2", "robot2"], ["nobody"]):
        ok, why = lv.set("planner", "fleet_robots", bad)
        assert not ok and "fleet_robots" in why, (bad, why)


@check("planner", "rendezvous_robots")
def _rendezvous_robots(lv: Live) -> None:
    # The default (all three) would start planning a rendezvous; one robot is refused at once.
    with lv.setting("planner", rendezvous_robots=["robot2"]):
        answer = lv.client.call("/rendezvous")
        assert answer is not None and not answer.success and "at least two" in answer.message, answer
    ok, why = lv.set("planner", "rendezvous_robots", ["robot1", "nobody"])
    assert not ok and "unknown robot 'nobody'" in why, why


@check("planner", "active_robot")
def _active_robot(lv: Live) -> None:
    for robot in ("robot1", "robot2"):
        with lv.setting("planner", active_robot=robot):
            gid = lv.client.send_goal(4.0, 4.0)  # /goal_pose: for the active robot
            try:
                assert lv.verdict(gid, ("planning", "executing", "failed"))["robot"] == robot
            finally:
                lv.settle()
    ok, why = lv.set("planner", "active_robot", "nobody")
    assert not ok and "unknown robot 'nobody'" in why, why


@check("planner", "frame_id")
def _planner_frame(lv: Live) -> None:
    with lv.setting("planner", frame_id="odom"):
        got = lv.verdict(lv.client.send_goal(4.0, 4.0, robot="robot1", frame_id="map"), ("failed", "planning"))
        assert got["state"] == "failed" and "'map' is not the fixed frame" in got["reason"], got
        got = lv.verdict(lv.client.send_goal(4.0, 4.0, robot="robot1", frame_id="odom"),
                         ("failed", "planning", "executing"))
        assert got["state"] != "failed", got
        lv.settle()


@check("recorder", "status_period")
def _status_period(lv: Live) -> None:
    for period in (0.1, 0.3):
        with lv.setting("recorder", status_period=period):
            lv.statuses(1)  # the first may still come at the old period
            times = [t for t, _ in lv.timed_statuses(6)]
            assert float(np.median(np.diff(times))) == pytest.approx(period, rel=0.4), (period, np.diff(times))


@check("recorder", "topic_polling_interval")
def _polling(lv: Live) -> None:
    from std_msgs.msg import Empty
    with lv.setting("recorder", status_period=0.1, topic_polling_interval=1000.0):
        pub = lv.client.node.create_publisher(Empty, PROBE, 10)
        try:
            assert all(PROBE not in s for s in lv.statuses(8)), "discovered although polling every 1000 s"
            with lv.setting("recorder", topic_polling_interval=0.05):
                lv.wait(lambda: PROBE in lv.status[-1][1], timeout=10, what="probe recorded")
        finally:
            lv.client.node.destroy_publisher(pub)


def bag_files(lv: Live) -> set[str]:
    return {s["file"] for s in lv.statuses(1)}


@check("recorder", "max_bag_duration", "max_bag_size")
def _split(lv: Live) -> None:
    for name, value in (("max_bag_duration", 0.3), ("max_bag_size", 3000)):
        with lv.setting("recorder", status_period=0.1):
            before = lv.statuses(1)[0]["file"]
            with lv.setting("recorder", **{name: value}):
                lv.wait(lambda before=before: lv.status[-1][1]["file"] != before, timeout=10, what=f"a split by {name}")
            settled = lv.statuses(2)[-1]["file"]
            assert all(s["file"] == settled for s in lv.statuses(5)), f"still splitting after {name} = 0"


@check("recorder", "chunk_max_age")
def _chunk_max_age(lv: Live) -> None:
    with lv.setting("recorder", status_period=0.1, chunk_max_age=3600.0):
        first = lv.statuses(3)[-1]
        path = Path(first["output"]) / first["file"]
        size = path.stat().st_size
        later = lv.statuses(6)[-1]
        assert later["file"] == first["file"] and int(later["messages"]) > int(first["messages"])
        assert path.stat().st_size == size, "a chunk was flushed although chunk_max_age is 3600 s"
        with lv.setting("recorder", chunk_max_age=0.05):
            lv.wait(lambda: path.stat().st_size > size, timeout=10, what="a flushed chunk")


# -- the tests ----------------------------------------------------------------------------------
ALL = [(node, f) for node, cls in PARAMETERS.items() for f in dataclasses.fields(cls)]


def other_value(f: dataclasses.Field, value: Any) -> Any:
    """A value of the parameter's type, in its range, unlike ``value``."""
    lo, hi = f.metadata["range"]
    if value is None:
        return [0.0]
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        new = value + 1 if hi is None or value + 1 <= hi else value - 1
        return type(value)(new)
    if isinstance(value, str):
        return value + "_x"
    return list(value) + ([value[0] + 1.0] if value and isinstance(value[0], float) else ["x"])


@pytest.mark.ros
def test_running_nodes_declare_exactly_their_dataclasses(live):
    for node, cls in PARAMETERS.items():
        assert set(live.params[node].names()) - STANDARD == {f.name for f in dataclasses.fields(cls)}, node


def test_every_check_is_of_a_live_parameter():
    fields = {(node, f.name): f for node, f in ALL}
    assert set(CHECKS) <= set(fields), set(CHECKS) - set(fields)
    read_only = [k for k in CHECKS if fields[k].metadata["read_only"]]
    assert not read_only, read_only


@pytest.mark.ros
@pytest.mark.parametrize("node,f", ALL, ids=[f"{n}.{f.name}" for n, f in ALL])
def test_parameter_is_live_or_refused(live, node, f):
    desc = live.params[node].describe(f.name)[0]
    assert desc.read_only == f.metadata["read_only"]
    try:
        before = live.get(node, f.name)
    except LookupError:  # declared but unset (robot_alpha)
        before = None
    if desc.read_only:
        ok, reason = live.set(node, f.name, other_value(f, before))
        assert not ok and "read-only" in reason, (ok, reason)
        assert desc.additional_constraints.startswith("read-only: "), desc.additional_constraints
        if before is not None:
            assert live.get(node, f.name) == before
        return
    assert (node, f.name) in CHECKS, f"{node}.{f.name} is live but has no behaviour check in CHECKS"
    lo, hi = f.metadata["range"]
    if hi is not None:
        too_big = hi + 1 if isinstance(before, int) else 2.0 * hi + 1.0  # rclpy's float range has a tolerance
        ok, reason = live.set(node, f.name, type(before)(too_big))
        assert not ok and "out of range" in reason, reason
    result = live.params[node]._call("set", _wrong_type(f.name, before)).results[0]
    assert not result.successful and "type" in result.reason, result.reason
    assert live.get(node, f.name) == before, "a refused set changed the value"
    CHECKS[(node, f.name)](live)
    assert live.get(node, f.name) == before, "the check did not restore the value"


def _wrong_type(name: str, value: Any) -> Any:
    """A SetParameters request with a value of another type than ``value``'s."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    wrong = Parameter(name, value=["not", "this"] if not isinstance(value, list) else "not this")
    return SetParameters.Request(parameters=[wrong.to_parameter_msg()])


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """``microdubins ARGS`` in this process (no interpreter start-up per call): status, stdout, stderr."""
    from microdubins_ros.cli import main
    capsys.readouterr()
    try:
        status = main(list(args))
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.slow
@pytest.mark.ros
def test_cli_param_list_get_set(live, capsys):
    status, out, _ = cli(capsys, "param", "list", "planner")
    assert status == 0 and "  p\n" in out and "  robot_names (read-only)\n" in out, out
    assert cli(capsys, "param", "set", "planner", "max_replans", "7")[:2] == (0, "Set parameter successful\n")
    try:
        got = microdubins("param", "get", "planner", "max_replans", timeout=60)  # the console path once
        assert (got.returncode, got.stdout) == (0, "Integer value is: 7\n"), got
    finally:
        live.set("planner", "max_replans", 10)
    status, out, _ = cli(capsys, "param", "set", "simulator", "robot_names", "[a]")
    assert status == 1 and out.startswith("Setting parameter failed: Trying to set a read-only") \
        and "(read-only: the robots are fixed" in out, out
    status, out, _ = cli(capsys, "param", "set", "planner", "active_robot", "nobody")
    assert status == 1 and "unknown robot 'nobody'" in out, out
    for args in (("get", "planner"), ("set", "planner", "p"), ("list", "planner", "p"), ("frob", "planner"),
                 ("get", "planner", "no_such_parameter"), ("set", "planner", "p", "2.5"),
                 ("set", "planner", "p", "[unclosed"), ("get", "no_such_node", "p", "--timeout", "0.5")):
        status, out, err = cli(capsys, "param", *args)
        assert status == 2 and err.count("\n") == 1 and not out, (args, status, out, err)


@pytest.mark.ros
def test_cli_value_conversion():
    """`param set` values: YAML, an int or a dotless exponent for a double, nothing else coerced."""
    from rclpy.parameter import Parameter

    from microdubins_ros.commands.param import convert
    T = Parameter.Type
    assert convert(yaml.safe_load("1e-3"), T.DOUBLE) == 1e-3 and convert(3, T.DOUBLE) == 3.0
    assert convert(yaml.safe_load("[a, b]"), T.STRING_ARRAY) == ["a", "b"]
    for value, kind in (("x", T.DOUBLE), (2.5, T.INTEGER), (True, T.STRING), (1, T.BOOL), ("a", T.STRING_ARRAY)):
        with pytest.raises(ValueError):
            convert(value, kind)


@pytest.mark.ros
@pytest.mark.parametrize("node", sorted(PARAMETERS))
def test_use_sim_time_is_refused_while_running(live, node):
    """rclpy would take a new use_sim_time, and the stack's one timeline would split (a goal
    never finished, a recorder kept wall-clock log times): every node refuses it."""
    before = live.get(node, "use_sim_time")
    ok, reason = live.set(node, "use_sim_time", not before)
    assert not ok and "fixed at start-up" in reason, (ok, reason)
    assert live.get(node, "use_sim_time") == before

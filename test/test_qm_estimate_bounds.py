"""q/m estimates without bounds (issue 23, item 4): /robots/charge_to_mass_estimate = 1e308 gave
T = 4e-308 s and 10 replans, 1e-9 a goal that never ended. Estimates outside
``charge_to_mass_estimate_band`` around the configured q/m are refused with a warning naming the
value, and an estimate expires ``charge_to_mass_estimate_timeout`` after its last message."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from helpers import ready_stack, stack_config, wait_until
from microdubins_ros.core.units import NS_PER_S as S

TIMEOUT = 20.0  # s (sim) charge_to_mass_estimate_timeout of the stack (1 s wall at 20x)


# -- ROS-free ----------------------------------------------------------------------------------
def test_the_band_refuses_implausible_values_and_names_them():
    from microdubins_ros.core.charge_to_mass_estimate import ChargeToMassEstimate
    est = ChargeToMassEstimate(np.array([1.0, 100.0]))
    assert est.offer(np.array([1.2, math.nan]), 0, 5.0, ["a", "b"]) is None  # NaN: "none yet", no warning
    assert est.current(0, 5.0, 10.0).tolist() == [1.2, 100.0]
    said = est.offer(np.array([1e308, 1e-9]), 0, 5.0, ["a", "b"])
    assert said is not None and "a 1e+308 C/kg" in said and "b 1e-09 C/kg" in said and "accepted 20 to 500" in said
    assert est.current(0, 5.0, 10.0).tolist() == [1.0, 100.0]
    for bad in (math.inf, -1.0, 0.0, 5.01):
        assert est.offer(np.array([bad, 100.0]), 0, 5.0, ["a", "b"]) is not None
        assert est.current(0, 5.0, 10.0)[0] == 1.0
    est.offer(np.array([5.0, 20.0]), 0, 5.0, ["a", "b"])  # the band's edges are in
    assert est.current(0, 5.0, 10.0).tolist() == [5.0, 20.0]


def test_an_estimate_expires_after_the_timeout():
    from microdubins_ros.core.charge_to_mass_estimate import ChargeToMassEstimate
    est = ChargeToMassEstimate(np.array([1.0]))
    est.offer(np.array([1.5]), 100 * S, 5.0, ["a"])
    assert est.current(110 * S, 5.0, 10.0).tolist() == [1.5]
    assert est.current(110 * S + 1, 5.0, 10.0).tolist() == [1.0]
    assert est.current(50 * S, 5.0, 10.0).tolist() == [1.0]  # the clock went back (a new sim run)


# -- the stack ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    cfg = stack_config(planner={"charge_to_mass_estimate_timeout": TIMEOUT})
    with ready_stack(cfg, tmp_path_factory.mktemp("qm"), "qm_client") as (st, client):
        yield st, client


class Estimates:
    """Publishes one q/m estimate every 50 ms (wall) on a thread, as the tracker bridge would."""

    def __init__(self, client, value: float) -> None:
        from std_msgs.msg import Float64MultiArray

        from microdubins_ros.nodes import qos
        self.pub = client.node.create_publisher(Float64MultiArray, "/robots/charge_to_mass_estimate", qos.STATE)
        self.msg = Float64MultiArray(data=[value])
        self.client, self.stop, self.last_ns = client, threading.Event(), 0
        assert wait_until(lambda: self.pub.get_subscription_count() > 0, 20.0)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        time.sleep(1.0)  # the planner's side of the match settled, and copies out before the goal

    def _run(self) -> None:
        while not self.stop.is_set():
            self.pub.publish(self.msg)
            self.last_ns = self.client.node.get_clock().now().nanoseconds
            time.sleep(0.05)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.client.node.destroy_publisher(self.pub)


def configured_T(client, goal: tuple[float, float]) -> float:
    """T of the goal from the robot's current (rest) pose with the configured q/m = 1, R = 1, |B| = 1, p = 3."""
    from microdubins_ros.core.execution import Request, plan_request
    from microdubins_ros.core.model import alpha_from_yaw
    poses = client.poses
    start = np.array([[*poses.xy[0], float(alpha_from_yaw(poses.yaw[0]))]])
    return plan_request(Request("goal", (0,), goal, "g"), start, np.ones(1), np.ones(1), 3, 1.0).T


def goal_near(client) -> tuple[float, float]:
    x, y = client.poses.xy[0]
    return float(x + 2.0), float(y + 1.5)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("value", [1e308, 1e-9])
def test_an_estimate_outside_the_band_is_refused_and_the_configured_qm_planned(stack, value):
    st, client = stack
    pub = Estimates(client, value)
    try:
        assert wait_until(lambda: f"refused for robot1 {value:.6g} C/kg" in st.log(), 20.0), st.log()[-3000:]
        goal = goal_near(client)
        expected = configured_T(client, goal)
        gid = client.send_goal(*goal)
        executing = client.verdict(gid, 30.0, ("executing", "failed"))
        verdict = client.verdict(gid, 60.0)
    finally:
        pub.close()
    assert executing is not None and executing["state"] == "executing", (executing, st.log()[-3000:])
    assert "charge_to_mass" not in executing and float(executing["T"]) == pytest.approx(expected, rel=1e-6), \
        (expected, executing)
    assert verdict is not None and verdict["state"] == "arrived", (verdict, st.log()[-3000:])


@pytest.mark.ros
@pytest.mark.slow
def test_an_estimate_that_stops_being_published_expires(stack):
    st, client = stack
    pub = Estimates(client, 1.25)
    try:
        goal = goal_near(client)
        expected = configured_T(client, goal)
        gid = client.send_goal(*goal)
        executing = client.verdict(gid, 30.0, ("executing", "failed"))
    finally:
        pub.close()
    assert executing is not None and executing["state"] == "executing", (executing, st.log()[-3000:])
    assert executing["charge_to_mass"] == "1.25" and float(executing["T"]) == pytest.approx(expected / 1.25, rel=1e-6)
    assert client.verdict(gid, 120.0) is not None  # whatever it was (planned with a wrong q/m): over
    assert wait_until(lambda: client.node.get_clock().now().nanoseconds > pub.last_ns + int((TIMEOUT + 1) * S), 30.0)
    goal = goal_near(client)
    expected = configured_T(client, goal)
    gid = client.send_goal(*goal)
    executing = client.verdict(gid, 30.0, ("executing", "failed"))
    assert executing is not None and "charge_to_mass" not in executing, executing
    assert float(executing["T"]) == pytest.approx(expected, rel=1e-6), (expected, executing)
    verdict = client.verdict(gid, 60.0)
    assert verdict is not None and verdict["state"] == "arrived", (verdict, st.log()[-3000:])

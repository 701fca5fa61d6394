"""Faults against one running stack (issue items 1-6): hostile field commands and goals, a planner
killed mid-plan (the field goes off when nobody is in charge of it), a second stack on the domain.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import MagneticField

from helpers import PYTHON, ROOT, ready_stack, ros_env, stack_config, wait_until
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.messages import stamp_ns
from microdubins_ros.nodes.runner import DUPLICATE_WINDOW_MAX

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """(stack, client, /field publisher, start time) of a stack whose planner respawns; sim time
    runs 4× wall time so that a long plan is still running when the planner is killed."""
    cfg = stack_config(simulator={"real_time_factor": 4.0}, planner={"command_lead_time": 0.3},
                       nodes={"planner": {"respawn": True, "respawn_delay": 0.2}})
    with ready_stack(cfg, tmp_path_factory.mktemp("faults")) as (stack, client):
        field = client.node.create_publisher(MagneticField, "/field", qos.FIELD)
        assert wait_until(lambda: field.get_subscription_count() > 0, 10)
        yield stack, client, field, time.monotonic()


def command(field, bz: float, stamp_ns_: int = 0) -> None:
    msg = MagneticField()
    msg.magnetic_field.z = bz
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns_, 1_000_000_000)
    field.publish(msg)


def arrives(client, x: float, y: float, timeout: float = 40.0) -> dict:
    verdict = client.verdict(client.send_goal(x, y), timeout)
    assert verdict is not None and verdict["state"] == "arrived", verdict
    return verdict


def arrives_once_heard(client, x: float, y: float, timeout: float = 40.0) -> dict:
    """``arrives`` for a planner that has just (re)started: a goal published before its
    subscription matched is lost (volatile QoS), so it is sent again until the planner reports it."""
    deadline = time.monotonic() + timeout
    while True:
        gid = client.send_goal(x, y)
        if client.wait_for(lambda gid=gid: any(d.get("goal_id") == gid for d in client.diagnostics), 3.0):
            break
        assert time.monotonic() < deadline, f"no planner reported goal {gid}"
    verdict = client.verdict(gid, max(1.0, deadline - time.monotonic()))
    assert verdict is not None and verdict["state"] == "arrived", verdict
    return verdict


def test_item1_any_finite_field_leaves_the_state_finite_and_goals_served(live):
    stack, client, field, _ = live
    # sent until heard: this writer's first samples are lost while the simulator's side of the match settles
    assert wait_until(lambda: command(field, 1e308) or "is above max_field" in stack.log(), 10, 0.3), stack.log()
    n = len(client.applied)
    command(field, 999.0)  # accepted (max_field 1000 T): ~1000 rad/s for a moment
    assert client.wait_for(lambda: len(client.applied) > n, 10)
    t = client.poses.stamp_ns
    assert client.wait_for(lambda: client.poses.stamp_ns > t + 200_000_000, 10)
    command(field, 0.0)
    assert client.wait_for(lambda: client.applied[-1][1] == 0.0, 10)
    assert np.all(np.isfinite(client.poses.xy)) and np.all(np.isfinite(client.poses.yaw))
    x, y = client.poses.xy[0]
    verdict = arrives(client, x + 2.0, y + 1.0)
    assert float(verdict["final_error"]) < 1e-6


@pytest.mark.parametrize("goal, says", [((-1.7e308, 1.7e308), "goal is more than 1.8e+308 m away"),
                                        ((1e308, 0.0), "goal is 1e+308 m away")])
def test_item2_absurd_goals_fail_with_a_readable_reason(live, goal, says):
    stack, client, _, _ = live
    verdict = client.verdict(client.send_goal(*goal), 20)
    assert verdict is not None and verdict["state"] == "failed", verdict
    assert says in verdict["reason"] and "beyond reach" in verdict["reason"], verdict
    assert "internal error" not in stack.log() and "Warning" not in stack.log()


def test_item3_a_goal_within_tolerance_arrives_with_no_motion(live):
    _, client, _, _ = live
    before = client.poses
    n = len(client.applied)
    verdict = arrives(client, before.xy[0, 0] + 2.4e-9, before.xy[0, 1])
    assert float(verdict["T"]) == 0.0 and verdict["switches"] == "0"
    assert all(bz == 0.0 for _, bz in client.applied[n:])  # the field never came on
    assert np.array_equal(client.poses.xy, before.xy)


def test_item4_a_negative_stamp_is_applied_with_a_warning(live):
    stack, client, field, _ = live
    command(field, 0.0, -5 * 1_000_000_000)
    assert wait_until(lambda: "negative stamp (-5.000000000 s): applied now" in stack.log(), 10), stack.log()


@pytest.mark.slow
def test_item6_a_second_stack_on_the_domain_refuses_and_the_first_keeps_its_clock(live, tmp_path):
    stack, client, _, started = live
    # the first stack's nodes are past their duplicate watch (at most DUPLICATE_WINDOW_MAX)
    wait_until(lambda: time.monotonic() - started > DUPLICATE_WINDOW_MAX + 0.5, DUPLICATE_WINDOW_MAX + 1)
    clock: list[int] = []
    listening = [True]
    # Not destroyed afterwards: destroying a subscription while the client's executor spins in its
    # own thread once left that executor deaf to everything (the next test heard no diagnostics).
    client.node.create_subscription(Clock, "/clock", lambda m: listening[0] and clock.append(stamp_ns(m.clock)),
                                    qos.CLOCK)
    try:
        second = subprocess.run([PYTHON, "-m", "microdubins_ros.cli", "launch", str(stack.config_path)],
                                capture_output=True, text=True, timeout=60, env=ros_env(), cwd=ROOT)
        n = len(clock)
        assert client.wait_for(lambda: len(clock) > n + 20, 10)
    finally:
        listening[0] = False
    assert second.returncode == 2, second.stdout + second.stderr
    assert "another node named /simulator is already running" in second.stdout or \
        "another node named /planner is already running" in second.stdout, second.stdout
    assert "Traceback" not in second.stdout + second.stderr
    # The second simulator publishes no clock until DISCOVERY_WAIT has passed, but Fast DDS can take
    # a second or two to discover a running participant (77 backward jumps were seen once; the
    # issue saw 107 in 4 s of two stacks running on): the first stack's clock may go back only
    # while the second is still starting, never once it has refused.
    assert all(b >= a for a, b in zip(clock[n:], clock[n + 1:], strict=False))


@pytest.mark.slow
def test_item5_planner_killed_mid_plan_field_off_after_the_lease_then_aborted_and_served(live):
    stack, client, _, _ = live
    x, y = client.poses.xy[0]
    goal = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "goal", f"{x + 9.0}", f"{y + 3.0}",
                             "--wait", "--timeout", "40"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ros_env(), cwd=ROOT)
    try:
        executing = client.wait_for(lambda: next((d for d in reversed(client.diagnostics)
                                                  if d.get("state") == "executing"
                                                  and abs(float(d.get("goal_x", "nan")) - x - 9.0) < 1e-6), None), 30)
        assert executing, stack.log()
        now = client.node.get_clock().now().nanoseconds
        assert float(executing["t_end"]) * 1e9 - now > 8e9  # ≥ 2 s of wall time still to go
        wait_until(lambda: any(bz != 0.0 for _, bz in client.applied[-3:]), 10)
        os.kill(stack.node_pid("planner"), signal.SIGKILL)
        killed = time.monotonic()
        # the simulator's 0.5 s lease runs out: field 0 (1 s when idle; a loaded machine's DDS
        # threads may notice later, which the 1.5 s allow)
        assert wait_until(lambda: client.applied[-1][1] == 0.0 and "a /field publisher went away" in stack.log(),
                          10), (client.applied[-3:], stack.log()[-2000:])
        off_after = time.monotonic() - killed
        assert off_after < 1.5, off_after
        wait_until(lambda: False, 0.2)     # poses from before the off are in
        at_rest = client.poses
        assert client.wait_for(lambda: client.poses.stamp_ns > at_rest.stamp_ns + 2 * 10**9, 5)   # 0.5 s wall
        assert np.array_equal(client.poses.xy, at_rest.xy)
        out, err = goal.communicate(timeout=40)
    finally:
        if goal.poll() is None:
            goal.kill()
            goal.wait()
    assert goal.returncode == 1, (out, err, stack.log()[-3000:])
    assert '"state": "aborted"' in out and "planner process stopped" in out, (out, err, stack.log()[-3000:])
    x, y = client.poses.xy[0]
    assert float(arrives_once_heard(client, x - 2.0, y + 2.0)["final_error"]) < 1e-6  # the respawned planner serves
    assert "Traceback" not in stack.log()

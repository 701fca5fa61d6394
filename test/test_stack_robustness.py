"""Preemption, cancel, reset, bad goals and goal floods against one running stack."""
import math
import time

import numpy as np
import pytest

from helpers import alive, ready_stack, rss_kib, stack_config
from microdubins_ros.core.units import NS_PER_S, to_ns, to_seconds
from microdubins_ros.nodes.client import SetBool

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """One stack and client for the whole module (the tests run one after another on it)."""
    cfg = stack_config(simulator={"real_time_factor": 10.0})
    with ready_stack(cfg, tmp_path_factory.mktemp("robust"), "test_robust") as stack_and_client:
        # the /pause client found and settled now: a later pause lands within a second
        assert stack_and_client[1].call("/pause", SetBool, data=False).success
        yield stack_and_client


@pytest.fixture(scope="module")
def stack(running):
    return running[0]


@pytest.fixture(scope="module")
def client(running):
    return running[1]


def state_of(client, gid, state, timeout=20):
    return client.verdict(gid, timeout, states=(state,))


def t_ns(verdict, key):
    """A verdict's time ``key`` ("t_start", "t_end") in integer nanoseconds."""
    return to_ns(float(verdict[key]))


def position_after(client, verdict):
    """The robot's position from the first /robots/poses after the verdict's t_end."""
    t_end = t_ns(verdict, "t_end")
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    return client.poses.xy[0]


def still_over(client, sim_ns):
    """Robot positions now and once the sim clock has run ``sim_ns`` further."""
    a = client.poses
    assert client.wait_for(lambda: client.poses.stamp_ns >= a.stamp_ns + sim_ns, 10)
    return a.xy.copy(), client.poses.xy.copy()


def frozen_clock(client, timeout=5):
    """After /pause: the stamp of two successive /robots/poses that carry the same stamp, i.e.
    sim time has stopped and no pose from before the pause is still on its way."""
    deadline = time.monotonic() + timeout
    last = client.poses
    while time.monotonic() < deadline:
        new = client.wait_for(lambda last=last: client.poses is not last and client.poses, deadline - time.monotonic())
        if new is not None and new.stamp_ns == last.stamp_ns:
            return new.stamp_ns
        last = new or last
    raise AssertionError("the sim clock did not stop after /pause")


def test_nan_and_unreachable_goals_are_reported_and_the_node_keeps_serving(stack, client):
    planner = stack.node_pid("planner")
    bad = client.send_goal(math.nan, 4.0)
    v = client.verdict(bad, 10)
    assert v is not None and v["state"] == "failed" and "finite" in v["reason"], v
    far = client.send_goal(1000.0, 0.0)  # out of reach with p = 3
    v = client.verdict(far, 10)
    assert v is not None and v["state"] == "failed" and "reach" in v["reason"], v
    wrong = client.send_goal(1.0, 1.0, frame_id="odom")
    v = client.verdict(wrong, 10)
    assert v is not None and v["state"] == "failed" and "frame" in v["reason"], v
    ok = client.send_goal(2.0, 3.0)
    v = client.verdict(ok, 30)
    assert v is not None and v["state"] == "arrived", v
    assert math.hypot(*(position_after(client, v) - [2.0, 3.0])) < 1e-6
    assert stack.node_pid("planner") == planner and alive(planner)


def test_clicked_point_is_a_goal_for_the_active_robot(stack, client):
    gid = client.send_point(-1.5, 2.5)
    v = client.verdict(gid, 30)
    assert v is not None and v["state"] == "arrived" and v["robot"] == "robot1", v
    assert math.hypot(*(position_after(client, v) - [-1.5, 2.5])) < 1e-6


def test_new_goal_preempts_the_running_one(stack, client):
    a = client.send_goal(4.0, -4.0)  # far (T > 9 s from any heading at the previous goal):
    va = state_of(client, a, "executing")  # a loaded machine may pause it seconds late
    assert va is not None
    # let it run a bit (sim time), then preempt
    t_a_start = t_ns(va, "t_start")
    assert client.wait_for(lambda: client.poses.stamp_ns > t_a_start + 1 * NS_PER_S, 10)
    # freeze sim time so that the preemption lands mid-plan however loaded the machine is
    assert client.call("/pause", SetBool, data=True).success
    assert frozen_clock(client) < t_ns(va, "t_end")
    b = client.send_goal(3.0, -2.0)
    assert state_of(client, b, "executing") is not None
    assert client.call("/pause", SetBool, data=False).success
    vb = client.verdict(b, 30)
    assert vb is not None and vb["state"] == "arrived", vb
    assert client.verdict(a, 0.1, states=("arrived",)) is None  # A never completed
    t_b_start, t_b_end = t_ns(vb, "t_start"), t_ns(vb, "t_end")
    assert t_b_start < t_ns(va, "t_end")
    assert client.wait_for(lambda: client.poses.stamp_ns > t_b_end, 5)
    assert math.hypot(*(client.poses.xy[0] - [3.0, -2.0])) < 1e-6
    # no command of A took effect after B started: exactly B's switches, then off at B's end
    assert client.wait_for(lambda: (t_b_end, 0.0) in client.applied, 5)   # the echoes' own queue
    after = [(t, bz) for t, bz in client.applied if t >= t_b_start]
    assert len(after) == int(vb["switches"]) + 2 and after[-1] == (t_b_end, 0.0)
    assert abs(to_seconds(t_b_end - t_b_start) - float(vb["T"])) < 1e-6


def test_cancel_turns_the_field_off_and_drops_pending_commands(stack, client):
    g = client.send_goal(-3.0, -3.0)
    v = state_of(client, g, "executing")
    assert v is not None
    t_start, t_end = t_ns(v, "t_start"), t_ns(v, "t_end")
    assert client.wait_for(lambda: client.poses.stamp_ns > t_start + NS_PER_S, 10)
    assert client.call("/pause", SetBool, data=True).success  # cancel mid-plan, even under load
    assert frozen_clock(client) < t_end
    resp = client.call("/cancel")
    assert resp is not None and resp.success
    assert client.call("/pause", SetBool, data=False).success
    assert client.verdict(g, 5, states=("cancelled",)) is not None
    # wait (in sim time) past the cancelled plan's end: the robot stays where it stopped
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end + NS_PER_S, 10)
    a, b = still_over(client, 3 * NS_PER_S)
    assert np.array_equal(a, b)
    assert math.hypot(*(b[0] - [-3.0, -3.0])) > 0.1
    after = [(t, bz) for t, bz in client.applied if t > t_start]
    off = next(k for k, (_, bz) in enumerate(after) if bz == 0.0)  # the cancel
    assert after[off][0] < t_end
    assert all(bz == 0.0 for _, bz in after[off:])  # none of the plan's pending commands ran


def test_pause_and_reset(stack, client):
    g = client.send_goal(3.0, 3.0)
    assert state_of(client, g, "executing") is not None
    assert client.call("/pause", SetBool, data=True).success
    t_paused = frozen_clock(client)
    a = client.poses.xy.copy()
    time.sleep(0.3)  # the behaviour under test: wall time passes while paused...
    b = client.poses.xy.copy()
    assert client.poses.stamp_ns == t_paused and np.array_equal(a, b)  # ...clock and robots frozen
    assert client.call("/pause", SetBool, data=False).success
    assert client.wait_for(lambda: client.poses.stamp_ns > t_paused, 5)
    assert client.call("/cancel").success  # first, or the closed loop replans after the reset
    resp = client.call("/reset")
    assert resp is not None and resp.success
    assert client.wait_for(lambda: np.allclose(client.poses.xy[0], [0.0, 0.0], atol=1e-12), 5)
    assert abs(client.poses.yaw[0] + math.pi / 2) < 1e-12
    t = client.poses.stamp_ns
    assert client.wait_for(lambda: client.poses.stamp_ns > t + 2 * NS_PER_S, 5)
    assert np.allclose(client.poses.xy[0], [0.0, 0.0], atol=1e-12)  # no stale command moved it


def test_goal_flood_latest_wins_with_flat_memory(stack, client):
    planner = stack.node_pid("planner")
    warm = client.send_goal(1.0, 2.0)
    assert client.verdict(warm, 30) is not None
    rss0 = rss_kib(planner)
    rng = np.random.default_rng(7)
    goals = rng.uniform(-5, 5, (1000, 2))
    goals[-1] = (-2.0, 3.5)
    t0 = time.monotonic()
    ids = []
    for k, (x, y) in enumerate(goals):  # paced over one second (the sleep is the flood's pacing)
        ids.append(client.send_goal(float(x), float(y)))
        ahead = t0 + k / 1000 - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    assert time.monotonic() - t0 < 10.0  # 1 s when the machine is idle; slack for shared CI cores
    v = client.verdict(ids[-1], 30)
    assert v is not None and v["state"] == "arrived", v
    t_end = t_ns(v, "t_end")
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    assert math.hypot(*(client.poses.xy[0] - [-2.0, 3.5])) < 1e-6
    arrived = {d["goal_id"] for d in client.diagnostics if d.get("state") == "arrived"}
    # latest wins: an earlier goal arrives only if its plan ended before a newer one replaced it
    assert len(arrived & set(ids[:-1])) <= 10, sorted(arrived & set(ids[:-1]))
    planned = {d["goal_id"] for d in client.diagnostics if d.get("state") == "executing"} & set(ids)
    assert len(planned) < 1000  # floods coalesce: most goals were never planned
    rss1 = rss_kib(planner)
    assert rss1 - rss0 < 8 * 1024, (rss0, rss1)  # < 8 MiB growth
    print(f"planner RSS {rss0} KiB -> {rss1} KiB; {len(planned)} of 1000 goals planned")

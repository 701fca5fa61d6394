"""Issue 23, items 3 and 5 against one running stack: a measured pose stamped far from the clock
never wedges the planner (/cancel and /reset return it to idle, the next goal arrives), and every
goal gets exactly one final verdict (a flood of goals; ``goal --wait`` preempted by a newer goal).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from geometry_msgs.msg import PointStamped, Pose, PoseArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from helpers import PYTHON, ROOT, Stack, ros_env, stack_config, wait_ready, wait_until
from microdubins_ros.commands.verdict import EXIT_PREEMPTED
from microdubins_ros.core.goal_record import TERMINAL_STATES
from microdubins_ros.core.units import NS_PER_S
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.client import StackClient

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """One stack, sim time 5× wall time (a plan of a few metres runs for a second or two of wall
    time); the simulator respawns (a restart is one of the cases)."""
    cfg = stack_config(simulator={"real_time_factor": 5.0},
                       nodes={"simulator": {"respawn": True, "respawn_delay": 0.2}})
    with Stack(cfg, tmp_path_factory.mktemp("verdicts")) as st:
        wait_ready(st)
        yield st


@contextmanager
def client(stack: Stack, name: str) -> Iterator[StackClient]:
    """A client of its own per test: one that heard a hostile pose keeps it as its latest."""
    with StackClient(name) as c:
        assert c.wait_ready(30), stack.log()[-3000:]
        yield c


def arrives(c: StackClient, stack: Stack, dx: float = 1.5, dy: float = 1.0, timeout: float = 60.0) -> dict:
    x, y = c.poses.xy[0]
    verdict = c.verdict(c.send_goal(float(x) + dx, float(y) + dy), timeout)
    assert verdict is not None and verdict["state"] == "arrived", (verdict, stack.log()[-3000:])
    assert float(verdict["final_error"]) < 1e-6, verdict
    return verdict


def hostile_poses(c: StackClient, stack: Stack, stamp_ns: int) -> None:
    """PoseArrays on /robots/poses (one robot, as the stack has) stamped ``stamp_ns``, a few a second
    (as a replayed bag would) until the planner's warning names the stamp (at most one per 5 s)."""
    pub = c.node.create_publisher(PoseArray, "/robots/poses", qos.STATE)
    assert wait_until(lambda: pub.get_subscription_count() >= 2, 10)  # the planner (and this client)
    msg = PoseArray()
    msg.header.frame_id = "map"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS_PER_S)
    pose = Pose()
    pose.position.x, pose.orientation.w = 3.0, 1.0
    msg.poses.append(pose)
    warning = f"measured poses refused: stamp {stamp_ns / NS_PER_S:.9f} s"

    def published_until_refused() -> bool:
        pub.publish(msg)
        return warning in stack.log()
    wait_until(published_until_refused, 15, interval=0.2)  # (the old planner says nothing)
    assert c.wait_delivered(pub, 5.0)
    c.node.destroy_publisher(pub)


@pytest.mark.parametrize("stamp, service", [("int32 max", "/cancel"), ("1000 s ahead", "/reset"),
                                            ("5 s before 0", "/cancel")])
def test_item3_a_pose_stamped_far_from_the_clock_is_refused_and_goals_still_arrive(stack, stamp, service):
    with client(stack, "hostile") as c:
        now = c.node.get_clock().now().nanoseconds
        t = {"int32 max": (2**31 - 1) * NS_PER_S, "1000 s ahead": now + 1000 * NS_PER_S,
             "5 s before 0": -5 * NS_PER_S}[stamp]
        hostile_poses(c, stack, t)
        assert c.call(service).success
    with client(stack, "after_hostile") as c:  # a client that never heard the hostile poses
        arrives(c, stack)  # before the fix: `executing` for ever (its plan is placed after the stamp)
    assert f"measured poses refused: stamp {t / NS_PER_S:.9f} s" in stack.log(), stack.log()[-3000:]
    assert "negative stamp" not in stack.log() and "Traceback" not in stack.log()


def test_item3_reset_ends_the_executing_goal_and_the_next_goal_arrives(stack):
    with client(stack, "resetter") as c:
        assert c.call("/reset").success   # the client found and settled: the next reset lands mid-plan
        assert c.wait_for(lambda: c.poses is not None and abs(c.poses.xy[0]).max() < 1e-12, 10)
        x, y = c.poses.xy[0]
        gid = c.send_goal(float(x) + 4.0, float(y) + 4.0)  # T ~ 8 s sim: still executing when reset
        assert c.verdict(gid, 30, states=("executing",)), stack.log()[-3000:]
        assert c.call("/reset").success
        verdict = c.verdict(gid, 20)
        assert verdict is not None and verdict["state"] == "cancelled" and "reset" in verdict["reason"], verdict
        assert c.wait_for(lambda: c.poses is not None and abs(c.poses.xy[0]).max() < 1e-12, 10)  # at the start
        arrives(c, stack)


def test_item3_the_clock_of_a_restarted_simulator_is_followed(stack):
    """SIGKILL of the simulator (respawned: its clock starts again at 1 s): the goal that was executing
    is ``aborted`` naming the clock, and the next goal arrives.  Before the fix every pose of the new
    simulator was older than the last measured one: the planner measured nothing until the new clock
    had passed the old one (here ~5 s of wall time; after an hour's run, an hour), then replanned the
    void goal."""
    with client(stack, "before_restart") as c:
        assert c.wait_for(lambda: c.poses.stamp_ns > 15 * NS_PER_S, 30)  # far ahead of a new clock's 1 s
        x, y = c.poses.xy[0]
        gid = c.send_goal(float(x) + 4.0, float(y) + 4.0)
        assert c.verdict(gid, 30, states=("executing",)), stack.log()[-3000:]
        os.kill(stack.node_pid("simulator"), signal.SIGKILL)
        verdict = c.verdict(gid, 40)
        assert verdict is not None and verdict["state"] == "aborted", (verdict, stack.log()[-3000:])
        assert "the clock went back" in verdict["reason"], verdict
    with client(stack, "after_restart") as c:  # (the first client keeps the old, later stamps as its latest)
        # the new simulator settled (its clock started at 1 s) before the goal
        assert c.wait_for(lambda: c.poses is not None and c.poses.stamp_ns > 3 * NS_PER_S, 30)
        log_mark = len(stack.log())
        x, y = c.poses.xy[0]
        verdict = c.verdict(c.send_goal(float(x) + 1.5, float(y) + 1.0), 60)
        assert verdict is not None and verdict["state"] in ("arrived", "failed"), (verdict, stack.log()[-3000:])
        if verdict["state"] == "failed":
            # Seen about once in six runs: the fresh simulator process applied the first command of
            # its first plan late (it says "ms late: applied now"; 0.04-0.8 s of sim time, its clock
            # having run ahead while the process was still warming up), and the open-loop plan
            # missed: an honest verdict. The clock was followed all the same: the next goal arrives.
            assert "late: applied now" in stack.log()[log_mark:], (verdict, stack.log()[-3000:])
            arrives(c, stack)


def test_item5_a_flood_of_goals_gives_every_goal_one_final_verdict(stack):
    n = 200
    with client(stack, "flooder") as c:
        pub = c.node.create_publisher(PointStamped, "/robot1/goal", QoSProfile(
            depth=n, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST))  # a writer that keeps them all: nothing lost before the planner
        assert wait_until(lambda: pub.get_subscription_count() > 0, 10)
        x, y = c.poses.xy[0]

        def goal(k: int) -> str:
            msg = PointStamped()
            msg.header.frame_id = "map"
            stamp = c._stamp()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)
            msg.point.x, msg.point.y = float(x) + 1.5 + 0.002 * k, float(y) + 1.0
            pub.publish(msg)
            return f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
        # a new writer's first samples are lost while the planner's side of the match settles:
        # one goal at a time until the planner answers one, then the flood
        warm: set[str] = set()
        assert wait_until(lambda: (warm.add(goal(0)), any(d.get("goal_id") in warm for d in list(c.diagnostics)))[1],
                          20, 0.5), "the planner heard no goal"
        first = len(c.diagnostics)
        ids = [goal(k) for k in range(n)]  # as fast as one publisher goes (well under 1 s)
        assert c.wait_delivered(pub, 10.0)
        last = c.verdict(ids[-1], 60)
        assert last is not None and last["state"] == "arrived", (last, stack.log()[-3000:])

        def finals() -> dict[str, list[dict]]:
            """Each goal's distinct final statuses (the 1 Hz status repeats the current one unchanged)."""
            got: dict[str, dict[str, dict]] = {gid: {} for gid in ids}
            for d in c.diagnostics[first:]:
                if d.get("goal_id") in got and d.get("state") in TERMINAL_STATES:
                    got[d["goal_id"]][json.dumps(d, sort_keys=True)] = d
            return {gid: list(v.values()) for gid, v in got.items()}
        assert c.wait_for(lambda: all(finals().values()), 10), \
            [gid for gid, v in finals().items() if not v][:5]
        got = finals()
        assert all(len(v) == 1 for v in got.values()), [v for v in got.values() if len(v) != 1][:3]
        for gid in ids[:-1]:
            v = got[gid][0]
            assert v["state"] == "preempted" and v["preempted_by"] in ids and v["preempted_by"] > gid, v


def test_item5_goal_wait_preempted_by_a_newer_goal_exits_with_its_own_status(stack):
    with client(stack, "preempter") as c:
        x, y = c.poses.xy[0]
        gx, gy = float(x) + 4.0, float(y) + 4.0
        first = len(c.diagnostics)
        proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "goal", repr(gx), repr(gy), "--wait",
                                 "--timeout", "30"], env=ros_env(), cwd=str(ROOT), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            mine = c.wait_for(lambda: next((d["goal_id"] for d in c.diagnostics[first:]
                                            if d.get("goal_x") == f"{gx:.9g}"), None), 30)
            assert mine, stack.log()[-3000:]
            sec, nsec = map(int, mine.split("."))  # goal ids are stamps: two clients in one clock tick share one
            assert c.wait_for(lambda: c.node.get_clock().now().nanoseconds > sec * NS_PER_S + nsec, 10)
            newer = c.send_goal(float(x) + 1.0, float(y) + 1.5)
            out, err = proc.communicate(timeout=40)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == EXIT_PREEMPTED, (proc.returncode, out, err)
        verdict = json.loads(out)
        assert verdict["state"] == "preempted" and verdict["goal_id"] == mine and verdict["preempted_by"] == newer
        assert f"was preempted by goal {newer}" in err and "Traceback" not in err
        final = c.verdict(newer, 60)
        assert final is not None and final["state"] == "arrived", (json.dumps(final), stack.log()[-3000:])

"""Goals into bags (issue 22 item 6): the one-shot goal publishers offer their last goal
transient local (depth 1) while they live, the planner's goal subscriptions stay volatile.

One stack for the module (the planner respawns, as in the bundled config). A recorder that
subscribes after the goal went out still records it (the issue's case: ``microdubins goal
--fleet`` against a running recorder gave a bag with 0 messages on ``/robots/goals``), and a
planner respawned while the latched publisher still lives never re-executes its goal.
"""
from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from rclpy.qos import DurabilityPolicy

from helpers import PYTHON, PrivateNode, Processes, Stack, microdubins, stack_config, stop, wait_ready, wait_until
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.core.goal_record import TERMINAL_STATES
from microdubins_ros.nodes.client import StackClient

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with Stack(stack_config(), tmp_path_factory.mktemp("latch")) as st:
        wait_ready(st)
        yield st


def recorder(procs: Processes, bag: Path, node: str, *topics: str) -> Any:
    return procs.start([PYTHON, "-m", "microdubins_ros.cli", "record", "-o", str(bag), "--topics",
                        *topics, "--node-name", node])


def messages(bag: Path) -> dict[str, int]:
    with BagReader(bag) as reader:
        return {name: t.message_count for name, t in reader.topics.items()}


@pytest.mark.slow
def test_goal_fleet_reaches_a_running_recorder_that_subscribes_after_it(stack: Stack, tmp_path: Path) -> None:
    bag = tmp_path / "goals"
    probe = PrivateNode("latch_probe")
    try:
        with Processes() as procs:
            rec = recorder(procs, bag, "goalrec", "/robots/goals")
            ready = probe.spin_until(lambda: any(name == "/goalrec/split_bagfile"
                                                 for name, _ in probe.node.get_service_names_and_types()), 20.0)
            assert ready, stop(rec)
            result = microdubins("goal", "--fleet", "1", "1", timeout=60)
            assert result.returncode == 0, (result, stack.log()[-2000:])
            assert "did not take the goal" not in result.stderr, result.stderr
            status, _, err = stop(rec, signal.SIGINT)
        assert status == 0, err
        assert messages(bag) == {"/robots/goals": 1}, err
    finally:
        probe.close()


@pytest.mark.slow
def test_goal_says_which_running_recorder_did_not_take_it(stack: Stack, tmp_path: Path) -> None:
    """A recorder of other topics never subscribes to the goal's: the tool waits its 6 s for it,
    then says so (the goal itself was delivered: exit status 0)."""
    probe = PrivateNode("latch_probe_other")
    try:
        with Processes() as procs:
            rec = recorder(procs, tmp_path / "other", "otherrec", "/robots/poses")
            ready = probe.spin_until(lambda: any(name == "/otherrec/split_bagfile"
                                                 for name, _ in probe.node.get_service_names_and_types()), 20.0)
            assert ready, stop(rec)
            result = microdubins("goal", "2", "1", timeout=60)
            assert result.returncode == 0, (result, stack.log()[-2000:])
            assert "recorder /otherrec did not take the goal on /goal_pose" in result.stderr, result.stderr
    finally:
        probe.close()


@pytest.mark.slow
def test_late_recorder_records_the_goal_and_a_respawned_planner_ignores_it(stack: Stack, tmp_path: Path) -> None:
    bag = tmp_path / "late"
    with StackClient("latch_client", latched_goals=True) as client, Processes() as procs:
        assert client.wait_ready(30), stack.log()[-2000:]
        gid = client.send_goal(1.5, 1.0)
        assert client.verdict(gid, 30, states=("planning", "executing", *TERMINAL_STATES)), stack.log()[-2000:]
        # a recorder started after the goal: it subscribes transient local and gets the last goal
        rec = recorder(procs, bag, "laterec", "/goal_pose")
        probe = PrivateNode("late_probe")
        try:
            counts = probe.recorder_written("laterec")
            assert probe.spin_until(lambda: counts().get("/goal_pose") == 1, 30.0), stop(rec)
        finally:
            probe.close()
        status, _, err = stop(rec, signal.SIGINT)
        assert status == 0 and messages(bag) == {"/goal_pose": 1}, err
        # the planner respawned while the latched publisher lives: its subscription is volatile
        old = stack.node_pid("planner")
        os.kill(old, signal.SIGKILL)
        new = wait_until(lambda: [p for p in stack.node_pids("microdubins_ros.nodes.planner ") if p != old], 30.0)
        assert new, stack.log()[-2000:]

        def planner_subscription() -> Any:
            return [i for i in client.node.get_subscriptions_info_by_topic("/goal_pose") if i.node_name == "planner"]
        infos = wait_until(planner_subscription, 30.0)
        assert infos and all(i.qos_profile.durability == DurabilityPolicy.VOLATILE for i in infos)
        assert wait_until(lambda: client.goal_pub.get_subscription_count() >= len(
            client.node.get_subscriptions_info_by_topic("/goal_pose")), 30.0)
        seen = len(client.diagnostics)
        # the respawned planner reports at 1 Hz: three statuses after it matched our publisher
        assert client.wait_for(lambda: len(client.diagnostics) >= seen + 3, 30.0), stack.log()[-2000:]
        after = client.diagnostics[seen:]
        assert not [d for d in after if d.get("goal_id") == gid and d.get("state") not in TERMINAL_STATES], after
        assert after[-1].get("state") in ("idle", *TERMINAL_STATES), after[-1]

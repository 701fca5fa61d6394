"""The launcher with real node processes: respawn, fail-stop, and SIGINT with no orphans."""
import os
import signal
import time

import pytest

from helpers import Stack, alive, stack_config, wait_ready, wait_started, wait_until

pytestmark = pytest.mark.ros


@pytest.mark.slow
def test_killed_planner_is_respawned_and_serves_the_next_goal(launch):
    stack, client = launch(stack_config(nodes={"planner": {"respawn": True, "respawn_delay": 0.2}}),
                           client="test_respawn")
    old = stack.node_pid("planner")
    os.kill(old, signal.SIGKILL)
    new = wait_until(lambda: [p for p in stack.node_pids("nodes.planner") if p != old], 10)
    assert new, stack.log()
    assert not alive(old)
    assert "respawning" in stack.log()
    client.diagnostics.clear()
    assert client.wait_for(lambda: client.diagnostics, 15), stack.log()  # the new planner reports
    gid = client.send_goal(2.0, 3.0)
    v = client.verdict(gid, 30)
    assert v is not None and v["state"] == "arrived", (v, stack.log())
    assert stack.proc.poll() is None


def test_a_dead_node_without_respawn_stops_the_rest_and_exits_non_zero(tmp_path):
    cfg = stack_config(nodes={"planner": {"respawn": False}})
    with Stack(cfg, tmp_path) as stack:
        sim, planner = stack.node_pid("simulator"), stack.node_pid("planner")
        wait_started(stack)
        os.kill(sim, signal.SIGKILL)
        assert stack.proc.wait(10) == 1, stack.log()
        assert wait_until(lambda: not alive(planner), 1.0)
        assert "simulator exited" in stack.log()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_or_sigterm_stops_every_child_within_5_s(tmp_path, sig):
    with Stack(stack_config(), tmp_path) as stack:
        pids = [stack.node_pid("simulator"), stack.node_pid("planner")]
        wait_ready(stack)  # nodes up and spinning
        t0 = time.monotonic()
        code = stack.interrupt(timeout=6.0, sig=sig)
        elapsed = time.monotonic() - t0
        assert code == 0, stack.log()
        assert elapsed < 5.0, elapsed
        assert not any(alive(p) for p in pids), stack.log()
        assert "Traceback" not in stack.log(), stack.log()


def test_a_node_ignoring_sigint_is_killed_within_the_stop_timeout(tmp_path):
    stubborn = tmp_path / "stubborn.py"
    stubborn.write_text("import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
                        "print('up', flush=True)\nwhile True: time.sleep(1)\n")
    cfg = stack_config(nodes={"planner": {"enabled": False},
                              "stubborn": {"module": "stubborn", "respawn": False}})
    cfg["launch"]["stop_timeout"] = 2.0
    path = str(tmp_path) + os.pathsep + os.environ.get("PYTHONPATH", "")
    with Stack(cfg, tmp_path, PYTHONPATH=path) as stack:
        assert wait_until(lambda: "[stubborn] up" in stack.log(), 10), stack.log()
        pid = stack.node_pids("stubborn")[0]
        t0 = time.monotonic()
        code = stack.interrupt(timeout=8.0)
        elapsed = time.monotonic() - t0
        assert code == 0 and 1.4 < elapsed < 3.0, elapsed   # SIGKILL at 1.5 s; a second to reap and exit
        assert not alive(pid)
        assert "SIGKILL" in stack.log()


def test_nodes_stop_themselves_when_the_launcher_is_killed(tmp_path):
    with Stack(stack_config(), tmp_path) as stack:
        pids = [stack.node_pid("simulator"), stack.node_pid("planner")]
        wait_ready(stack)
        os.killpg(stack.proc.pid, signal.SIGKILL)  # the launcher's own group: it cannot forward anything
        stack.proc.wait(5)
        assert wait_until(lambda: not any(alive(p) for p in pids), 5.0), [p for p in pids if alive(p)]

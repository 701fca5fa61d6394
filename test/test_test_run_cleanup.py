"""A test run killed from outside leaves nothing running: the stack a test launched is stopped
by the run's reaper whether pytest got Ctrl-C (SIGINT), ``timeout``'s SIGTERM or a SIGKILL."""
from __future__ import annotations

import json
import signal
import subprocess

import pytest

from helpers import PYTHON, ROOT, alive, cmdline, ros_env, wait_until
from reaper import carriers, signal_all

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_killed_test_run_leaves_no_process(tmp_path, sig):
    mark = tmp_path / "mark.json"
    inner = subprocess.Popen([PYTHON, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                              "test/targets/stack_until_killed.py"],
                             env=ros_env(MICRODUBINS_CLEANUP_MARK=str(mark)), cwd=ROOT, start_new_session=True,
                             stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    token = None
    try:
        assert wait_until(mark.exists, 90, 0.1) or inner.poll() is not None, "the inner run never started its stack"
        assert mark.exists(), inner.communicate(timeout=10)[0].decode(errors="replace")[-3000:]
        token = json.loads(mark.read_text())["token"]
        launched = carriers(token)
        names = " ".join(cmdline(p) for p in launched)
        assert len(launched) >= 4, names          # the launcher and its nodes, at least
        assert "microdubins_ros.nodes.planner" in names and "microdubins_ros.nodes.simulator" in names

        inner.send_signal(sig)
        inner.wait(timeout=30)
        # (a process still exiting may no longer show its environment: wait for both)
        gone = wait_until(lambda: not carriers(token) and not any(alive(p) for p in launched), 30, 0.1)
        assert gone, [cmdline(p) for p in carriers(token) + [p for p in launched if alive(p)]]
    finally:
        if inner.poll() is None:
            inner.kill()
            inner.wait()
        if token:                                  # whatever this test's own failure left
            signal_all(carriers(token), signal.SIGKILL)

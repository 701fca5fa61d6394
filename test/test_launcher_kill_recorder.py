"""SIGKILL of the launcher with the recorder enabled (as the demo runs it): no node outlives it.

A SIGKILLed launcher cannot forward a signal; every node watches its parent (nodes/runner.py)
and stops itself.  The recorder then still closes its bag: the folder is a readable bag.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from helpers import PYTHON, ROOT, alive, ros_env, wait_until
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.launch import bundled_config

pytestmark = pytest.mark.ros

STARTED = re.compile(r"\[launch\] started (\w+) \(pid (\d+)\)")


def config_with_recorder(tmp_path: Path, bag: Path) -> Path:
    cfg = yaml.safe_load(bundled_config().read_text())
    cfg["launch"]["nodes"]["recorder"]["enabled"] = True
    cfg["recorder"] = {"ros__parameters": {"output": str(bag), "all": True}}
    path = tmp_path / "launch.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_sigkill_of_the_launcher_leaves_no_node_and_a_closed_bag(tmp_path):
    bag = tmp_path / "bag"
    log = tmp_path / "launch.log"
    with open(log, "wb") as out:
        launcher = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "launch",
                                     str(config_with_recorder(tmp_path, bag))], stdout=out,
                                    stderr=subprocess.STDOUT, env=ros_env(), cwd=ROOT, start_new_session=True)
    pids: dict[str, int] = {}
    try:
        def started() -> bool:
            pids.update((m[1], int(m[2])) for m in STARTED.finditer(log.read_text(errors="replace")))
            return len(pids) == 4  # simulator, planner, visualizer, recorder
        assert wait_until(started, 20), log.read_text()
        # the recorder is up once it subscribed to the simulator's topics (it logs each one)
        assert wait_until(lambda: "[recorder]" in (t := log.read_text()) and "subscribed to /clock" in t, 30), \
            log.read_text()
        os.kill(launcher.pid, signal.SIGKILL)
        launcher.wait(5)
        t0 = time.monotonic()
        assert wait_until(lambda: not any(alive(p) for p in pids.values()), 5.0), \
            {n: p for n, p in pids.items() if alive(p)}
        assert time.monotonic() - t0 < 5.0
    finally:
        for pid in [launcher.pid, *pids.values()]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        launcher.wait(5)
    assert (bag / "metadata.yaml").is_file()  # the recorder closed its bag on the way out
    with BagReader(str(bag)) as reader:
        assert "/clock" in reader.topics  # (messages only if one came before the kill: not asserted)

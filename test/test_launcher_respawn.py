"""The launcher's supervision without ROS (issue 23, items 6 and 10): a node that keeps dying is
respawned at most ``respawn_max`` times in a row with a doubling delay, then the launcher stops;
a module that is not a node exits 2 and is not respawned; a run folder left by a SIGKILLed
launcher is removed by the next one.

The "nodes" are tiny Python modules written into the test's folder (a ``main`` that exits or
sleeps), so no ROS process starts.
"""
from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import yaml

from helpers import PYTHON, ROOT, alive, children_of, ros_env, wait_until
from microdubins_ros.core.run_dir import OWNER_FILE, RUN_DIR_PREFIX, owner_line, remove_stale_run_dirs
from microdubins_ros.launch import Launcher, parse_config

CRASH = "import sys\n\n\ndef main():\n    sys.exit(1)\n\n\nif __name__ == '__main__':\n    main()\n"
SLEEP = "import time\n\n\ndef main():\n    time.sleep(120)\n\n\nif __name__ == '__main__':\n    main()\n"


def node_module(folder: Path, name: str, text: str) -> str:
    (folder / f"{name}.py").write_text(text)
    return name


def test_a_node_that_keeps_dying_is_respawned_five_times_with_a_doubling_delay(tmp_path, monkeypatch):
    """The old launcher respawned it every respawn_delay for ever (26 times in 15 s)."""
    monkeypatch.syspath_prepend(str(tmp_path))
    module = node_module(tmp_path, "crash_node", CRASH)
    cfg = parse_config({"launch": {"respawn_delay": 0.05, "nodes": {"crash": {"module": module, "respawn": True}}}})
    out = io.StringIO()
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    launcher = Launcher(cfg, out=out, env=env)
    t0 = time.monotonic()
    launcher.start()
    result: list[int] = []
    supervisor = threading.Thread(target=lambda: result.append(launcher.run(period=0.01)), daemon=True)
    supervisor.start()
    supervisor.join(30.0)  # the five delays take 1.55 s
    if supervisor.is_alive():  # still respawning: stop it (the old launcher never gave up)
        launcher.request_stop()
        supervisor.join(30.0)
    code = result[0] if result else None
    log = out.getvalue()
    delays = [float(d) for d in re.findall(r"respawning in ([0-9.]+) s", log)]
    assert code == 1, log
    assert delays == [0.05, 0.1, 0.2, 0.4, 0.8], log
    assert "crash exited with status 1 after 5 respawns in a row (respawn_max 5); stopping the others" in log
    assert time.monotonic() - t0 >= sum(delays)
    assert log.count("started crash") == 6


def test_a_stale_run_folder_is_removed_and_a_live_ones_kept(tmp_path):
    gone = subprocess.run([PYTHON, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(gone.stdout)
    folders = {"dead": f"{dead_pid}", "live": owner_line(), "reused": f"{os.getpid()} 1",  # pid reused: other start
               "fresh-no-owner": None, "old-no-owner": None}
    for name, owner in folders.items():
        folder = tmp_path / f"{RUN_DIR_PREFIX}{name}"
        folder.mkdir()
        (folder / "params.yaml").write_text("{}\n")
        if owner is not None:
            (folder / OWNER_FILE).write_text(owner + "\n")
    old = time.time() - 3600
    os.utime(tmp_path / f"{RUN_DIR_PREFIX}old-no-owner", (old, old))
    (tmp_path / "other-folder").mkdir()
    removed = {p.name.removeprefix(RUN_DIR_PREFIX) for p in remove_stale_run_dirs(tmp_path)}
    assert removed == {"dead", "reused", "old-no-owner"}
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {f"{RUN_DIR_PREFIX}live", f"{RUN_DIR_PREFIX}fresh-no-owner", "other-folder"}


def launch(config: Path, tmp: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "launch", str(config)], cwd=ROOT,
                            env=ros_env(TMPDIR=str(tmp), PYTHONPATH=f"{config.parent}{os.pathsep}{ROOT}"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def run_dirs(tmp: Path) -> list[Path]:
    return sorted(tmp.glob(RUN_DIR_PREFIX + "*"))


def test_the_next_launcher_removes_the_folder_a_sigkilled_one_left(tmp_path):
    """The old launcher's TemporaryDirectory stayed in /tmp after a SIGKILL, params.yaml and all."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    module = node_module(tmp_path, "sleep_node", SLEEP)
    config = tmp_path / "launch.yaml"
    config.write_text(yaml.safe_dump({"launch": {"nodes": {"sleeper": {"module": module}}}}))
    procs: list[subprocess.Popen[bytes]] = []
    kids: set[int] = set()
    try:
        first = launch(config, tmp)
        procs.append(first)
        assert wait_until(lambda: [d for d in run_dirs(tmp) if (d / "params.yaml").is_file()]
                          and children_of(first.pid), 30), "no run folder"
        kids.update(children_of(first.pid))
        (stale,) = run_dirs(tmp)
        assert (stale / OWNER_FILE).read_text().split()[0] == str(first.pid)
        os.kill(first.pid, signal.SIGKILL)
        first.wait()
        assert stale.is_dir()  # what a SIGKILL leaves
        second = launch(config, tmp)
        procs.append(second)
        assert wait_until(lambda: not stale.exists() and children_of(second.pid), 30), run_dirs(tmp)
        kids.update(children_of(second.pid))
        (own,) = run_dirs(tmp)
        second.send_signal(signal.SIGINT)
        assert second.wait(30) == 0
        assert not own.exists()  # its own folder goes at a clean exit
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        for pid in kids:  # the SIGKILLed launcher's sleeper does not watch its parent
            if alive(pid):
                os.killpg(pid, signal.SIGKILL)
        assert wait_until(lambda: not any(alive(p) for p in kids), 10)


def test_a_module_that_is_not_a_node_exits_2_and_is_not_respawned(tmp_path):
    """``module: this`` with ``respawn: true``: the old launcher respawned it 26 times in 15 s."""
    config = tmp_path / "launch.yaml"
    config.write_text(yaml.safe_dump({"launch": {"nodes": {"planner": {"module": "this", "respawn": True}}}}))
    out = subprocess.run([PYTHON, "-m", "microdubins_ros.cli", "launch", str(config)], cwd=ROOT, env=ros_env(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    says = [line for line in out.stdout.splitlines() if "is not a node module" in line]
    assert says == ["[planner] [launch] this is not a node module: it ran to its end without starting ROS (rclpy)"]
    assert "respawning" not in out.stdout and out.stdout.count("started planner") == 1, out.stdout

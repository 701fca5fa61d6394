"""Start the whole stack (the launcher and its nodes) as real processes for tests, and stop it.

``Stack`` runs ``python -m microdubins_ros.cli launch CONFIG`` in its own process group with
the run's loopback DDS settings (from conftest), captures its output to a log file, and on
exit stops it with SIGINT, then SIGKILLs the group and any child left behind, so nothing it
started outlives a test, failed or not.
"""
from __future__ import annotations

import copy
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from microdubins_ros.launch import bundled_config

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable


def stack_env(**extra: str) -> dict[str, str]:
    """Environment of a stack process: loopback DDS and the run's private domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def stack_config(robots: list[tuple[str, float, float, float]] | None = None, *,
                simulator: dict[str, Any] | None = None, planner: dict[str, Any] | None = None,
                nodes: dict[str, dict[str, Any]] | None = None, **shared: Any) -> dict[str, Any]:
    """The bundled config, sped up for tests; ``robots`` as (name, x, y, alpha)."""
    cfg = yaml.safe_load(bundled_config().read_text())
    cfg = copy.deepcopy(cfg)
    sim = cfg["simulator"]["ros__parameters"]
    sim.update({"real_time_factor": 20.0, "publish_rate": 100.0})
    cfg["planner"]["ros__parameters"].update({"command_lead_time": 1.0})
    if robots is not None:
        cfg["/**"]["ros__parameters"].update({
            "robot_names": [r[0] for r in robots], "robot_x": [float(r[1]) for r in robots],
            "robot_y": [float(r[2]) for r in robots],
            "robot_yaw": [float(r[3]) - 0.5 * math.pi for r in robots]})
    cfg["/**"]["ros__parameters"].update(shared)
    sim.update(simulator or {})
    cfg["planner"]["ros__parameters"].update(planner or {})
    for name, settings in (nodes or {}).items():
        cfg["launch"]["nodes"].setdefault(name, {}).update(settings)
    return cfg


def children_of(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry))
    return out


def alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def rss_kib(pid: int) -> int:
    """Resident set size of ``pid`` [KiB]."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for {pid}")


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except OSError:
        return ""


class Stack:
    """The launcher and its nodes as processes; a context manager that always cleans up."""

    def __init__(self, config: dict[str, Any], workdir: Path, **env: str) -> None:
        self.env = stack_env(**env)
        self.workdir = Path(workdir)
        self.config_path = self.workdir / "launch.yaml"
        self.config_path.write_text(yaml.safe_dump(config, sort_keys=False))
        self.log_path = self.workdir / "launch.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self._known: set[int] = set()

    def __enter__(self) -> "Stack":
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "launch", str(self.config_path)],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, cwd=ROOT, start_new_session=True)
        return self

    def node_pid(self, module_suffix: str, timeout: float = 10.0) -> int:
        """Pid of the launched node whose command line names ``...nodes.<module_suffix>``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for pid in self.children():
                if f"microdubins_ros.nodes.{module_suffix} " in cmdline(pid) + " ":
                    return pid
            time.sleep(0.05)
        raise AssertionError(f"no {module_suffix} process; log:\n{self.log()}")

    def children(self) -> list[int]:
        """Current child processes of the launcher (remembered for the final cleanup)."""
        kids = children_of(self.proc.pid) if self.proc else []
        self._known.update(kids)
        return kids

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def interrupt(self, timeout: float = 10.0, sig: int = signal.SIGINT) -> int | None:
        """Signal the launcher only (SIGINT as Ctrl-C would); its exit status, or None if still running."""
        self.children()
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def __exit__(self, *exc: object) -> None:
        try:
            if self.proc and self.proc.poll() is None:
                self.children()
                self.interrupt(8.0)
        finally:
            if self.proc:
                if self.proc.poll() is None:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                    self.proc.wait()
                for pid in self._known:  # node groups the launcher failed to stop
                    if alive(pid):
                        try:
                            os.killpg(pid, signal.SIGKILL)
                        except (ProcessLookupError, PermissionError):
                            pass
            self._log.close()

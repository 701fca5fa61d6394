"""What the tests share: child processes with the run's ROS environment, the stack as real
processes, the ``microdubins`` command, message comparison, and the test publisher program.

Every child gets DDS on loopback and the run's private ROS_DOMAIN_ID (set by conftest at
import time, inherited through ``os.environ``). ``Processes`` and ``Stack`` stop whatever
they started, even when a test fails.

Run as a program: ``python test/helpers.py publish --count N --period S`` publishes
deterministic PoseArray, MagneticField, PoseStamped and DiagnosticArray messages (plus one
latched DiagnosticArray) once the recorder has subscribed; see ``publish --help``.
"""
from __future__ import annotations

import argparse
import copy
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
if str(ROOT) not in sys.path:       # run as a program (python test/helpers.py publish ...)
    sys.path.insert(0, str(ROOT))

from microdubins_ros.core.units import NS_PER_S  # noqa: E402
from microdubins_ros.launch import bundled_config  # noqa: E402

TOPICS = {
    "/robots/poses": "geometry_msgs/msg/PoseArray",
    "/field": "sensor_msgs/msg/MagneticField",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
LATCHED_TOPIC = "/robots/status"   # transient_local, published once before the recorder runs
ROBOTS = 3


# ---- waiting --------------------------------------------------------------------------------

def wait_until(predicate: Callable[[], Any], timeout: float, interval: float = 0.02) -> Any:
    """Poll ``predicate()`` until it is truthy; its value, or None after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value or None
        time.sleep(interval)


# ---- child processes ------------------------------------------------------------------------

def ros_env(**extra: str) -> dict[str, str]:
    """The environment of a child process: this run's ROS settings, the package importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def microdubins(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run ``microdubins ARGS`` (as ``python -m microdubins_ros.cli``) to completion."""
    return subprocess.run([PYTHON, "-m", "microdubins_ros.cli", *args], env=ros_env(),
                          cwd=str(ROOT), text=True, capture_output=True, timeout=timeout)


def microdubins_many(*argvs: Sequence[str], timeout: float = 60.0,
                     workers: int = 4) -> list[subprocess.CompletedProcess[str]]:
    """Run independent ``microdubins`` command lines concurrently (``workers`` at a time: each
    mostly waits on start-up and discovery); their results in the order given.

    Every child has ended when this returns (``subprocess.run`` kills one that times out);
    the first error (e.g. ``TimeoutExpired``) is raised after all have ended."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(max_workers=max(1, min(workers, len(argvs)))) as pool:
        futures = [pool.submit(microdubins, *argv, timeout=timeout) for argv in argvs]
    return [f.result() for f in futures]


def microdubins_here(*args: str) -> subprocess.CompletedProcess[str]:
    """``microdubins ARGS`` in this process, for commands that reach no ROS context (``bag
    info``, ``--help``): no interpreter start-up; the status as ``python -m`` would exit."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from microdubins_ros.cli import main
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            status = main(list(args))
        except SystemExit as exc:      # argparse's own errors and --help
            status = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return subprocess.CompletedProcess(["microdubins", *args], status, out.getvalue(), err.getvalue())


class Processes:
    """Context manager: start children, and SIGKILL any still running on exit."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            for stream in (proc.stdout, proc.stderr):
                if stream is not None and getattr(proc, "stderr_lines", None) is None:
                    stream.close()

    def start(self, args: Sequence[str], **kw: object) -> subprocess.Popen[str]:
        """Start ``args`` with the ROS environment, capturing text stdout/stderr."""
        kw.setdefault("start_new_session", True)   # Ctrl-C reaches pytest, which stops these
        proc = subprocess.Popen(list(args), env=ros_env(), cwd=str(ROOT), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)
        self.procs.append(proc)
        return proc

    def view(self, *args: str) -> tuple[subprocess.Popen[str], str]:
        """Start ``microdubins view --port 0 ARGS``; (the process, its ``ws://127.0.0.1:PORT``)
        once it printed its URL (its stdout is read on a thread from then on)."""
        import re
        proc = self.start([PYTHON, "-m", "microdubins_ros.cli", "view", "--port", "0", *args])
        lines: list[str] = []
        assert proc.stdout is not None
        threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()  # type: ignore[arg-type]
        found = wait_until(lambda: next((m for line in lines
                                         if (m := re.search(r"ws://localhost:(\d+)", line))), None), 30)
        assert found, f"no URL from the view server: {lines} {proc.poll()}"
        return proc, f"ws://127.0.0.1:{found.group(1)}"

    def recorder(self, *ros_args: str) -> subprocess.Popen[str]:
        """Start the recorder node with ``--ros-args ROS_ARGS``."""
        return self.start([PYTHON, "-m", "microdubins_ros.nodes.recorder", "--ros-args", *ros_args])

    def publisher(self, *args: str) -> subprocess.Popen[str]:
        """Start this file's test publisher: ``publish ARGS``."""
        return self.start([PYTHON, str(Path(__file__).relative_to(ROOT)), "publish", *args])

    def replay(self, *args: str) -> subprocess.Popen[str]:
        """Start ``microdubins replay ARGS``."""
        return self.start([PYTHON, "-m", "microdubins_ros.cli", "replay", *args])


def _reader(proc: subprocess.Popen[str]) -> list[str]:
    """Start (once) a thread that collects the child's stderr lines; returns the list."""
    lines: list[str] | None = getattr(proc, "stderr_lines", None)
    if lines is None:
        lines = []
        assert proc.stderr is not None
        stream = proc.stderr

        def pump() -> None:
            for line in stream:
                lines.append(line)
        thread = threading.Thread(target=pump, daemon=True)
        thread.start()
        proc.stderr_lines = lines          # type: ignore[attr-defined]
        proc.stderr_thread = thread        # type: ignore[attr-defined]
    return lines


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT,
         timeout: float = 15.0) -> tuple[int, str, str]:
    """Send ``sig`` (0: none, just wait), wait, and return (returncode, stdout, stderr);
    kills on timeout."""
    if sig and proc.poll() is None:
        proc.send_signal(sig)
    if getattr(proc, "stderr_lines", None) is not None:
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        proc.stderr_thread.join(timeout=5)  # type: ignore[attr-defined]
        out = proc.stdout.read() if proc.stdout else ""
        return proc.returncode, out, "".join(proc.stderr_lines)  # type: ignore[attr-defined]
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=5)
    return proc.returncode, out, err


def wait_for_line(proc: subprocess.Popen[str], text: str, timeout: float = 15.0) -> str:
    """Wait until the child's stderr contains ``text`` (or fail); returns stderr so far."""
    lines = _reader(proc)

    def seen() -> str | None:
        got = "".join(lines)
        if text in got:
            return got
        if proc.poll() is not None:          # exited: whatever it wrote is (nearly) in
            proc.stderr_thread.join(timeout=2)  # type: ignore[attr-defined]
            got = "".join(lines)
            if text in got:
                return got
            raise AssertionError(f"child exited ({proc.returncode}) without {text!r}: {got[-2000:]}")
        return None
    found = wait_until(seen, timeout)
    if found is None:
        raise AssertionError(f"no {text!r} from child; got: {''.join(lines)[-2000:]}")
    return found


class GroundTruthLog:
    """The latest /robots/ground_truth messages a node hears (raw CDR, decoded here): ``latest()``
    is (stamp [ns], positions (N, 2)) of the newest, or None; the last ``keep`` are kept."""

    def __init__(self, node: Any, keep: int = 50) -> None:
        from geometry_msgs.msg import PoseArray

        from microdubins_ros.core.cdr import decode_pose_array
        from microdubins_ros.nodes import qos
        self.items: list[tuple[int, Any]] = []
        self.lock = threading.Lock()

        def on_truth(data: bytes) -> None:
            t, _, p = decode_pose_array(data)
            with self.lock:
                self.items.append((t, p[:, :2].copy()))
                del self.items[:-keep]
        node.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)

    def latest(self) -> tuple[int, Any] | None:
        with self.lock:
            return self.items[-1] if self.items else None

    def positions(self) -> Any:
        """The newest positions (N, 2) [m]."""
        last = self.latest()
        assert last is not None, "no /robots/ground_truth heard"
        return last[1]

    def after(self, t_ns: int) -> bool:
        """A message stamped later than ``t_ns`` has been heard."""
        last = self.latest()
        return last is not None and last[0] > t_ns


class PrivateNode:
    """A node in its own rclpy context with its own executor, for listeners in a test."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], Any], timeout: float) -> Any:
        """Spin until ``predicate()`` is truthy; its value, or None after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value or time.monotonic() > deadline:
                return value or None
            self.executor.spin_once(timeout_sec=0.01)

    def spin_while(self, proc: subprocess.Popen[str], timeout: float) -> None:
        """Spin until ``proc`` exits (or ``timeout``), then half a second more for stragglers."""
        self.spin_until(lambda: proc.poll() is not None, timeout)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def recorder_written(self, node_name: str = "recorder") -> Callable[[], dict[str, int]]:
        """Subscribe to ``/<node_name>/status`` (a recorder's, latched); returns a function
        giving the messages written per topic by its latest status ({} before one came)."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from microdubins_ros.commands.demo import recorded_counts
        latest: list[Any] = []
        self.node.create_subscription(DiagnosticArray, f"/{node_name}/status", latest.append,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                                 durability=DurabilityPolicy.TRANSIENT_LOCAL))
        return lambda: recorded_counts(latest[-1]) if latest else {}

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# ---- comparing messages ---------------------------------------------------------------------

def _value(x: Any) -> Any:
    if isinstance(x, (bytes, bytearray)) and len(x) == 1:
        return x[0]
    return x


def assert_same(decoded: Any, expected: Any, path: str = "msg") -> None:
    """Field-by-field equality of a decoded message with an rclpy message (``expected``)."""
    if hasattr(expected, "get_fields_and_field_types"):
        for name in expected.get_fields_and_field_types():
            assert_same(getattr(decoded, name), getattr(expected, name), f"{path}.{name}")
    elif hasattr(expected, "__len__") and not isinstance(expected, (str, bytes)):
        assert len(decoded) == len(expected), path
        for i, (d, e) in enumerate(zip(decoded, expected, strict=True)):
            assert_same(d, e, f"{path}[{i}]")
    else:
        assert _value(decoded) == _value(expected), f"{path}: {decoded!r} != {expected!r}"


def assert_all_same(got: Sequence[Any], expected: Sequence[Any], path: str) -> None:
    """Two message lists of equal length, equal message by message (``expected``: rclpy)."""
    assert len(got) == len(expected), (path, len(got), len(expected))
    for i, (g, e) in enumerate(zip(got, expected, strict=True)):
        assert_same(g, e, f"{path}[{i}]")


def header_ns(msg: Any) -> int:
    """A message's header stamp in integer nanoseconds."""
    return msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec


# ---- the stack as processes -----------------------------------------------------------------

def stack_config(robots: list[tuple[str, float, float, float]] | None = None, *,
                 simulator: dict[str, Any] | None = None, planner: dict[str, Any] | None = None,
                 nodes: dict[str, dict[str, Any]] | None = None, **shared: Any) -> dict[str, Any]:
    """The bundled config, sped up for tests; ``robots`` as (name, x, y, alpha)."""
    cfg = copy.deepcopy(yaml.safe_load(bundled_config().read_text()))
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
    cfg["launch"]["nodes"]["visualizer"]["enabled"] = False  # a process fewer per stack; test_markers turns it on
    for name, settings in (nodes or {}).items():
        cfg["launch"]["nodes"].setdefault(name, {}).update(settings)
    return cfg


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name, or None if there is no such pid."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None


def children_of(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc), zombies left out."""
    kids = []
    for entry in os.listdir("/proc"):
        fields = _stat(int(entry)) if entry.isdigit() else None
        if fields is not None and int(fields[1]) == pid and fields[0] != "Z":
            kids.append(int(entry))
    return kids


def alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie."""
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def rss_kib(pid: int) -> int:
    """Resident set size of ``pid`` [KiB]."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for {pid}")


def cmdline(pid: int) -> str:
    """The command line of ``pid``, space-separated ('' once it is gone)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except OSError:
        return ""


class Stack:
    """The launcher and its nodes as processes; a context manager that always cleans up.

    Runs ``python -m microdubins_ros.cli launch CONFIG`` in its own process group, its output
    in a log file; on exit SIGINT, then SIGKILL for the group and any child left behind.
    """

    def __init__(self, config: dict[str, Any], workdir: Path, launch_args: Sequence[str] = (), **env: str) -> None:
        self.env = ros_env(**env)
        self.launch_args = list(launch_args)   # after CONFIG, e.g. ["--namespace", "/lab2"]
        self.workdir = Path(workdir)
        self.config_path = self.workdir / "launch.yaml"
        self.config_path.write_text(yaml.safe_dump(config, sort_keys=False))
        self.log_path = self.workdir / "launch.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self._known: set[int] = set()

    def __enter__(self) -> Stack:
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "launch", str(self.config_path),
                                      *self.launch_args],
                                     stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, cwd=ROOT, start_new_session=True)
        return self

    def node_pids(self, name: str) -> list[int]:
        """Pids of the launched children whose command line contains ``name``."""
        return [pid for pid in self.children() if name in cmdline(pid)]

    def node_pid(self, module_suffix: str, timeout: float = 10.0) -> int:
        """Pid of the launched node whose command line names ``...nodes.<module_suffix>``."""
        pids = wait_until(lambda: self.node_pids(f"microdubins_ros.nodes.{module_suffix} "), timeout, 0.05)
        assert pids, f"no {module_suffix} process; log:\n{self.log()}"
        return pids[0]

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


def wait_started(stack: Stack, timeout: float = 30.0) -> None:
    """Wait for the simulator's first log line (the end of its start-up).

    A client that joins the graph before the nodes' own DDS participants exist is at times
    discovered only some 3 s later; one that joins after this line is discovered at once.
    """
    assert wait_until(lambda: "[simulator] " in stack.log(), timeout), stack.log()


@contextmanager
def ready_stack(config: dict[str, Any], workdir: Path, client: str = "test_client",
                **env: str) -> Iterator[tuple[Stack, Any]]:
    """A started ``Stack`` and a ``StackClient`` named ``client``, once the stack answers
    (poses flowing, the planner reporting and subscribed to goals)."""
    from microdubins_ros.nodes.client import StackClient
    with Stack(config, workdir, **env) as stack:
        wait_started(stack)
        with StackClient(client) as c:
            assert c.wait_ready(30), stack.log()
            yield stack, c


def wait_ready(stack: Stack, timeout: float = 30.0) -> None:
    """Wait until ``stack``'s nodes are up and spinning, seen by a client that then leaves."""
    from microdubins_ros.nodes.client import StackClient
    wait_started(stack, timeout)
    with StackClient("test_ready") as client:
        assert client.wait_ready(timeout), stack.log()


# ---- the test publisher (shared by the program below and the tests) -------------------------

def make_messages(i: int) -> dict[str, Any]:
    """The messages number ``i`` on each topic; tests rebuild them to compare."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Pose, PoseArray, PoseStamped
    from sensor_msgs.msg import MagneticField

    poses = PoseArray()
    poses.header.frame_id = "world"
    poses.header.stamp.sec, poses.header.stamp.nanosec = 100 + i // 10, (i % 10) * 100_000_000
    for k in range(ROBOTS):
        p = Pose()
        p.position.x, p.position.y = 0.001 * i + k, -0.002 * i + 0.5 * k
        p.orientation.z, p.orientation.w = 0.01 * i, 1.0
        poses.poses.append(p)
    field = MagneticField()
    field.header = poses.header
    field.magnetic_field.z = 0.005 if (i // 7) % 2 == 0 else -0.005
    goal = PoseStamped()
    goal.header = poses.header
    goal.pose.position.x, goal.pose.position.y = 1.0 + i, 2.0 - i
    diag = DiagnosticArray()
    diag.header = poses.header
    diag.status = [DiagnosticStatus(level=bytes([i % 3]), name=f"robot_{i}", message="ok",
                                    values=[KeyValue(key="i", value=str(i))])]
    return {"/robots/poses": poses, "/field": field, "/goal_pose": goal, "/diagnostics": diag}


def latched_message() -> Any:
    """The one latched status message."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    return DiagnosticArray(status=[DiagnosticStatus(name="fleet", message="latched hello")])


def _publish(count: int, period: float, wait: float, need: Sequence[str] | None,
             until_recorded: bool) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from microdubins_ros.nodes.messages import message_class

    rclpy.init()
    node = rclpy.create_node("test_publisher")
    try:
        latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        latched = node.create_publisher(DiagnosticArray, LATCHED_TOPIC, latched_qos)
        latched.publish(latched_message())
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {t: node.create_publisher(message_class(ty), t, qos) for t, ty in TOPICS.items()}
        needed = [pubs[t] if t in pubs else latched for t in need] if need else \
            [*pubs.values(), latched]
        recorded = _recorded(node, needed, count) if until_recorded else None
        if not wait_until(lambda: all(p.get_subscription_count() for p in needed), wait):
            print("publisher: no subscriber", file=sys.stderr)
            return 3
        # Both sides have matched now: the recorder subscribes only to topics whose
        # publishers it already knows, so its new subscription matches ours at once.
        print("publisher: publishing", file=sys.stderr, flush=True)
        start = time.perf_counter()
        for i in range(count):
            for topic, msg in make_messages(i).items():
                pubs[topic].publish(msg)
            target = start + (i + 1) * period   # the pacing: one message per topic per period
            while time.perf_counter() < target:
                time.sleep(max(0.0, min(0.005, target - time.perf_counter())))
        if recorded is not None:
            if not wait_until(recorded, wait, 0.0):
                print("publisher: the recorder did not write every message", file=sys.stderr)
                return 5
        else:
            for pub in needed:
                pub.wait_for_all_acked(Duration(seconds=5))
        print("publisher: done", file=sys.stderr, flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _recorded(node: Any, pubs: Sequence[Any], count: int) -> Callable[[], bool]:
    """A predicate that spins ``node`` once and tells whether the recorder's status reports
    every message of ``pubs`` written."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from microdubins_ros.commands.demo import RECORDER_STATUS, recorded_counts
    want = {p.topic_name: 1 if p.topic_name == LATCHED_TOPIC else count for p in pubs}
    latest: list[Any] = []
    node.create_subscription(DiagnosticArray, RECORDER_STATUS, latest.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def done() -> bool:
        rclpy.spin_once(node, timeout_sec=0.05)
        written = recorded_counts(latest[-1]) if latest else {}
        return all(written.get(t, 0) >= n for t, n in want.items())
    return done


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    pub = sub.add_parser("publish", help="publish the test messages once the recorder listens")
    pub.add_argument("--count", type=int, default=50)
    pub.add_argument("--period", type=float, default=0.01)
    pub.add_argument("--wait", type=float, default=20.0)
    pub.add_argument("--need", nargs="*", default=None, help="topics that must be matched")
    pub.add_argument("--until-recorded", action="store_true",
                     help="exit once the recorder's status reports every message written")
    ns = parser.parse_args()
    sys.exit(_publish(ns.count, ns.period, ns.wait, ns.need, ns.until_recorded))

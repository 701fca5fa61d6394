"""Helpers for tests that start ROS processes, plus the test publisher program itself.

Every process gets DDS on loopback and the run's private ROS_DOMAIN_ID (set by conftest;
set here too, only if missing). ``Processes`` kills whatever it started, even on failure.

Run as a program: ``python test/ros_helpers.py publish --count N --period S`` publishes
deterministic PoseArray, MagneticField, PoseStamped and DiagnosticArray messages (plus one
latched DiagnosticArray) once the recorder has subscribed.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

TOPICS = {
    "/robots/poses": "geometry_msgs/msg/PoseArray",
    "/field": "sensor_msgs/msg/MagneticField",
    "/goal_pose": "geometry_msgs/msg/PoseStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
LATCHED_TOPIC = "/robots/status"   # transient_local, published once before the recorder runs
ROBOTS = 3


def ros_env(**extra: str) -> dict[str, str]:
    """The environment for a ROS child process (loopback DDS, private domain)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", os.environ["ROS_DOMAIN_ID"])
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


class Processes:
    """Context manager: start children, and SIGKILL any still running on exit."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def __enter__(self) -> "Processes":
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
        proc = subprocess.Popen(list(args), env=ros_env(), cwd=str(ROOT), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)
        self.procs.append(proc)
        return proc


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
    """Send ``sig``, wait, and return (returncode, stdout, stderr); kills on timeout."""
    if proc.poll() is None:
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


def cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run ``microdubins ARGS`` (as ``python -m microdubins_ros.cli``) to completion."""
    return subprocess.run([PYTHON, "-m", "microdubins_ros.cli", *args], env=ros_env(),
                          cwd=str(ROOT), text=True, capture_output=True, timeout=timeout)


def wait_for_line(proc: subprocess.Popen[str], text: str, timeout: float = 15.0) -> str:
    """Wait until the child's stderr contains ``text`` (or fail); returns stderr so far."""
    lines = _reader(proc)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        seen = "".join(lines)
        if text in seen:
            return seen
        if proc.poll() is not None:
            time.sleep(0.1)
            seen = "".join(lines)
            if text in seen:
                return seen
            break
        time.sleep(0.02)
    raise AssertionError(f"no {text!r} from child; got: {''.join(lines)[-2000:]}")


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

    def spin_while(self, proc: subprocess.Popen[str], timeout: float) -> None:
        """Spin until ``proc`` exits (or ``timeout``), then half a second more for stragglers."""
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# ---- deterministic test messages (shared by the publisher and the tests) -------------------

def make_messages(i: int) -> dict[str, object]:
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


def latched_message() -> object:
    """The one latched status message."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    return DiagnosticArray(status=[DiagnosticStatus(name="fleet", message="latched hello")])


def _publish(count: int, period: float, wait: float, need: Sequence[str] | None) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    sys.path.insert(0, str(ROOT))
    from microdubins_ros.nodes.recorder import message_class

    rclpy.init()
    node = rclpy.create_node("test_publisher")
    try:
        latched = node.create_publisher(DiagnosticArray, LATCHED_TOPIC, QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(latched_message())
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {t: node.create_publisher(message_class(ty), t, qos) for t, ty in TOPICS.items()}
        deadline = time.monotonic() + wait
        needed = [pubs[t] if t in pubs else latched for t in need] if need else \
            [*pubs.values(), latched]
        while any(p.get_subscription_count() == 0 for p in needed):
            if time.monotonic() > deadline:
                print("publisher: no subscriber", file=sys.stderr)
                return 3
            time.sleep(0.02)
        time.sleep(0.3)   # let the recorder's side match too
        print("publisher: publishing", file=sys.stderr, flush=True)
        start = time.perf_counter()
        for i in range(count):
            for topic, msg in make_messages(i).items():
                pubs[topic].publish(msg)
            target = start + (i + 1) * period
            while time.perf_counter() < target:
                time.sleep(max(0.0, min(0.005, target - time.perf_counter())))
        for pub in needed:
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        print("publisher: done", file=sys.stderr, flush=True)
        time.sleep(0.2)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    pub = sub.add_parser("publish")
    pub.add_argument("--count", type=int, default=50)
    pub.add_argument("--period", type=float, default=0.01)
    pub.add_argument("--wait", type=float, default=20.0)
    pub.add_argument("--need", nargs="*", default=None, help="topics that must be matched")
    ns = parser.parse_args()
    sys.exit(_publish(ns.count, ns.period, ns.wait, ns.need))

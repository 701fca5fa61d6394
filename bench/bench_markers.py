"""Cost of the visualizer's MarkerArray frames for 1, 100 and 10,000 robots.

Run by hand (figures go to docs/benchmarks.md, section "Visualizer markers"):

    ROS_DOMAIN_ID=57 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_markers.py

Part 1, in this process: one frame = ``scene_markers`` + ``MarkerTracker.frame`` +
``encode_marker_array`` (numpy-built CDR, what the node publishes), from a scene whose trails
are full (``trail_samples`` 100), against building the same markers as rclpy message objects
(``Marker``, ``Point``, ``ColorRGBA``) and ``serialize_message``; and the cost of one incoming
PoseArray (decode + ``Scene.update_poses``).  The layout is the node's: per robot up to
``per_robot_pose_max`` = 100, one SPHERE_LIST above.  Part 2 (``--node``, default on): the
simulator (50 Hz, field on) and the visualizer node as processes through the launcher, and
the visualizer's CPU time over a window of wall time (/proc, utime + stime).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from microdubins_ros.core import markers as mk  # noqa: E402
from microdubins_ros.core.cdr import encode_pose_array  # noqa: E402
from microdubins_ros.core.scene import Scene  # noqa: E402

PER_ROBOT_MAX = 100


def full_scene(n: int, samples: int = 100) -> Scene:
    """``n`` robots on a grid, trails full (``samples`` poses 50 ms apart), field on, a goal."""
    rng = np.random.default_rng(1)
    scene = Scene([f"robot{i}" for i in range(n)], [1.0], trail_seconds=5.0, trail_samples=samples)
    xy = np.column_stack([np.arange(n) % 100 * 3.0, np.arange(n) // 100 * 3.0])
    for k in range(samples + 5):
        scene.update_poses(k * 50_000_000, xy + 0.01 * k, rng.uniform(-3, 3, n))
    scene.update_field(1, 1.0)
    scene.set_goal("robot0", 4.0, 4.0)
    return scene


def numpy_frame(scene: Scene, style: mk.MarkerStyle) -> bytes:
    markers = mk.MarkerTracker().frame(scene.generation, mk.scene_markers(scene, style))
    return mk.encode_marker_array(scene.stamp_ns, "map", markers)


def rclpy_frame(scene: Scene, style: mk.MarkerStyle) -> bytes:
    """The same markers through rclpy's message classes and serializer."""
    from geometry_msgs.msg import Point
    from rclpy.serialization import serialize_message
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray
    out = MarkerArray()
    sec, nsec = divmod(scene.stamp_ns, 1_000_000_000)
    for m in mk.MarkerTracker().frame(scene.generation, mk.scene_markers(scene, style)):
        msg = Marker(ns=m.ns, id=m.id, type=m.type, action=m.action, text=m.text)
        msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = "map", sec, nsec
        p = msg.pose
        (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
         p.orientation.z, p.orientation.w) = m.pose
        msg.scale.x, msg.scale.y, msg.scale.z = m.scale
        msg.color = ColorRGBA(r=m.color[0], g=m.color[1], b=m.color[2], a=m.color[3])
        if m.points is not None:
            msg.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in m.points]
        if m.colors is not None:
            msg.colors = [ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a)) for r, g, b, a in m.colors]
        out.markers.append(msg)
    return serialize_message(out)


def timed(fn, repeat: int) -> tuple[float, object]:
    """Median wall time of ``fn()`` [ms] over ``repeat`` calls (after one warm-up), and its result."""
    result = fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), result


def part1(counts: list[int]) -> list[str]:
    style = mk.MarkerStyle(per_robot_max=PER_ROBOT_MAX)
    rows = ["| robots | layout | markers | bytes | numpy CDR [ms] | rclpy classes + serialize [ms] | "
            "one PoseArray in [ms] |", "|---|---|---|---|---|---|---|"]
    print("\n".join(rows), flush=True)
    for n in counts:
        scene = full_scene(n)
        repeat = 50 if n <= 100 else 10
        t_np, data = timed(lambda scene=scene: numpy_frame(scene, style), repeat)
        t_rc, data2 = timed(lambda scene=scene: rclpy_frame(scene, style), max(3, repeat // 5))
        assert len(data) == len(data2), (len(data), len(data2))
        count = len(mk.MarkerTracker().frame(scene.generation, mk.scene_markers(scene, style)))
        pose_bytes = encode_pose_array(10**10, "map", scene.xy, scene.yaw)
        t_in, _ = timed(lambda scene=scene, pose_bytes=pose_bytes: scene.update_pose_array(pose_bytes), repeat)
        layout = "per robot" if n <= PER_ROBOT_MAX else "SPHERE_LIST + POINTS"
        rows.append(f"| {n:,} | {layout} | {count} | {len(data):,} | {t_np:.3g} | {t_rc:.3g} | {t_in:.3g} |")
        print(rows[-1], flush=True)
    return rows


def node_cpu(n: int, window: float) -> tuple[float, int]:
    """The visualizer node's CPU share [% of one core] with ``n`` robots and the simulator at 50 Hz
    (field on), and how many marker frames a subscriber received in the window."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray
    cfg = yaml.safe_load((ROOT / "config" / "default.yaml").read_text())
    cfg["launch"]["nodes"]["planner"]["enabled"] = False
    cfg["launch"]["nodes"]["visualizer"] = {"module": "microdubins_ros.nodes.visualizer", "enabled": True}
    side = int(np.ceil(np.sqrt(n)))
    cfg["/**"]["ros__parameters"].update(
        robot_names=[f"r{i}" for i in range(n)], robot_x=[float(i % side) * 3 for i in range(n)],
        robot_y=[float(i // side) * 3 for i in range(n)], robot_yaw=[0.0] * n, robot_radius=[1.0])
    cfg["simulator"]["ros__parameters"].update(real_time_factor=1.0, publish_rate=50.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "launch.yaml"
        path.write_text(yaml.safe_dump(cfg))
        proc = subprocess.Popen([sys.executable, "-m", "microdubins_ros.cli", "launch", str(path)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, cwd=ROOT,
                                start_new_session=True)
        rclpy.init()
        node = rclpy.create_node("bench_markers")
        frames = []
        node.create_subscription(MarkerArray, "/robots/markers", lambda m: frames.append(time.monotonic()),
                                 QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        from sensor_msgs.msg import MagneticField

        from microdubins_ros.nodes import qos
        field = node.create_publisher(MagneticField, "/field", qos.FIELD)
        try:
            deadline = time.monotonic() + 60
            while len(frames) < 3 and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.1)
            msg = MagneticField()
            msg.magnetic_field.z = 1.0
            field.publish(msg)                   # robots move: trails grow, every frame differs
            pid = next(int(p) for p in os.listdir("/proc") if p.isdigit() and
                       b"nodes.visualizer" in Path(f"/proc/{p}/cmdline").read_bytes())
            end = time.monotonic() + 2.0
            while time.monotonic() < end:       # trails fill
                rclpy.spin_once(node, timeout_sec=0.05)
            cpu0, t0, f0 = _cpu(pid), time.monotonic(), len(frames)
            while time.monotonic() < t0 + window:
                rclpy.spin_once(node, timeout_sec=0.05)
            share = 100.0 * (_cpu(pid) - cpu0) / (time.monotonic() - t0)
            return share, len(frames) - f0
        finally:
            node.destroy_node()
            rclpy.shutdown()
            proc.send_signal(2)
            proc.wait(15)


def _cpu(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 100, 10_000])
    ap.add_argument("--window", type=float, default=10.0, help="wall seconds of the node measurement")
    ap.add_argument("--no-node", action="store_true", help="part 1 only")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    part1(args.robots)
    if not args.no_node:
        print("| robots | visualizer CPU [% of a core] | frames received / s |\n|---|---|---|")
        for n in args.robots:
            share, frames = node_cpu(n, args.window)
            print(f"| {n:,} | {share:.1f} | {frames / args.window:.1f} |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

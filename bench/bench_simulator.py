"""Simulator cost per step vs robot count, and the real node's CPU use at 10,000 robots / 50 Hz.

Run by hand (figures go to docs/benchmarks.md, section "Stack"):

    ROS_DOMAIN_ID=31 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_simulator.py

``--executor events`` runs the node under rclpy's EventsExecutor (default: as inherited from
``$MICRODUBINS_EXECUTOR``, else SingleThreadedExecutor).

``--subscribers reliable best_effort`` subscribes to /robots/poses twice (each kind once, in
this order): ``reliable`` as a tutorial does (``create_subscription(T, topic, cb, 10)``: reliable,
volatile, keep_last 10) and ``best_effort`` with ``qos_profile_sensor_data`` (the default, alone,
as the figures before issue 10 were measured); each one's received rate is reported.
``tutorial`` is a tutorial node in its own process (QoS 10, typed callback: too slow for
10,000 robots at 50 Hz), to show that a reliable reader that falls behind does not slow the
simulator down.  ``--skip-steps`` leaves out part 1.

Part 1 times, in this process, one simulator step for 1, 100 and 10,000 robots: the exact arc
update (``SimCore.advance``), the PoseArray serialisation as numpy-built CDR bytes, and, for
comparison, building a ``PoseArray`` of Python ``Pose`` objects and serializing it.  Part 2
starts the simulator node as its own process (50 Hz, real time, field on) with a subscriber
in this process, and reports the node's CPU time / wall time over the measurement window and
the tick timing, twice: inside the node (``TRACED_SIMULATOR`` times each tick callback: how
many ran, their start-to-start intervals and their durations) and as received here (the
intervals between consecutive /clock stamps, which the node takes from the monotonic clock
at the start of each tick, so DDS delays do not enter them, but a lost sample does).
"""
from __future__ import annotations

import argparse
import math
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from executor_option import add_executor_option, use_executor

from microdubins_ros.core.cdr import encode_pose_array, quaternion_from_yaw
from microdubins_ros.core.sim_core import SimCore

S = 1_000_000_000


def time_it(fn, repeat: int) -> float:
    """Median seconds of ``fn()`` over ``repeat`` runs."""
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return float(np.median(out))


def step_costs(n: int, repeat: int) -> dict[str, float]:
    """Median ms per step of each simulator stage for ``n`` robots."""
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import serialize_message
    rng = np.random.default_rng(0)
    sim = SimCore(np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-3, 3, n)]), 1.0, 1.0)
    sim.command(0, 1.0)
    t = [0]

    def advance():
        t[0] += S // 50
        sim.advance(t[0])

    def encode():
        yaw = sim.state[:, 2] - 0.5 * math.pi
        encode_pose_array(t[0], "map", sim.state[:, :2], yaw)

    def python_msg():
        msg = PoseArray()
        msg.header.frame_id = "map"
        q = quaternion_from_yaw(sim.state[:, 2] - 0.5 * math.pi)
        poses = []
        for k in range(n):
            p = Pose()
            p.position.x, p.position.y = float(sim.state[k, 0]), float(sim.state[k, 1])
            p.orientation.z, p.orientation.w = float(q[k, 2]), float(q[k, 3])
            poses.append(p)
        msg.poses = poses
        serialize_message(msg)

    return {"advance_ms": 1e3 * time_it(advance, repeat), "encode_cdr_ms": 1e3 * time_it(encode, repeat),
            "python_posearray_ms": 1e3 * time_it(python_msg, max(3, repeat // 20))}


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` [s]."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: The simulator node with its tick callback timed from inside: monotonic ns at the entry and
#: exit of every tick, written as JSON to $BENCH_TICK_TRACE when the node exits.
TRACED_SIMULATOR = r'''
import atexit, json, os, time
from microdubins_ros.nodes import simulator
trace, tick, now = [], simulator.Simulator._tick, time.monotonic_ns
def traced(self):
    start = now()
    tick(self)
    trace.append((start, now()))
simulator.Simulator._tick = traced
atexit.register(lambda: open(os.environ["BENCH_TICK_TRACE"], "w").write(json.dumps(trace)))
raise SystemExit(simulator.main())
'''


def tick_stats(stamps_ns: list[int], rate: float, prefix: str = "tick") -> dict[str, float]:
    """Intervals between consecutive tick stamps: median, p99, max [ms], share late (> 1.5
    periods; for /clock stamps a sample lost on the way also counts)."""
    gaps = np.diff(np.array(sorted(stamps_ns), dtype=np.int64)) / 1e6
    if gaps.size == 0:
        gaps = np.array([math.nan])
    return {f"{prefix}_p50_ms": float(np.median(gaps)), f"{prefix}_p99_ms": float(np.percentile(gaps, 99)),
            f"{prefix}_max_ms": float(gaps.max()), f"{prefix}_late_share": float(np.mean(gaps > 1.5e3 / rate))}


def traced_ticks(path: Path, w0: float, w1: float, rate: float) -> dict[str, float]:
    """In-node tick figures over the window [w0, w1] (monotonic s) from a TRACED_SIMULATOR trace."""
    import json
    try:
        ticks = [(a, b) for a, b in json.loads(path.read_text()) if w0 * S <= a <= w1 * S]
    except (OSError, ValueError):
        ticks = []
    took = np.array([(b - a) / 1e6 for a, b in ticks] or [math.nan])
    return {"ticks_hz": len(ticks) / (w1 - w0), **tick_stats([a for a, _ in ticks], rate, "node_tick"),
            "tick_duration_p50_ms": float(np.median(took)), "tick_duration_p99_ms": float(np.percentile(took, 99)),
            "tick_duration_max_ms": float(took.max())}


#: The /robots/poses subscribers ``--subscribers`` chooses from: name -> QoS.  ``tutorial``
#: is a tutorial node in its own process: QoS 10 and a typed callback, so rclpy builds 10,000
#: ``Pose`` objects per message and falls behind the 50 Hz publisher at 10,000 robots.
SUBSCRIBER_QOS = {"reliable": 10, "best_effort": "sensor_data", "tutorial": 10}
#: The ``tutorial`` subscriber process: one line (monotonic s) per message into argv[1].
TUTORIAL_SUBSCRIBER = r'''
import sys, time, rclpy
from rclpy.node import Node
from geometry_msgs.msg import PoseArray
rclpy.init()
node = Node("bench_tutorial_sub")
out = open(sys.argv[1], "a", buffering=1)
node.create_subscription(PoseArray, "/robots/poses", lambda m: out.write(f"{time.monotonic()} {len(m.poses)}\n"), 10)
rclpy.spin(node)
'''


def node_cpu(n: int, rate: float, seconds: float,
             subscribers: tuple[str, ...] = ("best_effort",)) -> dict[str, float]:
    """Run the simulator node with ``n`` robots; CPU/wall of the node, the received rate (the
    first subscriber's, and ``received_hz_<kind>`` of each) and the tick timing."""
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import MagneticField

    from microdubins_ros.nodes import qos

    rng = np.random.default_rng(1)
    params = {"simulator": {"ros__parameters": {
        "robot_names": [f"r{k}" for k in range(n)],
        "robot_x": rng.uniform(-10, 10, n).tolist(), "robot_y": rng.uniform(-10, 10, n).tolist(),
        "robot_yaw": rng.uniform(-3, 3, n).tolist(), "robot_radius": [1.0], "robot_charge_to_mass": [1.0],
        "publish_rate": rate, "real_time_factor": 1.0}}}
    tmp = tempfile.TemporaryDirectory()
    pfile = Path(tmp.name) / "params.yaml"
    pfile.write_text(yaml.safe_dump(params))
    trace = Path(tmp.name) / "ticks.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", BENCH_TICK_TRACE=str(trace))
    proc = subprocess.Popen([sys.executable, "-c", TRACED_SIMULATOR, "--ros-args",
                             "--params-file", str(pfile)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    node = Node("bench_sim_sub", context=ctx)
    received: dict[str, list] = {kind: [] for kind in subscribers if kind != "tutorial"}
    for kind, sink in received.items():
        profile = SUBSCRIBER_QOS[kind]
        node.create_subscription(PoseArray, "/robots/poses", lambda d, g=sink: g.append((time.monotonic(), len(d))),
                                 qos_profile_sensor_data if profile == "sensor_data" else profile, raw=True)
    tutorial = None
    if "tutorial" in subscribers:
        lines = Path(tmp.name) / "tutorial.txt"
        lines.touch()
        tutorial = subprocess.Popen([sys.executable, "-c", TUTORIAL_SUBSCRIBER, str(lines)], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def count(kind: str) -> int:
        if kind == "tutorial":
            return len(lines.read_text().splitlines())
        return len(received[kind])
    got = received.get(subscribers[0]) or next(iter(received.values()), None)
    if got is None:
        raise SystemExit("--subscribers: give an in-process subscriber (reliable or best_effort) too")
    from rosgraph_msgs.msg import Clock
    clocks: list[int] = []  # stamps [ns]: CDR header (4 bytes), int32 sec, uint32 nanosec
    clock_qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)  # no overwrites
    node.create_subscription(Clock, "/clock", lambda d: clocks.append(
        (lambda sec, nsec: sec * S + nsec)(*struct.unpack_from("<iI", d, 4))), clock_qos, raw=True)
    field = node.create_publisher(MagneticField, "/field", qos.FIELD)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                          daemon=True)
    th.start()
    result: dict[str, float] | None = None
    try:
        deadline = time.monotonic() + 60
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        if not got:
            raise RuntimeError("no poses from the simulator")
        while field.get_subscription_count() == 0:
            time.sleep(0.05)
        field.publish(MagneticField())  # stamp 0 = now; Bz = 0 -> set 1 below
        msg = MagneticField()
        msg.magnetic_field.z = 1.0
        field.publish(msg)
        time.sleep(2.0)  # warm up
        while not all(count(k) for k in subscribers) and time.monotonic() < deadline:
            time.sleep(0.05)
        c0, w0, k0, q0 = cpu_seconds(proc.pid), time.monotonic(), len(got), len(clocks)
        r0 = {kind: count(kind) for kind in subscribers}
        time.sleep(seconds)
        c1, w1, k1, q1 = cpu_seconds(proc.pid), time.monotonic(), len(got), len(clocks)
        r1 = {kind: count(kind) for kind in subscribers}
        result = {"robots": n, "rate_hz": rate, "cpu_over_wall": (c1 - c0) / (w1 - w0),
                  "received_hz": (k1 - k0) / (w1 - w0), "clock_hz": (q1 - q0) / (w1 - w0),
                  **{f"received_hz_{kind}": (r1[kind] - r0[kind]) / (w1 - w0) for kind in subscribers},
                  "message_bytes": got[-1][1], **tick_stats(clocks[q0:q1], rate)}
    finally:
        stop.set()
        th.join(2)
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        for child in (proc, tutorial):
            if child is None:
                continue
            child.terminate()
            try:
                child.wait(5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        ticks = traced_ticks(trace, w0, w1, rate) if result is not None else {}
        tmp.cleanup()
    return result | ticks


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=10.0, help="node measurement window")
    parser.add_argument("--skip-node", action="store_true")
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 100, 10_000], help="node runs")
    parser.add_argument("--subscribers", nargs="+", choices=sorted(SUBSCRIBER_QOS), default=["best_effort"],
                        help="/robots/poses subscribers of the node runs (reliable: QoS 10; best_effort: sensor data)")
    parser.add_argument("--skip-steps", action="store_true", help="leave out the in-process step costs")
    add_executor_option(parser)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"node executor: {use_executor(args.executor)}")
    if not args.skip_steps:
        print("robots  advance[ms]  encode CDR[ms]  Python PoseArray+serialize[ms]")
        for n in (1, 100, 10_000):
            c = step_costs(n, args.repeat)
            print(f"{n:6d}  {c['advance_ms']:11.4f}  {c['encode_cdr_ms']:14.4f}  {c['python_posearray_ms']:14.3f}")
    if not args.skip_node:
        subscribers = tuple(dict.fromkeys(args.subscribers))
        for n in args.robots:
            r = node_cpu(n, 50.0, args.seconds, subscribers)
            each = ", ".join(f"{kind} {r[f'received_hz_{kind}']:.1f} Hz" for kind in subscribers)
            print(f"node: {r['robots']} robots at {r['rate_hz']:g} Hz: CPU/wall = {r['cpu_over_wall']:.3f} cores, "
                  f"poses received: {each} (/clock {r['clock_hz']:.1f} Hz), "
                  f"{r['message_bytes']} B per PoseArray")
            print(f"  ticks run in the node {r['ticks_hz']:.1f} Hz: interval median {r['node_tick_p50_ms']:.2f} ms, "
                  f"p99 {r['node_tick_p99_ms']:.2f} ms, max {r['node_tick_max_ms']:.1f} ms, "
                  f"{100 * r['node_tick_late_share']:.1f} % > 1.5 periods; tick duration median "
                  f"{r['tick_duration_p50_ms']:.2f} ms, p99 {r['tick_duration_p99_ms']:.2f} ms, "
                  f"max {r['tick_duration_max_ms']:.1f} ms")
            print(f"  /clock stamps received here: interval median {r['tick_p50_ms']:.2f} ms, "
                  f"p99 {r['tick_p99_ms']:.2f} ms, max {r['tick_max_ms']:.1f} ms, "
                  f"{100 * r['tick_late_share']:.1f} % > 1.5 periods")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Goal-to-first-field-command latency of the planner node, median and p99, for p = 1..4.

Run by hand (figures go to docs/benchmarks.md, section "Stack"):

    ROS_DOMAIN_ID=32 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_latency.py

For each p the simulator and the planner run as their own processes (real time, one robot);
this process publishes a goal on /goal_pose and measures the wall time until the first
MagneticField of the new plan arrives on /field.  Goals are random points 2-5 m from the
robot, one every 100 ms (each preempts the previous plan); goals the planner rejects (out of
reach for small p) produce no command and are counted separately.  Also reported: the CPU
the planner and simulator processes used while the goals ran (cores = CPU seconds / wall).
``--executor events`` runs both nodes under rclpy's EventsExecutor (default: as inherited
from ``$MICRODUBINS_EXECUTOR``, else SingleThreadedExecutor).
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import threading
import time

import numpy as np
import yaml
from bench_simulator import cpu_seconds
from executor_option import add_executor_option, use_executor


def run(p: int, goals: int, period: float) -> dict[str, float]:
    """Latencies [ms] of ``goals`` goals with switch budget ``p``."""
    import io

    from sensor_msgs.msg import MagneticField

    from microdubins_ros.launch import Launcher, bundled_config, parse_config
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.client import StackClient

    cfg = copy.deepcopy(yaml.safe_load(bundled_config().read_text()))
    cfg["simulator"]["ros__parameters"]["real_time_factor"] = 1.0
    cfg["planner"]["ros__parameters"].update({"p": p, "command_lead_time": 0.05, "closed_loop": False})
    log = sys.stderr if os.environ.get("BENCH_VERBOSE") else io.StringIO()
    launcher = Launcher(parse_config(cfg, "bench"), out=log)
    launcher.start()
    sup = threading.Thread(target=launcher.run, daemon=True)
    sup.start()
    client = StackClient("bench_latency")
    arrivals: list[tuple[int, int]] = []  # (source timestamp, received timestamp) [ns, CLOCK_REALTIME]
    client.node.create_subscription(
        MagneticField, "/field",
        lambda m, info: arrivals.append((info["source_timestamp"], time.time_ns())), qos.FIELD)
    try:
        if not client.wait_ready(30):
            raise RuntimeError("stack did not come up")
        time.sleep(1.0)
        pids = {name: launcher.pids()[name] for name in ("planner", "simulator")}
        cpu0, wall0 = {name: cpu_seconds(pid) for name, pid in pids.items()}, time.monotonic()
        rng = np.random.default_rng(p)
        lat, sent, rejected = [], [], 0
        for _ in range(goals):
            here = client.poses.xy[0]
            ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 5.0)
            n0 = len(arrivals)
            t0 = time.time_ns()
            client.send_goal(here[0] + dist * np.cos(ang), here[1] + dist * np.sin(ang))
            deadline = time.perf_counter() + period
            while len(arrivals) == n0 and time.perf_counter() < deadline:
                time.sleep(0.0002)
            if len(arrivals) > n0:
                lat.append(1e-6 * (arrivals[n0][1] - t0))
                sent.append(1e-6 * (arrivals[n0][0] - t0))
            else:
                rejected += 1
            left = deadline - time.perf_counter()
            if left > 0:
                time.sleep(left)
        wall = time.monotonic() - wall0
        cores = {f"{name}_cpu": (cpu_seconds(pid) - cpu0[name]) / wall for name, pid in pids.items()}
        a, b = np.array(lat), np.array(sent)
        pm = np.array([float(d["planning_ms"]) for d in client.diagnostics
                       if d.get("state") == "executing" and "planning_ms" in d])
        if os.environ.get("BENCH_VERBOSE"):
            print("worst latencies", np.sort(a)[-8:], "planner-side planning_ms worst", np.sort(pm)[-8:],
                  "median", np.median(pm))
        return {"p": p, "n": a.size, "rejected": rejected, "median_ms": float(np.median(a)),
                "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max()),
                "pub_median_ms": float(np.median(b)), "pub_p99_ms": float(np.percentile(b, 99)),
                "pub_max_ms": float(b.max()), **cores}
    finally:
        client.close()
        launcher.request_stop()
        sup.join(10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goals", type=int, default=300)
    parser.add_argument("--period", type=float, default=0.1, help="wall seconds between goals")
    parser.add_argument("--p", type=int, nargs="+", default=[1, 2, 3, 4])
    add_executor_option(parser)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"node executor: {use_executor(args.executor)}")
    print("latency from goal publish to: first /field command received by this process | published by"
          " the planner (DDS source timestamp)")
    print(" p  goals  no-cmd  received: median  p99    max   | published: median  p99    max  [ms]"
          " | planner, simulator CPU [cores]")
    for p in args.p:
        r = run(p, args.goals, args.period)
        print(f"{r['p']:2d}  {r['n']:5d}  {r['rejected']:6d}  {r['median_ms']:16.2f} {r['p99_ms']:6.2f} "
              f"{r['max_ms']:6.1f}"
              f"   | {r['pub_median_ms']:17.2f} {r['pub_p99_ms']:6.2f} {r['pub_max_ms']:6.1f}"
              f"  | {r['planner_cpu']:.3f}, {r['simulator_cpu']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

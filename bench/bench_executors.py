"""rclpy's EventsExecutor against the SingleThreadedExecutor, node by node, A/B interleaved.

Run by hand (figures go to docs/benchmarks.md, section "Executors"):

    ROS_DOMAIN_ID=101 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_executors.py

(a domain above 100: the tests pick theirs in 1-100, so a concurrent test run cannot share it).

Each round runs every benchmark once per executor, the executors' order alternating from
round to round, so that load changes on this shared 2-core VM fall on both; the table gives
the range over the rounds of each figure.  The measurements are the other scripts' own
(``bench_recorder.record_case``, ``bench_simulator.node_cpu``, ``bench_latency.run``); only
the executor of the node processes changes (``$MICRODUBINS_EXECUTOR``, ``executor_option``).

The recorder under ``events`` runs with ``bench_recorder.PATCHED_RECORDER`` (the callback fix
that EventsExecutor needs): unpatched it stops at its first message, which the first round
checks once (row "recorder unpatched").
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import time
from collections import defaultdict

import bench_latency
import bench_recorder
import bench_simulator
from executor_option import EXECUTORS, use_executor

#: metric -> executor -> values over rounds; rows keep the order of first appearance
Results = dict[str, dict[str, list[float]]]


def note(results: Results, executor: str, values: dict[str, float]) -> None:
    for metric, value in values.items():
        results.setdefault(metric, defaultdict(list))[executor].append(value)


def load_average() -> float:
    return os.getloadavg()[0]


def recorder_round(executor: str, small_rates: list[float], large_rates: list[float],
                   seconds: float, bare_small: float) -> dict[str, float]:
    bench_recorder.PATCH_SINK = executor == "events"
    out: dict[str, float] = {}
    for label, n_poses, rates in (("small", 1, small_rates), ("large", 18724, large_rates)):
        if not rates:
            continue
        best, _, cases = bench_recorder.sweep(n_poses, rates, seconds, stop_at_loss=False)
        for rate, case in zip(rates, cases, strict=True):
            key = f"recorder {label} {rate:g}/s"
            if case.recorder_status == bench_recorder.HUNG:
                out[f"{key}: recorder hung at stop (runs)"] = 1
                continue
            out[f"{key}: recorded [%]"] = 100 * case.recorded / case.published
            out[f"{key}: recorder CPU [cores]"] = case.recorder_cpu / case.seconds
            out[f"{key}: recorder CPU per message [µs]"] = 1e6 * case.recorder_cpu / max(1, case.recorded)
        if label == "small":
            out["recorder small: best zero-drop rate [msg/s]"] = best
            out["recorder small: best zero-drop / bare mcap loop"] = best / bare_small
    return out


def unpatched_recorder_check(rate: float) -> dict[str, float]:
    """One short small-message run of the recorder as it is, under EventsExecutor."""
    use_executor("events")
    bench_recorder.PATCH_SINK = False
    case = bench_recorder.record_case(1, rate, int(rate))
    print(f"  unpatched recorder under events: recorded {case.recorded} of {case.published}, "
          f"exit status {case.recorder_status}", flush=True)
    return {"recorder unpatched (events): recorded [%]": 100 * case.recorded / case.published,
            "recorder unpatched (events): exit status": case.recorder_status}


def simulator_round(robots: int, seconds: float) -> dict[str, float]:
    r = bench_simulator.node_cpu(robots, 50.0, seconds)
    key = f"simulator {robots} robots 50 Hz"
    return {f"{key}: CPU [cores]": r["cpu_over_wall"], f"{key}: ticks run [Hz]": r["ticks_hz"],
            f"{key}: tick start interval p99 [ms]": r["node_tick_p99_ms"],
            f"{key}: tick start interval max [ms]": r["node_tick_max_ms"],
            f"{key}: tick start intervals > 30 ms [%]": 100 * r["node_tick_late_share"],
            f"{key}: tick duration median [ms]": r["tick_duration_p50_ms"],
            f"{key}: tick duration p99 [ms]": r["tick_duration_p99_ms"],
            f"{key}: /clock received [Hz]": r["clock_hz"],
            f"{key}: /clock stamp interval p99 [ms]": r["tick_p99_ms"],
            f"{key}: PoseArray received [Hz]": r["received_hz"]}


def latency_round(p: int, goals: int) -> dict[str, float]:
    r = bench_latency.run(p, goals, 0.1)
    key = f"latency p={p}"
    return {f"{key}: goals with a command": r["n"],
            f"{key}: received median [ms]": r["median_ms"], f"{key}: received p99 [ms]": r["p99_ms"],
            f"{key}: received max [ms]": r["max_ms"],
            f"{key}: published median [ms]": r["pub_median_ms"],
            f"{key}: published p99 [ms]": r["pub_p99_ms"], f"{key}: published max [ms]": r["pub_max_ms"],
            f"{key}: planner CPU [cores]": r["planner_cpu"],
            f"{key}: simulator CPU [cores]": r["simulator_cpu"]}


def span(values: list[float]) -> str:
    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return "–"
    lo, hi = min(vals), max(vals)
    digits = 0 if hi >= 1000 else 1 if hi >= 20 else 2 if hi >= 1 else 3
    text = f"{lo:.{digits}f}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}–{hi:.{digits}f}"
    return f"{text} (n={len(vals)})"


def table(results: Results, executors: list[str]) -> str:
    lines = ["| figure | " + " | ".join(executors) + " |", "|---" * (len(executors) + 1) + "|"]
    for metric, by_executor in results.items():
        lines.append(f"| {metric} | " + " | ".join(span(by_executor.get(e, [])) for e in executors) + " |")
    return "\n".join(lines)


def busiest_processes() -> str:
    """The machine's five busiest processes (context for the figures)."""
    lines = subprocess.run(["ps", "-eo", "pcpu,etime,comm", "--sort=-pcpu"], capture_output=True,
                           text=True).stdout.splitlines()[1:6]
    return "; ".join(" ".join(line.split()) for line in lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=4, help="rounds (each runs both executors)")
    parser.add_argument("--executors", nargs="+", default=list(EXECUTORS), choices=EXECUTORS)
    parser.add_argument("--benches", nargs="+", default=["recorder", "simulator", "latency"],
                        choices=["recorder", "simulator", "latency"])
    parser.add_argument("--small-rates", nargs="*", type=float, default=[20000, 30000, 40000])
    parser.add_argument("--large-rates", nargs="*", type=float, default=[400])
    parser.add_argument("--record-seconds", type=float, default=5.0, help="publishing time per rate")
    parser.add_argument("--robots", type=int, nargs="+", default=[10_000])
    parser.add_argument("--sim-seconds", type=float, default=10.0)
    parser.add_argument("--p", type=int, default=3, help="latency: switch budget")
    parser.add_argument("--goals", type=int, default=150, help="latency: goals per run (10 per s)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    print(f"started {started}; load average {os.getloadavg()}; busiest: {busiest_processes()}", flush=True)
    results: Results = {}
    loads: Results = {}
    for rnd in range(args.repeats):
        order = args.executors if rnd % 2 == 0 else args.executors[::-1]
        if rnd == 0 and "recorder" in args.benches and "events" in args.executors and args.small_rates:
            try:
                note(results, "events", unpatched_recorder_check(min(args.small_rates)))
            except RuntimeError as exc:
                print(f"  unpatched check FAILED: {exc!r}", flush=True)
        bare_small = math.nan
        if "recorder" in args.benches:
            bare_small = bench_recorder.bare_loop(84, 100_000)  # 84 B: a 1-pose PoseArray
            for executor in args.executors:  # no DDS, no executor: one figure for both columns
                note(results, executor, {"bare mcap loop, 84 B messages [msg/s]": bare_small})
        for bench in args.benches:
            for executor in order:
                use_executor(executor)
                print(f"round {rnd + 1}/{args.repeats}: {bench} under {executor} "
                      f"(load average {load_average():.2f})", flush=True)
                note(loads, executor, {f"load average (1 min) before {bench}": load_average()})
                try:
                    if bench == "recorder":
                        values = recorder_round(executor, args.small_rates, args.large_rates,
                                                args.record_seconds, bare_small)
                    elif bench == "simulator":
                        values = {k: v for n in args.robots for k, v in simulator_round(n, args.sim_seconds).items()}
                    else:
                        values = latency_round(args.p, args.goals)
                except Exception as exc:  # one failed run (shared machine): counted, not fatal
                    print(f"  FAILED: {exc!r}", flush=True)
                    values = {f"{bench}: failed runs": 1.0}
                print("  " + ", ".join(f"{k}={v:.4g}" for k, v in values.items()), flush=True)
                note(results, executor, values)
    print(f"\nstarted {started}, finished {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; "
          f"load average at the end {os.getloadavg()}; busiest: {busiest_processes()}")
    print(table(results | loads, args.executors))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

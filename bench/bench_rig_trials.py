"""Seeded goal trials on a simulated real rig through the live stack (issue 11's single-robot target).

The trial statistics are now a campaign: ``microdubins trials campaign_rig`` (and
``campaign_pixels`` for ``--pixels``) runs the same rig on the ROS-free closed-loop runner, some
50× faster than real time per core (docs/campaigns.md, docs/benchmarks.md "Campaigns").  This
script stays for what only live processes show: DDS delivery, the nodes' own timing and CPU
share, the exposure → /robots/poses latency, and a cross-check of the runner.

The stack: simulator with coil lag τ = 20 ms, 10 % q/m error, a camera (30 Hz, 66 ms latency,
σ = 0.01 R, 5 % dropout: positions only, the heading never observed), the tracker bridge
estimating the state from it, and the planner (``min_dwell`` 0.1 s, lag-compensated,
closed loop on the estimate, tolerance 0.05 R).  Each trial sends a goal 2-6 R from where the
robot is, in a random direction, and waits for the verdict; the error is measured on
/robots/ground_truth once the robot is at rest.  Prints the success rate (true error ≤ 0.05 R),
the error distribution and the replans.

    python bench/bench_rig_trials.py --goals 100 --seed 1

``--pixels``: the same trials through ``config/camera_sim.yaml`` (issue 18): the simulator
renders mono8 frames (30 Hz, 640×480, 66 ms latency, noise, smear, specks), ``camera_detector``
turns them into /camera/detections, the tracker bridge into /robots/poses, the planner (its
workspace the camera's view, [−6, 6]²) into the field; real-time factor 1 as configured (the
rendering costs), the visualizer off.  Goals are drawn 2-6 R from the robot as above and redrawn
until inside [−5.5, 5.5]² (fleet: also ≥ 1 R from each other, so that two robots at rest are
never one blob); the fleet starts at x = −3, 0, 3.  Also measured, for every /robots/poses
message: its exposure (the image stamp that /camera/detections carries) → /robots/poses, in sim
time (the pose's stamp, the bridge's clock when it published, minus the exposure) and in wall
time (the wall instant the sim clock passed the exposure, from /clock's source timestamps,
→ the pose's source timestamp and its reception here), and the detector's processing time per
frame from its /diagnostics (a mean and a max each second).

    python bench/bench_rig_trials.py --pixels --goals 100 --seed 1
    python bench/bench_rig_trials.py --pixels --fleet --goals 30 --seed 2
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import conftest  # noqa: E402,F401  (loopback DDS, a private domain)
from latency_probe import LatencyProbe  # noqa: E402

from helpers import GroundTruthLog, ready_stack, stack_config, wait_until  # noqa: E402

TAU, R = 0.02, 1.0
CAMERA_SIM = ROOT / "config" / "camera_sim.yaml"
BOX = 5.5  # pixels: goals inside [-BOX, BOX]^2 by default (the planner's workspace is [-6, 6]^2)


FLEET = [("robot1", 0.0, 0.0, 0.0), ("robot2", 3.0, 0.0, 0.0), ("robot3", 6.0, 0.0, 0.0)]
PIXEL_FLEET = [("robot1", -3.0, 0.0, 0.0), ("robot2", 0.0, 0.0, 0.0), ("robot3", 3.0, 0.0, 0.0)]


def config(seed: int, rtf: float, fleet: bool = False) -> dict:
    robots = FLEET if fleet else FLEET[:1]
    extra = {"robot_charge_to_mass": [0.7, 1.0, 1.4]} if fleet else {}
    cfg = stack_config(robots, coil_time_constant=TAU, **extra,  # planner and bridge
                       simulator={"real_time_factor": rtf, "publish_rate": 100.0, "coil_time_constant": TAU,
                                  "charge_to_mass_error": 0.1, "charge_to_mass_seed": seed, "camera_rate": 30.0,
                                  "camera_latency": 0.066, "camera_position_std": 0.01 * R,
                                  "camera_dropout": 0.05, "camera_seed": seed},
                       planner={"goal_tolerance": 0.05 * R, "min_dwell": 0.1, "replan_threshold": 0.1 * R,
                                "max_replans": 40, "p": 0, "command_lead_time": 1.0},
                       nodes={"tracker_bridge": {"module": "microdubins_ros.nodes.tracker_bridge", "enabled": True}})
    cfg["tracker_bridge"] = {"ros__parameters": {"use_sim_time": True, "detection_std": 0.01 * R}}
    return cfg


def pixel_config(seed: int, rtf: float | None, fleet: bool = False) -> dict:
    """config/camera_sim.yaml as shipped but for the seeds, the visualizer (off), ``rtf`` if given,
    and with ``fleet`` three robots (q/m 0.7, 1.0, 1.4) inside the view."""
    cfg = yaml.safe_load(CAMERA_SIM.read_text())
    cfg["launch"]["nodes"]["visualizer"]["enabled"] = False
    sim = cfg["simulator"]["ros__parameters"]
    sim.update({"charge_to_mass_seed": seed, "camera_seed": seed})
    if rtf is not None:
        sim["real_time_factor"] = rtf
    if fleet:
        cfg["/**"]["ros__parameters"].update({
            "robot_names": [r[0] for r in PIXEL_FLEET], "robot_x": [r[1] for r in PIXEL_FLEET],
            "robot_y": [r[2] for r in PIXEL_FLEET], "robot_yaw": [r[3] - 0.5 * math.pi for r in PIXEL_FLEET],
            "robot_radius": [R] * 3, "robot_charge_to_mass": [0.7, 1.0, 1.4]})
    return cfg


def draw_goal(rng: np.random.Generator, here: np.ndarray, box: float | None) -> tuple[np.ndarray, int]:
    """A target 2-6 R from each robot in a random direction; with ``box``, redrawn until inside
    [-box, box]^2 and (several robots) >= 1 R apart.  The targets and the number of redraws."""
    redraws = 0
    while True:
        d, th = rng.uniform(2.0, 6.0, here.shape[0]) * R, rng.uniform(-math.pi, math.pi, here.shape[0])
        goal = here + d[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        if box is None:
            return goal, redraws
        gaps = np.hypot(*(goal[:, None] - goal[None]).transpose(2, 0, 1)) + np.eye(len(goal)) * 1e9
        if np.all(np.abs(goal) <= box) and gaps.min() >= 1.0 * R:
            return goal, redraws
        redraws += 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goals", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rtf", type=float, default=None,
                    help="real-time factor of the simulator (default 10; --pixels: the config's, 1)")
    ap.add_argument("--pixels", action="store_true", help="through config/camera_sim.yaml: rendered frames, "
                    "camera_detector, tracker bridge, the view as the planner's workspace")
    ap.add_argument("--box", type=float, default=BOX, help="--pixels: goals inside [-BOX, BOX]^2 [m]")
    ap.add_argument("--fleet-time-limit", type=float, default=None,
                    help="the planner's fleet_time_limit [s wall] (default: the config's, 2)")
    ap.add_argument("--verdict-timeout", type=float, default=300.0, help="wall seconds a goal may take")
    ap.add_argument("--fleet", action="store_true", help="three robots (q/m 0.7, 1.0, 1.4), one fleet goal a trial")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    cfg = pixel_config(args.seed, args.rtf, args.fleet) if args.pixels \
        else config(args.seed, 10.0 if args.rtf is None else args.rtf, args.fleet)
    if args.fleet_time_limit is not None:
        cfg["planner"]["ros__parameters"]["fleet_time_limit"] = args.fleet_time_limit
    box = args.box if args.pixels else None
    redraws = 0
    print(f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    with tempfile.TemporaryDirectory() as tmp, ready_stack(cfg, Path(tmp), "rig_trials") as (stack, client):
        truth = GroundTruthLog(client.node)
        probe = LatencyProbe(client.node)
        assert wait_until(truth.latest, 20), stack.log()[-2000:]
        wall0 = time.monotonic()
        for k in range(args.goals):
            here = truth.positions()
            goal, n = draw_goal(rng, here, box)
            redraws += n
            gid = client.send_fleet_goal([tuple(g) for g in goal.tolist()]) if args.fleet \
                else client.send_goal(float(goal[0, 0]), float(goal[0, 1]), robot="robot1")
            v = client.verdict(gid, args.verdict_timeout)
            if v is None:
                rows.append(("timeout", math.nan, -1, math.nan))
                print(f"{k:3d} timeout (no verdict in {args.verdict_timeout:g} s)", flush=True)
                continue
            t_end = int(round(float(v.get("t_end", "0")) * 1e9))
            wait_until(lambda t_end=t_end: truth.after(t_end + int(0.5e9)), 10)  # at rest, past the end
            err = float(np.hypot(*(truth.positions() - goal).T).max())  # the worst robot
            rows.append((v["state"], err, int(v.get("replans", -1)), float(v.get("T", "nan"))))
            where = "" if v["state"] == "arrived" else \
                f"  from {np.round(here, 2).tolist()} to {np.round(goal, 2).tolist()}"
            print(f"{k:3d} {v['state']:8s} error {err / R:.4f} R  replans {v.get('replans')}  "
                  f"T {float(v.get('T', 'nan')):.2f} s  {v.get('reason', '')[:300]}{where}", flush=True)
        wall = time.monotonic() - wall0
        latency = probe.report()
        warnings = [ln for ln in stack.log().splitlines() if "WARN" in ln or "ERROR" in ln or "FATAL" in ln]
    errs = np.array([r[1] for r in rows])
    reps = np.array([r[2] for r in rows])
    ok = errs <= 0.05 * R
    states = {s: sum(1 for r in rows if r[0] == s) for s in sorted({r[0] for r in rows})}
    q = np.nanpercentile(errs / R, [50, 90, 95, 99, 100])
    what = "fleet goal sets (3 robots; worst robot)" if args.fleet else "goals"
    print(f"\n{len(rows)} {what} (seed {args.seed}, {wall:.0f} s wall): true error <= 0.05 R on {ok.sum()} "
          f"({100 * ok.mean():.0f} %); verdicts {states}")
    print(f"true final error / R: median {q[0]:.4f}, p90 {q[1]:.4f}, p95 {q[2]:.4f}, p99 {q[3]:.4f}, max {q[4]:.4f}")
    print(f"replans: median {np.median(reps):.0f}, mean {reps.mean():.2f}, max {reps.max()}; "
          f"histogram {np.bincount(np.clip(reps, 0, None)).tolist()}")
    if box is not None:
        print(f"goals redrawn (outside [-{box:g}, {box:g}]^2 or < 1 R apart): {redraws}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print(latency)
    kinds = Counter(re.sub(r"[\d.]+", "#", re.sub(r"^(\[\w+\]) \[(\w+)\] \[[\d.]+\] \[\w+\]:", r"\1 \2", ln))[:90]
                    for ln in warnings)
    print(f"launch log: {len(warnings)} WARN/ERROR/FATAL lines" + "".join(f"\n  {n:4d} x {k}" for k, n in
                                                                          kinds.most_common(12)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Arena benchmark (run by hand): the arena planner vs a multistart NLP on seeded obstacle suites.

    .venv/bin/python bench/bench_arena.py --markdown docs/benchmarks.md

Instances (issue 19): N robots (R = 1 m, turn rates ω = q/m·|B| uniform in [0.6, 1.6] rad/s with
pairwise spacing ≥ 0.4/N, body radius 0.1 m), a workspace, and one arena per suite:

* ``wall``: a wall (0.3 m thick) across the workspace with one gap of 2 m at a random height;
  starts on its left, targets on its right;
* ``channel``: a 2 m wide channel 2 m long between two blocks; starts before it, targets after;
* ``maze``: a maze cell — a walled room (6 m square) with a 2 m door in a random wall; starts
  inside, targets outside beyond the door;
* ``pillars``: 8 random pillars (circles of radius 0.3–0.6 m) and 2 square blocks among starts
  and targets drawn as in bench_fleet (targets start + U[−3, 3]²).

Starts are drawn at least 1.3 m (beyond the body) from every obstacle and the workspace's edges
(room to turn on R = 1 m: nearer, a robot heading into a corner may have no way out at all),
targets 0.3 m, robots 0.3 m apart.  Instance k of a suite with N robots is drawn from ``default_rng([seed,
suite, N, k])`` alone.

The baseline is of the anchors' kind: a multistart NLP with sampled obstacle constraints, here
the planner's own pieces from random starts only (``arena_mend.random_start``: bounded least
squares onto the targets with a hinge penalty on sampled clearance, then SLSQP with sampled
clearance rows, the exact check last) until the same time limit.  Every result of either is
verified here: exact propagation to a residual ≤ 1e-8 R, and ``Limits.violation`` (the exact
arc/obstacle check) must accept it; a result that fails counts as failed and is reported.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
from bench_common import write_section

from microdubins_ros.core.arena import Arena, Circle, Polygon
from microdubins_ros.core.planning import Limits, Problem, solve
from microdubins_ros.core.planning.arena_geometry import Obstacles
from microdubins_ros.core.planning.arena_mend import random_start
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.schedule import Schedule

SUITES = ("wall", "channel", "maze", "pillars")
SIZES = (1, 3, 5, 10)
BODY, APART, RATES = 0.1, 0.3, (0.6, 1.6)
#: Clearance [m] of a start (beyond the body: room to turn, R = 1 m) and of a target from every obstacle.
START_CLEAR, TARGET_CLEAR = 1.3, 0.3
RESIDUAL_TOL = 1e-8


@dataclass
class Instance:
    suite: str
    n: int
    k: int
    problem: Problem


@dataclass
class Outcome:
    ok: bool
    T: float
    time: float
    note: str = ""
    rejected: bool = False  # returned as success but refused by the verification


def rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return Polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float))


def rates(rng: np.random.Generator, n: int) -> np.ndarray:
    while True:
        w = np.sort(rng.uniform(*RATES, n))
        if n < 2 or np.min(np.diff(w)) >= 0.4 / n:
            return rng.permutation(w)


def arena_for(suite: str, rng: np.random.Generator) -> tuple[Arena, tuple[float, float, float, float], object, object]:
    """(arena, workspace, start sampler, target sampler) of one instance of ``suite``."""
    if suite == "wall":
        yc = rng.uniform(-2.0, 2.0)
        arena = Arena([rect(0.0, -6.0, 0.3, yc - 1.0), rect(0.0, yc + 1.0, 0.3, 6.0)], [])
        return arena, (-5.0, -6.0, 5.3, 6.0), lambda: rng.uniform([-4.0, -3.5], [-1.0, 3.5]), \
            lambda: rng.uniform([1.3, -3.5], [4.3, 3.5])
    if suite == "channel":
        arena = Arena([rect(-1.0, -6.0, 1.0, -1.0), rect(-1.0, 1.0, 1.0, 6.0)], [])
        return arena, (-5.0, -6.0, 5.0, 6.0), lambda: rng.uniform([-4.0, -3.0], [-1.5, 3.0]), \
            lambda: rng.uniform([1.5, -3.0], [4.0, 3.0])
    if suite == "maze":
        t, h, d = 0.3, 3.0, 1.0  # wall thickness, half side, half door
        dy = rng.uniform(-1.0, 1.0)
        walls = [rect(-h - t, -h - t, h + t, -h), rect(-h - t, h, h + t, h + t), rect(-h - t, -h, -h, h),
                 rect(h, -h, h + t, dy - d), rect(h, dy + d, h + t, h)]
        turn = int(rng.integers(4))  # the door's wall: rotate the room by a quarter turn
        c, s = np.cos(turn * np.pi / 2), np.sin(turn * np.pi / 2)
        rot = np.array([[c, -s], [s, c]])
        arena = Arena([Polygon(np.round(w.vertices @ rot.T, 12)) for w in walls], [])
        return arena, (-7.0, -7.0, 7.0, 7.0), lambda: rot @ rng.uniform([-2.0, -2.0], [2.0, 2.0]), \
            lambda: rot @ rng.uniform([3.8, -2.0], [6.0, 2.0])
    pillars = [Circle(tuple(rng.uniform(-4.5, 4.5, 2)), float(rng.uniform(0.3, 0.6))) for _ in range(8)]
    blocks = []
    for _ in range(2):
        x, y = rng.uniform(-4.0, 3.0, 2)
        blocks.append(rect(x, y, x + 1.0, y + 1.0))
    return Arena(blocks, pillars), (-6.0, -6.0, 6.0, 6.0), lambda: rng.uniform(-4.5, 4.5, 2), None


def make_instance(suite: str, n: int, k: int, seed: int) -> Instance:
    rng = np.random.default_rng([seed, SUITES.index(suite), n, k])
    arena, ws, start_at, target_at = arena_for(suite, rng)
    obstacles = Obstacles.of(arena)

    def clear(p: np.ndarray, taken: list[np.ndarray], room: float) -> bool:
        inside = ws[0] + room <= p[0] <= ws[2] - room and ws[1] + room <= p[1] <= ws[3] - room
        return inside and obstacles.clearance(p[None])[0] >= room and \
            all(np.hypot(*(p - q)) >= APART for q in taken)
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    while len(starts) < n:
        s = np.asarray(start_at(), dtype=float)
        if not clear(s, starts, BODY + START_CLEAR):
            continue
        g = np.asarray(target_at() if target_at is not None else s + rng.uniform(-3.0, 3.0, 2), dtype=float)
        if clear(g, goals, BODY + TARGET_CLEAR) and np.hypot(*(g - s)) > 0.5:
            starts.append(s)
            goals.append(g)
    st = np.c_[np.array(starts), rng.uniform(-np.pi, np.pi, n)]
    problem = Problem("goal" if n == 1 else "fleet", st, 1.0, rates(rng, n), 1.0, np.array(goals),
                      Limits(workspace=ws, arena=arena), body_radius=BODY)
    return Instance(suite, n, k, problem)


def verify(problem: Problem, schedule: Schedule) -> str | None:
    """Why ``schedule`` is not a solution (residual or the exact limits), or None."""
    end = propagate(problem.starts, problem.radius, problem.charge_to_mass, schedule.durations,
                    schedule.signs.astype(float) * problem.field_magnitude)
    err = float(np.max(np.hypot(*(end[:, :2] - problem.goals).T) / problem.radius))
    if err > RESIDUAL_TOL:
        return f"residual {err:.3g} R"
    return problem.limits.violation(problem, schedule)


def run_ours(inst: Instance, limit: float) -> tuple[Outcome, float, str]:
    t = time.perf_counter()
    res = solve(inst.problem, "arena", time_limit=limit)
    dt = time.perf_counter() - t
    if not res.success:
        return Outcome(False, math.nan, dt, res.message), res.lower_bound, res.message
    why = verify(inst.problem, res.schedule)
    if why:
        return Outcome(False, math.nan, dt, why, rejected=True), res.lower_bound, res.message
    return Outcome(True, res.T, dt, res.message), res.lower_bound, res.message


def run_baseline(inst: Instance, limit: float, seed: int) -> Outcome:
    rng = np.random.default_rng([seed, 99, inst.n, inst.k])
    obstacles = Obstacles.of(inst.problem.limits.arena)
    t0 = time.perf_counter()
    best: Schedule | None = None
    starts = 0
    while time.perf_counter() - t0 < limit:
        starts += 1
        s = random_start(inst.problem, obstacles, rng, t0 + limit)
        if s is not None and (best is None or s.total_time < best.total_time):
            best = s
    dt = time.perf_counter() - t0
    if best is None:
        return Outcome(False, math.nan, dt, f"{starts} starts")
    why = verify(inst.problem, best)
    if why:
        return Outcome(False, math.nan, dt, why, rejected=True)
    return Outcome(True, best.total_time, dt, f"{starts} starts")


def time_limit(n: int) -> float:
    return 60.0 if n >= 10 else 10.0


def fmt(v: float, spec: str = ".3f") -> str:
    return "–" if not math.isfinite(v) else format(v, spec)


def table(rows: list[tuple[Instance, Outcome, Outcome, float, str]]) -> str:
    out = ["| suite | N | inst. | ours solved | ours time median / max [s] | baseline solved | "
           "T ours / baseline median (worst) | T / bound median (max) | bound from | exact check rejected |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r[0].suite, r[0].n) for r in rows}, key=lambda k: (SUITES.index(k[0]), k[1]))
    for suite, n in keys:
        rs = [r for r in rows if r[0].suite == suite and r[0].n == n]
        ours = [r[1] for r in rs]
        base = [r[2] for r in rs]
        lim = time_limit(n)
        solved = sum(o.ok and o.time <= lim * 1.05 for o in ours)
        times = np.array([o.time for o in ours])
        both = [(r[1].T / r[2].T) for r in rs if r[1].ok and r[2].ok]
        gaps = [r[1].T / r[3] for r in rs if r[1].ok and math.isfinite(r[3]) and r[3] > 0]
        kinds = sorted({("visibility" if "visibility graph" in r[4] else "open plane") for r in rs if r[1].ok})
        rej = sum(o.rejected for o in ours) + sum(o.rejected for o in base)
        out.append(f"| {suite} | {n} | {len(rs)} | {100 * solved / len(rs):.0f} % | {np.median(times):.2f} / "
                   f"{times.max():.2f} | {100 * sum(o.ok for o in base) / len(rs):.0f} % | "
                   f"{fmt(float(np.median(both)) if both else math.nan)} ({fmt(max(both) if both else math.nan)}) | "
                   f"{fmt(float(np.median(gaps)) if gaps else math.nan)} ({fmt(max(gaps) if gaps else math.nan)}) | "
                   f"{', '.join(kinds) or '–'} | {rej} |")
    return "\n".join(out)


def name(inst: Instance) -> str:
    return f"{inst.suite} N={inst.n} #{inst.k}"


def verdict(rows: list[tuple[Instance, Outcome, Outcome, float, str]]) -> str:
    lines = []
    small = [r for r in rows if r[0].n <= 5]
    big = [r for r in rows if r[0].n >= 10]
    s_ok = sum(r[1].ok and r[1].time <= 10.5 for r in small)
    lines.append(f"* N ≤ 5: {s_ok}/{len(small)} solved within 10 s (target 100 %): "
                 f"{'met' if small and s_ok == len(small) else 'not met'}.")
    if big:
        b_ok = sum(r[1].ok and r[1].time <= 63.0 for r in big)
        lines.append(f"* N = 10: {b_ok}/{len(big)} solved within 60 s (target ≥ 90 %): "
                     f"{'met' if b_ok >= 0.9 * len(big) else 'not met'}.")
    worse = [r for r in rows if r[1].ok and r[2].ok and r[1].T > r[2].T * (1 + 1e-6)]
    both = sum(r[1].ok and r[2].ok for r in rows)
    which = ", ".join(name(r[0]) for r in worse)
    lines.append(f"* T no worse than the baseline where both solve: {both - len(worse)}/{both} instances"
                 f"{' (met)' if not worse else f' (not met: {which})'}.")
    rej = sum(r[1].rejected for r in rows)
    lines.append(f"* The exact check rejected {rej} of the planner's returned schedules"
                 f"{' (met)' if rej == 0 else ' (NOT met)'}.")
    base_only = [r for r in rows if r[2].ok and not r[1].ok]
    if base_only:
        lines.append(f"* Solved by the baseline only: {', '.join(name(r[0]) for r in base_only)}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", nargs="*", default=list(SUITES), choices=SUITES)
    ap.add_argument("--n", nargs="*", type=int, default=list(SIZES))
    ap.add_argument("--instances", type=int, default=3, help="instances per suite and N (default 3)")
    ap.add_argument("--instances-10", type=int, default=None, help="instances for N >= 10 (default: --instances)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--markdown", help="write the section into this Markdown file (docs/benchmarks.md)")
    args = ap.parse_args(argv)
    rows = []
    began = time.time()
    load0 = os.getloadavg()
    for suite in args.suite:
        for n in args.n:
            count = args.instances if n < 10 or args.instances_10 is None else args.instances_10
            for k in range(count):
                inst = make_instance(suite, n, k, args.seed)
                ours, bound, msg = run_ours(inst, time_limit(n))
                base = Outcome(False, math.nan, 0.0) if args.no_baseline else \
                    run_baseline(inst, time_limit(n), args.seed)
                rows.append((inst, ours, base, bound, msg))
                print(f"{suite} N={n} #{k}: ours {'ok' if ours.ok else 'FAIL'} T={fmt(ours.T)} in {ours.time:.2f} s "
                      f"(bound {fmt(bound)}); baseline {'ok' if base.ok else 'fail'} T={fmt(base.T)} "
                      f"| {ours.note[:150]}", flush=True)
    load1 = os.getloadavg()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    cmd = "bench/bench_arena.py " + " ".join(argv if argv is not None else sys.argv[1:])
    body = "\n".join([
        "## Arenas: planning among obstacles (issue 19)", "",
        f"`{cmd.strip()}` at commit `{commit}`, {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{load0[0]:.2f} at the start and {load1[0]:.2f} at the end (the machine was shared), "
        f"{(time.time() - began) / 60:.1f} min. Time limits: 10 s (N ≤ 5), 60 s (N = 10), the same for the baseline "
        "(multistart least squares + SLSQP with sampled clearance rows from random starts, see the script's "
        "docstring). "
        "T / bound: the planner's T over its reported lower bound (the larger of the open-plane bound and the "
        "visibility-graph bound).", "",
        table(rows), "", verdict(rows)])
    print(body)
    if args.markdown:
        write_section(args.markdown, body, "<!-- arena:begin -->", "<!-- arena:end -->")


if __name__ == "__main__":
    main()

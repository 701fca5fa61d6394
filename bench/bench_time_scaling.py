"""The one-robot terminal constraint SLSQP evaluates, and what it costs a min_dwell plan (run by hand).

    .venv/bin/python bench/bench_time_scaling.py [--goals 20] [--seed 1]

Part 1: µs per call of ``time_scaling.single_robot_constraint`` (scalar, arc by arc) against the
same arithmetic through the N-robot ``end_points_and_jacobian`` (numpy), for 2, 6 and 12 arcs,
and the largest difference of their values and Jacobians over random θ (0: the same numbers).
Part 2: plans of one robot (R = 1 m, q/m = 1, |B| = 1 T) from (0, 0, 0) to random goals 2–6 R
away with ``min_dwell`` 0.1 s (the issue-11 rig's: the closed form's optimum often has a shorter
arc, so the planner runs SLSQP over each arc count), ``p`` auto: median and total planning time
with each constraint, and whether both found the same T.  Figures: docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from microdubins_ros.core import time_scaling  # noqa: E402
from microdubins_ros.core.planning import solve  # noqa: E402
from microdubins_ros.core.planning.limits import Limits  # noqa: E402
from microdubins_ros.core.planning.problem import Problem  # noqa: E402

SCALAR = time_scaling.single_robot_constraint


def vectorised(x0: float, y0: float, alpha0: float, gx: float, gy: float, signs: np.ndarray):  # type: ignore[no-untyped-def]
    """The constraint through the N-robot numpy code (what it was before the scalar form)."""
    start, goal = np.array([[x0, y0, alpha0]]), np.array([gx, gy])

    def c(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        end, jac = time_scaling.end_points_and_jacobian(theta, signs, start, 1.0, 1.0)
        return end[0] - goal, jac[0]
    return c


def per_call(make, n: int, calls: int = 20000) -> float:  # type: ignore[no-untyped-def]
    signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    c, theta = make(0.0, 0.0, 0.0, 4.0, 4.0, signs), np.ones(n)
    t0 = time.perf_counter()
    for _ in range(calls):
        c(theta)
    return (time.perf_counter() - t0) / calls * 1e6


def largest_difference(rng: np.random.Generator) -> float:
    worst = 0.0
    for n in range(1, 13):
        for _ in range(200):
            st, g = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 2)
            signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * rng.choice([-1.0, 1.0])
            theta = rng.uniform(0, 7, n)
            (va, ja), (vb, jb) = SCALAR(*st, *g, signs)(theta), vectorised(*st, *g, signs)(theta)
            worst = max(worst, float(np.abs(va - vb).max()), float(np.abs(ja - jb).max()))
    return worst


def plans(goals: np.ndarray) -> tuple[list[float], list[float]]:
    """(planning times [ms], T [s]) of each goal with min_dwell 0.1 s."""
    times, Ts = [], []
    for gx, gy in goals:
        problem = Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.array([[gx, gy]]),
                          limits=Limits(min_dwell=0.1))
        t0 = time.perf_counter()
        res = solve(problem, "exact", p="auto")
        times.append((time.perf_counter() - t0) * 1e3)
        Ts.append(res.T)
    return times, Ts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print("| arcs | scalar [µs/call] | numpy [µs/call] | ratio |\n|---|---|---|---|")
    for n in (2, 6, 12):
        a, b = per_call(SCALAR, n), per_call(vectorised, n)
        print(f"| {n} | {a:.1f} | {b:.1f} | {b / a:.1f}× |")
    print(f"largest difference of value or Jacobian over 2,400 random θ: {largest_difference(rng):.3g}")
    d = rng.uniform(2.0, 6.0, args.goals)
    th = rng.uniform(-math.pi, math.pi, args.goals)
    goals = np.column_stack([d * np.cos(th), d * np.sin(th)])
    fast, T_fast = plans(goals)
    time_scaling.single_robot_constraint = vectorised  # type: ignore[assignment]
    import microdubins_ros.core.planning.point_exact as point_exact
    point_exact.single_robot_constraint = vectorised  # type: ignore[assignment]
    try:
        slow, T_slow = plans(goals)
    finally:
        time_scaling.single_robot_constraint = SCALAR
        point_exact.single_robot_constraint = SCALAR
    same = sum(abs(a - b) <= 1e-12 for a, b in zip(T_fast, T_slow, strict=True))
    print(f"\n{args.goals} min_dwell plans (p auto): scalar median {statistics.median(fast):.0f} ms "
          f"(total {sum(fast) / 1e3:.2f} s), numpy median {statistics.median(slow):.0f} ms "
          f"(total {sum(slow) / 1e3:.2f} s); same T in {same} of {args.goals}")


if __name__ == "__main__":
    main()

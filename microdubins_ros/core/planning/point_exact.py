"""One robot to a point, exactly: the closed-form global optimum of paper IV-A for each p.

The candidates of ``min_time_exact`` (all KKT points: a first arc, then equal arcs) are
enumerated for both first directions; the best is the global optimum for that p.  The lower
bound is the shortest Dubins path to the point (``dubins``).
"""
from __future__ import annotations

import math
import sys
import time
from typing import Callable

import numpy as np

from ..dubins import dubins_point_bound
from ..min_time_exact import best_candidate, start_centre
from ..schedule import Schedule
from .problem import Options, Problem
from .result import PlanResult, failed, finished
from .switch_budget import Attempt, OutOfReach, choose_p

METHOD = "exact"
#: Goals farther than this many radii are refused before any arithmetic that could overflow
#: (2p arcs move a robot at most 4pR, so no p below 2.5e8 reaches them).
FAR_RADII = 1e9


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.n == 1 and problem.goals is not None else "one robot with one goal"


def smallest_p(x0: float, y0: float, alpha0: float, gx: float, gy: float,
               free_first: bool = False) -> int:
    """Smallest p whose 2p arcs reach the goal (unit radius): from the ring R ≤ |G − C1| ≤ (2k+1)R."""
    best = math.inf
    for s in (1, -1):
        cx, cy = start_centre(x0, y0, alpha0, s)
        d = math.hypot(gx - cx, gy - cy)
        if d < 1.0 - 1e-12:
            continue
        k = max(1, math.ceil((d - 1.0) / 2.0 - 1e-12))
        extra = 1 if (s == 1 or free_first) else 2  # arcs besides the k: the first (and θ_1 = 0)
        best = min(best, math.ceil((k + extra) / 2))
    return int(best)


def unit_problem(problem: Problem) -> tuple[tuple[float, float, float, float, float], float]:
    """((x0, y0, α0, gx, gy) divided by R, turn rate ω) of a one-robot problem."""
    R = float(problem.radius[0])
    x0, y0, a0 = problem.starts[0]
    gx, gy = problem.goals[0]
    if math.hypot(gx - x0, gy - y0) <= 1e-9 * R:
        raise ValueError("goal coincides with the start")
    return (x0 / R, y0 / R, a0, gx / R, gy / R), float(problem.omega[0])


def plan_with(problem: Problem, options: Options, method: str,
              solve_at: Callable[[tuple[float, ...], int], Attempt]) -> PlanResult:
    """The shared frame of one-robot planners: reach check, p choice, bound, result."""
    t0 = time.perf_counter()
    unit, omega = unit_problem(problem)
    distance = math.hypot(unit[3] - unit[0], unit[4] - unit[1])  # in radii; inf past ~1.8e308
    if not distance <= FAR_RADII:
        budget = options.p_max if options.p == "auto" else options.p
        away = distance * float(problem.radius[0])
        away_text = f"{away:.3g} m" if math.isfinite(away) else f"more than {sys.float_info.max:.3g} m"
        return failed(problem, method, budget, f"goal is {away_text} away: beyond reach for p <= {budget} "
                                               f"(2p arcs reach at most {4 * budget * problem.radius[0]:.3g} m)",
                      math.nan, t0)
    need = smallest_p(*unit, options.free_first)
    bound = dubins_point_bound(*unit) / omega
    try:
        p, att = choose_p(lambda pp: solve_at(unit, pp), options, need)
    except OutOfReach as exc:
        return failed(problem, method, exc.p, str(exc), bound, t0, min_p=need)
    if not math.isfinite(att.T):
        return failed(problem, method, p, f"planner failed: {att.message}", bound, t0, min_p=need)
    schedule = Schedule.from_theta(att.theta / omega, att.first_sign)
    return finished(problem, method, schedule, att.theta, att.first_sign, p, att.message, bound, t0,
                    min_p=need, nit=att.nit)


def closed_form(unit: tuple[float, float, float, float, float], p: int, free_first: bool) -> Attempt:
    """The best closed-form candidate for budget p, as θ padded to 2p (a −1 start gets θ_1 = 0)."""
    c = best_candidate(*unit, p, free_first)
    if c is None:
        return Attempt.none(p, "unreachable")
    th, first = c.theta(), c.first_sign
    if first == -1 and not free_first:
        th, first = np.concatenate([[0.0], th]), 1
    return Attempt(np.concatenate([th, np.zeros(2 * p - th.size)]), first, c.T, 0, "closed form")


def plan(problem: Problem, options: Options) -> PlanResult:
    """Minimum-time schedule taking the one robot of ``problem`` to its goal (global for each p)."""
    return plan_with(problem, options, METHOD, lambda unit, p: closed_form(unit, p, options.free_first))

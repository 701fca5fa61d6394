"""One robot to a point by the paper's method: time-scaled NLP solved by SLSQP from random starts.

Local: each start finds a local optimum; ``Options.starts`` random starts (seeded) and both
first directions with ``free_first``.  The exact planner (``point_exact``) is the reference.
With ``min_dwell`` every arc is bounded below by it, over every arc count 1..2p (an arc is
either absent or at least min_dwell long); other limits are checked on the result.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..time_scaling import multistart, random_seeds, single_robot_constraint
from ..units import TWO_PI
from .point_exact import ArcLimits, ArcSearch, plan_with, point_dwell_search, supports
from .problem import Options, Problem
from .result import PlanResult
from .switch_budget import Attempt

METHOD = "sqp"
__all__ = ["METHOD", "plan", "supports"]  # supports: the same problems as the exact planner


def slsqp(unit: tuple[float, float, float, float, float], p: int, options: Options) -> Attempt:
    """Best feasible SLSQP solution over the random starts (θ in scaled time)."""
    best: Attempt | None = None
    for first in ((1, -1) if options.free_first else (1,)):
        signs = first * (1.0 - 2.0 * (np.arange(2 * p) % 2))
        con = single_robot_constraint(*unit, signs)
        seeds = random_seeds(2 * p, options.starts, np.random.default_rng(options.seed))
        out = multistart(con, 2 * p, seeds, TWO_PI)
        if out.success and (best is None or out.T < best.T):
            best = Attempt(out.theta, first, out.T, out.nit, out.message)
    return best or Attempt.none(p, "SLSQP found no feasible point")


def plan(problem: Problem, options: Options) -> PlanResult:
    """Minimum-time schedule for one robot by time-scaled SLSQP (local; best of the starts)."""
    searches: dict[ArcLimits, ArcSearch] = {}

    def solve_at(unit: tuple[float, float, float, float, float], p: int, limits: ArcLimits) -> Attempt:
        if limits.dwell <= 0:
            return slsqp(unit, p, options)
        att = (searches.get(limits) or searches.setdefault(limits, point_dwell_search(unit, limits, options))).best(p)
        return replace(att, message=f"{att.message} (local)")
    return plan_with(problem, options, METHOD, solve_at)

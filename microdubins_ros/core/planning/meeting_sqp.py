"""Robots meet by the paper's method (eq. 18 for N robots): time-scaled SLSQP from random starts.

Works for any robots, including different q/m (different turn rates), where no closed form is
known.  Local: the best of ``Options.starts`` seeded random starts; no lower bound.
With ``min_dwell`` [s] every arc is bounded below by it, over every arc count 1..2p (an arc is
either absent or at least min_dwell long); min_distance > 0 cannot hold for robots that meet;
the other limits are checked on the result (``limits.enforce``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..schedule import Schedule
from ..time_scaling import meeting_constraint, multistart, random_seeds
from ..units import TWO_PI
from .limits import enforce
from .meeting_exact import meeting_limits
from .point_exact import ArcSearch
from .problem import Options, Problem
from .result import PlanResult, failed, finished
from .switch_budget import Attempt, choose_p

METHOD = "sqp"


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.n >= 2 else "a rendezvous needs at least two robots"


def plan(problem: Problem, options: Options) -> PlanResult:
    """Meeting schedule by SLSQP; θ in the result is scaled by the first robot's turn rate."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(reason)
    why = meeting_limits(problem)
    if why:
        return failed(problem, METHOD, 1 if options.p == "auto" else int(options.p), why, math.nan, t0,
                      bound_kind="")
    omega = problem.omega
    upper = TWO_PI / float(omega.min())
    rng = np.random.default_rng(options.seed)
    dwell = problem.limits.min_dwell
    search = meeting_dwell_search(problem, options, upper) if dwell > 0 else None

    def solve_at(p: int) -> Attempt:
        if search is not None:
            return search.best(p)
        best: Attempt | None = None
        for first in ((1, -1) if options.free_first else (1,)):
            signs = first * (1.0 - 2.0 * (np.arange(2 * p) % 2))
            con = meeting_constraint(problem.starts, problem.radius, omega, signs)
            out = multistart(con, 2 * p, random_seeds(2 * p, options.starts, rng, upper), upper)
            if out.success and (best is None or out.T < best.T):
                best = Attempt(out.theta, first, out.T, out.nit, out.message)
        return best or Attempt.none(p, "no meeting schedule found")

    p, att = choose_p(solve_at, options, 1, "meeting")
    if not math.isfinite(att.T):
        return failed(problem, METHOD, p, att.message, math.nan, t0, bound_kind="")
    rates = "robots turn at different rates: " if np.ptp(omega) > 0 else ""
    how = f"{att.message} = {dwell:g} s" if search is not None else "SLSQP"
    return enforce(problem, finished(problem, METHOD, Schedule.from_theta(att.theta, att.first_sign),
                                     att.theta * float(omega[0]), att.first_sign, p,
                                     f"{rates}{how}, best of {options.starts} starts (local method)",
                                     math.nan, t0, bound_kind="", nit=att.nit))


def meeting_dwell_search(problem: Problem, options: Options, turn: float) -> ArcSearch:
    """The meeting's ``ArcSearch`` in seconds: every arc in [min_dwell, min_dwell + ``turn``]."""
    d = problem.limits.min_dwell
    return ArcSearch(lambda signs: meeting_constraint(problem.starts, problem.radius, problem.omega, signs),
                     2 * (problem.n - 1), d, d + turn, problem.limits.max_segments, options.free_first,
                     options.starts, options.seed)

"""Robots meet by the paper's method (eq. 18 for N robots): time-scaled SLSQP from random starts.

Works for any robots, including different q/m (different turn rates), where no closed form is
known.  Local: the best of ``Options.starts`` seeded random starts; no lower bound.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..schedule import Schedule
from ..time_scaling import meeting_constraint, multistart, random_seeds
from ..units import TWO_PI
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
    omega = problem.omega
    upper = TWO_PI / float(omega.min())
    rng = np.random.default_rng(options.seed)

    def solve_at(p: int) -> Attempt:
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
    return finished(problem, METHOD, Schedule.from_theta(att.theta, att.first_sign), att.theta * float(omega[0]),
                    att.first_sign, p, f"{rates}SLSQP, best of {options.starts} starts (local method)",
                    math.nan, t0, bound_kind="", nit=att.nit)

"""Robots with one q/m meet in minimum time, exactly: reduced to one unit robot reaching a point.

Robots with the same q/m share α(t) − α(0), so robot j's displacement is its own rotation and
scale of one common unit displacement D(θ): P_j(T) = P_j + R_j e^{iα_j} D (complex notation).
Meeting of robots 1 and j is the linear condition (R_1 e^{iα_1} − R_j e^{iα_j}) D = P_j − P_1,
so N robots can meet only if all these give the same D; the minimum-time meeting is then the
point-reaching problem of a unit robot from (0, 0, α = 0) to D (``point_exact``: global, with
its Dubins bound).

Limits: min_dwell and max_segments pass to the reduced point problem (the same turn rate, so
the same seconds; see ``point_exact``); min_distance > 0 cannot hold for robots that meet;
start states and the workspace are checked on the result (``limits.enforce``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..schedule import Schedule
from ..units import FloatArray
from . import point_exact
from .limits import Limits, enforce
from .problem import Options, Problem
from .result import PlanResult, failed, finished

METHOD = "exact"


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    if problem.n < 2:
        return "a rendezvous needs at least two robots"
    if not np.allclose(problem.charge_to_mass, problem.charge_to_mass[0], rtol=1e-12, atol=0.0):
        return "robots turn at different rates (no closed form)"
    return None


def common_displacement(starts: FloatArray, radii: FloatArray, tol: float = 1e-9) -> complex | None:
    """The unit displacement D every robot must make for all to meet, or None if none is needed.

    Raises ValueError with the reason when the robots can never meet (lockstep robots apart,
    or two pairs that demand different D).
    """
    z = starts[:, 0] + 1j * starts[:, 1]
    m = radii * np.exp(1j * starts[:, 2])
    scale = max(1.0, float(np.max(np.abs(z - z[0]))), float(np.max(radii)))
    found: complex | None = None
    first_j = 0
    for j in range(1, len(z)):
        mj, delta = m[0] - m[j], z[j] - z[0]
        if abs(mj) <= tol * float(np.max(radii)):
            if abs(delta) > tol * scale:
                raise ValueError(f"robots 1 and {j + 1} move in lockstep (same R and heading) "
                                 "but start apart: they can never meet")
            continue
        dj = complex(delta / mj)
        if found is None:
            found, first_j = dj, j
        elif abs(dj - found) > 1e-7 * max(1.0, abs(found)):
            raise ValueError(f"meeting is impossible: robots 1-{first_j + 1} and 1-{j + 1} need "
                             "different common displacements")
    return found


def reduced(problem: Problem, d: complex) -> Problem:
    """The unit robot's point problem: from (0, 0, α = 0) to D, with the robots' q/m and |B| and
    the limits on the field (min_dwell, max_segments)."""
    lim = problem.limits
    return Problem("goal", np.zeros((1, 3)), np.ones(1), problem.charge_to_mass[:1], problem.field_magnitude,
                   np.array([[d.real, d.imag]]), Limits(min_dwell=lim.min_dwell, max_segments=lim.max_segments))


def meeting_limits(problem: Problem) -> str | None:
    """Why ``problem.limits`` rule out any meeting before planning (start states, a dwell too long
    for float arcs, min_distance), or None."""
    start = problem.limits.start_violation(problem)
    if start is not None:
        return str(start)
    if why := point_exact.dwell_too_long(problem):
        return why
    if problem.limits.min_distance > 0:
        return (f"min_distance = {problem.limits.min_distance:g} m cannot hold: a rendezvous ends with the "
                "robots at one point")
    return None


def plan(problem: Problem, options: Options) -> PlanResult:
    """Minimum-time meeting of robots with one q/m (global for each p)."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(f"exact rendezvous: {reason}")
    budget = 1 if options.p == "auto" else int(options.p)
    why = meeting_limits(problem)
    if why:
        return failed(problem, METHOD, budget, why, math.nan, t0)
    d = common_displacement(problem.starts, problem.radius)
    if d is None or abs(d) <= 1e-12:
        return finished(problem, METHOD, Schedule(np.zeros(0), np.zeros(0)), np.zeros(2 * budget), 1, budget,
                        "robots already together", 0.0, t0)
    red = point_exact.plan(reduced(problem, d), options)
    if not red.success:
        return failed(problem, METHOD, red.p, red.message, red.lower_bound, t0, min_p=red.min_p)
    return enforce(problem, finished(problem, METHOD, red.schedule, red.theta, red.first_sign, red.p,
                                     f"exact: common displacement D = ({d.real:.6g}, {d.imag:.6g}); {red.message}",
                                     red.lower_bound, t0, min_p=red.min_p))


__all__ = ["METHOD", "plan", "supports", "common_displacement", "meeting_limits"]

"""Robots with one q/m meet in minimum time, exactly: reduced to one unit robot reaching a point.

Robots with the same q/m share α(t) − α(0), so robot j's displacement is its own rotation and
scale of one common unit displacement D(θ): P_j(T) = P_j + R_j e^{iα_j} D (complex notation).
Meeting of robots 1 and j is the linear condition (R_1 e^{iα_1} − R_j e^{iα_j}) D = P_j − P_1,
so N robots can meet only if all these give the same D; the minimum-time meeting is then the
point-reaching problem of a unit robot from (0, 0, α = 0) to D (``point_exact``: global, with
its Dubins bound).
"""
from __future__ import annotations

import time

import numpy as np

from ..schedule import Schedule
from . import point_exact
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


def common_displacement(starts: np.ndarray, radii: np.ndarray, tol: float = 1e-9) -> complex | None:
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
    """The unit robot's point problem: from (0, 0, α = 0) to D, with the robots' q/m and |B|."""
    return Problem("goal", np.zeros((1, 3)), 1.0, problem.charge_to_mass[:1], problem.field_magnitude,
                   np.array([[d.real, d.imag]]))


def plan(problem: Problem, options: Options) -> PlanResult:
    """Minimum-time meeting of robots with one q/m (global for each p)."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(f"exact rendezvous: {reason}")
    d = common_displacement(problem.starts, problem.radius)
    if d is None or abs(d) <= 1e-12:
        p = 1 if options.p == "auto" else int(options.p)
        return finished(problem, METHOD, Schedule(np.zeros(0), np.zeros(0)), np.zeros(2 * p), 1, p,
                        "robots already together", 0.0, t0)
    red = point_exact.plan(reduced(problem, d), options)
    if not red.success:
        return failed(problem, METHOD, red.p, red.message, red.lower_bound, t0, min_p=red.min_p)
    return finished(problem, METHOD, red.schedule, red.theta, red.first_sign, red.p,
                    f"exact: common displacement D = ({d.real:.6g}, {d.imag:.6g}); {red.message}",
                    red.lower_bound, t0, min_p=red.min_p)


__all__ = ["METHOD", "plan", "supports", "common_displacement"]

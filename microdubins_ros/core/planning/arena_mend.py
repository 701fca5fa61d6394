"""Mending and shortening a schedule among obstacles: SLSQP with sampled clearance rows.

``path_constraints.limit_polish`` with one more kind of row: at samples along every arc, each
robot's signed distance to each nearby obstacle minus its body radius stays ≥ a margin.  Rounds
of finer samples follow until the exact check (``problem.limits.violation``) accepts the result,
which is the only word on whether it is clear.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import least_squares, minimize

from ..schedule import Schedule
from ..time_scaling import newton_polish
from ..units import FloatArray, IntArray
from .arena_geometry import Obstacles, body_radius
from .fleet_candidate import TerminalConstraint
from .path_constraints import PathConstraint, PathPenalty, sample_points, stop_at
from .problem import Problem

#: Samples per arc in each round, and the clearance margin of each round [relative to the largest R].
ROUNDS = ((8, 0.05), (16, 0.04), (24, 0.06))
#: Rows kept: (sample, robot, obstacle) within this many radii of contact at the round's start,
#: at most ``MAX_ROWS`` of them (the nearest; SLSQP's subproblem grows with rows × durations).
NEAR = 0.75
MAX_ROWS = 400
#: Schedules of fewer than this many arcs per (target + 1) are ``split`` first; the short arcs' turn [rad].
SPLIT_BELOW = 4
SPLIT_TURN = 0.02
#: Schedules of more segments are not mended (one SLSQP iteration would take seconds).
MAX_DURATIONS = 80


class ClearanceRows:
    """g(θ) = (d(P) − r − margin) / R ≥ 0 at sampled points P of every robot's arcs, for the
    obstacles near them when the round began (``select``), with the Jacobian."""

    def __init__(self, problem: Problem, obstacles: Obstacles, n: int, first: int, samples: int,
                 margin: float) -> None:
        self.signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
        self.problem, self.obstacles = problem, obstacles
        self.fractions = np.arange(0, samples + 1) / samples
        self.scale = float(problem.radius.max())
        self.body = body_radius(problem)
        self.margin = margin * self.scale
        self.rows: tuple[IntArray, IntArray] | None = None  # (flat point index, obstacle)
        self._key: bytes | None = None

    def _points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        p = self.problem
        pts, jac = sample_points(x, self.signs, p.starts, p.radius, p.omega, self.fractions)
        return pts.reshape(-1, 2), jac.reshape(-1, 2, x.size)

    def select(self, x: FloatArray) -> int:
        """Keep the (point, obstacle) pairs within ``NEAR`` radii of contact at ``x``; how many."""
        pts, _ = self._points(x)
        d, _ = self.obstacles.distances(pts)
        robot = np.arange(pts.shape[0]) % self.problem.n
        gap = d - self.body[robot][:, None]
        k, o = np.nonzero(gap < NEAR * self.scale)
        if k.size > MAX_ROWS:
            nearest = np.argsort(gap[k, o])[:MAX_ROWS]
            k, o = k[nearest], o[nearest]
        self.rows = (k, o)
        self._key = None
        return int(k.size)

    def __call__(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = x.tobytes()
        if self._key != key:
            assert self.rows is not None
            k, o = self.rows
            pts, jac = self._points(x)
            d, g = self.obstacles.distances(pts[np.unique(k)]) if k.size else (np.zeros((0, 0)), None)
            if k.size:
                uniq, inv = np.unique(k, return_inverse=True)
                dk, gk = d[inv, o], g[inv, o]  # type: ignore[index]
                robot = k % self.problem.n
                val = (dk - self.body[robot] - self.margin) / self.scale
                jv = np.einsum("kc,kcn->kn", gk, jac[k]) / self.scale
            else:
                val, jv = np.zeros(0), np.zeros((0, x.size))
            self._key, self._val = key, (val, jv)
        return self._val


def for_rows(problem: Problem) -> Problem:
    """``problem`` with its workspace shrunk by the largest body radius, for the sampled rows of
    ``path_constraints`` (which know no bodies; the exact check shrinks it per robot)."""
    w, b = problem.limits.workspace, float(np.max(body_radius(problem), initial=0.0))
    if w is None or b <= 0:
        return problem
    box = (w[0] + b, w[1] + b, w[2] - b, w[3] - b)
    if not (box[0] < box[2] and box[1] < box[3]):
        return problem
    return dataclasses.replace(problem, limits=dataclasses.replace(problem.limits, workspace=box))


def split(schedule: Schedule, short: float) -> Schedule:
    """Every arc d as d/2, a ``short`` arc the other way, d/2: nearly the same path with room for
    SLSQP to bend it (a leg of two arcs has as many durations as equalities, none to spare)."""
    seg: list[tuple[float, int]] = []
    for d, s in zip(schedule.durations, schedule.signs.tolist(), strict=True):
        seg += [(0.5 * float(d), s), (short, -s), (0.5 * float(d), s)]
    return Schedule.from_segments(seg)


def mend(problem: Problem, obstacles: Obstacles, schedule: Schedule, deadline: float,
         max_growth: float = math.inf, maxiter: int = 60) -> Schedule | None:
    """A schedule near ``schedule`` (same direction pattern) that reaches the targets, keeps
    clear of every obstacle and within the other path limits, as short as SLSQP makes it; None
    unless the exact check accepts one (or if it grows beyond ``max_growth`` times)."""
    c = schedule.compressed()
    if c.durations.size == 0 or np.any(c.signs == 0):
        return None
    targets = int(problem.targeted.sum())
    if c.durations.size < SPLIT_BELOW * (targets + 1):
        c = split(c, max(problem.limits.min_dwell, SPLIT_TURN / float(problem.omega.max())))
    x0 = c.durations.copy()
    n, first = x0.size, int(c.signs[0])
    if 2 * targets >= n or n > MAX_DURATIONS:  # SLSQP needs more durations than equalities
        return None
    limits = problem.limits
    lower = limits.min_dwell
    upper = max(2.0 * float(x0.sum()), float(x0.max())) + 2 * math.pi / float(problem.omega.min())
    terminal = TerminalConstraint(problem, n, first)
    ones = np.ones(n)
    x = np.clip(x0, lower, upper)
    path_limits = limits.workspace is not None or limits.min_distance > 0
    probe = clearance_penalty(problem, obstacles, Schedule.from_theta(x, first).signs.astype(float),
                              np.arange(1, ROUNDS[0][0] + 1) / ROUNDS[0][0])
    if np.any(probe(x)[0] < 0):  # SLSQP from a point inside an obstacle often finds no feasible step
        x = penalized_fit(problem, obstacles, first, x, lower, upper, deadline)
    for samples, margin in ROUNDS:
        if time.perf_counter() > deadline:
            return None
        rows = ClearanceRows(problem, obstacles, n, first, samples, margin)
        rows.select(x)
        cons = [{"type": "eq", "fun": lambda v: terminal(v)[0], "jac": lambda v: terminal(v)[1]},
                {"type": "ineq", "fun": lambda v, r=rows: r(v)[0], "jac": lambda v, r=rows: r(v)[1]}]
        if path_limits:
            path = PathConstraint(for_rows(problem), n, first, samples, margin)
            if path.select(x, NEAR) > 0:  # (the rows near their limit: a workspace has 4 per sample)
                cons.append({"type": "ineq", "fun": lambda v, q=path: q(v)[0], "jac": lambda v, q=path: q(v)[1]})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(lambda v: float(v.sum()), x, jac=lambda v: ones, method="SLSQP",  # type: ignore[call-overload]
                           bounds=[(lower, upper)] * n, constraints=cons,
                           options={"ftol": 1e-10, "maxiter": maxiter}, callback=stop_at(deadline))
        y = np.asarray(res.x, dtype=float)
        if not np.all(np.isfinite(y)) or y.sum() > max_growth * float(x0.sum()):
            return None
        y = newton_polish(terminal, np.clip(y, lower, upper), lower, upper)
        out = Schedule.from_theta(y, first)
        if terminal.residual(y) <= terminal.tol and limits.violation(problem, out.compressed()) is None:
            return out
        x = y
    return None


#: ``fit_around``: samples per arc of the clearance penalty, its weight, least-squares evaluations.
PENALTY_SAMPLES = 4
PENALTY_WEIGHT = 1.0
FIT_EVALS = 40
#: Obstacles farther than this [R] from every sample of the start of a fit get no residuals.
PENALTY_NEAR = 1.0


def clearance_penalty(problem: Problem, obstacles: Obstacles, signs: FloatArray, fractions: FloatArray,
                      near: FloatArray | None = None) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """Hinge residuals min(0, d − r) / R of every sampled point against every obstacle (those
    ``near`` a path at durations ``near``, if given), with the Jacobian (a fixed count: least
    squares needs one), for durations with directions ``signs``."""
    scale = float(problem.radius.max())
    body = body_radius(problem)

    def sampled(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        pts, jac = sample_points(x, signs, problem.starts, problem.radius, problem.omega, fractions)
        return pts.reshape(-1, 2), jac.reshape(-1, 2, x.size)
    keep = np.arange(obstacles.count)
    if near is not None:
        d0, _ = obstacles.distances(sampled(near)[0])
        keep = np.flatnonzero(np.min(d0, axis=0, initial=np.inf) < PENALTY_NEAR * scale)

    def fun(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        pts, jac = sampled(x)
        d, g = obstacles.distances(pts)
        d, g = d[:, keep], g[:, keep]
        robot = np.arange(pts.shape[0]) % problem.n
        gap = (d - body[robot][:, None]) / scale
        out = gap < 0
        val = np.where(out, gap, 0.0).reshape(-1)
        jv = np.einsum("koc,kcn->kon", g, jac) / scale
        return val, np.where(out[..., None], jv, 0.0).reshape(-1, x.size)
    return fun


def penalized_fit(problem: Problem, obstacles: Obstacles, first: int, x0: FloatArray, lower: float,
                  upper: float, deadline: float = math.inf) -> FloatArray:
    """Durations from ``x0`` onto the targets and away from the obstacles by bounded least squares
    (terminal residuals and a hinge penalty on sampled clearance, in radii), ended at ``deadline``
    where scipy takes a callback (≥ 1.16)."""
    n = x0.size
    signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
    terminal = TerminalConstraint(problem, n, first)
    penalty = clearance_penalty(problem, obstacles, signs, np.arange(1, PENALTY_SAMPLES + 1) / PENALTY_SAMPLES,
                                near=np.clip(x0, lower, upper))
    scale = float(problem.radius.max())
    limits = problem.limits
    path = PathPenalty(for_rows(problem), n, first) if limits.workspace is not None or limits.min_distance > 0 \
        else None

    def residuals(x: FloatArray) -> FloatArray:
        r: FloatArray = np.r_[terminal(x)[0] / scale, PENALTY_WEIGHT * penalty(x)[0],
                              path(x)[0] if path is not None else np.zeros(0)]
        return r

    def jacobian(x: FloatArray) -> FloatArray:
        return np.vstack([terminal(x)[1] / scale, PENALTY_WEIGHT * penalty(x)[1],
                          path(x)[1] if path is not None else np.zeros((0, n))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        fit = least_squares(residuals, np.clip(x0, lower, upper), jac=jacobian, bounds=(lower, upper),
                            method="trf", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=FIT_EVALS,
                            **until(deadline))
    out: FloatArray = np.clip(fit.x, lower, upper)
    return out


def until(deadline: float) -> dict[str, Any]:
    """``least_squares`` keyword arguments that end a fit at ``deadline`` (``perf_counter``), if it takes a callback."""
    if "callback" not in inspect.signature(least_squares).parameters:
        return {}

    def callback(intermediate_result: Any) -> None:
        if time.perf_counter() > deadline:
            raise StopIteration
    return {"callback": callback}


def fit_around(problem: Problem, obstacles: Obstacles, n: int, first: int, x0: FloatArray,
               deadline: float) -> Schedule | None:
    """From durations ``x0`` (n arcs from ``first``): ``penalized_fit``, then ``mend`` (SLSQP with
    clearance rows, exact check); None if that fails."""
    lower = problem.limits.min_dwell
    upper = 4.0 * math.pi / float(problem.omega.min())
    x = penalized_fit(problem, obstacles, first, x0, lower, upper, deadline)
    if TerminalConstraint(problem, n, first).residual(x) > 1e-3 * float(problem.radius.max()) or \
            time.perf_counter() > deadline:
        return None
    return mend(problem, obstacles, Schedule.from_theta(x, first), deadline, max_growth=1.5)


def arc_counts(problem: Problem) -> list[int]:
    """The arc counts a multistart tries, for N targeted robots: 2N + 2, 2N + 4, 4N (more than
    the 2N equalities, so SLSQP has room to shorten and to detour)."""
    m = int(problem.targeted.sum())
    return sorted({2 * m + 2, 2 * m + 4, 4 * m})


def random_start(problem: Problem, obstacles: Obstacles, rng: np.random.Generator,
                 deadline: float) -> Schedule | None:
    """One start of the multistart: a random arc count of ``arc_counts``, first direction and
    durations (up to a full turn of the slowest robot), through ``fit_around``."""
    n = int(rng.choice(arc_counts(problem)))
    first = int(rng.choice((-1, 1)))
    lower = problem.limits.min_dwell
    x0 = rng.uniform(lower, max(lower, 2.0 * math.pi / float(problem.omega.max())), n)
    return fit_around(problem, obstacles, n, first, x0, deadline)

"""Workspace and minimum-distance limits as smooth constraints of the durations, for SLSQP.

Every robot's position at a few fractions of every arc is a closed-form function of the
durations θ, and so is its Jacobian: lengthening arc j rotates everything after it about that
arc's centre C_j (``time_scaling`` uses the same fact for the end points), so a point P inside
arc k moves by ω s_j J (P − C_j) per second of θ_j (j < k) and by f ω s_k J (P − C_k) when it
lies at fraction f of arc k itself.  Sampled constraints are only a transcription (an arc can
bulge between samples): ``limit_polish`` re-checks every result exactly (``Limits.violation``)
and samples more finely, with a small inward margin, when the exact check fails.
"""
from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import minimize

from ..schedule import Schedule
from ..time_scaling import arc_geometry, newton_polish
from ..units import BoolArray, FloatArray, IntArray

if TYPE_CHECKING:
    from .fleet_candidate import TerminalConstraint
    from .problem import Problem

#: Samples per arc of each refinement round (the last round also moves the walls inward): a
#: minimum distance needs samples; a workspace only the arcs' end points and swept extremes
#: (exact boxes), refined when the arcs sweep other extremes at the solution.
ROUNDS = (4, 8, 16)
WORKSPACE_ROUNDS = (1, 1, 1)
#: Inward margin of the last round, relative to the largest radius.
MARGIN = 1e-3
#: A repair that lengthens the schedule more than this is no local repair: given up.
MAX_GROWTH = 1.25
#: Rows kept in a round: those within this (dimensionless) value of their limit at its start.
NEAR_DISTANCE = 8.0
#: Extremes within this angle [rad] of an arc's sweep also get a row (they may enter it in a step).
COVER_SLACK = 0.3
#: ``PathPenalty``: samples per arc where a pair distance is penalised (a workspace needs only
#: the arcs' end points and the extremes they sweep: the exact boxes).
PENALTY_SAMPLES = 4


def _rotation_jacobian(points: FloatArray, centre: FloatArray, signs: FloatArray, omega: FloatArray,
                       weight: FloatArray) -> FloatArray:
    """(…, N, 2, n): d points / dθ_j = weight_j ω s_j J (points − C_j), points (n, F, N, 2),
    weight (j, n, F): lengthening arc j turns what follows it about C_j."""
    rel = points[None] - centre[:, None, None]                                     # (j, k, F, N, 2)
    scale = (omega[None, :] * signs[:, None])[:, None, None, :] * weight[..., None]
    return np.moveaxis(np.stack([-scale * rel[..., 1], scale * rel[..., 0]], axis=-1), 0, -1)


def sample_points(theta: FloatArray, signs: FloatArray, states0: FloatArray, radius: FloatArray,
                  omega: FloatArray, fractions: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Positions P (n, F, N, 2) of N robots at the fractions F of each of the n arcs, and their
    Jacobian (n, F, N, 2, n) with respect to θ."""
    sg = np.asarray(signs, dtype=float).reshape(-1)
    f = np.asarray(fractions, dtype=float)
    dal, _, p_all, centre = arc_geometry(theta, sg, states0, radius, omega)
    p_start = p_all[:-1]
    rot = f[None, :, None] * dal[:, None, :]                                       # (n, F, N)
    rel0 = (p_start - centre)[:, None]                                             # (n, 1, N, 2)
    c, s = np.cos(rot), np.sin(rot)
    pts = centre[:, None] + np.stack([c * rel0[..., 0] - s * rel0[..., 1],
                                      s * rel0[..., 0] + c * rel0[..., 1]], axis=-1)
    k = np.arange(sg.size)
    weight = (k[:, None] < k[None, :]).astype(float)[:, :, None] \
        + (k[:, None] == k[None, :])[:, :, None] * f[None, None, :]               # (j, k, F)
    return pts, _rotation_jacobian(pts, centre, sg, omega, weight)


def centres_and_jacobian(theta: FloatArray, signs: FloatArray, states0: FloatArray, radius: FloatArray,
                         omega: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(Δα (n, N), α at each arc's start (n, N), centres (n, N, 2), their Jacobian (n, N, 2, n))."""
    sg = np.asarray(signs, dtype=float).reshape(-1)
    dal, a_start, _, centre = arc_geometry(theta, sg, states0, radius, omega)
    k = np.arange(sg.size)
    weight = (k[:, None] < k[None, :]).astype(float)[:, :, None]                  # (j, k, 1)
    return dal, a_start, centre, _rotation_jacobian(centre[:, None], centre, sg, omega, weight)[:, 0]


#: The circle's axis-extreme points about its centre, in the workspace's wall order
#: (x_min, y_min, x_max, y_max): angle, axis, outward side.
EXTREMES = ((math.pi, 0, -1), (1.5 * math.pi, 1, -1), (0.0, 0, 1), (0.5 * math.pi, 1, 1))


def swept(dal: FloatArray, a_start: FloatArray, slack: float = 0.0) -> list[BoolArray]:
    """For each of ``EXTREMES``: which arcs (n, N) sweep it, or come within ``slack`` rad of it."""
    sg = np.sign(dal)
    beta0 = a_start + np.where(sg > 0, math.pi, 0.0)  # the robot's angle about its centre
    return [(sg != 0) & (np.mod(sg * (ang - beta0), 2 * math.pi) <= np.abs(dal) + slack) for ang, _, _ in EXTREMES]


def extreme_rows(centre: FloatArray, cj: FloatArray, radius: FloatArray, workspace: tuple[float, float, float, float],
                 margin: float, cover: list[BoolArray]) -> tuple[list[FloatArray], list[FloatArray]]:
    """Distances [m] of the covered extremes C ± R inside their walls (≥ 0 inside), with the Jacobian."""
    vals, jacs = [], []
    for (_, axis, side), wall, on in zip(EXTREMES, workspace, cover, strict=True):
        c = centre[..., axis][on] + side * np.broadcast_to(radius, on.shape)[on]
        vals.append(side * (wall - side * margin - c))
        jacs.append(-side * cj[..., axis, :][on])
    return vals, jacs


class PathConstraint:
    """The active limits at sampled points as g(θ) ≥ 0 (dimensionless), with the Jacobian;
    rows are chosen once, near the limit at the initial point (``select``)."""

    def __init__(self, problem: Problem, n: int, first: int, samples: int, margin: float = 0.0) -> None:
        self.signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
        self.starts, self.radius, self.omega = problem.starts, problem.radius, problem.omega
        self.body = problem.body_radius  # the robots' discs stay inside the workspace
        self.fractions = np.arange(1, samples + 1) / samples
        self.limits = problem.limits
        self.scale = float(problem.radius.max())
        self.margin = margin * self.scale
        self.pairs = np.triu_indices(problem.n, 1)
        self.rows: IntArray | None = None
        self.cover: list[BoolArray] | None = None  # which extremes each arc sweeps, fixed at ``select``
        self._key: bytes | None = None

    def _all(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        pts, jac = sample_points(x, self.signs, self.starts, self.radius, self.omega, self.fractions)
        n = x.size
        pts, jac = pts.reshape(-1, self.radius.size, 2), jac.reshape(-1, self.radius.size, 2, n)
        vals, jacs = [], []
        w = self.limits.workspace
        if w is not None:
            m = self.margin + self.body
            vals += [pts[..., 0] - w[0] - m, pts[..., 1] - w[1] - m, w[2] - m - pts[..., 0], w[3] - m - pts[..., 1]]
            jacs += [jac[..., 0, :], jac[..., 1, :], -jac[..., 0, :], -jac[..., 1, :]]
            ev, ej = self._extremes(x, w)
            vals, jacs = [v / self.scale for v in vals + ev], [j / self.scale for j in jacs + ej]
        d = self.limits.min_distance
        if d > 0:
            i, j = self.pairs
            diff = pts[:, i] - pts[:, j]                                     # (S, P, 2)
            dj = jac[:, i] - jac[:, j]                                       # (S, P, 2, n)
            d2 = (d + self.margin) ** 2
            vals.append((np.sum(diff ** 2, axis=-1) - d2) / d2)
            jacs.append(2.0 * np.einsum("spc,spcn->spn", diff, dj) / d2)
        return np.concatenate([v.reshape(-1) for v in vals]), np.concatenate([j.reshape(-1, n) for j in jacs])

    def _extremes(self, x: FloatArray, workspace: tuple[float, float, float, float]
                  ) -> tuple[list[FloatArray], list[FloatArray]]:
        """Rows for the circle's extreme points C ± R that the arcs sweep (``cover``, fixed per
        round), so that with the end points the arcs' exact boxes stay inside the walls."""
        dal, a_start, centre, cj = centres_and_jacobian(x, self.signs, self.starts, self.radius, self.omega)
        if self.cover is None:
            self.cover = swept(dal, a_start, COVER_SLACK)
        return extreme_rows(centre, cj, self.radius + self.body, workspace, self.margin, self.cover)

    def select(self, x: FloatArray, near: float = 2.0) -> int:
        """Keep the rows within ``near`` (dimensionless) of their limit at ``x``: the others
        cannot become active in a local step; returns how many."""
        val, _ = self._all(x)
        self.rows = np.flatnonzero(val < near)
        self._key = None
        return int(self.rows.size)

    def __call__(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = x.tobytes()
        if self._key != key:  # SLSQP asks for the values and the Jacobian at the same point
            val, jac = self._all(x)
            self._key, self._val = key, (val, jac) if self.rows is None else (val[self.rows], jac[self.rows])
        return self._val


class PathPenalty:
    """How far the sampled points lie outside the workspace or the robots come closer than the
    minimum distance (0 where they do not: a hinge), in radii, with the Jacobian: least-squares
    residuals that bring a random start within the limits together with the targets (SLSQP
    from a point that breaks them far rarely reaches one that does not)."""

    def __init__(self, problem: Problem, n: int, first: int, samples: int = PENALTY_SAMPLES) -> None:
        self.signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
        self.starts, self.radius, self.omega = problem.starts, problem.radius, problem.omega
        self.body = problem.body_radius  # the robots' discs stay inside the workspace
        samples = samples if problem.limits.min_distance > 0 else 1
        self.fractions = np.arange(1, samples + 1) / samples
        self.limits = problem.limits
        self.scale = float(problem.radius.max())
        self.pairs = np.triu_indices(problem.n, 1)
        self._key: bytes | None = None

    def __call__(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._key != x.tobytes():  # least squares asks for the values and the Jacobian apart
            self._key, self._val = x.tobytes(), self._hinge(x)
        return self._val

    def _hinge(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        n = x.size
        pts, jac = sample_points(x, self.signs, self.starts, self.radius, self.omega, self.fractions)
        pts, jac = pts.reshape(-1, self.radius.size, 2), jac.reshape(-1, self.radius.size, 2, n)
        vals, jacs = [], []
        w = self.limits.workspace
        if w is not None:
            b = self.body
            vals += [pts[..., 0] - w[0] - b, pts[..., 1] - w[1] - b, w[2] - b - pts[..., 0], w[3] - b - pts[..., 1]]
            jacs += [jac[..., 0, :], jac[..., 1, :], -jac[..., 0, :], -jac[..., 1, :]]
            dal, a_start, centre, cj = centres_and_jacobian(x, self.signs, self.starts, self.radius, self.omega)
            cover = swept(dal, a_start)
            every = [np.ones_like(on) for on in cover]  # every row (a fixed residual count), 0 unless swept
            for v, jv, on in zip(*extreme_rows(centre, cj, self.radius + self.body, w, 0.0, every), cover,
                                 strict=True):
                vals.append(np.where(on.reshape(-1), v, 0.0))
                jacs.append(jv)
        d = self.limits.min_distance
        if d > 0:
            i, j = self.pairs
            diff = pts[:, i] - pts[:, j]                                     # (S, P, 2)
            dist = np.maximum(np.hypot(diff[..., 0], diff[..., 1]), 1e-12 * self.scale)
            vals.append(dist - d)
            jacs.append(np.einsum("spc,spcn->spn", diff, jac[:, i] - jac[:, j]) / dist[..., None])
        val = np.concatenate([v.reshape(-1) for v in vals]) / self.scale
        jac_all = np.concatenate([j.reshape(-1, n) for j in jacs]) / self.scale
        out = val < 0
        return np.where(out, val, 0.0), np.where(out[:, None], jac_all, 0.0)


def stop_at(deadline: float) -> Callable[[FloatArray], None]:
    """An SLSQP callback that ends the run at ``deadline`` (``time.perf_counter()``)."""
    def callback(_x: FloatArray) -> None:
        if time.perf_counter() > deadline:
            raise StopIteration
    return callback


def limit_polish(problem: Problem, terminal: TerminalConstraint, x0: FloatArray, first: int,
                 deadline: float = math.inf, maxiter: int = 100) -> FloatArray | None:
    """Durations near ``x0`` that meet the terminal constraints and respect the workspace and
    distance limits exactly (θ ≥ min_dwell), as short as SLSQP makes them; None if no round
    of sampled constraints gives a schedule the exact checks accept, or if SLSQP wanders far
    (a schedule ``MAX_GROWTH`` times longer is no local repair)."""
    limits = problem.limits
    n = x0.size
    lower = limits.min_dwell
    upper = 2.0 * float(x0.sum()) + 2 * math.pi / float(problem.omega.min())
    if 2 * int(problem.targeted.sum()) >= n:  # SLSQP needs more durations than equalities
        return None
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    ones = np.ones(n)
    rounds = ROUNDS if limits.min_distance > 0 else WORKSPACE_ROUNDS
    for k, samples in enumerate(rounds):
        if time.perf_counter() > deadline:
            return None
        path = PathConstraint(problem, n, first, samples, MARGIN if k == len(rounds) - 1 else 0.0)
        if limits.min_distance > 0 and path.select(x, NEAR_DISTANCE) == 0:
            path.rows = None  # (a workspace keeps every row: a few per arc)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            # scipy-stubs type a constraint dict's "fun" as scalar-valued; SLSQP takes vector (in)equalities
            res = minimize(lambda v: float(v.sum()), x, jac=lambda v: ones, method="SLSQP",  # type: ignore[call-overload]
                           bounds=[(lower, upper)] * n,
                           constraints=[{"type": "eq", "fun": lambda v: terminal(v)[0],
                                         "jac": lambda v: terminal(v)[1]},
                                        {"type": "ineq", "fun": lambda v, path=path: path(v)[0],
                                         "jac": lambda v, path=path: path(v)[1]}],
                           options={"ftol": 1e-10, "maxiter": maxiter}, callback=stop_at(deadline))
        y = np.asarray(res.x, dtype=float)
        if not np.all(np.isfinite(y)) or y.sum() > MAX_GROWTH * float(x0.sum()):
            return None
        y = newton_polish(terminal, np.clip(y, lower, upper), lower, upper)
        if terminal.residual(y) <= terminal.tol and \
                limits.violation(problem, Schedule.from_theta(y, first).compressed()) is None:
            return y
        x = y
    return None

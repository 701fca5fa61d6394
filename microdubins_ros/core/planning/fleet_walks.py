"""Fleet schedules from the LP's best walk ranges: a range's walk (to one end, then to the other,
zig-zagging at each LP mass point), projected onto the exact terminal constraints (Gauss–Newton,
closed-form Jacobian of ``time_scaling``) and shortened by gradient projection.

``schedules`` gives the best such walk of a range that respects every limit; ``repair`` brings
walks that broke a workspace or distance limit by little within it (``limit_polish``).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..units import FloatArray
from .fleet_bound import Range
from .fleet_candidate import DEEP_BREACH, Candidate, TerminalConstraint, breach, merge_steps
from .path_constraints import limit_polish
from .problem import Problem

#: Largest turn [rad] of the fastest robot per zig-zag traversal in the finest first walk.
FINE_TURN = 0.25
#: The final walk's zig-zags are this many times finer than ``FINE_TURN``.
FINER = 4
#: Rejected candidates ``repair`` tries to bring within the path limits, shortest first.
REPAIRS = 6


def walk_from(found: Range, omega_max: float, max_turn: float, max_pieces: int | None = None,
              min_piece: float = 0.0, outbound: Callable[[int], bool] | None = None) -> tuple[FloatArray, int]:
    """(θ [s], first sign) of a range's walk: to its first end, then to the other, with
    back-and-forths at each LP mass point (mass μ: extra traversals of total length μ, split
    into zig-zags that turn the fastest robot by at most ``max_turn`` rad; at most
    ``max_pieces`` zig-zags in all, each at least ``min_piece`` s long).  A mass on the side
    walked twice zig-zags on the way out when ``outbound(k)`` says so (same length and end
    points, another path: what a distance or workspace limit may need), else on the way back."""
    assert found.lp is not None  # (a range the search valued)
    psi, mu = cluster(found.lp.psi, found.lp.mu, 2.0 * min_piece)
    keep = np.flatnonzero(mu > 1e-9 * max(1.0, float(mu.sum())))
    order = np.argsort(-mu[keep])
    if max_pieces is not None:
        order = order[:max(0, max_pieces)]
    points, masses = psi[keep][order], mu[keep][order].copy()
    if max_pieces is not None and order.size < keep.size:  # dropped masses join the nearest kept point
        for x, m in zip(psi[keep], mu[keep], strict=True):
            if x not in points and points.size:
                masses[np.argmin(np.abs(points - x))] += m
    pieces = np.maximum(1, np.ceil(0.5 * masses * omega_max / max_turn)).astype(int) if math.isfinite(max_turn) \
        else np.ones(masses.size, dtype=int)
    if min_piece > 0:
        pieces = np.maximum(1, np.minimum(pieces, np.floor(masses / (2 * min_piece)).astype(int)))
    while max_pieces is not None and pieces.sum() > max_pieces and pieces.max() > 1:
        pieces[np.argmax(pieces)] -= 1
    first, last = (found.a, found.b) if found.a_first else (found.b, found.a)
    way = 1.0 if found.a_first else -1.0  # direction of the final pass
    out = np.array([outbound is not None and points[k] * way < 0 and outbound(k) for k in range(points.size)],
                   dtype=bool)
    turns = [0.0]

    def zigzag(k: int, d: float) -> None:
        half = 0.25 * masses[k] / pieces[k]  # each piece walks [x − half, x + half] twice more
        for _ in range(pieces[k]):
            turns.extend([points[k] + d * half, points[k] - d * half])
    for k in np.argsort(-points * way):
        if out[k]:
            zigzag(k, -way)
    turns.append(first)
    for k in np.argsort(points * way):
        if not out[k]:
            zigzag(k, way)
    turns.append(last)
    return merge_steps(np.diff(turns))


def cluster(psi: FloatArray, mu: FloatArray, within: float) -> tuple[FloatArray, FloatArray]:
    """Mass points closer than ``within`` merged into one at their mass-weighted centre (a
    dwell limit cannot walk the short passes between them)."""
    if within <= 0:
        return psi, mu
    keep = mu > 0
    order = np.argsort(psi[keep])
    x, m = psi[keep][order], mu[keep][order]
    out_x: list[float] = []
    out_m: list[float] = []
    for xi, mi in zip(x, m, strict=True):
        if out_x and xi - out_x[-1] < within:
            total = out_m[-1] + mi
            out_x[-1] = (out_x[-1] * out_m[-1] + xi * mi) / total
            out_m[-1] = total
        else:
            out_x.append(float(xi))
            out_m.append(float(mi))
    return np.array(out_x), np.array(out_m)


def drop_short(theta: FloatArray, first: int, min_dwell: float) -> tuple[FloatArray, int]:
    """Remove segments shorter than ``min_dwell`` (their neighbours merge), shortest first."""
    theta = theta.copy()
    while theta.size and min_dwell > 0 and theta.min() < min_dwell:
        k = int(np.argmin(theta))
        signs = first * (1.0 - 2.0 * (np.arange(theta.size) % 2))
        steps = np.delete(theta * signs, k)
        if steps.size == 0:
            return np.zeros(0), first
        theta, first = merge_steps(steps)
    return theta, first


def project(c: TerminalConstraint, x: FloatArray, lower: float, upper: float, steps: int = 30) -> FloatArray | None:
    """Gauss–Newton minimum-norm corrections onto the terminal constraints within the bounds;
    None if they do not converge (durations pinned at a bound take no correction)."""
    clipped: FloatArray = np.clip(x, lower, upper)
    x = clipped
    for _ in range(steps):
        r, jac = c(x)
        if c.residual(x) <= c.tol:
            return x
        free = (x > lower + 1e-12) | (jac.T @ r < 0)  # a pinned duration may still grow
        j = jac[:, free]
        try:
            dx = -j.T @ np.linalg.solve(j @ j.T, r)
        except np.linalg.LinAlgError:
            return None
        x = x.copy()
        x[free] = np.clip(x[free] + dx, lower, upper)
    return x if c.residual(x) <= c.tol else None


def shorten(c: TerminalConstraint, x: FloatArray, lower: float, upper: float, iters: int = 60) -> FloatArray:
    """Gradient projection on min Σθ: step along −1 projected onto the constraints' null space
    (durations at ``lower`` that would shrink stay pinned), back onto the constraints by
    ``project``; keep a step only if it shortens the feasible walk."""
    step = 0.1 * float(x.mean())
    for _ in range(iters):
        _, jac = c(x)
        free = x > lower + 1e-12
        j = jac[:, free]
        g = np.ones(int(free.sum()))
        try:
            d = -(g - j.T @ np.linalg.solve(j @ j.T, j @ g))
        except np.linalg.LinAlgError:
            break
        if float(np.linalg.norm(d)) <= 1e-10 * math.sqrt(g.size):
            break
        shrink = d < 0
        room = float(np.min((x[free][shrink] - lower) / -d[shrink])) if np.any(shrink) else math.inf
        alpha = min(step / float(np.max(np.abs(d))), room)
        y = x.copy()
        y[free] = np.clip(x[free] + alpha * d, lower, upper)
        z = project(c, y, lower, upper, steps=8)
        if z is not None and z.sum() < x.sum() - 1e-13 * x.sum():
            x = z
            step *= 1.5
        else:
            step *= 0.3
            if step < 1e-9 * float(x.sum()):
                break
    return x


def polish(problem: Problem, theta0: FloatArray, first: int, min_dwell: float = 0.0) -> Candidate | None:
    """The walk projected onto the targets, then shortened; None unless feasible to 1e-10 R.
    (Gradient projection, not SLSQP: SLSQP converged far more slowly on these flat problems.)"""
    c = TerminalConstraint(problem, theta0.size, first)
    upper = 2.0 * float(theta0.sum()) + 2 * math.pi / float(c.omega.min())
    x = project(c, theta0, min_dwell, upper)
    if x is None:
        return None
    x = shorten(c, x, min_dwell, upper)
    return Candidate(x, first, float(x.sum()))


def dwell_polish(problem: Problem, theta0: FloatArray, first: int, min_dwell: float) -> Candidate | None:
    """``polish`` under a dwell limit: the walk's short segments lengthened to ``min_dwell``
    (the projection then absorbs the change), else, if that fails, removed (``drop_short``)."""
    if theta0.size == 0:
        return None
    cand = polish(problem, np.maximum(theta0, min_dwell), first, min_dwell)
    if cand is None and min_dwell > 0 and theta0.min() < min_dwell:
        theta1, first1 = drop_short(theta0, first, min_dwell)
        cand = polish(problem, theta1, first1, min_dwell) if theta1.size else None
    return cand


def repair(problem: Problem, rejected: list[Candidate], best: Candidate | None, deadline: float,
           tries: int = REPAIRS) -> Candidate | None:
    """The shortest schedule that ``limit_polish`` brings within the workspace and distance
    limits from rejected candidates shorter than ``best``: those that break the limits by
    little (a local step can mend them; a deep breach needs another walk), shortest first."""
    if problem.limits.workspace is None and problem.limits.min_distance <= 0:
        return best
    distinct = {(c.theta.size, round(c.T, 6)): c for c in rejected if best is None or c.T < best.T}
    near = [(c.T, c) for c in distinct.values() if breach(problem, c) <= DEEP_BREACH]
    for _, cand in sorted(near, key=lambda tc: tc[0])[:tries]:
        if time.perf_counter() > deadline or (best is not None and cand.T >= best.T):
            break
        c = TerminalConstraint(problem, cand.theta.size, cand.first)
        x = limit_polish(problem, c, cand.theta, cand.first, deadline)
        if x is not None and (best is None or x.sum() < best.T):
            best = Candidate(x, cand.first, float(x.sum()))
    return best


def schedules(problem: Problem, found: Range, turns: tuple[float, ...], deadline: float = math.inf,
              rejected: list[Candidate] | None = None) -> tuple[Candidate | None, str]:
    """The best polished walk of ``found`` over the zig-zag fineness ``turns`` that respects
    every limit (checked exactly by ``Limits.violation``); (None, why) when none does.  No new
    candidate starts after ``deadline`` (``time.perf_counter()``).  Walks that break a limit
    are added to ``rejected`` (``repair`` may still bring them within it)."""
    limits = problem.limits
    omega_max = float(problem.omega[problem.targeted].max())
    max_pieces = None if limits.max_segments is None else max(0, (limits.max_segments - 2) // 2)
    best, why = None, "no walk of the best ranges could be polished to the targets"
    rng = np.random.default_rng(0)
    for max_turn in turns:
        # where the masses of the twice-walked side zig-zag: on the way back, then (when a
        # path limit breaks) all on the way out, then random mixes
        placements = [None, lambda k: True] + [_mixed(rng.random(64)) for _ in range(4)]
        for outbound in placements if limits.workspace is not None or limits.min_distance > 0 else [None]:
            if time.perf_counter() > deadline:
                return best, why if best is None else ""
            theta0, first = walk_from(found, omega_max, max_turn, max_pieces, limits.min_dwell, outbound)
            cand = dwell_polish(problem, theta0, first, limits.min_dwell)
            if cand is None or (best is not None and cand.T >= best.T):
                continue
            reason = limits.violation(problem, cand.schedule)
            if reason:
                why = reason
                if rejected is not None:
                    rejected.append(cand)
                continue
            best = cand
            break
    return best, why


def _mixed(draws: FloatArray) -> Callable[[int], bool]:
    """An ``outbound`` that zig-zags mass point k on the way out when ``draws[k % 64]`` < ½."""
    return lambda k: bool(draws[k % 64] < 0.5)


def walk_note(cand: Candidate) -> str:
    """The message's account of a schedule built from an LP walk."""
    return f"LP-seeded walk of {len(cand.theta)} segments, projected onto the targets and shortened"


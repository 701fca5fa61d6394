"""Several robots, each to its own target, under one field: a schedule and a certified bound.

``fleet_bound.RangeSearch`` finds the walk range whose point-mass LP is smallest (the infimum
over all walks, approached by ever finer back-and-forths) and certifies a lower bound on every
walk.  The schedule is that range's walk — to one end, then to the other, zig-zagging at each
LP mass point — projected onto the exact terminal constraints (Gauss–Newton, closed-form
Jacobian of ``time_scaling``) and shortened by gradient projection.  Where a few arcs suffice
(the LP then has no mass to place: its best ranges are isolated points) a short multistart over
few-segment schedules is tried too.  Limits: ``min_dwell`` and ``max_segments`` shape the walk
and bound the durations; ``workspace`` and ``min_distance`` are checked exactly and a violating
candidate is replaced by the next one (the bound ignores limits: still valid).
"""
from __future__ import annotations

import inspect
import math
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np
from scipy.optimize import least_squares

from ..schedule import Schedule
from ..time_scaling import end_points_and_jacobian, newton_polish, random_seeds, solve_sqp
from .fleet_bound import Range, RangeSearch, Robots
from .path_constraints import PathConstraint, PathPenalty, limit_polish
from .problem import Options, Problem
from .result import PlanResult, failed, finished

METHOD = "lp"
#: Relative turn-rate spacing below which robots count as turning at the same rate.
SAME_RATE = 1e-9
#: Relative turn-rate spacing below which the result notes how long telling them apart takes.
NEAR_RATE = 1e-2
#: Largest turn [rad] of the fastest robot per zig-zag traversal in the finest first walk.
FINE_TURN = 0.25
#: The final walk's zig-zags are this many times finer than ``FINE_TURN``.
FINER = 4
#: Share of the time limit after which the first schedule is built even if the search has not settled.
SCHEDULE_SHARE = 0.3
#: The search has settled when its bound is within this share of its best range value.
SETTLED = 0.01
#: Share of the time limit after which no new step starts (the last one and the result fit in the rest).
DEADLINE_SHARE = 0.92
#: The range search runs this share of the time limit, or this many cells, between two rounds
#: of polishing (whichever ends first: on a fast enough machine a result does not depend on its speed).
SLICE = 0.02
SLICE_CELLS = 24
#: Share of the time limit kept from the range search under a workspace or distance limit (their
#: optima are mostly few-arc schedules the walks miss: ``few_arcs`` gets the time).
PATH_RESERVE = 0.6
#: Share of the time left after the range search for ``repair`` (under a path limit; few arcs get the rest).
REPAIR_SHARE = 0.25
#: Rejected candidates ``repair`` tries to bring within the path limits, shortest first.
REPAIRS = 6
#: ``repair`` leaves candidates that break a path limit by more than this (``breach``).
DEEP_BREACH = 0.5
BREACH_SAMPLES = 8
#: Most of the time limit spent first on schedules of fewer than 2N arcs (``few_arcs(fewest_only=True)``).
FEWEST_SHARE = 0.02
#: ``local_arcs``: least-squares evaluations per start, and the residual (× R) it must reach to go on.
FIT_EVALS = 60
FIT_TOL = 1e-6
#: ``few_arcs`` without a path limit: share of the starts that perturb the best schedule of their count.
HOP_SHARE = 1.0 / 3.0
#: T above this multiple of the bound: also try few-arc schedules (``few_arcs``).
FEW_ARCS_GAP = 1.02
#: ``within_arcs``: the path penalty's weight (against the targets' residual) is drawn
#: log-uniformly from this range per start (no one weight suited every instance tried).
PENALTY_WEIGHTS = (0.1, 3.0)
#: ``fit_within``: how far [R] its fit may still break a path limit (``limit_polish`` mends that).
FIT_BREACH = 0.05
#: ``fit_targets`` and ``fit_within`` give up a fit whose cost (½ Σ residual², in radii) is still
#: above ``STALL_COST`` after ``STALL_ITERS`` iterations (on the benchmark's suites 9 in 10 fits that
#: succeeded were below it by then, and most that failed above it: they ran on to the evaluation limit).
STALL_ITERS = 20
STALL_COST = 0.2
#: ``few_arcs`` under a path limit: one start in this many of each count is ``free_arcs``, the others
#: ``within_arcs`` (whose starts reached the limits' optima more often on the benchmark's suites),
#: a third of them fitted to the targets first; and once one is found, one start in ``PERTURB_EVERY``
#: is the best schedule ``perturbed`` (more often, the search stayed in the first optimum's basin).
FREE_EVERY = 4
PERTURB_EVERY = 4
#: ``free_arcs``: the share of the time left that mending a deep breach may take.
DEEP_POLISH_SHARE = 0.1
#: ``walk_starts``: how many of the shortest rejected walks give starts (the very shortest are
#: often near copies of one another, and failed as starts where later ones succeeded).
WALK_STARTS = 12
#: ``perturbed``: the log-normal spread of the factors on a found schedule's durations.
PERTURB = 0.3


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.goals is not None else "a target for at least one robot"


def check_rates(problem: Problem) -> None:
    """ValueError when targeted robots that turn at one rate are asked for inconsistent motions.

    Robots with one ω move as rotated and scaled copies: robot j's displacement is
    R_j e^{iα_j} W for one common W, so their targets must agree on W.
    """
    omega, t = problem.omega, problem.targeted
    need = (problem.goals - problem.starts[:, :2]) @ np.array([1.0, 1j])
    m = problem.radius * np.exp(1j * problem.starts[:, 2])
    for i in range(problem.n):
        for j in range(i + 1, problem.n):
            if t[i] and t[j] and abs(omega[i] - omega[j]) <= SAME_RATE * omega[i]:
                wi, wj = need[i] / m[i], need[j] / m[j]
                if abs(wi - wj) > 1e-10 * max(1.0, abs(wi)):  # what the terminal constraints need
                    raise ValueError(f"robots {i + 1} and {j + 1} turn at the same rate, so they move as "
                                     "rotated copies of each other; their targets ask for different motions")


def rate_note(problem: Problem) -> str:
    """'' or a note on the closest pair of distinct turn rates among targeted robots."""
    idx = np.flatnonzero(problem.targeted)
    w = problem.omega[idx]
    best = None
    for a in range(idx.size):
        for b in range(a + 1, idx.size):
            d = abs(w[a] - w[b])
            if SAME_RATE * w[a] < d < NEAR_RATE * max(w[a], w[b]) and (best is None or d < best[0]):
                best = (d, idx[a], idx[b])
    if best is None:
        return ""
    d, i, j = best
    return (f"robots {i + 1} and {j + 1} turn at nearly the same rate (Δω = {d:.3g} rad/s): they move almost "
            f"as copies of each other, and moving them apart can take walks up to the order of "
            f"π/Δω = {math.pi / d:.3g} s")


def targeted_robots(problem: Problem) -> Robots:
    """The bound's view: only robots with a target constrain the walk; lengths in units of the
    largest radius (the LP's slack and tolerances are then the same for micro- and metre-scale
    robots; times stay seconds, so the bound is unchanged)."""
    t = problem.targeted
    scale = float(problem.radius[t].max())
    return Robots(problem.starts[t], problem.radius[t] / scale, problem.omega[t],
                  (problem.goals[t] - problem.starts[t, :2]) / scale)


def walk_from(found: Range, omega_max: float, max_turn: float, max_pieces: int | None = None,
              min_piece: float = 0.0, outbound: Callable[[int], bool] | None = None) -> tuple[np.ndarray, int]:
    """(θ [s], first sign) of a range's walk: to its first end, then to the other, with
    back-and-forths at each LP mass point (mass μ: extra traversals of total length μ, split
    into zig-zags that turn the fastest robot by at most ``max_turn`` rad; at most
    ``max_pieces`` zig-zags in all, each at least ``min_piece`` s long).  A mass on the side
    walked twice zig-zags on the way out when ``outbound(k)`` says so (same length and end
    points, another path: what a distance or workspace limit may need), else on the way back."""
    psi, mu = cluster(found.lp.psi, found.lp.mu, 2.0 * min_piece)
    keep = np.flatnonzero(mu > 1e-9 * max(1.0, float(mu.sum())))
    order = np.argsort(-mu[keep])
    if max_pieces is not None:
        order = order[:max(0, max_pieces)]
    points, masses = psi[keep][order], mu[keep][order].copy()
    if max_pieces is not None and order.size < keep.size:  # dropped masses join the nearest kept point
        for x, m in zip(psi[keep], mu[keep]):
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
    return _segments(np.diff(turns))


def cluster(psi: np.ndarray, mu: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray]:
    """Mass points closer than ``within`` merged into one at their mass-weighted centre (a
    dwell limit cannot walk the short passes between them)."""
    if within <= 0:
        return psi, mu
    keep = mu > 0
    order = np.argsort(psi[keep])
    x, m = psi[keep][order], mu[keep][order]
    out_x: list[float] = []
    out_m: list[float] = []
    for xi, mi in zip(x, m):
        if out_x and xi - out_x[-1] < within:
            total = out_m[-1] + mi
            out_x[-1] = (out_x[-1] * out_m[-1] + xi * mi) / total
            out_m[-1] = total
        else:
            out_x.append(float(xi))
            out_m.append(float(mi))
    return np.array(out_x), np.array(out_m)


def _segments(steps: np.ndarray) -> tuple[np.ndarray, int]:
    """(θ, first sign): ψ steps merged into alternating-direction segments."""
    return Schedule(np.abs(steps), np.sign(steps)).compressed().to_theta()


def drop_short(theta: np.ndarray, first: int, min_dwell: float) -> tuple[np.ndarray, int]:
    """Remove segments shorter than ``min_dwell`` (their neighbours merge), shortest first."""
    theta = theta.copy()
    while theta.size and min_dwell > 0 and theta.min() < min_dwell:
        k = int(np.argmin(theta))
        signs = first * (1.0 - 2.0 * (np.arange(theta.size) % 2))
        steps = np.delete(theta * signs, k)
        if steps.size == 0:
            return np.zeros(0), first
        theta, first = _segments(steps)
    return theta, first


@dataclass(frozen=True)
class Candidate:
    """A polished schedule: durations [s] with alternating signs from ``first``; T [s]."""

    theta: np.ndarray
    first: int
    T: float

    @property
    def schedule(self) -> Schedule:
        return Schedule.from_theta(self.theta, self.first).compressed()


class TerminalConstraint:
    """End positions of the targeted robots minus their targets, and the Jacobian, for the
    durations θ of one alternating sign pattern (cached: SLSQP asks twice per point)."""

    def __init__(self, problem: Problem, n: int, first: int) -> None:
        t = problem.targeted
        self.signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
        self.starts, self.radius, self.omega = problem.starts[t], problem.radius[t], problem.omega[t]
        self.goals = problem.goals[t]
        self.tol = 1e-10 * float(self.radius.min())
        self._key: bytes | None = None

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._key != x.tobytes():
            end, jac = end_points_and_jacobian(x, self.signs, self.starts, self.radius, self.omega)
            self._key, self._val, self._jac = x.tobytes(), (end - self.goals).reshape(-1), jac.reshape(-1, x.size)
        return self._val, self._jac

    def residual(self, x: np.ndarray) -> float:
        """Largest distance of a targeted robot from its target, in metres."""
        return float(np.max(np.hypot(*self(x)[0].reshape(-1, 2).T)))


def project(c: TerminalConstraint, x: np.ndarray, lower: float, upper: float, steps: int = 30) -> np.ndarray | None:
    """Gauss–Newton minimum-norm corrections onto the terminal constraints within the bounds;
    None if they do not converge (durations pinned at a bound take no correction)."""
    x = np.clip(x, lower, upper)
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


def shorten(c: TerminalConstraint, x: np.ndarray, lower: float, upper: float, iters: int = 60) -> np.ndarray:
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
        y = project(c, y, lower, upper, steps=8)
        if y is not None and y.sum() < x.sum() - 1e-13 * x.sum():
            x = y
            step *= 1.5
        else:
            step *= 0.3
            if step < 1e-9 * float(x.sum()):
                break
    return x


def polish(problem: Problem, theta0: np.ndarray, first: int, min_dwell: float = 0.0) -> Candidate | None:
    """The walk projected onto the targets, then shortened; None unless feasible to 1e-10 R.
    (Gradient projection, not SLSQP: SLSQP converged far more slowly on these flat problems.)"""
    c = TerminalConstraint(problem, theta0.size, first)
    upper = 2.0 * float(theta0.sum()) + 2 * math.pi / float(c.omega.min())
    x = project(c, theta0, min_dwell, upper)
    if x is None:
        return None
    x = shorten(c, x, min_dwell, upper)
    return Candidate(x, first, float(x.sum()))


def dwell_polish(problem: Problem, theta0: np.ndarray, first: int, min_dwell: float) -> Candidate | None:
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


def breach(problem: Problem, cand: Candidate) -> float:
    """How far ``cand`` breaks the workspace or distance limit at sampled points (in radii, or
    in shares of the distance; 0 if it does not there)."""
    path = PathConstraint(problem, cand.theta.size, cand.first, BREACH_SAMPLES)
    return max(0.0, -float(np.min(path(cand.theta)[0], initial=0.0)))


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
        placements = [None, lambda k: True] + [lambda k, r=rng.random(64): bool(r[k % 64] < 0.5)
                                                for _ in range(4)]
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


def local_arcs(c: TerminalConstraint, seed: np.ndarray, lower: float, upper: float) -> np.ndarray | None:
    """Durations from one random start: onto the targets by bounded least squares (scipy's
    trust-region reflective; SLSQP straight from a random start reached them in about 1 start
    of 50 here, this in 1 of 4 to 4 of 5), then shortened by SLSQP from that feasible point;
    None if the targets are not reached to 1e-10 R."""
    x = fit_targets(c, seed, lower, upper)
    if x is None:
        return None
    if 2 * c.goals.shape[0] < x.size:  # more durations than constraints: something to shorten
        y, _, _ = solve_sqp(c, x.size, x, upper, lower=lower)
        y = newton_polish(c, np.clip(y, lower, upper), lower, upper)
        if c.residual(y) <= c.tol and y.sum() <= x.sum():
            return y
    x = newton_polish(c, x, lower, upper)
    return x if c.residual(x) <= c.tol else None


def fit_targets(c: TerminalConstraint, seed: np.ndarray, lower: float, upper: float,
                stall: bool = True) -> np.ndarray | None:
    """Durations in [lower, upper] from ``seed`` onto the targets by bounded least squares
    (residuals in radii: the tolerances hold for micro-robots too); None unless within
    ``FIT_TOL`` R.  ``stall``: give up a fit still far off after ``STALL_ITERS`` (it seldom lands)."""
    scale = float(c.radius.max())
    fit = least_squares(lambda x: c(x)[0] / scale, np.clip(seed, lower, upper), jac=lambda x: c(x)[1] / scale,
                        bounds=(lower, upper), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=FIT_EVALS,
                        **(stalled() if stall else {}))
    x = np.clip(fit.x, lower, upper)
    return x if c.residual(x) <= FIT_TOL * scale else None


def fit_within(problem: Problem, c: TerminalConstraint, first: int, x0: np.ndarray, lower: float,
               upper: float, weight: float) -> np.ndarray | None:
    """Durations near ``x0`` fitted to the targets and, by a hinge penalty of the given weight,
    within the sampled path limits at once (bounded least squares, as ``local_arcs``); None
    unless the targets are reached to ``FIT_TOL`` R and the limits broken by ``FIT_BREACH`` R
    at most (often the fit stops on the targets but well outside: no start for SLSQP)."""
    scale = float(c.radius.max())
    penalty = PathPenalty(problem, x0.size, first)
    fit = least_squares(lambda x: np.r_[c(x)[0] / scale, weight * penalty(x)[0]], np.clip(x0, lower, upper),
                        jac=lambda x: np.vstack([c(x)[1] / scale, weight * penalty(x)[1]]), bounds=(lower, upper),
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=FIT_EVALS, **stalled())
    x = newton_polish(c, np.clip(fit.x, lower, upper), lower, upper)
    inside = -float(np.min(penalty(x)[0], initial=0.0)) <= FIT_BREACH
    return x if inside and c.residual(x) <= FIT_TOL * scale else None


def stalled() -> dict[str, Callable[..., None]]:
    """``least_squares`` keyword arguments that end a fit still far from zero after
    ``STALL_ITERS`` iterations: a callback, on scipy ≥ 1.16 (older ones, e.g. Ubuntu 24.04's
    1.11, take none: the fit then runs to ``FIT_EVALS``)."""
    if not _LSQ_CALLBACK:
        return {}
    iters = [0]

    def callback(intermediate_result) -> None:
        iters[0] += 1
        if iters[0] >= STALL_ITERS and intermediate_result.cost > STALL_COST:
            raise StopIteration
    return {"callback": callback}


_LSQ_CALLBACK = "callback" in inspect.signature(least_squares).parameters


def within_arcs(problem: Problem, c: TerminalConstraint, first: int, seed: np.ndarray, lower: float,
                upper: float, weight: float, deadline: float, targets_first: bool = False) -> np.ndarray | None:
    """``fit_within`` from one start (``targets_first``: from where the targets alone fit it,
    which reached the limits' optima from other starts), then shortened within the exact
    limits by ``limit_polish`` (from a point that meets them, or nearly: SLSQP from the free
    optimum, often far outside a workspace, seldom got back); None if any step fails."""
    if targets_first:
        seed = fit_targets(c, seed, lower, upper, stall=False)
        if seed is None:
            return None
    x = fit_within(problem, c, first, seed, lower, upper, weight)
    return None if x is None else limit_polish(problem, c, x, first, deadline)


def free_arcs(problem: Problem, c: TerminalConstraint, first: int, seed: np.ndarray, lower: float,
              upper: float, deadline: float, worse: float = math.inf) -> tuple[Candidate | None, str]:
    """``local_arcs`` from one start, mended by ``limit_polish`` if it breaks a path limit (a
    deep ``breach`` for at most ``DEEP_POLISH_SHARE`` of the time left: it seldom mends, and
    slowly); (None, why) when it fails, breaks a limit or is no shorter than ``worse`` (the
    limits would only lengthen it)."""
    x = local_arcs(c, seed, lower, upper)
    if x is None or x.sum() >= worse:
        return None, ""
    cand = Candidate(x, first, float(x.sum()))
    v = problem.limits.first_violation(problem, cand.schedule)
    if v is not None and v.limit in ("workspace", "min_distance"):
        now = time.perf_counter()
        share = 1.0 if breach(problem, cand) <= DEEP_BREACH else DEEP_POLISH_SHARE
        x = limit_polish(problem, c, cand.theta, first, min(deadline, now + share * (deadline - now)))
        if x is not None:
            return Candidate(x, first, float(x.sum())), ""
    return (None, v.reason) if v is not None else (cand, "")


def fewer_segments(theta: np.ndarray, first: int, n: int) -> tuple[np.ndarray, int]:
    """(θ, first sign) with at most ``n`` segments: the shortest removed (its neighbours merge)
    until so; a long walk's shape as a start for ``n`` arcs."""
    while theta.size > n:
        signs = first * (1.0 - 2.0 * (np.arange(theta.size) % 2))
        theta, first = _segments(np.delete(theta * signs, int(np.argmin(theta))))
    return theta, first


def walk_starts(problem: Problem, walks: list[Candidate], counts: list[int]) -> Iterator[tuple[np.ndarray, int]]:
    """Starts for ``within_arcs`` from the shortest distinct walks the path limits rejected, each
    cut to every count (``fewer_segments``): their shape is near the free optimum's."""
    distinct = {(c.theta.size, round(c.T, 6)): c for c in walks}
    for cand in sorted(distinct.values(), key=lambda c: c.T)[:WALK_STARTS]:
        for n in counts:
            theta, first = fewer_segments(cand.theta, cand.first, n)
            if theta.size > 2 * int(problem.targeted.sum()):
                yield theta, first


def perturbed(theta: np.ndarray, rng: np.random.Generator, lower: float) -> np.ndarray:
    """A start near a found schedule: each duration scaled by a random factor (log-normal,
    ``PERTURB`` wide), zero ones given a little length (a neighbouring optimum's starts)."""
    base = np.maximum(theta, max(lower, PERTURB * float(theta.mean())))
    return np.maximum(base * np.exp(rng.normal(0.0, PERTURB, theta.size)), lower)


def few_arcs(problem: Problem, deadline: float, rng: np.random.Generator,
             seeds: int | None = None, fewest_only: bool = False,
             incumbent: Candidate | None = None,
             walks: list[Candidate] | None = None) -> tuple[Candidate | None, str]:
    """The best schedule of 1 … 4N arcs (N targeted robots) that SLSQP finds from random
    starts, both first directions, respecting every limit: for targets a few arcs reach (the
    LP's ranges are then isolated points and its walks zig-zag needlessly) and for limits that
    rule out the LP's walks.  One start of each count below 2N first (then only special
    targets are reachable), then the multistart NLPs' counts (2N + 2, 4N, 2N, 2N + 4) one start
    each in turn for ``seeds`` rounds, then the fewer counts once more; under any limit (the
    bound ignores them, so a gap is left to close) the rounds go on until ``deadline``.
    Without a path limit one start in ``HOP_SHARE`` of a count perturbs the best schedule of
    that count found so far (``incumbent``'s too, if it has few enough segments): the LP's
    walks and earlier starts often lie in the right basin but polish to a slightly longer
    local optimum next to it.  Under a workspace or distance limit most starts are
    ``within_arcs`` (fitted within the limits, then shortened there), the others
    ``free_arcs`` (a small breach mended by ``limit_polish``), some near the best found
    (``perturbed``), after the shapes of ``walks`` (rejected walks: ``walk_starts``).
    ``fewest_only``: only the first pass over the counts below 2N."""
    limits, t = problem.limits, problem.targeted
    rounds = seeds or (8 if limits.active else 3)  # limits push optima away from the LP's walks
    path = limits.workspace is not None or limits.min_distance > 0
    upper = 4 * math.pi / float(problem.omega[t].min())
    spread = max(2.0 * limits.min_dwell, math.pi / float(problem.omega[t].mean()))  # starts: half a turn each
    k = int(t.sum())
    nlp = (2 * k + 2, 4 * k, 2 * k, 2 * k + 4)

    def allowed(counts: Iterable[int]) -> list[int]:
        return [c for c in dict.fromkeys(counts) if limits.max_segments is None or c <= limits.max_segments]
    few = [c for c in allowed(range(1, 2 * k)) if c not in nlp]
    main = allowed(nlp) or few  # (a segment limit below 2N leaves only the fewer counts)
    anchors: dict[tuple[int, int], np.ndarray] = {}  # the shortest durations of each (count, first sign)
    if incumbent is not None and incumbent.theta.size in allowed(range(1, 4 * k + 5)) and not (fewest_only or path):
        anchors[(incumbent.theta.size, incumbent.first)] = incumbent.theta
        if incumbent.theta.size not in main:
            main = main + [incumbent.theta.size]
    terminal = {(n, first): TerminalConstraint(problem, n, first) for n in main + few for first in (1, -1)}
    best, why = None, ""

    def tries() -> Iterator[tuple[int, int]]:
        yield from ((n, first) for n in few for first in (1, -1))  # cheap (Gauss–Newton) and exact if any
        if fewest_only:
            return
        for _ in range(rounds):
            yield from ((n, first) for n in main for first in (1, -1))
        for _ in range(0 if path or main is few else 1):  # (a path limit makes the fewest counts rarer still)
            yield from ((n, first) for n in few for first in (1, -1))
        longer = [n for n in main if n > 2 * k]  # counts ``within_arcs`` can shorten
        while path and longer:  # until the deadline
            yield from ((n, first) for n in longer for first in (1, -1))
        while not path and limits.active and main:  # until the deadline
            yield from ((n, first) for n in main for first in (1, -1))

    if path and walks and not fewest_only:  # first from the rejected walks' shapes
        for theta, first in walk_starts(problem, walks, [max(main)]):  # (the most arcs kept most shape)
            if time.perf_counter() > deadline:
                break
            c = TerminalConstraint(problem, theta.size, first)
            x = within_arcs(problem, c, first, theta, limits.min_dwell, upper, 1.0, deadline)
            if x is not None and (best is None or x.sum() < best.T):
                best = Candidate(x, first, float(x.sum()))
    visits = {key: 0 for key in terminal}  # under a path limit: ``within_arcs``, but ``free_arcs`` now and then
    for n, first in tries():
        if time.perf_counter() > deadline:
            break
        seed = random_seeds(n, 1, rng, spread, lower=limits.min_dwell)[0]
        visits[(n, first)] += 1
        if path and best is not None and (best.theta.size, best.first) in terminal \
                and visits[(n, first)] % PERTURB_EVERY == 0:
            # (its method then follows the best count's visits: a mix of all three)
            n, first, seed = best.theta.size, best.first, perturbed(best.theta, rng, limits.min_dwell)
        c = terminal[(n, first)]
        if not path and (n, first) in anchors and rng.random() < HOP_SHARE:
            seed = perturbed(anchors[(n, first)], rng, limits.min_dwell)
        mode = visits[(n, first)] % FREE_EVERY
        if path and n > 2 * k and mode != 1:
            weight = math.exp(rng.uniform(*np.log(PENALTY_WEIGHTS)))
            x = within_arcs(problem, c, first, seed, limits.min_dwell, upper, weight, deadline, mode == 0)
            cand, v = (None, "") if x is None else (Candidate(x, first, float(x.sum())), "")
        else:
            cand, v = free_arcs(problem, c, first, seed, limits.min_dwell, upper, deadline,
                                math.inf if best is None else best.T)
        why = v or why
        if cand is not None and (best is None or cand.T < best.T):
            best = cand
        if cand is not None and ((n, first) not in anchors or cand.T < anchors[(n, first)].sum()):
            anchors[(n, first)] = cand.theta
    return best, why


def walk_note(cand: Candidate) -> str:
    """The message's account of a schedule built from an LP walk."""
    return f"LP-seeded walk of {len(cand.theta)} segments, projected onto the targets and shortened"


def plan(problem: Problem, options: Options) -> PlanResult:
    """Schedule every targeted robot to its target; certified lower bound and gap within the
    time limit (``options.time_limit`` s for both)."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(reason)
    check_rates(problem)
    note = rate_note(problem)
    start = problem.limits.start_violation(problem)
    if start is not None:
        return failed(problem, METHOD, 0, f"the start breaks a limit: {start.reason}", math.nan, t0, bound_kind="lp")
    robots = targeted_robots(problem)
    if np.max(np.hypot(*robots.need.T)) <= 1e-12 * max(1.0, float(robots.radius.max())):
        return finished(problem, METHOD, Schedule(np.zeros(0), np.zeros(0)), np.zeros(0), 1, 0,
                        "every robot is already at its target", 0.0, t0, bound_kind="lp", schedule_time=0.0)
    limit = float(options.time_limit)

    deadline = t0 + DEADLINE_SHARE * limit  # no new step starts after this

    def left() -> float:
        return deadline - time.perf_counter()

    search = RangeSearch(robots, 8 * math.pi / float(robots.omega.min()), keep=12 if problem.limits.active else 6)

    def widen() -> RangeSearch:
        """Every walk within the span is ruled out: search up to twice as far (or the incumbent)."""
        return search.widened(min(2.0 * search.span, 1.001 * search.incumbent))

    # kept for polishing what the last search found and for few-arc schedules; more under
    # limits, which rule out the LP's walks more often than not (and which the bound ignores)
    path = problem.limits.workspace is not None or problem.limits.min_distance > 0
    reserve = (PATH_RESERVE if path else 0.4 if problem.limits.active else 0.1) * limit
    best, why, tried = None, f"no walk reaches every target within {limit:g} s of planning", set()
    schedule_time, rejected, best_range, how, refined, polish_cost = None, [], None, "", False, 0.0
    # targets a few arcs reach exactly (fewer durations than constraints: cheap Gauss–Newton)
    # are tried first; the LP's walks only approach them (their ranges are isolated points)
    few, _ = few_arcs(problem, time.perf_counter() + FEWEST_SHARE * limit, np.random.default_rng(options.seed),
                      fewest_only=True)
    if few is not None:
        best, schedule_time = few, time.perf_counter() - t0
        search.upper = best.T
        how = f"{len(few.theta)} arcs fitted exactly to the targets (fewer durations than constraints)"
    # The search runs in slices; after each, the best new ranges are polished at once (a
    # schedule as soon as its range is known), the first only once the search has settled
    # (its best range within SETTLED of its bound) or its share of the time is spent.
    while left() > reserve:
        search.run(min(SLICE * limit, left() - reserve), cells=SLICE_CELLS)
        if search.exhausted:
            search = widen()
            continue
        if search.best is None or (best is None and search.lower < (1 - SETTLED) * search.best.value
                                   and time.perf_counter() - t0 < SCHEDULE_SHARE * limit):
            continue
        # the three best ranges; all of them, with coarser walks too, while limits reject every walk
        for found in search.ranges[:3] if best is not None else search.ranges:
            key = (round(found.a, 9), round(found.b, 9), found.a_first)
            if key in tried or (best is not None and found.value >= best.T):
                continue
            tried.add(key)
            turns = (FINE_TURN, 2 * FINE_TURN) if best is not None or not problem.limits.active \
                else (FINE_TURN, 2 * FINE_TURN, 4 * FINE_TURN, math.inf)
            cand = None
            if search.complete and found is search.best:  # the final range: its finer walks
                cand, why_not = schedules(problem, found, (FINE_TURN / FINER, FINE_TURN), deadline - reserve, rejected)
                refined = cand is not None
            if cand is None:
                began = time.perf_counter()
                cand, why_not = schedules(problem, found, turns, deadline - reserve, rejected)
                polish_cost = (time.perf_counter() - began) / len(turns)
            if cand is not None and (best is None or cand.T < best.T - 1e-12):
                best, best_range = cand, found
                search.upper = best.T
                schedule_time = time.perf_counter() - t0
                how = walk_note(best)
            elif cand is None:
                why = why_not
        if search.complete or search.stalled:
            break
    # the best range's walk with finer zig-zags (closer to its LP): about FINER times the segments
    # of its last polish, and at least as many times its cost; only if that fits in the time left
    if best_range is not None and not refined and left() > FINER * polish_cost:
        cand, _ = schedules(problem, best_range, (FINE_TURN / FINER,), deadline=deadline)
        if cand is not None and cand.T < best.T - 1e-12:
            best, schedule_time, how = cand, time.perf_counter() - t0, walk_note(cand)
    # under a path limit a quarter of what is left goes to mending rejected walks, the rest to few arcs
    fixed = repair(problem, rejected, best, time.perf_counter() + REPAIR_SHARE * max(0.0, left()))
    if fixed is not None and fixed is not best:
        best, schedule_time = fixed, time.perf_counter() - t0
        names = [n for n, on in (("workspace", problem.limits.workspace is not None),
                                 ("min_distance", problem.limits.min_distance > 0)) if on]
        how = (f"{len(fixed.theta)} segments brought within the {' and '.join(names)} limit by SLSQP "
               "with sampled path constraints (checked exactly)")
    if (best is None or best.T > FEW_ARCS_GAP * search.lower or problem.limits.active) and left() > 0:
        few, why_few = few_arcs(problem, deadline, np.random.default_rng([options.seed, 1]), incumbent=best,
                                walks=rejected)
        if few is not None and (best is None or few.T < best.T - 1e-12):
            best, schedule_time = few, time.perf_counter() - t0
            how = (f"{len(few.theta)} arcs from random, perturbed or rejected walks' starts by least squares "
                   "and SLSQP (the LP's walks were longer)")
        why = why_few or why
    if best is None:
        return failed(problem, METHOD, 0, "; ".join(filter(None, [why, note])), search.lower, t0, bound_kind="lp")
    lower = search.lower
    if search.complete:
        converged = "; bound within 0.1 % of the best range value"
    elif search.stalled:
        converged = "; bound stalled at the LP grid's resolution (a range cell split to a point)"
    else:
        converged = "; bound not converged within the time limit"
    limited = "; the bound ignores the limits" if problem.limits.active else ""
    message = f"{how}; certified bound from {search.cells} range cells{converged}{limited}"
    theta, first = best.schedule.to_theta()
    return finished(problem, METHOD, best.schedule, theta * float(problem.omega[0]), first,
                    int(math.ceil(len(best.schedule) / 2)), "; ".join(filter(None, [message, note])),
                    lower, t0, bound_kind="lp", schedule_time=schedule_time)

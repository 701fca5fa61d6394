"""Fleet schedules of a few arcs by multistart: where a few arcs reach the targets (the LP's best
ranges are then isolated points and its walks zig-zag needlessly) and where a workspace or
distance limit rules out the LP's walks.

Each start is fitted to the targets by bounded least squares and shortened by SLSQP
(``local_arcs``, ``free_arcs``), or fitted within the path limits and shortened there
(``within_arcs``); ``few_arcs`` runs the multistart over the arc counts until its deadline.
"""
from __future__ import annotations

import inspect
import math
import time
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..time_scaling import newton_polish, random_seeds, solve_sqp
from ..units import FloatArray
from .fleet_candidate import DEEP_BREACH, Candidate, TerminalConstraint, breach, merge_steps
from .path_constraints import PathPenalty, limit_polish
from .problem import Problem

#: ``local_arcs``: least-squares evaluations per start, and the residual (× R) it must reach to go on.
FIT_EVALS = 60
FIT_TOL = 1e-6
#: ``few_arcs`` without a path limit: share of the starts that perturb the best schedule of their count.
HOP_SHARE = 1.0 / 3.0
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


def local_arcs(c: TerminalConstraint, seed: FloatArray, lower: float, upper: float) -> FloatArray | None:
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


def fit_targets(c: TerminalConstraint, seed: FloatArray, lower: float, upper: float,
                stall: bool = True) -> FloatArray | None:
    """Durations in [lower, upper] from ``seed`` onto the targets by bounded least squares
    (residuals in radii: the tolerances hold for micro-robots too); None unless within
    ``FIT_TOL`` R.  ``stall``: give up a fit still far off after ``STALL_ITERS`` (it seldom lands)."""
    scale = float(c.radius.max())

    def residuals(x: FloatArray) -> FloatArray:
        r: FloatArray = c(x)[0] / scale
        return r

    def jacobian(x: FloatArray) -> FloatArray:
        jac: FloatArray = c(x)[1] / scale
        return jac
    fit = least_squares(residuals, np.clip(seed, lower, upper), jac=jacobian,
                        bounds=(lower, upper), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=FIT_EVALS,
                        **(stalled() if stall else {}))
    x = np.clip(fit.x, lower, upper)
    return x if c.residual(x) <= FIT_TOL * scale else None


def fit_within(problem: Problem, c: TerminalConstraint, first: int, x0: FloatArray, lower: float,
               upper: float, weight: float) -> FloatArray | None:
    """Durations near ``x0`` fitted to the targets and, by a hinge penalty of the given weight,
    within the sampled path limits at once (bounded least squares, as ``local_arcs``); None
    unless the targets are reached to ``FIT_TOL`` R and the limits broken by ``FIT_BREACH`` R
    at most (often the fit stops on the targets but well outside: no start for SLSQP)."""
    scale = float(c.radius.max())
    penalty = PathPenalty(problem, x0.size, first)

    def residuals(x: FloatArray) -> FloatArray:
        r: FloatArray = np.r_[c(x)[0] / scale, weight * penalty(x)[0]]
        return r

    def jacobian(x: FloatArray) -> FloatArray:
        return np.vstack([c(x)[1] / scale, weight * penalty(x)[1]])
    fit = least_squares(residuals, np.clip(x0, lower, upper), jac=jacobian, bounds=(lower, upper),
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=FIT_EVALS, **stalled())
    x = newton_polish(c, np.clip(fit.x, lower, upper), lower, upper)
    inside = -float(np.min(penalty(x)[0], initial=0.0)) <= FIT_BREACH
    return x if inside and c.residual(x) <= FIT_TOL * scale else None


def stalled() -> dict[str, Any]:
    """``least_squares`` keyword arguments that end a fit still far from zero after
    ``STALL_ITERS`` iterations: a callback, on scipy ≥ 1.16 (older ones, e.g. Ubuntu 24.04's
    1.11, take none: the fit then runs to ``FIT_EVALS``)."""
    if not _LSQ_CALLBACK:
        return {}
    iters = [0]

    def callback(intermediate_result: Any) -> None:  # an OptimizeResult
        iters[0] += 1
        if iters[0] >= STALL_ITERS and intermediate_result.cost > STALL_COST:
            raise StopIteration
    return {"callback": callback}


_LSQ_CALLBACK = "callback" in inspect.signature(least_squares).parameters


def within_arcs(problem: Problem, c: TerminalConstraint, first: int, seed: FloatArray, lower: float,
                upper: float, weight: float, deadline: float, targets_first: bool = False) -> FloatArray | None:
    """``fit_within`` from one start (``targets_first``: from where the targets alone fit it,
    which reached the limits' optima from other starts), then shortened within the exact
    limits by ``limit_polish`` (from a point that meets them, or nearly: SLSQP from the free
    optimum, often far outside a workspace, seldom got back); None if any step fails."""
    if targets_first:
        fitted = fit_targets(c, seed, lower, upper, stall=False)
        if fitted is None:
            return None
        seed = fitted
    x = fit_within(problem, c, first, seed, lower, upper, weight)
    return None if x is None else limit_polish(problem, c, x, first, deadline)


def free_arcs(problem: Problem, c: TerminalConstraint, first: int, seed: FloatArray, lower: float,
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


def fewer_segments(theta: FloatArray, first: int, n: int) -> tuple[FloatArray, int]:
    """(θ, first sign) with at most ``n`` segments: the shortest removed (its neighbours merge)
    until so; a long walk's shape as a start for ``n`` arcs."""
    while theta.size > n:
        signs = first * (1.0 - 2.0 * (np.arange(theta.size) % 2))
        theta, first = merge_steps(np.delete(theta * signs, int(np.argmin(theta))))
    return theta, first


def walk_starts(problem: Problem, walks: list[Candidate], counts: list[int]) -> Iterator[tuple[FloatArray, int]]:
    """Starts for ``within_arcs`` from the shortest distinct walks the path limits rejected, each
    cut to every count (``fewer_segments``): their shape is near the free optimum's."""
    distinct = {(c.theta.size, round(c.T, 6)): c for c in walks}
    for cand in sorted(distinct.values(), key=lambda c: c.T)[:WALK_STARTS]:
        for n in counts:
            theta, first = fewer_segments(cand.theta, cand.first, n)
            if theta.size > 2 * int(problem.targeted.sum()):
                yield theta, first


def perturbed(theta: FloatArray, rng: np.random.Generator, lower: float) -> FloatArray:
    """A start near a found schedule: each duration scaled by a random factor (log-normal,
    ``PERTURB`` wide), zero ones given a little length (a neighbouring optimum's starts)."""
    base = np.maximum(theta, max(lower, PERTURB * float(theta.mean())))
    start: FloatArray = np.maximum(base * np.exp(rng.normal(0.0, PERTURB, theta.size)), lower)
    return start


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
    few, main, anchors = arc_counts(problem, incumbent, fewest_only or path)
    terminal = {(n, first): TerminalConstraint(problem, n, first) for n in main + few for first in (1, -1)}
    best, why = None, ""
    if path and walks and not fewest_only:  # first from the rejected walks' shapes
        best = from_walks(problem, walks, max(main), upper, deadline)  # (the most arcs kept most shape)
    visits = {key: 0 for key in terminal}  # under a path limit: ``within_arcs``, but ``free_arcs`` now and then
    for n, first in attempts(few, main, k, rounds, fewest_only, path, limits.active):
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
        cand, v = fit_start(problem, c, first, seed, upper, deadline, rng, best,
                            mode if path and n > 2 * k and mode != 1 else None)
        why = v or why
        if cand is not None and (best is None or cand.T < best.T):
            best = cand
        if cand is not None and ((n, first) not in anchors or cand.T < anchors[(n, first)].sum()):
            anchors[(n, first)] = cand.theta
    return best, why


def arc_counts(problem: Problem, incumbent: Candidate | None, no_anchor: bool
               ) -> tuple[list[int], list[int], dict[tuple[int, int], FloatArray]]:
    """(the counts below 2N, the multistart NLPs' counts, the anchors): the counts within
    ``max_segments``; the anchors (the shortest durations of each (count, first sign)) start
    with ``incumbent``'s, its count joining the NLPs' if missing, unless ``no_anchor``."""
    limits, k = problem.limits, int(problem.targeted.sum())
    nlp = (2 * k + 2, 4 * k, 2 * k, 2 * k + 4)

    def allowed(counts: Iterable[int]) -> list[int]:
        return [c for c in dict.fromkeys(counts) if limits.max_segments is None or c <= limits.max_segments]
    few = [c for c in allowed(range(1, 2 * k)) if c not in nlp]
    main = allowed(nlp) or few  # (a segment limit below 2N leaves only the fewer counts)
    anchors: dict[tuple[int, int], FloatArray] = {}
    if incumbent is not None and incumbent.theta.size in allowed(range(1, 4 * k + 5)) and not no_anchor:
        anchors[(incumbent.theta.size, incumbent.first)] = incumbent.theta
        if incumbent.theta.size not in main:
            main = main + [incumbent.theta.size]
    return few, main, anchors


def attempts(few: list[int], main: list[int], k: int, rounds: int, fewest_only: bool, path: bool,
             active: bool) -> Iterator[tuple[int, int]]:
    """The (count, first sign) of each start in turn: the counts below 2N, then ``rounds`` of the
    NLPs' counts, the fewer counts once more (no path limit), then, under a limit, on and on."""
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
    while not path and active and main:  # until the deadline
        yield from ((n, first) for n in main for first in (1, -1))


def from_walks(problem: Problem, walks: list[Candidate], count: int, upper: float, deadline: float
               ) -> Candidate | None:
    """The shortest ``within_arcs`` schedule from the rejected walks' shapes cut to ``count`` arcs."""
    best = None
    for theta, first in walk_starts(problem, walks, [count]):
        if time.perf_counter() > deadline:
            break
        c = TerminalConstraint(problem, theta.size, first)
        x = within_arcs(problem, c, first, theta, problem.limits.min_dwell, upper, 1.0, deadline)
        if x is not None and (best is None or x.sum() < best.T):
            best = Candidate(x, first, float(x.sum()))
    return best


def fit_start(problem: Problem, c: TerminalConstraint, first: int, seed: FloatArray, upper: float,
              deadline: float, rng: np.random.Generator, best: Candidate | None,
              within_mode: int | None) -> tuple[Candidate | None, str]:
    """One start's schedule: ``within_arcs`` with a random penalty weight when ``within_mode`` is
    set (0: fitted to the targets first), else ``free_arcs`` (no longer than ``best``)."""
    lower = problem.limits.min_dwell
    if within_mode is not None:
        weight = math.exp(rng.uniform(*np.log(PENALTY_WEIGHTS)))
        x = within_arcs(problem, c, first, seed, lower, upper, weight, deadline, within_mode == 0)
        return (None, "") if x is None else (Candidate(x, first, float(x.sum())), "")
    return free_arcs(problem, c, first, seed, lower, upper, deadline, math.inf if best is None else best.T)

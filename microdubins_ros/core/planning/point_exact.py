"""One robot to a point, exactly: the closed-form global optimum of paper IV-A for each p.

The candidates of ``min_time_exact`` (all KKT points: a first arc, then equal arcs) are
enumerated for both first directions; the best is the global optimum for that p.  The lower
bound is the shortest Dubins path to the point (``dubins``).

Limits: ``max_segments`` bounds the candidates' arc count (still global).  ``min_dwell`` is a
bound on the candidates too: when the best one meets it, it is still the global optimum; when
not, the time-scaled SLSQP with every arc ≥ min_dwell over 1..2p arcs (seeded by the candidates
with their short arcs lengthened by whole turns, which keeps the end point) gives a local
optimum, and the message says so.  Workspace and min_distance are checked on the result.
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..dubins import dubins_point_bound
from ..min_time_exact import ClosedFormCandidate, best_candidate, candidates, max_arcs_after_first, start_centre
from ..schedule import Schedule
from ..time_scaling import SqpOutcome, multistart, newton_roots, random_seeds, single_robot_constraint
from ..units import TWO_PI, FloatArray
from .limits import enforce
from .problem import Options, Problem
from .result import PlanResult, failed, finished
from .switch_budget import Attempt, OutOfReach, choose_p

METHOD = "exact"
#: Goals farther than this many radii are refused before any arithmetic that could overflow
#: (2p arcs move a robot at most 4pR, so no p below 2.5e8 reaches them).
FAR_RADII = 1e9
#: Random SLSQP starts per arc count when min_dwell cuts the closed form (besides its candidates).
EXACT_RANDOM_STARTS = 3
#: Longest min_dwell as radians turned: a float arc of θ rad ends within ~θ·1e-16 R, which
#: beyond this would eat into the residual tolerance (1e-8 R).
MAX_DWELL_TURN = 1e6


def dwell_too_long(problem: Problem) -> str | None:
    """Why ``problem.limits.min_dwell`` is too long for float arithmetic (see MAX_DWELL_TURN), or None."""
    turn = problem.limits.min_dwell * float(problem.omega.max())
    if turn <= MAX_DWELL_TURN:
        return None
    return (f"min_dwell = {problem.limits.min_dwell:g} s is {turn:.3g} rad of turning per arc: beyond "
            f"{MAX_DWELL_TURN:.0e} rad no float schedule ends within the residual tolerance")


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.n == 1 and problem.goals is not None else "one robot with one goal"


def smallest_p(x0: float, y0: float, alpha0: float, gx: float, gy: float,
               free_first: bool = False) -> int:
    """Smallest p whose 2p arcs reach the goal (unit radius): from the ring R ≤ |G − C1| ≤ (2k+1)R."""
    best = math.inf
    for s in (1, -1):
        cx, cy = start_centre(x0, y0, alpha0, s)
        d = math.hypot(gx - cx, gy - cy)
        if d < 1.0 - 1e-12:
            continue
        k = max(1, math.ceil((d - 1.0) / 2.0 - 1e-12))
        extra = 1 if (s == 1 or free_first) else 2  # arcs besides the k: the first (and θ_1 = 0)
        best = min(best, math.ceil((k + extra) / 2))
    return int(best)


def unit_problem(problem: Problem) -> tuple[tuple[float, float, float, float, float], float]:
    """((x0, y0, α0, gx, gy) divided by R, turn rate ω) of a one-robot problem."""
    R = float(problem.radius[0])
    assert problem.goals is not None  # (``supports``)
    x0, y0, a0 = problem.starts[0]
    gx, gy = problem.goals[0]
    if math.hypot(gx - x0, gy - y0) <= 1e-9 * R:
        raise ValueError("goal coincides with the start")
    return (x0 / R, y0 / R, a0, gx / R, gy / R), float(problem.omega[0])


@dataclass(frozen=True)
class ArcLimits:
    """The limits that shape a one-robot search, in scaled time: every arc ≥ ``dwell`` [rad turned]
    (``min_dwell`` × ω), at most ``max_arcs`` arcs (None: 2p)."""

    dwell: float = 0.0
    max_arcs: int | None = None

    @classmethod
    def of(cls, problem: Problem, omega: float) -> ArcLimits:
        """Those of ``problem.limits`` for a robot turning at ``omega`` [rad/s]."""
        return cls(problem.limits.min_dwell * omega, problem.limits.max_segments)


def plan_with(problem: Problem, options: Options, method: str,
              solve_at: Callable[[tuple[float, float, float, float, float], int, ArcLimits], Attempt]) -> PlanResult:
    """The shared frame of one-robot planners: start limits, reach check, p choice, bound, result
    (checked against every limit: ``limits.enforce``)."""
    t0 = time.perf_counter()
    unit, omega = unit_problem(problem)
    why = problem.limits.start_violation(problem) or dwell_too_long(problem)
    if why:
        return failed(problem, method, 1 if options.p == "auto" else int(options.p), str(why), math.nan, t0)
    distance = math.hypot(unit[3] - unit[0], unit[4] - unit[1])  # in radii; inf past ~1.8e308
    if not distance <= FAR_RADII:
        budget = options.p_max if options.p == "auto" else int(options.p)
        away = distance * float(problem.radius[0])
        away_text = f"{away:.3g} m" if math.isfinite(away) else f"more than {sys.float_info.max:.3g} m"
        return failed(problem, method, budget, f"goal is {away_text} away: beyond reach for p <= {budget} "
                                               f"(2p arcs reach at most {4 * budget * problem.radius[0]:.3g} m)",
                      math.nan, t0)
    need = smallest_p(*unit, options.free_first)
    bound = dubins_point_bound(*unit) / omega
    arc_limits = ArcLimits.of(problem, omega)
    try:
        p, att = choose_p(lambda pp: solve_at(unit, pp, arc_limits), options, need)
    except OutOfReach as exc:
        return failed(problem, method, exc.p, str(exc), bound, t0, min_p=need)
    if not math.isfinite(att.T):
        return failed(problem, method, p, f"planner failed: {att.message}", bound, t0, min_p=need)
    schedule = Schedule.from_theta(att.theta / omega, att.first_sign)
    return enforce(problem, finished(problem, method, schedule, att.theta, att.first_sign, p, att.message,
                                     bound, t0, min_p=need, nit=att.nit))


def padded(arcs: FloatArray, first: int, p: int, free_first: bool, T: float, nit: int, message: str) -> Attempt:
    """Arcs with alternating directions from ``first`` as θ padded to 2p (a −1 start gets θ_1 = 0 unless free)."""
    if first == -1 and not free_first:
        arcs, first = np.concatenate([[0.0], arcs]), 1
    return Attempt(np.concatenate([arcs, np.zeros(2 * p - arcs.size)]), first, T, nit, message)


def arc_plans(p: int, free_first: bool, max_arcs: int | None) -> list[tuple[int, int]]:
    """(first direction, arc count) of every schedule within budget p and ``max_arcs``."""
    top = 2 * p if max_arcs is None else min(2 * p, max_arcs)
    minus = top if free_first else min(top, 2 * p - 1)
    return [(1, n) for n in range(1, top + 1)] + [(-1, n) for n in range(1, minus + 1)]


def nonzero_arcs(theta: FloatArray, first: int) -> tuple[int, FloatArray]:
    """(first direction, arcs) of a candidate's θ without its zero arcs (only the first arc a, or
    all the equal arcs after it, can be zero)."""
    if theta[0] == 0.0:
        first, theta = -first, theta[1:]
    return first, theta[: int(np.count_nonzero(theta))]


Constraint = Callable[[FloatArray], tuple[FloatArray, FloatArray]]


@dataclass
class ArcSearch:
    """Time-scaled SLSQP with every arc in [lower, upper] for each (first direction, arc count) of
    a budget, each solved once however often p is raised (a local method).

    ``constraint_for(signs)`` is the terminal constraint of that direction sequence, with
    ``equations`` rows; ``period``: a whole-turn period of every θ (one robot), or None;
    ``seeds`` adds starts per (first, count) to ``random_starts`` random ones."""

    constraint_for: Callable[[FloatArray], Constraint]
    equations: int
    lower: float
    upper: float
    max_arcs: int | None
    free_first: bool
    random_starts: int
    seed: int
    period: float | None = None
    seeds: dict[tuple[int, int], list[FloatArray]] = field(default_factory=dict)
    solved: dict[tuple[int, int], SqpOutcome] = field(default_factory=dict)

    def outcome(self, first: int, n: int) -> SqpOutcome:
        """The best feasible point with n arcs from ``first`` (cached)."""
        if (first, n) not in self.solved:
            con = self.constraint_for(first * (1.0 - 2.0 * (np.arange(n) % 2)))
            rng = np.random.default_rng([self.seed, n, first + 1])
            starts = [*self.seeds.get((first, n), []),
                      *random_seeds(n, self.random_starts, rng, self.upper, self.lower)]
            if n <= self.equations:  # isolated solutions: Newton, not SLSQP's iteration limit
                out = newton_roots(con, starts, self.lower, self.upper, self.period)
            else:
                out = multistart(con, n, starts, self.upper, lower=self.lower, polish=True)
            self.solved[(first, n)] = out
        return self.solved[(first, n)]

    def best(self, p: int) -> Attempt:
        """The best schedule over every (first, count) of budget p, θ padded to 2p (local)."""
        plans = arc_plans(p, self.free_first, self.max_arcs)
        top = max(n for _, n in plans)
        found = [(out.T, first, out) for first, n in plans if (out := self.outcome(first, n)).success]
        if not found:
            return Attempt.none(p, f"no schedule of 1..{top} arcs, each at least min_dwell, found")
        T, first, out = min(found, key=lambda f: f[0])
        return padded(out.theta, first, p, self.free_first, T, out.nit,
                      f"SLSQP over 1..{top} arcs, each at least min_dwell")


def point_dwell_search(unit: tuple[float, float, float, float, float], limits: ArcLimits, options: Options,
                 random_starts: int | None = None) -> ArcSearch:
    """The ``ArcSearch`` of a unit robot to its goal with every arc ≥ ``limits.dwell`` (scaled time)."""
    return ArcSearch(lambda signs: single_robot_constraint(*unit, signs), 2, limits.dwell,
                     limits.dwell + TWO_PI, limits.max_arcs, options.free_first,
                     options.starts if random_starts is None else random_starts, options.seed, TWO_PI)


def add_candidate_seeds(search: ArcSearch, cands: Sequence[ClosedFormCandidate]) -> None:
    """Every candidate as SLSQP starts: its short arcs lengthened by whole turns (same end point,
    feasible) and raised to the dwell (near the optimum when that bound is active)."""
    d = search.lower
    for c in cands:
        first, arcs = nonzero_arcs(c.theta(), c.first_sign)
        if arcs.size == 0:
            continue
        starts = search.seeds.setdefault((first, arcs.size), [])
        for seed in (arcs + np.where(arcs < d, TWO_PI * np.ceil((d - arcs) / TWO_PI), 0.0), np.maximum(arcs, d)):
            if not any(np.array_equal(seed, s) for s in starts):
                starts.append(seed)


def closed_form(unit: tuple[float, float, float, float, float], p: int, free_first: bool,
                limits: ArcLimits = ArcLimits(), search: ArcSearch | None = None) -> Attempt:
    """The best closed-form candidate for budget p (with at most ``limits.max_arcs`` arcs), as θ
    padded to 2p (a −1 start gets θ_1 = 0); if it has an arc shorter than ``limits.dwell``, the
    better of ``search`` (SLSQP, local) and the best lengthened candidate."""
    c = best_candidate(*unit, p, free_first, max_arcs=limits.max_arcs)
    if c is None:
        cap = "" if limits.max_arcs is None else f" with at most max_segments = {limits.max_arcs} arcs"
        return Attempt.none(p, f"unreachable{cap}")
    if c.meets_dwell(limits.dwell):
        note = " (its arcs meet min_dwell)" if limits.dwell > 0 else ""
        return padded(c.theta(), c.first_sign, p, free_first, c.T, 0, f"closed form{note}")
    search = search or point_dwell_search(unit, limits, Options(free_first=free_first))
    cands = [c for c in candidates(*unit, max_arcs_after_first(p, free_first))
             if limits.max_arcs is None or c.arcs <= limits.max_arcs]
    add_candidate_seeds(search, cands)
    lifted = min(cands, key=lambda cand: cand.lifted(limits.dwell).sum())
    local = search.best(p)
    T_lift = float(lifted.lifted(limits.dwell).sum())
    why = ("min_dwell: the closed form's optimum has an arc shorter than min_dwell, so this is a local "
           "optimum, not the closed form's global one")
    if math.isfinite(local.T) and local.T <= T_lift:
        return Attempt(local.theta, local.first_sign, local.T, local.nit, f"{why}: {local.message}")
    first, arcs = nonzero_arcs(lifted.lifted(limits.dwell), lifted.first_sign)
    return padded(arcs, first, p, free_first, T_lift, local.nit,
                  f"{why}: a closed-form candidate with its short arcs lengthened by whole turns")


def plan(problem: Problem, options: Options) -> PlanResult:
    """Minimum-time schedule taking the one robot of ``problem`` to its goal (global for each p,
    unless min_dwell cuts the closed form's optimum: then local, as the message says)."""
    searches: dict[ArcLimits, ArcSearch] = {}

    def solve_at(unit: tuple[float, float, float, float, float], p: int, limits: ArcLimits) -> Attempt:
        search = searches.get(limits) or searches.setdefault(limits, point_dwell_search(unit, limits, options,
                                                                                  EXACT_RANDOM_STARTS))
        return closed_form(unit, p, options.free_first, limits, search)
    return plan_with(problem, options, METHOD, solve_at)

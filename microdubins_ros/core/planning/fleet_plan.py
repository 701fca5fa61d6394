"""Several robots, each to its own target, under one field: a schedule and a certified bound.

``fleet_bound.RangeSearch`` finds the walk range whose point-mass LP is smallest (the infimum
over all walks, approached by ever finer back-and-forths) and certifies a lower bound on every
walk.  The schedule is that range's walk — to one end, then to the other, zig-zagging at each
LP mass point — projected onto the exact terminal constraints (Gauss–Newton, closed-form
Jacobian of ``time_scaling``) and shortened by gradient projection (``fleet_walks``).  Where a
few arcs suffice (the LP then has no mass to place: its best ranges are isolated points) a short
multistart over few-segment schedules is tried too (``fleet_few_arcs``).  Limits: ``min_dwell``
and ``max_segments`` shape the walk and bound the durations; ``workspace`` and ``min_distance``
are checked exactly and a violating candidate is replaced by the next one (the bound ignores
limits: still valid).

This module is the planner (``plan``, ``supports``): it shares the time limit between those
steps, keeping what it has found so far in a ``FleetPlan``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..schedule import Schedule
from .fleet_bound import Range, RangeSearch, Robots
from .fleet_candidate import Candidate
from .fleet_few_arcs import few_arcs
from .fleet_pairs import PairBound, pair_bound
from .fleet_walks import FINE_TURN, FINER, repair, schedules, walk_note
from .problem import Options, Problem
from .result import PlanResult, failed, finished

METHOD = "lp"
#: Relative turn-rate spacing below which robots count as turning at the same rate.
SAME_RATE = 1e-9
#: Relative turn-rate spacing below which the result notes how long telling them apart takes.
NEAR_RATE = 1e-2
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
#: Most of the time limit spent first on schedules of fewer than 2N arcs (``few_arcs(fewest_only=True)``).
FEWEST_SHARE = 0.02
#: T above this multiple of the bound: also try few-arc schedules (``few_arcs``).
FEW_ARCS_GAP = 1.02


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.goals is not None else "a target for at least one robot"


def check_rates(problem: Problem) -> None:
    """ValueError when targeted robots that turn at one rate are asked for inconsistent motions.

    Robots with one ω move as rotated and scaled copies: robot j's displacement is
    R_j e^{iα_j} W for one common W, so their targets must agree on W.
    """
    omega, t = problem.omega, problem.targeted
    assert problem.goals is not None  # (``supports``)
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
    assert problem.goals is not None  # (``supports``)
    scale = float(problem.radius[t].max())
    return Robots(problem.starts[t], problem.radius[t] / scale, problem.omega[t],
                  (problem.goals[t] - problem.starts[t, :2]) / scale)


@dataclass
class FleetPlan:
    """One fleet plan in progress: its time budget (``perf_counter`` times [s]), the range search,
    the best schedule so far and how it was found, and what the steps passed on to each other."""

    problem: Problem
    t0: float  # when planning began
    limit: float  # the time limit [s]
    deadline: float  # no new step starts after this
    reserve: float  # kept from the range search for polishing and few arcs [s]
    search: RangeSearch
    best: Candidate | None = None
    best_range: Range | None = None  # the range whose walk ``best`` is (if a walk)
    schedule_time: float | None = None  # when ``best`` was found, from ``t0`` [s]
    how: str = ""  # how ``best`` was found (the message)
    why: str = ""  # why the last step found nothing (the message when nothing is found)
    tried: set[tuple[float, float, bool]] = field(default_factory=set)  # the ranges polished
    rejected: list[Candidate] = field(default_factory=list)  # walks that broke a limit
    refined: bool = False  # the final range's finer walk was polished during the search
    polish_cost: float = 0.0  # [s] per zig-zag fineness of the last range polished
    pair: PairBound = field(default_factory=lambda: PairBound(0.0))  # the near-identical pairs' bound

    def left(self) -> float:
        """Seconds until the deadline."""
        return self.deadline - time.perf_counter()

    def adopt(self, cand: Candidate, how: str) -> None:
        """``cand`` is the best schedule now, found ``how``."""
        self.best, self.schedule_time, self.how = cand, time.perf_counter() - self.t0, how


def begin(problem: Problem, robots: Robots, limit: float, t0: float) -> FleetPlan:
    """The budget: the deadline, and the time kept from the range search for polishing what the
    last search found and for few-arc schedules; more under limits, which rule out the LP's walks
    more often than not (and which the bound ignores).  The pair bound (``fleet_pairs``) is the
    search's floor: a bound on every walk, kept when the span widens."""
    path = problem.limits.workspace is not None or problem.limits.min_distance > 0
    reserve = (PATH_RESERVE if path else 0.4 if problem.limits.active else 0.1) * limit
    pair = pair_bound(robots)
    search = RangeSearch(robots, 8 * math.pi / float(robots.omega.min()), keep=12 if problem.limits.active else 6,
                         floor=pair.value)
    return FleetPlan(problem, t0, limit, t0 + DEADLINE_SHARE * limit, reserve, search,
                     why=f"no walk reaches every target within {limit:g} s of planning", pair=pair)


def fewest_arcs(state: FleetPlan, seed: int) -> None:
    """Targets a few arcs reach exactly (fewer durations than constraints: cheap Gauss–Newton)
    are tried first; the LP's walks only approach them (their ranges are isolated points)."""
    few, _ = few_arcs(state.problem, time.perf_counter() + FEWEST_SHARE * state.limit, np.random.default_rng(seed),
                      fewest_only=True)
    if few is not None:
        state.adopt(few, f"{len(few.theta)} arcs fitted exactly to the targets (fewer durations than constraints)")
        state.search.upper = few.T


def search_walks(state: FleetPlan) -> None:
    """The range search in slices; after each, the best new ranges are polished at once (a
    schedule as soon as its range is known), the first only once the search has settled (its
    best range within ``SETTLED`` of its bound) or its share of the time is spent."""
    while state.left() > state.reserve:
        search = state.search
        search.run(min(SLICE * state.limit, state.left() - state.reserve), cells=SLICE_CELLS)
        if search.exhausted:  # every walk within the span is ruled out: up to twice as far (or the incumbent)
            state.search = search.widened(min(2.0 * search.span, 1.001 * search.incumbent))
            continue
        if search.best is None or (state.best is None and search.lower < (1 - SETTLED) * search.best.value
                                   and time.perf_counter() - state.t0 < SCHEDULE_SHARE * state.limit):
            continue
        # the three best ranges; all of them, with coarser walks too, while limits reject every walk
        for found in search.ranges[:3] if state.best is not None else search.ranges:
            polish_range(state, found)
        if search.complete or search.stalled:
            break


def polish_range(state: FleetPlan, found: Range) -> None:
    """The best walk of ``found`` (not tried yet, and with a value below the best schedule's T)
    that meets every limit: the final range's finer walks, else the usual finenesses."""
    problem, search, best = state.problem, state.search, state.best
    key = (round(found.a, 9), round(found.b, 9), found.a_first)
    if key in state.tried or (best is not None and found.value >= best.T):
        return
    state.tried.add(key)
    turns = (FINE_TURN, 2 * FINE_TURN) if best is not None or not problem.limits.active \
        else (FINE_TURN, 2 * FINE_TURN, 4 * FINE_TURN, math.inf)
    walks_until = state.deadline - state.reserve
    cand = None
    if search.complete and found is search.best:  # the final range: its finer walks
        cand, why_not = schedules(problem, found, (FINE_TURN / FINER, FINE_TURN), walks_until, state.rejected)
        state.refined = cand is not None
    if cand is None:
        began = time.perf_counter()
        cand, why_not = schedules(problem, found, turns, walks_until, state.rejected)
        state.polish_cost = (time.perf_counter() - began) / len(turns)
    if cand is not None and (best is None or cand.T < best.T - 1e-12):
        state.adopt(cand, walk_note(cand))
        state.best_range = found
        search.upper = cand.T
    elif cand is None:
        state.why = why_not


def refine(state: FleetPlan) -> None:
    """The best range's walk with finer zig-zags (closer to its LP): about ``FINER`` times the
    segments of its last polish, and at least as many times its cost; only if that fits in the
    time left."""
    if state.best_range is not None and not state.refined and state.left() > FINER * state.polish_cost:
        cand, _ = schedules(state.problem, state.best_range, (FINE_TURN / FINER,), deadline=state.deadline)
        if cand is not None and state.best is not None and cand.T < state.best.T - 1e-12:
            state.adopt(cand, walk_note(cand))


def repair_walks(state: FleetPlan) -> None:
    """Under a path limit a quarter of what is left goes to mending rejected walks (the rest to few arcs)."""
    problem = state.problem
    fixed = repair(problem, state.rejected, state.best, time.perf_counter() + REPAIR_SHARE * max(0.0, state.left()))
    if fixed is not None and fixed is not state.best:
        names = [n for n, on in (("workspace", problem.limits.workspace is not None),
                                 ("min_distance", problem.limits.min_distance > 0)) if on]
        state.adopt(fixed, f"{len(fixed.theta)} segments brought within the {' and '.join(names)} limit by SLSQP "
                           "with sampled path constraints (checked exactly)")


def more_arcs(state: FleetPlan, seed: int) -> None:
    """Few-arc schedules until the deadline when the walks left a gap (or under any limit, which
    the bound ignores), from random starts, perturbed bests and the rejected walks' shapes."""
    best = state.best
    if (best is None or best.T > FEW_ARCS_GAP * state.search.lower or state.problem.limits.active) \
            and state.left() > 0:
        few, why_few = few_arcs(state.problem, state.deadline, np.random.default_rng([seed, 1]), incumbent=best,
                                walks=state.rejected)
        if few is not None and (best is None or few.T < best.T - 1e-12):
            state.adopt(few, f"{len(few.theta)} arcs from random, perturbed or rejected walks' starts by least "
                             "squares and SLSQP (the LP's walks were longer)")
        state.why = why_few or state.why


def result(state: FleetPlan, note: str) -> PlanResult:
    """The plan's result: the best schedule with the search's certified bound, or why none."""
    problem, search, best = state.problem, state.search, state.best
    if best is None:
        return failed(problem, METHOD, 0, "; ".join(filter(None, [state.why, note])), search.lower, state.t0,
                      bound_kind="lp")
    lower = search.lower
    if search.complete:
        converged = "; bound within 0.1 % of the best range value"
    elif search.stalled:
        converged = "; bound stalled at the LP grid's resolution (a range cell split to a point)"
    else:
        converged = "; bound not converged within the time limit"
    limited = "; the bound ignores the limits" if problem.limits.active else ""
    message = f"{state.how}; certified bound from {search.cells} range cells{converged}{limited}"
    if state.pair.value > 0 and lower <= state.pair.value * (1 + 1e-9):
        i, j = (int(k) + 1 for k in np.flatnonzero(problem.targeted)[[state.pair.i, state.pair.j]])
        message += (f" (the bound is the near-identical pair bound of robots {i} and {j}: "
                    f"{state.pair.value:.6g} s; docs/planners.md#near-identical-robots)")
    theta, first = best.schedule.to_theta()
    return finished(problem, METHOD, best.schedule, theta * float(problem.omega[0]), first,
                    int(math.ceil(len(best.schedule) / 2)), "; ".join(filter(None, [message, note])),
                    lower, state.t0, bound_kind="lp", schedule_time=state.schedule_time)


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
    goal = problem.limits.goal_violation(problem)
    if goal is not None:
        return failed(problem, METHOD, 0, f"a target breaks a limit: {goal.reason}", math.nan, t0, bound_kind="lp")
    robots = targeted_robots(problem)
    if np.max(np.hypot(*robots.need.T)) <= 1e-12 * max(1.0, float(robots.radius.max())):
        return finished(problem, METHOD, Schedule(np.zeros(0), np.zeros(0)), np.zeros(0), 1, 0,
                        "every robot is already at its target", 0.0, t0, bound_kind="lp", schedule_time=0.0)
    state = begin(problem, robots, float(options.time_limit), t0)
    fewest_arcs(state, options.seed)
    search_walks(state)
    refine(state)
    repair_walks(state)
    more_arcs(state, options.seed)
    return result(state, note)

"""Planning among obstacles: one robot to a point, or a fleet each to its target, around an arena.

The open-plane planners do not know obstacles; this one does, and uses them:

1. **Open-plane optimum first.** The problem without the arena goes to the open-plane planner
   (``point_exact`` for one robot, the fleet LP planner for N); if its schedule is clear of the
   arena (the exact check, ``problem.limits.violation``) it is returned at once: it is optimal
   among obstacles too (one robot: globally for its p; a fleet: as good as the fleet planner's).
2. **Mending.** Else that schedule is mended by SLSQP with sampled clearance rows
   (``arena_mend``): often a small detour suffices.
3. **Search.** A tree over the states of all robots (one field moves them all), grown RRT-style:
   a random point for a random robot, the node whose robot is nearest, the best of a few random
   controls (sign, duration ≥ min_dwell) towards it — every edge checked exactly.  From new
   nodes the open-plane planner connects to the targets (for a fleet only from nodes where every
   robot sees its target past the inflated obstacles); a connection the exact check accepts is a
   solution, mended shorter (SLSQP) as polish.
4. **Bound.** max(open-plane bound, each robot's shortest path around the obstacles inflated by
   its body radius over its speed R·ω, ``arena_bound``); the message says which.

Nothing is returned as found that the exact check rejects; a target inside an obstacle, or a
robot with no path around them for its body, fails at once with the reason.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from ..arena import Arena, Polygon
from ..propagation import arc, propagate
from ..schedule import Schedule
from ..units import FloatArray
from . import fleet_plan, point_exact
from .arena_bound import PathBound, inflated, obstacle_shapes, path_bound, route
from .arena_geometry import Obstacles, arena_of, body_radius
from .arena_guide import Guide
from .arena_mend import mend, random_start
from .limits import Limits, enforce
from .problem import Options, Problem
from .result import PlanResult, failed, finished

METHOD = "arena"
#: Random controls drawn per extension, and how many of the best are checked; goal bias (share
#: of RRT samples that are a target); share of guided steps, and their tournament size.
CONTROLS = 8
TRIES = 8
GOAL_BIAS = 0.15
GUIDED = 0.5
TOURNAMENT = 6
#: Shortest and longest control [rad turned by the steered robot] (the shortest is also ≥ min_dwell).
SHORTEST_TURN, LONGEST_TURN = 0.15, math.pi
#: Switch budget of the one-robot connections (auto up to this p).
CONNECT_P_MAX = 4
#: Time limit of one fleet connection [share of the planner's time limit] and of the open-plane plan.
FLEET_CONNECT_SHARE = 0.08
OPEN_SHARE = 0.25
#: A connection from the untried node of lowest cost-to-go every this share of the time limit.
CONNECT_PERIOD = 0.1
#: Most of the time limit spent mending the open-plane optimum, and polishing the best found.
MEND_SHARE = 0.1
#: A fleet's open-plane optimum is mended for up to this share (its best chance: a search over
#: joint states rarely finds what a local repair does).
FLEET_MEND_SHARE = 0.6
#: Most of the time limit spent mending one one-robot connection that hits an obstacle.
MEND_CONNECT = 0.01
POLISH_SHARE = 0.1
#: Margins [R] of the waypoint routes (``via_waypoints``), tried in turn.
WAYPOINT_MARGINS = (0.5, 0.25, 1.0)
#: Share of the time limit spent searching for a better solution once one is found (then polish).
IMPROVE_SHARE = 0.3
#: Margin of the certified edge check [R] (``edge_clear``).
CERTIFY = 0.03
#: A fleet node is connected only where every robot's straight line to its target keeps this
#: many radii (R) clear of the inflated obstacles (farther robots still detour on arcs).
SIGHT_RADII = 0.5


def preferred(problem: Problem) -> bool:
    """Whether ``method="auto"`` takes this planner first: when the problem has an arena, or is
    one robot's goal inside a workspace (the closed form only checks the workspace; this searches
    it when the optimum leaves it)."""
    return arena_of(problem) is not None or (problem.kind == "goal" and problem.limits.workspace is not None)


def workspace_frame(workspace: tuple[float, float, float, float], margin: float) -> Arena:
    """The outside of ``workspace`` as four walls ``margin`` [m] thick: leaving the box is touching one."""
    x0, y0, x1, y1 = workspace
    m = max(margin, 1e-3 * max(x1 - x0, y1 - y0))
    walls = [((x0 - m, y0 - m), (x1 + m, y0)), ((x0 - m, y1), (x1 + m, y1 + m)),
             ((x0 - m, y0), (x0, y1)), ((x1, y0), (x1 + m, y1))]
    return Arena(tuple(Polygon(np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]]]), f"workspace {side}")
                       for (a, b), side in zip(walls, ("y_min", "y_max", "x_min", "x_max"), strict=True)), (), None)


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    if problem.goals is None or problem.kind not in ("goal", "fleet"):
        return "a goal or fleet problem (targets for the robots)"
    if problem.kind == "goal" and problem.n != 1:
        return "one robot with one goal"
    return None


def without_arena(limits: Limits) -> Limits:
    """``limits`` with no arena (the open plane; every other limit kept)."""
    return dataclasses.replace(limits, arena=None)


def edge_limits(limits: Limits) -> Limits:
    """The limits one edge (or connection) of a tree is checked against: the path limits, not
    those of the whole schedule (dwell is kept by construction, the segment count at the end)."""
    return dataclasses.replace(limits, min_dwell=0.0, max_segments=None)


@dataclass
class Node:
    """A tree node: every robot's state, its parent and the control leading here, T so far [s]."""

    states: FloatArray
    parent: int
    duration: float
    sign: int
    T: float
    tried: bool = False
    cost: float = math.inf  # the guide's cost-to-go [s]


@dataclass
class Search:
    """A tree search in progress with the best solution so far (a schedule [s])."""

    problem: Problem
    obstacles: Obstacles
    rng: np.random.Generator
    deadline: float
    sight: Any  # shapely geometry: inflated obstacles a straight line to a target must miss
    region: FloatArray  # (x_min, y_min, x_max, y_max) to sample in [m]
    guide: Guide
    nodes: list[Node] = field(default_factory=list)
    best: Schedule | None = None
    how: str = ""
    connections: int = 0
    edges_checked: int = 0

    def path(self, k: int) -> list[tuple[float, int]]:
        """The (duration, sign) controls from the root to node k."""
        out = []
        while k > 0:
            n = self.nodes[k]
            out.append((n.duration, n.sign))
            k = n.parent
        return out[::-1]

    def offer(self, sched: Schedule, how: str) -> bool:
        """Keep ``sched`` if it beats the best (after the whole-schedule exact check)."""
        sched = sched.compressed()
        if self.best is not None and sched.total_time >= self.best.total_time - 1e-12:
            return False
        if self.problem.limits.violation(self.problem, sched) is not None:
            return False
        self.best, self.how = sched, how
        return True


def at(problem: Problem, states: FloatArray, limits: Limits) -> Problem:
    """``problem`` from ``states`` under ``limits``."""
    return dataclasses.replace(problem, starts=states, limits=limits)


def open_plan(problem: Problem, options: Options, time_limit: float, p_max: int | None = None) -> PlanResult:
    """The open-plane planner's result for ``problem`` (its arena dropped)."""
    sub = at(problem, problem.starts, without_arena(problem.limits))
    if problem.kind == "goal":
        opts = Options(p=options.p if p_max is None else "auto", p_max=p_max or options.p_max, p_tol=options.p_tol,
                       free_first=options.free_first if p_max is None else True, starts=options.starts,
                       seed=options.seed)
        return point_exact.plan(sub, opts)
    opts = Options(p=options.p, p_max=options.p_max, seed=options.seed, time_limit=max(1e-3, time_limit))
    return fleet_plan.plan(sub, opts)


def edge_clear(search: Search, states: FloatArray, duration: float, sign: int) -> bool:
    """Whether one control from ``states`` keeps every robot clear, certified conservatively: the
    clearance is 1-Lipschitz along the path, so samples at most 2·``CERTIFY`` R of arc apart whose
    clearance exceeds the body radius by ``CERTIFY`` R prove the whole arc clear (the exact check of
    the whole schedule stays the last word)."""
    p = search.problem
    rate = sign * p.omega
    length = float(np.max(p.radius * p.omega)) * duration
    count = max(2, int(math.ceil(length / (2.0 * CERTIFY * float(p.radius.max())))))
    f = np.linspace(0.0, 1.0, count + 1)[1:]
    pts = arc(np.broadcast_to(states, (f.size, p.n, 3)), p.radius, f[:, None] * rate[None, :] * duration)
    xy = pts[..., :2].reshape(-1, 2)
    robot = np.tile(np.arange(p.n), f.size)
    need = body_radius(p)[robot] + CERTIFY * float(p.radius.max())
    if np.any(search.obstacles.clearance(xy) < need):
        return False
    w = p.limits.workspace
    if w is not None and (np.any(xy - need[:, None] < np.asarray(w[:2]))
                          or np.any(xy + need[:, None] > np.asarray(w[2:]))):
        return False
    if p.limits.min_distance > 0 and p.n > 1:
        q = pts[..., :2]
        i, j = np.triu_indices(p.n, 1)
        apart = np.hypot(*np.moveaxis(q[:, i] - q[:, j], -1, 0))
        if np.any(apart < p.limits.min_distance + 2 * CERTIFY * float(p.radius.max())):
            return False
    search.edges_checked += 1
    return True


def sees_targets(search: Search, states: FloatArray) -> bool:
    """Whether every targeted robot's straight line to its target misses the inflated obstacles."""
    p = search.problem
    assert p.goals is not None
    t = p.targeted
    lines = shapely.linestrings(np.stack([states[t, :2], p.goals[t]], axis=1))
    return not bool(np.any(shapely.intersects(lines, search.sight)))


def connect(search: Search, k: int, options: Options, time_limit: float) -> None:
    """The open-plane planner from node k to the targets, mended around the obstacles if it hits
    one (within ``time_limit`` [s] too); a solution if the exact check accepts it."""
    p = search.problem
    node = search.nodes[k]
    node.tried = True
    search.connections += 1
    began = time.perf_counter()
    sub = at(p, node.states, p.limits)
    res = open_plan(sub, options, time_limit, CONNECT_P_MAX)
    if not res.success:
        return
    prefix = search.path(k)
    if search.best is not None and node.T + res.T >= search.best.total_time:
        return
    tail: Schedule | None = res.schedule
    edge = at(p, node.states, edge_limits(p.limits))
    if edge.limits.violation(edge, res.schedule) is not None:
        left = time_limit - (time.perf_counter() - began) if p.kind == "fleet" \
            else MEND_CONNECT * float(options.time_limit)
        tail = mend(edge, search.obstacles, res.schedule, time.perf_counter() + left) if left > 0 else None
    if tail is not None:
        total = Schedule.from_segments([*prefix, *zip(tail.durations, tail.signs.tolist(), strict=True)])
        search.offer(total, f"tree search ({len(search.nodes)} nodes, {search.connections} connections)")


def extend(search: Search, options: Options) -> int | None:
    """One step of the tree: half the time RRT-style (towards a random point, from the node whose
    steered robot is nearest), half guided (from the best of a few random nodes by the guide's
    cost-to-go, the control that lowers it most); a new node (its index), or None."""
    p, rng = search.problem, search.rng
    assert p.goals is not None
    targeted = np.flatnonzero(p.targeted)
    j = int(rng.choice(targeted)) if p.n > 1 else 0
    guided = rng.random() < GUIDED
    if guided:
        pick = rng.integers(0, len(search.nodes), TOURNAMENT)
        k = int(pick[np.argmin([search.nodes[i].cost for i in pick])])
        q = p.goals[j]
    else:
        q = p.goals[j] if rng.random() < GOAL_BIAS else rng.uniform(search.region[:2], search.region[2:])
        pos = np.array([n.states[j, :2] for n in search.nodes])
        k = int(np.argmin(np.hypot(*(pos - q).T)))
    node = search.nodes[k]
    omega = float(p.omega[j])
    lo = max(p.limits.min_dwell, SHORTEST_TURN / omega)
    hi = max(lo, LONGEST_TURN / omega)
    signs = rng.choice((-1, 1), CONTROLS)
    ds = rng.uniform(lo, hi, CONTROLS)
    ends = arc(np.broadcast_to(node.states, (CONTROLS, p.n, 3)), p.radius,
               (signs * ds)[:, None] * p.omega[None, :])
    costs = search.guide.costs(ends)
    score = costs if guided else np.hypot(*(ends[:, j, :2] - q).T)
    for c in np.argsort(score)[:TRIES]:
        if not np.isfinite(costs[c]):
            break
        d, sign = float(ds[c]), int(signs[c])
        if edge_clear(search, node.states, d, sign):
            search.nodes.append(Node(ends[c], k, d, sign, node.T + d, cost=float(costs[c])))
            return len(search.nodes) - 1
    return None


def via_waypoints(search: Search, options: Options, arena: Any) -> None:
    """One robot: legs of the open-plane optimum through the corners of its shortest route around
    the obstacles inflated by its body and a margin (``WAYPOINT_MARGINS`` R), each leg checked
    exactly and mended if it hits; the chain is a solution (the polish then shortens it)."""
    p = search.problem
    assert p.goals is not None
    shapes = obstacle_shapes(arena)
    R, body = float(p.radius[0]), float(body_radius(p)[0])
    w = p.limits.workspace
    pts = np.r_[p.starts[:, :2], p.goals]
    scale = max(1.0, float(np.max(np.abs(pts))))
    for m in WAYPOINT_MARGINS:
        if time.perf_counter() > search.deadline:
            return
        r = body + m * R
        box = None if w is None else np.array([w[0] + r, w[1] + r, w[2] - r, w[3] - r])
        if box is not None and not (box[0] < box[2] and box[1] < box[3]):
            continue
        _, corners = route(p.starts[0, :2], p.goals[0], inflated(shapes, r), box, scale)
        if corners.shape[0] < 3:
            continue
        state, legs = p.starts.copy(), []
        for q in corners[1:]:
            leg = open_leg(search, state, q, options)
            if leg is None:
                break
            legs += list(zip(leg.durations, leg.signs.tolist(), strict=True))
            state = propagate(state, p.radius, p.charge_to_mass, leg.durations,
                              leg.signs.astype(float) * p.field_magnitude)
        else:
            search.offer(Schedule.from_segments(legs), f"legs through {corners.shape[0] - 2} corners of the "
                                                      f"shortest route around the obstacles (margin {m:g} R)")


def open_leg(search: Search, state: FloatArray, point: FloatArray, options: Options) -> Schedule | None:
    """The open-plane optimum from ``state`` to ``point``, mended if it hits an obstacle; None if
    no clear leg is found."""
    p = search.problem
    sub = dataclasses.replace(p, starts=state, goals=np.asarray(point, dtype=float)[None],
                              limits=edge_limits(p.limits))
    res = open_plan(sub, options, 0.0, CONNECT_P_MAX)
    if not res.success:
        return None
    if sub.limits.violation(sub, res.schedule) is None:
        return res.schedule
    return mend(sub, search.obstacles, res.schedule, time.perf_counter() + MEND_CONNECT * float(options.time_limit))


def sample_region(problem: Problem, obstacles: Any) -> FloatArray:
    """Where the tree samples: the workspace, else the box of starts, targets and obstacles grown by 2R."""
    w = problem.limits.workspace
    if w is not None:
        return np.asarray(w, dtype=float)
    assert problem.goals is not None
    pts = np.r_[problem.starts[:, :2], problem.goals[problem.targeted]]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if not obstacles.is_empty:
        b = np.asarray(obstacles.bounds)
        lo, hi = np.minimum(lo, b[:2]), np.maximum(hi, b[2:])
    grow = 2.0 * float(problem.radius.max())
    region: FloatArray = np.r_[lo - grow, hi + grow]
    return region


def bound_note(open_bound: float, vis: PathBound, kind: str) -> tuple[float, str, str]:
    """(the larger bound [s], its kind, the message's words)."""
    if math.isfinite(open_bound) and open_bound >= vis.T:
        return open_bound, kind, f"bound: open plane ({kind})"
    return vis.T, "visibility", f"bound: visibility graph, robot {vis.robot + 1}"


def plan(problem: Problem, options: Options) -> PlanResult:
    """Schedule the robot(s) to the target(s) around the arena within ``options.time_limit`` s."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(reason)
    if problem.kind == "fleet":
        fleet_plan.check_rates(problem)
    deadline = t0 + float(options.time_limit)
    arena = arena_of(problem)
    if arena is None and problem.kind == "goal" and problem.limits.workspace is not None:
        first = open_plan(problem, options, OPEN_SHARE * float(options.time_limit))
        if first.success and problem.limits.violation(problem, first.schedule) is None:
            return first  # the closed form inside the workspace: nothing to search
        frame = workspace_frame(problem.limits.workspace, 2.0 * float(problem.radius.max()))
        inside = plan(dataclasses.replace(problem, limits=dataclasses.replace(problem.limits, arena=frame)), options)
        if inside.success or not first.message:
            return inside
        first.message += f"; a search inside the workspace found no other schedule within {options.time_limit:g} s"
        return first
    if arena is None:  # the open plane: its planner's result as it is
        res = open_plan(problem, options, float(options.time_limit))
        if not res.success:
            return failed(problem, METHOD, res.p, res.message, res.lower_bound, t0, bound_kind=res.bound_kind)
        return done(problem, res.schedule, f"no arena: the open-plane planner's result ({res.method}: {res.message})",
                    res.lower_bound, res.bound_kind, t0)
    obstacles = Obstacles.of(arena)
    kind0 = "dubins" if problem.kind == "goal" else "lp"
    start = problem.limits.start_violation(problem)
    if start is not None:
        return failed(problem, METHOD, 1, f"the start breaks a limit: {start}", math.nan, t0, bound_kind=kind0)
    goal = problem.limits.goal_violation(problem)
    if goal is not None:
        return failed(problem, METHOD, 1, f"a target breaks a limit: {goal}", math.nan, t0, bound_kind=kind0)
    vis = path_bound(problem, arena)
    blocked = vis.blocked()
    if blocked is not None:
        r = body_radius(problem)[blocked]
        return failed(problem, METHOD, 1, f"robot {blocked + 1}: no path around the obstacles for a body of radius "
                                          f"{r:.3g} m", math.inf, t0, bound_kind="visibility")
    first = open_plan(problem, options, OPEN_SHARE * float(options.time_limit))
    open_bound = first.lower_bound if math.isfinite(first.lower_bound) else math.nan
    bound, bound_kind, bound_words = bound_note(open_bound, vis, kind0)
    if first.success and problem.limits.violation(problem, first.schedule) is None:
        return done(problem, first.schedule, f"the open-plane optimum ({first.method}) is clear of the arena; "
                                             f"{bound_words}", bound, bound_kind, t0)
    sight = inflated(obstacle_shapes(arena), float(body_radius(problem).max()) + SIGHT_RADII *
                     float(problem.radius.max()))
    region = sample_region(problem, shapely.union_all(obstacle_shapes(arena)))
    guide = Guide(problem, obstacles, region)
    search = Search(problem, obstacles, np.random.default_rng(options.seed),
                    deadline - POLISH_SHARE * float(options.time_limit), sight, region, guide)
    search.nodes.append(Node(problem.starts.copy(), -1, 0.0, 0, 0.0, tried=True, cost=guide.cost(problem.starts)))
    if first.success and first.schedule.durations.size:
        share = MEND_SHARE if problem.kind == "goal" else FLEET_MEND_SHARE
        fixed = mend(problem, obstacles, first.schedule, time.perf_counter() + share * float(options.time_limit))
        if fixed is not None:
            search.offer(fixed, "the open-plane optimum mended around the obstacles by SLSQP")
    if problem.kind == "goal":
        via_waypoints(search, options, arena)
    grow(search, options, t0)
    if search.best is None:
        return failed(problem, METHOD, 1, f"no schedule clear of the arena found within {options.time_limit:g} s "
                                          f"({len(search.nodes)} tree nodes, {search.connections} connections); "
                                          f"{bound_words}", bound, t0, bound_kind=bound_kind)
    polished = mend(problem, obstacles, search.best, time.perf_counter() + POLISH_SHARE * float(options.time_limit))
    if polished is not None:
        search.offer(polished, f"{search.how}, shortened by SLSQP with clearance rows")
    return done(problem, search.best, f"{search.how}; {bound_words}", bound, bound_kind, t0)


def grow(search: Search, options: Options, t0: float) -> None:
    """Grow the tree until the deadline, or a share of the time limit after the first solution."""
    p = search.problem
    limit = float(options.time_limit)
    stop = search.deadline
    last = time.perf_counter()
    if search.best is not None:
        stop = min(stop, time.perf_counter() + IMPROVE_SHARE * limit)
    while time.perf_counter() < stop:
        k = extend(search, options)
        if k is None:
            continue
        now = time.perf_counter()
        if now - last > CONNECT_PERIOD * limit:  # the lowest cost-to-go not yet tried
            last = now
            if p.kind == "fleet":  # and one random start of the multistart from the root
                found = random_start(p, search.obstacles, search.rng,
                                     min(search.deadline, now + FLEET_CONNECT_SHARE * limit))
                if found is not None:
                    search.offer(found, "multistart from the root: least squares with a clearance penalty, "
                                        "then SLSQP with clearance rows")
            untried = [i for i, n in enumerate(search.nodes) if not n.tried]
            if untried:
                k = min(untried, key=lambda i: search.nodes[i].cost)
                connect(search, k, options, min(FLEET_CONNECT_SHARE * limit, max(1e-3, search.deadline - now)))
                continue
        if not sees_targets(search, search.nodes[k].states):
            continue
        if p.kind == "goal":
            connect(search, k, options, 0.0)
        else:
            connect(search, k, options,
                    min(FLEET_CONNECT_SHARE * limit, max(1e-3, search.deadline - time.perf_counter())))
        if search.best is not None and stop == search.deadline:
            stop = min(stop, time.perf_counter() + IMPROVE_SHARE * limit)


def done(problem: Problem, schedule: Schedule, message: str, bound: float, bound_kind: str, t0: float) -> PlanResult:
    """The result for ``schedule`` (checked against every limit once more)."""
    c = schedule.compressed()
    theta, first = c.to_theta()
    res = finished(problem, METHOD, c, theta * float(problem.omega[0]), first, int(math.ceil(len(c) / 2)),
                   message, bound, t0, bound_kind=bound_kind)
    why = problem.limits.violation(problem, c) if res.success else None
    if why:  # (never expected: every schedule offered was checked; the exact check has the last word)
        res.success, res.message = False, f"limit violated, {why} (planner: {res.message})"
    return enforce(problem, res)

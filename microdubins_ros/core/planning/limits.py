"""Hardware and safety limits a schedule must respect, and their exact checks.

``Limits`` is part of a ``Problem``: every planner's returned schedule respects each active
limit, verified here on the exact trajectories (arcs of circles), never on samples alone.

The checks take arrays (``starts`` (N, 3) in the paper's (x, y, α), ``radius`` (N,),
``charge_to_mass`` (N,), ``field_magnitude``) and a ``Schedule`` in seconds; a field-off
segment (sign 0) keeps every robot still.  In a field-on segment of sign s robot i turns at
dα/dt = s (q/m)_i |B| on the circle of centre (x, y) + s R_i (cos α, sin α) (+1 CCW), so

* ``workspace_violation`` bounds each arc by its end points and the circle's four axis-extreme
  points that lie within the swept angle: the arc's exact bounding box;
* ``distance_violation`` certifies pairwise distances by branch and bound on time intervals:
  the distance is Lipschitz with L = R_i ω_i + R_j ω_j, the relative position has acceleration
  at most A = R_i ω_i² + R_j ω_j² (so it stays within A h²/8 of its chord), and two points on
  two circles are at least |C_i − C_j| − R_i − R_j apart; intervals are halved until every
  lower bound reaches ``min_distance`` (proved) or a sampled distance falls below it (found);
* ``arena_violation`` finds the first time a robot's disc (``Problem.body_radius``) overlaps an
  obstacle or occupied map cell, in closed form on the arcs (``core/arena_clearance.py``).

With a body radius b the workspace check keeps the robot's disc inside: its centre in the box
shrunk by b.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..arena import Arena
from ..arena_clearance import Arcs, first_contact_of, nearest_owner, owner_label, scene_tol
from ..propagation import arc, boundary_states
from ..schedule import Schedule
from ..units import TWO_PI, BoolArray, FloatArray, IntArray

if TYPE_CHECKING:  # problem.py imports this module
    from .problem import Problem
    from .result import PlanResult

#: Relative tolerance of the dwell check (durations in seconds come from scaled θ / ω).
DWELL_RTOL = 1e-9
#: Tolerance of the workspace and distance checks, relative to the problem's scale [m].
GEOM_RTOL = 1e-12
#: Most interval evaluations of one certified distance search before it reports "undecided".
MAX_EVALS = 1_000_000
#: Most bisection levels (an interval is then 2^-64 of its segment: below float resolution).
MAX_LEVELS = 64
#: Walls in the order of ``workspace`` (x_min, y_min, x_max, y_max): (name, axis, outward side).
WALLS = (("x_min", 0, -1), ("y_min", 1, -1), ("x_max", 0, 1), ("y_max", 1, 1))


@dataclass(frozen=True)
class Violation:
    """A broken limit: its name, a one-line ``reason``, when (``time`` [s]) and who (0-based ``robots``)."""

    limit: str
    reason: str
    time: float
    robots: tuple[int, ...] = ()

    def __str__(self) -> str:
        return self.reason


@dataclass(frozen=True)
class Approach:
    """Closest approach found: ``distance`` [m] of robots ``pair`` (0-based) at ``time`` [s]; every
    pair at every time is certified ≥ ``lower`` [m] (``complete`` False: the work cap stopped it)."""

    distance: float
    time: float
    pair: tuple[int, ...]
    lower: float
    complete: bool = True


@dataclass(frozen=True)
class Limits:
    """``min_dwell`` [s]: every field-on segment lasts at least this long (0: no limit);
    ``max_segments``: at most this many field-on segments (None: no limit);
    ``workspace`` [m]: (x_min, y_min, x_max, y_max) every robot's whole path stays inside;
    ``min_distance`` [m]: no two robots closer than this at any time (0: no limit);
    ``arena``: obstacles and an occupancy map every robot's disc keeps clear of (None: none)."""

    min_dwell: float = 0.0
    max_segments: int | None = None
    workspace: tuple[float, float, float, float] | None = None
    min_distance: float = 0.0
    arena: Arena | None = None

    def __post_init__(self) -> None:
        for name in ("min_dwell", "min_distance"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"limits.{name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        m = self.max_segments
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise ValueError(f"limits.max_segments must be a whole number >= 1, got {m!r}")
        w = self.workspace
        if w is not None:
            if not isinstance(w, Sequence) or isinstance(w, str) or len(w) != 4 or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in w):
                raise ValueError(f"limits.workspace must be [x_min, y_min, x_max, y_max], got {w!r}")
            if not (w[0] < w[2] and w[1] < w[3]):
                raise ValueError(f"limits.workspace needs x_min < x_max and y_min < y_max, got {list(w)}")
            object.__setattr__(self, "workspace", tuple(float(v) for v in w))
        if self.arena is not None and not isinstance(self.arena, Arena):
            raise ValueError(f"limits.arena must be an Arena, got {type(self.arena).__name__}")

    @property
    def active(self) -> bool:
        """Whether any limit constrains the schedule."""
        return bool(self.min_dwell > 0 or self.max_segments is not None or self.workspace is not None
                    or self.min_distance > 0 or self.has_arena)

    @property
    def has_arena(self) -> bool:
        """Whether an arena with something in it is set."""
        return self.arena is not None and not self.arena.is_empty

    def start_violation(self, problem: Problem) -> Violation | None:
        """A limit the start states themselves break (outside the workspace, robots too close, a
        disc overlapping an obstacle), or None."""
        body = problem.body_radius
        if self.workspace is not None and (v := start_outside(problem.starts, self.workspace, body)):
            return v
        if self.min_distance > 0 and (v := start_too_close(problem.starts, self.min_distance)):
            return v
        if self.arena is not None and self.has_arena and (v := start_blocked(problem.starts, body, self.arena)):
            return v
        return None

    def goal_violation(self, problem: Problem) -> Violation | None:
        """A target no schedule could end at (outside the workspace, a disc overlapping an obstacle), or None."""
        if problem.goals is None:
            return None
        if self.workspace is not None and (v := goal_outside(problem.goals, self.workspace, problem.body_radius)):
            return v
        if self.arena is not None and self.has_arena and (v := goal_blocked(problem.goals, problem.body_radius,
                                                                            self.arena)):
            return v
        return None

    def first_violation(self, problem: Problem, schedule: Schedule) -> Violation | None:
        """The first active limit ``schedule`` [s] breaks for ``problem`` (start states first), or None."""
        args = (problem.starts, problem.radius, problem.charge_to_mass, problem.field_magnitude)
        if v := self.start_violation(problem):
            return v
        if self.min_dwell > 0 and (v := dwell_violation(schedule, self.min_dwell)):
            return v
        if self.max_segments is not None and (v := segment_violation(schedule, self.max_segments)):
            return v
        if self.workspace is not None and (v := workspace_violation(*args, schedule, self.workspace,
                                                                      problem.body_radius)):
            return v
        if self.min_distance > 0 and (v := distance_violation(*args, schedule, self.min_distance)):
            return v
        if self.arena is not None and self.has_arena and \
                (v := arena_violation(*args, schedule, problem.body_radius, self.arena)):
            return v
        return None

    def violation(self, problem: Problem, schedule: Schedule) -> str | None:
        """The first violated limit as one line (limit, robot(s), time), or None if all hold."""
        v = self.first_violation(problem, schedule)
        return None if v is None else v.reason


def enforce(problem: Problem, result: PlanResult) -> PlanResult:
    """``result`` as is if its schedule respects ``problem.limits``, else marked failed with the reason
    (the schedule is kept for inspection; nothing executes a failed result)."""
    if not result.success or not problem.limits.active:
        return result
    reason = problem.limits.violation(problem, result.schedule)
    if reason:
        result.success = False
        result.message = f"limit violated, {reason} (planner: {result.message})"
    return result


# ---- the field: dwell and segment count --------------------------------------------------

def dwell_violation(schedule: Schedule, min_dwell: float) -> Violation | None:
    """The first field-on segment of the compressed schedule shorter than ``min_dwell`` [s], or None."""
    c = schedule.compressed()
    short = np.flatnonzero((c.signs != 0) & (c.durations < min_dwell * (1.0 - DWELL_RTOL)))
    if short.size == 0:
        return None
    k = int(short[0])
    t = float(c.boundaries[k])
    return Violation("min_dwell", f"min_dwell: the field-on segment (sign {int(c.signs[k]):+d}) from t = {t:.6g} s "
                                  f"lasts {c.durations[k]:.6g} s < {min_dwell:g} s", t)


def segment_violation(schedule: Schedule, max_segments: int) -> Violation | None:
    """Too many field-on segments in the compressed schedule (zero-length arcs merge their neighbours), or None."""
    c = schedule.compressed()
    on = np.flatnonzero(c.signs != 0)
    if on.size <= max_segments:
        return None
    t = float(c.boundaries[on[max_segments]])
    return Violation("max_segments", f"max_segments: {on.size} field-on segments > {max_segments} "
                                     f"(segment {max_segments + 1} starts at t = {t:.6g} s)", t)


# ---- exact motion -------------------------------------------------------------------------

@dataclass(frozen=True)
class Motion:
    """Every robot's exact path under a schedule: per segment of positive length, the start states and turn rates."""

    times: FloatArray   # (M + 1,) segment boundaries [s]
    states: FloatArray  # (M + 1, N, 3) states at the boundaries
    rate: FloatArray    # (M, N) signed dα/dt [rad/s] (0 with the field off)
    radius: FloatArray  # (N,)

    @classmethod
    def of(cls, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray, field_magnitude: float,
           schedule: Schedule) -> Motion:
        """Propagated exactly (``propagation.boundary_states``) over the compressed schedule."""
        s = np.asarray(starts, dtype=float).reshape(-1, 3)
        n = s.shape[0]
        r = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
        qm = np.broadcast_to(np.asarray(charge_to_mass, dtype=float), (n,))
        c = schedule.compressed()
        bz = c.signs.astype(float) * float(field_magnitude)
        states = boundary_states(s, r, qm, c.durations, bz)
        return cls(c.boundaries, states, bz[:, None] * qm[None, :], r)

    @property
    def turn(self) -> FloatArray:
        """(M, N) signed angle every robot turns in every segment [rad]."""
        return self.rate * np.diff(self.times)[:, None]

    def centres(self) -> FloatArray:
        """(M, N, 2) centre of each robot's circle in each segment (its position when still)."""
        a = self.states[:-1]
        sr = np.sign(self.rate) * self.radius[None, :]
        return np.stack([a[..., 0] + sr * np.cos(a[..., 2]), a[..., 1] + sr * np.sin(a[..., 2])], axis=-1)

    def positions(self, k: IntArray, robots: IntArray, t: FloatArray) -> FloatArray:
        """(K, 2) positions of robots ``robots`` at times ``t`` inside segments ``k`` (exact arcs)."""
        return arc(self.states[k, robots], self.radius[robots], self.rate[k, robots] * (t - self.times[k]))[:, :2]

    def scale(self) -> float:
        """A length scale for tolerances [m]: 1, the largest coordinate or radius."""
        xy = self.states[..., :2]
        return max(1.0, float(np.max(np.abs(xy))) if xy.size else 0.0, float(np.max(self.radius, initial=0.0)))


# ---- workspace ----------------------------------------------------------------------------

def shrunk(workspace: Sequence[float] | FloatArray, body_radius: FloatArray | float | None, n: int) -> FloatArray:
    """(n, 4) each robot's box for its centre: ``workspace`` shrunk by its body radius [m]."""
    w = np.asarray(workspace, dtype=float)
    b = np.zeros(n) if body_radius is None else np.broadcast_to(np.asarray(body_radius, dtype=float), (n,))
    out: FloatArray = w[None, :] + b[:, None] * np.array([1.0, 1.0, -1.0, -1.0])
    return out


def _disc(body: FloatArray | float | None, i: int) -> str:
    """" (body radius b m)" for a robot with a disc, else ''."""
    if body is None:
        return ""
    arr = np.asarray(body, dtype=float)
    b = float(arr) if arr.ndim == 0 else float(arr[i])
    return f" (body radius {b:g} m)" if b > 0 else ""


def start_outside(starts: FloatArray, workspace: Sequence[float],
                  body_radius: FloatArray | float | None = None) -> Violation | None:
    """A robot whose start position (its disc of ``body_radius`` [m]) is outside ``workspace``
    (x_min, y_min, x_max, y_max) [m], or None."""
    xy = np.asarray(starts, dtype=float).reshape(-1, 3)[:, :2]
    w = np.asarray(workspace, dtype=float)
    ws = shrunk(w, body_radius, xy.shape[0])
    tol = GEOM_RTOL * max(1.0, float(np.max(np.abs(w))), float(np.max(np.abs(xy), initial=0.0)))
    out = np.flatnonzero(np.any(xy < ws[:, :2] - tol, axis=1) | np.any(xy > ws[:, 2:] + tol, axis=1))
    if out.size == 0:
        return None
    i = int(out[0])
    return Violation("workspace", f"workspace: robot {i + 1}{_disc(body_radius, i)} starts outside {_box(w)} at "
                                  f"({xy[i, 0]:.6g}, {xy[i, 1]:.6g}) m (t = 0)", 0.0, (i,))


def goal_outside(goals: FloatArray, workspace: Sequence[float],
                 body_radius: FloatArray | float | None = None) -> Violation | None:
    """The first target (a row of ``goals`` (N, 2) [m]; NaN rows are free robots) outside
    ``workspace`` (x_min, y_min, x_max, y_max) [m] (the robot's disc of ``body_radius`` [m]
    must fit), or None: no schedule could end there."""
    xy = np.asarray(goals, dtype=float).reshape(-1, 2)
    w = np.asarray(workspace, dtype=float)
    ws = shrunk(w, body_radius, xy.shape[0])
    tol = GEOM_RTOL * max(1.0, float(np.max(np.abs(w))), float(np.nanmax(np.abs(xy), initial=0.0)))
    with np.errstate(invalid="ignore"):
        out = np.flatnonzero(np.any(xy < ws[:, :2] - tol, axis=1) | np.any(xy > ws[:, 2:] + tol, axis=1))
    if out.size == 0:
        return None
    i = int(out[0])
    whose = "the goal" if xy.shape[0] == 1 else f"the target of robot {i + 1}"
    return Violation("workspace", f"workspace: {whose} ({xy[i, 0]:.6g}, {xy[i, 1]:.6g}) m is outside the "
                                  f"workspace {_box(w)}{_disc(body_radius, i)}", 0.0, (i,))


def arc_boxes(motion: Motion) -> tuple[FloatArray, FloatArray]:
    """(lo, hi), each (M, N, 2): the exact bounding box of every robot's arc in every segment.

    An arc's box is spanned by its end points and those of its circle's four axis-extreme
    points (angles 0, π/2, π, 3π/2 about the centre) that lie within the swept angle.
    """
    a, b = motion.states[:-1, :, :2], motion.states[1:, :, :2]
    turn = motion.turn
    sgn = np.sign(turn)
    beta0 = motion.states[:-1, :, 2] + np.where(sgn > 0, math.pi, 0.0)  # angle of the robot about its centre
    extremes = np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
    offset = np.mod(sgn[..., None] * (extremes - beta0[..., None]), TWO_PI)
    covered = (sgn[..., None] != 0) & (offset <= np.abs(turn)[..., None])
    c, r = motion.centres(), motion.radius[None, :]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    hi[..., 0] = np.maximum(hi[..., 0], np.where(covered[..., 0], c[..., 0] + r, -np.inf))
    hi[..., 1] = np.maximum(hi[..., 1], np.where(covered[..., 1], c[..., 1] + r, -np.inf))
    lo[..., 0] = np.minimum(lo[..., 0], np.where(covered[..., 2], c[..., 0] - r, np.inf))
    lo[..., 1] = np.minimum(lo[..., 1], np.where(covered[..., 3], c[..., 1] - r, np.inf))
    return lo, hi


def workspace_violation(starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                        field_magnitude: float, schedule: Schedule, workspace: Sequence[float],
                        body_radius: FloatArray | float | None = None) -> Violation | None:
    """The first robot (its disc of ``body_radius`` [m]) to leave ``workspace`` (x_min, y_min,
    x_max, y_max) [m], with the exact exit time, or None."""
    if v := start_outside(starts, workspace, body_radius):
        return v
    m = Motion.of(starts, radius, charge_to_mass, field_magnitude, schedule)
    if m.rate.size == 0:
        return None
    w = np.asarray(workspace, dtype=float)
    ws = shrunk(w, body_radius, m.radius.size)[None, :, :]
    lo, hi = arc_boxes(m)
    excess = np.stack([ws[..., 0] - lo[..., 0], ws[..., 1] - lo[..., 1], hi[..., 0] - ws[..., 2],
                       hi[..., 1] - ws[..., 3]], axis=-1)
    bad = excess > GEOM_RTOL * max(m.scale(), float(np.max(np.abs(w))))
    if not bad.any():
        return None
    k = int(np.flatnonzero(bad.any(axis=(1, 2)))[0])
    t, i, wall = min((exit_time(m, k, int(i), ws[0, int(i)], int(wall)), int(i), wall)
                     for i in np.flatnonzero(bad[k].any(axis=1)) for wall in np.flatnonzero(bad[k, i]))
    name, axis, side = WALLS[wall]
    reach = hi[k, i, axis] if side > 0 else lo[k, i, axis]
    return Violation("workspace", f"workspace: robot {i + 1}{_disc(body_radius, i)} leaves {_box(w)} through "
                                  f"{name} = {w[wall]:g} m at t = {t:.6g} s (reaching {'xy'[axis]} = {reach:.10g} m)",
                     t, (i,))


def exit_time(m: Motion, k: int, i: int, w: FloatArray, wall: int) -> float:
    """When robot i, inside at the start of segment k, first crosses ``wall`` outwards [s] (closed form)."""
    _, axis, side = WALLS[wall]
    r, rate = float(m.radius[i]), float(m.rate[k, i])
    sgn = math.copysign(1.0, rate)
    c = m.centres()[k, i]
    beta0 = float(m.states[k, i, 2]) + (math.pi if sgn > 0 else 0.0)
    u = min(1.0, max(-1.0, (w[wall] - c[axis]) / r))
    betas = (math.acos(u), -math.acos(u)) if axis == 0 else (math.asin(u), math.pi - math.asin(u))
    swept = abs(rate) * float(m.times[k + 1] - m.times[k])
    hits = []
    for beta in betas:
        slope = (-math.sin(beta) if axis == 0 else math.cos(beta)) * sgn  # d(coordinate)/dδ / R
        delta = (sgn * (beta - beta0)) % TWO_PI
        if side * slope >= 0 and delta <= swept * (1 + 1e-12):
            hits.append(delta)
    delta = min(hits) if hits else swept
    return float(m.times[k]) + delta / abs(rate)


def _box(w: FloatArray) -> str:
    """The workspace as text: [x_min, y_min, x_max, y_max] m."""
    return "[" + ", ".join(f"{v:g}" for v in w) + "] m"


# ---- distance -----------------------------------------------------------------------------

def start_too_close(starts: FloatArray, min_distance: float) -> Violation | None:
    """The closest pair of robots if it starts nearer than ``min_distance`` [m], or None."""
    xy = np.asarray(starts, dtype=float).reshape(-1, 3)[:, :2]
    if xy.shape[0] < 2:
        return None
    i, j = np.triu_indices(xy.shape[0], 1)
    d = np.hypot(*(xy[i] - xy[j]).T)
    tol = GEOM_RTOL * max(1.0, float(np.max(np.abs(xy))))
    q = int(np.argmin(d))
    if d[q] >= min_distance - tol:
        return None
    a, b = int(i[q]), int(j[q])
    return Violation("min_distance", f"min_distance: robots {a + 1} and {b + 1} start {d[q]:.10g} m apart "
                                     f"(< {min_distance:.10g} m, t = 0)", 0.0, (a, b))


@dataclass
class _Intervals:
    """Time intervals [ta, tb] of segment k for pairs (i, j), with relative positions at both ends."""

    k: IntArray
    i: IntArray
    j: IntArray
    ta: FloatArray
    tb: FloatArray
    ra: FloatArray
    rb: FloatArray
    speed: FloatArray   # L = v_i + v_j [m/s]
    accel: FloatArray   # A = a_i + a_j [m/s²]
    apart: FloatArray   # |C_i − C_j| − ρ_i − ρ_j [m]: the circles' own separation

    def take(self, mask: BoolArray) -> _Intervals:
        """The intervals where ``mask`` holds."""
        return _Intervals(*(getattr(self, f)[mask] for f in self.__dataclass_fields__))

    def lower(self) -> FloatArray:
        """A certified lower bound on the pair's distance over each interval [m]."""
        h = self.tb - self.ta
        da, db = np.hypot(*self.ra.T), np.hypot(*self.rb.T)
        lipschitz = 0.5 * (da + db - self.speed * h)
        e = self.rb - self.ra
        ee = np.einsum("ij,ij->i", e, e)
        s = np.clip(-np.einsum("ij,ij->i", self.ra, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        chord = np.hypot(*(self.ra + s[:, None] * e).T) - self.accel * h * h / 8.0
        bound: FloatArray = np.maximum(np.maximum(lipschitz, chord), self.apart)
        return bound

    def halves(self, m: Motion) -> tuple[_Intervals, FloatArray, FloatArray]:
        """Both halves of every interval, and the midpoints' times and distances (exact positions)."""
        tm = 0.5 * (self.ta + self.tb)
        rm = m.positions(self.k, self.i, tm) - m.positions(self.k, self.j, tm)
        left = _Intervals(self.k, self.i, self.j, self.ta, tm, self.ra, rm, self.speed, self.accel, self.apart)
        right = _Intervals(self.k, self.i, self.j, tm, self.tb, rm, self.rb, self.speed, self.accel, self.apart)
        both = _Intervals(*(np.concatenate([getattr(left, f), getattr(right, f)])
                            for f in self.__dataclass_fields__))
        return both, tm, np.hypot(*rm.T)


def _segments_by_pair(m: Motion) -> tuple[_Intervals, FloatArray, IntArray, IntArray]:
    """Every (segment, pair) as one interval; and the (M + 1, P) boundary distances with the pairs."""
    n = m.radius.size
    pi, pj = np.triu_indices(n, 1)
    xy = m.states[..., :2]
    dist = np.hypot(*np.moveaxis(xy[:, pi] - xy[:, pj], -1, 0))        # (M + 1, P)
    mm = m.rate.shape[0]
    k = np.repeat(np.arange(mm), pi.size)
    i, j = np.tile(pi, mm), np.tile(pj, mm)
    v = m.radius[None, :] * np.abs(m.rate)
    acc = m.radius[None, :] * m.rate ** 2
    c = m.centres()
    rho = m.radius[None, :] * (m.rate != 0)
    apart = np.hypot(*(c[k, i] - c[k, j]).T) - rho[k, i] - rho[k, j]
    iv = _Intervals(k, i, j, m.times[k], m.times[k + 1], xy[k, i] - xy[k, j], xy[k + 1, i] - xy[k + 1, j],
                    v[k, i] + v[k, j], acc[k, i] + acc[k, j], apart)
    return iv, dist, pi, pj


def _search(m: Motion, threshold: float | None, tol: float) -> Approach:
    """Branch and bound over (segment, pair, interval): bisect intervals whose lower bound is below
    the cut — ``threshold`` − tol, or (threshold None) the smallest distance seen − tol; with a
    threshold, stop at the first sampled distance below it."""
    iv, dist, pi, pj = _segments_by_pair(m)
    q = np.unravel_index(int(np.argmin(dist)), dist.shape)
    best = (float(dist[q]), float(m.times[q[0]]), (int(pi[q[1]]), int(pj[q[1]])))
    bound, evals = math.inf, 0
    for _ in range(MAX_LEVELS):
        if threshold is not None and best[0] < threshold - tol:
            return Approach(*best, lower=min(bound, best[0]))
        low = iv.lower()
        keep = low < (best[0] if threshold is None else threshold) - tol
        bound = min(bound, float(np.min(low[~keep], initial=math.inf)))
        if not keep.any():
            return Approach(*best, lower=min(bound, best[0]))
        iv = iv.take(keep)
        evals += iv.k.size
        if evals > MAX_EVALS:
            break
        iv, tm, dm = iv.halves(m)
        r = int(np.argmin(dm))
        if dm[r] < best[0]:
            best = (float(dm[r]), float(tm[r]), (int(iv.i[r]), int(iv.j[r])))
    return Approach(*best, lower=min(bound, float(np.min(iv.lower())), best[0]), complete=False)


def closest_approach(starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                     field_magnitude: float, schedule: Schedule, tol: float = 1e-9) -> Approach:
    """The smallest distance between any two robots at any time, certified to within ``tol`` [m]."""
    m = Motion.of(starts, radius, charge_to_mass, field_magnitude, schedule)
    if m.radius.size < 2:
        return Approach(math.inf, 0.0, (), math.inf)
    return _search(m, None, tol)


def distance_violation(starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                       field_magnitude: float, schedule: Schedule, min_distance: float) -> Violation | None:
    """Two robots nearer than ``min_distance`` [m] at some time (the pair and the time), or None when it
    is proved that no pair ever is (certified bounds, not samples alone)."""
    if v := start_too_close(starts, min_distance):
        return v
    m = Motion.of(starts, radius, charge_to_mass, field_magnitude, schedule)
    if m.radius.size < 2 or min_distance <= 0:
        return None
    found = _search(m, min_distance, GEOM_RTOL * m.scale())
    a, b = (found.pair[0] + 1, found.pair[1] + 1)
    if found.distance < min_distance - GEOM_RTOL * m.scale():
        return Violation("min_distance", f"min_distance: robots {a} and {b} come {found.distance:.10g} m apart "
                                         f"(< {min_distance:.10g} m) at t = {found.time:.6g} s", found.time, found.pair)
    if not found.complete:
        return Violation("min_distance", f"min_distance: not certified within the work limit (robots {a} and {b} "
                                         f"come {found.distance:.6g} m apart at t = {found.time:.6g} s; bound "
                                         f"{found.lower:.6g} m)", found.time, found.pair)
    return None


# ---- arena --------------------------------------------------------------------------------

def _bodies(body_radius: FloatArray | float | None, n: int) -> FloatArray:
    b: FloatArray = np.zeros(n) if body_radius is None else \
        np.broadcast_to(np.asarray(body_radius, dtype=float), (n,)).astype(float)
    return b


def _blocked(xy: FloatArray, body: FloatArray, arena: Arena) -> tuple[int, float, int] | None:
    """(row, signed distance [m], owner) of the first point whose disc overlaps an obstacle, or None."""
    ok = ~np.isnan(xy[:, 0])
    sd, owner = nearest_owner(np.where(ok[:, None], xy, 0.0), arena)
    big = max(1.0, float(np.nanmax(np.abs(xy), initial=0.0)), max(map(abs, arena.bounds() or (0.0,))))
    bad = np.flatnonzero(ok & (sd - body < -GEOM_RTOL * big))
    return None if bad.size == 0 else (int(bad[0]), float(sd[bad[0]]), int(owner[bad[0]]))


def _overlap(sd: float, body: float) -> str:
    return "inside" if sd < 0 and body == 0 else f"{body - sd:.6g} m into (body radius {body:g} m)"


def start_blocked(starts: FloatArray, body_radius: FloatArray | float | None, arena: Arena) -> Violation | None:
    """A robot whose disc (``body_radius`` [m]) overlaps an obstacle at its start, or None."""
    xy = np.asarray(starts, dtype=float).reshape(-1, 3)[:, :2]
    body = _bodies(body_radius, xy.shape[0])
    hit = _blocked(xy, body, arena)
    if hit is None:
        return None
    i, sd, owner = hit
    return Violation("arena", f"arena: robot {i + 1} starts {_overlap(sd, float(body[i]))} "
                              f"{owner_label(arena, owner, xy[i])} at ({xy[i, 0]:.6g}, {xy[i, 1]:.6g}) m (t = 0)",
                     0.0, (i,))


def goal_blocked(goals: FloatArray, body_radius: FloatArray | float | None, arena: Arena) -> Violation | None:
    """The first target (a row of ``goals`` (N, 2) [m]; NaN rows are free robots) where the robot's
    disc (``body_radius`` [m]) would overlap an obstacle, or None: no schedule could end there."""
    xy = np.asarray(goals, dtype=float).reshape(-1, 2)
    body = _bodies(body_radius, xy.shape[0])
    hit = _blocked(xy, body, arena)
    if hit is None:
        return None
    i, sd, owner = hit
    whose = "the goal" if xy.shape[0] == 1 else f"the target of robot {i + 1}"
    return Violation("arena", f"arena: {whose} ({xy[i, 0]:.6g}, {xy[i, 1]:.6g}) m is "
                              f"{_overlap(sd, float(body[i]))} {owner_label(arena, owner, xy[i])}", 0.0, (i,))


def arena_violation(starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray, field_magnitude: float,
                    schedule: Schedule, body_radius: FloatArray | float | None, arena: Arena) -> Violation | None:
    """The first robot whose disc (``body_radius`` [m]) touches an obstacle of ``arena``, the
    obstacle and the exact time (``core/arena_clearance.py``), or None."""
    s = np.asarray(starts, dtype=float).reshape(-1, 3)
    body = _bodies(body_radius, s.shape[0])
    if v := start_blocked(s, body, arena):
        return v
    m = Motion.of(s, radius, charge_to_mass, field_magnitude, schedule)
    moving = np.nonzero(m.rate != 0)
    if moving[0].size == 0:
        return None
    k, i = moving
    arcs = Arcs.of_states(m.states[k, i], m.radius[i], m.turn[k, i])
    tol = max(scene_tol(arcs, arena), GEOM_RTOL * m.scale())
    c = first_contact_of(arcs, body[i], arena, m.times[k], m.rate[k, i], tol)
    if c is None:
        return None
    r = int(i[c.arc])
    within = f" (its centre comes within {c.clearance:.6g} m of it)" if c.clearance > 0 else ""
    return Violation("arena", f"arena: robot {r + 1}{_disc(body, r)} touches {c.label} at t = {c.time:.6g} s "
                              f"at ({c.point[0]:.6g}, {c.point[1]:.6g}) m{within}", c.time, (r,))

"""The planner node's ROS-free logic: requests, plans on the sim clock, and arrival checks.

A ``Request`` (a goal for one robot, a rendezvous of several, or a fleet goal: each addressed
robot to its own target, the others free) is turned into an ``ActivePlan``: the core planner's
schedule placed on the sim clock at ``t_start``, planned from the states predicted at
``t_start``, as a list of timed field commands ending with field off (``place_plan`` finds
``t_start`` and the states, ``start_plan`` records and sends the commands; ``plan_on_clock``
does both for the node).
"""
from __future__ import annotations

import bisect
import dataclasses
import math
import multiprocessing
import re
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from .field_queue import FieldTimeline
from .lag_compensation import applied_after, compensate, first_sign, lagged_predict, plan_start, settle_time
from .planning import Limits, PlanResult, Problem, solve
from .planning.limits import start_outside
from .planning.result import finished
from .propagation import sample, schedule_field
from .schedule import Schedule
from .stamps import MAX_STAMP_NS
from .units import NS_PER_S, FloatArray, IntArray, to_ns


@dataclass(frozen=True)
class Request:
    """What to plan: a goal (x, y) for ``robots[0]``, a rendezvous of ``robots`` (goal None), or a
    fleet goal: ``targets[k]`` for ``robots[k]``, every other robot free (goal None)."""

    kind: str  # "goal" | "rendezvous" | "fleet"
    robots: tuple[int, ...]
    goal: tuple[float, float] | None
    goal_id: str
    replans: int = 0
    targets: tuple[tuple[float, float], ...] | None = None  # fleet: one (x, y) [m] per robot of ``robots``
    generation: int = 0  # PlannerState.generation when the goal came: a /cancel since then drops it
    seq: int = 0  # the node's number for the goal (unique, kept by its replans): goal ids may repeat


def same_goal(a: Request, b: Request) -> bool:
    """True if ``a`` and ``b`` are one goal (the goal and its replans)."""
    return a.seq == b.seq and a.goal_id == b.goal_id


@dataclass
class ActivePlan:
    """A plan placed on the sim clock."""

    plan_id: int
    request: Request
    t_start_ns: int
    schedule: Schedule  # seconds
    start_states: FloatArray  # (N, 3) predicted at t_start, every robot
    commands: list[tuple[int, float]]  # (stamp ns, Bz)
    result: PlanResult | None = None  # what the core planner returned (T, bound, gap, p, ...)
    planning_ms: float = math.nan  # wall time from the request to the commands
    replan_requested: bool = False  # set once a replan of this plan is queued
    settle_ns: int = 0  # after the field-off command, until a lagged field has decayed (coil lag)
    coil_time_constant: float = 0.0  # τ [s] the commands were compensated for (0: none)
    lag_states: FloatArray | None = None  # (N, 3) predicted at t_start with the lagged field (τ > 0)
    lag_field: float = 0.0  # the applied (lagged) field at t_start [T]
    qm: FloatArray | None = None  # (N,) the q/m [C/kg] the plan was made and is checked with
    t_meas_ns: int = 0  # the stamp of the measured states it was predicted from
    off_applied_ns: int | None = None  # when the applier reported its field-off applied (/field/applied)
    kept_replans: int = 0  # replans that failed while it ran on (``keep_after_failed_replan``)

    @property
    def last_on_ns(self) -> int | None:
        """The stamp of its last field-on command (None: it never turns the field on)."""
        return max((stamp for stamp, bz in self.commands if bz != 0.0), default=None)

    @property
    def off_delay_ns(self) -> int:
        """How much later than commanded the applier reported the field-off applied (0 if not, or on time)."""
        return 0 if self.off_applied_ns is None else max(0, self.off_applied_ns - self.commands[-1][0])

    @property
    def t_end_ns(self) -> int:
        """When the plan's motion ends: the field-off command, plus the coil's settling time."""
        return self.commands[-1][0] + self.settle_ns

    @property
    def targets(self) -> list[tuple[float, float]]:
        """Where the plan takes its robots: the goal, the planned meeting point, or the fleet targets."""
        if self.request.targets is not None:
            return list(self.request.targets)
        if self.request.goal is not None:
            return [self.request.goal]
        assert self.result is not None and self.result.meeting_point is not None  # a rendezvous (``finished``)
        return [self.result.meeting_point]


def note_applied(state: PlannerState, stamp_ns: int, bz: float) -> ActivePlan | None:
    """An applier's report (/field/applied) that ``bz`` took effect at ``stamp_ns``: the executing
    plan whose field-off this is (an off after its last field-on), returned once, else None.  A
    late off (a loaded applier applies a command when it takes it) moves the plan's end with it:
    no arrival is read from a pose at a planned end the robots had not stopped by."""
    with state.lock:
        state.echoes = True
        plan = state.plan
        if plan is None or bz != 0.0 or plan.off_applied_ns is not None:
            return None
        last_on = plan.last_on_ns
        if last_on is None or stamp_ns <= last_on:
            return None
        plan.off_applied_ns = stamp_ns
        return plan


#: Failed replans a running plan survives (the goal fails at the next one).
KEPT_REPLANS = 2


def keep_after_failed_replan(state: PlannerState, req: Request, now_ns: int,
                             workspace: tuple[float, float, float, float] | None = None) -> ActivePlan | None:
    """A replan ``req`` could not be planned: the executing plan of its goal, if it still runs at
    ``now_ns`` (a deviation replan), runs on and may ask again (its request counts the attempt
    against ``max_replans``), at most ``KEPT_REPLANS`` times and only while every measured robot
    is inside ``workspace`` (x_min, y_min, x_max, y_max; the plan deviates: it may steer a robot
    out of the camera's view); returned, else None (then the goal fails).  The replan was a
    correction: the plan it would have replaced still steers the robots to the goal, and the
    next attempt starts from other states (a fleet search bounded by wall time that found
    nothing on a loaded machine found a schedule in the same time offline)."""
    if req.replans == 0:
        return None
    with state.lock:
        plan = state.plan
        if plan is None or not same_goal(plan.request, req) or now_ns >= plan.t_end_ns \
                or plan.kept_replans >= KEPT_REPLANS:
            return None
        if workspace is not None and state.measured is not None \
                and start_outside(state.measured[1], workspace) is not None:
            return None
        plan.request = dataclasses.replace(plan.request, replans=req.replans)
        plan.replan_requested = False
        plan.kept_replans += 1
        return plan


class PlanningError(Exception):
    """The planner could not produce a usable plan (reason in the message)."""


def plan_commands(schedule: Schedule, t_start_ns: int, field_magnitude: float, coil_time_constant: float = 0.0,
                  applied_field: float = 0.0) -> list[tuple[int, float]]:
    """Timed field commands of a schedule [s] starting at ``t_start_ns``; the last turns the field off.

    With ``coil_time_constant`` τ > 0 [s] the timing is compensated for the coil's first-order lag
    (``lag_compensation.compensate``, ``applied_field`` [T] acting at ``t_start_ns``): the lagged
    field then traces the schedule's path exactly."""
    if coil_time_constant > 0.0:
        schedule = compensate(schedule, field_magnitude, coil_time_constant, applied_field)
    return [(t_start_ns + to_ns(t), float(s) * field_magnitude)
            for t, s in schedule.field_changes()]


def fleet_goal_error(targets: FloatArray, names: Sequence[str]) -> str | None:
    """Why a fleet goal (M, 2) [m] for the robots ``names`` is unusable, or None: one finite
    target per robot."""
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    if targets.shape[0] != len(names):
        return (f"fleet goal has {targets.shape[0]} poses for {len(names)} robots "
                f"({', '.join(names)}): give one pose per robot, in that order")
    bad = [n for n, row in zip(names, targets, strict=True) if not np.all(np.isfinite(row))]
    return f"fleet goal target of {', '.join(bad)} is not finite" if bad else None


def problem_for(request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                field_magnitude: float, limits: Limits = Limits(),  # noqa: B008 (frozen)
                body_radius: FloatArray | float = 0.0) -> Problem:
    """The core planner's ``Problem`` for ``request``: its robots' rows of the fleet arrays (a
    fleet goal: every robot, a row of NaN for each free one), under ``limits``, each robot's disc
    ``body_radius`` [m] (one value or one per robot of the fleet)."""
    body = np.broadcast_to(np.asarray(body_radius, dtype=float), (starts.shape[0],))
    if request.kind == "fleet":
        goals = np.full((starts.shape[0], 2), np.nan)
        goals[list(request.robots)] = np.asarray(request.targets, dtype=float).reshape(-1, 2)
        return Problem("fleet", starts, radius, charge_to_mass, field_magnitude, goals, limits, body)
    idx = list(request.robots)
    goal = None if request.goal is None else np.array([request.goal], dtype=float)
    return Problem(request.kind, starts[idx], radius[idx], charge_to_mass[idx], field_magnitude, goal, limits,
                   body[idx])


def goal_limit_error(problem: Problem) -> str | None:
    """Why ``problem``'s goal (or a fleet target) can never be reached under its limits, or None:
    outside the workspace (``limits.goal_outside``), or the robot's disc overlapping an obstacle
    (``limits.goal_blocked``)."""
    v = problem.limits.goal_violation(problem)
    return None if v is None else v.reason


def others_violation(request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                     field_magnitude: float, limits: Limits, schedule: Schedule,
                     body_radius: FloatArray | float = 0.0) -> str | None:
    """The workspace, min_distance or arena limit ``schedule`` breaks for the whole fleet (a goal
    or rendezvous is planned for its robots only, but the one field moves every robot), or None.
    Robots are numbered in the fleet's order; ``body_radius`` [m] is each robot's disc."""
    if request.kind == "fleet" or len(request.robots) == starts.shape[0] or \
            (limits.workspace is None and limits.min_distance <= 0 and not limits.has_arena):
        return None
    path = Limits(workspace=limits.workspace, min_distance=limits.min_distance if request.kind == "goal" else 0.0,
                  arena=limits.arena)
    seen = np.flatnonzero(np.all(np.isfinite(starts), axis=1))  # a robot whose track is lost cannot be checked
    if seen.size < 2 and path.workspace is None and not path.has_arena or seen.size == 0:
        return None
    body = np.broadcast_to(np.asarray(body_radius, dtype=float), (starts.shape[0],))[seen]
    whole = Problem("fleet", starts[seen], radius[seen], charge_to_mass[seen], field_magnitude, None, path, body)
    v = path.first_violation(whole, schedule)
    if v is None:
        return None
    reason = re.sub(r"\brobot(s?) (\d+)(?: and (\d+))?", lambda m: _fleet_numbers(m, seen), v.reason)
    return f"limit violated by the fleet (robots in robot_names order), {reason}"


def _fleet_numbers(match: re.Match[str], seen: IntArray) -> str:
    """'robot 2' / 'robots 1 and 3' of a check over the fleet's rows ``seen`` renumbered in the fleet's order."""
    numbers = [str(int(seen[int(g) - 1]) + 1) for g in match.groups()[1:] if g is not None]
    return f"robot{match.group(1)} {' and '.join(numbers)}"


def plan_request(request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                 p: int | str, field_magnitude: float, time_limit: float = 2.0,
                 limits: Limits = Limits(), body_radius: FloatArray | float = 0.0) -> PlanResult:  # noqa: B008
    """Plan ``request`` from ``starts`` (N, 3) through the planner registry (``time_limit`` [s wall]
    bounds a fleet plan and its certificate) under ``limits`` (min_dwell, max_segments, workspace,
    min_distance, arena, with each robot's disc ``body_radius`` [m]; a goal outside the workspace
    or on an obstacle fails before any planning, and a goal's or rendezvous's schedule must keep
    the other robots within them too); PlanningError if unusable."""
    try:
        problem = problem_for(request, starts, radius, charge_to_mass, field_magnitude, limits, body_radius)
        why = goal_limit_error(problem)
        if why:
            raise PlanningError(why)
        res = solve(problem, p=p, time_limit=time_limit)
    except ValueError as exc:
        raise PlanningError(str(exc)) from None
    if not res.success:
        raise PlanningError(f"solver failed: {res.message}")
    if not np.all(np.isfinite(res.durations)) or not math.isfinite(res.T) or res.schedule.total_time <= 0.0:
        raise PlanningError("solver returned a non-finite or empty schedule")
    why = others_violation(request, starts, radius, charge_to_mass, field_magnitude, limits, res.schedule,
                           body_radius)
    if why:
        raise PlanningError(why)
    return res


def target_errors(request: Request, positions: FloatArray) -> FloatArray:
    """Each addressed robot's distance to its target [m] (a goal or a fleet goal), in ``robots`` order."""
    pts = np.asarray(positions, dtype=float)[list(request.robots)]
    targets = np.asarray(request.targets if request.targets is not None else [request.goal], dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        errors: FloatArray = np.hypot(pts[:, 0] - targets[:, 0], pts[:, 1] - targets[:, 1])
    return errors


class PlanningProcess:
    """``plan_request`` in a child process of its own, started on first use and kept: a fleet plan computes
    for seconds in Python, and in a thread it would hold the node's GIL for most of them (the
    executor then lags, and so does the node's clock: commands get stamped in the past)."""

    def __init__(self, timeout: Callable[[float], float] = lambda limit: 30.0 + 5.0 * limit) -> None:
        self._timeout = timeout  # wall seconds to wait for one plan, from its time limit
        self._lock = threading.Lock()
        self._proc: Any = None
        self._conn: Any = None

    def plan_request(self, request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                     p: int | str, field_magnitude: float, time_limit: float = 2.0,
                     limits: Limits = Limits(), body_radius: FloatArray | float = 0.0  # noqa: B008 (frozen)
                     ) -> PlanResult:
        """:func:`plan_request` in the child process; PlanningError as there, or if the child fails."""
        args = (request, starts, radius, charge_to_mass, p, field_magnitude, time_limit, limits, body_radius)
        with self._lock:
            try:
                if self._proc is None or not self._proc.is_alive():
                    self._start()
                self._conn.send((plan_request, args))
                if not self._conn.poll(self._timeout(time_limit)):
                    self._stop()
                    raise PlanningError(f"planning took longer than {self._timeout(time_limit):g} s")
                ok, value = self._conn.recv()
            except (EOFError, OSError, ValueError):
                self._stop()
                raise PlanningError("the planning process stopped") from None
        if ok:
            result: PlanResult = value
            return result
        raise value

    def warm(self) -> None:
        """Start the child process now (its imports take a second or two), not on the first plan."""
        with self._lock:
            if self._proc is None or not self._proc.is_alive():
                self._start()

    def _start(self) -> None:
        ctx = multiprocessing.get_context("spawn")  # never fork a process with DDS threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child,), name="microdubins-planning", daemon=True)
        self._proc.start()
        child.close()

    def _stop(self) -> None:
        if self._conn is not None:
            self._conn.close()
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(1.0)
        self._proc = self._conn = None

    def close(self) -> None:
        """Stop the child process (a plan in progress is abandoned: its caller gets PlanningError)."""
        proc = self._proc
        if proc is not None and proc.is_alive():
            proc.terminate()
            proc.join(1.0)


def _serve(conn: Any) -> None:
    """The planning process: run (function, args) messages, answer (ok, result or exception), until EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the node's process group: the node decides
    while True:
        try:
            fn, args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            answer = (True, fn(*args))
        except Exception as exc:  # the node reports it
            answer = (False, exc)
        try:
            conn.send(answer)
        except (OSError, ValueError):  # the node went away
            return
        except Exception as exc:  # an answer that does not pickle
            conn.send((False, PlanningError(f"planning result could not be returned: {exc!r}")))


def request_error(request: Request, positions: FloatArray) -> float:
    """Distance of the robot to its goal, the largest distance of a fleet robot to its target, or
    the largest distance between meeting robots [m]."""
    pts = positions[list(request.robots)]
    if request.kind == "fleet":
        return float(target_errors(request, positions).max())
    if request.kind == "goal":  # Python floats: a goal near 1.8e308 gives inf, not an overflow warning
        assert request.goal is not None  # (a goal request)
        return math.hypot(float(pts[0, 0]) - request.goal[0], float(pts[0, 1]) - request.goal[1])
    d = pts[:, None, :] - pts[None, :, :]
    with np.errstate(over="ignore"):
        return float(np.sqrt((d ** 2).sum(-1)).max())


def final_error(plan: ActivePlan, positions: FloatArray) -> float:
    """``request_error`` of the plan's request at ``positions`` (N, 2)."""
    return request_error(plan.request, positions)


def already_there(request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                  field_magnitude: float, tolerance: float) -> PlanResult | None:
    """An empty plan (T = 0: the field goes off, nothing moves) when ``request`` is met within
    ``tolerance`` at ``starts``; None otherwise (then plan as usual)."""
    if request_error(request, starts[:, :2]) > tolerance:
        return None
    problem = problem_for(request, starts, radius, charge_to_mass, field_magnitude)
    res = finished(problem, "none", Schedule(np.zeros(0), np.zeros(0)), np.zeros(0), 1, 0, "", 0.0,
                   time.perf_counter())
    res.success, res.message = True, f"already within goal_tolerance ({res.residual:.3g} m): no motion"
    return res


def predicted_paths(plan: ActivePlan, radius: FloatArray, charge_to_mass: FloatArray,
                    field_magnitude: float, robots: Sequence[int], per_segment: int = 32
                    ) -> tuple[IntArray, FloatArray]:
    """Sample times [ns] (K,) and predicted states (K, len(robots), 3) along the plan."""
    idx = list(robots)
    d, bz = schedule_field(plan.schedule, field_magnitude)
    t, s = sample(plan.start_states[idx], radius[idx], charge_to_mass[idx], d, bz, per_segment=per_segment)
    return plan.t_start_ns + np.round(t * NS_PER_S).astype(np.int64), s


def dwell_start(timeline: FieldTimeline, t_start_ns: int, min_dwell: float) -> int:
    """The earliest start at or after ``t_start_ns`` that leaves the field-on command in effect
    before it at least ``min_dwell`` [s] long (a new plan's first command ends it there; commands
    stamped at or after the start are superseded)."""
    need = to_ns(min_dwell)
    for _ in range(64):
        k = bisect.bisect_left(timeline.stamps, t_start_ns) - 1
        if need <= 0 or k < 0 or timeline.values[k] == 0.0 or t_start_ns - timeline.stamps[k] >= need:
            return t_start_ns
        t_start_ns = timeline.stamps[k] + need
    return t_start_ns


@dataclass
class AppliedField:
    """The coil's field as the planner models it: the commanded timeline through the first-order
    lag, from ``b_ref`` [T] at ``t_ref_ns`` on."""

    t_ref_ns: int = 0
    b_ref: float = 0.0

    def at(self, timeline: FieldTimeline, t_ns: int, tau: float) -> float:
        """The applied field [T] at ``t_ns`` (τ = 0: the commanded one)."""
        if tau <= 0.0:
            return timeline.bz_at(t_ns)
        return applied_after(self.b_ref, timeline.segments(self.t_ref_ns, t_ns), tau) \
            if t_ns > self.t_ref_ns else self.b_ref

    def advance(self, timeline: FieldTimeline, t_ns: int, tau: float) -> None:
        """Move the reference to ``t_ns`` (before the timeline is pruned there)."""
        if t_ns > self.t_ref_ns:
            self.b_ref, self.t_ref_ns = self.at(timeline, t_ns, tau), t_ns


T = TypeVar("T")


class LatestSlot(Generic[T]):
    """A one-element mailbox: ``put`` replaces what is there (floods coalesce, latest wins);
    ``replace`` hands back what it replaced, so that its sender can be told."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._item: T | None = None
        self._closed = False

    def replace(self, item: T) -> T | None:
        """Store ``item``; the unconsumed item it displaced (None if the slot was empty)."""
        with self._cv:
            old, self._item = self._item, item
            self._cv.notify()
            return old

    def put(self, item: T, only_if_empty: bool = False) -> bool:
        """Store ``item`` (dropping an unconsumed one unless ``only_if_empty``); True if stored."""
        with self._cv:
            if only_if_empty and self._item is not None:
                return False
            self._item = item
            self._cv.notify()
            return True

    def take(self, timeout: float | None = None) -> T | None:
        """Wait for and remove the item; None on timeout or close."""
        with self._cv:
            if self._item is None and not self._closed:
                self._cv.wait(timeout)
            item, self._item = self._item, None
            return item

    def pending(self) -> bool:
        with self._cv:
            return self._item is not None

    def peek(self) -> T | None:
        """The waiting item, left in place (None if empty)."""
        with self._cv:
            return self._item

    def clear(self) -> T | None:
        """Empty the slot; the item it held (None if none)."""
        with self._cv:
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


class RequestSlot(LatestSlot[Request]):
    """The planner's mailbox of requests: a new goal displaces what waits (its sender reports the
    displaced goal ``preempted``); a replan is queued only while nothing else waits and the worker
    works on nothing but that goal (a replan never supersedes a newer goal)."""

    def __init__(self) -> None:
        super().__init__()
        self.current: Request | None = None  # what the worker is planning (set by ``take``)

    def take(self, timeout: float | None = None) -> Request | None:
        """As ``LatestSlot.take``; the request becomes ``current`` until ``done``."""
        with self._cv:
            item = super().take(timeout)
            self.current = item
            return item

    def done(self) -> None:
        """The worker finished its current request."""
        with self._cv:
            self.current = None

    def put_replan(self, request: Request) -> bool:
        """Queue a replan of ``request.goal_id`` if nothing waits and the worker plans no other goal."""
        with self._cv:
            cur = self.current
            if self._item is not None or (cur is not None and not same_goal(cur, request)):
                return False
            self._item = request
            self._cv.notify()
            return True


@dataclass
class PlannerState:
    """What the planner node knows, shared by its executor and worker threads under ``lock``."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    timeline: FieldTimeline = field(default_factory=FieldTimeline)  # the field as commanded
    applied: AppliedField = field(default_factory=AppliedField)  # ... and as the lagged coil applies it
    measured: tuple[int, FloatArray] | None = None  # latest (stamp ns, (N, 3) x y α)
    plan: ActivePlan | None = None  # the plan being executed
    plan_count: int = 0
    generation: int = 0  # bumped by /cancel: in-flight planning results are then dropped
    sent_stop: bool = False  # the start-up field-off command went out
    echoes: bool = False  # an applier reports each change it applied (/field/applied): arrivals wait for the off
    status: dict[str, str] = field(default_factory=lambda: {"state": "idle"})  # last reported
    stop_verdict: tuple[str, str] = ("cancelled", "cancelled by /cancel")  # (state, reason) of the last bump

    def stop(self, verdict: str, reason: str, forget_motion: bool = False) -> ActivePlan | None:
        """Under the lock: end everything in flight (planning results of older generations are
        dropped, with ``verdict`` and ``reason``); the executing plan, taken (None if none).
        ``forget_motion``: the field was reset behind the planner's back (a /reset, a clock that
        went back): the commanded timeline, the lag model and the measured state start afresh."""
        with self.lock:
            self.generation += 1
            self.stop_verdict = (verdict, reason)
            plan, self.plan = self.plan, None
            if forget_motion:
                self.timeline, self.applied, self.measured = FieldTimeline(), AppliedField(), None
            return plan

    def interrupted(self, t_ns: int) -> ActivePlan | None:
        """Under the lock: the field went off at ``t_ns`` behind the planner's back and the robots
        were moved (the simulator's /reset).  The executing plan, if it was planned from states
        measured before then, is taken (returned: it is void); the commanded field is off from
        ``t_ns`` on (but for a plan made after it), the lag model restarts there, and a measured
        state older than it is forgotten."""
        with self.lock:
            plan = self.plan
            void = plan is not None and plan.t_meas_ns < t_ns
            self.timeline.interrupt(t_ns, None if plan is None or void else plan.t_start_ns)
            self.applied = AppliedField(t_ns, 0.0)
            if self.measured is not None and self.measured[0] < t_ns:
                self.measured = None
            if void:
                self.plan = None
                return plan
            return None

    def end_plan(self, plan: ActivePlan) -> bool:
        """Under the lock: stop executing ``plan`` if it still is the executing one; True if it was
        (the caller then owns its verdict: a goal gets exactly one)."""
        with self.lock:
            if self.plan is not plan:
                return False
            self.plan = None
            return True


class PlanSettings(Protocol):
    """The parameter values one plan is placed with (the node's ``PlannerParameters``, read once)."""

    @property
    def command_lead_time(self) -> float: ...  # [s] between planning and the first command
    @property
    def coil_time_constant(self) -> float: ...  # τ [s] compensated (0: off)
    @property
    def min_dwell(self) -> float: ...  # [s] the shortest field-on segment
    @property
    def limits(self) -> Limits: ...  # every plan's limits (min_dwell among them)
    @property
    def field_magnitude(self) -> float: ...  # |B| [T]
    @property
    def goal_tolerance(self) -> float: ...  # [m]
    @property
    def fleet_time_limit(self) -> float: ...  # [s wall]
    @property
    def switch_budget(self) -> int | str: ...  # p, or "auto"
    @property
    def clearance_radius(self) -> FloatArray | float: ...  # each robot's disc the arena keeps clear [m]


#: ``plan_request``'s signature: (request, starts, radius, q/m, p, |B|, time limit, limits) → result.
Solver = Callable[[Request, FloatArray, FloatArray, FloatArray, int | str, float, float, Limits, FloatArray | float],
                  PlanResult]


def within_queue(solver: Solver, max_commands: int, field_magnitude: float, coil_time_constant: float) -> Solver:
    """``solver`` whose plan always fits the /field queue: a schedule of more than ``max_commands``
    field commands (a fleet walk of fine zig-zags, say), planned with no ``max_segments`` of its
    own, is planned again with the segments the queue holds (with a coil lag, half of them: the
    compensation may add a command at each switch)."""
    cap = max(1, max_commands // 2 - 1 if coil_time_constant > 0.0 else max_commands - 2)

    def solve(request: Request, starts: FloatArray, radius: FloatArray, charge_to_mass: FloatArray, p: int | str,
              field_b: float, time_limit: float, limits: Limits, body_radius: FloatArray | float) -> PlanResult:
        res = solver(request, starts, radius, charge_to_mass, p, field_b, time_limit, limits, body_radius)
        too_many = len(plan_commands(res.schedule, 0, field_magnitude, coil_time_constant)) > max_commands
        if too_many and limits.max_segments is None:
            capped = dataclasses.replace(limits, max_segments=cap)
            res = solver(request, starts, radius, charge_to_mass, p, field_b, time_limit, capped, body_radius)
        return res
    return solve


@dataclass
class Placement:
    """A new plan's place on the sim clock, before its commands go out."""

    t_start_ns: int  # its first command
    t_meas_ns: int  # the stamp of the measured states it was predicted from
    starts: FloatArray  # (N, 3) the states planned from (at ``t_start_ns``)
    result: PlanResult
    lag: tuple[FloatArray, float] | None  # τ > 0: (states, applied field [T]) at t_start under the lag


def wait_for_state(state: PlannerState, now: Callable[[], int], superseded: Callable[[], bool],
                   timeout: float = 5.0) -> bool:
    """Wait until a robot state was measured and the clock runs (``now()`` [ns] > 0): True; False
    once ``superseded()`` (the newer request gets the verdict); PlanningError after ``timeout`` [s wall]."""
    deadline = time.monotonic() + timeout
    while state.measured is None or now() <= 0:
        if superseded():
            return False
        if time.monotonic() > deadline:
            raise PlanningError("no robot state or clock received yet")
        time.sleep(0.01)
    return True


def place_plan(req: Request, state: PlannerState, settings: PlanSettings, radius: FloatArray, qm: FloatArray,
               now: Callable[[], int], superseded: Callable[[], bool], fleet_solver: Solver = plan_request,
               wait_known: Callable[[], bool] | None = None) -> Placement | None:
    """Plan ``req`` to start ``command_lead_time`` after now, from the states predicted then under
    the field already commanded (and, with τ > 0, as the lagged coil leaves them); the start never
    cuts the field-on segment in effect below ``min_dwell``.  Robots at rest: the start slides to
    the clock after planning plus the lead; moving robots that planning overtook: planned again,
    further ahead (5 tries, then PlanningError).  None if ``superseded()`` meanwhile.  A pose of
    ``req``'s robots that turned unknown (NaN: a lost track) since the caller checked is waited
    for with ``wait_known()`` (False: superseded; it raises when the pose stays unknown), never
    planned from (PlanningError without ``wait_known``)."""
    lead = max(settings.command_lead_time, 1e-3)
    tau = settings.coil_time_constant
    # a fleet plan, or any plan that may search around an arena or inside a workspace (seconds of
    # Python), in the planning process
    limits = settings.limits
    solver = fleet_solver if req.kind == "fleet" or limits.has_arena or limits.workspace is not None else plan_request
    needed = list(range(radius.shape[0])) if req.kind == "fleet" else list(req.robots)
    attempt = waits = 0
    while attempt < 5:
        t_now = now()
        unknown: list[int] = []
        with state.lock:
            measured = state.measured
            if measured is not None:
                t_meas, states = measured
                unknown = [r for r in needed if not np.all(np.isfinite(states[r]))]
            if measured is not None and not unknown:
                timeline = state.timeline
                # a new first command ends the field-on segment in effect: never before min_dwell
                t_start = dwell_start(timeline, max(t_now, t_meas) + int(lead * NS_PER_S), settings.min_dwell)
                static = timeline.off_after(t_meas)
                if tau > 0.0:
                    b_meas = state.applied.at(timeline, t_meas, tau)
                    segs = timeline.segments(t_meas, t_start)
                else:
                    starts = timeline.predict(states, radius, qm, t_meas, t_start)
        if unknown:  # a track lost since the caller checked: wait until its pose is known again
            if wait_known is None or waits >= 100:
                raise PlanningError(f"the pose of robot(s) {[r + 1 for r in unknown]} is unknown (a lost track): "
                                    "no plan from an unknown pose")
            waits += 1
            if not wait_known():
                return None
            continue
        if measured is None:  # forgotten meanwhile (a /reset, a clock that went back): wait for the next
            if not wait_for_state(state, now, superseded):
                return None
            continue
        lag = None
        if tau > 0.0:  # the coil still acts at t_start: plan from where the lagged field leaves the robots
            at_start, b_start = lagged_predict(states, radius, qm, segs, b_meas, tau)
            coast = tau * abs(b_start) * float(np.max(radius * qm))
            static = static and coast <= 1e-12  # at rest only once the coil has decayed
            lag = (at_start, b_start)
        starts, result = _plan_from_start(req, lag, starts if lag is None else None, radius, qm, settings,
                                          solver, superseded)
        if superseded():
            return None  # superseded while planning: the newer request wins
        planned_at, t_now = t_now, now()
        if static:  # robots stand still: the start may slide to now + lead
            t_start = max(t_start, t_now + int(lead * NS_PER_S))
        elif t_now + int(0.5 * lead * NS_PER_S) > t_start:
            # robots moved on while we planned: plan further ahead (at least twice the sim
            # time this planning took, so a slow fleet plan needs one retry, not five)
            lead = max(2.0 * lead, 2.0 * (t_now - planned_at) / NS_PER_S)
            attempt += 1
            continue
        return Placement(t_start, t_meas, starts, result, lag)
    raise PlanningError("could not plan ahead of the moving robots (raise command_lead_time)")


def _plan_from_start(req: Request, lag: tuple[FloatArray, float] | None, starts: FloatArray | None,
                     radius: FloatArray, qm: FloatArray, settings: PlanSettings, solver: Solver,
                     superseded: Callable[[], bool]) -> tuple[FloatArray, PlanResult]:
    """(states planned from, result) for ``req`` from ``starts`` (no lag) or from where the first
    command leaves the lagged field ``lag``: guessed from the applied field's sign, then, if the
    plan reverses that field (not for a fleet plan, whose time limit this would double: it starts
    from the coast point, off by at most τ |B| ln 2 of the walk, which the closed loop corrects),
    planned again from the turning point."""
    tau = settings.coil_time_constant

    def plan_from(sign: int) -> tuple[FloatArray, PlanResult]:
        begin = starts if lag is None else plan_start(lag[0], radius, qm, lag[1], tau, sign,
                                                      settings.field_magnitude)
        assert begin is not None
        return begin, already_there(req, begin, radius, qm, settings.field_magnitude, settings.goal_tolerance) \
            or solver(req, begin, radius, qm, settings.switch_budget, settings.field_magnitude,
                      settings.fleet_time_limit, settings.limits, settings.clearance_radius)
    guess = 0 if lag is None or lag[1] == 0.0 else int(math.copysign(1.0, lag[1]))
    begin, result = plan_from(guess)
    sign = first_sign(result.schedule)
    if lag is not None and sign not in (0, guess) and req.kind != "fleet" and not superseded():
        turn_begin, turn_result = plan_from(sign)
        if first_sign(turn_result.schedule) in (0, sign):
            begin, result = turn_begin, turn_result
    return begin, result


def start_plan(state: PlannerState, req: Request, placed: Placement, settings: PlanSettings, radius: FloatArray,
               qm: FloatArray, generation: int, wall0: float, max_commands: int,
               publish: Callable[[list[tuple[int, float]]], None],
               on_replaced: Callable[[ActivePlan], None] | None = None) -> ActivePlan | None:
    """Under ``state.lock``: the placed plan's commands (lag-compensated with τ > 0, and its settling
    time) made the executing plan, recorded in the timeline and ``publish``ed (under the lock:
    a /cancel comes after them).  None if cancelled since ``generation``; PlanningError if there
    are more commands than ``max_commands`` (the /field queue's depth) or a stamp beyond what a ROS
    stamp holds.  ``wall0``: when planning began (``time.perf_counter``), for ``planning_ms``.
    ``on_replaced`` gets the executing plan of another goal that this one replaced (after the lock)."""
    tau = settings.coil_time_constant
    lag = placed.lag
    with state.lock:
        if generation != state.generation:
            return None  # cancelled while planning
        b_start = 0.0 if lag is None else lag[1]
        commands = plan_commands(placed.result.schedule, placed.t_start_ns, settings.field_magnitude, tau, b_start)
        if len(commands) > max_commands:
            raise PlanningError(f"the plan has {len(commands)} field commands, more than the /field queue "
                                f"holds ({max_commands}): limit its segments (max_segments)")
        if commands[-1][0] > MAX_STAMP_NS:
            raise PlanningError(f"the plan ends at {commands[-1][0] / NS_PER_S:.9f} s, beyond the last instant a "
                                f"ROS stamp holds ({MAX_STAMP_NS / NS_PER_S:.9f} s)")
        state.plan_count += 1
        plan = ActivePlan(state.plan_count, req, placed.t_start_ns, placed.result.schedule, placed.starts,
                          commands, placed.result, (time.perf_counter() - wall0) * 1e3)
        plan.qm, plan.t_meas_ns = qm, placed.t_meas_ns
        if lag is not None:
            on = [((b - a) / NS_PER_S, bz) for (a, bz), (b, _) in zip(commands[:-1], commands[1:], strict=True)]
            b_off = applied_after(b_start, on, tau)
            speed = float(np.max(radius * qm))
            plan.settle_ns = int(round(settle_time(tau, b_off, speed, max(1e-3 * settings.goal_tolerance, 1e-12))
                                       * NS_PER_S))
            plan.coil_time_constant, plan.lag_states, plan.lag_field = tau, lag[0], b_start
        previous, state.plan = state.plan, plan
        state.applied.advance(state.timeline, placed.t_meas_ns, tau)
        for stamp, bz in plan.commands:
            state.timeline.command(stamp, bz)
        state.timeline.prune(placed.t_meas_ns)
        publish(plan.commands)
    if on_replaced is not None and previous is not None and not same_goal(previous.request, req):
        on_replaced(previous)
    return plan


def plan_on_clock(req: Request, state: PlannerState, settings: PlanSettings, radius: FloatArray, qm: FloatArray,
                  now: Callable[[], int], superseded: Callable[[], bool], generation: int, wall0: float,
                  max_commands: int, publish: Callable[[list[tuple[int, float]]], None],
                  fleet_solver: Solver = plan_request,
                  on_replaced: Callable[[ActivePlan], None] | None = None,
                  wait_known: Callable[[], bool] | None = None) -> ActivePlan | None:
    """``place_plan`` then ``start_plan``: the executing plan, or None if superseded or cancelled."""
    placed = place_plan(req, state, settings, radius, qm, now, superseded, fleet_solver, wait_known)
    if placed is None:
        return None
    return start_plan(state, req, placed, settings, radius, qm, generation, wall0, max_commands, publish,
                      on_replaced)

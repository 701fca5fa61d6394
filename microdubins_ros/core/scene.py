"""What a live view draws, built from what the stack publishes: robots, trails, field, goals, plans.

One ROS-free model shared by the RViz ``visualizer`` node (MarkerArray) and the Foxglove view
(SceneUpdate): the nodes feed it decoded messages (poses as numpy arrays, the planner's
``/diagnostics`` values as a dict) and render from its arrays.  Cheap for 10,000 robots: poses
and trails are numpy arrays; a trail is one ring buffer of shape (K, N, 2) shared by all robots
(every PoseArray carries all robots at one stamp).  Times are the messages' stamps (sim time,
integer nanoseconds); ``trail_seconds`` is sim seconds, so a trail is a stretch of path (at
speed C it is C·trail_seconds long), whatever the real-time factor.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .arena import Arena
from .cdr import decode_pose_array, yaw_from_quaternion
from .model import alpha_from_yaw
from .units import NS_PER_S, BoolArray, FloatArray, IntArray

#: Goal kinds: a single goal (/goal_pose, /clicked_point, /<name>/goal), a fleet target
#: (/robots/goals) and a rendezvous meeting point (the planner's target of a rendezvous).
GOAL, FLEET, MEETING = "goal", "fleet", "meeting"


@dataclass(frozen=True)
class Goal:
    """A target point [m, map frame] of robot ``robot`` ('' = whichever the planner picks).

    ``kind`` is GOAL, FLEET or MEETING; ``state`` the planner's state for it once it reported
    one ('' before: the goal was seen on a goal topic only); ``stamp_ns`` the goal's stamp.
    """

    robot: str
    x: float
    y: float
    kind: str = GOAL
    state: str = ""
    stamp_ns: int = 0


@dataclass(frozen=True)
class PlannedPath:
    """A robot's planned trajectory (from its ``/<name>/plan``): times [ns] (K,), positions (K, 2)."""

    robot: str
    stamps_ns: IntArray
    xy: FloatArray

    @property
    def end(self) -> tuple[float, float] | None:
        """Where the plan ends (the goal, target or meeting point it drives to), None if empty."""
        return (float(self.xy[-1, 0]), float(self.xy[-1, 1])) if len(self.xy) else None


@dataclass
class Scene:
    """The latest state of the stack as a view needs it.

    Robots: ``names`` (N,), ``radius`` (N,) [m], and after the first poses ``xy`` (N, 2) [m],
    ``yaw`` (N,) [rad, REP 103] at ``stamp_ns``.  ``generation`` grows whenever the robot set
    changes (count or names): a renderer then drops what it drew before (RViz: DELETEALL).
    Field: ``bz`` [T] applied since ``field_stamp_ns``.  Goals: ``goals`` by robot name (a
    MEETING goal is stored under ``meeting_key``), ``plans`` by robot name.
    """

    names: list[str] = field(default_factory=list)
    radius: FloatArray = field(default_factory=lambda: np.zeros(0))
    trail_seconds: float = 5.0
    trail_samples: int = 100
    default_radius: float = 1.0
    xy: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    yaw: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: Robots whose last pose was not finite (a lost track): xy and yaw hold their last known pose.
    lost: BoolArray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    stamp_ns: int = 0
    has_poses: bool = False
    generation: int = 0
    bz: float = 0.0
    field_stamp_ns: int = 0
    goals: dict[str, Goal] = field(default_factory=dict)
    plans: dict[str, PlannedPath] = field(default_factory=dict)
    planner_state: str = ""
    #: What the robots must keep clear of (drawn muted); ``arena_source`` says where it came from
    #: (a file's path, "/map", or "" for none) and ``arena_generation`` grows when it changes.
    arena: Arena = field(default_factory=Arena.empty)
    arena_source: str = ""
    arena_generation: int = 0
    #: Each robot's body radius [m] (N,), drawn as a disc on its pose; empty or zeros: none drawn.
    body_radius: FloatArray = field(default_factory=lambda: np.zeros(0))
    #: Key of the meeting point in ``goals``.
    meeting_key: str = "__meeting__"

    def __post_init__(self) -> None:
        if not (self.trail_seconds >= 0.0 and math.isfinite(self.trail_seconds)):
            raise ValueError(f"trail_seconds must be finite and >= 0, got {self.trail_seconds}")
        if self.trail_samples < 2:
            raise ValueError(f"trail_samples must be >= 2, got {self.trail_samples}")
        self.set_robots(self.names, self.radius if len(self.radius) else None)

    # -- robots ------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.names)

    def set_robots(self, names: Sequence[str], radius: Sequence[float] | FloatArray | float | None = None) -> None:
        """The configured robots (names and turning radii [m]; one radius = all; None = the
        default).  A different set starts a new ``generation`` and clears poses and trails."""
        names = list(names)
        r = np.asarray([self.default_radius] if radius is None else radius, dtype=float).reshape(-1)
        if r.size == 1:
            r = np.full(len(names), r[0])
        if r.shape != (len(names),):
            raise ValueError(f"{r.size} radii for {len(names)} robots")
        changed = names != getattr(self, "_configured", None) or len(self.xy) != len(names)
        self._configured = list(names)
        self.names, self.radius = names, r
        if changed:
            self._new_generation(len(names))

    def set_arena(self, arena: Arena, source: str) -> None:
        """The arena to draw and where it came from (a new ``arena_generation``)."""
        self.arena, self.arena_source = arena, source
        self.arena_generation += 1

    def set_bodies(self, radius: Sequence[float] | FloatArray | float | None) -> None:
        """Each robot's body radius [m] (one value = all; None or empty = none drawn)."""
        r = np.asarray([] if radius is None else radius, dtype=float).reshape(-1)
        if r.size == 1:
            r = np.full(self.n, r[0])
        if r.size and r.shape != (self.n,):
            raise ValueError(f"{r.size} body radii for {self.n} robots")
        self.body_radius = r

    @property
    def bodies(self) -> FloatArray:
        """(N,) body radii to draw [m] (zeros when none are known or the robot set changed)."""
        return self.body_radius if self.body_radius.shape == (self.n,) else np.zeros(self.n)

    def _new_generation(self, n: int) -> None:
        self.generation += 1
        self.xy, self.yaw = np.zeros((n, 2)), np.zeros(n)
        self.lost = np.zeros(n, dtype=bool)
        self.has_poses = False
        self._trail_t = np.zeros(self.trail_samples, dtype=np.int64)
        self._trail_xy = np.zeros((self.trail_samples, n, 2))
        self._trail_len = 0
        self._trail_head = 0  # index of the next write

    def update_poses(self, stamp_ns: int, xy: FloatArray, yaw: FloatArray) -> None:
        """New poses of every robot at ``stamp_ns``: positions (N, 2) [m], yaws (N,) [rad].

        A different count than the configured robots makes the robots ``robot_<i>`` with the
        default radius (a new generation).  A stamp earlier than the last (a reset of the clock,
        a replay loop) clears the trail; an equal stamp updates the poses only.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        yaw = np.asarray(yaw, dtype=float).reshape(-1)
        if xy.shape[0] != yaw.shape[0]:
            raise ValueError(f"{xy.shape[0]} positions but {yaw.shape[0]} yaws")
        if xy.shape[0] != self.n:
            self.names = [f"robot_{i}" for i in range(xy.shape[0])]
            self.radius = np.full(xy.shape[0], self.default_radius)
            self._new_generation(xy.shape[0])
        stamp_ns = int(stamp_ns)
        if self.has_poses and stamp_ns < self.stamp_ns:
            self.clear_trail()
        # a lost track (NaN from the tracker bridge) stays drawn where it was last seen, marked lost
        self.lost = ~(np.isfinite(xy).all(axis=1) & np.isfinite(yaw))
        self.xy = np.where(self.lost[:, None], self.xy, xy)
        self.yaw = np.where(self.lost, self.yaw, yaw)
        newest = self._trail_t[(self._trail_head - 1) % self.trail_samples] if self._trail_len else None
        if newest is None or stamp_ns - newest >= self.trail_spacing_ns or stamp_ns < newest:
            self._trail_t[self._trail_head] = stamp_ns
            self._trail_xy[self._trail_head] = self.xy
            self._trail_head = (self._trail_head + 1) % self.trail_samples
            self._trail_len = min(self._trail_len + 1, self.trail_samples)
        self.stamp_ns, self.has_poses = stamp_ns, True

    def update_pose_array(self, data: bytes) -> None:
        """``update_poses`` from a serialized geometry_msgs/PoseArray (raw CDR, as on /robots/poses)."""
        t, _frame, poses = decode_pose_array(data)
        self.update_poses(t, poses[:, :2], yaw_from_quaternion(poses[:, 3:7]))

    # -- trails ------------------------------------------------------------------------------
    @property
    def trail_spacing_ns(self) -> int:
        """Least stamp difference between two trail samples: the buffer spans ``trail_seconds``."""
        return int(self.trail_seconds * NS_PER_S / (self.trail_samples - 1))

    def clear_trail(self) -> None:
        """Forget every trail sample (the next poses start new trails)."""
        self._trail_len, self._trail_head = 0, 0

    def trail(self) -> tuple[IntArray, FloatArray]:
        """The trail of the last ``trail_seconds`` up to ``stamp_ns``, oldest first: stamps (K,)
        [ns] and positions (K, N, 2) [m] (copies).  Samples are at least ``trail_spacing_ns``
        apart; the last is always the current pose."""
        if not self._trail_len:
            return np.zeros(0, dtype=np.int64), np.zeros((0, self.n, 2))
        start = (self._trail_head - self._trail_len) % self.trail_samples
        idx = (start + np.arange(self._trail_len)) % self.trail_samples
        t = self._trail_t[idx]
        idx = idx[t >= self.stamp_ns - int(self.trail_seconds * NS_PER_S)]
        t, xy = self._trail_t[idx], self._trail_xy[idx]
        if not len(t) or t[-1] != self.stamp_ns:
            t, xy = np.append(t, self.stamp_ns), np.concatenate([xy, self.xy[None]])
        return t, xy

    def trail_fade(self, stamps_ns: IntArray) -> FloatArray:
        """Opacity of trail samples by age: 1 at ``stamp_ns``, 0 at ``trail_seconds`` ago."""
        if self.trail_seconds <= 0:
            return np.ones(len(stamps_ns))
        age = (self.stamp_ns - np.asarray(stamps_ns, dtype=np.int64)) / NS_PER_S
        return np.clip(1.0 - age / self.trail_seconds, 0.0, 1.0)

    # -- field -------------------------------------------------------------------------------
    def update_field(self, stamp_ns: int, bz: float) -> None:
        """The field applied at ``stamp_ns`` (from /field/applied): Bz [T]."""
        self.field_stamp_ns, self.bz = int(stamp_ns), float(bz)

    @property
    def field_sign(self) -> int:
        """+1 (every robot turns counter-clockwise), −1 (clockwise) or 0 (off: they stand still)."""
        return int(np.sign(self.bz))

    def field_text(self) -> str:
        """The field direction in words, e.g. ``field +1 (CCW), Bz = 1 T``."""
        words = {1: "+1 (CCW)", -1: "-1 (CW)", 0: "off"}[self.field_sign]
        return f"field {words}, Bz = {self.bz:.3g} T"

    def circle_centres(self, sign: int | None = None) -> FloatArray:
        """(N, 2) centres of the circles the robots turn on with ``sign`` (default: the current
        field's; +1 is used while the field is off): (x, y) + s R (cos α, sin α)."""
        s = (self.field_sign or 1) if sign is None else int(sign)
        alpha = np.asarray(alpha_from_yaw(self.yaw))
        centres: FloatArray = self.xy + s * self.radius[:, None] * np.column_stack([np.cos(alpha), np.sin(alpha)])
        return centres

    # -- goals and plans ---------------------------------------------------------------------
    def set_goal(self, robot: str, x: float, y: float, kind: str = GOAL, stamp_ns: int = 0,
                 state: str = "") -> None:
        """A goal seen on a goal topic (or reported by the planner): one robot's target, or the
        meeting point of the robots ``robot`` names (comma-separated) for ``kind`` MEETING.

        It replaces every other goal: the planner runs one goal at a time (a new one preempts).
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        key = self.meeting_key if kind == MEETING else robot
        self.goals = {key: Goal(robot, float(x), float(y), kind, state, int(stamp_ns))}

    def set_fleet_goals(self, robots: Sequence[str], targets: FloatArray, stamp_ns: int = 0,
                        state: str = "") -> None:
        """A fleet goal: ``targets`` (M, 2) of ``robots`` (M names); replaces every goal."""
        targets = np.asarray(targets, dtype=float).reshape(-1, 2)
        self.goals = {r: Goal(r, float(x), float(y), FLEET, state, int(stamp_ns))
                      for r, (x, y) in zip(robots, targets, strict=True) if math.isfinite(x) and math.isfinite(y)}

    def clear_goals(self) -> None:
        """No goal (e.g. after /cancel or /reset)."""
        self.goals = {}

    def update_status(self, values: Mapping[str, str]) -> None:
        """The planner's status (its /diagnostics key/values): the goal it works on, its state.

        ``kind`` goal: ``target_x``/``target_y`` (or ``goal_x``/``goal_y``) of ``robot``; fleet:
        comma-separated lists, one per robot of ``robot``; rendezvous: the meeting point
        ``target_x``/``target_y`` of the robots in ``robot``.  A ``cancelled`` state clears the
        goals; a status without a goal changes only ``planner_state``.
        """
        state = values.get("state", "")
        self.planner_state = state
        if state == "cancelled":
            self.clear_goals()
            return
        kind, robots = values.get("kind", ""), [r for r in values.get("robot", "").split(",") if r]
        xs = _floats(values.get("target_x") or values.get("goal_x", ""))
        ys = _floats(values.get("target_y") or values.get("goal_y", ""))
        stamp = _goal_stamp(values.get("goal_id", ""))
        if not xs or len(xs) != len(ys):
            return
        if kind == "rendezvous":
            self.set_goal(",".join(robots), xs[0], ys[0], MEETING, stamp, state)
        elif kind == "fleet" and len(xs) == len(robots):
            self.set_fleet_goals(robots, np.column_stack([xs, ys]), stamp, state)
        elif kind == "goal" and robots:
            self.set_goal(robots[0], xs[0], ys[0], GOAL, stamp, state)

    @property
    def meeting_point(self) -> tuple[float, float] | None:
        """The rendezvous meeting point, if the planner works on one."""
        g = self.goals.get(self.meeting_key)
        return (g.x, g.y) if g is not None else None

    def set_plan(self, robot: str, stamps_ns: IntArray, xy: FloatArray) -> None:
        """The planned trajectory of ``robot`` (its /<name>/plan): stamps (K,) [ns], positions (K, 2)."""
        self.plans[robot] = PlannedPath(robot, np.asarray(stamps_ns, dtype=np.int64).reshape(-1),
                                        np.asarray(xy, dtype=float).reshape(-1, 2))

    def goal_points(self) -> tuple[list[Goal], FloatArray]:
        """Every goal and their points (G, 2), in a stable order (by key)."""
        goals = [self.goals[k] for k in sorted(self.goals)]
        return goals, np.array([(g.x, g.y) for g in goals], dtype=float).reshape(-1, 2)


def _floats(text: str) -> list[float]:
    """Comma-separated numbers (the planner's coordinate lists); [] if any is not a number."""
    try:
        return [float(v) for v in text.split(",")] if text else []
    except ValueError:
        return []


def _goal_stamp(goal_id: str) -> int:
    """A goal_id ``sec.nanosec`` as nanoseconds (0 for other ids, e.g. ``rendezvous-<ns>``)."""
    sec, dot, nsec = goal_id.partition(".")
    return int(sec) * NS_PER_S + int(nsec) if dot and sec.isdigit() and nsec.isdigit() else 0

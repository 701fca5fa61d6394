"""Robot trajectories, goals, plans and field switches read from a bag, for plotting (no rclpy).

Messages are decoded from the bag's own schema text with ``mcap_ros2``, so this works on
any machine with the bag alone.  Times are header stamps (the simulator's clock).  A message
with a zero stamp ("apply on receipt", e.g. a cancel) is placed at the newest stamp seen before
it in log-time order, so wall-clock log times never mix with sim-time stamps.  Times in
:class:`RunData` are seconds from the first field change (the start of the first plan), or
from the first pose when the field never changed.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.reader import BagReader, TopicSummary
from microdubins_ros.core.arena import ArenaError, OccupancyMap
from microdubins_ros.core.arena_shapes import map_from_grid
from microdubins_ros.core.cdr import yaw_from_quaternion
from microdubins_ros.core.names import stack_namespace, strip
from microdubins_ros.core.units import NS_PER_S

POSES_TOPIC = "/robots/poses"
EVENT_POSES_TOPIC = "/robots/poses_at_events"
FIELD_TOPIC = "/field"
APPLIED_FIELD_TOPIC = "/field/applied"
GOAL_POSE_TOPIC = "/goal_pose"
FLEET_GOALS_TOPIC = "/robots/goals"
CLICKED_POINT_TOPIC = "/clicked_point"
PLAN_TOPIC = "/plan"
DIAGNOSTICS_TOPIC = "/diagnostics"
MAP_TOPIC = "/map"
PLANNER_STATUS = "microdubins/planner"
_ROBOT_GOAL = re.compile(r"^/([^/]+)/goal$")
_ROBOT_POSE = re.compile(r"^/([^/]+)/pose$")
_ROBOT_PLAN = re.compile(r"^/([^/]+)/plan$")

POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
PATH = "nav_msgs/msg/Path"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"

Point = tuple[float, float]


@dataclass
class RunData:
    """What the plot shows: per-robot paths, goals, plans, field sign steps and switch points."""

    names: list[str] = field(default_factory=list)                 # per robot
    times: list[list[float]] = field(default_factory=list)         # per robot sample times, s
    paths: list[list[Point]] = field(default_factory=list)         # per robot samples, m
    goals: list[tuple[str, float, float]] = field(default_factory=list)   # (label, x, y)
    plans: list[tuple[str, list[Point]]] = field(default_factory=list)    # last plan per topic
    field_times: list[float] = field(default_factory=list)         # s, each change of sign
    field_signs: list[int] = field(default_factory=list)
    field_source: str = ""                                         # topic the steps come from
    switch_times: list[float] = field(default_factory=list)        # s, +1 <-> -1 reversals
    switch_points: list[list[Point]] = field(default_factory=list)  # per robot, at switch_times
    stop_points: list[list[Point]] = field(default_factory=list)    # per robot, where the field went off
    end_time: float = 0.0                                          # s, last sample of anything
    map: OccupancyMap | None = None                                # the last /map (the planner's arena)


def _stamp_ns(msg: Any) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec) if stamp is not None else 0


def _decoder(topic: TopicSummary) -> Callable[[bytes], Any]:
    schema = Schema(id=1, name=topic.type, encoding=topic.schema_encoding,
                    data=topic.schema_text.encode("utf-8"))
    decoder = DecoderFactory().decoder_for(topic.serialization_format, schema)
    if decoder is None:
        raise BagError(f"cannot decode {topic.name} ({topic.type}, {topic.schema_encoding})")
    return decoder


def sign(value: float) -> int:
    """+1, 0 or -1."""
    return (value > 0) - (value < 0)


def _roles(bag: BagReader) -> dict[str, str]:
    """Which topics the plot reads, and as what (a namespaced stack's by their names at the root)."""
    roles: dict[str, str] = {}
    namespace = stack_namespace(bag.topics)
    for full, topic in bag.topics.items():
        name = strip(full, namespace)
        if name is None:
            continue
        kind = {(POSES_TOPIC, POSE_ARRAY): "poses", (EVENT_POSES_TOPIC, POSE_ARRAY): "events",
                (FIELD_TOPIC, MAGNETIC_FIELD): "field", (APPLIED_FIELD_TOPIC, MAGNETIC_FIELD): "applied",
                (GOAL_POSE_TOPIC, POSE_STAMPED): "goal_pose", (FLEET_GOALS_TOPIC, POSE_ARRAY): "fleet_goals",
                (DIAGNOSTICS_TOPIC, DIAGNOSTIC_ARRAY): "status", (MAP_TOPIC, OCCUPANCY_GRID): "map"
                }.get((name, topic.type))
        if kind is None and topic.type == POINT_STAMPED and (
                name == CLICKED_POINT_TOPIC or _ROBOT_GOAL.match(name)):
            kind = "point"
        elif kind is None and topic.type == POSE_STAMPED and _ROBOT_POSE.match(name):
            kind = "robot_pose"
        elif kind is None and topic.type == PATH and (name == PLAN_TOPIC or _ROBOT_PLAN.match(name)):
            kind = "plan"
        if kind is not None:
            roles[full] = kind
    if "poses" not in roles.values():
        raise BagError(f"{bag.path}: no {POSES_TOPIC} ({POSE_ARRAY}) to plot")
    return roles


def _robot_names(count: int, poses: list[tuple[int, list[Point]]],
                 singles: dict[str, dict[int, Point]]) -> list[str]:
    """Name each PoseArray index after the ``/<name>/pose`` topic that matches it in time and place.

    The first stamp both topics hold decides (either may have lost messages: best effort).
    """
    names = [f"robot {i}" for i in range(count)]
    for name, samples in singles.items():
        for t, points in poses:
            if t in samples:
                x, y = samples[t]
                hits = [i for i, (px, py) in enumerate(points)
                        if abs(px - x) < 1e-9 and abs(py - y) < 1e-9]
                if len(hits) == 1:
                    names[hits[0]] = name
                break
    return names


def _meeting_points(msg: Any) -> list[tuple[str, float, float]]:
    """Meeting points of rendezvous plans, from the planner's status (goals come as messages)."""
    points = []
    for status in msg.status:
        values = {kv.key: kv.value for kv in status.values}
        if status.name == PLANNER_STATUS and values.get("kind") == "rendezvous" \
                and values.get("state") == "executing":
            try:
                points.append(("meeting point", float(values["target_x"]), float(values["target_y"])))
            except (KeyError, ValueError):
                pass
    return points


def _occupancy(msg: Any) -> OccupancyMap | None:
    """A decoded OccupancyGrid as an ``OccupancyMap`` (None for one that is not a drawable map:
    empty, rotated, the wrong size)."""
    info = msg.info
    q = info.origin.orientation
    yaw = float(yaw_from_quaternion(np.array([[q.x, q.y, q.z, q.w]], dtype=float))[0])
    try:
        return map_from_grid(np.asarray(msg.data, dtype=np.int8), int(info.width), int(info.height),
                             float(info.resolution), (info.origin.position.x, info.origin.position.y),
                             round(yaw, 12), MAP_TOPIC)
    except ArenaError:
        return None


def load_run(bag: BagReader) -> RunData:
    """Collect poses, goals, plans and field changes from a bag into a :class:`RunData`."""
    roles = _roles(bag)
    decoders = {name: _decoder(bag.topics[name]) for name in roles}
    poses: list[tuple[int, list[Point]]] = []
    events: list[tuple[int, list[Point]]] = []
    fields: dict[str, list[tuple[int, int]]] = {"field": [], "applied": []}
    singles: dict[str, dict[int, Point]] = {}
    plans: dict[str, list[Point]] = {}
    run = RunData()
    latest = 0  # newest stamp seen so far, in log order: the clock of "on receipt"
    namespace = stack_namespace(bag.topics)
    for message in bag.messages(topics=list(roles)):
        kind = roles[message.topic]
        local = strip(message.topic, namespace) or message.topic   # its name at the root
        msg = decoders[message.topic](message.data)
        stamp = _stamp_ns(msg)
        latest = max(latest, stamp) if kind in ("poses", "events", "robot_pose") else latest
        t = stamp if stamp > 0 else latest
        if kind in ("poses", "events"):
            (poses if kind == "poses" else events).append(
                (t, [(p.position.x, p.position.y) for p in msg.poses]))
        elif kind in ("field", "applied"):
            fields[kind].append((t, sign(msg.magnetic_field.z)))
        elif kind == "robot_pose":
            match = _ROBOT_POSE.match(local)
            assert match is not None  # _roles gives "robot_pose" only to names it matches
            name = match.group(1)
            singles.setdefault(name, {})[t] = (msg.pose.position.x, msg.pose.position.y)
        elif kind == "plan":
            plans[message.topic] = [(p.pose.position.x, p.pose.position.y) for p in msg.poses]
        elif kind == "map":
            run.map = _occupancy(msg) or run.map
        elif kind == "status":
            for goal in _meeting_points(msg):
                if goal not in run.goals:
                    run.goals.append(goal)
        elif kind == "goal_pose":
            run.goals.append((message.topic, msg.pose.position.x, msg.pose.position.y))
        elif kind == "fleet_goals":  # one target per addressed robot
            run.goals.extend((f"fleet target {k + 1}", p.position.x, p.position.y) for k, p in enumerate(msg.poses)
                             if math.isfinite(p.position.x) and math.isfinite(p.position.y))
        else:
            match = _ROBOT_GOAL.match(local)
            run.goals.append((f"{match.group(1)} goal" if match else message.topic,
                              msg.point.x, msg.point.y))
    run.field_source = APPLIED_FIELD_TOPIC if fields["applied"] else FIELD_TOPIC
    steps = sorted(fields["applied"] or fields["field"])
    changes: list[tuple[int, int]] = []
    for t, s in steps:
        if not changes or s != changes[-1][1]:
            changes.append((t, s))
    if changes and changes[0][1] == 0:
        changes = changes[1:]  # "off" while already off (e.g. the planner's start-up stop)
    samples = sorted(poses + events, key=lambda item: item[0])
    t0 = changes[0][0] if changes else (samples[0][0] if samples else 0)
    count = max((len(p) for _, p in samples), default=0)
    run.names = _robot_names(count, poses, singles)
    run.times = [[] for _ in range(count)]
    run.paths = [[] for _ in range(count)]
    for t, points in samples:
        for i, point in enumerate(points):
            run.times[i].append((t - t0) / NS_PER_S)
            run.paths[i].append(point)
    run.field_times = [(t - t0) / NS_PER_S for t, _ in changes]
    run.field_signs = [s for _, s in changes]
    run.switch_times = [t for t, s, before in zip(run.field_times[1:], run.field_signs[1:],
                                                  run.field_signs, strict=False) if s != 0 and before != 0]
    run.switch_points = [[p for p in (position_at(run, i, t) for t in run.switch_times) if p]
                         for i in range(count)]
    stops = [t for t, s in zip(run.field_times, run.field_signs, strict=True) if s == 0]
    run.stop_points = [[p for p in (position_at(run, i, t) for t in stops) if p] for i in range(count)]
    topics = sorted(plans)
    per_robot = [t for t in topics if t != PLAN_TOPIC]
    run.plans = [(t, plans[t]) for t in (per_robot or topics) if plans[t]]
    last = [t for t, _ in samples[-1:]] + [t for t, _ in changes[-1:]]
    run.end_time = (max(last) - t0) / NS_PER_S if last else 0.0
    return run


def position_at(run: RunData, robot: int, t: float) -> Point | None:
    """A robot's position at time ``t``: the exact sample there, else linear interpolation."""
    path, times = run.paths[robot], run.times[robot]
    if not path:
        return None
    if t <= times[0]:
        return path[0]
    segments = zip(zip(times, path, strict=True), zip(times[1:], path[1:], strict=True), strict=False)
    for (t1, p1), (t2, p2) in segments:  # consecutive samples (times and path are appended together)
        if t1 <= t <= t2:
            a = 0.0 if t2 == t1 else (t - t1) / (t2 - t1)
            return (p1[0] + a * (p2[0] - p1[0]), p1[1] + a * (p2[1] - p1[1]))
    return path[-1]

"""Robot trajectories, goals and field switches read from a bag, for plotting (no rclpy).

Messages are decoded from the bag's own schema text with ``mcap_ros2``, so this works on
any machine with the bag alone. Times are header stamps (log time when a stamp is zero),
in seconds from the first pose or field sample.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Callable

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.reader import BagReader, TopicSummary

POSES_TOPIC = "/robots/poses"
FIELD_TOPIC = "/field"
GOAL_POSE_TOPIC = "/goal_pose"
CLICKED_POINT_TOPIC = "/clicked_point"
_ROBOT_GOAL = re.compile(r"^/([^/]+)/goal$")


@dataclass
class RunData:
    """What the plot shows: per-robot paths, goals, field sign steps and switch instants."""

    times: list[float] = field(default_factory=list)               # pose sample times, s
    paths: list[list[tuple[float, float]]] = field(default_factory=list)   # per robot
    goals: list[tuple[str, float, float]] = field(default_factory=list)   # (label, x, y)
    field_times: list[float] = field(default_factory=list)
    field_signs: list[int] = field(default_factory=list)
    switch_times: list[float] = field(default_factory=list)


def _stamp(msg: Any, log_ns: int) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec) if stamp is not None else 0
    return ns if ns > 0 else log_ns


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


def load_run(bag: BagReader) -> RunData:
    """Collect poses, goals and field samples from a bag into a :class:`RunData`."""
    wanted: dict[str, str] = {}
    for name, topic in bag.topics.items():
        if name == POSES_TOPIC and topic.type == "geometry_msgs/msg/PoseArray":
            wanted[name] = "poses"
        elif name == FIELD_TOPIC and topic.type == "sensor_msgs/msg/MagneticField":
            wanted[name] = "field"
        elif name == GOAL_POSE_TOPIC and topic.type == "geometry_msgs/msg/PoseStamped":
            wanted[name] = "goal_pose"
        elif topic.type == "geometry_msgs/msg/PointStamped" and (
                name == CLICKED_POINT_TOPIC or _ROBOT_GOAL.match(name)):
            wanted[name] = "point"
    if "poses" not in wanted.values():
        raise BagError(f"{bag.path}: no {POSES_TOPIC} (geometry_msgs/msg/PoseArray) to plot")
    decoders = {name: _decoder(bag.topics[name]) for name in wanted}
    poses: list[tuple[int, list[tuple[float, float]]]] = []
    fields: list[tuple[int, int]] = []
    run = RunData()
    for message in bag.messages(topics=list(wanted)):
        kind = wanted[message.topic]
        msg = decoders[message.topic](message.data)
        if kind == "poses":
            poses.append((_stamp(msg, message.log_time_ns),
                          [(p.position.x, p.position.y) for p in msg.poses]))
        elif kind == "field":
            fields.append((_stamp(msg, message.log_time_ns), sign(msg.magnetic_field.z)))
        elif kind == "goal_pose":
            run.goals.append((message.topic, msg.pose.position.x, msg.pose.position.y))
        else:
            match = _ROBOT_GOAL.match(message.topic)
            label = f"{match.group(1)} goal" if match else message.topic
            run.goals.append((label, msg.point.x, msg.point.y))
    poses.sort(key=lambda item: item[0])
    fields.sort(key=lambda item: item[0])
    starts = [t for t, _ in poses[:1]] + [t for t, _ in fields[:1]]
    t0 = min(starts) if starts else 0
    robots = max((len(p) for _, p in poses), default=0)
    run.paths = [[] for _ in range(robots)]
    for t, points in poses:
        run.times.append((t - t0) / 1e9)
        for i, point in enumerate(points):
            run.paths[i].append(point)
    previous: int | None = None
    for t, s in fields:
        if previous is not None and s == previous:
            continue
        run.field_times.append((t - t0) / 1e9)
        run.field_signs.append(s)
        if previous is not None:
            run.switch_times.append((t - t0) / 1e9)
        previous = s
    return run


def position_at(run: RunData, robot: int, t: float) -> tuple[float, float] | None:
    """A robot's position at time ``t`` by linear interpolation of its samples."""
    path = run.paths[robot]
    times = run.times[:len(path)]
    if not path:
        return None
    if t <= times[0]:
        return path[0]
    for (t1, p1), (t2, p2) in zip(zip(times, path), zip(times[1:], path[1:])):
        if t1 <= t <= t2:
            a = 0.0 if t2 == t1 else (t - t1) / (t2 - t1)
            return (p1[0] + a * (p2[0] - p1[0]), p1[1] + a * (p2[1] - p1[1]))
    return path[-1]

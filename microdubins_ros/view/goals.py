"""Goals published from the app (client ``advertise`` + message data) as ROS messages for the planner.

Foxglove and Lichtblick publish in the first encoding of the server's ``supportedEncodings``
they know (``json``, ``ros1``, ``cdr``); the view offers ``json`` first, whose layout does not
depend on the app's ROS profile (which the view cannot announce), and accepts ``cdr`` from any
client.  JSON stamps may be ``{sec, nsec}`` (what the apps send) or ``{sec, nanosec}`` (ROS 2).
Only goal topics are accepted; the message is checked (decoded) before it reaches ROS, so a
malformed one never reaches the planner.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.serialization import deserialize_message

#: Client topic -> (ROS topic it is forwarded to, message class).  Foxglove's 3D panel publishes
#: poses on /move_base_simple/goal unless its settings say /goal_pose: both reach the planner.
GOAL_TOPICS: dict[str, tuple[str, type]] = {
    "/goal_pose": ("/goal_pose", PoseStamped),
    "/move_base_simple/goal": ("/goal_pose", PoseStamped),
    "/clicked_point": ("/clicked_point", PointStamped),
}
ENCODINGS = ("json", "cdr")


class GoalRejected(ValueError):
    """A client channel or message the view does not forward (the reason in one line)."""


@dataclass(frozen=True)
class GoalChannel:
    """A client channel the view forwards: client topic, ROS topic, class, encoding."""

    topic: str
    ros_topic: str
    cls: type
    encoding: str


def accept_channel(topic: str, encoding: str, schema_name: str) -> GoalChannel:
    """The forwarding of a client's ``advertise``; GoalRejected for other topics, encodings or
    a schema name that is not the topic's type (``geometry_msgs/PoseStamped`` and
    ``geometry_msgs/msg/PoseStamped`` both name PoseStamped)."""
    if topic not in GOAL_TOPICS:
        raise GoalRejected(f"publishing on {topic} is not forwarded (goal topics: {', '.join(GOAL_TOPICS)})")
    if encoding not in ENCODINGS:
        raise GoalRejected(f"encoding {encoding!r} of {topic} is not supported ({', '.join(ENCODINGS)})")
    ros_topic, cls = GOAL_TOPICS[topic]
    if schema_name and schema_name.rsplit("/", 1)[-1] != cls.__name__:
        raise GoalRejected(f"{topic} takes geometry_msgs/msg/{cls.__name__}, not {schema_name}")
    return GoalChannel(topic, ros_topic, cls, encoding)


def decode(channel: GoalChannel, data: bytes) -> Any:
    """The ROS message of one client message; GoalRejected if it does not decode."""
    if channel.encoding == "cdr":
        try:
            return deserialize_message(bytes(data), channel.cls)
        except Exception as exc:       # rclpy raises various errors on bad bytes
            raise GoalRejected(f"{channel.topic}: not a CDR {channel.cls.__name__} ({exc})") from None
    try:
        obj = json.loads(bytes(data).decode("utf-8"))
        return _from_json(obj, channel.cls)
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise GoalRejected(f"{channel.topic}: not a JSON {channel.cls.__name__} ({exc})") from None


def _number(obj: dict, key: str, default: float = 0.0) -> float:
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{key} is not a number")
    return float(value)


def _from_json(obj: Any, cls: type) -> Any:
    msg = cls()
    header = obj.get("header", {}) or {}
    stamp = header.get("stamp", {}) or {}
    sec = int(_number(stamp, "sec"))
    nsec = int(_number(stamp, "nanosec", _number(stamp, "nsec")))
    if not (-2**31 <= sec < 2**31 and 0 <= nsec < 10**9):
        raise ValueError("stamp out of range")
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    frame = header.get("frame_id", "")
    if not isinstance(frame, str):
        raise TypeError("frame_id is not a string")
    msg.header.frame_id = frame
    if cls is PointStamped:
        p = obj["point"]
        msg.point.x, msg.point.y, msg.point.z = (_number(p, k) for k in "xyz")
    else:
        pos, q = obj["pose"].get("position", {}) or {}, obj["pose"].get("orientation", {}) or {}
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (_number(pos, k) for k in "xyz")
        qs = [_number(q, k, 1.0 if k == "w" else 0.0) for k in "xyzw"]
        if not all(math.isfinite(v) for v in qs):
            raise ValueError("orientation is not finite")
        (msg.pose.orientation.x, msg.pose.orientation.y,
         msg.pose.orientation.z, msg.pose.orientation.w) = qs
    return msg

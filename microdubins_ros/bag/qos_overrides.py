"""``--qos-profile-overrides-path`` files, read as ros2bag reads them (ROS-free).

The YAML maps a topic name to a profile: ``history`` (keep_last, keep_all, system_default),
``depth``, ``reliability`` (reliable, best_effort, system_default, best_available),
``durability`` (volatile, transient_local, system_default, best_available), ``liveliness``
(automatic, manual_by_topic, system_default, best_available), ``deadline``, ``lifespan`` and
``liveliness_lease_duration`` as ``{sec, nsec}``, and ``avoid_ros_namespace_conventions``.
As in rclpy's ``QoSProfile``, a profile needs ``history`` and/or ``depth`` (depth alone means
keep_last); unset policies take rclpy's defaults (reliable, volatile, system_default liveliness,
durations 0 = the middleware default). Any other key, or a negative value, is an error.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import DURABILITY, HISTORY, LIVELINESS, RELIABILITY, Duration, QosProfile
from microdubins_ros.core.yaml_file import read_yaml

_POLICIES = {"history": HISTORY, "reliability": RELIABILITY, "durability": DURABILITY,
             "liveliness": LIVELINESS}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def _topic(name: Any) -> str:
    text = str(name).strip()
    return text if text.startswith("/") else "/" + text


def profile_from_override(data: Any, where: str = "profile") -> QosProfile:
    """One override profile (a dict); ValueError with one line on anything ros2bag refuses."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a QoS profile must be a mapping")
    values: dict[str, Any] = {"history": "keep_last", "depth": 10, "reliability": "reliable",
                              "durability": "volatile", "liveliness": "system_default",
                              "deadline": Duration(0, 0), "lifespan": Duration(0, 0),
                              "liveliness_lease_duration": Duration(0, 0),
                              "avoid_ros_namespace_conventions": False}
    if "history" not in data and "depth" not in data:
        raise ValueError(f"{where}: history and/or depth settings are required")
    for key, value in data.items():
        if key in _POLICIES:
            text = str(value).strip().lower()
            if text not in _POLICIES[key] or text == "unknown":
                raise ValueError(f"{where}: bad {key} '{value}'")
            values[key] = text
        elif key in _DURATIONS:
            if not isinstance(value, dict) or "sec" not in value or "nsec" not in value:
                raise ValueError(f"{where}: {key} needs both sec and nsec")
            sec, nsec = int(value["sec"]), int(value["nsec"])
            if sec < 0 or nsec < 0:
                raise ValueError(f"{where}: {key} may not be negative")
            values[key] = Duration.from_ns(sec * 1_000_000_000 + nsec)
        elif key == "depth":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{where}: depth must be an integer >= 0")
            values[key] = value
        elif key == "avoid_ros_namespace_conventions":
            values[key] = bool(value)
        else:
            raise ValueError(f"{where}: unexpected key '{key}' for a QoS profile")
    return QosProfile(**values)


def load_qos_overrides(path: str | Path) -> dict[str, QosProfile]:
    """``{absolute topic: profile}`` from the file; BagError (one line) if unreadable or bad."""
    data = read_yaml(path, "QoS overrides", BagError)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise BagError(f"QoS overrides '{path}': expected a mapping of topic: profile")
    try:
        return {_topic(topic): profile_from_override(profile, f"QoS overrides '{path}', {topic}")
                for topic, profile in data.items()}
    except ValueError as exc:
        raise BagError(str(exc)) from None

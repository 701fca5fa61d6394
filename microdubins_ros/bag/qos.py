"""QoS profiles as rosbag2 stores them (metadata v9 YAML) and its record-side adaptation rule.

ROS-free: the node converts rclpy profiles to :class:`QosProfile`; this module only models,
serializes and parses them, so the file layer can be tested without rclpy.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import yaml

from microdubins_ros.core.units import NS_PER_S
from microdubins_ros.core.yaml_file import load_yaml_text

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
# Foxy-era bags store each rmw's own "infinite" (rosbag2 translates them on read too):
# Fast DDS {0x7FFFFFFF s, 0xFFFFFFFF ns}, Connext {0x7FFFFFFF s, 0x7FFFFFFF ns}.
FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}

# rmw enum values (v8 metadata stores these integers; v9 stores the names).
HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
              "best_available")


@dataclass(frozen=True)
class Duration:
    """An rmw_time_t: seconds and nanoseconds; the default is rmw's 'infinite'."""

    sec: int = INFINITE_SEC
    nsec: int = INFINITE_NSEC

    @classmethod
    def from_ns(cls, ns: int) -> Duration:
        """From integer nanoseconds (rclpy's Duration.nanoseconds)."""
        return cls(int(ns) // NS_PER_S, int(ns) % NS_PER_S)

    def to_ns(self) -> int:
        """Integer nanoseconds."""
        return self.sec * NS_PER_S + self.nsec

    def is_infinite(self) -> bool:
        """True for rmw's infinite duration (or anything longer)."""
        return self.to_ns() >= INFINITE_SEC * NS_PER_S + INFINITE_NSEC


@dataclass(frozen=True)
class QosProfile:
    """One publisher's offered QoS, with the field names and defaults of rosbag2's YAML."""

    history: str = "unknown"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: Duration = field(default_factory=Duration)
    lifespan: Duration = field(default_factory=Duration)
    liveliness: str = "automatic"
    liveliness_lease_duration: Duration = field(default_factory=Duration)
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """Plain dict in rosbag2's key order (v9: policy names as strings)."""
        return asdict(self)


def _policy(value: Any, names: Sequence[str]) -> str:
    if isinstance(value, bool):
        raise ValueError(f"bad QoS policy value {value!r}")
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
        raise ValueError(f"bad QoS policy value {value!r}")
    text = str(value).strip().lower()
    if text not in names:
        raise ValueError(f"bad QoS policy value {value!r}")
    return text


def _duration(value: Any) -> Duration:
    if not isinstance(value, dict):
        return Duration()
    sec, nsec = int(value.get("sec", INFINITE_SEC)), int(value.get("nsec", INFINITE_NSEC))
    if (sec, nsec) in FOXY_INFINITE:
        return Duration()
    if nsec >= NS_PER_S:     # not normalized (only seen in the Foxy values above)
        sec, nsec = sec + nsec // NS_PER_S, nsec % NS_PER_S
    return Duration(sec, nsec)


def profile_from_dict(data: dict[str, Any]) -> QosProfile:
    """Parse one profile from v8 (integers) or v9 (names) YAML data."""
    return QosProfile(
        history=_policy(data.get("history", "unknown"), HISTORY),
        depth=int(data.get("depth", 0)),
        reliability=_policy(data.get("reliability", "reliable"), RELIABILITY),
        durability=_policy(data.get("durability", "volatile"), DURABILITY),
        deadline=_duration(data.get("deadline")),
        lifespan=_duration(data.get("lifespan")),
        liveliness=_policy(data.get("liveliness", "automatic"), LIVELINESS),
        liveliness_lease_duration=_duration(data.get("liveliness_lease_duration")),
        avoid_ros_namespace_conventions=bool(data.get("avoid_ros_namespace_conventions", False)),
    )


def parse_profiles(value: Any) -> list[QosProfile]:
    """Profiles from a channel's YAML string or a metadata.yaml nested list ('' → [])."""
    if isinstance(value, str):
        value = load_yaml_text(value) if value.strip() else []
    if not value:
        return []
    if not isinstance(value, list):
        raise ValueError("offered_qos_profiles is not a list")
    return [profile_from_dict(item) for item in value]


def dump_profiles(profiles: Iterable[QosProfile]) -> str:
    """The channel-metadata string rosbag2 writes (block style, no final newline, '[]' if none)."""
    return yaml.safe_dump([p.to_dict() for p in profiles], sort_keys=False).removesuffix("\n")


def _effectively_same(a: QosProfile, b: QosProfile) -> bool:
    return (a.reliability, a.durability, a.deadline, a.liveliness,
            a.liveliness_lease_duration) == (b.reliability, b.durability, b.deadline,
                                             b.liveliness, b.liveliness_lease_duration)


def adapt_request(offers: Sequence[QosProfile], depth: int = 10) -> QosProfile:
    """rosbag2's subscription QoS rule: reliable / transient_local only if every offer is."""
    reliable = not offers or all(p.reliability == "reliable" for p in offers)
    latched = bool(offers) and all(p.durability == "transient_local" for p in offers)
    return QosProfile(history="keep_last", depth=depth,
                      reliability="reliable" if reliable else "best_effort",
                      durability="transient_local" if latched else "volatile",
                      deadline=Duration(0, 0), lifespan=Duration(0, 0),
                      liveliness="system_default", liveliness_lease_duration=Duration(0, 0))


def playback_profile(offers: Sequence[QosProfile], depth: int = 10) -> QosProfile:
    """rosbag2's player rule: re-offer the recorded profile (keep_last depth) when all offers
    agree on the compatibility policies, else rosbag2's default reliable/volatile offer."""
    if offers and all(_effectively_same(offers[0], p) for p in offers):
        return replace(offers[0], history="keep_last", depth=depth)
    return QosProfile(history="keep_last", depth=depth, reliability="reliable",
                      durability="volatile", deadline=Duration(0, 0), lifespan=Duration(0, 0),
                      liveliness="system_default", liveliness_lease_duration=Duration(0, 0))

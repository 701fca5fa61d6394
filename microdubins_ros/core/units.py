"""Units and angle constants, defined once for the whole package (SI: seconds, metres, radians)."""
from __future__ import annotations

import math

#: Nanoseconds per second: ROS stamps and the simulator clock are integer nanoseconds.
NS_PER_S = 1_000_000_000
HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi


def to_ns(seconds: float) -> int:
    """Seconds → integer nanoseconds (rounded)."""
    return int(round(seconds * NS_PER_S))


def to_seconds(ns: int) -> float:
    """Integer nanoseconds → seconds."""
    return ns / NS_PER_S

"""Units and angle constants, defined once for the whole package (SI: seconds, metres, radians),
and the array types the annotations use."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: A float64 array: states, times, durations, field values [SI].
FloatArray = NDArray[np.float64]
#: An integer array: segment signs (±1), indices, integer nanosecond stamps.
IntArray = NDArray[np.integer[Any]]
#: A boolean array: masks.
BoolArray = NDArray[np.bool_]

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

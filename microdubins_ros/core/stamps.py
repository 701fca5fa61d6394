"""ROS stamps as integer nanoseconds: their range, and the planner's check of measured stamps.

A ``builtin_interfaces/Time`` holds ``sec`` as int32: a time outside [MIN_STAMP_NS,
MAX_STAMP_NS] cannot be sent, and rclpy (its field checks are off by default) would wrap it to
the other end of the range.  ``stamp_parts`` refuses such a time instead.  ``StampGuard`` is
the planner's check of each measured pose's stamp against its clock: far-off stamps (spoofed,
replayed) are refused, and a clock that went back (a restarted simulator) is noticed so that
the planner can follow it.  ROS-free.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .units import NS_PER_S

#: The latest and earliest instants a ROS stamp (int32 sec, uint32 nanosec < 1e9) can hold [ns].
MAX_STAMP_NS = (2**31 - 1) * NS_PER_S + NS_PER_S - 1
MIN_STAMP_NS = -(2**31) * NS_PER_S


def stamp_parts(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of ``t_ns``; ValueError if it does not fit a ROS stamp (never wraps)."""
    t_ns = int(t_ns)
    if not MIN_STAMP_NS <= t_ns <= MAX_STAMP_NS:
        raise ValueError(f"time {t_ns / NS_PER_S:.9f} s does not fit a ROS stamp (int32 seconds)")
    sec, nanosec = divmod(t_ns, NS_PER_S)
    return sec, nanosec


def clamp_stamp(t_ns: int) -> int:
    """``t_ns`` limited to the range a ROS stamp can hold."""
    return min(max(int(t_ns), MIN_STAMP_NS), MAX_STAMP_NS)


class Throttle:
    """At most one go per ``period`` [s] of ``clock`` (monotonic wall time); counts the rest."""

    def __init__(self, period: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = float(period)
        self._clock = clock
        self._next = -float("inf")
        self.suppressed = 0

    def ready(self) -> int | None:
        """The number of goes suppressed since the last allowed one, or None if this one is suppressed."""
        now = self._clock()
        if now < self._next:
            self.suppressed += 1
            return None
        self._next = now + self.period
        count, self.suppressed = self.suppressed, 0
        return count


@dataclass
class StampGuard:
    """Measured stamps against the node's clock: a stamp more than ``max_skew_ns`` from now (either
    way) is refused; the clock going back is reported once per jump."""

    max_skew_ns: int
    _last_now: int = field(default=0, repr=False)

    def clock_went_back(self, now_ns: int) -> int:
        """How far [ns] the clock went back since the last call (0 if it did not)."""
        back = self._last_now - now_ns if now_ns < self._last_now else 0
        self._last_now = now_ns
        return back

    def refusal(self, stamp_ns: int, now_ns: int) -> str | None:
        """Why ``stamp_ns`` is refused at ``now_ns`` (None: accepted)."""
        skew = stamp_ns - now_ns
        if abs(skew) <= self.max_skew_ns:
            return None
        where = "ahead of" if skew > 0 else "behind"
        return (f"stamp {stamp_ns / NS_PER_S:.9f} s is {abs(skew) / NS_PER_S:.3f} s {where} the clock "
                f"({now_ns / NS_PER_S:.9f} s), more than max_stamp_skew = {self.max_skew_ns / NS_PER_S:g} s")

"""Replay timing without ROS: map bag log times to monotonic wall times at a rate, and back."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

SPIN_S = 0.002     # busy-wait the last 2 ms: time.sleep alone overshoots by ~0.1-1 ms


@dataclass
class PlaybackClock:
    """Bag time ``origin_ns`` plays at wall time ``start()``; ``rate`` scales every gap."""

    origin_ns: int
    rate: float = 1.0
    now: Callable[[], float] = time.perf_counter
    _wall0: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError("rate must be > 0")

    def start(self) -> None:
        """Start (or restart, when looping) playback at the current wall time."""
        self._wall0 = self.now()

    def target(self, log_time_ns: int) -> float:
        """Wall time (same clock as ``now``) at which a message of this log time is due."""
        return self._wall0 + (log_time_ns - self.origin_ns) / 1e9 / self.rate

    def bag_time_ns(self) -> int:
        """The bag time that corresponds to now (for /clock)."""
        return self.origin_ns + int((self.now() - self._wall0) * self.rate * 1e9)


def sleep_until(deadline: float, now: Callable[[], float] = time.perf_counter,
                between: Callable[[], None] | None = None, slice_s: float = 0.01) -> None:
    """Sleep until ``deadline`` (coarse sleeps, then a short spin); ``between`` runs each slice."""
    while True:
        remaining = deadline - now()
        if remaining <= 0:
            return
        if between is not None:
            between()
            remaining = deadline - now()
        if remaining > SPIN_S:
            time.sleep(min(slice_s, remaining - SPIN_S))
        elif remaining > 0:
            while now() < deadline:
                pass
            return

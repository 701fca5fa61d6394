"""The sim clock now, extrapolated from the /clock samples a node received and the wall time since.

A node's ROS time under ``use_sim_time`` is the last /clock message its executor processed.  A
thread that holds the GIL (the planner's worker, planning for 50-500 ms) stops the executor, so
that time stands still meanwhile: at a real-time factor of 20, 100 ms of planning leaves the
planner's "now" 2 s of sim time behind the simulator's, and a plan placed from it is late before
it is sent.  This estimate adds the wall time since the newest sample at the rate the clock ran
over the last ``window`` seconds (0 while paused), so it never lags by the time the executor
stood still; for at most ``window`` seconds past the newest sample (a clock that stopped coming
is not run on).  Thread-safe; ROS-free.
"""
from __future__ import annotations

import threading
import time
from collections import deque


class ClockEstimate:
    """``sample`` each /clock message (sim ns, wall ns); ``now`` is the newest sample plus the
    wall time since it at the recent rate.  A clock that goes back (a /reset, a replayed bag)
    starts afresh."""

    def __init__(self, window: float = 1.0) -> None:
        self.window_ns = int(window * 1e9)
        self._samples: deque[tuple[int, int]] = deque()  # (wall ns, sim ns), oldest first
        self._lock = threading.Lock()

    def sample(self, sim_ns: int, wall_ns: int | None = None) -> None:
        """One /clock message's time, received at ``wall_ns`` (``time.monotonic_ns()`` if None)."""
        wall = time.monotonic_ns() if wall_ns is None else wall_ns
        with self._lock:
            if self._samples and sim_ns < self._samples[-1][1]:
                self._samples.clear()
            self._samples.append((wall, sim_ns))
            while len(self._samples) > 2 and wall - self._samples[1][0] >= self.window_ns:
                self._samples.popleft()

    def rate(self) -> float:
        """Sim seconds per wall second over the window (0 with fewer than two samples)."""
        with self._lock:
            if len(self._samples) < 2:
                return 0.0
            (w0, s0), (w1, s1) = self._samples[0], self._samples[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0

    def now(self, wall_ns: int | None = None) -> int | None:
        """The sim clock at ``wall_ns`` [ns], or None before the first sample."""
        wall = time.monotonic_ns() if wall_ns is None else wall_ns
        with self._lock:
            if not self._samples:
                return None
            w_last, s_last = self._samples[-1]
        rate = self.rate()
        return s_last + int(max(rate, 0.0) * min(max(wall - w_last, 0), self.window_ns))

    def ahead_of(self, ros_ns: int, wall_ns: int | None = None) -> int:
        """``ros_ns`` (the node's ROS time) or, when that is as old as the newest samples (the
        executor stood still since), the later estimate; a ROS time older than both newest samples
        (it went back, a /reset or a replay, before a sample after the jump came) is kept as is."""
        with self._lock:
            floor = self._samples[-2][1] if len(self._samples) >= 2 else None
        if floor is None or ros_ns < floor:
            return ros_ns
        est = self.now(wall_ns)
        return ros_ns if est is None else max(ros_ns, est)

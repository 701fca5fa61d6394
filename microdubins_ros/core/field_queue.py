"""Time-ordered field commands: the supersede rule shared by the simulator and the planner.

A command is (stamp [ns], Bz [T]).  The rule (documented in docs/ros-interface.md):

* a stamp at or before "now" (including 0) takes effect on receipt, and drops every pending
  command;
* a future stamp first drops every pending command stamped at or after it, then is queued.

So a new plan, whose first command is stamped at its start time, supersedes all commands of the
plan it preempts that have not yet taken effect, with no plan id needed.  ``supersede`` is that
rule, used by ``FieldQueue`` (the simulator's and the field driver's pending commands) and by
``FieldTimeline`` (the field over time: the planner's commands, and ``coil.LaggedField``'s
set-points).  ROS-free.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from .propagation import arc
from .units import NS_PER_S, FloatArray


def supersede(stamps: list[int], values: list[float], stamp_ns: int, bz: float) -> None:
    """The supersede rule on sorted ``stamps`` and their ``values``: drop every entry stamped at
    or after ``stamp_ns``, then append (``stamp_ns``, ``bz``)."""
    k = bisect.bisect_left(stamps, stamp_ns)
    del stamps[k:], values[k:]
    stamps.append(int(stamp_ns))
    values.append(float(bz))


@dataclass
class FieldQueue:
    """Pending future field commands, sorted by stamp."""

    stamps: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)

    def push(self, stamp_ns: int, bz: float, now_ns: int) -> bool:
        """Insert a command by the supersede rule; True if it takes effect now (stamp <= now)."""
        if stamp_ns <= now_ns:
            self.clear()
            return True
        supersede(self.stamps, self.values, stamp_ns, bz)
        return False

    def pop_due(self, t_ns: int) -> list[tuple[int, float]]:
        """Remove and return, in order, the commands stamped at or before ``t_ns``."""
        k = bisect.bisect_right(self.stamps, t_ns)
        due = list(zip(self.stamps[:k], self.values[:k], strict=True))
        del self.stamps[:k], self.values[:k]
        return due

    def clear(self) -> None:
        """Drop every pending command."""
        self.stamps.clear()
        self.values.clear()

    def __len__(self) -> int:
        return len(self.stamps)


@dataclass
class FieldTimeline:
    """The field as commanded over time (past and future), to predict robot states exactly; also
    the set-points under ``coil.LaggedField``."""

    stamps: list[int] = field(default_factory=lambda: [0])
    values: list[float] = field(default_factory=lambda: [0.0])

    def command(self, stamp_ns: int, bz: float) -> None:
        """Record a command by the same supersede rule the simulator applies."""
        supersede(self.stamps, self.values, stamp_ns, bz)

    def bz_at(self, t_ns: int) -> float:
        """Field in effect at ``t_ns`` (a command takes effect at its stamp)."""
        k = bisect.bisect_right(self.stamps, t_ns) - 1
        return self.values[k] if k >= 0 else 0.0

    def off_after(self, t_ns: int) -> bool:
        """True if the field is off at ``t_ns`` and stays off (robots stand still from then on)."""
        if self.bz_at(t_ns) != 0.0:
            return False
        k = bisect.bisect_right(self.stamps, t_ns)
        return all(v == 0.0 for v in self.values[k:])

    def segments(self, t0_ns: int, t1_ns: int) -> list[tuple[float, float]]:
        """(duration [s], Bz) pieces covering [t0, t1]."""
        if t1_ns <= t0_ns:
            return []
        k = bisect.bisect_right(self.stamps, t0_ns)
        cuts = [t0_ns] + [s for s in self.stamps[k:] if s < t1_ns] + [t1_ns]
        return [((b - a) / NS_PER_S, self.bz_at(a)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]

    def predict(self, states: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                t0_ns: int, t1_ns: int) -> FloatArray:
        """States (N, 3) at t1 from states at t0 under the commanded field (exact arcs)."""
        s = np.array(states, dtype=float)
        for dt, bz in self.segments(t0_ns, t1_ns):
            if bz != 0.0:
                s = arc(s, radius, np.asarray(charge_to_mass) * bz * dt)
        return s

    def interrupt(self, t_ns: int, keep_from_ns: int | None = None) -> None:
        """The field went off at ``t_ns`` and every command pending then was dropped (the simulator's
        /reset): the commands stamped at or after it are forgotten, but for those from
        ``keep_from_ns`` on (sent after the interruption)."""
        k = bisect.bisect_left(self.stamps, t_ns)
        kept = [(s, v) for s, v in zip(self.stamps[k:], self.values[k:], strict=True)
                if keep_from_ns is not None and s >= keep_from_ns]
        del self.stamps[k:], self.values[k:]
        self.stamps.append(int(t_ns))
        self.values.append(0.0)
        for s, v in kept:
            if s == t_ns:
                self.values[-1] = v
            else:
                self.stamps.append(s)
                self.values.append(v)

    def prune(self, before_ns: int) -> None:
        """Forget commands superseded before ``before_ns`` (keeps the one in effect then)."""
        k = bisect.bisect_right(self.stamps, before_ns) - 1
        if k > 0:
            del self.stamps[:k], self.values[:k]

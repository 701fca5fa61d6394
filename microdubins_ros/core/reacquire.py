"""Re-acquiring lost tracks from the detections no track claimed (the tracker's recovery).

A camera gives positions only, so after a loss (or a restart of the tracker) nothing says which
unclaimed detection is which robot.  A match is taken only when it is unambiguous: the best
assignment of lost tracks to unclaimed detections (squared distance to each track's predicted
position) is the only one, or the second best is at least ``ratio`` times as far; and only once
it has persisted for some frames in a row, each detection within reach of the last and of the
first (``Candidates``).  Where the field the robot moved under is not known (a restarted bridge
has not yet seen a field change), the model says "at rest": then the match must also have held,
at rest, for a settling time, so that a robot moving under an unknown field is never taken for a
track the model can predict.  ROS-free.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from .units import FloatArray


def _assignment_cost(cost: FloatArray) -> tuple[float, list[tuple[int, int]]]:
    """Least total cost of a full matching (size min(L, U)) and its pairs; inf if none exists."""
    try:
        rows, cols = linear_sum_assignment(cost)
    except ValueError:  # forbidden (inf) entries leave no full matching
        return math.inf, []
    return float(cost[rows, cols].sum()), [(int(a), int(b)) for a, b in zip(rows, cols, strict=True)]


def unambiguous_match(tracks: FloatArray, detections: FloatArray, ratio: float) -> list[tuple[int, int]] | None:
    """Pairs (track row, detection row) of the best matching of ``tracks`` (L, 2) to
    ``detections`` (U, 2) by squared distance, or None when it is ambiguous: another full
    matching has a root total squared distance less than ``ratio`` times the best's."""
    diff = np.asarray(tracks, dtype=float)[:, None, :] - np.asarray(detections, dtype=float)[None, :, :]
    cost = np.einsum("lui,lui->lu", diff, diff)
    if not np.all(np.isfinite(cost)):
        return None
    best, pairs = _assignment_cost(cost)
    second = math.inf
    for a, b in pairs:  # the second best differs from the best in at least one pair (Murty)
        forbidden = cost.copy()
        forbidden[a, b] = math.inf
        second = min(second, _assignment_cost(forbidden)[0])
    if math.isfinite(second) and math.sqrt(second) < ratio * math.sqrt(best):
        return None
    return pairs


class Candidates:
    """Per track: the detection it would be re-acquired at, since when, and for how many frames."""

    def __init__(self, n: int) -> None:
        self.position = np.full((n, 2), np.nan)
        self.stamp_ns = np.full(n, -1, dtype=np.int64)
        self.first = np.full((n, 2), np.nan)       # the run's first detection and its stamp
        self.first_ns = np.full(n, -1, dtype=np.int64)
        self.count = np.zeros(n, dtype=np.int64)
        self.ambiguous = np.zeros(n, dtype=bool)
        self.seen: tuple[int, int] = (0, 0)  # (lost tracks, unclaimed detections) of the last frame

    def stamp(self, i: int) -> int | None:
        """Stamp [ns] of track ``i``'s last candidate detection (None: none)."""
        return int(self.stamp_ns[i]) if self.count[i] > 0 else None

    def anchor(self, i: int) -> int | None:
        """Stamp [ns] of the first detection of track ``i``'s current run (None: none)."""
        return int(self.first_ns[i]) if self.count[i] > 0 else None

    def clear(self, i: int) -> None:
        """Forget track ``i``'s candidate."""
        self.count[i] = 0
        self.stamp_ns[i] = self.first_ns[i] = -1
        self.position[i] = self.first[i] = np.nan

    def observe(self, stamp_ns: int, matched: dict[int, FloatArray], reach: dict[int, tuple[float, float]],
                lost: list[int], ambiguous: bool, counts: tuple[int, int]) -> None:
        """One frame: ``matched`` track → detection (unambiguous), each within ``reach[i]`` [m]
        (from the previous candidate, from the run's first) to count on; every other track's
        candidate is forgotten."""
        lost_set = set(lost)
        for i in range(self.count.size):
            if i in matched:
                z = np.asarray(matched[i], dtype=float)
                near = self.count[i] > 0 and float(np.hypot(*(z - self.position[i]))) <= reach[i][0] \
                    and float(np.hypot(*(z - self.first[i]))) <= reach[i][1]
                if near:
                    self.count[i] += 1
                else:
                    self.count[i], self.first[i], self.first_ns[i] = 1, z, stamp_ns
                self.position[i], self.stamp_ns[i] = z, stamp_ns
            else:
                self.clear(i)
            self.ambiguous[i] = ambiguous and i in lost_set
        self.seen = counts

    def ready(self, frames: int, field_known_ns: int | None, now_ns: int, settle_ns: int) -> list[int]:
        """Tracks whose candidate persisted at least ``frames`` frames, and, unless the field was
        known (``field_known_ns``) when its run began, for ``settle_ns`` at rest."""
        out = []
        for i in np.flatnonzero(self.count >= frames):
            known = field_known_ns is not None and self.first_ns[i] >= field_known_ns
            if known or now_ns - int(self.first_ns[i]) >= settle_ns:
                out.append(int(i))
        return out

    def note(self, i: int, frames: int) -> str:
        """Why lost track ``i`` is not re-acquired yet (one phrase, for the diagnostics)."""
        lost, free = self.seen
        if self.ambiguous[i]:
            return (f"ambiguous: {lost} lost track(s) and {free} unclaimed detection(s) match without a clear "
                    "best; it stays lost")
        if self.count[i] > 0:
            return (f"re-acquiring: an unclaimed detection matched for {int(self.count[i])} frame(s) (needs "
                    f"{frames}; at rest for track_timeout while the field in effect is unknown)")
        return "no unclaimed detection to re-acquire from"

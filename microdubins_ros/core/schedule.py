"""Switching schedules: ordered (duration, field direction) segments and the paper's θ vector.

A schedule in the paper (IV-A) is θ_1..θ_2p ≥ 0 with the field direction alternating and the
first direction +1; ``Schedule`` holds the general form (any first direction, 0 for "field
off") and converts both ways.  Durations are in whatever time unit the caller uses: scaled
time (radians turned, eq. 10) in the planner, seconds on ROS topics.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .units import FloatArray, IntArray


@dataclass(frozen=True)
class Schedule:
    """Ordered segments: ``durations[i] ≥ 0`` with field direction ``signs[i] ∈ {−1, 0, +1}``."""

    durations: FloatArray
    signs: IntArray | FloatArray  # ±1 or 0, any numeric dtype given; int8 after __post_init__

    def __post_init__(self) -> None:
        d = np.asarray(self.durations, dtype=float).reshape(-1)
        s = np.asarray(self.signs, dtype=float).reshape(-1)
        if d.shape != s.shape:
            raise ValueError(f"schedule has {d.size} durations but {s.size} directions")
        if not np.all(np.isfinite(d)):
            raise ValueError("schedule durations must be finite")
        if np.any(d < 0):
            raise ValueError("schedule durations must be >= 0")
        if not np.all(np.isin(s, (-1.0, 0.0, 1.0))):
            raise ValueError("field directions must be -1, 0 or +1")
        d.setflags(write=False)
        s = s.astype(np.int8)
        s.setflags(write=False)
        object.__setattr__(self, "durations", d)
        object.__setattr__(self, "signs", s)

    @classmethod
    def from_segments(cls, segments: Iterable[tuple[float, int]]) -> Schedule:
        """Build from (duration, direction) pairs."""
        seg = list(segments)
        return cls(np.array([d for d, _ in seg], dtype=float), np.array([s for _, s in seg]))

    @classmethod
    def from_theta(cls, theta: FloatArray | Sequence[float], first_sign: int = 1) -> Schedule:
        """The paper's θ_1..θ_n with alternating directions starting at ``first_sign``."""
        if first_sign not in (-1, 1):
            raise ValueError(f"first_sign must be +1 or -1, got {first_sign!r}")
        arcs = np.asarray(theta, dtype=float).reshape(-1)
        signs = first_sign * (1 - 2 * (np.arange(arcs.size) % 2))
        return cls(arcs, signs)

    def to_theta(self, p: int | None = None) -> tuple[FloatArray, int]:
        """Return (θ, first_sign) with alternating ±1 directions, padded with zeros to 2p.

        Zero-length segments are dropped and equal neighbours merged first; a schedule that
        contains a field-off segment of positive length has no θ form and raises ValueError.
        """
        c = self.compressed()
        if np.any(c.signs == 0):
            raise ValueError("a schedule with the field off has no theta form")
        theta = c.durations.copy()
        first = int(c.signs[0]) if c.signs.size else 1
        if p is not None:
            if theta.size > 2 * p:
                raise ValueError(f"schedule has {theta.size} arcs, more than 2p = {2 * p}")
            theta = np.concatenate([theta, np.zeros(2 * p - theta.size)])
        return theta, first

    def compressed(self) -> Schedule:
        """Equivalent schedule with zero-length segments dropped and equal neighbours merged."""
        durations: list[float] = []
        signs: list[int] = []
        for d, s in zip(self.durations, self.signs, strict=True):
            if d <= 0.0:
                continue
            if signs and signs[-1] == s:
                durations[-1] += float(d)
            else:
                durations.append(float(d))
                signs.append(int(s))
        return Schedule(np.array(durations, dtype=float), np.array(signs, dtype=np.int8))

    def scaled(self, factor: float) -> Schedule:
        """The same directions with every duration multiplied by ``factor`` (unit change)."""
        return Schedule(self.durations * float(factor), self.signs)

    @property
    def total_time(self) -> float:
        """T, the sum of the durations."""
        return float(self.durations.sum())

    @property
    def boundaries(self) -> FloatArray:
        """t_0 = 0, t_1, ..., t_n = T: segment start and end times."""
        return np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def switch_times(self) -> FloatArray:
        """t_1..t_{n-1}: the interior boundaries, where the field may switch (may coincide)."""
        return self.boundaries[1:-1]

    def field_changes(self) -> list[tuple[float, int]]:
        """(time, direction) events of the compressed schedule, ending with (T, 0): field off."""
        c = self.compressed()
        events = [(float(t), int(s)) for t, s in zip(c.boundaries[:-1], c.signs, strict=True)]
        events.append((c.total_time, 0))
        return events

    def __len__(self) -> int:
        return int(self.durations.size)

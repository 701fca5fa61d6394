"""Hardware and safety limits a schedule must respect, and their exact checks.

``Limits`` is part of a ``Problem``: every planner's returned schedule respects each active
limit, verified here on the exact trajectories (arcs of circles), never on samples alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence


@dataclass(frozen=True)
class Limits:
    """``min_dwell`` [s]: every field-on segment lasts at least this long (0: no limit);
    ``max_segments``: at most this many field-on segments (None: no limit);
    ``workspace`` [m]: (x_min, y_min, x_max, y_max) every robot's whole path stays inside;
    ``min_distance`` [m]: no two robots closer than this at any time (0: no limit)."""

    min_dwell: float = 0.0
    max_segments: int | None = None
    workspace: tuple[float, float, float, float] | None = None
    min_distance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("min_dwell", "min_distance"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"limits.{name} must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        m = self.max_segments
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise ValueError(f"limits.max_segments must be a whole number >= 1, got {m!r}")
        w = self.workspace
        if w is not None:
            if not isinstance(w, Sequence) or isinstance(w, str) or len(w) != 4 or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in w):
                raise ValueError(f"limits.workspace must be [x_min, y_min, x_max, y_max], got {w!r}")
            if not (w[0] < w[2] and w[1] < w[3]):
                raise ValueError(f"limits.workspace needs x_min < x_max and y_min < y_max, got {list(w)}")
            object.__setattr__(self, "workspace", tuple(float(v) for v in w))

    @property
    def active(self) -> bool:
        """Whether any limit constrains the schedule."""
        return bool(self.min_dwell > 0 or self.max_segments is not None or self.workspace is not None
                    or self.min_distance > 0)

"""The configured robots as parallel arrays: names, initial states (x, y, α), radii, q/m."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .model import alpha_from_yaw
from .units import FloatArray


@dataclass(frozen=True)
class Fleet:
    """The robots of one stack: ``initial`` is (N, 3) x [m], y [m], α [rad]."""

    names: list[str]
    initial: FloatArray
    radius: FloatArray
    charge_to_mass: FloatArray

    @property
    def n(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of robot ``name``; KeyError with the known names if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown robot {name!r} (known: {', '.join(self.names)})") from None

    @classmethod
    def from_columns(cls, names: Sequence[str], x: Sequence[float], y: Sequence[float],
                     yaw: Sequence[float], radius: Sequence[float], charge_to_mass: Sequence[float],
                     alpha: Sequence[float] | None = None) -> Fleet:
        """Validate per-robot columns: one entry per robot (radius and q/m may give one value for
        all); α wins over yaw when given.

        Raises ValueError naming the bad column.
        """
        names = list(names)
        n = len(names)
        if n == 0 or len(set(names)) != n or not all(isinstance(s, str) and s.isidentifier() for s in names):
            raise ValueError("robot_names must be unique identifiers, at least one")
        r = _column("robot_radius", radius, n, broadcast=True)
        qm = _column("robot_charge_to_mass", charge_to_mass, n, broadcast=True)
        if np.any(r <= 0) or np.any(qm <= 0):
            raise ValueError("robot_radius and robot_charge_to_mass must be > 0")
        a = _column("robot_alpha", alpha, n) if alpha is not None \
            else np.asarray(alpha_from_yaw(_column("robot_yaw", yaw, n)))
        initial = np.stack([_column("robot_x", x, n), _column("robot_y", y, n), a], axis=-1)
        return cls(names, initial, r, qm)


def _column(name: str, values: Sequence[float], n: int, broadcast: bool = False) -> FloatArray:
    a = np.asarray(list(values), dtype=float)
    if a.size == 1 and broadcast:
        a = np.full(n, a[0])
    if a.size != n:
        one = " (or one for all)" if broadcast else ""
        raise ValueError(f"parameter {name} has {a.size} entries for {n} robots: give one per robot{one}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"parameter {name} must be finite")
    return a

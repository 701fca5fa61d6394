"""What a planner is asked: robots, their start states and targets under one field; and how.

A ``Problem`` is the same for every planner: ``starts`` (N, 3) in the paper's (x, y, α),
per-robot radius R and q/m, the field magnitude |B|, and ``goals`` (N, 2) when each robot has a
target point (None for a rendezvous; in a fleet problem a row of NaN marks a free robot, one
without a target), the ``Limits`` every schedule must respect, and each robot's ``body_radius``
[m] (its disc must keep clear of the arena and inside the workspace; 0: a point).  ``Options`` holds the
switch budget and solver settings.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..model import RobotParams, RobotState
from ..units import BoolArray, FloatArray
from .limits import Limits

KINDS = ("goal", "rendezvous", "fleet")


def check_p(p: int | str, name: str = "p") -> int | str:
    """A switch budget: a whole number >= 1, or "auto"; ValueError otherwise."""
    if isinstance(p, str):
        if p.strip().lower() == "auto":
            return "auto"
        try:
            p = int(p)
        except ValueError:
            raise ValueError(f"{name} must be a whole number >= 1 or 'auto', got {p!r}") from None
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 1:
        raise ValueError(f"{name} must be a whole number >= 1 or 'auto', got {p!r}")
    return int(p)


@dataclass(frozen=True)
class Options:
    """Switch budget p (at most 2p − 1 switches, or "auto": the smallest p that reaches the
    target, raised while T improves by more than ``p_tol`` up to ``p_max``), first direction
    freedom, and the random starts of local solvers."""

    p: int | str = "auto"
    p_max: int = 12
    p_tol: float = 1e-3
    free_first: bool = False
    starts: int = 10
    seed: int = 0
    time_limit: float = 10.0  # s, for planners that certify a bound (fleet)

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", check_p(self.p))
        p_max = check_p(self.p_max, "p_max")
        if p_max == "auto":
            raise ValueError("p_max must be a whole number >= 1")
        object.__setattr__(self, "p_max", p_max)
        t = self.time_limit
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
            raise ValueError(f"time_limit must be a finite number of seconds > 0, got {t!r}")


@dataclass(frozen=True)
class Problem:
    """Robots under one shared field: start states, parameters and (optional) target points."""

    kind: str
    starts: FloatArray
    radius: FloatArray
    charge_to_mass: FloatArray
    field_magnitude: float = 1.0
    goals: FloatArray | None = None
    limits: Limits = field(default_factory=Limits)
    body_radius: FloatArray | float = 0.0  # per robot [m]: its disc keeps clear of the arena (0: a point)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"problem kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        s = np.array(self.starts, dtype=float).reshape(-1, 3)
        n = s.shape[0]
        r = np.broadcast_to(np.asarray(self.radius, dtype=float), (n,)).copy()
        qm = np.broadcast_to(np.asarray(self.charge_to_mass, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(s)):
            raise ValueError("start states must be finite")
        if not (np.all(np.isfinite(r)) and np.all(r > 0)):
            raise ValueError("radius must be > 0")
        if not (np.all(np.isfinite(qm)) and np.all(qm > 0)):
            raise ValueError("charge_to_mass must be > 0")
        b = float(self.field_magnitude)
        if not (np.isfinite(b) and b > 0):
            raise ValueError(f"field magnitude must be > 0, got {b:g}")
        object.__setattr__(self, "starts", s)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "charge_to_mass", qm)
        object.__setattr__(self, "field_magnitude", b)
        if self.goals is not None:
            g = np.array(self.goals, dtype=float).reshape(-1, 2)
            if g.shape[0] != n:
                raise ValueError(f"{n} robots but {g.shape[0]} goals")
            free = np.all(np.isnan(g), axis=1)
            if not np.all(np.isfinite(g[~free])) or (self.kind != "fleet" and np.any(free)):
                raise ValueError("goals must be finite"
                                 + (" (or NaN, NaN for a free robot)" if self.kind == "fleet" else ""))
            if np.all(free):
                raise ValueError("at least one robot needs a target")
            object.__setattr__(self, "goals", g)
        try:
            body = np.broadcast_to(np.asarray(self.body_radius, dtype=float), (n,)).copy()
        except (TypeError, ValueError):
            raise ValueError(f"body_radius must be one number or one per robot ({n}), "
                             f"got {self.body_radius!r}") from None
        if not (np.all(np.isfinite(body)) and np.all(body >= 0)):
            raise ValueError("body_radius must be finite and >= 0")
        object.__setattr__(self, "body_radius", body)
        if not isinstance(self.limits, Limits):
            raise ValueError(f"limits must be a Limits, got {type(self.limits).__name__}")

    @property
    def n(self) -> int:
        return int(self.starts.shape[0])

    @property
    def targeted(self) -> BoolArray:
        """(N,) bool: which robots have a target (all False without goals)."""
        if self.goals is None:
            return np.zeros(self.n, dtype=bool)
        return ~np.isnan(self.goals[:, 0])

    @property
    def omega(self) -> FloatArray:
        """Each robot's turn rate |u| = (q/m)|B| [rad/s]."""
        return self.charge_to_mass * self.field_magnitude

    def robot(self, j: int) -> RobotParams:
        return RobotParams(float(self.radius[j]), float(self.charge_to_mass[j]))

    def state(self, j: int) -> RobotState:
        return RobotState(*map(float, self.starts[j]))

    @classmethod
    def of_robots(cls, kind: str, starts: Sequence[RobotState], robots: Sequence[RobotParams],
                  field_magnitude: float = 1.0, goals: FloatArray | None = None,
                  limits: Limits | None = None, body_radius: FloatArray | float = 0.0) -> Problem:
        """From model objects (one RobotParams per start)."""
        return cls(kind, np.array([[s.x, s.y, s.alpha] for s in starts]),
                   np.array([r.radius for r in robots]), np.array([r.charge_to_mass for r in robots]),
                   field_magnitude, goals, limits or Limits(), body_radius)

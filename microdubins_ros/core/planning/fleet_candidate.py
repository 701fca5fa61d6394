"""A fleet schedule candidate and the exact terminal constraints every fleet step fits it to.

Shared by the LP walks (``fleet_walks``), the few-arc multistart (``fleet_few_arcs``) and the
orchestration (``fleet_plan``); ``breach`` measures how far a candidate breaks a path limit.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from ..schedule import Schedule
from ..time_scaling import end_points_and_jacobian
from ..units import FloatArray
from .path_constraints import PathConstraint
from .problem import Problem

#: ``fleet_walks.repair`` leaves candidates that break a path limit by more than this (``breach``);
#: ``fleet_few_arcs.free_arcs`` gives mending them less time.  ``breach`` samples each arc this often.
DEEP_BREACH = 0.5
BREACH_SAMPLES = 8


def merge_steps(steps: FloatArray) -> tuple[FloatArray, int]:
    """(θ, first sign): ψ steps merged into alternating-direction segments."""
    return Schedule(np.abs(steps), np.sign(steps)).compressed().to_theta()


@dataclass(frozen=True)
class Candidate:
    """A polished schedule: durations [s] with alternating signs from ``first``; T [s]."""

    theta: FloatArray
    first: int
    T: float

    @property
    def schedule(self) -> Schedule:
        """The durations as a compressed ``Schedule`` [s]."""
        return Schedule.from_theta(cast("Sequence[float]", self.theta), self.first).compressed()


class TerminalConstraint:
    """End positions of the targeted robots minus their targets, and the Jacobian, for the
    durations θ of one alternating sign pattern (cached: SLSQP asks twice per point)."""

    def __init__(self, problem: Problem, n: int, first: int) -> None:
        t = problem.targeted
        assert problem.goals is not None  # a fleet problem (``fleet_plan.supports``)
        self.signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
        self.starts, self.radius, self.omega = problem.starts[t], problem.radius[t], problem.omega[t]
        self.goals = problem.goals[t]
        self.tol = 1e-10 * float(self.radius.min())
        self._key: bytes | None = None
        self._val: FloatArray = np.zeros(0)
        self._jac: FloatArray = np.zeros((0, n))

    def __call__(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(residuals (2M,) [m], Jacobian (2M, n)) at durations ``x`` [s]."""
        if self._key != x.tobytes():
            end, jac = end_points_and_jacobian(x, self.signs, self.starts, self.radius, self.omega)
            self._key, self._val, self._jac = x.tobytes(), (end - self.goals).reshape(-1), jac.reshape(-1, x.size)
        return self._val, self._jac

    def residual(self, x: FloatArray) -> float:
        """Largest distance of a targeted robot from its target, in metres."""
        return float(np.max(np.hypot(*self(x)[0].reshape(-1, 2).T)))


def breach(problem: Problem, cand: Candidate) -> float:
    """How far ``cand`` breaks the workspace or distance limit at sampled points (in radii, or
    in shares of the distance; 0 if it does not there)."""
    path = PathConstraint(problem, cand.theta.size, cand.first, BREACH_SAMPLES)
    return max(0.0, -float(np.min(path(cand.theta)[0], initial=0.0)))


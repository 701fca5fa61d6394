"""The one result type of every planner: the schedule in seconds, T, bound and gap, end states.

Shaped like ``scipy.optimize.OptimizeResult`` (``success``, ``message``, ``nit``); ``to_dict()``
is what the CLI prints with ``--json`` and what the planner node reports.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..propagation import propagate
from ..schedule import Schedule
from ..units import FloatArray, IntArray
from .problem import Problem

#: Relative terminal residual (of max(1, R)) below which a plan counts as reaching its target.
RESIDUAL_TOL = 1e-8


@dataclass
class PlanResult:
    """A switching schedule for a ``Problem`` and how good it is.

    ``T``, ``durations``, ``switch_times`` and ``lower_bound`` are seconds; ``theta`` is the
    paper's θ_1..θ_2p in scaled time (radians turned by the first robot) with directions
    alternating from ``first_sign``.  ``final_states`` (N, 3) are every robot's (x, y, α) at T.
    """

    kind: str
    method: str
    success: bool
    message: str
    T: float
    schedule: Schedule
    p: int
    theta: FloatArray
    first_sign: int
    residual: float
    lower_bound: float
    final_states: FloatArray
    bound_kind: str = "dubins"
    solve_time: float = 0.0
    nit: int = 0
    min_p: int | None = None
    starts: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    goals: FloatArray | None = None
    meeting_point: tuple[float, float] | None = None
    fixed_first_T: float | None = None
    schedule_time: float | None = None  # s until the schedule was found, when a certificate follows

    @property
    def durations(self) -> FloatArray:
        """Segment durations [s], one per θ_i."""
        return self.schedule.durations

    @property
    def signs(self) -> IntArray | FloatArray:
        """Field direction of each segment (+1 CCW, −1 CW)."""
        return self.schedule.signs

    @property
    def switch_times(self) -> FloatArray:
        """t_1..t_{2p−1} [s] (coinciding where some θ_i = 0)."""
        return self.schedule.switch_times

    @property
    def gap(self) -> float:
        """T / lower bound − 1: how far the schedule is above the bound (nan without one)."""
        b = self.lower_bound
        return self.T / b - 1.0 if b > 0 and math.isfinite(b) else math.nan

    @property
    def dubins_bound(self) -> float:
        """The lower bound when it is the shortest Dubins path (single robot, rendezvous)."""
        return self.lower_bound if self.bound_kind == "dubins" else math.nan

    @property
    def start(self) -> tuple[float, float, float]:
        """The first robot's start (x, y, α)."""
        x, y, alpha = self.starts[0]
        return float(x), float(y), float(alpha)

    @property
    def goal(self) -> tuple[float, float] | None:
        """The first robot's goal, if it has one."""
        return None if self.goals is None else (float(self.goals[0, 0]), float(self.goals[0, 1]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (floats, lists); keys absent when they do not apply."""
        d = {
            "kind": self.kind, "method": self.method, "success": self.success, "message": self.message,
            "p": self.p, "T": self.T, "theta": self.theta.tolist(), "first_sign": self.first_sign,
            "durations": self.durations.tolist(), "signs": self.signs.astype(int).tolist(),
            "switch_times": self.switch_times.tolist(), "residual": self.residual,
            "lower_bound": self.lower_bound, "bound_kind": self.bound_kind, "gap": self.gap,
            "min_p": self.min_p, "nit": self.nit, "solve_time": self.solve_time,
            "start": list(self.start), "final_states": self.final_states.tolist(),
        }
        if self.bound_kind == "dubins":
            d["dubins_bound"] = self.lower_bound
        if self.goals is not None and (goal := self.goal) is not None:
            d["goal"] = list(goal) if self.goals.shape[0] == 1 else self.goals.tolist()
        if self.meeting_point is not None:
            d["meeting_point"] = list(self.meeting_point)
        if self.fixed_first_T is not None:
            d["fixed_first_T"] = self.fixed_first_T
        if self.schedule_time is not None:
            d["schedule_time"] = self.schedule_time
        return d


def end_residual(problem: Problem, final_states: FloatArray) -> float:
    """Largest distance to a target (free robots have none), or to the first robot for a meeting [m]."""
    end = final_states[:, :2]
    if problem.goals is not None:
        t = problem.targeted
        return float(np.max(np.hypot(*(end[t] - problem.goals[t]).T)))
    return float(np.max(np.hypot(*(end - end[0]).T)))


def finished(problem: Problem, method: str, schedule: Schedule, theta: FloatArray, first_sign: int,
             p: int, message: str, lower_bound: float, t0: float, **extra: Any) -> PlanResult:
    """A result for ``schedule`` [s]: every robot propagated exactly, residual checked."""
    end = propagate(problem.starts, problem.radius, problem.charge_to_mass, schedule.durations,
                    schedule.signs.astype(float) * problem.field_magnitude)
    residual = end_residual(problem, end)
    ok = residual <= RESIDUAL_TOL * max(1.0, float(problem.radius.max()))
    meeting = None
    if problem.goals is None:
        m = end[:, :2].mean(axis=0)
        meeting = (float(m[0]), float(m[1]))
    return PlanResult(problem.kind, method, ok, message if ok else f"{message}; terminal residual {residual:.3g} m",
                      schedule.total_time, schedule, p, np.asarray(theta, dtype=float), first_sign, residual,
                      lower_bound, end, solve_time=time.perf_counter() - t0, starts=problem.starts,
                      goals=problem.goals, meeting_point=meeting, **extra)


def failed(problem: Problem, method: str, p: int, message: str, lower_bound: float, t0: float,
           **extra: Any) -> PlanResult:
    """A result saying why no schedule was found (T = nan, empty schedule)."""
    return PlanResult(problem.kind, method, False, message, math.nan, Schedule(np.zeros(0), np.zeros(0)), p,
                      np.full(2 * p, np.nan), 1, math.inf, lower_bound, problem.starts.copy(),
                      solve_time=time.perf_counter() - t0, starts=problem.starts, goals=problem.goals, **extra)

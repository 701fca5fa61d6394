"""Minimum-time switching schedule for one robot to a point (paper IV-A): the Python entry point.

``plan_min_time`` validates its arguments, builds a ``Problem`` (``point_problem``) and dispatches
through the planner registry: ``method="exact"`` (default) is the closed-form global optimum for
each p (``point_exact``), ``method="sqp"`` the paper's time-scaled SLSQP from random starts
(``point_sqp``).  Both are exported from ``microdubins_ros.core.planning`` (``core.planner``, their
old home, is a deprecated alias).  Times in the result are seconds for the given robot and field; θ is
kept in the paper's scaled units (radians turned, eq. 10).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..model import RobotParams, RobotState, finite, positive
from .point_exact import smallest_p
from .problem import Options, Problem
from .registry import solve
from .result import PlanResult


def point_problem(start: RobotState | Sequence[float], goal: Sequence[float], robot: RobotParams,
                  field_magnitude: float) -> Problem:
    """The one-robot ``Problem``; ValueError naming the bad argument."""
    if not isinstance(start, RobotState):
        vals = list(start)
        if len(vals) != 3:
            raise ValueError(f"start must be (x, y, alpha), got {len(vals)} values")
        start = RobotState(finite("start x", vals[0]), finite("start y", vals[1]), finite("start alpha", vals[2]))
    g = list(goal)
    if len(g) != 2:
        raise ValueError(f"goal must be (x, y), got {len(g)} values")
    gx, gy = finite("goal x", g[0]), finite("goal y", g[1])
    if not isinstance(robot, RobotParams):
        raise ValueError("robot must be a RobotParams")
    positive("field magnitude", field_magnitude)
    if math.hypot(gx - start.x, gy - start.y) <= 1e-9 * robot.radius:
        raise ValueError("goal coincides with the start")
    return Problem.of_robots("goal", [start], [robot], field_magnitude, np.array([[gx, gy]]))


def plan_min_time(start: RobotState | Sequence[float], goal: Sequence[float],
                  robot: RobotParams = RobotParams(), p: int | str = "auto", *,  # noqa: B008 (frozen)
                  field_magnitude: float = 1.0, free_first: bool = False, p_max: int = 12,
                  p_tol: float = 1e-3, method: str = "exact", starts: int = 10,
                  seed: int = 0) -> PlanResult:
    """Minimum-time switching schedule taking ``robot`` from ``start`` to the point ``goal``.

    Args:
        start: (x [m], y [m], α [rad]) in the paper's convention (``RobotState.from_yaw`` for yaw).
        goal: (x, y) [m].
        p: switch budget (at most 2p − 1 switches), or ``"auto"``: the smallest p that reaches
            the goal, raised while T improves by more than ``p_tol`` (relative) up to ``p_max``.
        free_first: let the first field direction be −1 as well (the paper fixes +1).
        method: ``"exact"`` (closed form, global) or ``"sqp"`` (time-scaled SLSQP, ``starts``
            random starts seeded with ``seed``).

    Raises:
        ValueError: non-finite or malformed input, R ≤ 0, p < 1, goal on the start.
    """
    problem = point_problem(start, goal, robot, field_magnitude)
    options = Options(p, p_max, p_tol, free_first, starts, seed)
    return solve(problem, method, options)


__all__ = ["PlanResult", "plan_min_time", "point_problem", "smallest_p"]

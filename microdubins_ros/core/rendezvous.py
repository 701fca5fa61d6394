"""Multi-robot cooperation (paper III-B, IV-B): robots under one field meet in minimum time.

``plan_rendezvous`` dispatches through the planner registry: robots with one q/m are solved
exactly by reduction to a point problem (``planning.meeting_exact``), robots with different
q/m by the paper's time-scaled SLSQP from many starts (``planning.meeting_sqp``, a local
method, as the message says).  The meeting geometry of eq. (12) is here too.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from .model import RobotParams, RobotState, finite, positive
from .planning import Options, PlanResult, Problem, solve
from .planning.meeting_exact import common_displacement


def plan_rendezvous(starts: Sequence[RobotState], robots: Sequence[RobotParams] | RobotParams = RobotParams(),  # noqa: B008 (frozen)
                    p: int | str = "auto", *, field_magnitude: float = 1.0, free_first: bool = False,
                    p_max: int = 12, p_tol: float = 1e-3, method: str = "auto",
                    multistarts: int = 20, seed: int = 0) -> PlanResult:
    """Minimum-time schedule after which all robots are at one point (eq. 18 for N robots).

    ``method``: "auto" (exact for one q/m, SLSQP otherwise), "exact" or "sqp".

    Raises:
        ValueError: bad input, fewer than two robots, or robots that can never meet.
    """
    starts = [s if isinstance(s, RobotState) else RobotState(*map(float, s)) for s in starts]
    if len(starts) < 2:
        raise ValueError("rendezvous needs at least two robots")
    robots = [robots] * len(starts) if isinstance(robots, RobotParams) else list(robots)
    if len(robots) != len(starts):
        raise ValueError(f"{len(starts)} start states but {len(robots)} robot parameter sets")
    positive("field magnitude", field_magnitude)
    problem = Problem.of_robots("rendezvous", starts, robots, field_magnitude)
    return solve(problem, method, Options(p, p_max, p_tol, free_first, multistarts, seed))


def meeting_angle(h: float, half_distance: float) -> float:
    """β of eq. (12): β = π − 2 arctan(h / |P2 PM|), for a meeting point D at distance h from PM.

    h is the distance of D from the midpoint PM of P1P2 along the mid-perpendicular; β is the
    angle between l_{P1P2} and the second tangent from P2 to the circle about D through PM.
    """
    h = finite("h", h)
    half = positive("half distance", half_distance)
    return math.pi - 2.0 * math.atan(h / half)


def meeting_point_on_bisector(p1: Sequence[float], p2: Sequence[float], h: float) -> tuple[float, float]:
    """The point D on the mid-perpendicular of P1P2 at signed distance h from the midpoint."""
    x1, y1, x2, y2 = map(float, (*p1, *p2))
    L = math.hypot(x2 - x1, y2 - y1)
    if L == 0.0:
        raise ValueError("P1 and P2 coincide")
    nx, ny = -(y2 - y1) / L, (x2 - x1) / L
    return (0.5 * (x1 + x2) + h * nx, 0.5 * (y1 + y2) + h * ny)


__all__ = ["plan_rendezvous", "meeting_angle", "meeting_point_on_bisector", "common_displacement"]

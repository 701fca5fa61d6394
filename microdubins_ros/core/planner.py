"""Minimum-time switching schedules for one robot (paper IV-A): the public planner API.

``plan_min_time`` returns the global optimum for a switch budget p (at most 2p − 1 switches):
by default from the closed-form candidates of ``min_time_exact`` (exact and fast), or with
``method="sqp"`` from the paper's time-scaled SLSQP formulation (``time_scaling``) run from
random starts.  Times in the result are seconds for the given robot and field; θ is kept in
the paper's scaled units (radians turned, eq. 10).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .dubins import dubins_point_bound
from .min_time_exact import best_candidate, max_arcs_after_first, start_centre
from .model import RobotParams, RobotState, finite, positive
from .propagation import propagate
from .schedule import Schedule
from .time_scaling import TWO_PI, multistart, random_seeds, single_robot_constraint

METHODS = ("exact", "sqp")


class ScheduleSummary:
    """Views shared by the planners' results (which hold ``T``, ``schedule``, ``dubins_bound``)."""

    T: float
    schedule: Schedule
    dubins_bound: float

    @property
    def durations(self) -> np.ndarray:
        """Segment durations [s], one per θ_i."""
        return self.schedule.durations

    @property
    def switch_times(self) -> np.ndarray:
        """t_1..t_{2p−1} [s] (coinciding where some θ_i = 0)."""
        return self.schedule.switch_times

    @property
    def gap(self) -> float:
        """T / Dubins bound − 1: how far the switched optimum is above the unconstrained one."""
        return self.T / self.dubins_bound - 1.0 if self.dubins_bound > 0 else math.nan


@dataclass
class PlanResult(ScheduleSummary):
    """A minimum-time schedule, in the shape of ``scipy.optimize.OptimizeResult``.

    ``T``, ``durations``, ``switch_times`` and ``dubins_bound`` are in seconds; ``theta`` is the
    paper's θ_1..θ_2p (scaled time) with directions alternating from ``first_sign``.
    """

    success: bool
    message: str
    p: int
    T: float
    theta: np.ndarray
    first_sign: int
    schedule: Schedule
    residual: float
    dubins_bound: float
    min_p: int | None
    method: str
    nit: int = 0
    solve_time: float = 0.0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    goal: tuple[float, float] = (0.0, 0.0)
    fixed_first_T: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary (floats, lists)."""
        d = {
            "success": self.success, "message": self.message, "p": self.p, "T": self.T,
            "theta": self.theta.tolist(), "first_sign": self.first_sign,
            "durations": self.durations.tolist(),
            "signs": self.schedule.signs.astype(int).tolist(),
            "switch_times": self.switch_times.tolist(), "residual": self.residual,
            "dubins_bound": self.dubins_bound, "gap": self.gap, "min_p": self.min_p,
            "method": self.method, "nit": self.nit, "solve_time": self.solve_time,
            "start": list(self.start), "goal": list(self.goal),
        }
        if self.fixed_first_T is not None:
            d["fixed_first_T"] = self.fixed_first_T
        return d


def _check_p(p: int | str, name: str = "p") -> int | str:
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


def smallest_p(x0: float, y0: float, alpha0: float, gx: float, gy: float,
               free_first: bool = False) -> int:
    """Smallest p whose 2p arcs reach the goal (unit radius): from the ring R ≤ |G − C1| ≤ (2k+1)R."""
    best = math.inf
    for s in (1, -1):
        cx, cy = start_centre(x0, y0, alpha0, s)
        d = math.hypot(gx - cx, gy - cy)
        if d < 1.0 - 1e-12:
            continue
        k = max(1, math.ceil((d - 1.0) / 2.0 - 1e-12))
        extra = 1 if (s == 1 or free_first) else 2  # arcs besides the k: the first (and θ_1 = 0)
        best = min(best, math.ceil((k + extra) / 2))
    return int(best)


def _normalise(start: RobotState | Sequence[float], goal: Sequence[float],
               robot: RobotParams, field_magnitude: float) -> tuple[RobotState, tuple[float, float], float]:
    if not isinstance(start, RobotState):
        vals = list(start)
        if len(vals) != 3:
            raise ValueError(f"start must be (x, y, alpha), got {len(vals)} values")
        start = RobotState(finite("start x", vals[0]), finite("start y", vals[1]),
                           finite("start alpha", vals[2]))
    g = list(goal)
    if len(g) != 2:
        raise ValueError(f"goal must be (x, y), got {len(g)} values")
    gx, gy = finite("goal x", g[0]), finite("goal y", g[1])
    if not isinstance(robot, RobotParams):
        raise ValueError("robot must be a RobotParams")
    omega = robot.angular_rate(positive("field magnitude", field_magnitude))
    if math.hypot(gx - start.x, gy - start.y) <= 1e-9 * robot.radius:
        raise ValueError("goal coincides with the start")
    return start, (gx, gy), omega


def plan_min_time(start: RobotState | Sequence[float], goal: Sequence[float],
                  robot: RobotParams = RobotParams(), p: int | str = "auto", *,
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
    t_start = time.perf_counter()
    start, (gx, gy), omega = _normalise(start, goal, robot, field_magnitude)
    p = _check_p(p)
    p_max = _check_p(p_max, "p_max")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    R = robot.radius
    x0, y0, a0, ux, uy = start.x / R, start.y / R, start.alpha, gx / R, gy / R
    need = smallest_p(x0, y0, a0, ux, uy, free_first)

    def solve(pp: int) -> tuple[np.ndarray, int, int, str, float]:
        """(θ padded to 2pp, first sign, nit, message, T) in scaled units; T = nan if unreachable."""
        if method == "exact":
            c = best_candidate(x0, y0, a0, ux, uy, pp, free_first)
            if c is None:
                return np.full(2 * pp, np.nan), 1, 0, "unreachable", math.nan
            th = c.theta()
            first = c.first_sign
            if c.first_sign == -1 and not free_first:
                th, first = np.concatenate([[0.0], th]), 1
            return np.concatenate([th, np.zeros(2 * pp - th.size)]), first, 0, "closed form", c.T
        best = None
        for first in ((1, -1) if free_first else (1,)):
            signs = first * (1.0 - 2.0 * (np.arange(2 * pp) % 2))
            con = single_robot_constraint(x0, y0, a0, ux, uy, signs)
            out = multistart(con, 2 * pp, random_seeds(2 * pp, starts, np.random.default_rng(seed)), TWO_PI)
            if out.success and (best is None or out.T < best[4]):
                best = (out.theta, first, out.nit, out.message, out.T)
        return best or (np.full(2 * pp, np.nan), 1, 0, "SLSQP found no feasible point", math.nan)

    bound = dubins_point_bound(x0, y0, a0, ux, uy) / omega
    common = dict(start=(start.x, start.y, start.alpha), goal=(gx, gy), method=method,
                  dubins_bound=bound, min_p=need)

    if p == "auto":
        if need > p_max:
            return _failure(p_max, f"goal out of reach with p <= p_max = {p_max}; "
                                   f"the smallest p that reaches it is {need}", omega, t_start, **common)
        chosen = solve(need)
        chosen_p = need
        for pp in range(need + 1, p_max + 1):
            nxt = solve(pp)
            if not (chosen[4] - nxt[4] > p_tol * chosen[4]):
                break
            chosen, chosen_p = nxt, pp
        p_used, sol = chosen_p, chosen
    else:
        if p < need:
            return _failure(p, f"goal out of reach with p = {p} (at most {2 * p - 1} switches); "
                               f"the smallest p that reaches it is {need}", omega, t_start, **common)
        p_used, sol = p, solve(p)

    theta, first, nit, msg, T_scaled = sol
    if not math.isfinite(T_scaled):
        return _failure(p_used, f"planner failed: {msg}", omega, t_start, **common)
    schedule = Schedule.from_theta(theta / omega, first)
    end = propagate(np.array([[start.x, start.y, start.alpha]]), R, robot.charge_to_mass,
                    schedule.durations, schedule.signs.astype(float) * field_magnitude)[0]
    residual = float(math.hypot(end[0] - gx, end[1] - gy))
    success = residual <= 1e-8 * max(1.0, R)
    result = PlanResult(success=success, message=msg if success else f"terminal residual {residual:.3g} m",
                        p=p_used, T=float(theta.sum()) / omega, theta=theta, first_sign=first,
                        schedule=schedule, residual=residual, nit=nit,
                        solve_time=time.perf_counter() - t_start, **common)
    if free_first and success:
        fixed = plan_min_time(start, (gx, gy), robot, p_used, field_magnitude=field_magnitude,
                              method=method, starts=starts, seed=seed)
        result.fixed_first_T = fixed.T if fixed.success else math.inf
        if result.T < result.fixed_first_T - 1e-9:
            result.message += (f"; a first direction of {first:+d} beats the fixed +1 start "
                               f"({result.fixed_first_T:.6g} s) by {result.fixed_first_T - result.T:.6g} s")
        result.solve_time = time.perf_counter() - t_start
    return result


def _failure(p: int, message: str, omega: float, t_start: float, **common) -> PlanResult:
    nan = np.full(2 * p, np.nan)
    return PlanResult(success=False, message=message, p=p, T=math.nan, theta=nan, first_sign=1,
                      schedule=Schedule(np.zeros(0), np.zeros(0)), residual=math.inf,
                      solve_time=time.perf_counter() - t_start, **common)


def reach_limit(p: int, radius: float = 1.0) -> float:
    """Largest distance 2p arcs can cover: each arc moves a robot at most 2R."""
    return 4.0 * _check_p(p) * radius


__all__ = ["PlanResult", "plan_min_time", "smallest_p", "reach_limit", "max_arcs_after_first"]

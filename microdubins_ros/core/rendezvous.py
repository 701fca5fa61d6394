"""Multi-robot cooperation (paper III-B, IV-B): robots under one field meet in minimum time.

Robots with the same q/m share α(t) − α(0), so robot j's displacement is its own rotation and
scale of one common unit displacement D(θ):  P_j(T) = P_j + R_j e^{iα_j} D  (complex
notation).  Meeting of robots 1 and j is then the linear condition
(R_1 e^{iα_1} − R_j e^{iα_j}) D = P_j − P_1, so N such robots can meet only if all these
conditions give the same D, and then the minimum-time meeting is the point-reaching problem of
a unit robot from (0, 0, α = 0) to D: exact and global (``planner``), with the Dubins bound of
that problem as a lower bound.  Robots with different q/m turn at different rates; they are
solved with the time-scaled SQP (``time_scaling.meeting_constraint``) from many starts, a local
method, as the message says.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .model import RobotParams, RobotState, finite, positive
from .planner import PlanResult, ScheduleSummary, _check_p, plan_min_time
from .propagation import propagate
from .schedule import Schedule
from .time_scaling import TWO_PI, meeting_constraint, multistart, random_seeds


@dataclass
class RendezvousResult(ScheduleSummary):
    """Minimum-time meeting: the schedule (seconds), meeting point and per-robot end states."""

    success: bool
    message: str
    T: float
    schedule: Schedule
    meeting_point: tuple[float, float]
    residual: float
    p: int
    first_sign: int
    theta: np.ndarray
    dubins_bound: float
    final_states: np.ndarray
    method: str
    solve_time: float = 0.0
    reduced: PlanResult | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "success": self.success, "message": self.message, "T": self.T, "p": self.p,
            "theta": self.theta.tolist(), "first_sign": self.first_sign,
            "durations": self.durations.tolist(), "signs": self.schedule.signs.astype(int).tolist(),
            "switch_times": self.switch_times.tolist(), "meeting_point": list(self.meeting_point),
            "residual": self.residual, "dubins_bound": self.dubins_bound, "gap": self.gap,
            "method": self.method, "solve_time": self.solve_time,
            "final_states": self.final_states.tolist(),
        }


def common_displacement(starts: Sequence[RobotState], radii: Sequence[float],
                        tol: float = 1e-9) -> complex | None:
    """The unit displacement D every robot must make for all to meet, or None if none exists.

    Raises ValueError with the reason when the robots can never meet (lockstep robots apart,
    or two pairs that demand different D).
    """
    z0 = complex(starts[0].x, starts[0].y)
    r0 = radii[0] * complex(math.cos(starts[0].alpha), math.sin(starts[0].alpha))
    scale = max(1.0, max(abs(complex(s.x, s.y) - z0) for s in starts), max(radii))
    found: complex | None = None
    first_j = 0
    for j in range(1, len(starts)):
        zj = complex(starts[j].x, starts[j].y)
        mj = r0 - radii[j] * complex(math.cos(starts[j].alpha), math.sin(starts[j].alpha))
        delta = zj - z0
        if abs(mj) <= tol * scale:
            if abs(delta) > tol * scale:
                raise ValueError(f"robots 1 and {j + 1} move in lockstep (same R and heading) "
                                 "but start apart: they can never meet")
            continue
        dj = delta / mj
        if found is None:
            found, first_j = dj, j
        elif abs(dj - found) > 1e-7 * max(1.0, abs(found)):
            raise ValueError(f"meeting is impossible: robots 1-{first_j + 1} and 1-{j + 1} need "
                             "different common displacements")
    return found


def plan_rendezvous(starts: Sequence[RobotState], robots: Sequence[RobotParams] | RobotParams = RobotParams(),
                    p: int | str = "auto", *, field_magnitude: float = 1.0, free_first: bool = False,
                    p_max: int = 12, p_tol: float = 1e-3, method: str = "exact",
                    multistarts: int = 20, seed: int = 0) -> RendezvousResult:
    """Minimum-time schedule after which all robots are at one point (eq. 18 for N robots).

    Raises:
        ValueError: bad input, fewer than two robots, or robots that can never meet.
    """
    t0 = time.perf_counter()
    starts = [s if isinstance(s, RobotState) else RobotState(*map(float, s)) for s in starts]
    if len(starts) < 2:
        raise ValueError("rendezvous needs at least two robots")
    if isinstance(robots, RobotParams):
        robots = [robots] * len(starts)
    robots = list(robots)
    if len(robots) != len(starts):
        raise ValueError(f"{len(starts)} start states but {len(robots)} robot parameter sets")
    positive("field magnitude", field_magnitude)
    state0 = np.array([[s.x, s.y, s.alpha] for s in starts])
    radius = np.array([r.radius for r in robots])
    qm = np.array([r.charge_to_mass for r in robots])

    if np.allclose(qm, qm[0], rtol=1e-12, atol=0.0):
        return _identical_rate(starts, robots, state0, radius, qm, p, field_magnitude, free_first,
                               p_max, p_tol, method, t0)
    return _heterogeneous(state0, radius, qm, _check_p(p if p != "auto" else 4), field_magnitude,
                          free_first, multistarts, seed, t0)


def _finish(state0, radius, qm, field_magnitude, schedule, theta, first, p, bound, method, message,
            t0, reduced=None) -> RendezvousResult:
    end = propagate(state0, radius, qm, schedule.durations, schedule.signs.astype(float) * field_magnitude)
    meet = end[:, :2].mean(axis=0)
    residual = float(np.max(np.hypot(*(end[:, :2] - end[0, :2]).T)))
    ok = residual <= 1e-8 * max(1.0, float(radius.max()))
    return RendezvousResult(success=ok, message=message if ok else f"{message}; residual {residual:.3g} m",
                            T=schedule.total_time, schedule=schedule,
                            meeting_point=(float(meet[0]), float(meet[1])), residual=residual, p=p,
                            first_sign=first, theta=theta, dubins_bound=bound, final_states=end,
                            method=method, solve_time=time.perf_counter() - t0, reduced=reduced)


def _identical_rate(starts, robots, state0, radius, qm, p, field_magnitude, free_first, p_max, p_tol,
                    method, t0) -> RendezvousResult:
    omega = robots[0].angular_rate(field_magnitude)
    d = common_displacement(starts, list(radius))
    if d is None or abs(d) <= 1e-12:
        pp = 1 if p == "auto" else _check_p(p)
        return _finish(state0, radius, qm, field_magnitude, Schedule(np.zeros(0), np.zeros(0)),
                       np.zeros(2 * pp), 1, pp, 0.0, "reduced", "robots already together", t0)
    unit = RobotParams(1.0, robots[0].charge_to_mass)
    red = plan_min_time((0.0, 0.0, 0.0), (d.real, d.imag), unit, p, field_magnitude=field_magnitude,
                        free_first=free_first, p_max=p_max, p_tol=p_tol, method=method)
    if not red.success:
        res = _finish(state0, radius, qm, field_magnitude, Schedule(np.zeros(0), np.zeros(0)),
                      red.theta, 1, red.p, red.dubins_bound, method, red.message, t0, red)
        res.success, res.message, res.T = False, red.message, math.nan
        return res
    return _finish(state0, radius, qm, field_magnitude, red.schedule, red.theta, red.first_sign, red.p,
                   red.dubins_bound, f"reduced-{method}",
                   f"exact: common displacement D = ({d.real:.6g}, {d.imag:.6g}); {red.message}", t0, red)


def _heterogeneous(state0, radius, qm, p, field_magnitude, free_first, multistarts, seed, t0):
    omega = qm * field_magnitude
    best = None
    rng = np.random.default_rng(seed)
    for first in ((1, -1) if free_first else (1,)):
        signs = first * (1.0 - 2.0 * (np.arange(2 * p) % 2))
        con = meeting_constraint(state0, radius, omega, signs)
        upper = TWO_PI / float(omega.min())
        out = multistart(con, 2 * p, random_seeds(2 * p, multistarts, rng, upper), upper)
        if out.success and (best is None or out.T < best[0].T):
            best = (out, first)
    if best is None:
        sched = Schedule(np.zeros(0), np.zeros(0))
        res = _finish(state0, radius, qm, field_magnitude, sched, np.full(2 * p, np.nan), 1, p,
                      math.nan, "sqp", "no meeting schedule found", t0)
        res.success, res.T = False, math.nan
        return res
    out, first = best
    sched = Schedule.from_theta(out.theta, first)
    return _finish(state0, radius, qm, field_magnitude, sched, out.theta * float(omega[0]), first, p,
                   math.nan, "sqp",
                   f"robots turn at different rates: SLSQP, best of {multistarts} starts (local method)", t0)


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

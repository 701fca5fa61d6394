"""The constructive feasible switching path of paper III-A: any point of the plane is reachable.

Construction (Figs. 4, 5), for a goal D at distance d from the centre O of the current circle:
1. if D is inside the current circle (d < R), switch at once: the other start circle, tangent
   at the start, has D outside it;
2. travel to the line O–D and hop along it in semicircles, each hop moving the circle's centre
   by 2R towards D, until R ≤ |D − O| ≤ 3R;
3. ring step: the last circle, of centre O', is tangent to the current one (|O' − O| = 2R) and
   passes through D (|O' − D| = R), a circle–circle intersection; switch at the tangency
   point E = (O + O')/2 and ride to D.
Feasible, not optimal: compare with ``planner.plan_min_time``.  Units: R, time = radians.
"""
from __future__ import annotations

import math

import numpy as np

from .model import RobotState, finite, positive
from .schedule import Schedule
from .units import TWO_PI, FloatArray


def _angle_on(centre: FloatArray, point: FloatArray, sign: int) -> float:
    """Paper α of a robot at ``point`` turning with ``sign`` around ``centre`` (pos = O − sR(cos α, sin α))."""
    v = point - centre
    return math.atan2(-sign * v[1], -sign * v[0])


def _sweep(alpha_from: float, alpha_to: float, sign: int) -> float:
    """Time (radians) to turn from α_from to α_to in direction ``sign``, in [0, 2π)."""
    return (sign * (alpha_to - alpha_from)) % TWO_PI


def coverage_schedule(start: RobotState, goal: tuple[float, float], radius: float = 1.0,
                      first_sign: int = 1) -> Schedule:
    """A feasible schedule (scaled time, turn rate 1) from ``start`` to the point ``goal``."""
    R = positive("radius", radius)
    D = np.array([finite("goal x", goal[0]), finite("goal y", goal[1])])
    if first_sign not in (1, -1):
        raise ValueError("first_sign must be +1 or -1")
    pos = np.array([start.x, start.y])
    s = first_sign
    alpha = start.alpha
    centre = pos + s * R * np.array([math.cos(alpha), math.sin(alpha)])
    segments: list[tuple[float, int]] = []
    if np.linalg.norm(D - centre) < R:  # step 1: D inside the current circle
        s = -s
        centre = pos + s * R * np.array([math.cos(alpha), math.sin(alpha)])
        segments.append((0.0, -s))
    d = float(np.linalg.norm(D - centre))
    if abs(d - R) <= 1e-12 * R:  # already on the current circle
        segments.append((_sweep(alpha, _angle_on(centre, D, s), s), s))
        return Schedule.from_segments(segments)
    u = (D - centre) / d
    hops = max(0, math.ceil((d - 3.0 * R) / (2.0 * R)))
    if hops:  # step 2: reach the line O–D at E = O + R u, then semicircles
        e = centre + R * u
        segments.append((_sweep(alpha, _angle_on(centre, e, s), s), s))
        alpha = _angle_on(centre, e, s)
        for _ in range(hops):
            s = -s
            centre = centre + 2.0 * R * u
            alpha = _angle_on(centre, e, s)
            segments.append((math.pi, s))
            e = centre + R * u
            alpha = _angle_on(centre, e, s)
        # the robot is at e, on the circle ``centre`` with direction s, about to switch again
        s_next, here_alpha = s, alpha
    else:
        s_next, here_alpha = s, alpha
    # step 3: ring step from the current circle (centre, s_next) at α = here_alpha
    d = float(np.linalg.norm(D - centre))
    l_ = (d * d + 3.0 * R * R) / (2.0 * d)          # r1 = 2R, r2 = R: (d² + 4R² − R²) / 2d
    h = math.sqrt(max(4.0 * R * R - l_ * l_, 0.0))
    u = (D - centre) / d
    n = np.array([-u[1], u[0]])
    o2 = centre + l_ * u + h * n
    e = 0.5 * (centre + o2)
    segments.append((_sweep(here_alpha, _angle_on(centre, e, s_next), s_next), s_next))
    s2 = -s_next
    a_e = _angle_on(o2, e, s2)
    segments.append((_sweep(a_e, _angle_on(o2, D, s2), s2), s2))
    return Schedule.from_segments(segments)

"""Lower bound on the switched minimum time: the shortest Dubins path to a point.

Every switched path (u = ±1) is also a Dubins path with |u| ≤ 1, so the shortest Dubins path
from the start pose to the goal point with free final heading bounds T from below.  That path
is of type CS (turn, then straight along a tangent) or CC (two opposite turns) [Bui, Souères,
Boissonnat, Laumond 1994]; both have closed forms.  CC is the k = 1 case of
``min_time_exact`` and CS its limit k → ∞, which is why T(p) approaches the bound as p grows.

Units: radius 1, time in radians turned (divide positions by R first).
"""
from __future__ import annotations

import math

from .min_time_exact import candidates, start_centre
from .units import TWO_PI


def cs_length(x0: float, y0: float, alpha0: float, gx: float, gy: float, sign: int) -> float:
    """Length of the turn-then-straight path with first turn ``sign``; inf if G is inside the circle."""
    c = start_centre(x0, y0, alpha0, sign)
    vx, vy = gx - c[0], gy - c[1]
    d2 = vx * vx + vy * vy
    if d2 < 1.0:
        return math.inf
    straight = math.sqrt(d2 - 1.0)
    # Tangent point e (unit, from the centre): v = (I + L·J_s) e, a rotation by s·atan(L) scaled by |v|.
    rot = -sign * math.atan(straight)
    d = math.sqrt(d2)
    ex = (math.cos(rot) * vx - math.sin(rot) * vy) / d
    ey = (math.sin(rot) * vx + math.cos(rot) * vy) / d
    alpha_t = math.atan2(-sign * ey, -sign * ex)  # position = centre − s (cos α, sin α)
    turn = (sign * (alpha_t - alpha0)) % TWO_PI
    return turn + straight


def dubins_point_bound(x0: float, y0: float, alpha0: float, gx: float, gy: float) -> float:
    """Shortest Dubins path length (= time, unit speed) to (gx, gy) with free final heading."""
    best = min(cs_length(x0, y0, alpha0, gx, gy, s) for s in (1, -1))
    cc = candidates(x0, y0, alpha0, gx, gy, {1: 1, -1: 1})
    if cc:
        best = min(best, min(c.T for c in cc))
    return best

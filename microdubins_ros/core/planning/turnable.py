"""Whether a robot ends where it can still be steered: one of its two circles must fit.

A robot always moves forwards on a circle of its radius R, turning either way; one that stops
within R of a workspace wall (or of an obstacle) heading towards it leaves the workspace (or
touches the obstacle) whichever way the field turns it, so no later plan exists: the rig is
stuck until someone moves it.  ``end_trap`` refuses such an end: the robot's final state must
have at least one whole circle, c = (x, y) ± R (cos α, sin α), with its disc (body radius b)
inside the workspace and clear of the arena (exact: the circle's extent, ``arc_clearance``).
ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..arena import Arena
from ..arena_clearance import Arcs, arc_clearance
from ..units import BoolArray, FloatArray
from .limits import Violation


def circle_fits(states: FloatArray, radius: FloatArray, body: FloatArray, sign: int,
                workspace: Sequence[float] | None, arena: Arena | None) -> BoolArray:
    """Per robot: whether its whole circle of turning direction ``sign`` (+1 CCW, −1 CW) from
    ``states`` (N, 3) keeps its disc inside ``workspace`` and clear of ``arena``."""
    s = np.asarray(states, dtype=float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (s.shape[0],))
    b = np.broadcast_to(np.asarray(body, dtype=float), (s.shape[0],))
    ok = np.ones(s.shape[0], dtype=bool)
    if workspace is not None:
        c = s[:, :2] + (sign * r)[:, None] * np.column_stack([np.cos(s[:, 2]), np.sin(s[:, 2])])
        reach = r + b
        tol = 1e-12 * max(1.0, float(np.max(np.abs(workspace))))
        ok &= (c[:, 0] - reach >= workspace[0] - tol) & (c[:, 1] - reach >= workspace[1] - tol)
        ok &= (c[:, 0] + reach <= workspace[2] + tol) & (c[:, 1] + reach <= workspace[3] + tol)
    if arena is not None and not arena.is_empty:
        arcs = Arcs.of_states(s, r, np.full(s.shape[0], sign * 2.0 * math.pi))
        clearance, _ = arc_clearance(arcs, arena)
        ok &= (clearance > 0.0) & (clearance >= b * (1.0 - 1e-12))  # (0: it enters one)
    return ok


def end_trap(final_states: FloatArray, radius: FloatArray, body: FloatArray | float,
             workspace: Sequence[float] | None, arena: Arena | None, robots: Sequence[int] | None = None
             ) -> Violation | None:
    """The first robot (of ``robots``, default all) whose final state has neither circle fitting
    the workspace and the arena (a trap: no later plan could steer it), or None."""
    s = np.asarray(final_states, dtype=float).reshape(-1, 3)
    n = s.shape[0]
    body_arr = np.broadcast_to(np.asarray(body, dtype=float), (n,))
    fits = circle_fits(s, radius, body_arr, 1, workspace, arena) | circle_fits(s, radius, body_arr, -1,
                                                                                workspace, arena)
    for i in range(n) if robots is None else robots:
        if not fits[i]:
            where = "inside the workspace" if arena is None or arena.is_empty else \
                "inside the workspace and clear of the arena" if workspace is not None else "clear of the arena"
            return Violation("turnable_end", f"turnable_end: robot {i + 1} would end at ({s[i, 0]:.6g}, "
                                             f"{s[i, 1]:.6g}) m heading where neither of its circles stays "
                                             f"{where}: no later plan could steer it", math.inf, (i,))
    return None

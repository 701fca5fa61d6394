"""ROS-free: a robot must not end where neither of its circles fits (``core.planning.turnable``)."""
from __future__ import annotations

import math

import numpy as np

from microdubins_ros.core.arena import load_arena
from microdubins_ros.core.planning.turnable import circle_fits, end_trap

BOX = (-6.0, -6.0, 6.0, 6.0)


def test_a_robot_near_a_wall_heading_out_is_trapped_heading_along_it_is_not():
    # circle centres at (x, y) ± R (cos α, sin α): α = 0 puts both at (±1, -5.5), each reaching y = -6.5
    out = np.array([[0.0, -5.5, 0.0]])
    assert not circle_fits(out, 1.0, 0.0, 1, BOX, None)[0] and not circle_fits(out, 1.0, 0.0, -1, BOX, None)[0]
    v = end_trap(out, np.ones(1), 0.0, BOX, None)
    assert v is not None and "robot 1 would end at (0, -5.5) m" in v.reason
    along = np.array([[0.0, -5.5, math.pi / 2]])  # centres at (0, -4.5) and (0, -6.5): one fits
    assert end_trap(along, np.ones(1), 0.0, BOX, None) is None
    assert end_trap(along, np.ones(1), 0.1, BOX, None) is None  # (0, -4.5) ± 1.1 m is inside
    assert end_trap(along, np.ones(1), 0.6, BOX, None) is not None  # reaches y = -6.1


def test_an_obstacle_on_both_circles_traps_and_the_exact_clearance_decides():
    pillar = load_arena({"obstacles": [{"circle": {"center": [0.0, 2.0], "radius": 0.2}},
                                       {"circle": {"center": [0.0, -2.0], "radius": 0.2}}]}, ".")
    state = np.array([[0.0, 0.0, math.pi / 2]])  # circles about (0, ±1): each passes (0, ±2)
    assert end_trap(state, np.ones(1), 0.0, None, pillar) is not None
    assert end_trap(np.array([[0.0, 0.0, 0.0]]), np.ones(1), 0.0, None, pillar) is None  # circles about (±1, 0)
    # a graze: the circle about (1, 0) passes 0.25 m from a pillar of radius 0.25 at (2.5, 0): body 0.0 fits
    graze = load_arena({"obstacles": [{"circle": {"center": [2.5, 0.0], "radius": 0.25}},
                                      {"circle": {"center": [-2.5, 0.0], "radius": 0.25}}]}, ".")
    assert end_trap(np.array([[0.0, 0.0, 0.0]]), np.ones(1), 0.24, None, graze) is None
    assert end_trap(np.array([[0.0, 0.0, 0.0]]), np.ones(1), 0.26, None, graze) is not None

"""ROS-free: the simulator's robots stop at an obstacle instead of passing through it
(``core.sim_core.SimCore`` with an arena): exact contact, one event per touch, free to leave."""
from __future__ import annotations

import math

import numpy as np
import pytest

from microdubins_ros.core.arena import load_arena
from microdubins_ros.core.arena_clearance import nearest_owner
from microdubins_ros.core.propagation import arc
from microdubins_ros.core.sim_core import Disturbance, SimCore
from microdubins_ros.core.units import NS_PER_S

#: A wall x in [1.5, 2.5] across the robot's circle (centre (1, 0), R = 1, from the origin at α = 0).
WALL = load_arena({"obstacles": [{"polygon": [[1.5, -3.0], [2.5, -3.0], [2.5, 3.0], [1.5, 3.0]]}]}, ".")
BODY = 0.1


def clearance(sim: SimCore) -> float:
    depth, _ = nearest_owner(sim.state[:, :2], WALL)
    return float(depth[0] - BODY)


def sim_at_origin(**kw) -> SimCore:
    return SimCore(np.zeros((1, 3)), 1.0, 1.0, arena=WALL, body_radius=BODY, **kw)


def test_a_robot_stops_at_the_exact_contact_once_and_stays_while_pushed_in():
    sim = sim_at_origin()
    sim.command(0, 1.0)
    for k in range(1, 221):  # 2.2 s at 100 Hz: a free robot would pass x = 1.4 at t = acos(-0.4) = 1.98 s
        sim.advance(int(k * 0.01 * NS_PER_S))
    assert abs(clearance(sim)) < 1e-9
    assert sim.state[0, 0] == pytest.approx(1.5 - BODY, abs=1e-9)
    assert len(sim.contacts) == 1 and sim.touching[0] == sim.contacts[0].obstacle
    event = sim.contacts[0]
    assert event.robot == 0 and "polygon" in event.obstacle
    t_contact = math.acos(1.0 - (1.5 - BODY))  # x(t) = 1 − cos t on this circle
    assert event.stamp_ns / NS_PER_S == pytest.approx(t_contact, abs=1e-6)
    np.testing.assert_allclose(event.point, sim.state[0, :2], atol=1e-9)
    assert sim.state[0, 2] == pytest.approx(2.2, abs=1e-9)  # the heading turned on: α = ω t


def test_the_heading_turns_on_at_the_wall_and_the_robot_leaves_once_it_points_away():
    sim = sim_at_origin()
    sim.command(0, -1.0)  # clockwise: the circle about (1, 0)'s mirror, away from the wall: no contact
    sim.advance(int(3.0 * NS_PER_S))
    assert sim.contacts == []
    sim = sim_at_origin()
    sim.command(0, 1.0)
    cleared = []
    for k in range(1, 801):
        sim.advance(int(k * 0.01 * NS_PER_S))
        cleared.append(clearance(sim))
        assert cleared[-1] > -1e-9  # never inside
    touch = int(np.argmax(np.abs(cleared) < 1e-9))
    assert 150 < touch < 200 and max(cleared[touch:]) > 0.05  # it left the wall again
    assert sim.contacts[0].stamp_ns / NS_PER_S == pytest.approx(math.acos(1.0 - (1.5 - BODY)), abs=1e-6)


def test_without_an_arena_the_motion_is_the_exact_arc_and_nothing_is_reported():
    free = SimCore(np.zeros((1, 3)), 1.0, 1.0)
    empty = SimCore(np.zeros((1, 3)), 1.0, 1.0, arena=load_arena({"obstacles": []}, "."), body_radius=BODY)
    for sim in (free, empty):
        sim.command(0, 1.0)
        sim.advance(int(3.0 * NS_PER_S))
        np.testing.assert_allclose(sim.state, arc(np.zeros((1, 3)), np.ones(1), np.array([3.0])), atol=1e-12)
        assert sim.contacts == []


def test_noise_never_walks_a_disc_into_an_obstacle_and_a_start_inside_is_refused():
    sim = sim_at_origin(disturbance=Disturbance(position_std=0.2, seed=3))
    sim.command(0, 1.0)
    for k in range(1, 601):
        sim.advance(int(k * 0.01 * NS_PER_S))
        assert clearance(sim) > -1e-9
    with pytest.raises(ValueError, match="robot 1 starts with its disc inside an obstacle"):
        SimCore(np.array([[1.45, 0.0, 0.0]]), 1.0, 1.0, arena=WALL, body_radius=BODY)

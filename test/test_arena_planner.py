"""The arena planner (issue 19, point 2): planned around obstacles, exactly clear, a valid bound,
impossible problems say why, and method "auto" takes it only when there is an arena (ROS-free)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from microdubins_ros.core.arena import Arena, Circle, Polygon
from microdubins_ros.core.planning import Limits, Problem, planner_for, solve
from microdubins_ros.core.planning.arena_bound import path_bound


def rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return Polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))


#: A wall across the workspace at x in [3, 3.3] with a gap y in [-1, 1].
WALL = Arena((rect(3.0, -6.0, 3.3, -1.0), rect(3.0, 1.0, 3.3, 6.0)))
BOX = (-2.0, -6.0, 9.0, 6.0)


def goal(start, target, arena=WALL, body=0.1, workspace=BOX) -> Problem:
    return Problem("goal", np.array([start]), 1.0, 1.0, 1.0, np.array([target]),
                   Limits(workspace=workspace, arena=arena), body_radius=body)


def test_a_wall_with_a_gap_is_passed_and_the_path_is_exactly_clear():
    p = goal([0.0, -2.5, 0.0], [6.0, 2.0])
    open_plane = solve(Problem("goal", p.starts, 1.0, 1.0, 1.0, p.goals))
    assert p.limits.violation(p, open_plane.schedule) is not None  # the straight way hits the wall
    res = solve(p, "auto", time_limit=3.0)
    assert res.method == "arena" and res.success, res.message
    assert p.limits.violation(p, res.schedule) is None  # the exact check accepts it
    assert res.residual < 1e-8 and res.T >= res.lower_bound > 0
    assert res.lower_bound >= open_plane.lower_bound - 1e-12  # the open-plane bound still holds
    assert "bound:" in res.message


def test_the_open_plane_optimum_is_returned_when_it_is_clear():
    p = goal([0.0, 0.0, 0.3], [2.0, 2.0])
    res = solve(p, "auto")
    exact = solve(Problem("goal", p.starts, 1.0, 1.0, 1.0, p.goals))
    assert res.method == "arena" and res.success
    assert "open-plane optimum" in res.message
    assert res.T == pytest.approx(exact.T, rel=1e-12)
    assert res.lower_bound == pytest.approx(exact.lower_bound)


def test_the_visibility_bound_is_valid_and_says_so():
    """Around a disc the shortest path is known in closed form: two tangents and an arc; the
    visibility graph over shapely's inner polygons must never exceed it."""
    disc = Arena((), (Circle((0.0, 0.0), 1.0),))
    p = Problem("goal", np.array([[-2.0, 0.0, 0.0]]), 0.25, 1.0, 1.0, np.array([[2.0, 0.0]]),
                Limits(arena=disc), body_radius=0.0)
    exact = 2 * math.sqrt(3.0) + math.pi / 3  # tangents √(d² − r²), arc π − 2 acos(r/d)
    b = path_bound(p, disc)
    assert 0.97 * exact <= b.lengths[0] <= exact
    grown = Problem("goal", p.starts, 0.25, 1.0, 1.0, p.goals, Limits(arena=disc), body_radius=0.5)
    r = 1.5  # inflated by the body
    exact_grown = 2 * math.sqrt(4 - r * r) + 1.5 * (math.pi - 2 * math.acos(r / 2))
    assert 0.97 * exact_grown <= path_bound(grown, disc).lengths[0] <= exact_grown
    # a long wall with the target behind it: the detour bound beats the open-plane one
    p = goal([0.0, -4.0, 0.0], [6.0, -4.0], arena=Arena((rect(3.0, -6.0, 3.3, 3.0),)))
    res = solve(p, time_limit=3.0)
    assert "bound: visibility graph, robot 1" in res.message
    assert res.bound_kind == "visibility" and res.lower_bound > 0
    if res.success:
        assert res.T >= res.lower_bound and p.limits.violation(p, res.schedule) is None


def test_impossible_problems_say_why():
    inside = solve(goal([0.0, 0.0, 0.0], [3.1, 3.0]))
    assert not inside.success and "target" in inside.message and "arena" in inside.message
    narrow = Arena((rect(3.0, -6.0, 3.3, -0.2), rect(3.0, 0.2, 3.3, 6.0)))  # a 0.4 m gap
    res = solve(goal([0.0, 0.0, 0.0], [6.0, 0.0], arena=narrow, body=0.3))
    assert not res.success
    assert res.message == "robot 1: no path around the obstacles for a body of radius 0.3 m"
    fleet = Problem("fleet", np.array([[0.0, 2.0, 0.0], [0.0, -2.0, 1.0]]), 1.0, np.array([1.0, 1.4]), 1.0,
                    np.array([[1.0, 3.0], [6.0, -2.0]]), Limits(workspace=BOX, arena=narrow),
                    body_radius=np.array([0.1, 0.3]))
    res = solve(fleet, time_limit=2.0)
    assert not res.success and res.message.startswith("robot 2: no path around the obstacles")


def test_auto_takes_the_arena_planner_only_with_an_arena():
    start, target = np.array([[0.0, 0.0, 0.0]]), np.array([[2.0, 2.0]])
    assert planner_for(Problem("goal", start, 1.0, 1.0, 1.0, target)).METHOD == "exact"
    assert planner_for(Problem("goal", start, 1.0, 1.0, 1.0, target, Limits(arena=Arena()))).METHOD == "exact"
    assert planner_for(goal([0.0, 0.0, 0.0], [2.0, 2.0])).METHOD == "arena"
    two = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    targets = np.array([[2.0, 0.0], [3.0, 1.0]])
    rates = np.array([1.0, 1.3])
    assert planner_for(Problem("fleet", two, 1.0, rates, 1.0, targets)).METHOD == "lp"
    assert planner_for(Problem("fleet", two, 1.0, rates, 1.0, targets, Limits(arena=WALL))).METHOD == "arena"
    plain = solve(Problem("goal", start, 1.0, 1.0, 1.0, target), "arena")  # asked for: the open-plane result
    assert plain.success and plain.T == pytest.approx(solve(Problem("goal", start, 1.0, 1.0, 1.0, target)).T)


def test_a_goal_whose_optimum_would_park_the_robot_at_the_workspace_edge_is_searched_inside_it():
    """Issue 18's trap: the closed form's optimum to (0.55, -5.2) ends facing y_min = -6 within R
    (turnable_end refuses it: no later plan could steer the robot); auto searches the workspace."""
    from microdubins_ros.core.planning import Limits, Problem, solve
    limits = Limits(workspace=(-6.0, -6.0, 6.0, 6.0), turnable_end=True)
    problem = Problem("goal", starts=np.array([[-0.61, 2.62, -0.57]]), radius=1.0, charge_to_mass=1.0,
                      goals=np.array([[0.55, -5.2]]), limits=limits)
    exact = solve(problem, "exact", p="auto")
    assert not exact.success and "turnable_end: robot 1" in exact.message
    res = solve(problem, "auto", p="auto", time_limit=5.0)
    assert res.success and res.method == "arena" and limits.violation(problem, res.schedule) is None
    assert res.residual < 1e-6 and res.T < 2.0 * exact.T

"""The planner node's plan limits beside ``min_dwell``: ``workspace``, ``min_distance``, ``max_segments``.

A camera's view is finite: with ``workspace`` set, a goal outside it fails at once with the
reason, a plan whose path would leave it fails with the limit's reason (``limits.enforce``, the
fleet problems' checker), and a goal whose path stays inside arrives.  ROS-free: the parameters'
``Limits`` and ``plan_request``; one stack (robot1 at the origin, α = 0, R = 1) for the rest.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest

from helpers import ready_stack, stack_config
from microdubins_ros.core.execution import PlanningError, Request, plan_request
from microdubins_ros.core.planning import Limits
from microdubins_ros.nodes.planner import PlannerParameters

BOX = (-1.5, -1.5, 1.5, 1.5)  # [m] around robot1's start: room for some goals, not for every path
INSIDE = (0.0, -1.4)          # its path stays in BOX
LEAVES = (1.0, 1.0)           # in BOX, but the minimum-time path swings out through x_max
OUTSIDE = (7.0, 0.0)


def plan(goal, limits, starts=None):
    starts = np.zeros((1, 3)) if starts is None else starts
    n = starts.shape[0]
    return plan_request(Request("goal", (0,), goal, "g"), starts, np.ones(n), np.ones(n), "auto", 1.0, limits=limits)


# -- ROS-free ------------------------------------------------------------------------------------

def test_the_parameters_make_the_limits():
    assert PlannerParameters().limits == Limits(turnable_end=True)  # (it acts only with a workspace or an arena)
    got = PlannerParameters(min_dwell=0.1, workspace=list(BOX), min_distance=0.2, max_segments=7).limits
    assert got == Limits(min_dwell=0.1, max_segments=7, workspace=BOX, min_distance=0.2, turnable_end=True)
    assert not PlannerParameters(turnable_end=False).limits.turnable_end


@pytest.mark.parametrize(("workspace", "why"), [
    ([1.0, 2.0, 3.0], "parameter workspace must be [x_min, y_min, x_max, y_max], got [1.0, 2.0, 3.0]"),
    ([1.0, 1.0, 0.0, 2.0], "parameter workspace needs x_min < x_max and y_min < y_max, got [1.0, 1.0, 0.0, 2.0]"),
])
def test_a_bad_workspace_is_a_configuration_error_naming_it(workspace, why):
    with pytest.raises(ValueError) as err:
        _ = PlannerParameters(workspace=workspace).limits
    assert str(err.value) == why


def test_a_goal_outside_fails_before_planning_naming_goal_and_workspace():
    with pytest.raises(PlanningError) as err:
        plan(OUTSIDE, Limits(workspace=BOX))
    assert str(err.value) == "workspace: the goal (7, 0) m is outside the workspace [-1.5, -1.5, 1.5, 1.5] m"


def test_a_path_leaving_the_workspace_fails_with_the_limit_and_one_inside_is_planned():
    assert plan(LEAVES, Limits()).T > 0  # unconstrained: fine
    with pytest.raises(PlanningError, match=r"limit violated, workspace: robot 1 leaves \[-1.5, -1.5, 1.5, 1.5\] m "
                                            r"through x_max = 1.5 m"):
        plan(LEAVES, Limits(workspace=BOX))
    assert plan(INSIDE, Limits(workspace=BOX)).T == pytest.approx(plan(INSIDE, Limits()).T)


def test_the_other_robots_a_goal_moves_must_stay_inside_too():
    """One field moves every robot: robot 2 near y_min would leave while robot 1 goes to INSIDE."""
    starts = np.array([[0.0, 0.0, 0.0], [1.4, -1.4, 0.0]])
    assert plan(INSIDE, Limits(), starts).T > 0
    with pytest.raises(PlanningError, match=r"limit violated by the fleet \(robots in robot_names order\), "
                                            r"workspace: robot 2 leaves .* through y_min = -1.5 m"):
        plan(INSIDE, Limits(workspace=BOX), starts)


def test_max_segments_and_min_distance_reach_the_plan():
    free = plan(INSIDE, Limits())
    assert free.schedule.compressed().signs.nonzero()[0].size > 1
    with pytest.raises(PlanningError, match="unreachable with at most max_segments = 1 arcs"):
        plan(INSIDE, Limits(max_segments=1))
    starts = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.0]])  # they start 0.3 m apart
    with pytest.raises(PlanningError, match="min_distance: robots 1 and 2 start 0.3 m apart"):
        plan(INSIDE, Limits(min_distance=0.5), starts)


# -- through the stack ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """One robot at the origin, the planner's workspace BOX; the latest /robot1/plan."""
    from nav_msgs.msg import Path

    from microdubins_ros.commands.param import ParamClient
    from microdubins_ros.nodes import qos
    cfg = stack_config(planner={"workspace": list(BOX), "goal_tolerance": 1e-3})
    with ready_stack(cfg, tmp_path_factory.mktemp("workspace"), "workspace_test") as (running, client):
        paths: list[np.ndarray] = []
        cv = threading.Condition()

        def on_path(msg: Path) -> None:
            with cv:
                paths.append(np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses]))
        client.node.create_subscription(Path, "/robot1/plan", on_path, qos.PLAN)
        params = ParamClient(client.node, "planner", 30.0)
        yield running, client, params, paths
        params.close()


@pytest.mark.ros
def test_stack_goals_outside_and_leaving_fail_with_the_reason_and_one_inside_arrives(stack):
    running, client, _, paths = stack
    v = client.verdict(client.send_goal(*OUTSIDE), 30)
    assert v is not None and v["state"] == "failed", running.log()[-3000:]
    assert v["reason"] == "workspace: the goal (7, 0) m is outside the workspace [-1.5, -1.5, 1.5, 1.5] m", v
    v = client.verdict(client.send_goal(*LEAVES), 30)
    assert v is not None and v["state"] == "failed", running.log()[-3000:]
    assert "limit violated, workspace: robot 1 leaves [-1.5, -1.5, 1.5, 1.5] m through x_max" in v["reason"], v
    assert not paths  # neither was executed
    v = client.verdict(client.send_goal(*INSIDE), 60)
    assert v is not None and v["state"] == "arrived", (v, running.log()[-3000:])
    assert client.wait_for(lambda: paths, 10)
    xy = np.vstack(paths)
    assert xy.shape[0] > 10 and np.all(xy >= np.array(BOX[:2]) - 1e-9) and np.all(xy <= np.array(BOX[2:]) + 1e-9)


@pytest.mark.ros
def test_stack_a_live_set_of_a_limit_is_refused_as_read_only(stack):
    _, _, params, _ = stack
    for name, value in (("workspace", [-6.0, -6.0, 6.0, 6.0]), ("min_distance", 0.5), ("max_segments", 4)):
        ok, why = params.set(name, value)
        assert not ok and "read-only" in why.lower(), (name, why)
    assert list(params.get("workspace").double_array_value) == list(BOX)

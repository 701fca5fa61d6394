"""ROS-free planner-node logic: timed commands, the latest-wins mailbox, final errors."""
import threading

import numpy as np
import pytest

from microdubins_ros.core.execution import (
    ActivePlan,
    LatestSlot,
    PlanningError,
    Request,
    final_error,
    plan_commands,
    plan_request,
)
from microdubins_ros.core.schedule import Schedule
from microdubins_ros.core.units import NS_PER_S as S


def test_commands_are_stamped_at_the_switch_times_and_end_with_field_off():
    sched = Schedule.from_theta([1.5, 0.25, 0.0, 2.0])  # the empty + arc merges the two − arcs
    cmds = plan_commands(sched, 10 * S, 0.5)
    assert cmds == [(10 * S, 0.5), (11_500_000_000, -0.5), (13_750_000_000, 0.0)]


@pytest.mark.ros
def test_solve_reports_failures_as_planning_errors():
    starts = np.zeros((1, 3))
    one = np.ones(1)
    res = plan_request(Request("goal", (0,), (4.0, 4.0), "g"), starts, one, one, 3, 1.0)
    assert abs(res.T - 7.778) < 1e-3 and abs(res.schedule.total_time - res.T) < 1e-9
    for goal, match in [((1000.0, 0.0), "smallest p that reaches it"), ((0.0, 0.0), "coincides")]:
        with pytest.raises(PlanningError, match=match):  # out of reach for p = 3; goal on the start
            plan_request(Request("goal", (0,), goal, "g"), starts, one, one, 3, 1.0)


def test_solve_dispatches_rendezvous_through_the_registry():
    starts = np.array([[0.0, 0.0, 0.0], [7.0, 0.0, np.pi / 3]])
    res = plan_request(Request("rendezvous", (0, 1), None, "r"), starts, np.ones(2), np.ones(2), 3, 1.0)
    assert res.method == "exact" and abs(res.T - 9.84) < 5e-3 and res.residual < 1e-8
    hetero = plan_request(Request("rendezvous", (0, 1), None, "r"), starts, np.ones(2), np.array([1.0, 1.3]), 3, 1.0)
    assert hetero.method == "sqp" and hetero.residual < 1e-7


@pytest.mark.ros
def test_final_error_for_goals_and_rendezvous():
    pos = np.array([[1.0, 1.0], [4.0, 5.0], [1.0, 2.0]])
    goal = ActivePlan(1, Request("goal", (1,), (4.0, 4.0), "g"), 0, Schedule.from_theta([1.0]),
                      np.zeros((3, 3)), [(0, 1.0), (S, 0.0)])
    assert final_error(goal, pos) == 1.0
    meet = ActivePlan(2, Request("rendezvous", (0, 2), None, "r"), 0, Schedule.from_theta([1.0]),
                      np.zeros((3, 3)), [(0, 1.0), (S, 0.0)])
    assert final_error(meet, pos) == 1.0


@pytest.mark.ros
def test_latest_slot_coalesces_and_wakes_the_worker():
    slot = LatestSlot()
    for k in range(1000):
        slot.put(k)
    assert slot.take(0.0) == 999 and slot.take(0.01) is None
    assert slot.put("goal") and not slot.put("replan", only_if_empty=True)
    assert slot.take(0.0) == "goal"
    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(5.0)))
    t.start()
    slot.put("late")
    t.join(2.0)
    assert got == ["late"]
    slot.close()
    assert slot.take(5.0) is None  # closed: returns at once

"""ROS-free: no arrival is read before the applier reported the plan's field-off (reliability 2:
never claim an arrival that did not happen).  A loaded simulator applies a late command when it
takes it; the robot then moves on past the planned end, and a pose at that end showed it at the
goal while it was still going (test_tracker_bridge: "arrived", the robot 0.22 m away)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microdubins_ros.core.execution import ActivePlan, PlannerState, Request, note_applied
from microdubins_ros.core.execution_check import OFF_REPORT_WAIT_NS, check_execution
from microdubins_ros.core.schedule import Schedule
from microdubins_ros.core.units import NS_PER_S as S


@dataclass
class Settings:
    goal_tolerance: float = 0.01
    closed_loop: bool = False
    replan_threshold: float = 0.1
    replan_min_remaining: float = 0.0
    max_replans: int = 0


AT_GOAL = np.array([[1.0, 0.0, 0.0]])


def executing(state: PlannerState) -> ActivePlan:
    plan = ActivePlan(1, Request("goal", (0,), (1.0, 0.0), "g"), 1 * S, Schedule(np.array([1.0]), np.array([1])),
                      np.zeros((1, 3)), [(1 * S, 1.0), (2 * S, 0.0)], qm=np.ones(1))
    state.plan = plan
    return plan


def check(plan: ActivePlan, t: int, state: PlannerState) -> str | None:
    v = check_execution(plan, t, AT_GOAL, state, np.ones(1), Settings())
    return None if v is None else v.action


def test_without_reports_the_end_is_read_as_planned() -> None:
    state = PlannerState()
    plan = executing(state)
    assert check(plan, 2 * S, state) == "arrived"


def test_the_end_waits_for_the_reported_off_and_moves_with_a_late_one() -> None:
    state = PlannerState()
    plan = executing(state)
    assert note_applied(state, 1 * S, 1.0) is None          # the field-on: the applier reports
    assert check(plan, 2 * S, state) is None                 # the planned end, no off reported yet
    late = 2 * S + S // 2
    assert note_applied(state, late, 0.0) is plan            # applied 0.5 s late
    assert note_applied(state, late, 0.0) is None            # (once)
    assert check(plan, 2 * S + S // 4, state) is None        # the robot still moved then
    verdict = check_execution(plan, late, AT_GOAL, state, np.ones(1), Settings())
    assert verdict is not None and verdict.action == "arrived"
    assert verdict.fields["arrival_time"] == "1.500000000"


def test_an_off_on_time_changes_nothing_and_a_lost_report_waits_a_bounded_time() -> None:
    state = PlannerState()
    plan = executing(state)
    note_applied(state, 1 * S, 1.0)
    assert note_applied(state, 2 * S, 0.0) is plan
    assert check(plan, 2 * S, state) == "arrived"
    state2 = PlannerState()
    plan2 = executing(state2)
    note_applied(state2, 1 * S, 1.0)                         # the off's report never comes
    assert check(plan2, 2 * S + OFF_REPORT_WAIT_NS - 1, state2) is None
    assert check(plan2, 2 * S + OFF_REPORT_WAIT_NS, state2) == "arrived"


def test_an_older_plans_off_is_not_this_plans() -> None:
    state = PlannerState()
    plan = executing(state)
    assert note_applied(state, S // 2, 0.0) is None          # before its last field-on
    assert note_applied(state, 1 * S, 0.0) is None           # at it
    assert plan.off_applied_ns is None

"""ROS-free: how the planner node places a plan on the sim clock (``core.execution.place_plan``,
``start_plan``): when it starts, what state it starts from, and the retries and drops around it."""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pytest

from microdubins_ros.core.execution import (
    PlannerState,
    PlanningError,
    Request,
    place_plan,
    plan_on_clock,
    plan_request,
    start_plan,
    wait_for_state,
)
from microdubins_ros.core.planning import Limits
from microdubins_ros.core.units import NS_PER_S as S
from microdubins_ros.core.units import to_ns

ONE = np.ones(1)
GOAL = Request("goal", (0,), (4.0, 4.0), "g")


@dataclass(frozen=True)
class Settings:
    """The parameters ``place_plan`` reads (as the node's ``PlannerParameters`` has them)."""

    command_lead_time: float = 0.3
    coil_time_constant: float = 0.0
    min_dwell: float = 0.0
    field_magnitude: float = 1.0
    goal_tolerance: float = 1e-3
    fleet_time_limit: float = 2.0
    switch_budget: int | str = 3

    @property
    def limits(self) -> Limits:
        return Limits(self.min_dwell)


def clock(*seconds: float):
    """A sim clock that answers each call with the next of ``seconds`` (then the last)."""
    times = [to_ns(t) for t in seconds]
    calls = []

    def now() -> int:
        calls.append(1)
        return times[min(len(calls), len(times)) - 1]
    return now


def measured(t: float, bz: float | None = None) -> PlannerState:
    """A planner state with one robot measured at the origin at ``t`` [s], the field commanded
    ``bz`` [T] from 0 s on (None: never on)."""
    state = PlannerState()
    state.measured = (to_ns(t), np.zeros((1, 3)))
    if bz is not None:
        state.timeline.command(0, bz)
    return state


def never() -> bool:
    return False


def test_robots_at_rest_start_a_lead_after_the_clock_when_planning_ends():
    state = measured(0.9)  # start at max(now, t_meas) + lead = 1.3 s, slid to 1.2 + 0.3 after planning
    placed = place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0, 1.2), never)
    assert placed is not None and placed.t_start_ns == to_ns(1.5) and placed.lag is None
    np.testing.assert_array_equal(placed.starts, np.zeros((1, 3)))
    assert placed.result.success and placed.result.T == pytest.approx(
        plan_request(GOAL, np.zeros((1, 3)), ONE, ONE, 3, 1.0).T, abs=1e-12)


def test_moving_robots_start_from_the_predicted_state_and_planning_overtaken_plans_further_ahead():
    state = measured(0.9, 1.0)  # turning at 1 rad/s from t = 0
    # 1st try: start 1.3 s, but the clock reads 1.25 s after planning (> 1.3 − lead/2): the lead
    # doubles to 0.6 s; 2nd try from 1.3 s: start 1.9 s, and 1.35 s + 0.15 s is before it
    placed = place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0, 1.25, 1.3, 1.35), never)
    assert placed is not None and placed.t_start_ns == to_ns(1.9)
    np.testing.assert_allclose(placed.starts, state.timeline.predict(np.zeros((1, 3)), ONE, ONE, to_ns(0.9),
                                                                    to_ns(1.9)), atol=0)
    assert abs(placed.starts[0, 2] - 1.0) < 1e-12  # it turned 1 rad from its measured state at 0.9 s
    # overtaken on every try: each planning takes as long as the lead (which doubles each time)
    with pytest.raises(PlanningError, match="could not plan ahead"):
        place_plan(GOAL, measured(0.9, 1.0), Settings(), ONE, ONE, clock(1.0, 1.3, 1.3, 1.9, 1.9, 3.1, 3.1, 5.5,
                                                                         5.5, 10.3), never)


def test_a_start_never_cuts_the_segment_in_effect_below_min_dwell():
    state = measured(0.9, 1.0)
    state.timeline.command(to_ns(1.2), -1.0)  # a segment begins at 1.2 s: the start waits until 1.2 + 0.5
    placed = place_plan(GOAL, state, Settings(min_dwell=0.5), ONE, ONE, clock(1.0, 1.0), never)
    assert placed is not None and placed.t_start_ns == to_ns(1.7)


def test_superseded_or_cancelled_plans_send_nothing():
    assert place_plan(GOAL, measured(0.9), Settings(), ONE, ONE, clock(1.0), lambda: True) is None
    state = measured(0.9)
    placed = place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0), never)
    sent = []
    assert start_plan(state, GOAL, placed, Settings(), ONE, ONE, state.generation + 1, 0.0, 100, sent.append) is None
    assert sent == [] and state.plan is None and state.plan_count == 0


def test_a_goal_that_came_before_a_cancel_sends_nothing_however_late_it_is_planned():
    """The request carries the generation it came in; a /cancel bumps the state's, so a goal (or
    a replan of it, which keeps its generation) taken from the queue before the cancel is dropped."""
    state = measured(0.9)
    queued = Request("goal", (0,), (4.0, 4.0), "g", generation=state.generation)
    state.generation += 1                          # /cancel while it waited or was being planned
    placed = place_plan(queued, state, Settings(), ONE, ONE, clock(1.0), never)
    sent = []
    assert start_plan(state, queued, placed, Settings(), ONE, ONE, queued.generation, 0.0, 100, sent.append) is None
    assert sent == [] and state.plan is None


def test_a_started_plan_is_recorded_and_published_under_the_lock():
    state = measured(0.9)
    held = []

    def publish(commands):
        held.append((state.lock.locked(), list(commands)))
    plan = plan_on_clock(GOAL, state, Settings(), ONE, ONE, clock(1.0), never, state.generation, 0.0, 100, publish)
    assert plan is not None and state.plan is plan and plan.plan_id == state.plan_count == 1
    assert held == [(True, plan.commands)] and plan.commands[0][0] == plan.t_start_ns == to_ns(1.3)
    assert plan.commands[-1][1] == 0.0 and plan.t_end_ns == plan.commands[-1][0]  # no coil lag: no settling
    for stamp, bz in plan.commands:
        assert state.timeline.bz_at(stamp) == bz
    with pytest.raises(PlanningError, match="more than the /field queue holds"):
        plan_on_clock(GOAL, measured(0.9), Settings(), ONE, ONE, clock(1.0), never, 0, 0.0, 2, publish)


def test_with_coil_lag_the_plan_starts_where_the_lagged_field_leaves_the_robots():
    state = measured(0.9, 1.0)
    tau = 0.05
    placed = place_plan(GOAL, state, Settings(coil_time_constant=tau), ONE, ONE, clock(1.0, 1.0), never)
    assert placed is not None and placed.lag is not None
    assert placed.lag[1] == pytest.approx(1.0)  # the coil has long reached the +1 set-point
    plan = start_plan(state, GOAL, placed, Settings(coil_time_constant=tau), ONE, ONE, 0, 0.0, 100, lambda c: None)
    assert plan is not None and plan.coil_time_constant == tau and plan.settle_ns > 0
    assert plan.lag_field == placed.lag[1] and plan.t_end_ns > plan.commands[-1][0]


def test_waiting_for_a_state_gives_up_when_superseded_or_out_of_time():
    empty = PlannerState()
    assert wait_for_state(empty, clock(1.0), lambda: True) is False  # superseded: the newer goal gets the verdict
    with pytest.raises(PlanningError, match="no robot state"):
        wait_for_state(measured(0.5), clock(0.0), never, timeout=0.05)  # the clock never starts
    assert wait_for_state(measured(0.5), clock(1.0), never)  # returns at once
    threading.Timer(0.05, lambda: setattr(empty, "measured", (S, np.zeros((1, 3))))).start()
    wait_for_state(empty, clock(1.0), never, timeout=5.0)  # returns once a state comes


def test_a_track_lost_after_the_callers_check_is_waited_for_never_planned_from():
    """The race of issue 23 item 1: the node checked the pose was known, then a NaN (a lost track)
    replaced it before the plan took its start states; the plan waits for a known pose again."""
    state = measured(0.9)
    state.measured = (to_ns(0.9), np.full((1, 3), np.nan))
    waits = []

    def wait_known() -> bool:  # the track comes back while the planner waits
        waits.append(1)
        state.measured = (to_ns(0.95), np.zeros((1, 3)))
        return True
    placed = place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0, 1.2), never, wait_known=wait_known)
    assert waits == [1] and placed is not None and placed.t_meas_ns == to_ns(0.95)
    np.testing.assert_array_equal(placed.starts, np.zeros((1, 3)))
    state.measured = (to_ns(0.9), np.full((1, 3), np.nan))  # superseded while waiting: dropped
    assert place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0), never, wait_known=lambda: False) is None
    with pytest.raises(PlanningError, match=r"robot\(s\) \[1\] is unknown"):  # no one to wait: a reason
        place_plan(GOAL, state, Settings(), ONE, ONE, clock(1.0), never)


def test_an_other_robots_lost_track_does_not_stop_a_goal_and_the_fleet_check_numbers_stay():
    """A goal for robot 1 while robot 2's track is lost: the whole-fleet workspace check runs on the
    robots it can see (robot 3 leaving the box is named as robot 3), never on a NaN."""
    starts = np.array([[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan], [0.0, 9.5, 0.0]])
    three = np.ones(3)
    limits = Limits(workspace=(-10.0, -10.0, 10.0, 10.0))
    with pytest.raises(PlanningError, match="robot 3 leaves"):
        plan_request(Request("goal", (0,), (4.0, 4.0), "g"), starts, three, three, 3, 1.0, limits=limits)
    starts[2] = (0.0, 0.0, 0.0)
    res = plan_request(Request("goal", (0,), (4.0, 4.0), "g"), starts, three, three, 3, 1.0, limits=limits)
    assert res.success

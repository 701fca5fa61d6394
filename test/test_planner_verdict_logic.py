"""ROS-free: the planner's one-verdict-per-goal bookkeeping (the request slot, plans replacing plans,
stopping everything) and its stamp checks (ROS stamp range, skew from the clock, a clock going back)."""
from __future__ import annotations

import numpy as np
import pytest
from test_plan_placement import ONE, Settings, clock, measured, never

from microdubins_ros.core.execution import (
    PlannerState,
    PlanningError,
    Request,
    RequestSlot,
    place_plan,
    plan_on_clock,
    start_plan,
)
from microdubins_ros.core.stamps import MAX_STAMP_NS, MIN_STAMP_NS, StampGuard, Throttle, clamp_stamp, stamp_parts
from microdubins_ros.core.units import NS_PER_S as S
from microdubins_ros.core.units import to_ns


def goal(seq: int, gid: str | None = None, replans: int = 0) -> Request:
    return Request("goal", (0,), (4.0, 4.0), gid or f"{seq}.000000000", replans=replans, seq=seq)


# -- the request slot ---------------------------------------------------------------------------

def test_a_new_goal_hands_back_the_one_it_displaced():
    slot = RequestSlot()
    assert slot.replace(goal(1)) is None
    displaced = [slot.replace(goal(k)) for k in range(2, 201)]
    assert [r.seq for r in displaced] == list(range(1, 200))  # every displaced goal is known: it gets a verdict
    assert slot.take(0.0).seq == 200 and slot.current.seq == 200
    slot.done()
    assert slot.current is None and slot.clear() is None


def test_a_replan_never_supersedes_a_newer_goal():
    slot = RequestSlot()
    slot.replace(goal(2))
    assert not slot.put_replan(goal(1, replans=1))  # a newer goal waits
    assert slot.take(0.0).seq == 2
    assert not slot.put_replan(goal(1, replans=1))  # the worker plans the newer goal
    assert slot.put_replan(goal(2, replans=1))      # ... its own replan may wait
    assert slot.peek().replans == 1
    slot.take(0.0)
    slot.done()
    assert slot.put_replan(goal(1, replans=1))      # worker idle, slot empty


def test_repeated_goal_ids_are_different_goals():
    """Tools that leave the stamp 0 send one goal_id for every goal: the node's seq tells them apart."""
    slot = RequestSlot()
    slot.replace(goal(1, "0.000000000"))
    assert slot.take(0.0).seq == 1
    assert not slot.put_replan(goal(2, "0.000000000", replans=1))


# -- plans replacing plans, and stopping ------------------------------------------------------

def test_a_plan_of_another_goal_hands_back_the_plan_it_replaced():
    state = measured(0.9)
    replaced = []
    first = plan_on_clock(goal(1), state, Settings(), ONE, ONE, clock(1.0), never, 0, 0.0, 100, lambda c: None,
                          on_replaced=replaced.append)
    assert first is not None and replaced == []
    again = plan_on_clock(goal(1, replans=1), state, Settings(), ONE, ONE, clock(1.1), never, 0, 0.0, 100,
                          lambda c: None, on_replaced=replaced.append)
    assert again is not None and replaced == []  # its own replan: the same goal goes on
    newer = plan_on_clock(goal(2), state, Settings(), ONE, ONE, clock(1.2), never, 0, 0.0, 100, lambda c: None,
                          on_replaced=replaced.append)
    assert state.plan is newer and replaced == [again]


def test_stop_takes_the_plan_and_drops_what_is_in_flight():
    state = measured(0.9)
    plan = plan_on_clock(goal(1), state, Settings(), ONE, ONE, clock(1.0), never, 0, 0.0, 100, lambda c: None)
    assert state.stop("cancelled", "cancelled by /cancel") is plan and state.plan is None
    assert state.generation == 1 and state.stop_verdict == ("cancelled", "cancelled by /cancel")
    assert state.measured is not None and state.timeline.bz_at(plan.t_start_ns) != 0.0  # kept
    state.stop("cancelled", "reset", forget_motion=True)  # /reset: the simulator's field is off, its queue empty
    assert state.measured is None and state.timeline.stamps == [0] and state.timeline.values == [0.0]


def test_a_reset_voids_the_plan_made_before_it_and_the_field_it_commanded():
    state = measured(0.9)
    plan = plan_on_clock(goal(1), state, Settings(), ONE, ONE, clock(1.0), never, 0, 0.0, 100, lambda c: None)
    t_reset = plan.t_start_ns + S // 10  # the field is on then
    assert state.timeline.bz_at(t_reset) != 0.0
    assert state.interrupted(t_reset) is plan and state.plan is None and state.measured is None
    assert state.timeline.bz_at(t_reset) == 0.0 and state.timeline.off_after(t_reset)
    # a plan made from a pose after the reset (its event came late) goes on, with its commands
    state.measured = (t_reset + S // 10, np.zeros((1, 3)))
    later = plan_on_clock(goal(2), state, Settings(), ONE, ONE, clock(1.5), never, 0, 0.0, 100, lambda c: None)
    assert state.interrupted(t_reset) is None and state.plan is later
    assert [state.timeline.bz_at(t) for t, _ in later.commands] == [bz for _, bz in later.commands]
    assert state.timeline.bz_at(t_reset) == 0.0 and state.measured is not None


def test_only_the_caller_that_ends_the_executing_plan_reports_it():
    state = measured(0.9)
    old = plan_on_clock(goal(1), state, Settings(), ONE, ONE, clock(1.0), never, 0, 0.0, 100, lambda c: None)
    new = plan_on_clock(goal(2), state, Settings(), ONE, ONE, clock(1.1), never, 0, 0.0, 100, lambda c: None)
    assert not state.end_plan(old) and state.plan is new  # an arrival check of the replaced plan: no verdict
    assert state.end_plan(new) and state.plan is None


def test_a_plan_beyond_the_last_ros_stamp_is_refused_before_anything_is_sent():
    state = PlannerState()
    state.measured = (MAX_STAMP_NS - S, np.zeros((1, 3)))
    placed = place_plan(goal(1), state, Settings(), ONE, ONE, lambda: MAX_STAMP_NS - S, never)
    sent = []
    with pytest.raises(PlanningError, match="beyond the last instant a ROS stamp holds"):
        start_plan(state, goal(1), placed, Settings(), ONE, ONE, 0, 0.0, 100, sent.append)
    assert sent == [] and state.plan is None


# -- stamps ------------------------------------------------------------------------------------

def test_stamp_parts_refuse_what_int32_seconds_cannot_hold():
    assert stamp_parts(MAX_STAMP_NS) == (2**31 - 1, S - 1)
    assert stamp_parts(-5 * S + 1) == (-5, 1)
    for t in (MAX_STAMP_NS + 1, (2**31 - 1) * S + 300_000_000 + S, MIN_STAMP_NS - 1):
        with pytest.raises(ValueError, match="does not fit a ROS stamp"):
            stamp_parts(t)
    assert clamp_stamp(10**30) == MAX_STAMP_NS and clamp_stamp(-(10**30)) == MIN_STAMP_NS


@pytest.mark.ros
def test_to_stamp_refuses_instead_of_wrapping():
    """rclpy's field checks are off by default: a sec of 2^31 is serialized as -2^31 (the
    negative stamp of issue 23, item 3); ``to_stamp`` refuses it."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message

    from microdubins_ros.nodes.messages import to_stamp
    wrapped = Time()
    wrapped.sec = 2**31
    assert deserialize_message(serialize_message(wrapped), Time).sec == -(2**31)  # what rclpy does
    with pytest.raises(ValueError, match="does not fit a ROS stamp"):
        to_stamp(2**31 * S, Time())
    assert to_stamp(MAX_STAMP_NS, Time()).sec == 2**31 - 1


def test_the_stamp_guard_refuses_far_stamps_either_way():
    guard = StampGuard(to_ns(10.0))
    now = to_ns(100.0)
    assert guard.refusal(now, now) is None and guard.refusal(now + to_ns(9.9), now) is None
    assert guard.refusal(now - to_ns(10.0), now) is None
    ahead = guard.refusal((2**31 - 1) * S, now)
    assert ahead is not None and "2147483647.000000000 s is 2147483547.000 s ahead of the clock (100.000000000 s)" \
        in ahead and "max_stamp_skew = 10 s" in ahead
    behind = guard.refusal(-5 * S, now)
    assert behind is not None and "behind the clock" in behind


def test_the_stamp_guard_notices_a_clock_that_went_back():
    guard = StampGuard(to_ns(10.0))
    assert guard.clock_went_back(to_ns(50.0)) == 0 and guard.clock_went_back(to_ns(60.0)) == 0
    assert guard.clock_went_back(to_ns(1.0)) == to_ns(59.0)  # a restarted simulator: once
    assert guard.clock_went_back(to_ns(1.5)) == 0


def test_throttle_counts_what_it_suppressed():
    t = [0.0]
    throttle = Throttle(5.0, clock=lambda: t[0])
    assert throttle.ready() == 0
    assert [throttle.ready() for _ in range(3)] == [None] * 3
    t[0] = 5.0
    assert throttle.ready() == 3 and throttle.ready() is None


# -- a replan that could not be planned -----------------------------------------------------------

def test_a_failed_replan_keeps_the_running_plan_and_counts_the_attempt():
    from microdubins_ros.core.execution import ActivePlan, keep_after_failed_replan
    from microdubins_ros.core.schedule import Schedule
    state = PlannerState()
    plan = ActivePlan(1, goal(1), 1 * S, Schedule(np.array([2.0]), np.array([1])), np.zeros((1, 3)),
                      [(1 * S, 1.0), (3 * S, 0.0)], qm=np.ones(1))
    plan.replan_requested = True
    state.plan = plan
    assert keep_after_failed_replan(state, goal(1), 2 * S) is None               # a new goal: it fails
    assert keep_after_failed_replan(state, goal(2, replans=1), 2 * S) is None    # another goal's replan
    assert keep_after_failed_replan(state, goal(1, replans=1), 3 * S) is None    # the plan has ended
    assert keep_after_failed_replan(state, goal(1, replans=2), 2 * S) is plan    # it still runs
    assert state.plan is plan and not plan.replan_requested and plan.request.replans == 2
    state.measured = (2 * S, np.array([[7.0, 0.0, 0.0]]))
    assert keep_after_failed_replan(state, goal(1, replans=3), 2 * S, (-6.0, -6.0, 6.0, 6.0)) is None  # out of view
    state.measured = (2 * S, np.array([[5.0, 0.0, 0.0]]))
    assert keep_after_failed_replan(state, goal(1, replans=3), 2 * S, (-6.0, -6.0, 6.0, 6.0)) is plan
    assert keep_after_failed_replan(state, goal(1, replans=4), 2 * S) is None    # KEPT_REPLANS (2) used up

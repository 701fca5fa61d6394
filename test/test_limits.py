"""Limits: the exact checks against hand-computable geometry, and the planners under min_dwell.

Geometry used throughout: a robot at (0, 0) with α = 0 turning CCW (+1) on R = 1 circles
about (1, 0), starting at the circle's angle π; CW (−1) about (−1, 0), starting at angle 0.
With ω = 1 a turn of θ rad takes θ s.
"""
from __future__ import annotations

import io
import json
import math
import time
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from microdubins_ros import cli
from microdubins_ros.core.planning import Limits, Problem, solve
from microdubins_ros.core.planning.limits import (
    Motion,
    arc_boxes,
    closest_approach,
    distance_violation,
    dwell_violation,
    segment_violation,
    workspace_violation,
)
from microdubins_ros.core.propagation import propagate, states_at
from microdubins_ros.core.schedule import Schedule
from microdubins_ros.core.time_scaling import multistart, random_seeds, single_robot_constraint

ORIGIN = np.array([[0.0, 0.0, 0.0]])
ONE = np.ones(1)
FULL_CCW = Schedule.from_segments([(2 * math.pi, 1)])
FULL_CW = Schedule.from_segments([(2 * math.pi, -1)])
PAIR = np.array([[0.0, 0.0, 0.0], [7.0, 0.0, math.pi / 3]])


def ws(schedule: Schedule, box, starts=ORIGIN, radius=ONE, qm=ONE, field=1.0):
    """workspace_violation of ``starts`` under ``schedule``."""
    return workspace_violation(starts, radius, qm, field, schedule, box)


# ---- workspace: arcs are pieces of circles, their boxes exact --------------------------------

@pytest.mark.parametrize("schedule, box, wall", [
    (FULL_CCW, (-5, -5, 2, 5), 2), (FULL_CCW, (-5, -1, 5, 5), 1), (FULL_CCW, (-5, -5, 5, 1), 3),
    (FULL_CW, (-2, -5, 5, 5), 0), (FULL_CW, (-5, -1, 5, 5), 1), (FULL_CW, (-5, -5, 5, 1), 3),
])
def test_a_full_circle_touching_a_wall_at_its_extreme_point_is_inside_and_1e9_beyond_is_out(schedule, box, wall):
    assert ws(schedule, box) is None
    moved = list(box)
    moved[wall] += 1e-9 if wall < 2 else -1e-9
    v = ws(schedule, moved)
    assert v is not None and v.limit == "workspace" and v.robots == (0,)
    assert ("x_min", "y_min", "x_max", "y_max")[wall] in v.reason and "robot 1" in v.reason


def test_the_exit_time_is_where_the_circle_crosses_the_wall():
    # CCW about (1, 0) from angle π: x = 1 + cos β reaches x_max = 2 − 1e-9 at β = 2π − acos(1 − 1e-9).
    v = ws(FULL_CCW, (-5, -5, 2 - 1e-9, 5))
    assert v.time == pytest.approx(math.pi - math.acos(1 - 1e-9), abs=1e-9)
    v = ws(FULL_CCW, (-5, -0.5, 5, 5))            # y = sin β = −0.5 first at β = 7π/6
    assert v.time == pytest.approx(math.pi / 6, abs=1e-12)


def test_an_extreme_point_outside_the_swept_angle_does_not_count():
    # An eighth of a turn from angle π to 5π/4: x in [0, 1 − √½], y in [−√½, 0]; the circle's own
    # extremes x = 2, y = ±1 are not on the arc.
    eighth = Schedule.from_segments([(math.pi / 4, 1)])
    h = math.sqrt(0.5)
    assert ws(eighth, (0.0, -h, 1 - h, 0.0)) is None
    assert ws(eighth, (0.0, -h + 1e-9, 1 - h, 0.0)).time == pytest.approx(math.pi / 4, abs=1e-6)
    assert ws(eighth, (0.0, -h, 1 - h - 1e-9, 0.0)) is not None


def test_a_clockwise_arc_covers_the_extremes_it_turns_through_not_the_mirrored_ones():
    # CW about (−1, 0) from angle 0 to −3π/4: through (−1, −1), ending at (−1 − √½, −√½); y ≤ 0.
    h = math.sqrt(0.5)
    arc = Schedule.from_segments([(0.75 * math.pi, -1)])
    assert ws(arc, (-1 - h, -1, 0, 0)) is None
    assert ws(arc, (-1 - h, -1 + 1e-9, 0, 0)).time == pytest.approx(math.pi / 2, abs=1e-4)
    assert ws(arc, (-1 - h + 1e-9, -1, 0, 0)).time == pytest.approx(0.75 * math.pi, abs=1e-6)


def test_an_arc_across_angle_zero_reaches_the_x_extreme():
    # CCW about (0, 0) from angle 7π/4 to 9π/4: passes β = 0 (x = 1) at t = π/4.
    h = math.sqrt(0.5)
    start = np.array([[h, -h, 0.75 * math.pi]])
    quarter = Schedule.from_segments([(math.pi / 2, 1)])
    assert ws(quarter, (0.5, -1, 1, 1), start) is None
    v = ws(quarter, (0.5, -1, 1 - 1e-9, 1), start)
    assert v.time == pytest.approx(math.pi / 4, abs=1e-4) and "x_max" in v.reason


def test_field_off_keeps_robots_still_and_a_start_outside_is_reported_at_t0():
    assert ws(Schedule.from_segments([(5.0, 0)]), (-0.1, -0.1, 0.1, 0.1)) is None
    v = ws(Schedule.from_segments([(5.0, 0), (0.2, 1)]), (-0.1, -0.1, 0.1, 0.1))
    assert v.time == pytest.approx(5.0 + math.asin(0.1), abs=1e-12) and "y_min" in v.reason
    v = ws(FULL_CCW, (1, 1, 5, 5))
    assert v.time == 0.0 and "starts outside" in v.reason


def test_radius_and_field_scale_the_circle():
    # R = 2, ω = (q/m)|B| = 0.5: the full turn takes 4π s and reaches x = 4 at t = 2π.
    v = ws(Schedule.from_segments([(4 * math.pi, 1)]), (-5, -5, 4 - 1e-9, 5), radius=np.array([2.0]),
           qm=np.array([0.25]), field=2.0)
    assert v.time == pytest.approx(2 * math.pi, abs=1e-3)
    assert ws(Schedule.from_segments([(4 * math.pi, 1)]), (-5, -5, 4, 5), radius=np.array([2.0]),
              qm=np.array([0.25]), field=2.0) is None


# ---- min_distance: certified -------------------------------------------------------------------

def passing_pair(c: float = 2.5, theta0: float = -0.7) -> np.ndarray:
    """Two CCW robots on unit circles about (0, 0) and (c, 0), mirror images: |P1 − P2|² =
    c² − 4c cos θ + 4 with θ = θ0 + t, so the minimum c − 2 is at t = −θ0."""
    return np.array([[math.cos(theta0), math.sin(theta0), theta0 - math.pi],
                     [c - math.cos(theta0), -math.sin(theta0), theta0]])


def test_two_robots_passing_at_a_known_distance_proved_above_and_violated_below():
    starts, s = passing_pair(), Schedule.from_segments([(2.3, 1)])
    assert distance_violation(starts, np.ones(2), np.ones(2), 1.0, s, 0.5 - 1e-9) is None
    v = distance_violation(starts, np.ones(2), np.ones(2), 1.0, s, 0.5 + 1e-9)
    assert v is not None and v.limit == "min_distance" and v.robots == (0, 1)
    assert v.time == pytest.approx(0.7, abs=1e-3) and "robots 1 and 2" in v.reason


def test_closest_approach_brackets_the_true_minimum():
    starts, s = passing_pair(), Schedule.from_segments([(2.3, 1)])
    a = closest_approach(starts, np.ones(2), np.ones(2), 1.0, s)
    assert a.complete and a.pair == (0, 1)
    assert a.lower <= 0.5 <= a.distance <= a.lower + 1e-9
    assert a.time == pytest.approx(0.7, abs=1e-3)


def test_a_third_robot_far_away_changes_nothing_and_the_start_itself_is_checked():
    starts = np.vstack([passing_pair(), [[50.0, 50.0, 0.0]]])
    s = Schedule.from_segments([(2.3, 1), (1.0, 0), (0.5, -1)])
    assert distance_violation(starts, np.ones(3), np.ones(3), 1.0, s, 0.5 + 1e-9).robots == (0, 1)
    v = distance_violation(starts, np.ones(3), np.ones(3), 1.0, s, 10.0)
    assert v.time == 0.0 and "start" in v.reason


def test_the_certified_bound_never_exceeds_a_densely_sampled_distance():
    rng = np.random.default_rng(3)
    n = 6
    starts = np.column_stack([rng.uniform(0, 4, n), rng.uniform(0, 4, n), rng.uniform(0, 2 * math.pi, n)])
    radius, qm = rng.uniform(0.5, 1.5, n), rng.uniform(0.6, 1.6, n)
    s = Schedule(rng.uniform(0.1, 1.5, 12), np.tile([1, -1, 0], 4))
    a = closest_approach(starts, radius, qm, 1.0, s)
    t = np.linspace(0.0, s.total_time, 40001)
    xy = states_at(starts, radius, qm, s.durations, s.signs.astype(float), t)[..., :2]
    i, j = np.triu_indices(n, 1)
    sampled = np.hypot(*np.moveaxis(xy[:, i] - xy[:, j], -1, 0)).min()
    assert a.complete and a.lower <= sampled + 1e-12 and a.distance <= sampled + 1e-6
    assert distance_violation(starts, radius, qm, 1.0, s, a.lower - 1e-9) is None
    assert distance_violation(starts, radius, qm, 1.0, s, a.distance + 1e-9) is not None


def test_twenty_robots_and_a_hundred_segments_are_checked_fast():
    rng = np.random.default_rng(1)
    n = 20
    starts = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(0, 2 * math.pi, n)])
    qm, radius = np.linspace(0.6, 1.6, n), np.ones(n)
    s = Schedule(rng.uniform(0.05, 1.0, 100), 1 - 2 * (np.arange(100) % 2))
    a = closest_approach(starts, radius, qm, 1.0, s)
    lo, hi = arc_boxes(Motion.of(starts, radius, qm, 1.0, s))
    box = (*(lo.min(axis=(0, 1)) - 1e-6), *(hi.max(axis=(0, 1)) + 1e-6))   # the robots' drift, just inside
    problem = Problem("fleet", starts, radius, qm, 1.0, starts[:, :2] + 1.0,
                      Limits(min_dwell=0.01, max_segments=100, workspace=box, min_distance=0.9 * a.distance))
    assert problem.limits.violation(problem, s) is None
    best = min(_timed(lambda: problem.limits.violation(problem, s)) for _ in range(3))
    assert best < 0.1, best


def _timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


# ---- the field: dwell and segment count ---------------------------------------------------------

def test_dwell_counts_field_on_segments_after_zero_arcs_merge_their_neighbours():
    merged = Schedule.from_segments([(0.3, 1), (0.0, -1), (0.4, 1), (2.0, -1)])
    assert dwell_violation(merged, 0.5) is None                        # 0.3 + 0.4 = 0.7
    short = Schedule.from_segments([(0.3, 1), (0.2, -1), (0.4, 1)])
    v = dwell_violation(short, 0.25)
    assert v.limit == "min_dwell" and v.time == pytest.approx(0.3) and "0.2 s" in v.reason
    assert dwell_violation(Schedule.from_segments([(1.0, 1), (0.1, 0), (1.0, -1)]), 0.5) is None


def test_segment_count_is_of_field_on_segments_of_the_compressed_schedule():
    s = Schedule.from_segments([(1.0, 1), (0.0, -1), (1.0, 1), (1.0, 0), (1.0, -1)])
    assert segment_violation(s, 2) is None
    v = segment_violation(s, 1)
    assert v.limit == "max_segments" and v.time == pytest.approx(3.0)


@pytest.mark.ros
def test_limits_violation_names_the_first_broken_limit_or_none():
    problem = Problem("goal", ORIGIN, 1.0, 1.0, 1.0, np.array([[2.0, 0.0]]),
                      Limits(min_dwell=1.0, max_segments=1, workspace=(-1, -1.5, 3, 1.5)))
    half = Schedule.from_segments([(math.pi, 1)])
    assert problem.limits.violation(problem, half) is None
    assert problem.limits.violation(problem, Schedule.from_segments([(0.5, 1), (2.0, -1)])).startswith("min_dwell")
    assert problem.limits.violation(problem, Schedule.from_segments([(1.5, 1), (1.5, -1)])).startswith("max_segments")
    assert problem.limits.violation(problem, FULL_CCW) is None
    tight = Problem("goal", ORIGIN, 1.0, 1.0, 1.0, np.array([[2.0, 0.0]]), Limits(workspace=(-1, -0.5, 3, 1.5)))
    assert tight.limits.violation(tight, half).startswith("workspace: robot 1 leaves")


# ---- the planners under min_dwell ---------------------------------------------------------------

def check_schedule(problem: Problem, res, min_dwell: float) -> None:
    """Propagated exactly: targets reached (or robots together) within 1e-9 R; every on-segment ≥ min_dwell."""
    end = propagate(problem.starts, problem.radius, problem.charge_to_mass, res.durations,
                    res.signs.astype(float) * problem.field_magnitude)[:, :2]
    ref = problem.goals if problem.goals is not None else end[:1]
    assert np.max(np.hypot(*(end - ref).T)) <= 1e-9 * problem.radius.max()
    c = res.schedule.compressed()
    assert c.durations.size and np.all(c.durations[c.signs != 0] >= min_dwell * (1 - 1e-12)), c.durations


def goal_problem(min_dwell: float, **limits) -> Problem:
    """The paper's goal (4, 4) scaled: R = 2, ω = (q/m)|B| = 1.5 (min_dwell in seconds is 1.5 × as many rad)."""
    return Problem("goal", ORIGIN, 2.0, 0.75, 2.0, np.array([[8.0, 8.0]]), Limits(min_dwell=min_dwell, **limits))


@pytest.mark.ros
def test_a_dwell_the_closed_form_optimum_meets_keeps_it_global():
    free = solve(goal_problem(0.0), "exact", p=3)
    res = solve(goal_problem(0.5), "exact", p=3)                      # shortest arc 0.927 rad = 0.62 s
    assert res.success and res.T == pytest.approx(free.T, rel=1e-12)
    assert "closed form" in res.message and "local" not in res.message
    check_schedule(goal_problem(0.5), res, 0.5)


@pytest.mark.ros
@pytest.mark.parametrize("method", ["exact", "sqp"])
def test_a_dwell_that_cuts_the_closed_form_gives_a_local_schedule_meeting_it(method):
    free = solve(goal_problem(0.0), "exact", p=3)
    res = solve(goal_problem(2.0), method, p=3)
    assert res.success, res.message
    check_schedule(goal_problem(2.0), res, 2.0)
    assert res.T >= free.T and "local" in res.message and res.lower_bound == pytest.approx(free.lower_bound)
    if method == "exact":
        assert "not the closed form's global" in res.message


@pytest.mark.parametrize("qm, method", [(1.0, "exact"), (1.0, "sqp"), (1.3, "sqp")])
def test_rendezvous_under_min_dwell(qm, method):
    problem = Problem("rendezvous", PAIR, np.ones(2), np.array([1.0, qm]), 1.0, None, Limits(min_dwell=1.5))
    res = solve(problem, method, p=2, starts=10)
    assert res.success, res.message
    check_schedule(problem, res, 1.5)


@pytest.mark.ros
def test_max_segments_bounds_the_closed_form_and_no_four_arc_slsqp_point_beats_it():
    # (Not 3 arcs: (4, 4) is at their exact reach, where the constraints are degenerate and SLSQP
    # can gain ~1e-7 within float feasibility.)
    res = solve(goal_problem(0.0, max_segments=4), "exact", p=3)
    assert res.success and np.count_nonzero(res.schedule.compressed().signs) <= 4
    assert res.T > solve(goal_problem(0.0), "exact", p=3).T
    signs = np.array([1.0, -1.0, 1.0, -1.0])
    found = 0
    for first in (1, -1):
        out = multistart(single_robot_constraint(0, 0, 0, 4, 4, first * signs), 4,
                         random_seeds(4, 30, np.random.default_rng(0)), 2 * math.pi)
        found += out.success
        assert not out.success or out.T / 1.5 >= res.T - 1e-9
    assert found


@pytest.mark.ros
@pytest.mark.parametrize("problem, words", [
    (goal_problem(0.0, max_segments=1), "max_segments = 1"),
    (goal_problem(1e7), "min_dwell = 1e+07 s"),
    (goal_problem(0.0, workspace=(1.0, 1.0, 9.0, 9.0)), "starts outside"),
    (goal_problem(0.0, workspace=(-5.0, -0.5, 10.0, 10.0)), "workspace: robot 1 leaves"),
    (Problem("rendezvous", PAIR, np.ones(2), np.ones(2), limits=Limits(min_distance=0.1)), "cannot hold"),
    (Problem("rendezvous", PAIR, np.ones(2), np.array([1.0, 1.3]), limits=Limits(min_distance=0.1)), "cannot hold"),
])
def test_an_impossible_limit_is_a_failed_result_saying_why(problem, words):
    res = solve(problem, p=3, starts=4, time_limit=2.0)  # (the workspace search gives up after it)
    assert not res.success and words in res.message, res.message


# ---- the command line ---------------------------------------------------------------------------

def microdubins(*args: str) -> tuple[int, str, str]:
    """``microdubins ARGS`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = cli.main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("argv", [("plan", "--start", "0", "0", "0", "--goal", "4", "4"),
                                  ("rendezvous", "--robot", "0", "0", "0", "--robot", "7", "0", "1.0471976")])
def test_cli_min_dwell(argv):
    code, out, _ = microdubins(*argv, "--p", "2", "--min-dwell", "2.5", "--json")
    d = json.loads(out)
    assert code == 0 and d["success"], d["message"]
    on = [t for t, s in zip(d["durations"], d["signs"], strict=True) if t > 0 and s != 0]
    assert on and min(on) >= 2.5 * (1 - 1e-12)
    for bad, words in (("-1", "must be from 0"), ("nan", "must be finite"), ("x", "not a number")):
        code, out, err = microdubins(*argv, "--min-dwell", bad)
        assert code == 2 and out == "" and len(err.splitlines()) == 1 and "--min-dwell" in err and words in err

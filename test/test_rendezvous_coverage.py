"""Rendezvous (paper IV-B, III-B eq. 12) and the coverage construction (III-A)."""
import math

import numpy as np
import pytest

from microdubins_ros.core.coverage import coverage_schedule
from microdubins_ros.core.model import RobotParams, RobotState
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.rendezvous import meeting_angle, meeting_point_on_bisector, plan_rendezvous
from microdubins_ros.core.time_scaling import meeting_constraint, multistart, random_seeds

PAPER_PAIR = [RobotState(0.0, 0.0, 0.0), RobotState(7.0, 0.0, math.pi / 3)]
PAPER_RENDEZVOUS = {
    2: (11.27, [4.01, 2.42, 2.42, 2.42]),
    3: (9.84, [3.51] + [1.27] * 5),
    4: (9.61, [3.34] + [0.90] * 7),
}


@pytest.mark.parametrize("p", sorted(PAPER_RENDEZVOUS))
def test_paper_two_robot_rendezvous(p):
    T, theta = PAPER_RENDEZVOUS[p]
    res = plan_rendezvous(PAPER_PAIR, RobotParams(1.0), p)
    assert res.success, res.message
    assert round(res.T, 2) == T
    assert np.round(res.theta, 2).tolist() == theta
    assert res.residual < 1e-9
    assert res.dubins_bound <= res.T


def test_reduction_agrees_with_direct_sqp_on_eq18():
    """The direct two-robot NLP (eq. 18) from many starts finds nothing shorter."""
    p = 3
    signs = 1.0 - 2.0 * (np.arange(2 * p) % 2)
    states0 = np.array([[s.x, s.y, s.alpha] for s in PAPER_PAIR])
    ref = multistart(meeting_constraint(states0, np.ones(2), np.ones(2), signs), 2 * p,
                     random_seeds(2 * p, 15, np.random.default_rng(1)), 2 * math.pi)
    exact = plan_rendezvous(PAPER_PAIR, RobotParams(1.0), p)
    assert ref.success and exact.T <= ref.T + 1e-7


def test_three_identical_robots_meet_when_consistent():
    rng = np.random.default_rng(5)
    D = complex(2.0, 3.0)  # common unit displacement we build the start states from
    meet = complex(1.0, -1.0)
    radii = [1.0, 0.7, 1.4]
    starts = []
    for r in radii:
        a = rng.uniform(-math.pi, math.pi)
        z = meet - r * complex(math.cos(a), math.sin(a)) * D
        starts.append(RobotState(z.real, z.imag, a))
    res = plan_rendezvous(starts, [RobotParams(r) for r in radii], 4)
    assert res.success, res.message
    assert res.residual < 1e-9
    assert res.meeting_point == pytest.approx((1.0, -1.0), abs=1e-9)


def test_three_robots_inconsistent_is_impossible():
    with pytest.raises(ValueError, match="impossible"):
        plan_rendezvous(PAPER_PAIR + [RobotState(3.0, 3.0, 1.0)], RobotParams(1.0), 3)


def test_lockstep_robots_apart_never_meet():
    with pytest.raises(ValueError, match="lockstep"):
        plan_rendezvous([RobotState(0, 0, 0.5), RobotState(2, 0, 0.5)], RobotParams(1.0), 3)


def test_heterogeneous_rates_use_sqp_and_meet():
    res = plan_rendezvous(PAPER_PAIR, [RobotParams(1.0, 1.0), RobotParams(1.0, 1.3)], 3)
    assert res.success and res.residual < 1e-7
    assert "different rates" in res.message


def test_eq12_meeting_angle_matches_geometry():
    p1, p2 = np.array([0.0, 0.0]), np.array([6.0, 0.0])
    for h in (0.5, 1.0, 3.0, 10.0):
        d = np.array(meeting_point_on_bisector(p1, p2, h))
        # second tangent from P2 to the circle about D of radius h: reflect PM across line P2-D
        u = (d - p2) / np.linalg.norm(d - p2)
        pm = 0.5 * (p1 + p2)
        pn = p2 + 2 * np.dot(pm - p2, u) * u - (pm - p2)
        assert np.linalg.norm(pn - d) == pytest.approx(h)
        v1, v2 = p2 - p1, pn - p2
        beta = math.acos(np.dot(v1, v2) / np.linalg.norm(v1) / np.linalg.norm(v2))
        assert meeting_angle(h, 3.0) == pytest.approx(beta)
    assert meeting_angle(1e12, 3.0) == pytest.approx(0.0, abs=1e-9)  # far away: never meet


@pytest.mark.parametrize("seed", range(4))
def test_coverage_lands_on_random_targets(seed):
    rng = np.random.default_rng(seed)
    for i in range(250):
        R = rng.uniform(0.2, 3.0)
        start = RobotState(*rng.uniform(-5, 5, 2), rng.uniform(-7, 7))
        near = i % 2 == 0
        goal = (np.array([start.x, start.y]) + rng.uniform(-2.5 * R, 2.5 * R, 2)) if near \
            else rng.uniform(-60, 60, 2)
        sch = coverage_schedule(start, tuple(goal), R, first_sign=1 if i % 3 else -1)
        end = propagate(start.as_array()[None], R, 1.0, sch.durations, sch.signs.astype(float))[0]
        assert math.hypot(*(end[:2] - goal)) <= 1e-9 * R
        assert np.all(np.abs(np.diff(sch.compressed().signs)) == 2)  # only true switches


def test_coverage_is_feasible_not_better_than_optimal():
    start, goal = RobotState(0, 0, 0), (4.0, 4.0)
    sch = coverage_schedule(start, goal, 1.0)
    from microdubins_ros.core.planning import plan_min_time
    n_arcs = len(sch.compressed())
    opt = plan_min_time(start, goal, p=math.ceil(n_arcs / 2), free_first=True)
    assert opt.T <= sch.total_time + 1e-9


@pytest.mark.slow
def test_heterogeneous_auto_p_raises_p_while_it_pays():
    robots = [RobotParams(1.0, 1.0), RobotParams(1.0, 1.3)]
    auto = plan_rendezvous(PAPER_PAIR, robots, "auto", p_max=6)
    assert auto.success and auto.method == "sqp" and 1 <= auto.p <= 6
    if auto.p < 6:  # stopped because one more p gained no more than p_tol (or found nothing better)
        more = plan_rendezvous(PAPER_PAIR, robots, auto.p + 1)
        assert not (more.success and auto.T - more.T > 1e-3 * auto.T)

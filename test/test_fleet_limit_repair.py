"""How the fleet planner meets limits the LP's walks ignore: short segments lengthened to the
dwell limit, and workspace/distance limits as sampled SLSQP constraints (core/planning/
path_constraints) — their closed-form points and Jacobians against exact propagation and
finite differences, and a mended breach checked by the exact limit code."""
from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest

from microdubins_ros.core.planning import Limits, Problem, fleet_candidate, fleet_few_arcs, fleet_plan, fleet_walks
from microdubins_ros.core.planning.fleet_bound import RangeSearch
from microdubins_ros.core.planning.limits import Motion, arc_boxes
from microdubins_ros.core.planning.path_constraints import (
    PathPenalty,
    centres_and_jacobian,
    limit_polish,
    sample_points,
)
from microdubins_ros.core.propagation import boundary_states

# three robots of the benchmark's "dwell" suite (instance 0): their best walk has segments
# shorter than 0.3 s
STARTS = np.array([[3.242679762645715, 6.360239593235283, 2.553151426937517],
                   [3.329080178577597, 2.13013944268444, 0.328124221465119],
                   [4.42881555508706, 9.24288052403481, 1.6629056806607467]])
RATES = np.array([1.380466948994017, 0.9543777304582014, 0.6334451598866639])
GOALS = np.array([[2.348597664050741, 9.260044793468722], [3.228736813680299, 0.17561465025665268],
                  [6.494473405170541, 9.851719206884821]])


def _random_arcs(seed: int, n: int = 7, robots: int = 3):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.05, 2.0, n)
    signs = 1.0 - 2.0 * (np.arange(n) % 2)
    starts = np.column_stack([rng.uniform(0, 5, (robots, 2)), rng.uniform(-3, 3, robots)])
    return theta, signs, starts, rng.uniform(0.5, 1.5, robots), rng.uniform(0.6, 1.6, robots)


@pytest.mark.parametrize("seed", [0, 1])
def test_sampled_points_and_centres_are_exact_with_their_jacobians(seed):
    theta, signs, starts, radius, omega = _random_arcs(seed)
    f = np.array([0.25, 0.5, 1.0])
    pts, jac = sample_points(theta, signs, starts, radius, omega, f)
    for k in range(theta.size):  # the point at fraction f of arc k: propagate to it exactly
        for i, frac in enumerate(f):
            end = boundary_states(starts, radius, omega, np.r_[theta[:k], frac * theta[k]], signs[:k + 1])[-1]
            np.testing.assert_allclose(pts[k, i], end[:, :2], atol=1e-12)
    _, _, centres, cjac = centres_and_jacobian(theta, signs, starts, radius, omega)
    eps = 1e-6
    for j in range(theta.size):
        e = np.zeros(theta.size)
        e[j] = eps
        num = (sample_points(theta + e, signs, starts, radius, omega, f)[0]
               - sample_points(theta - e, signs, starts, radius, omega, f)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[..., j], num, atol=1e-7)
        num_c = (centres_and_jacobian(theta + e, signs, starts, radius, omega)[2]
                 - centres_and_jacobian(theta - e, signs, starts, radius, omega)[2]) / (2 * eps)
        np.testing.assert_allclose(cjac[..., j], num_c, atol=1e-7)


def test_a_dwell_limit_lengthens_the_walks_short_segments():
    """Removing the best walk's short segments leaves as many durations as constraints (no
    projection converges); lengthening them to min_dwell keeps the walk and its length."""
    p = Problem("fleet", STARTS, 1.0, RATES, 1.0, GOALS, limits=Limits(min_dwell=0.3))
    search = RangeSearch(fleet_plan.targeted_robots(p), 8 * math.pi / RATES.min())
    search.run(5.0)
    found = search.best
    theta, first = fleet_walks.walk_from(found, RATES.max(), fleet_walks.FINE_TURN, None, 0.3)
    assert theta.min() < 0.3
    dropped, first_d = fleet_walks.drop_short(theta, first, 0.3)
    assert dropped.size <= 2 * 3 and fleet_walks.polish(p, dropped, first_d, 0.3) is None
    cand = fleet_walks.dwell_polish(p, theta, first, 0.3)
    assert cand is not None and cand.theta.min() >= 0.3 - 1e-12
    assert p.limits.violation(p, cand.schedule) is None
    assert fleet_candidate.TerminalConstraint(p, cand.theta.size, first).residual(cand.theta) <= 1e-10
    assert cand.T <= 1.15 * found.value  # the limit costs little here; the bound ignores it


@functools.cache
def _few_arcs_candidate() -> tuple[Problem, fleet_candidate.Candidate]:
    """A few-arc schedule of the three robots (computed once for the module)."""
    import time
    base = Problem("fleet", STARTS, 1.0, RATES, 1.0, GOALS)
    # (its seeds end the search in about 1 s here; the deadline is far enough that a loaded
    # machine gets the same candidate)
    cand, _ = fleet_few_arcs.few_arcs(base, time.perf_counter() + 30.0, np.random.default_rng(0), seeds=2)
    assert cand is not None
    return base, cand


@pytest.mark.parametrize("body", [0.0, 0.05])
def test_limit_polish_mends_a_small_workspace_breach_exactly(body):
    """A few-arc schedule's exact path box, shrunk by 0.05 m on one wall: the schedule breaks
    the new workspace; the mended one respects it (exact check) and still reaches every target.
    With a body radius of 0.05 m the box is grown by it on the other three walls instead (the
    robots' discs must stay inside: the same breach)."""
    base, cand = _few_arcs_candidate()
    lo, hi = arc_boxes(Motion.of(base.starts, base.radius, base.charge_to_mass, 1.0, cand.schedule))
    box = np.r_[lo.reshape(-1, 2).min(0), hi.reshape(-1, 2).max(0)]
    box[2] -= 0.05 - body
    box[[0, 1]] -= body
    box[3] += body
    p = replace(base, limits=Limits(workspace=tuple(box)), body_radius=body)
    assert p.limits.violation(p, cand.schedule) is not None
    c = fleet_candidate.TerminalConstraint(p, cand.theta.size, cand.first)
    x = limit_polish(p, c, cand.theta, cand.first)
    assert x is not None
    mended = fleet_candidate.Candidate(x, cand.first, float(x.sum())).schedule
    assert p.limits.violation(p, mended) is None
    assert c.residual(x) <= 1e-9


@pytest.mark.parametrize("limits", [Limits(workspace=(0.5, 0.5, 4.5, 4.5)), Limits(min_distance=1.5)])
def test_path_penalty_is_a_hinge_with_its_jacobian(limits):
    """``PathPenalty``: 0 where the sampled points (and, for a workspace, the swept extremes)
    respect the limit, negative where they break it, its Jacobian the finite differences'."""
    theta, signs, starts, radius, omega = _random_arcs(3)
    p = Problem("fleet", starts, radius, omega, 1.0, starts[:, :2] + 0.5, limits=limits)
    pen = PathPenalty(p, theta.size, 1)
    val, jac = pen(theta)
    assert np.all(val <= 0) and np.any(val < 0) and np.all(jac[val == 0] == 0)
    eps = 1e-7
    for j in range(theta.size):
        e = np.zeros(theta.size)
        e[j] = eps
        num = (pen(theta + e)[0] - pen(theta - e)[0]) / (2 * eps)
        smooth = (pen(theta + e)[0] < 0) == (pen(theta - e)[0] < 0)  # off the hinge's kink
        np.testing.assert_allclose(jac[smooth, j], num[smooth], atol=1e-5)
    roomy = replace(p, limits=Limits(workspace=(-50.0, -50.0, 50.0, 50.0)) if limits.workspace
                    else Limits(min_distance=1e-6))
    assert np.all(PathPenalty(roomy, theta.size, 1)(theta)[0] == 0)


def test_perturbed_starts_stay_near_the_schedule_above_the_dwell():
    rng = np.random.default_rng(0)
    theta = np.array([1.0, 0.0, 2.0, 0.5])
    starts = np.array([fleet_few_arcs.perturbed(theta, rng, 0.1) for _ in range(200)])
    assert starts.min() >= 0.1 and np.all(starts[:, 1] > 0)  # a zero duration may grow back
    ratio = np.median(starts[:, [0, 2, 3]] / theta[[0, 2, 3]], axis=0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.1)


def test_fewer_segments_cuts_the_shortest_and_keeps_the_signs_alternating():
    theta = np.array([1.0, 0.1, 2.0, 0.2, 3.0, 0.05, 1.5])
    cut, first = fleet_few_arcs.fewer_segments(theta, 1, 4)  # 0.05 goes (3 and 1.5 merge), then 0.1 (1 and 2)
    np.testing.assert_allclose(cut, [3.0, 0.2, 4.5])
    assert first == 1
    again, first2 = fleet_few_arcs.fewer_segments(theta, -1, theta.size)
    np.testing.assert_array_equal(again, theta)
    assert first2 == -1

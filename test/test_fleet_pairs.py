"""The near-identical pair bound (core/planning/fleet_pairs): never above the length of a walk
that reaches the targets (targets set by random walks, far out on the ψ-line), close to it where
the walk is the bound's own (out to M, zig-zag there), and never above the fleet planner's T."""
from __future__ import annotations

import numpy as np
import pytest

from microdubins_ros.core.planning import Problem, solve
from microdubins_ros.core.planning.fleet_bound import Robots
from microdubins_ros.core.planning.fleet_pairs import pair_bound, pair_value
from microdubins_ros.core.planning.fleet_plan import targeted_robots
from microdubins_ros.core.psi_walk import walk_displacement


def random_walk(rng: np.random.Generator, kind: int, star: float) -> np.ndarray:
    """Turning points from ψ = 0: out to M and zig-zag there; a random walk; both sides then zig-zags."""
    if kind == 0:
        m = star * rng.uniform(0.3, 2.0) * rng.choice([-1, 1])
        z = rng.uniform(0.0, 1.0)
        return np.r_[0.0, np.ravel([[m, m - z] for _ in range(int(rng.integers(1, 200)))]), m]
    if kind == 1:
        return np.cumsum(np.r_[0.0, rng.normal(0.0, star / 5, 60)])
    a, b = -star * rng.uniform(0, 1.5), star * rng.uniform(0, 1.5)
    return np.r_[0.0, a, b, np.ravel([[b, b - 0.3] for _ in range(int(rng.integers(1, 50)))])]


def test_the_pair_bound_never_exceeds_a_walk_that_reaches_the_targets():
    """Two robots (any radii, Δω from 1e-4 to 0.1): targets where a random walk ends; its length
    is a feasible T, so the bound must not exceed it; the bound's own walks come close to it."""
    rng = np.random.default_rng(7)
    own = []
    for trial in range(300):
        dw = 10 ** rng.uniform(-4, -1)
        w = np.array([rng.uniform(0.5, 1.5), 0.0])
        w[1] = w[0] + dw
        r = rng.uniform(0.2, 2.0, 2)
        starts = np.c_[rng.uniform(-5, 5, (2, 2)), rng.uniform(-np.pi, np.pi, 2)]
        turns = random_walk(rng, trial % 3, np.sqrt(rng.uniform(0.1, 5.0) / dw))
        T = float(np.sum(np.abs(np.diff(turns))))
        bound = pair_bound(Robots(starts, r, w, walk_displacement(starts, r, w, turns))).value
        assert 0.0 <= bound <= T * (1 + 1e-9), (trial, bound, T)
        if trial % 3 == 0:
            own.append(bound / T)
    assert max(own) > 0.9  # the bound is tight for the walks it describes


def test_pair_value_limits():
    """No separation needed, or equal rates: nothing; |Δ| / Δω large: about 2 √(|Δ| / Δω)."""
    assert pair_value(0.0, 1e-3, 1.0, 1.001) == 0.0
    assert pair_value(1.0, 0.0, 1.0, 1.0) == 0.0
    v = pair_value(2.0, 1e-6, 1.0, 1.0 + 1e-6)
    assert 0.97 * 2 * np.sqrt(2.0 / 1e-6) <= v <= 2 * np.sqrt(2.0 / 1e-6)


@pytest.mark.parametrize("dw, seed", [(1e-2, 1), (1e-3, 3)])
def test_the_pair_bound_is_below_the_planners_schedule_and_the_reported_bound(dw, seed):
    """Two robots with Δω small: the planner's bound converges (brackets the optimum), so the
    pair bound must lie below its T; the reported bound is at least the pair bound."""
    rng = np.random.default_rng(seed)
    starts = np.c_[rng.uniform(0, 4, (2, 2)), rng.uniform(-np.pi, np.pi, 2)]
    p = Problem("fleet", starts, 1.0, np.array([1.0, 1.0 + dw]), 1.0, starts[:, :2] + rng.uniform(-2, 2, (2, 2)))
    pair = pair_bound(targeted_robots(p)).value
    res = solve(p, "lp", time_limit=3.0)
    assert res.success, res.message
    assert 0.5 * res.T < pair <= res.lower_bound * (1 + 1e-9) <= res.T * (1 + 1e-9)

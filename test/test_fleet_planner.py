"""The fleet planner (core/planning/fleet_lp + fleet_bound): every robot to its own target, with
a certified lower bound — checked against exact propagation, the single-robot Dubins limit, and
schedules found independently by the time-scaled SLSQP."""
from __future__ import annotations

import numpy as np
import pytest

from microdubins_ros.core.dubins import dubins_point_bound
from microdubins_ros.core.planning import Problem, solve
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.time_scaling import end_points_and_jacobian, multistart, random_seeds


def instance(n: int, seed: int) -> Problem:
    """Starts in a 10 × 10 box, targets within 3 m, R = 1, turn rates spread over [0.6, 1.6]."""
    rng = np.random.default_rng(seed)
    starts = np.column_stack([rng.uniform(0, 10, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    rates = 0.6 + np.arange(n) / max(1, n) + rng.uniform(0, 0.05, n)
    return Problem("fleet", starts, 1.0, rates, 1.0, starts[:, :2] + rng.uniform(-3, 3, (n, 2)))


@pytest.mark.parametrize("seed", [0, 1])
def test_one_robot_bound_never_exceeds_the_dubins_limit(seed):
    """For one robot the optimum over all switch budgets is the Dubins bound (zig-zags approach
    straight runs): a valid lower bound can never exceed it, and no schedule beats it."""
    p = instance(1, seed)
    res = solve(p, "lp", time_limit=1.0)
    x0, y0, a0 = p.starts[0]
    dubins = dubins_point_bound(x0, y0, a0, *p.goals[0]) / p.omega[0]
    assert res.success and res.residual <= 1e-9
    assert res.lower_bound <= dubins + 1e-9 <= res.T + 2e-9


@pytest.mark.parametrize("n, seed", [(2, 3), (3, 4)])
def test_every_robot_reaches_its_target_and_the_bound_holds(n, seed):
    p = instance(n, seed)
    res = solve(p, time_limit=3.0)  # "auto": the fleet kind's one planner
    assert res.success and res.method == "lp" and res.bound_kind == "lp", res.message
    end = propagate(p.starts, p.radius, p.charge_to_mass, res.durations, res.signs.astype(float) * p.field_magnitude)
    assert np.max(np.hypot(*(end[:, :2] - p.goals).T)) <= 1e-9
    assert 0 < res.lower_bound <= res.T and res.gap < 0.05, res.to_dict()
    # every schedule SLSQP finds from random starts is a walk too: none may beat the bound
    for k in (2 * n, 2 * n + 2):
        signs = 1.0 - 2.0 * (np.arange(k) % 2)

        def constraint(theta, signs=signs):
            e, jac = end_points_and_jacobian(theta, signs, p.starts, p.radius, p.omega)
            return (e - p.goals).reshape(-1), jac.reshape(-1, theta.size)
        out = multistart(constraint, k, random_seeds(k, 10, np.random.default_rng(seed), 12.0), 12.0)
        if out.success:
            assert out.T >= res.lower_bound - 1e-9


def test_robots_turning_at_one_rate_need_consistent_targets():
    starts = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    inconsistent = Problem("fleet", starts, 1.0, 1.0, 1.0, np.array([[1.0, 1.0], [5.0, -2.0]]))
    with pytest.raises(ValueError, match="turn at the same rate"):
        solve(inconsistent)


def test_cli_plans_a_problem_file_and_names_a_bad_field(tmp_path):
    import json

    from helpers import microdubins
    good = tmp_path / "fleet.yaml"
    good.write_text("field_magnitude: 1.0\nrobots:\n"
                    "  - {name: r1, x: 0.0, y: 0.0, alpha: 0.0, radius: 1.0, charge_to_mass: 1.0, target: [2.0, 1.0]}\n"
                    "  - {name: r2, x: 3.0, y: 1.0, yaw: 0.5, radius: 0.5, charge_to_mass: 1.3, target: [4.0, 0.0]}\n")
    out = microdubins("fleet", str(good), "--json", "--time-limit", "1")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["success"] and res["names"] == ["r1", "r2"] and res["residual"] <= 1e-9
    assert set(res) >= {"T", "durations", "signs", "switch_times", "final_states", "lower_bound", "gap",
                        "message", "solve_time"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, radius: -1, target: [1, 1]}\n")
    out = microdubins("fleet", str(bad))
    assert out.returncode == 2 and out.stderr.strip().endswith("robots[0].radius must be a positive finite number, got -1")

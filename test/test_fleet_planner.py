"""The fleet planner (core/planning/fleet_plan + fleet_bound): every robot to its own target, with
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


@pytest.mark.ros
def test_cli_plans_a_problem_file_and_names_a_bad_field(tmp_path):
    import json

    from helpers import microdubins
    good = tmp_path / "fleet.yaml"
    good.write_text("field_magnitude: 1.0\nrobots:\n"
                    "  - {name: r1, x: 0.0, y: 0.0, alpha: 0.0, radius: 1.0, charge_to_mass: 1.0, target: [2.0, 1.0]}\n"
                    "  - {name: r2, x: 3.0, y: 1.0, yaw: 0.5, radius: 0.5, charge_to_mass: 1.3, target: [4.0, 0.0]}\n"
                    "  - {name: r3, x: 6.0, y: 0.0, alpha: 1.0, radius: 1.0, charge_to_mass: 0.7}\n"
                    "limits: {min_dwell: 0.1, max_segments: 200, workspace: [-10, -10, 10, 10], min_distance: 0.2}\n")
    out = microdubins("fleet", str(good), "--json", "--time-limit", "1")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["success"] and res["names"] == ["r1", "r2", "r3"] and res["residual"] <= 1e-9
    assert min(d for d, s in zip(res["durations"], res["signs"], strict=True) if s) >= 0.1 - 1e-12
    assert res["goal"][2] == [None, None]  # the free robot
    assert set(res) >= {"T", "durations", "signs", "switch_times", "final_states", "lower_bound", "gap",
                        "message", "solve_time"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, radius: -1, target: [1, 1]}\n")
    out = microdubins("fleet", str(bad))
    assert out.returncode == 2
    assert out.stderr.strip().endswith("robots[0].radius must be a positive finite number, got -1")
    bad.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, target: [1, 1]}\nlimits: {min_dwell: -1}\n")
    out = microdubins("fleet", str(bad))
    assert out.returncode == 2 and out.stderr.strip().endswith("limits.min_dwell must be a finite number >= 0, got -1")


def test_a_free_robot_rides_along_and_loosens_the_bound():
    """A robot without a target constrains nothing: the targeted ones arrive, and the bound of the
    looser problem cannot exceed a schedule that also meets the free robot's target."""
    full = instance(3, 5)
    goals = full.goals.copy()
    goals[2] = np.nan
    free = Problem("fleet", full.starts, full.radius, full.charge_to_mass, 1.0, goals)
    res_free, res_full = solve(free, time_limit=2.0), solve(full, time_limit=2.0)
    assert res_free.success and res_full.success, (res_free.message, res_full.message)
    end = propagate(free.starts, free.radius, free.charge_to_mass, res_free.durations,
                    res_free.signs.astype(float))
    assert np.max(np.hypot(*(end[:2, :2] - goals[:2]).T)) <= 1e-9
    assert res_free.lower_bound <= res_full.T + 1e-9
    assert res_free.lower_bound <= res_free.T


def _samples(p: Problem, res, per_segment: int = 400) -> np.ndarray:
    """(K, N, 2): every robot's position at many times of every segment (a check independent of
    the exact limit code: sampling can only miss a violation, never invent one)."""
    from microdubins_ros.core.propagation import arc
    out, state = [], p.starts.copy()
    f = np.linspace(0.0, 1.0, per_segment)[:, None]
    for duration, sign in zip(res.durations, res.signs.astype(float), strict=True):
        turn = sign * p.omega * duration  # (N,) radians this segment
        out.append(arc(state[None], p.radius, f * turn[None])[..., :2])
        state = arc(state, p.radius, turn)
    return np.concatenate(out)


@pytest.mark.parametrize("limit", ["min_dwell", "max_segments", pytest.param("workspace", marks=pytest.mark.slow),
                                   pytest.param("min_distance", marks=pytest.mark.slow)])
def test_every_limit_holds_on_the_returned_schedule(limit):
    from dataclasses import replace

    from microdubins_ros.core.planning import Limits
    base = instance(3, 6)
    box = np.concatenate([np.minimum(base.starts[:, :2].min(0), base.goals.min(0)) - 3.5,
                          np.maximum(base.starts[:, :2].max(0), base.goals.max(0)) + 3.5])
    limits = {"min_dwell": Limits(min_dwell=0.3), "max_segments": Limits(max_segments=12),
              "workspace": Limits(workspace=tuple(box)), "min_distance": Limits(min_distance=0.3)}[limit]
    p = replace(base, limits=limits)
    # The planner's search is bounded by wall time: under a workspace limit this case needed more
    # than 3 s on a machine running two test suites at once (a second copy got a third of a core).
    res = solve(p, time_limit=6.0 if limit in ("workspace", "min_distance") else 3.0)
    assert res.success, res.message
    assert res.residual <= 1e-9 and 0 < res.lower_bound <= res.T
    on = res.durations[res.signs != 0]
    if limit == "min_dwell":
        assert on.min() >= 0.3 - 1e-12
    elif limit == "max_segments":
        assert on.size <= 12
    elif limit == "workspace":
        xy = _samples(p, res)
        assert np.all(xy >= box[:2] - 1e-9) and np.all(xy <= box[2:] + 1e-9)
    else:
        xy = _samples(p, res)
        gaps = [np.hypot(*(xy[:, i] - xy[:, j]).T).min() for i in range(3) for j in range(i + 1, 3)]
        assert min(gaps) >= 0.3 - 1e-9


def test_a_start_that_breaks_a_limit_is_reported():
    from dataclasses import replace

    from microdubins_ros.core.planning import Limits
    base = instance(2, 7)
    x, y = base.starts[0, :2]
    res = solve(replace(base, limits=Limits(workspace=(x + 0.5, y - 1.0, x + 5.0, y + 1.0))), time_limit=1.0)
    assert not res.success and "start" in res.message and "workspace" in res.message


def test_nearly_equal_turn_rates_are_named():
    starts = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    p = Problem("fleet", starts, 1.0, [1.0, 1.001], 1.0, np.array([[1.0, 1.0], [6.0, -1.0]]))
    res = solve(p, time_limit=1.0)
    assert "nearly the same rate (Δω = 0.001 rad/s)" in res.message and "π/Δω = 3.14e+03 s" in res.message


@pytest.mark.slow
def test_readme_shows_what_the_bundled_problem_prints():
    """The README's fleet figures are this command's output.  The search uses its whole budget
    (10 s by default) and gives the same result with any budget from 10 s on an idle machine up
    (20 and 30 s measured); 20 s here, so that a loaded machine's share of a core still gets there
    (a run with the machine three times oversubscribed stopped at a 27-segment schedule)."""
    from pathlib import Path

    from helpers import microdubins
    root = Path(__file__).resolve().parent.parent
    out = microdubins("fleet", str(root / "config" / "fleet_problem.yaml"), "--time-limit", "20")
    assert out.returncode == 0, out.stderr
    import re
    readme = (root / "README.md").read_text()
    error = re.compile(r"largest terminal error (\S+) m")  # rounding noise: checked, not compared
    for line in out.stdout.strip().splitlines():
        if error.search(line):
            assert float(error.search(line).group(1)) <= 1e-9
        assert error.sub("", line) in error.sub("", readme), line


def test_without_highspy_the_planner_falls_back_to_linprog():
    """highspy has no rosdep key: a ROS install without it still plans (scipy's linprog)."""
    import subprocess
    import sys
    code = ("import sys; sys.modules['highspy'] = None\n"
            "import numpy as np\n"
            "from microdubins_ros.core.planning import Problem, solve\n"
            "import microdubins_ros.core.planning.fleet_bound as fb\n"
            "assert fb.highspy is None\n"
            "s = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.5]])\n"
            "r = solve(Problem('fleet', s, 1.0, [1.0, 1.4], 1.0, s[:, :2] + [[1.0, 1.0], [-1.0, 1.5]]), time_limit=3)\n"
            "assert r.success and r.residual <= 1e-9 and 0 < r.lower_bound <= r.T, r.message\n"
            "print('ok', r.T, r.lower_bound)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr


@pytest.mark.parametrize("scale", [1.0, 1e-4])
def test_targets_one_arc_away_take_one_arc_at_any_scale(scale):
    """The LP's ranges are isolated points when one arc suffices (no mass to place): the few-arc
    fallback finds it; lengths are dimensionless inside, so micro-robots plan like metre ones."""
    from microdubins_ros.core.propagation import propagate
    starts = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.4]]) * [scale, scale, 1.0]
    qm = np.array([1.0, 1.4])
    end = propagate(starts, scale, qm, np.array([1.0]), np.array([1.0]))  # one 1 s arc, field +1
    res = solve(Problem("fleet", starts, scale, qm, 1.0, end[:, :2]), time_limit=2.0)
    assert res.success and abs(res.T - 1.0) <= 1e-9, res.message
    assert res.residual <= 1e-9 * scale and res.lower_bound <= res.T


def test_more_constraints_than_durations_never_reach_slsqp():
    """scipy 1.17's SLSQP corrupts its heap (the process aborts: "double free") when there are
    more equality constraints than variables; solve_sqp answers those by least squares."""
    import subprocess
    import sys
    code = ("import numpy as np\n"
            "from microdubins_ros.core.time_scaling import solve_sqp\n"
            "rng = np.random.default_rng(0)\n"
            "for k in range(300):\n"
            "    n = int(rng.integers(1, 4)); A = rng.normal(size=(20, n)); b = A @ rng.uniform(0, 1, n)\n"
            "    x, nit, msg = solve_sqp(lambda x: (A @ x - b, A), n, rng.uniform(0, 1, n), 10.0)\n"
            "    assert np.max(np.abs(A @ x - b)) < 1e-9, (k, msg)\n"
            "print('survived')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "survived" in out.stdout, out.stderr[-500:]


@pytest.mark.parametrize("lo, hi", [(-7.3, 4.1), (0.013, 0.02), (-30.0, -29.5), (-1e-3, 2e-3)])
def test_the_certification_lattice_covers_any_interval(lo, hi):
    """The cached lattice gives λ·c(ψ) at both ends of any interval and at points no more than
    h apart between them (what the curvature term of the bound assumes), equal to the columns
    computed afresh — also past the span cached so far."""
    from microdubins_ros.core.planning.fleet_bound import Lattice
    from microdubins_ros.core.planning.fleet_plan import targeted_robots
    robots = targeted_robots(instance(3, 5))
    lattice = Lattice(robots)
    lattice.values(np.ones(6), -1.0, 1.0)  # a small cache first: the others must grow it
    lam = np.random.default_rng(0).normal(size=6)
    psi, g = lattice.values(lam, lo, hi)
    assert psi[0] == lo and psi[-1] == hi and np.all(np.diff(psi) >= 0)
    assert np.max(np.diff(psi)) <= lattice.h * (1 + 1e-12)
    np.testing.assert_allclose(g, lam @ robots.columns(psi), rtol=0, atol=1e-12)


def test_few_arc_fits_run_on_a_scipy_without_least_squares_callbacks(monkeypatch):
    """scipy < 1.16 (Ubuntu 24.04 has 1.11) takes no ``callback`` in least_squares: the fits
    then run without the early stop, and a problem that needs them is still solved."""
    from dataclasses import replace

    from scipy.optimize import least_squares

    from microdubins_ros.core.planning import Limits, fleet_few_arcs
    calls = []

    def old_least_squares(fun, x0, jac="2-point", bounds=(-np.inf, np.inf), method="trf", ftol=1e-8, xtol=1e-8,
                          gtol=1e-8, x_scale=1.0, loss="linear", f_scale=1.0, diff_step=None, tr_solver=None,
                          tr_options=None, jac_sparsity=None, max_nfev=None, verbose=0, args=(), kwargs=None):
        calls.append(1)
        return least_squares(fun, x0, jac=jac, bounds=bounds, method=method, ftol=ftol, xtol=xtol, gtol=gtol,
                             max_nfev=max_nfev)
    monkeypatch.setattr(fleet_few_arcs, "least_squares", old_least_squares)
    monkeypatch.setattr(fleet_few_arcs, "_LSQ_CALLBACK", "callback" in __import__("inspect").signature(
        old_least_squares).parameters)
    assert fleet_few_arcs.stalled() == {}
    p = replace(instance(3, 6), limits=Limits(max_segments=10))
    res = solve(p, time_limit=1.5)
    assert calls and res.success and res.residual <= 1e-9 and np.count_nonzero(res.signs) <= 10

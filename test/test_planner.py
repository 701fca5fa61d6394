"""The minimum-time planner against the paper's section IV numbers and a many-start SQP."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from microdubins_ros.core.dubins import dubins_point_bound
from microdubins_ros.core.model import RobotParams
from microdubins_ros.core.planning import plan_min_time
from microdubins_ros.core.planning.point_exact import smallest_p
from microdubins_ros.core.time_scaling import end_points_and_jacobian, multistart, random_seeds, single_robot_constraint

# Paper IV-A: (0, 0), α0 = 0 → (4, 4), R = 1.
PAPER_SINGLE = {
    2: (8.14, [3.43, 1.57, 1.57, 1.57]),
    3: (7.78, [3.14] + [0.93] * 5),
    4: (7.69, [3.02] + [0.67] * 7),
}


@pytest.mark.parametrize("p", sorted(PAPER_SINGLE))
@pytest.mark.parametrize("method", ["exact", "sqp"])
def test_paper_single_robot(p, method):
    T, theta = PAPER_SINGLE[p]
    res = plan_min_time((0.0, 0.0, 0.0), (4.0, 4.0), RobotParams(1.0), p, method=method)
    assert res.success, res.message
    assert round(res.T, 2) == T
    assert np.round(res.theta, 2).tolist() == theta
    assert res.first_sign == 1
    assert res.residual < 1e-9
    assert res.switch_times == pytest.approx(np.cumsum(res.theta)[:-1])
    assert res.dubins_bound <= res.T and res.gap == pytest.approx(res.T / res.dubins_bound - 1)


def test_cli_json_paper_example():
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.cli", "plan", "--start", "0", "0", "0",
                          "--goal", "4", "4", "--p", "3", "--json"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert round(d["T"], 2) == 7.78
    for key in ("T", "durations", "first_sign", "switch_times", "dubins_bound", "gap", "residual"):
        assert key in d
    assert len(d["durations"]) == 6 and len(d["switch_times"]) == 5


def test_units_scale_with_radius_and_field():
    # Lengths scale with R, times with 1/((q/m)|B|): the paper problem at R = 2 mm, q/m = 5, |B| = 0.2.
    robot = RobotParams(2e-3, 5.0)
    res = plan_min_time((0.0, 0.0, 0.0), (8e-3, 8e-3), robot, 3, field_magnitude=0.2)
    assert res.T == pytest.approx(plan_min_time((0, 0, 0), (4, 4), p=3).T / (5.0 * 0.2), rel=1e-12)
    assert res.residual < 1e-12


def test_closed_form_jacobian_matches_finite_differences():
    rng = np.random.default_rng(4)
    signs = np.array([1, -1, 1, -1, 1, -1], float)
    states0 = rng.uniform(-2, 2, (3, 3))
    radius, omega = rng.uniform(0.5, 2, 3), rng.uniform(0.5, 2, 3)
    theta = rng.uniform(0, 3, 6)
    _, jac = end_points_and_jacobian(theta, signs, states0, radius, omega)
    eps = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        fd = (end_points_and_jacobian(theta + d, signs, states0, radius, omega)[0]
              - end_points_and_jacobian(theta - d, signs, states0, radius, omega)[0]) / (2 * eps)
        assert jac[:, :, i] == pytest.approx(fd, abs=1e-7)


@pytest.mark.parametrize("seed", range(12))
def test_exact_is_global_against_many_start_sqp(seed):
    """No SLSQP start finds a shorter feasible schedule than the closed-form optimum."""
    rng = np.random.default_rng(100 + seed)
    p = int(rng.integers(2, 5))
    a0 = rng.uniform(-math.pi, math.pi)
    goal = rng.uniform(-3.0 * p, 3.0 * p, 2)
    exact = plan_min_time((0.0, 0.0, a0), goal, p=p)
    signs = 1.0 - 2.0 * (np.arange(2 * p) % 2)
    ref = multistart(single_robot_constraint(0.0, 0.0, a0, *goal, signs), 2 * p,
                     random_seeds(2 * p, 12, rng), 2 * math.pi)
    if not exact.success:
        assert exact.min_p > p and not ref.success
        return
    assert exact.residual < 1e-9
    if ref.success:
        assert exact.T <= ref.T + 1e-7


@pytest.mark.slow
def test_bound_below_and_approached_as_p_grows():
    rng = np.random.default_rng(9)
    for _ in range(40):
        a0, goal = rng.uniform(-4, 4), rng.uniform(-6, 6, 2)
        bound = dubins_point_bound(0, 0, a0, *goal)
        Ts = [plan_min_time((0, 0, a0), goal, p=p, free_first=True) for p in range(1, 25)]
        Ts = [r.T for r in Ts if r.success]
        assert all(T >= bound - 1e-9 for T in Ts)
        assert all(b <= a + 1e-12 for a, b in zip(Ts, Ts[1:], strict=False))  # more switches never hurt
        assert Ts[-1] / bound - 1 < 5e-3


def test_out_of_reach_names_smallest_p():
    res = plan_min_time((0, 0, 0), (30.0, 4.0), p=2)
    assert not res.success and math.isnan(res.T)
    assert res.min_p == smallest_p(0, 0, 0, 30.0, 4.0) == 8
    assert "smallest p that reaches it is 8" in res.message
    assert plan_min_time((0, 0, 0), (30.0, 4.0), p=8).success
    assert not plan_min_time((0, 0, 0), (30.0, 4.0), p=7).success


def test_auto_picks_reaching_p_and_stops_when_gain_is_small():
    res = plan_min_time((0, 0, 0), (30.0, 4.0), p="auto", p_max=40, p_tol=1e-3)
    assert res.success and res.p >= 8
    nxt = plan_min_time((0, 0, 0), (30.0, 4.0), p=res.p + 1)
    assert res.T - nxt.T <= 1e-3 * res.T
    far = plan_min_time((0, 0, 0), (300.0, 4.0), p="auto", p_max=12)
    assert not far.success and "p_max = 12" in far.message


def test_free_first_direction_reports_improvement():
    # The mirror image of the paper's goal: starting with −1 reproduces the paper's T exactly.
    free = plan_min_time((0, 0, 0), (-4.0, 4.0), p=2, free_first=True)
    fixed = plan_min_time((0, 0, 0), (-4.0, 4.0), p=2)
    assert free.first_sign == -1
    assert free.T == pytest.approx(plan_min_time((0, 0, 0), (4, 4), p=2).T, abs=1e-12)
    assert fixed.T > free.T + 1.0
    assert free.fixed_first_T == pytest.approx(fixed.T)
    assert "beats the fixed +1 start" in free.message


@pytest.mark.parametrize("kwargs, match", [
    (dict(start=(0, 0, math.nan), goal=(4, 4)), "finite"),
    (dict(start=(0, 0, 0), goal=(math.inf, 4)), "finite"),
    (dict(start=(0, 0, 0), goal=(0, 0)), "coincides"),
    (dict(start=(0, 0, 0), goal=(4, 4), p=0), "p must be"),
    (dict(start=(0, 0, 0), goal=(4, 4), p="two"), "p must be"),
    (dict(start=(0, 0, 0), goal=(4, 4), field_magnitude=0.0), "> 0"),
    (dict(start=(0, 0, 0), goal=(4,)), "goal must be"),
])
def test_bad_input_raises_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        plan_min_time(**kwargs)
    with pytest.raises(ValueError):
        RobotParams(radius=0.0)


@pytest.mark.parametrize("argv", [
    ["--start", "0", "0", "nan", "--goal", "4", "4"],
    ["--start", "0", "0", "0", "--goal", "4", "4", "--radius", "-1"],
    ["--start", "0", "0", "0", "--goal", "4", "4", "--p", "0"],
    ["--start", "0", "0", "zero", "--goal", "4", "4"],
    ["--start", "0", "0", "0", "--goal", "0", "0"],
])
def test_cli_bad_input_exits_2_with_one_line(argv):
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.cli", "plan", *argv],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_the_old_core_planner_module_still_imports_and_warns():
    """``microdubins_ros.core.planner`` moved to ``core.planning.point``: the old import still
    works for users' scripts, with a DeprecationWarning (a fresh interpreter: imports are cached)."""
    code = ("import warnings\n"
            "with warnings.catch_warnings(record=True) as caught:\n"
            "    warnings.simplefilter('always')\n"
            "    from microdubins_ros.core.planner import plan_min_time, point_problem\n"
            "from microdubins_ros.core import planning\n"
            "assert plan_min_time is planning.plan_min_time and point_problem is planning.point_problem\n"
            "assert any(issubclass(w.category, DeprecationWarning) and 'core.planning' in str(w.message)\n"
            "           for w in caught), [str(w.message) for w in caught]\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr

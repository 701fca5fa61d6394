"""Exact arcs equal a fine ODE integration; segment-by-segment equals one call."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from microdubins_ros.core.propagation import boundary_states, propagate, sample, states_at


def _ode_final(state0, radius, qm, durations, bz):
    """Integrate eq. (6)-(7) with a tight RK45 tolerance, segment by segment."""
    out = []
    for j in range(state0.shape[0]):
        y = state0[j].copy()
        for dt, b in zip(durations, bz, strict=True):
            if dt == 0:
                continue
            u = qm[j] * b
            c = qm[j] * abs(b) * radius[j]
            sol = solve_ivp(lambda t, s, c=c, u=u: [c * np.sin(s[2]), -c * np.cos(s[2]), u], (0, dt), y,
                            method="DOP853", rtol=1e-13, atol=1e-13)
            y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_random_schedule_matches_ode_and_single_call(seed):
    rng = np.random.default_rng(seed)
    n, m = 4, int(rng.integers(1, 9))
    state0 = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-4, 4, n)])
    radius = rng.uniform(0.2, 2.0, n)
    qm = rng.uniform(0.5, 2.0, n)
    durations = rng.uniform(0, 3, m)
    bz = rng.choice([-1.3, 0.0, 1.3], m)
    # segment by segment
    s = state0
    for dt, b in zip(durations, bz, strict=True):
        s = propagate(s, radius, qm, [dt], [b])
    ode = _ode_final(state0, radius, qm, durations, bz)
    scale = radius[:, None]
    assert np.max(np.abs(s[:, :2] - ode[:, :2]) / scale) < 1e-9
    assert np.max(np.abs(s[:, 2] - ode[:, 2])) < 1e-9
    whole = propagate(state0, radius, qm, durations, bz)
    assert np.max(np.abs(whole - s) / np.c_[scale, scale, np.ones(n)]) < 1e-12


def test_states_at_hits_boundaries_and_clamps():
    state0 = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    durations, bz = np.array([1.0, 2.0]), np.array([1.0, -1.0])
    b = boundary_states(state0, 1.0, 1.0, durations, bz)
    at = states_at(state0, 1.0, 1.0, durations, bz, [0.0, 1.0, 3.0, 10.0, -1.0])
    assert at[0] == pytest.approx(b[0])
    assert at[1] == pytest.approx(b[1])
    assert at[2] == pytest.approx(b[2])
    assert at[3] == pytest.approx(b[2])  # field off after T: stands still
    assert at[4] == pytest.approx(b[0])


def test_sample_includes_switch_points():
    state0 = np.array([[0.0, 0.0, 0.0]])
    durations, bz = np.array([1.0, 0.5]), np.array([1.0, -1.0])
    t, s = sample(state0, 1.0, 1.0, durations, bz, per_segment=8)
    assert 1.0 in t and t[-1] == pytest.approx(1.5)
    assert np.all(np.diff(t) > 0)
    assert s[-1] == pytest.approx(propagate(state0, 1.0, 1.0, durations, bz))


def test_vectorised_over_many_robots():
    rng = np.random.default_rng(7)
    state0 = rng.uniform(-1, 1, (10_000, 3))
    end = propagate(state0, 1.0, 1.0, [0.7, 0.2], [1.0, -1.0])
    one = propagate(state0[123:124], 1.0, 1.0, [0.7, 0.2], [1.0, -1.0])
    assert end.shape == (10_000, 3) and end[123] == pytest.approx(one[0])

"""Coil-lag compensation (core/lag_compensation.py) against an independent numerical integration.

The reference here integrates the full state ODE of every robot together with the coil,
τ dB/dt = B_cmd − B, dα/dt = (q/m) B, (dx, dy)/dt = R (q/m) |B| (sin α, −cos α), by DOP853
at rtol 1e-12, restarted at every command and at every zero crossing of B: it shares no code
with the module (no arcs, no ψ-walk).  Measured here: the paper's p = 3 plan (goal (4, 4), R = 1 m,
|B| = 1 T) under τ = 20 ms lands 3.0e-11 R from the goal with compensation and 0.125 R without.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from microdubins_ros.core.execution import plan_commands
from microdubins_ros.core.lag_compensation import (
    applied_after,
    compensate,
    first_sign,
    lagged_predict,
    plan_start,
    settle_time,
    without_pauses,
)
from microdubins_ros.core.planning import plan_min_time
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.schedule import Schedule

TAU = 0.02


def lagged_ode(states: np.ndarray, radius: np.ndarray, qm: np.ndarray, commands: list[tuple[float, float]],
               tau: float, b0: float = 0.0, t_end: float | None = None) -> tuple[np.ndarray, float]:
    """States (N, 3) and applied field at ``t_end`` (default: 60 τ after the last command) under
    timed commands [(t s, Bz T), ...] (the first at t = 0), by numerical integration."""
    n = states.shape[0]
    y = np.concatenate([np.asarray(states, dtype=float).reshape(-1), [b0]])
    t_end = commands[-1][0] + 60 * tau if t_end is None else t_end
    cuts = [t for t, _ in commands] + [t_end]

    def rhs(_t, v, u):
        s = v[:-1].reshape(n, 3)
        b = v[-1]
        sp = radius * qm * abs(b)
        out = np.empty_like(v)
        out[:-1] = np.column_stack([sp * np.sin(s[:, 2]), -sp * np.cos(s[:, 2]), qm * b]).reshape(-1)
        out[-1] = (u - b) / tau
        return out

    def crossing(_t, v, _u):
        return v[-1]
    crossing.terminal = True

    for (t0, u), t1 in zip(commands, cuts[1:], strict=False):
        t = t0
        while t1 - t > 1e-15:
            sol = solve_ivp(rhs, (t, t1), y, method="DOP853", rtol=1e-12, atol=1e-14, args=(u,),
                            events=crossing if y[-1] != 0.0 else None)
            y = sol.y[:, -1].copy()
            if sol.status == 1 and sol.t_events[0].size and sol.t_events[0][-1] > t + 1e-12:
                t = float(sol.t_events[0][-1])
                y[-1] = 0.0
            else:
                t = t1
    return y[:-1].reshape(n, 3), float(y[-1])


def timed(schedule: Schedule, field: float = 1.0) -> list[tuple[float, float]]:
    """The schedule as (t s, Bz T) commands from t = 0, ending with field off."""
    return [(t, s * field) for t, s in schedule.field_changes()]


def test_paper_plan_open_loop_lands_within_1e_3_R_only_with_compensation():
    res = plan_min_time((0.0, 0.0, 0.0), (4.0, 4.0), p=3)
    start, r, qm = np.zeros((1, 3)), np.ones(1), np.ones(1)
    ideal = propagate(start, r, qm, res.schedule.durations, res.schedule.signs.astype(float))
    comp, _ = lagged_ode(start, r, qm, timed(compensate(res.schedule, 1.0, TAU)), TAU)
    raw, _ = lagged_ode(start, r, qm, timed(res.schedule), TAU)
    err_comp = float(np.hypot(*(comp[0, :2] - [4.0, 4.0])))
    err_raw = float(np.hypot(*(raw[0, :2] - [4.0, 4.0])))
    print(f"tau = {TAU} s: compensated {err_comp:.3g} R, uncompensated {err_raw:.3g} R")
    assert err_comp < 1e-3 and err_comp < 1e-6, err_comp  # exact up to the integration
    assert err_raw > 0.05, err_raw  # measured 0.125 R
    assert np.hypot(*(ideal[0, :2] - [4.0, 4.0])) < 1e-9
    # the final heading is kept either way (ψ at the end is preserved); the turning points are not
    assert comp[0, 2] == pytest.approx(ideal[0, 2], abs=1e-8) and raw[0, 2] == pytest.approx(ideal[0, 2], abs=1e-8)


def test_fleet_with_short_segments_follows_the_planned_walk_exactly():
    """Three robots (distinct R, q/m), alternating segments partly shorter than τ (the applied
    field never saturates): every robot ends where the ideal schedule puts it."""
    rng = np.random.default_rng(3)
    starts = np.array([[0.0, 0.0, 0.3], [2.0, -1.0, 2.0], [-1.0, 1.5, -1.0]])
    r, qm = np.array([1.0, 0.5, 2.0]), np.array([0.7, 1.0, 1.4])
    d = np.concatenate([rng.uniform(0.002, 0.015, 4), rng.uniform(0.05, 0.8, 5), [0.004]])
    rng.shuffle(d)
    sched = Schedule(d, np.where(np.arange(d.size) % 2, -1, 1))
    ideal = propagate(starts, r, qm, sched.durations, 0.5 * sched.signs.astype(float))
    comp = compensate(sched, 0.5, TAU)
    got, b = lagged_ode(starts, r, qm, timed(comp, 0.5), TAU)
    assert abs(b) < 1e-20
    assert np.abs(got[:, :2] - ideal[:, :2]).max() < 1e-7, got - ideal
    raw, _ = lagged_ode(starts, r, qm, timed(sched, 0.5), TAU)
    assert np.abs(raw[:, :2] - ideal[:, :2]).max() > 1e-2
    # the module's own exact lag propagation agrees with the ODE
    segs = [(dt, s * 0.5) for dt, s in zip(comp.durations, comp.signs, strict=True)] + [(60 * TAU, 0.0)]
    mine, _ = lagged_predict(starts, r, qm, segs, 0.0, TAU)
    assert np.abs(mine - got).max() < 1e-7


@pytest.mark.parametrize("b_init", [0.8, -0.8, -1.0, 0.3])
def test_start_with_the_field_still_applied(b_init):
    """A replan while the field is on: plan from ``plan_start`` (coast point, or turning point when
    the new first direction is opposite), then the compensated commands reproduce the plan."""
    starts, r, qm = np.array([[0.5, -0.2, 1.0], [1.0, 1.0, -2.0]]), np.array([1.0, 1.5]), np.array([1.0, 0.6])
    sched = Schedule(np.array([0.4, 0.9, 0.3]), np.array([1, -1, 1]))
    begin = plan_start(starts, r, qm, b_init, TAU, first_sign(sched), 1.0)
    ideal = propagate(begin, r, qm, sched.durations, sched.signs.astype(float))
    comp = compensate(sched, 1.0, TAU, applied_field=b_init)
    got, _ = lagged_ode(starts, r, qm, timed(comp), TAU, b0=b_init)
    assert np.abs(got - ideal).max() < 1e-7, got - ideal


def test_durations_and_dwell():
    """Compensated segments are never shorter than planned (a min_dwell the plan meets holds for
    the commands); long segments gain τ ln 2 at each end that reverses the field; τ = 0 changes nothing."""
    sched = Schedule(np.array([1.0, 0.1, 0.0, 2.0, 0.5]), np.array([1, -1, 0, -1, 1]))
    w = without_pauses(sched)
    assert w.durations.tolist() == [1.0, 2.1, 0.5] and w.signs.tolist() == [1, -1, 1]
    comp = compensate(sched, 1.0, TAU)
    assert np.all(comp.durations >= w.durations) and comp.signs.tolist() == w.signs.tolist()
    ln2 = TAU * math.log(2.0)
    assert comp.durations[0] == pytest.approx(1.0 + ln2, abs=1e-12)
    assert comp.durations[1] == pytest.approx(2.1 + 2 * ln2, abs=1e-12)
    assert comp.durations[2] == pytest.approx(0.5 + ln2, abs=1e-12)
    assert compensate(sched, 1.0, 0.0).durations.tolist() == w.durations.tolist()
    # the node's commands: stamps from t_start, last one field off
    cmds = plan_commands(sched, 10**9, 2.0, coil_time_constant=TAU)
    assert [bz for _, bz in cmds] == [2.0, -2.0, 2.0, 0.0]
    assert (cmds[-1][0] - cmds[0][0]) * 1e-9 == pytest.approx(comp.total_time, abs=2e-9)


def test_settle_time_and_applied_field():
    b = applied_after(0.0, [(1.0, 1.0)], TAU)
    assert b == pytest.approx(1.0 - math.exp(-50.0))
    assert applied_after(1.0, [(TAU, 0.0)], TAU) == pytest.approx(math.exp(-1.0))
    t = settle_time(TAU, 1.0, 1.0, 1e-9)
    assert TAU * 1.0 * math.exp(-t / TAU) == pytest.approx(1e-9)
    assert settle_time(0.0, 1.0, 1.0, 1e-9) == 0.0

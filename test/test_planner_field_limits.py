"""The planner node on a real field: ``min_dwell`` on every commanded segment (replans included),
and ``coil_time_constant``: lag-compensated command timing, through the running stack.

Measured here (simulator coil lag τ = 20 ms, open loop, the paper's goal (4, 4), R = 1 m):
the robot stops 0.125 R from the goal when the planner does not compensate, and within 1e-3 R
(2.4e-09 R in the run noted in docs/planners.md) when it does; without min_dwell the same
noisy run commands 0.23 s segments, with min_dwell = 0.3 s none is shorter.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import stack_config
from microdubins_ros.core.execution import Request, dwell_start, plan_request
from microdubins_ros.core.field_queue import FieldTimeline
from microdubins_ros.core.planning import Limits
from microdubins_ros.core.units import NS_PER_S, to_ns

TAU = 0.02
R = 1.0


def on_segments(applied: list[tuple[int, float]]) -> list[tuple[int, float, float]]:
    """(start ns, Bz, length s) of every field-on segment in a list of applied changes (a change to
    the same value continues the segment)."""
    out, start, value = [], None, 0.0
    for stamp, bz in applied:
        if bz == value:
            continue
        if value != 0.0 and start is not None:
            out.append((start, value, (stamp - start) / NS_PER_S))
        start, value = stamp, bz
    return out


# -- ROS-free ------------------------------------------------------------------------------------

@pytest.mark.ros
def test_a_replan_near_the_goal_keeps_min_dwell():
    """The correction a replan computes 2 mm from the goal has a 0.05 s arc; with min_dwell = 0.1 s
    every field-on segment lasts at least 0.1 s (a longer manoeuvre), and the goal is still met."""
    start = np.array([[0.0, 0.0, 0.3]])
    req = Request("goal", (0,), (0.002, 0.001), "g")
    free = plan_request(req, start, np.ones(1), np.ones(1), "auto", 1.0)
    c = free.schedule.compressed()
    assert c.durations[c.signs != 0].min() < 0.1
    held = plan_request(req, start, np.ones(1), np.ones(1), "auto", 1.0, limits=Limits(min_dwell=0.1))
    c = held.schedule.compressed()
    assert c.durations[c.signs != 0].min() >= 0.1 * (1 - 1e-9), c.durations
    assert held.residual < 1e-9 and held.T >= free.T


def test_dwell_start_never_cuts_the_segment_in_effect_short():
    tl = FieldTimeline()
    for stamp, bz in ((to_ns(1.0), 1.0), (to_ns(3.0), -1.0), (to_ns(5.0), 0.0)):
        tl.command(stamp, bz)
    assert dwell_start(tl, to_ns(3.05), 0.1) == to_ns(3.1)    # the -1 segment from 3.0 s lasts 0.1 s
    assert dwell_start(tl, to_ns(3.5), 0.1) == to_ns(3.5)     # it has lasted long enough
    assert dwell_start(tl, to_ns(5.01), 0.1) == to_ns(5.01)   # the field is off: no limit
    assert dwell_start(tl, to_ns(1.0), 0.1) == to_ns(1.0)     # at 1.0 s the +1 segment is superseded
    assert dwell_start(tl, to_ns(1.02), 0.0) == to_ns(1.02)


# -- through the stack ---------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.ros
def test_min_dwell_holds_for_every_commanded_segment_with_replans(launch):
    """Turn-rate noise makes the planner replan mid-plan and near the end; every field-on
    segment the simulator applied (the planner's commands) lasts at least min_dwell."""
    md = 0.3
    cfg = stack_config(simulator={"disturbance_turn_rate_std": 0.05, "disturbance_seed": 4},
                       planner={"min_dwell": md, "replan_threshold": 0.01, "max_replans": 6,
                                "goal_tolerance": 0.01, "p": 0})
    stack, client = launch(cfg, client="test_min_dwell")
    gid = client.send_goal(3.0, 2.0)
    v = client.verdict(gid, 60)
    assert v is not None, stack.log()[-3000:]
    assert int(v["replans"]) >= 1, v
    t0 = min(to_ns(float(d["t_start"])) for d in client.diagnostics if d.get("goal_id") == gid and "t_start" in d)
    assert client.wait_for(lambda: client.applied and client.applied[-1][1] == 0.0, 10)
    segs = [s for s in on_segments(client.applied) if s[0] >= t0]
    assert len(segs) >= 4, segs
    short = [s for s in segs if s[2] < md - 2e-9]
    assert not short, (short, v)


@pytest.mark.slow
@pytest.mark.ros
def test_coil_lag_open_loop_within_1e_3_R_only_when_compensated(launch):
    """Simulator coil lag 20 ms, open loop: uncompensated the robot misses by 0.125 R; with the
    planner's coil_time_constant = 20 ms it lands within 1e-3 R (the arrival check waits for the
    field to decay: t_end is after t_field_off)."""
    from microdubins_ros.commands.param import ParamClient
    cfg = stack_config(simulator={"coil_time_constant": TAU},
                       planner={"closed_loop": False, "coil_time_constant": 0.0, "goal_tolerance": 1e-3})
    stack, client = launch(cfg, client="test_coil_lag")
    params = ParamClient(client.node, "planner", 20.0)
    errors = {}
    for tau in (0.0, TAU):
        assert params.set("coil_time_constant", tau)[0]
        assert client.call("/reset") is not None
        assert client.wait_for(lambda: client.poses is not None
                               and np.allclose(client.poses.xy[0], 0.0, atol=1e-12), 10)
        v = client.verdict(client.send_goal(4.0, 4.0), 60)
        assert v is not None, stack.log()[-3000:]
        t_end = to_ns(float(v["t_end"]))
        assert client.wait_for(lambda t_end=t_end: client.poses.stamp_ns > t_end + to_ns(30 * TAU), 10)
        errors[tau] = math.hypot(*(client.poses.xy[0] - [4.0, 4.0])) / R
        if tau > 0:
            assert v["state"] == "arrived" and float(v["final_error"]) < 1e-3 * R, v
            assert to_ns(float(v["t_field_off"])) < t_end and v["coil_time_constant"] == "0.02", v
        else:
            assert v["state"] == "failed" and "t_field_off" not in v, v
    print(f"coil lag {TAU} s: uncompensated {errors[0.0]:.3g} R, compensated {errors[TAU]:.3g} R")
    assert errors[TAU] < 1e-3, errors
    assert errors[0.0] > 0.05, errors  # measured 0.125 R



@pytest.mark.slow
@pytest.mark.ros
def test_coil_lag_closed_loop_predicts_exactly_and_replans_while_the_field_is_on(launch):
    """Simulator and planner with the same 20 ms lag, closed loop: without noise the lagged
    prediction matches the robot (a 1e-4 m replan threshold is never crossed, no replan); with
    turn-rate noise (and a 2 mm threshold) the planner replans mid-plan, from states it predicts
    through the lag with the field still on, and arrives within 1e-3 R.  (Without min_dwell: its
    local planner takes ~0.5 s of wall time a plan, 10 s of sim time at this real-time factor,
    over which the noise grows.)"""
    from microdubins_ros.commands.param import ParamClient
    cfg = stack_config(simulator={"coil_time_constant": TAU, "disturbance_seed": 7},
                       planner={"closed_loop": True, "coil_time_constant": TAU, "goal_tolerance": 1e-3,
                                "replan_threshold": 1e-4, "max_replans": 20})
    stack, client = launch(cfg, client="test_coil_closed_loop")
    v = client.verdict(client.send_goal(4.0, 4.0), 60)
    assert v is not None and v["state"] == "arrived" and v["replans"] == "0", (v, stack.log()[-3000:])
    sim = ParamClient(client.node, "simulator", 20.0)
    assert sim.set("disturbance_turn_rate_std", 0.003)[0]
    assert ParamClient(client.node, "planner", 20.0).set("replan_threshold", 0.002)[0]
    assert client.call("/reset") is not None
    gid = client.send_goal(-3.0, 2.0)
    v = client.verdict(gid, 60)
    assert v is not None and v["state"] == "arrived" and int(v["replans"]) >= 1, (v, stack.log()[-3000:])
    assert float(v["final_error"]) < 1e-3 * R, v
    plans = {d["plan_id"]: d for d in client.diagnostics if d.get("goal_id") == gid and d.get("state") == "executing"}
    ordered = [plans[k] for k in sorted(plans, key=int)]
    pairs = zip(ordered, ordered[1:], strict=False)
    assert any(float(b["t_start"]) < float(a["t_field_off"]) for a, b in pairs), ordered

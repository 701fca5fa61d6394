"""Closed loop: with process noise on, replanning from the measured state still reaches the goal.

Noise (simulator): turn-rate error N(0, 0.05²) rad/s redrawn every integration step (0.2 s of
sim time) and a position random walk of 0.005 m/√s, both only while the field is on.  Left
uncorrected this drifts by about 0.1-0.3 m over the 7.8 s manoeuvre.  The planner replans when
the measured pose deviates by more than 0.02 m from its prediction, and again if the final
error exceeds the tolerance; tolerance: 0.05 m (= 0.05 R).  The noise is redrawn per tick, and
ticks follow the wall clock, so runs differ: 4-22 replans were seen per goal, hence a budget
of max_replans = 60 (with 20, one CI run in a few failed after 20 replans at 0.07 m).
"""
import math

import pytest

from helpers import stack_config
from microdubins_ros.core.units import to_ns

pytestmark = pytest.mark.ros

TOLERANCE = 0.05


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 11])
def test_noisy_robot_ends_within_tolerance(launch, seed):
    cfg = stack_config(simulator={"disturbance_turn_rate_std": 0.05, "disturbance_position_std": 0.005,
                                  "disturbance_seed": seed},
                       planner={"goal_tolerance": TOLERANCE, "replan_threshold": 0.02, "max_replans": 60})
    stack, client = launch(cfg, client="test_noise")
    gid = client.send_goal(4.0, 4.0)
    v = client.verdict(gid, 60)
    assert v is not None and v["state"] == "arrived", (v, stack.log()[-3000:])
    assert int(v["replans"]) >= 1  # the noise mattered and the loop acted on it
    t_end = to_ns(float(v["t_end"]))
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    err = math.hypot(*(client.poses.xy[0] - [4.0, 4.0]))
    assert err <= TOLERANCE, err
    assert err > 1e-9  # the noise was really on
    print(f"seed {seed}: {v['replans']} replans, final error {err:.4f} m, T of last plan {v['T']}")

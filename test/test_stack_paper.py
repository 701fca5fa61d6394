"""The paper's examples (Section IV-A and IV-B) executed through the topics, between processes."""
import math

import numpy as np
import pytest

from helpers import stack_config
from microdubins_ros.core.units import to_ns, to_seconds

pytestmark = pytest.mark.ros

R = 1.0


def applied_between(client, t0_ns, t1_ns):
    """Field changes the simulator applied with stamps in [t0, t1]."""
    return [(t, bz) for t, bz in client.applied if t0_ns <= t <= t1_ns]


def test_single_robot_goal_is_reached_exactly_at_T(launch):
    stack, client = launch(client="test_paper")
    gid = client.send_goal(4.0, 4.0)
    v = client.verdict(gid, 30)
    assert v is not None, stack.log()
    assert v["state"] == "arrived", v
    T = float(v["T"])
    assert abs(T - 7.78) < 0.005 and int(v["p"]) == 3  # paper: T = 7.78 for p = 3
    t_start, t_end = to_ns(float(v["t_start"])), to_ns(float(v["t_end"]))
    assert client.wait_for(lambda: applied_between(client, t_start, t_end)[-1:] == [(t_end, 0.0)], 5)
    events = applied_between(client, t_start, t_end)
    # the schedule ran as planned: 6 arcs, alternating, first +1, then field off exactly at T
    assert [bz for _, bz in events] == [1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 0.0]
    arrival = to_seconds(events[-1][0] - events[0][0])
    assert abs(arrival - T) < 1e-6
    # the final position, read from /robots/poses, is within 1e-6 R of the goal
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    err = math.hypot(*(client.poses.xy[0] - [4.0, 4.0]))
    assert err < 1e-6 * R, err
    # and so is the exact pose the simulator published at the field-off instant
    at_off = [p for p in client.event_poses if p.stamp_ns == t_end]
    assert at_off and math.hypot(*(at_off[-1].xy[0] - [4.0, 4.0])) < 1e-6 * R
    assert float(v["final_error"]) < 1e-6 * R


@pytest.mark.slow
def test_two_robot_rendezvous_meets_within_1e_6_R(launch):
    robots = [("robot1", 0.0, 0.0, 0.0), ("robot2", 7.0, 0.0, math.pi / 3)]
    # the paper's angles given directly as alpha (robot_alpha overrides robot_yaw)
    cfg = stack_config(robots, planner={"active_robot": "robot1"}, robot_alpha=[0.0, math.pi / 3],
                       robot_yaw=[0.0, 0.0])
    stack, client = launch(cfg, client="test_rendezvous")
    resp = client.call("/rendezvous")
    assert resp is not None and resp.success, resp
    gid = resp.message.rsplit("goal_id ", 1)[1].rstrip(")")
    v = client.verdict(gid, 30)
    assert v is not None and v["state"] == "arrived", (v, stack.log())
    assert abs(float(v["T"]) - 9.84) < 0.005  # paper: T = 9.84 for p = 3
    t_end = to_ns(float(v["t_end"]))
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    xy = client.poses.xy
    assert np.hypot(*(xy[0] - xy[1])) < 1e-6 * R
    assert np.hypot(xy[0, 0] - float(v["target_x"]), xy[0, 1] - float(v["target_y"])) < 1e-6 * R
    # both robots moved (neither sat still while the other came to it)
    assert np.hypot(*xy[0]) > 1.0 and np.hypot(*(xy[1] - [7.0, 0.0])) > 1.0
    # a goal for the second robot by name (/robot2/goal): it, not robot1, ends on the goal
    gid = client.send_goal(5.0, 9.0, robot="robot2")
    v = client.verdict(gid, 30)
    assert v is not None and v["state"] == "arrived" and v["robot"] == "robot2", v
    t_end = to_ns(float(v["t_end"]))
    assert client.wait_for(lambda: client.poses.stamp_ns > t_end, 5)
    assert np.hypot(*(client.poses.xy[1] - [5.0, 9.0])) < 1e-6 * R
    assert np.hypot(*(client.poses.xy[0] - [5.0, 9.0])) > 1e-3  # robot1 moved along, elsewhere

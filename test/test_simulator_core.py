"""ROS-free parts of the simulator: the field-command queue, exact integration, CDR poses."""
import math

import numpy as np
import pytest

from microdubins_ros.core.cdr import (
    decode_pose_array,
    encode_pose_array,
    encode_pose_stamped_many,
    leading_time_ns,
    yaw_from_quaternion,
)
from microdubins_ros.core.field_queue import FieldQueue, FieldTimeline
from microdubins_ros.core.model import wrap_angle
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.schedule import Schedule
from microdubins_ros.core.sim_core import Disturbance, SimCore
from microdubins_ros.core.units import NS_PER_S


def same_states(actual: np.ndarray, expected: np.ndarray, atol: float = 1e-12) -> None:
    """States (…, 3) equal, α compared modulo 2π (the simulator keeps α in [−π, π))."""
    np.testing.assert_allclose(actual[..., :2], expected[..., :2], atol=atol)
    np.testing.assert_allclose(wrap_angle(actual[..., 2] - expected[..., 2]), 0.0, atol=atol)
THETA3 = [3.14159265, 0.92729522, 0.92729522, 0.92729522, 0.92729522, 0.92729522]


def test_queue_orders_and_supersedes():
    q = FieldQueue()
    assert not q.push(3 * NS_PER_S, 1.0, now_ns=NS_PER_S)
    assert not q.push(5 * NS_PER_S, -1.0, now_ns=NS_PER_S)
    assert not q.push(7 * NS_PER_S, 0.0, now_ns=NS_PER_S)
    # a new plan stamped at 4 s drops everything at or after 4 s
    assert not q.push(4 * NS_PER_S, -1.0, now_ns=NS_PER_S)
    assert list(zip(q.stamps, q.values, strict=True)) == [(3 * NS_PER_S, 1.0), (4 * NS_PER_S, -1.0)]
    assert q.pop_due(3 * NS_PER_S) == [(3 * NS_PER_S, 1.0)]
    # a past or zero stamp applies now and clears what is pending
    assert q.push(0, 0.0, now_ns=3 * NS_PER_S) and len(q) == 0


def test_sim_applies_commands_exactly_at_stamps_whatever_the_ticks():
    sched = Schedule.from_theta(THETA3)
    expected = propagate(np.zeros((1, 3)), 1.0, 1.0, sched.durations, sched.signs.astype(float))[0]
    t0 = 2 * NS_PER_S
    finals = []
    for tick in (0.013, 0.25, 3.0):
        sim = SimCore(np.zeros((1, 3)), 1.0, 1.0, t_ns=NS_PER_S)
        for t, s in sched.field_changes():
            assert sim.command(t0 + int(round(t * NS_PER_S)), float(s)) is None  # all in the future
        events = []
        t = NS_PER_S
        while t < 12 * NS_PER_S:
            t = min(12 * NS_PER_S, t + int(tick * NS_PER_S))
            events += sim.advance(t)
        assert [e.stamp_ns for e in events] == [t0 + int(round(t * NS_PER_S)) for t, _ in sched.field_changes()]
        assert events[-1].bz == 0.0
        same_states(events[-1].states[0], expected)
        finals.append(sim.state[0].copy())
    same_states(finals[0], finals[2])
    assert math.hypot(finals[0][0] - 4, finals[0][1] - 4) < 1e-6  # θ rounded to 8 digits


def test_sim_many_robots_and_per_robot_rates():
    n = 1000
    rng = np.random.default_rng(1)
    x0 = np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-3, 3, n)])
    radius, qm = rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
    sim = SimCore(x0, radius, qm, t_ns=0)
    sim.command(NS_PER_S, 2.0)
    sim.command(3 * NS_PER_S, -1.0)
    sim.command(4 * NS_PER_S, 0.0)
    sim.advance(10 * NS_PER_S)
    want = propagate(x0, radius, qm, np.array([1.0, 2.0, 1.0]), np.array([0.0, 2.0, -1.0]))
    same_states(sim.state, want)


def test_reset_and_immediate_command():
    sim = SimCore(np.zeros((2, 3)), 1.0, 1.0, t_ns=NS_PER_S)
    ev = sim.command(0, 1.0)
    assert ev is not None and ev.stamp_ns == NS_PER_S
    sim.command(5 * NS_PER_S, 0.0)
    sim.advance(2 * NS_PER_S)
    assert not np.allclose(sim.state, 0.0)
    sim.reset()
    assert np.allclose(sim.state, 0.0) and sim.bz == 0.0 and len(sim.queue) == 0
    sim.advance(6 * NS_PER_S)
    assert np.allclose(sim.state, 0.0)  # the pending field-off was dropped and field stays off
    with pytest.raises(ValueError, match="Bz must be finite"):
        sim.command(0, math.nan)


def test_disturbance_is_seeded_and_only_while_moving():
    def run(seed):
        sim = SimCore(np.zeros((3, 3)), 1.0, 1.0, Disturbance(0.1, 0.01, seed), t_ns=0)
        sim.command(0, 1.0)
        for k in range(1, 11):
            sim.advance(k * NS_PER_S // 10)
        sim.command(0, 0.0)
        at_stop = sim.state.copy()
        sim.advance(5 * NS_PER_S)
        assert np.array_equal(sim.state, at_stop)
        return at_stop
    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert not np.allclose(a[0], a[1])  # robots get independent noise


def test_timeline_predicts_like_the_simulator():
    tl = FieldTimeline()
    sim = SimCore(np.array([[0.5, -1.0, 0.3]]), 1.5, 0.7, t_ns=0)
    commands = [(NS_PER_S, 1.0), (2 * NS_PER_S, -1.0), (4 * NS_PER_S, 1.0), (3 * NS_PER_S, 1.0), (5 * NS_PER_S, 0.0)]
    for stamp, bz in commands:
        tl.command(stamp, bz)
        sim.command(stamp, bz)
    sim.advance(4 * NS_PER_S + NS_PER_S // 3)
    pred = tl.predict(np.array([[0.5, -1.0, 0.3]]), np.array([1.5]), np.array([0.7]), 0, 4 * NS_PER_S + NS_PER_S // 3)
    same_states(pred, sim.state)
    assert tl.bz_at(3 * NS_PER_S) == 1.0 and tl.off_after(5 * NS_PER_S) and not tl.off_after(4 * NS_PER_S)


@pytest.mark.ros
def test_pose_array_cdr_round_trip_matches_rclpy():
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message, serialize_message
    rng = np.random.default_rng(0)
    for frame, n in [("map", 0), ("map", 5), ("", 2), ("world", 3)]:
        xy, yaw = rng.normal(size=(n, 2)), rng.uniform(-3, 3, n)
        data = encode_pose_array(12 * NS_PER_S + 34, frame, xy, yaw)
        msg = deserialize_message(data, PoseArray)
        assert msg.header.frame_id == frame and msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 34
        assert len(msg.poses) == n
        t, f, poses = decode_pose_array(serialize_message(msg))
        assert (t, f) == (12 * NS_PER_S + 34, frame)
        np.testing.assert_allclose(poses[:, :2], xy)
        np.testing.assert_allclose(np.cos(yaw_from_quaternion(poses[:, 3:]) - yaw), 1.0)


@pytest.mark.ros
def test_leading_time_of_a_clock_and_a_header():
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 204, 68_710_460
    assert leading_time_ns(serialize_message(clock)) == 204 * NS_PER_S + 68_710_460
    pose = PoseStamped()
    pose.header.stamp.sec, pose.header.stamp.nanosec, pose.header.frame_id = 3, 999_999_999, "map"
    assert leading_time_ns(serialize_message(pose)) == 4 * NS_PER_S - 1


@pytest.mark.ros
def test_pose_stamped_cdr_matches_rclpy():
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import deserialize_message
    xy, yaw = np.array([[1.0, 2.0], [-3.0, 0.5]]), np.array([0.3, -2.0])
    for frame in ("map", "", "world"):
        msgs = [deserialize_message(b, PoseStamped) for b in encode_pose_stamped_many(5 * NS_PER_S + 7, frame, xy, yaw)]
        for k, m in enumerate(msgs):
            assert m.header.frame_id == frame and (m.header.stamp.sec, m.header.stamp.nanosec) == (5, 7)
            assert (m.pose.position.x, m.pose.position.y, m.pose.position.z) == (xy[k, 0], xy[k, 1], 0.0)
            assert abs(2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w) - yaw[k]) < 1e-12


def test_alpha_stays_wrapped_and_the_state_finite_under_any_accepted_field():
    sim = SimCore(np.zeros((2, 3)), 1.0, [1.0, 3.0], t_ns=0, max_field=1e3)
    sim.command(0, 1e3)  # the largest accepted field: 3000 rad/s
    for k in range(1, 200):
        sim.advance(k * NS_PER_S // 50)
    assert np.all(np.isfinite(sim.state)) and np.all(np.abs(sim.state[:, 2]) <= math.pi)
    for bz in (1e308, -1e4):
        with pytest.raises(ValueError, match="above max_field"):
            sim.command(0, bz)
    assert sim.bz == 1e3  # a refused command changes nothing


def test_stop_drops_pending_commands_and_turns_the_field_off():
    sim = SimCore(np.zeros((1, 3)), 1.0, 1.0, t_ns=NS_PER_S)
    sim.command(0, 1.0)
    sim.command(3 * NS_PER_S, -1.0)
    sim.advance(2 * NS_PER_S)
    event = sim.stop()
    assert event is not None and event.bz == 0.0 and event.stamp_ns == 2 * NS_PER_S and len(sim.queue) == 0
    at_stop = sim.state.copy()
    sim.advance(5 * NS_PER_S)
    assert np.array_equal(sim.state, at_stop) and sim.stop() is None  # nothing left to stop

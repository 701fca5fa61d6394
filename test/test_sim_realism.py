"""The realistic simulator: coil lag (exact, against fine numerical integration), q/m errors, the
camera model (grid of exposures, latency, dropout rate, noise, shuffling, no heading), and the
simulator node with its camera on (one simulator process for the module)."""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from helpers import PYTHON, Processes, stop, wait_until
from microdubins_ros.core.camera import Camera, CameraModel
from microdubins_ros.core.coil import LaggedField, coil_field, coil_integral, coil_pieces
from microdubins_ros.core.propagation import propagate
from microdubins_ros.core.sim_core import SimCore
from microdubins_ros.core.units import NS_PER_S
from microdubins_ros.nodes.simulator import SimulatorParameters


def rk4(state, radius, qm, commands, tau, t_end, steps):
    """Fine RK4 of x' = qm|B|R (sin a, -cos a), a' = qm B, B' = (b - B)/tau (commands on the grid)."""
    def f(s, b):
        x, y, a, B = s
        return np.array([qm * abs(B) * radius * math.sin(a), -qm * abs(B) * radius * math.cos(a), qm * B,
                         (b - B) / tau])
    s = np.array([*state, 0.0])
    dt = t_end / steps
    for i in range(steps):
        t = i * dt
        b = [v for ts, v in commands if ts <= t + 1e-12][-1]
        k1 = f(s, b)
        k2 = f(s + dt / 2 * k1, b)
        k3 = f(s + dt / 2 * k2, b)
        k4 = f(s + dt * k3, b)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


# -- coil lag ----------------------------------------------------------------------------------
def test_lagged_motion_is_exact_against_fine_numerical_integration():
    commands = [(0.0, 0.0), (0.2, 1.0), (0.7, -1.0), (1.3, 0.5), (1.6, 0.0)]  # +1 -> -1 crosses zero mid-piece
    start, radius, qm, tau = (0.3, -0.2, 0.4), 1.5, 1.3, 0.1
    core = SimCore(np.array([start]), [radius], [qm], coil_time_constant=tau)
    for ts, bz in commands:
        core.command(int(round(ts * NS_PER_S)), bz)
    for t in np.linspace(0.0, 2.5, 37)[1:]:  # uneven with respect to the commands
        core.advance(int(round(t * NS_PER_S)))
    ref = rk4(start, radius, qm, commands, tau, 2.5, 50_000)
    assert np.abs(core.state[0, :2] - ref[:2]).max() < 1e-7, (core.state, ref)
    assert abs(math.remainder(core.state[0, 2] - ref[2], 2 * math.pi)) < 1e-7
    assert abs(core.bz_coil - ref[3]) < 1e-9
    # without the lag the same commands give a clearly different end point (the lag matters)
    ideal = propagate(np.array([start]), radius, qm, np.diff([c[0] for c in commands] + [2.5]),
                      np.array([c[1] for c in commands]))
    assert np.hypot(*(ideal[0, :2] - ref[:2])) > 0.05


def test_a_lagged_field_switched_off_decays_to_rest_and_noise_stops():
    """Process noise acts while the field is on: once the lagged field has decayed (well below
    1e-9 of the command) the robot is at rest and stays exactly where it is."""
    from microdubins_ros.core.sim_core import Disturbance
    core = SimCore(np.zeros((1, 3)), [1.0], [1.0], Disturbance(0.1, 0.01, 3), coil_time_constant=0.02)
    core.command(0, 1.0)
    core.command(int(0.5 * NS_PER_S), 0.0)
    for t in np.arange(0.01, 1.5, 0.01):
        core.advance(int(round(t * NS_PER_S)))
    assert core.bz_coil == 0.0  # 1 s after switch-off: e^-50
    rest = core.state.copy()
    for t in np.arange(1.5, 3.0, 0.01):
        core.advance(int(round(t * NS_PER_S)))
    np.testing.assert_array_equal(core.state, rest)


def test_lag_is_exact_whatever_the_steps():
    core_a = SimCore(np.zeros((2, 3)), [1.0, 2.0], [1.0, 0.7], coil_time_constant=0.02)
    core_b = SimCore(np.zeros((2, 3)), [1.0, 2.0], [1.0, 0.7], coil_time_constant=0.02)
    for core in (core_a, core_b):
        for ts, bz in [(0.1, 1.0), (0.5, -1.0), (0.51, 1.0), (0.9, 0.0)]:
            core.command(int(ts * NS_PER_S), bz)
    core_a.advance(int(2 * NS_PER_S))
    for t in range(1, 2001):
        core_b.advance(t * 1_000_000)
    assert np.abs(core_a.state - core_b.state).max() < 1e-10


def test_coil_pieces_split_where_the_field_changes_sign():
    b0, sp, tau, dt = 1.0, -1.0, 0.02, 0.1
    pieces = coil_pieces(b0, sp, tau, dt)
    assert len(pieces) == 2 and pieces[0] > 0 > pieces[1]
    assert math.isclose(sum(pieces), coil_integral(b0, sp, tau, dt), rel_tol=1e-12, abs_tol=1e-15)
    s_zero = tau * math.log(2.0)  # 1 - b0/sp = 2
    assert abs(coil_field(b0, sp, tau, s_zero)) < 1e-15
    assert math.isclose(pieces[0], coil_integral(b0, sp, tau, s_zero), rel_tol=1e-12)
    assert len(coil_pieces(b0, sp, tau, 0.5 * s_zero)) == 1  # ends before the crossing
    assert coil_pieces(0.0, 1.0, 0.0, 0.3) == [0.3] and coil_pieces(1.0, 0.0, 0.0, 0.3) == []
    # off: the robot coasts on for (q/m) B0 tau of turn
    assert math.isclose(coil_integral(1.0, 0.0, tau, 10.0), tau, rel_tol=1e-12)


def test_lagged_field_history_gives_the_simulators_pieces():
    field = LaggedField(0.05)
    core = SimCore(np.zeros((1, 3)), [1.0], [1.0], coil_time_constant=0.05, t_ns=0)
    for ts, bz in [(0.1, 1.0), (0.4, -1.0), (0.6, 0.0)]:
        field.applied(int(ts * NS_PER_S), bz)
        core.command(int(ts * NS_PER_S), bz)
    core.advance(int(0.5 * NS_PER_S))
    assert math.isclose(field.bz_at(int(0.5 * NS_PER_S)), core.bz_coil, rel_tol=1e-12)
    turn = sum(field.pieces(0, int(0.5 * NS_PER_S)))
    assert math.isclose(turn, coil_integral(0.0, 1.0, 0.05, 0.3) + coil_integral(coil_field(0.0, 1.0, 0.05, 0.3),
                                                                                  -1.0, 0.05, 0.1), rel_tol=1e-12)


def test_no_lag_is_the_ideal_simulator():
    core = SimCore(np.zeros((1, 3)), [1.0], [1.0])
    core.command(0, 1.0)
    core.advance(int(1.5 * NS_PER_S))
    assert np.abs(core.state - propagate(np.zeros((1, 3)), 1.0, 1.0, [1.5], [1.0])).max() < 1e-15


# -- q/m errors --------------------------------------------------------------------------------
def test_charge_to_mass_errors_are_seeded_with_the_requested_spread():
    configured = np.full(10_000, 2.0)
    p = SimulatorParameters(charge_to_mass_error=0.1, charge_to_mass_seed=7)
    a, b = p.true_charge_to_mass(configured), p.true_charge_to_mass(configured)
    assert np.array_equal(a, b)  # drawn from the seed: reproducible
    rel = a / configured - 1.0
    assert 0.095 < rel.std() < 0.105 and abs(rel.mean()) < 0.005
    other = SimulatorParameters(charge_to_mass_error=0.1, charge_to_mass_seed=8).true_charge_to_mass(configured)
    assert not np.array_equal(a, other)
    assert np.array_equal(SimulatorParameters().true_charge_to_mass(configured), configured)
    assert SimulatorParameters(charge_to_mass_error=1.0).true_charge_to_mass(configured).min() >= 0.1 - 1e-12


# -- camera model ------------------------------------------------------------------------------
def run_camera(model: CameraModel, positions: np.ndarray, t_end_ns: int, step_ns: int = 7_000_000):
    cam = Camera(model, 1_000_000_000)
    released = []
    t = 1_000_000_000
    while t < t_end_ns:
        t += step_ns
        for exposure in cam.exposures_until(t):
            cam.expose(exposure, positions)
        released += [(t, f) for f in cam.release(t)]
    return released


def test_camera_frames_are_on_the_grid_and_released_latency_later():
    model = CameraModel(rate=30.0, latency=0.066, position_std=0.0, dropout=0.0, seed=1)
    frames = run_camera(model, np.zeros((3, 2)), 3 * NS_PER_S)
    stamps = np.array([f.stamp_ns for _, f in frames])
    assert len(frames) > 50
    assert np.all(np.diff(stamps) == model.period_ns) and np.all(stamps % model.period_ns == 0)
    for released_at, f in frames:
        assert f.release_ns == f.stamp_ns + 66_000_000
        assert f.release_ns <= released_at < f.release_ns + 7_000_000  # at the first step after it is due


def test_camera_dropout_noise_shuffle_and_no_heading():
    n = 20
    truth = np.column_stack([np.arange(n) * 1.0, np.zeros(n)])
    model = CameraModel(rate=50.0, latency=0.0, position_std=0.01, dropout=0.1, seed=3)
    frames = [f for _, f in run_camera(model, truth, 21 * NS_PER_S)]
    counts = np.array([f.positions.shape[0] for f in frames])
    total = n * len(frames)
    missing = total - counts.sum()
    sigma = math.sqrt(total * 0.1 * 0.9)
    assert abs(missing - 0.1 * total) < 4 * sigma, (missing, total)
    assert all(f.positions.shape[1] == 2 for f in frames)  # positions only: no heading
    errs, shuffled = [], 0
    for f in frames:
        nearest = np.rint(f.positions[:, 0]).astype(int)  # robots 1 m apart, noise 1 cm: unambiguous
        assert len(set(nearest)) == len(nearest)
        errs.append(f.positions - truth[nearest])
        shuffled += not np.all(np.diff(nearest) > 0)
    e = np.concatenate(errs)
    assert 0.0095 < e.std() < 0.0105 and abs(e.mean()) < 0.001
    assert shuffled > 0.9 * len(frames)  # unordered


def test_camera_without_noise_sees_the_exact_positions():
    cam = Camera(CameraModel(rate=10.0), 0)
    truth = np.array([[1.0, 2.0], [3.0, 4.0]])
    frame = cam.expose(cam.exposures_until(NS_PER_S)[0], truth)
    assert sorted(map(tuple, frame.positions)) == sorted(map(tuple, truth))
    with pytest.raises(ValueError):
        Camera(CameraModel(rate=0.0), 0)


# -- the simulator node with its camera ------------------------------------------------------
RATE, LATENCY, RTF = 30.0, 0.066, 5.0


@pytest.fixture(scope="module")
def camera_sim():
    """A simulator with coil lag, q/m errors and a camera, and a listener in a private context."""
    import helpers
    from microdubins_ros.nodes.client import spin_in_background

    args = [PYTHON, "-m", "microdubins_ros.nodes.simulator", "--ros-args",
            "-p", "robot_names:=[a, b, c]", "-p", "robot_x:=[0.0, 3.0, 6.0]", "-p", "robot_y:=[0.0, 0.0, 0.0]",
            "-p", "robot_yaw:=[0.0, 0.0, 0.0]", "-p", f"real_time_factor:={RTF}", "-p", "publish_rate:=100.0",
            "-p", f"camera_rate:={RATE}", "-p", f"camera_latency:={LATENCY}", "-p", "camera_position_std:=0.0",
            "-p", "camera_dropout:=0.2", "-p", "coil_time_constant:=0.02", "-p", "charge_to_mass_error:=0.1"]
    with Processes() as procs:
        proc = procs.start(args)
        node = helpers.PrivateNode("realism_listener")
        thread = spin_in_background(node.executor, node.context)
        try:
            yield proc, node.node
        finally:
            node.close()
            thread.join(5)
            # SIGINT, not the SIGKILL of Processes: a killed node lingers on the graph for its DDS
            # lease, and a later test's simulator would take it for a second one and refuse to run
            stop(proc)


@pytest.mark.ros
def test_simulator_with_camera_publishes_detections_and_ground_truth(camera_sim):
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock

    from microdubins_ros.core.cdr import decode_pose_array
    from microdubins_ros.nodes import qos
    proc, node = camera_sim
    lock = threading.Lock()
    clock: list[int] = [0]
    detections: list[tuple[int, int, np.ndarray]] = []   # (stamp, sim time at receipt, poses)
    truth: list[tuple[int, np.ndarray]] = []

    def on_clock(msg):
        with lock:
            clock[0] = msg.clock.sec * NS_PER_S + msg.clock.nanosec

    def on_det(data):
        t, _, poses = decode_pose_array(data)
        with lock:
            detections.append((t, clock[0], poses.copy()))

    def on_truth(data):
        t, _, poses = decode_pose_array(data)
        with lock:
            truth.append((t, poses.copy()))
    node.create_subscription(Clock, "/clock", on_clock, qos.CLOCK)
    node.create_subscription(PoseArray, "/camera/detections", on_det, qos_profile_sensor_data, raw=True)
    node.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)
    # frames received once the clock is seen here too (the two subscriptions match in either order)
    assert wait_until(lambda: sum(d[1] > 0 for d in detections) >= 60 and len(truth) >= 20, 30.0), \
        (len(detections), proc.poll())
    with lock:
        dets, tru = list(detections), list(truth)
    stamps = np.array([d[0] for d in dets])
    period = int(round(NS_PER_S / RATE))
    assert np.all(stamps % period == 0) and np.all(np.diff(stamps) > 0)
    # released latency later: the sim clock seen here at receipt, minus the stamp. That clock comes
    # once per tick (1/100 s wall = 0.05 s sim) and best effort, so it trails by a tick or more,
    # and under load (the whole suite on 2 cores) frames reach this process late too: the median
    # shows a frame is never released early, the quickest tenth that frames are released on time
    late = np.array([d[1] - d[0] for d in dets if d[1] > 0][1:]) / NS_PER_S
    tick = RTF / 100.0
    print(f"camera frames: {len(late)}, sim clock at receipt - stamp: median {np.median(late):.4f} s "
          f"(latency {LATENCY} s, tick {tick} s)")
    assert LATENCY - tick <= np.median(late) and np.percentile(late, 10) <= LATENCY + tick, \
        (np.median(late), np.percentile(late, 10))
    assert np.percentile(late, 10) > 0.0, late  # never before the exposure
    for _, _, poses in dets:
        assert poses.shape[0] <= 3
        assert np.all(poses[:, 2:6] == 0.0) and np.all(poses[:, 6] == 1.0)  # identity: no heading
    counts = np.array([p.shape[0] for _, _, p in dets])
    assert 0.6 < counts.mean() / 3 < 0.95  # 20 % dropout
    # ground truth in robot order with the exact headings (field off: at rest at the initial poses)
    _, poses = tru[-1]
    assert poses.shape[0] == 3 and np.allclose(poses[:, 0], [0.0, 3.0, 6.0])
    # in camera mode the simulator does not publish /robots/poses, /robots/poses_at_events, /a/pose
    names = {t for t, _ in node.get_publisher_names_and_types_by_node("simulator", "/")}
    assert {"/camera/detections", "/robots/ground_truth", "/clock", "/field/applied"} <= names
    assert not names & {"/robots/poses", "/robots/poses_at_events", "/a/pose"}, names
    assert proc.poll() is None

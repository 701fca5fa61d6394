"""The simulator's rendered camera: the exposure schedule with occlusion, the smear along each
robot's exact arc (sign conventions against the simulator core), and the node publishing
/camera/image_raw (rate, size, stamps at the exposures, latency, discs where the camera model
puts the ground truth; one simulator for the module); a bad camera model is one FATAL line."""
from __future__ import annotations

import math
import subprocess
import threading

import numpy as np
import pytest

from helpers import PYTHON, Processes, header_ns, ros_env, stop, wait_until
from microdubins_ros.core.camera import Camera, CameraModel, Scene, render_scene
from microdubins_ros.core.camera_model import PlaneCamera
from microdubins_ros.core.model import alpha_from_yaw
from microdubins_ros.core.propagation import arc
from microdubins_ros.core.render import Renderer, RenderSettings, exposure_positions, exposure_times
from microdubins_ros.core.sim_core import SimCore
from microdubins_ros.core.units import NS_PER_S


# -- ROS-free ----------------------------------------------------------------------------------
def test_capture_keeps_the_schedule_and_occludes_robots():
    cam = Camera(CameraModel(rate=20.0, latency=0.05, dropout=0.3, seed=4), 0)
    states = np.column_stack([np.arange(50.0), np.zeros(50), np.zeros(50)])
    frames = [cam.capture(t, states, np.full(50, 0.5)) for t in cam.exposures_until(5 * NS_PER_S)]
    assert [f.stamp_ns for f in frames] == [k * NS_PER_S // 20 for k in range(1, 101)]
    assert all(f.release_ns == f.stamp_ns + 50_000_000 for f in frames)
    seen = np.array([f.scene.visible for f in frames])
    assert 0.25 < 1.0 - seen.mean() < 0.35  # occluded with the dropout probability
    for f in frames:  # the exact positions of the robots seen, in robot order; the whole scene kept
        np.testing.assert_array_equal(f.positions, states[f.scene.visible, :2])
        np.testing.assert_array_equal(f.scene.states, states)
    assert len(cam.release(5 * NS_PER_S)) == 99  # the last one is due 50 ms later


@pytest.mark.parametrize("bz", [0.8, -1.3])
def test_smear_follows_the_simulated_arcs_centred_on_the_stamp(bz):
    """exposure_positions with SimCore.turn_rates are the states the simulator integrates at
    each sub-step instant, before and after the stamp, for either sign of the field."""
    start = np.array([[0.2, -0.1, 0.3], [1.0, 2.0, -2.0]])
    radius, qm = np.array([1.0, 0.5]), np.array([1.0, 0.7])
    stamp, exposure, k = 2 * NS_PER_S, 0.4, 8
    instants = [stamp + int(round(t * NS_PER_S)) for t in exposure_times(exposure, k)]
    core = SimCore(start, radius, qm, t_ns=0)
    core.command(0, bz)
    truth = []
    for t in instants[: k // 2] + [stamp] + instants[k // 2:]:
        core.advance(t)
        truth.append(core.state[:, :2].copy())
        if t == stamp:
            at_stamp, rates = core.state.copy(), core.turn_rates()
    np.testing.assert_allclose(rates, qm * bz)
    smear = exposure_positions(at_stamp, radius, rates, exposure, k)
    np.testing.assert_allclose(smear, np.array(truth[: k // 2] + truth[k // 2 + 1:]), atol=1e-9)


def test_render_scene_draws_the_visible_robots_at_their_mid_exposure_positions():
    from microdubins_ros.core.blob_detector import detect_blobs, settings_for
    cam = PlaneCamera.from_parameters(320, 240, 40.0)
    renderer = Renderer(cam, 0.15, RenderSettings(illumination=0.3))
    states = np.array([[-1.5, 0.0, 0.5 * math.pi], [1.5, 0.0, 1.5 * math.pi], [0.0, 2.0, 0.0]])
    scene = Scene(states, np.array([1.0, 0.5, 1.0]), np.array([True, True, False]))
    img = render_scene(renderer, scene, np.ones(3), 0.05)
    blobs = detect_blobs(img, settings_for(cam, 0.15))
    assert len(blobs) == 2  # the occluded robot is not drawn
    want = cam.to_pixel(states[:2, :2])
    got = blobs.pixels[np.argsort(blobs.pixels[:, 0])]
    assert np.abs(got - want).max() < 0.1, (got, want)


def test_parameters_build_the_renderer_and_refuse_two_camera_modes():
    from microdubins_ros.nodes.simulator import SimulatorParameters
    p = SimulatorParameters(camera_image_rate=30.0, camera_image_width=160, camera_image_height=120,
                            camera_markers=[3.0, 0.0, 0.0, 1.0, 0.0], camera_specks=4, camera_pixel_noise=3.0,
                            camera_illumination=0.0)
    renderer = p.renderer(p.body_radius(p.fleet()))
    assert (renderer.camera.width, renderer.camera.height) == (160, 120)
    assert renderer.settings.specks == 4 and renderer.settings.pixel_noise == 3.0
    assert renderer.floor.min() < 0.1 < 0.9 < renderer.floor.max()  # the marker's black and white modules
    model = p.camera()
    assert (model.rate, model.position_std) == (30.0, 0.0)
    with pytest.raises(ValueError, match="camera_rate and camera_image_rate"):
        SimulatorParameters(camera_image_rate=30.0, camera_rate=30.0).camera()
    with pytest.raises(ValueError, match="camera_markers"):
        SimulatorParameters(camera_markers=[1.0, 2.0]).renderer(np.array([0.1]))


def test_turn_rates_follow_the_lagged_field():
    core = SimCore(np.zeros((2, 3)), [1.0, 1.0], [1.0, 0.5], coil_time_constant=0.1, t_ns=0)
    core.command(0, 2.0)
    core.advance(NS_PER_S // 10)
    np.testing.assert_allclose(core.turn_rates(), np.array([1.0, 0.5]) * 2.0 * (1 - math.exp(-1.0)))


# -- the node ----------------------------------------------------------------------------------
RATE, LATENCY, EXPOSURE, RTF, TICK_RATE = 5.0, 0.2, 0.05, 2.0, 100.0
W, H, PPM, BODY = 320, 240, 40.0, 0.15
QM, BZ = (1.0, 0.5), 1.0
START = ((-1.5, 0.0, 0.0), (1.5, 0.0, math.pi))  # x, y, yaw: CCW circles inside the view


def sim_args(*extra: str) -> list[str]:
    return [PYTHON, "-m", "microdubins_ros.nodes.simulator", "--ros-args",
            "-p", "robot_names:=[a, b]", "-p", f"robot_x:=[{START[0][0]}, {START[1][0]}]",
            "-p", f"robot_y:=[{START[0][1]}, {START[1][1]}]", "-p", f"robot_yaw:=[{START[0][2]}, {START[1][2]}]",
            "-p", f"robot_charge_to_mass:=[{QM[0]}, {QM[1]}]",
            "-p", f"camera_image_width:={W}", "-p", f"camera_image_height:={H}",
            "-p", f"camera_pixels_per_metre:={PPM}", "-p", f"robot_body_radius:=[{BODY}]", *extra]


@pytest.fixture(scope="module")
def image_sim():
    """The simulator rendering its camera, with the field on (the robots move), and a listener
    collecting images, ground truth and the clock."""
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, MagneticField

    import helpers
    from microdubins_ros.core.cdr import decode_pose_array
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.client import spin_in_background

    args = sim_args("-p", f"real_time_factor:={RTF}", "-p", f"publish_rate:={TICK_RATE}",
                    "-p", f"camera_image_rate:={RATE}", "-p", f"camera_latency:={LATENCY}",
                    "-p", f"camera_exposure:={EXPOSURE}", "-p", "camera_pixel_noise:=2.0")
    got = {"clock": 0, "images": [], "truth": [], "applied": []}
    lock = threading.Lock()

    def on_clock(msg):
        with lock:
            got["clock"] = msg.clock.sec * NS_PER_S + msg.clock.nanosec

    def on_image(msg):
        with lock:
            got["images"].append((msg, got["clock"]))

    def on_truth(data):
        t, _, poses = decode_pose_array(data)
        with lock:
            got["truth"].append((t, poses.copy()))

    def on_applied(msg):
        with lock:
            got["applied"].append((header_ns(msg), msg.magnetic_field.z))

    with Processes() as procs:
        proc = procs.start(args)
        node = helpers.PrivateNode("sim_camera_image_listener")
        n = node.node
        n.create_subscription(Clock, "/clock", on_clock, qos.CLOCK)
        n.create_subscription(Image, "/camera/image_raw", on_image,
                              QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE))
        n.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)
        n.create_subscription(MagneticField, "/field/applied", on_applied, qos.EVENTS)
        field = n.create_publisher(MagneticField, "/field", qos.FIELD)
        thread = spin_in_background(node.executor, node.context)
        try:
            assert wait_until(lambda: field.get_subscription_count() > 0, 30.0), proc.poll()
            msg = MagneticField()
            msg.magnetic_field.z = BZ  # stamp 0: now; sent until applied (a new writer's first may be lost)
            assert wait_until(lambda: field.publish(msg) or [a for a in got["applied"] if a[1] == BZ],
                              30.0, 0.3), proc.poll()
            on_at = [a for a in got["applied"] if a[1] == BZ][0][0]
            # frames exposed wholly under the field, received once the clock is seen here too
            assert wait_until(lambda: sum(header_ns(m) > on_at + EXPOSURE * NS_PER_S and c > 0
                                          for m, c in got["images"]) >= 30, 60.0), (len(got["images"]), proc.poll())
            with lock:
                snapshot = {k: list(v) if isinstance(v, list) else v for k, v in got.items()}
            yield proc, n, snapshot, on_at
        finally:
            node.close()
            thread.join(5)
            stop(proc)  # SIGINT: a killed node would linger on the graph for its lease


@pytest.mark.ros
def test_images_at_the_rate_size_and_exposure_stamps(image_sim):
    proc, node, got, _ = image_sim
    msgs = [m for m, _ in got["images"]]
    stamps = np.array([header_ns(m) for m in msgs])
    period = int(round(NS_PER_S / RATE))
    assert np.all(stamps % period == 0) and np.all(np.diff(stamps) > 0)
    assert np.median(np.diff(stamps)) == period  # one image per exposure
    assert np.mean(np.diff(stamps) == period) > 0.7   # a loaded machine's simulator skips some
    for m in msgs:
        assert (m.encoding, m.width, m.height, m.step, m.header.frame_id) == ("mono8", W, H, W, "camera")
        assert len(m.data) == W * H
    names = {t for t, _ in node.get_publisher_names_and_types_by_node("simulator", "/")}
    assert {"/camera/image_raw", "/robots/ground_truth", "/clock"} <= names
    assert not names & {"/robots/poses", "/camera/detections"}, names
    assert proc.poll() is None


@pytest.mark.ros
def test_released_camera_latency_after_the_exposure(image_sim):
    _, _, got, _ = image_sim
    late = np.array([c - header_ns(m) for m, c in got["images"] if c > 0][1:]) / NS_PER_S
    # the sim clock seen here comes once per tick, best effort: it trails by up to a tick, and more
    # when this process is slow to take it (the whole machine loaded)
    tick = RTF / TICK_RATE
    print(f"images: {len(late)}, sim clock at receipt - stamp: median {np.median(late):.4f} s (latency {LATENCY} s)")
    assert LATENCY - 2 * tick <= np.median(late) and np.percentile(late, 10) <= LATENCY + tick, late
    assert np.percentile(late, 10) > 0.0


@pytest.mark.ros
def test_discs_are_where_the_camera_model_puts_the_ground_truth(image_sim):
    from microdubins_ros.core.blob_detector import detect_blobs, settings_for
    _, _, got, on_at = image_sim
    cam = PlaneCamera.from_parameters(W, H, PPM)
    settings = settings_for(cam, BODY)
    truth = got["truth"]
    truth_t = np.array([t for t, _ in truth])
    qm = np.array(QM)
    errors = []
    for m, _ in got["images"]:
        t = header_ns(m)
        # the latest exact state before the stamp, under the field, carried forward to it on its arc
        # (a robot never reverses: a negative turn would be the other way round, not back in time)
        i = int(np.searchsorted(truth_t, t, side="right")) - 1
        if t <= on_at + EXPOSURE * NS_PER_S or i < 0 or truth_t[i] < on_at:
            continue
        poses = truth[i][1]
        states = np.column_stack([poses[:, 0], poses[:, 1], alpha_from_yaw(np.arctan2(
            2 * poses[:, 5] * poses[:, 6], 1 - 2 * poses[:, 5] ** 2))])
        at = arc(states, 1.0, qm * BZ * (t - truth_t[i]) / NS_PER_S)
        want = cam.to_pixel(at[:, :2])
        img = np.frombuffer(bytes(m.data), np.uint8).reshape(H, W)
        blobs = detect_blobs(img, settings)
        assert len(blobs) == 2, (t, blobs)
        d = np.linalg.norm(blobs.pixels[:, None, :] - want[None, :, :], axis=-1)
        errors.append(d.min(axis=0))
    errors = np.array(errors)
    print(f"{len(errors)} frames, disc centre - camera model of the truth: median {np.median(errors):.3f} px, "
          f"max {errors.max():.3f} px")
    assert len(errors) >= 25
    # robot a moves 2 px during the exposure: a stamp at its start (not mid) would be 1 px off
    assert errors.max() < 0.5, errors


@pytest.mark.ros
def test_a_bad_camera_model_is_one_fatal_line_and_exit_2():
    for bad in (["-p", "camera_homography:=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]"],
                ["-p", "robot_body_radius:=[0.0]"]):
        r = subprocess.run(sim_args("-p", "camera_image_rate:=30.0", *bad), env=ros_env(), capture_output=True,
                           text=True, timeout=60)
        # (Fast DDS's own shared-memory transport may complain of a port a killed process left in
        # /dev/shm: the middleware's line, not the node's)
        lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip() and "RTPS_TRANSPORT_SHM" not in ln]
        assert r.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0], (r.returncode, lines)
        assert "Traceback" not in r.stderr

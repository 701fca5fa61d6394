"""The camera detector node: rendered frames of three robots (mono8, bgr8, mono16, rgba8 Image; png
CompressedImage) give their true positions, stamped with the image's stamp; bad frames are one
warning each and skipped, the node answers a good frame after; a slow detector skips to the
newest frame rather than queueing; the live detector parameters; a missing or singular
calibration file is one FATAL line, exit 2; the parameter and topic tables of the reference.

One module: two detector processes (raw Image with the overlay on, and ``compressed: true``
under another name), one test node publishing the frames."""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import PYTHON, PrivateNode, Processes, stop, wait_for_line, wait_until
from microdubins_ros.core.camera_model import PlaneCamera
from microdubins_ros.core.render import Renderer
from microdubins_ros.core.units import NS_PER_S

MODULE = "microdubins_ros.nodes.camera_detector"
RAW, PNG, CAL = "camera_detector", "camera_detector_png", "camera_detector_cal"
PNG_DETECTIONS, CAL_DETECTIONS, TILTED = "/camera/detections_png", "/camera/detections_cal", "/tilted/image_raw"
#: A small camera (77 kB mono8 frames): large frames over best effort are often lost by DDS on a
#: busy host (a fragment dropped by a full socket buffer loses the frame), and each loss costs a retry.
WIDTH, HEIGHT = 320, 240
CAMERA_ARGS = ("-p", f"camera_image_width:={WIDTH}", "-p", f"camera_image_height:={HEIGHT}")
TRUE = np.array([[0.0, 0.0], [2.3, 1.1], [-2.6, -1.7]])  # m, in the camera's view (±4 × ±3 m at 40 px/m)
TIMEOUT = 60.0


def _frame() -> np.ndarray:
    """A mono8 frame of the robots at TRUE, through the camera model of the detectors (WIDTH ×
    HEIGHT, the default 40 px/m; body radius 0.1 R = 0.1 m)."""
    camera = PlaneCamera.from_parameters(WIDTH, HEIGHT, 40.0)
    return Renderer(camera, 0.1).render(TRUE)


FRAME = _frame()


def tilted_camera() -> PlaneCamera:
    """A camera looking at the plane at a tilt (a perspective homography), rotated and off-centre."""
    from microdubins_ros.core.camera_model import homography_from_view
    h = homography_from_view(WIDTH, HEIGHT, 35.0, (0.1, -0.2), 0.4)
    c = np.array([[1.0, 0.0, -(WIDTH - 1) / 2], [0.0, 1.0, -(HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
    tilt = np.linalg.inv(c) @ np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [8e-4, -6e-4, 1.0]]) @ c
    return PlaneCamera(WIDTH, HEIGHT, tilt @ h)


def png_frame() -> bytes:
    """FRAME as png bytes."""
    import cv2
    ok, png = cv2.imencode(".png", FRAME)
    assert ok
    return bytes(png.tobytes())


class Bench:
    """The test node: image publishers, and what comes back from the detectors."""

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CompressedImage, Image

        from microdubins_ros.nodes.client import spin_in_background
        self.private = PrivateNode("camera_detector_bench")
        node = self.private.node
        # reliable (a tutorial-default publisher) for the raw topic, best effort for the compressed one
        self.raw_pub = node.create_publisher(Image, "/camera/image_raw", 10)
        self.png_pub = node.create_publisher(CompressedImage, "/camera/image_raw/compressed", qos_profile_sensor_data)
        self.tilted_pub = node.create_publisher(Image, TILTED, 10)
        self.got: dict[str, list[tuple[float, object]]] = {"/camera/detections": [], PNG_DETECTIONS: [],
                                                           CAL_DETECTIONS: [], "/camera/detections_image": []}
        self.status: dict[str, dict[str, str]] = {}
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        for topic in ("/camera/detections", PNG_DETECTIONS, CAL_DETECTIONS):
            node.create_subscription(PoseArray, topic, lambda m, t=topic: self.got[t].append((time.monotonic(), m)),
                                     reliable)
        node.create_subscription(Image, "/camera/detections_image",
                                 lambda m: self.got["/camera/detections_image"].append((time.monotonic(), m)),
                                 reliable)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, reliable)
        self.thread = spin_in_background(self.private.executor, self.private.context)
        self.stamp = 1_000 * NS_PER_S

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def next_stamp(self) -> int:
        self.stamp += NS_PER_S // 30
        return self.stamp

    def image(self, frame: np.ndarray, kind: str, stamp: int, **fields):
        """An Image of the grey ``frame`` as ``kind`` (mono8, mono16, bgr8, rgba8), ``fields`` overriding."""
        from sensor_msgs.msg import Image
        data = {"mono8": frame, "mono16": frame.astype("<u2") * 257,
                "bgr8": np.repeat(frame[:, :, None], 3, axis=2),
                "rgba8": np.dstack([frame, frame, frame, np.full_like(frame, 255)])}[kind]
        msg = Image(height=frame.shape[0], width=frame.shape[1], encoding=kind, is_bigendian=0,
                    step=data.nbytes // frame.shape[0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)
        msg.header.frame_id = "camera"
        msg.data = np.ascontiguousarray(data).tobytes()
        for k, v in fields.items():
            setattr(msg, k, v)
        return msg

    def compressed(self, data: bytes, stamp: int, fmt: str = "png"):
        from sensor_msgs.msg import CompressedImage
        msg = CompressedImage(format=fmt)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS_PER_S)
        msg.data = data
        return msg

    def answer(self, topic: str, stamp: int):
        """The message on ``topic`` stamped ``stamp``, or None."""
        for _, m in list(self.got[topic]):
            if m.header.stamp.sec * NS_PER_S + m.header.stamp.nanosec == stamp:
                return m
        return None

    def roundtrip(self, topic: str, publish, timeout: float = TIMEOUT):
        """Publish a frame (``publish(stamp)``) until its answer comes on ``topic`` (best effort:
        the first frames may go before the subscription matched); (stamp, answer)."""
        deadline = time.monotonic() + timeout
        tries = 0
        while time.monotonic() < deadline:
            stamp = self.next_stamp()
            publish(stamp)
            tries += 1
            got = wait_until(lambda s=stamp: self.answer(topic, s), 1.0)
            if got is not None:
                if tries > 1:
                    print(f"{topic}: answered after {tries} frames")
                return stamp, got
        raise AssertionError(f"no answer on {topic} within {timeout} s ({tries} frames)")

    def close(self) -> None:
        self.private.close()
        self.thread.join(5)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The three detectors (raw, png, calibrated) and the bench; their stderr is read by ``wait_for_line``."""
    from microdubins_ros.core.calibration import Calibration, write_calibration
    calibration = tmp_path_factory.mktemp("camera_detector") / "calibration.yaml"
    write_calibration(calibration, Calibration(tilted_camera().pixel_to_map, 0.0, 0.0, 4, 4, (WIDTH, HEIGHT), "test"))
    with Processes() as procs:
        raw = procs.start([PYTHON, "-m", MODULE, "--ros-args", *CAMERA_ARGS, "-p", "publish_overlay:=true"])
        png = procs.start([PYTHON, "-m", MODULE, "--ros-args", *CAMERA_ARGS, "-r", f"__node:={PNG}",
                           "-p", "compressed:=true",
                           "-p", f"detections_topic:={PNG_DETECTIONS}"])
        cal = procs.start([PYTHON, "-m", MODULE, "--ros-args", "-r", f"__node:={CAL}", "-p",
                           f"calibration_file:={calibration}", "-p", f"image_topic:={TILTED}",
                           "-p", f"detections_topic:={CAL_DETECTIONS}"])
        bench = Bench()
        try:
            for proc in (raw, png, cal):
                wait_for_line(proc, "detecting robots in", TIMEOUT)
            yield bench, raw, png
        finally:
            bench.close()
            for proc in (raw, png, cal):
                code, _, err = stop(proc)
                assert code == 0 and "Traceback" not in err, err[-3000:]


def check_positions(msg, stamp: int) -> None:
    """``msg`` has the three true positions (within 0.01 m), the image's stamp, map frame, identity orientation."""
    assert msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec == stamp
    assert msg.header.frame_id == "map"
    got = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                     p.orientation.z, p.orientation.w] for p in msg.poses])
    assert got.shape == (3, 7), got
    err = np.linalg.norm(got[:, None, :2] - TRUE[None], axis=2).min(axis=0)
    print(f"detection error [m]: {np.round(err, 5)}")
    assert err.max() < 0.01, (got[:, :2], TRUE)
    assert np.all(got[:, 2] == 0) and np.all(got[:, 3:6] == 0) and np.all(got[:, 6] == 1)


@pytest.mark.ros
@pytest.mark.parametrize("encoding", ["mono8", "bgr8", "mono16", "rgba8"])
def test_rendered_frames_give_the_true_positions(rig, encoding):
    bench, _, _ = rig
    stamp, msg = bench.roundtrip("/camera/detections",
                                 lambda s: bench.raw_pub.publish(bench.image(FRAME, encoding, s)))
    check_positions(msg, stamp)
    overlay = wait_until(lambda: bench.answer("/camera/detections_image", stamp), 10.0)
    assert overlay is not None and overlay.encoding == "bgr8" and (overlay.width, overlay.height) == (WIDTH, HEIGHT)


@pytest.mark.ros
def test_a_calibration_file_maps_a_tilted_camera(rig):
    bench, _, _ = rig
    frame = Renderer(tilted_camera(), 0.1).render(TRUE)
    stamp, msg = bench.roundtrip(CAL_DETECTIONS, lambda s: bench.tilted_pub.publish(bench.image(frame, "mono8", s)))
    check_positions(msg, stamp)


@pytest.mark.ros
def test_a_png_compressed_frame_gives_the_true_positions(rig):
    bench, _, _ = rig
    png = png_frame()
    stamp, msg = bench.roundtrip(PNG_DETECTIONS, lambda s: bench.png_pub.publish(bench.compressed(png, s)))
    check_positions(msg, stamp)


BAD_RAW = {  # kind of fault → (the warning's words, Image fields)
    "step": ("is less than width", dict(step=100)),
    "size": ("bytes, but step × height", dict(height=479)),
    "encoding": ("unsupported image encoding", dict(encoding="yuv422")),
    "zero": ("zero size", dict(width=0)),
    "huge": ("is larger than", dict(width=20000, height=20000, step=20000)),
}


def until_warned(proc, words: str, publish) -> None:
    """Publish a bad frame until the detector has warned of it (best effort: a large frame may
    be lost on the way), then twice more: counted, not warned again."""
    wait_for_line(proc, "")  # start the stderr reader
    deadline = time.monotonic() + TIMEOUT
    while not any(words in line for line in proc.stderr_lines):
        assert time.monotonic() < deadline, f"no warning {words!r}: {''.join(proc.stderr_lines)[-2000:]}"
        publish()
        wait_until(lambda: any(words in line for line in proc.stderr_lines), 1.0)
    publish()
    publish()


@pytest.mark.ros
def test_bad_frames_are_one_warning_each_and_skipped(rig):
    bench, raw, png = rig
    for words, fields in BAD_RAW.values():
        until_warned(raw, words, lambda f=fields: bench.raw_pub.publish(bench.image(FRAME, "mono8",
                                                                                    bench.next_stamp(), **f)))
    corrupt = bytes([0xFF, 0xD8, 0xFF, 0xE0]) + bytes(range(256)) * 4
    until_warned(png, "does not decode",
                 lambda: bench.png_pub.publish(bench.compressed(corrupt, bench.next_stamp(), "jpeg")))
    # still answering, right
    stamp, msg = bench.roundtrip("/camera/detections", lambda s: bench.raw_pub.publish(bench.image(FRAME, "mono8", s)))
    check_positions(msg, stamp)
    png_bytes = png_frame()
    stamp, msg = bench.roundtrip(PNG_DETECTIONS, lambda s: bench.png_pub.publish(bench.compressed(png_bytes, s)))
    check_positions(msg, stamp)
    assert wait_until(lambda: int(bench.status.get(f"microdubins/{RAW}", {}).get("bad_frames", 0)) >= len(BAD_RAW),
                      10.0), bench.status
    assert wait_until(lambda: int(bench.status.get(f"microdubins/{PNG}", {}).get("bad_frames", 0)) >= 1, 10.0)
    for proc, words in [(raw, w) for w, _ in BAD_RAW.values()] + [(png, "does not decode")]:
        lines = [line for line in proc.stderr_lines if words in line]
        assert len(lines) == 1 and "WARN" in lines[0] and "bad frame skipped" in lines[0], lines


@pytest.mark.ros
def test_a_slow_detector_skips_to_the_newest_frame_instead_of_queueing(rig):
    """A 200 Hz camera and a detector made slow (a 101 px opening: about 25 ms per frame): the
    frames that arrive while one is processed displace each other (frames_skipped grows), the
    answers come in stamp order, and the last answer of the burst comes within a frame's
    processing of its end, not after a queue of them."""
    from microdubins_ros.commands.param import ParamClient
    bench, _, _ = rig
    name = f"microdubins/{RAW}"
    bench.roundtrip("/camera/detections", lambda s: bench.raw_pub.publish(bench.image(FRAME, "mono8", s)))
    assert wait_until(lambda: name in bench.status, 10.0), bench.status
    params = ParamClient(bench.private.node, RAW, TIMEOUT)
    try:
        assert params.set("opening", 50) == (True, "")
        before = int(bench.status[name]["frames_skipped"])
        first = len(bench.got["/camera/detections"])
        msgs = [bench.image(FRAME, "mono8", bench.next_stamp()) for _ in range(40)]
        for m in msgs:  # at a camera's pace: DDS drops frames of a burst sent all at once
            bench.raw_pub.publish(m)
            time.sleep(0.005)
        sent = time.monotonic()
        # the newest frame is answered (unless DDS lost it), within about one frame's processing
        wait_until(lambda: bench.answer("/camera/detections", bench.stamp), 3.0)
        skipped = wait_until(lambda: int(bench.status[name]["frames_skipped"]) - before, 10.0)
        answered = [(t, m.header.stamp.sec * NS_PER_S + m.header.stamp.nanosec) for t, m in
                    bench.got["/camera/detections"][first:]]
        print(f"{len(answered)} of {len(msgs)} frames answered, {skipped} skipped; the last answer "
              f"{(answered[-1][0] - sent) * 1e3:.0f} ms after the last frame")
        assert skipped and 0 < len(answered) < len(msgs), bench.status[name]
        stamps = [s for _, s in answered]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        assert answered[-1][0] - sent < 0.8  # a queue of the frames would take 40 × 25 ms (or more) more
    finally:
        assert params.set("opening", 1) == (True, "")
        params.close()
    stamp, msg = bench.roundtrip("/camera/detections", lambda s: bench.raw_pub.publish(bench.image(FRAME, "mono8", s)))
    check_positions(msg, stamp)


@pytest.mark.ros
def test_live_detector_parameters(rig):
    from microdubins_ros.commands.param import ParamClient
    bench, _, _ = rig
    params = ParamClient(bench.private.node, RAW, TIMEOUT)
    try:
        ok, reason = params.set("threshold", "sometimes")
        assert not ok and "threshold must be one of" in reason
        ok, reason = params.set("calibration_file", "x.yaml")
        assert not ok and "read-only" in reason
        ok, reason = params.set("min_area", 5.0)  # above max_area: the detector refuses it
        assert not ok and "max_area > min_area" in reason
        assert params.set("min_circularity", 1.0) == (True, "")  # no pixel disc is that round
        _, msg = bench.roundtrip("/camera/detections", lambda s: bench.raw_pub.publish(bench.image(FRAME, "mono8", s)))
        assert len(msg.poses) == 0
        assert params.set("min_circularity", 0.6) == (True, "")
        stamp, msg = bench.roundtrip("/camera/detections",
                                     lambda s: bench.raw_pub.publish(bench.image(FRAME, "mono8", s)))
        check_positions(msg, stamp)
    finally:
        params.close()


@pytest.mark.ros
def test_the_running_detectors_have_the_documented_topics(rig):
    from test_docs_reference import Graph, documented_endpoints
    bench, _, _ = rig
    graph = Graph(bench.private.node, [], None)
    doc = documented_endpoints(graph, "camera_detector")
    optional = {"/clock", "/camera/image_raw/compressed"}
    want = {k: {e for e in v if e[0] not in optional} for k, v in doc.items()}
    assert wait_until(lambda: graph.endpoints(RAW) == want, 10.0), (graph.endpoints(RAW), want)
    png = {k: {e for e in v if e[0] not in {"/clock", "/camera/image_raw", "/camera/detections_image"}}
           for k, v in doc.items()}
    png["pub"] = {(PNG_DETECTIONS if t == "/camera/detections" else t, ty) for t, ty in png["pub"]}
    assert wait_until(lambda: graph.endpoints(PNG) == png, 10.0), (graph.endpoints(PNG), png)


@pytest.mark.ros
def test_a_missing_or_singular_calibration_file_is_one_fatal_line(tmp_path):
    singular = tmp_path / "singular.yaml"
    singular.write_text("pixel_to_map: [1, 2, 3, 2, 4, 6, 0, 0, 1]\n")
    runs = [subprocess.Popen([sys.executable, "-m", MODULE, "--ros-args", "-r", f"__node:=calib{i}",
                              "-p", f"calibration_file:={path}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True) for i, path in enumerate([tmp_path / "missing.yaml", singular])]
    for proc, what in zip(runs, ("missing.yaml", "singular"), strict=True):
        try:
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        lines = [line for line in (out + err).splitlines() if line.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0] and what in lines[0], (out, err)

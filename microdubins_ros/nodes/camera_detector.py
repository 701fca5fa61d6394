"""Camera detector node: camera images → robot positions in the map (``/camera/detections``).

Subscribes to ``image_topic`` (``sensor_msgs/Image``; with ``compressed: true`` to
``<image_topic>/compressed``, ``sensor_msgs/CompressedImage``) with sensor-data QoS, so that
reliable and best-effort cameras both match.  Each frame is checked and decoded
(``core.image_buffer``: a bad frame is one rate-limited warning per kind, skipped and counted),
its robots found as blobs (``core.blob_detector``), their centroids mapped pixel → map through
the homography of ``calibration_file`` (``microdubins calibrate``) or of the shared camera
parameters, and published as a ``PoseArray`` stamped with the image's own stamp (the
exposure), as the tracker bridge reads it.  Frames are processed on a worker thread fed by a
latest-wins slot: a slow frame never builds a queue, the frames it displaced are counted.
Interface: docs/ros-interface.md.
"""
from __future__ import annotations

import dataclasses
import re
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage, Image

from ..core.blob_detector import Blobs, DetectorSettings, detect_in_map, detector_settings
from ..core.calibration import detector_camera
from ..core.camera_model import PlaneCamera
from ..core.cdr import encode_pose_array
from ..core.image_buffer import ImageError, decode_compressed, image_array, to_gray
from ..core.names import relative, resolve
from . import qos
from .messages import stamp_ns
from .parameters import CameraViewParameters, FleetParameters, declare_parameters, param, watch_parameters
from .runner import run_node

_START = "the subscriptions, publishers and camera model are built once at start-up; restart the node"
#: Seconds between two warnings of one kind of bad frame.
WARN_PERIOD = 10.0
#: The overlay of ``publish_overlay`` (the frame with the detections drawn; RViz's Image display).
OVERLAY_TOPIC = "/camera/detections_image"
#: The status name on /diagnostics: this prefix and the node's name.
STATUS_PREFIX = "microdubins/"


@dataclass(frozen=True)
class CameraDetectorParameters(FleetParameters, CameraViewParameters):
    """The detector's parameters; the robots and the camera model come from ``/**``."""

    image_topic: str = param("/camera/image_raw", "sensor_msgs/Image topic of the camera.", why=_START)
    compressed: bool = param(False, "Subscribe to <image_topic>/compressed (sensor_msgs/CompressedImage, "
                                    "jpeg or png) instead.", why=_START)
    calibration_file: str = param("", "Pixel -> map calibration (YAML of 'microdubins calibrate'); empty: the "
                                      "shared camera_* parameters.", why=_START)
    detections_topic: str = param("/camera/detections", "PoseArray topic of the detections.", why=_START)
    frame_id: str = param("map", "Frame of the detections.", why=_START)
    publish_overlay: bool = param(False, "Publish /camera/detections_image (bgr8: the frame with the "
                                         "detections drawn).", why=_START)
    threshold: str = param("adaptive", "Foreground threshold: fixed, otsu or adaptive.", live=True)
    threshold_value: float = param(128.0, "Fixed threshold: grey level (8-bit) a robot is darker (or lighter) "
                                          "than.", lo=0.0, hi=255.0, live=True)
    adaptive_block: int = param(0, "Adaptive threshold: side of the local mean's window [px], odd; 0 = 4 "
                                   "robot diameters.", lo=0, hi=4095, live=True)
    adaptive_offset: float = param(20.0, "Adaptive threshold: a robot differs from the local mean by more than "
                                         "this [grey levels].", lo=0.0, hi=255.0, live=True)
    polarity: str = param("dark", "dark: dark robots on a light floor; light: light robots on a dark one.",
                          live=True)
    opening: int = param(1, "Radius of the morphological opening [px]; 0 = none.", lo=0, hi=50, live=True)
    expected_area: float = param(0.0, "One robot's blob area [px^2]; 0 = from robot_body_radius and the camera "
                                      "model at the image centre.", lo=0.0, hi=1e8, live=True)
    min_area: float = param(0.5, "Smallest blob, x the expected area.", lo=0.0, hi=100.0, live=True)
    max_area: float = param(1.6, "Largest single-robot blob, x the expected area (larger: touching robots).",
                            lo=0.0, hi=100.0, live=True)
    min_circularity: float = param(0.6, "Smallest circularity 4 pi A / P^2 of a blob (a fibre is thinner).",
                                   lo=0.0, hi=1.0, live=True)
    split_touching: bool = param(True, "Split a blob of k robots' area that narrows between them into k "
                                       "detections; false: report it once.", live=True)
    margin: int = param(2, "Pixels around a blob included in its centroid (anti-aliased edges, blur).",
                        lo=0, hi=50, live=True)
    reject_border: bool = param(True, "Drop blobs touching the image's edge (a robot partly out of view).",
                                live=True)

    def detector_settings(self, camera: PlaneCamera, body_radius: float) -> DetectorSettings:
        """The blob detector's settings (ValueError naming what is wrong)."""
        return detector_settings(camera, body_radius, dataclasses.asdict(self))


class Stats:
    """Counters for /diagnostics (totals, and the current period's frames, detections and times)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.frames = self.skipped = self.bad = 0
        self.period_frames = self.period_detections = 0
        self.period_ms: list[float] = []
        self.last_detections = 0
        self.last_frame: float | None = None

    def frame(self, detections: int, ms: float) -> None:
        with self.lock:
            self.frames += 1
            self.period_frames += 1
            self.period_detections += detections
            self.period_ms.append(ms)
            self.last_detections = detections
            self.last_frame = time.monotonic()


class CameraDetector(Node):
    """Publishes /camera/detections (and optionally /camera/detections_image) from camera images."""

    def __init__(self) -> None:
        super().__init__("camera_detector")
        self.params = p = declare_parameters(self, CameraDetectorParameters)
        fleet = p.fleet()
        # a bad calibration file is a ValueError: one FATAL line, exit 2
        self.camera, source = detector_camera(p.calibration_file, p.camera_image_width, p.camera_image_height,
                                              p.plane_camera)
        self.body_radius = float(np.median(p.body_radius(fleet)))
        self.settings = p.detector_settings(self.camera, self.body_radius)
        self.stats = Stats()
        self.warned: dict[str, tuple[float, int]] = {}  # kind → (last warning, suppressed since)
        self.size_warned = False
        self.slot: Any = None  # the newest frame (Image or CompressedImage) not yet taken by the worker
        self.cv = threading.Condition()
        self.closed = False
        self.detections_pub = self.create_publisher(PoseArray, resolve(p.detections_topic, self.get_namespace()),
                                                     qos.STATE)
        self.overlay_pub = self.create_publisher(Image, relative(OVERLAY_TOPIC), qos.STATE) \
            if p.publish_overlay else None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        image_topic = resolve(p.image_topic, self.get_namespace())   # a stack name (core/names)
        topic = f"{image_topic.rstrip('/')}/compressed" if p.compressed else image_topic
        kind = CompressedImage if p.compressed else Image
        # best effort: matches a best-effort camera driver and a reliable one alike
        self.image_sub = self.create_subscription(kind, topic, self._on_image, qos_profile_sensor_data)
        watch_parameters(self, lambda: self.params, self._check, self._apply)
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.worker = threading.Thread(target=self._work, name="detector", daemon=True)
        self.worker.start()
        s = self.settings
        self.get_logger().info(f"detecting robots in {topic} ({self.camera.width}×{self.camera.height} px, "
                               f"{s.threshold} threshold, {s.polarity} robots, expected area "
                               f"{s.expected_area:.1f} px²) through {source}; detections on {p.detections_topic}")

    # -- parameters --------------------------------------------------------------------------------
    def _check(self, new: CameraDetectorParameters, changed: set[str]) -> None:
        new.detector_settings(self.camera, self.body_radius)

    def _apply(self, new: CameraDetectorParameters, changed: set[str]) -> None:
        self.params = new
        self.settings = new.detector_settings(self.camera, self.body_radius)

    # -- frames ------------------------------------------------------------------------------------
    def _on_image(self, msg: Any) -> None:
        """Latest wins: a frame not yet taken by the worker is displaced (and counted)."""
        with self.cv:
            if self.slot is not None:
                with self.stats.lock:
                    self.stats.skipped += 1
            self.slot = msg
            self.cv.notify()

    def _work(self) -> None:
        while True:
            with self.cv:
                while self.slot is None and not self.closed:
                    self.cv.wait(0.5)
                if self.closed:
                    return
                frame, self.slot = self.slot, None
            try:
                self._process(frame)
            except Exception as exc:  # a frame must never stop the worker: counted as bad
                self._bad(f"frame not processed: {type(exc).__name__}: {exc}")

    def _gray(self, msg: Any) -> np.ndarray:
        """The frame's grey channel (ImageError for a bad frame)."""
        if self.params.compressed:
            return decode_compressed(msg.format, msg.data)
        arr = image_array(msg.encoding, msg.width, msg.height, msg.step, msg.data, bool(msg.is_bigendian))
        return to_gray(arr, msg.encoding)

    def _process(self, msg: Any) -> None:
        start = time.perf_counter()
        try:
            gray = self._gray(msg)
        except ImageError as exc:
            self._bad(str(exc))
            return
        if not self.size_warned and gray.shape != (self.camera.height, self.camera.width):
            self.size_warned = True
            self.get_logger().warn(f"image {gray.shape[1]}×{gray.shape[0]} px, but the camera model is "
                                   f"{self.camera.width}×{self.camera.height}: check camera_image_width/height "
                                   "or the calibration (pixels are mapped as they are)")
        blobs, xy = detect_in_map(gray, self.settings, self.camera)
        stamp = stamp_ns(msg.header.stamp)
        self.detections_pub.publish(encode_pose_array(stamp, self.params.frame_id, xy, np.zeros(len(xy))))
        if self.overlay_pub is not None and self.overlay_pub.get_subscription_count() > 0:
            self.overlay_pub.publish(overlay(gray, blobs, msg.header))
        self.stats.frame(len(xy), (time.perf_counter() - start) * 1e3)

    def _bad(self, why: str) -> None:
        """Count a bad frame; warn at most once per ``WARN_PERIOD`` for each kind of fault."""
        with self.stats.lock:
            self.stats.bad += 1
        kind = re.sub(r"\d+", "#", why)
        now = time.monotonic()
        last, suppressed = self.warned.get(kind, (-1e18, 0))
        if now - last < WARN_PERIOD:
            self.warned[kind] = (last, suppressed + 1)
            return
        more = f" ({suppressed} more like it since the last warning)" if suppressed else ""
        self.warned[kind] = (now, 0)
        self.get_logger().warn(f"bad frame skipped: {why}{more}")

    # -- diagnostics -------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        """``microdubins/<node name>``: frames, detections, processing time, skipped and bad frames."""
        st = self.stats
        with st.lock:
            n, ms = st.period_frames, list(st.period_ms)
            per_frame = st.period_detections / n if n else 0.0
            values = {"frames": st.frames, "frames_skipped": st.skipped, "bad_frames": st.bad,
                      "detections": st.last_detections, "period_frames": n,
                      "detections_per_frame": f"{per_frame:.3f}",
                      "processing_ms_mean": f"{np.mean(ms):.3f}" if ms else "nan",
                      "processing_ms_max": f"{np.max(ms):.3f}" if ms else "nan",
                      "seconds_since_frame": "never" if st.last_frame is None
                      else f"{time.monotonic() - st.last_frame:.3f}"}
            st.period_frames = st.period_detections = 0
            st.period_ms.clear()
        status = DiagnosticStatus(name=STATUS_PREFIX + self.get_name(), hardware_id=self.get_name())
        if n:
            status.level, status.message = DiagnosticStatus.OK, f"{n} frames, {per_frame:.2f} detections per frame"
        else:
            status.level, status.message = DiagnosticStatus.WARN, "no frame processed in the last second"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status.append(status)
        self.diag_pub.publish(msg)

    def close(self) -> None:
        """Stop the worker (run_node calls this before the node is destroyed)."""
        with self.cv:
            self.closed = True
            self.cv.notify_all()
        self.worker.join(5.0)


def overlay(gray: np.ndarray, blobs: Blobs, header: Any) -> Image:
    """A bgr8 image of the frame (8-bit) with each detection drawn: a green circle of its area,
    a red dot at its centroid; the frame's header."""
    import cv2

    g8 = gray if gray.dtype == np.uint8 else (gray // 257).astype(np.uint8)
    img = cv2.cvtColor(g8, cv2.COLOR_GRAY2BGR)
    shift = 4  # sub-pixel drawing: coordinates × 16
    for (u, v), area in zip(blobs.pixels, blobs.areas, strict=True):
        centre = (int(round(u * 16)), int(round(v * 16)))
        r = int(round(np.sqrt(area / np.pi) * 16)) + 16
        cv2.circle(img, centre, r, (0, 255, 0), 1, cv2.LINE_AA, shift)
        cv2.circle(img, centre, 16, (0, 0, 255), -1, cv2.LINE_AA, shift)
    out = Image(header=header, height=img.shape[0], width=img.shape[1], encoding="bgr8", is_bigendian=0,
                step=img.shape[1] * 3)
    out.data = img.tobytes()
    return out


def camera_detector() -> CameraDetector:
    """The node (a factory named as the node, for the FATAL line of a bad configuration)."""
    return CameraDetector()


def main(args: list[str] | None = None) -> int:
    """Run the camera detector until Ctrl-C or SIGTERM."""
    return run_node(camera_detector, args)


if __name__ == "__main__":
    raise SystemExit(main())

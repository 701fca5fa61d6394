"""Tracker bridge node: camera detections (positions only) + the applied field → robot states.

Subscribes to unordered position detections (``/camera/detections``, ``PoseArray``, stamped at
exposure) and to the field as applied (``/field/applied``: on a rig the field driver's record
of each write, in simulation the simulator's), assigns detections to robots and estimates every
robot's (x, y, α) and q/m ratio with ``core.tracking`` (ROS-free).  Each frame it publishes the
estimate predicted from the exposure to now (latency compensation) on ``/robots/poses`` (robot
order, for the planner), ``/<name>/pose_estimate`` with the covariance, and each robot's
estimated q/m on ``/robots/charge_to_mass_estimate``.  A robot with no assigned detection for
``track_timeout`` (or none since start) is *lost*: NaN in ``/robots/poses``, an infinite
covariance on its pose estimate, ``lost`` on ``/diagnostics`` until it re-acquires from the
unclaimed detections.  Interface: docs/ros-interface.md.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.subscription import Subscription
from sensor_msgs.msg import MagneticField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..core.cdr import decode_pose_array, encode_pose_array, quaternion_from_yaw
from ..core.coil import LaggedField
from ..core.model import yaw_from_alpha
from ..core.names import resolve
from ..core.tracking import Tracker, TrackerSettings, published_estimate, track_frame
from ..core.units import NS_PER_S
from . import qos
from .messages import stamp_ns, to_stamp
from .parameters import FleetParameters, declare_parameters, param
from .runner import run_node

_START = "the tracker is built once at start-up; restart the tracker bridge to change it"


@dataclass(frozen=True)
class TrackerBridgeParameters(FleetParameters):
    """The tracker bridge's parameters (all read at start-up); the robots come from ``/**``."""

    coil_time_constant: float = param(0.0, "Time constant of the coil's first-order lag [s] (the field follows "
                                           "the applied set-point); 0 = none.", lo=0.0, hi=10.0, why=_START)
    detection_std: float = param(0.01, "Std of a detected position per axis [m].", lo=1e-6, hi=100.0, why=_START)
    gate: float = param(5.0, "Association gate: Mahalanobis distance [sigma] beyond which a detection is not "
                             "assigned to a robot.", lo=1.0, hi=100.0, why=_START)
    initial_position_std: float = param(0.25, "Prior std of the configured initial positions [m].", lo=1e-6,
                                        hi=1e3, why=_START)
    initial_heading_std: float = param(math.pi, "Prior std of the configured initial headings [rad] (pi: "
                                                "unknown until the robot moves).", lo=1e-6, hi=10.0, why=_START)
    charge_to_mass_std: float = param(0.1, "Prior relative std of each robot's q/m.", lo=0.0, hi=1.0, why=_START)
    position_process_std: float = param(0.002, "Process noise of the position [m per sqrt(rad) turned].",
                                        lo=0.0, hi=10.0, why=_START)
    heading_process_std: float = param(0.01, "Process noise of the heading [rad per sqrt(rad) turned].",
                                       lo=0.0, hi=10.0, why=_START)
    charge_to_mass_process_std: float = param(0.001, "Process noise of the q/m ratio [per sqrt(rad) turned].",
                                              lo=0.0, hi=1.0, why=_START)
    acquire_turn: float = param(0.5, "Nominal turn [rad] a robot must have made before its heading is fitted "
                                     "from its detections.", lo=0.01, hi=100.0, why=_START)
    frame_id: str = param("map", "Frame of the published estimates.", why=_START)
    per_robot_pose_max: int = param(100, "Publish /<name>/pose_estimate only when there are at most this many "
                                         "robots.", lo=0, hi=1_000_000,
                                    why="the per-robot publishers are created at start-up")
    detections_topic: str = param("/camera/detections", "PoseArray topic of the detections.",
                                  why="the subscription is created at start-up")
    field_topic: str = param("/field/applied", "MagneticField topic of the applied field changes.",
                             why="the subscription is created at start-up")
    track_timeout: float = param(0.5, "A robot with no assigned detection for this long [s] (or none since "
                                      "start) is lost: NaN pose, infinite covariance, 'lost' on /diagnostics.",
                                 lo=1e-3, hi=3600.0, why=_START)
    reacquire_frames: int = param(3, "Frames in a row an unambiguous match of a lost robot to an unclaimed "
                                     "detection must persist before it is re-acquired there.", lo=1, hi=1000,
                                  why=_START)
    reacquire_ratio: float = param(2.0, "A match is unambiguous when every other one is at least this many "
                                        "times as far (root total squared distance).", lo=1.0, hi=1e6,
                                   why=_START)

    def settings(self) -> TrackerSettings:
        """The estimator's settings from these parameters."""
        return TrackerSettings(position_std=self.detection_std, gate=self.gate,
                               initial_position_std=self.initial_position_std,
                               initial_heading_std=self.initial_heading_std,
                               charge_to_mass_std=self.charge_to_mass_std,
                               position_process_std=self.position_process_std,
                               heading_process_std=self.heading_process_std,
                               charge_to_mass_process_std=self.charge_to_mass_process_std,
                               acquire_turn=self.acquire_turn, track_timeout=self.track_timeout,
                               reacquire_frames=self.reacquire_frames, reacquire_ratio=self.reacquire_ratio)


class TrackerBridge(Node):
    """Publishes /robots/poses and /<name>/pose_estimate from /camera/detections and /field/applied."""

    def __init__(self) -> None:
        super().__init__("tracker_bridge")
        self.params = p = declare_parameters(self, TrackerBridgeParameters)
        self.fleet = fleet = p.fleet()
        if not self.get_parameter("use_sim_time").value:
            self.get_logger().warn("use_sim_time is false: the estimates are stamped with system time")
        self.field = LaggedField(p.coil_time_constant)
        self.tracker: Tracker | None = None  # built at the first frame, at its stamp
        self.reported = np.zeros(fleet.n, dtype=bool)
        self.was_lost = np.zeros(fleet.n, dtype=bool)  # as last logged (a robot not found at start: logged lost)
        self.reacquired = np.zeros(fleet.n, dtype=np.int64)
        self.last_frame_ns: int | None = None  # node clock when the last frame was used
        self.field_known_ns: int | None = None  # stamp of the first field change seen (before: unknown)
        self.started_ns = self.get_clock().now().nanoseconds
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.poses_pub = self.create_publisher(PoseArray, "robots/poses", qos.STATE)
        self.estimate_pubs = [self.create_publisher(PoseWithCovarianceStamped, f"{n}/pose_estimate", qos.STATE)
                              for n in fleet.names] if fleet.n <= p.per_robot_pose_max else []
        self.qm_pub = self.create_publisher(Float64MultiArray, "robots/charge_to_mass_estimate", qos.STATE)
        ns = self.get_namespace()   # the topic parameters are stack names (core/names.resolve)
        self.field_sub = self.create_subscription(MagneticField, resolve(p.field_topic, ns), self._on_field, qos.EVENTS)
        # best effort: matches a reliable simulator and a best-effort camera driver alike
        self.detections_sub = self.create_subscription(PoseArray, resolve(p.detections_topic, ns), self._on_detections,
                                                       qos_profile_sensor_data, raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._check_silence, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(f"tracking {fleet.n} robots from {p.detections_topic} and {p.field_topic}"
                               f" (coil lag {p.coil_time_constant:g} s); headings unknown until each robot "
                               f"has turned {p.acquire_turn:g} rad")

    def _on_field(self, msg: MagneticField) -> None:
        stamp = max(0, stamp_ns(msg.header.stamp))
        if self.tracker is not None and stamp < self.tracker.t_ns:
            self.get_logger().warn(f"a field change stamped {(self.tracker.t_ns - stamp) * 1e-6:.3f} ms before the "
                                   "last frame arrived after it: the next detections correct the estimate",
                                   throttle_duration_sec=5.0)
        self.field.applied(stamp, float(msg.magnetic_field.z))
        if self.field_known_ns is None:  # from here on the field is known (a restart may begin mid-plan)
            self.field_known_ns = stamp
            if self.tracker is not None:
                self.tracker.field_known_ns = stamp

    def _drain_field(self) -> None:
        """Take every field change already received before a frame is used: the executor takes
        one message per subscription per round, so a burst of changes could straddle a frame."""
        _drain(self.field_sub, self._on_field)

    def _on_detections(self, data: bytes) -> None:
        self._drain_field()
        stamp, frame, poses = decode_pose_array(data)
        if self.tracker is None:
            self.tracker = Tracker(self.fleet.initial, self.fleet.radius, self.fleet.charge_to_mass, self.field,
                                   stamp, self.params.settings())
            self.tracker.field_known_ns = self.field_known_ns
        tracker = self.tracker
        lost = track_frame(tracker, self.field, stamp, poses[:, :2])
        if lost is None:
            self.get_logger().warn(f"detections stamped {(tracker.t_ns - stamp) * 1e-6:.3f} ms before the "
                                   "previous frame: ignored", throttle_duration_sec=5.0)
            return
        self._report_acquired(tracker)
        now = self.get_clock().now().nanoseconds
        self.last_frame_ns = now
        self._report_lost(tracker, lost, stamp)
        self._publish(tracker, max(now, stamp), lost)

    def _check_silence(self) -> None:
        """No frame for ``track_timeout`` of the node's clock (camera or pipeline silent, or none
        since start): every robot is lost; say so (NaN poses stamped now, the diagnostics)."""
        now = self.get_clock().now().nanoseconds
        timeout = int(self.params.track_timeout * NS_PER_S)
        last = self.started_ns if self.last_frame_ns is None else self.last_frame_ns
        if now == 0 or now - last <= timeout:
            return
        self._drain_detections()  # frames already received but not yet taken by the executor
        if self.last_frame_ns is not None and now - self.last_frame_ns <= timeout:
            return
        tracker = self.tracker
        lost = np.ones(self.fleet.n, dtype=bool)
        if tracker is not None:
            self._report_lost(tracker, lost, now)
            self._publish(tracker, max(now, tracker.t_ns), lost)
        else:
            self.poses_pub.publish(encode_pose_array(now, self.params.frame_id, np.full((self.fleet.n, 2), np.nan),
                                                     np.full(self.fleet.n, np.nan)))

    def _drain_detections(self) -> None:
        """Use every detection frame already received (as ``_drain_field`` does for the field)."""
        _drain(self.detections_sub, self._on_detections)

    def _report_lost(self, tracker: Tracker, lost: np.ndarray, t_ns: int) -> None:
        """One line per change: a robot lost, or re-acquired / tracked again; diagnostics then."""
        changed = lost != self.was_lost
        again = tracker.reacquired != self.reacquired
        for i in np.flatnonzero(changed | again):
            name = self.fleet.names[i]
            if lost[i]:
                self.get_logger().warn(f"{name}: track lost ({_since(tracker, int(i), t_ns)}): its pose is "
                                       "NaN on /robots/poses until a detection backs it again")
            elif again[i]:
                x = tracker.x[i]
                self.get_logger().info(f"{name}: re-acquired at ({x[0]:.6g}, {x[1]:.6g}) m from an unclaimed "
                                       f"detection; heading unknown until it has turned "
                                       f"{self.params.acquire_turn:g} rad")
                self.reported[i] = False
            else:
                self.get_logger().info(f"{name}: tracked again (a detection within its gate)")
        self.reacquired[:] = tracker.reacquired
        self.was_lost = lost.copy()
        if changed.any() or again.any():
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        """A summary status ``microdubins/tracker_bridge`` (how many robots are lost, the first
        names), and one per robot ``microdubins/tracker_bridge/<name>`` (the first
        ``per_robot_pose_max``): tracking or lost, and why."""
        tracker, now = self.tracker, self.get_clock().now()
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        frames = self.params.reacquire_frames
        lost_names = [n for i, n in enumerate(self.fleet.names) if tracker is None or self.was_lost[i]]
        summary = DiagnosticStatus(name="microdubins/tracker_bridge", hardware_id="tracker_bridge",
                                   level=DiagnosticStatus.WARN if lost_names else DiagnosticStatus.OK,
                                   message=f"{len(lost_names)} of {self.fleet.n} robots lost" if lost_names
                                   else f"tracking {self.fleet.n} robots")
        summary.values = [KeyValue(key="tracking", value=str(self.fleet.n - len(lost_names))),
                          KeyValue(key="lost", value=str(len(lost_names))),
                          KeyValue(key="lost_robots", value=",".join(lost_names[:20]))]
        msg.status.append(summary)
        for i, name in enumerate(self.fleet.names[:self.params.per_robot_pose_max]):
            lost = tracker is None or bool(self.was_lost[i])
            st = DiagnosticStatus(name=f"microdubins/tracker_bridge/{name}", hardware_id="tracker_bridge",
                                  level=DiagnosticStatus.WARN if lost else DiagnosticStatus.OK)
            since = "never" if tracker is None or tracker.last_seen_ns[i] < 0 else \
                f"{max(0, now.nanoseconds - int(tracker.last_seen_ns[i])) / NS_PER_S:.3f}"
            note = "no frame received" if tracker is None else tracker.candidates.note(i, frames)
            st.message = f"lost: {note}" if lost else "tracking"
            values = {"robot": name, "state": "lost" if lost else "tracking", "seconds_since_detection": since,
                      "heading": "acquired" if tracker is not None and tracker.acquired[i] else "unknown",
                      "reacquired": str(int(self.reacquired[i]))}
            if lost:
                values["reason"] = note
            st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
            msg.status.append(st)
        self.diag_pub.publish(msg)

    def _report_acquired(self, tracker: Tracker) -> None:
        new = np.flatnonzero(tracker.acquired & ~self.reported)
        for i in new:
            x, P = tracker.x[i], tracker.P[i]
            self.get_logger().info(f"{self.fleet.names[i]}: heading acquired, yaw {float(yaw_from_alpha(x[2])):.4f} "
                                   f"rad (std {math.sqrt(P[2, 2]):.2g}), q/m x {x[3]:.4f} of the configured")
        self.reported[new] = True

    def _publish(self, tracker: Tracker, t_ns: int, lost: np.ndarray) -> None:
        """The estimate at ``t_ns``: predicted from the last frame under the known field; NaN for
        the ``lost`` robots (no detection backs them)."""
        x, P, qm = published_estimate(tracker, t_ns, lost)
        yaw = np.asarray(yaw_from_alpha(x[:, 2]))
        frame_id = self.params.frame_id
        self.poses_pub.publish(encode_pose_array(t_ns, frame_id, x[:, :2], yaw))
        self.qm_pub.publish(self._charge_to_mass_message(qm))
        if not self.estimate_pubs:
            return
        quats = quaternion_from_yaw(yaw)
        for i, pub in enumerate(self.estimate_pubs):
            msg = PoseWithCovarianceStamped()
            to_stamp(t_ns, msg.header.stamp)
            msg.header.frame_id = frame_id
            pose = msg.pose.pose
            pose.position.x, pose.position.y = float(x[i, 0]), float(x[i, 1])
            pose.orientation.z, pose.orientation.w = float(quats[i, 2]), float(quats[i, 3])
            msg.pose.covariance = pose_covariance(P[i]).ravel().tolist()
            pub.publish(msg)


    def _charge_to_mass_message(self, qm: np.ndarray) -> Float64MultiArray:
        """Estimated q/m [C/kg] per robot (robot order); NaN until the robot is acquired."""
        msg = Float64MultiArray()
        n = self.fleet.n
        msg.layout.dim = [MultiArrayDimension(label="robots", size=n, stride=n)]
        msg.data = qm.tolist()
        return msg


def _since(tracker: Tracker, i: int, t_ns: int) -> str:
    """'no detection for 0.52 s' or 'no detection since start' for track ``i`` at ``t_ns``."""
    seen = int(tracker.last_seen_ns[i])
    return "no detection since start" if seen < 0 else f"no detection for {(t_ns - seen) / NS_PER_S:.3g} s"


def pose_covariance(P: np.ndarray) -> np.ndarray:
    """The 6 × 6 (x, y, z, roll, pitch, yaw) covariance of a planar estimate with covariance
    ``P`` over (x, y, α, ...): z, roll and pitch are 0 by construction."""
    cov = np.zeros((6, 6))
    idx = [0, 1, 5]
    cov[np.ix_(idx, idx)] = P[:3, :3]
    return cov


def tracker_bridge() -> TrackerBridge:
    """The node (a factory named as the node, for the FATAL line of a bad configuration)."""
    return TrackerBridge()



def _drain(sub: Subscription, callback: Callable[[Any], None]) -> None:
    """Hand every message already waiting on ``sub`` to ``callback`` now, in order."""
    while True:
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
        if got is None:
            return
        callback(got[0])


def main(args: list[str] | None = None) -> int:
    """Run the tracker bridge until Ctrl-C or SIGTERM."""
    return run_node(tracker_bridge, args)


if __name__ == "__main__":
    raise SystemExit(main())

"""Tracker bridge node: camera detections (positions only) + the applied field → robot states.

Subscribes to unordered position detections (``/camera/detections``, ``PoseArray``, stamped at
exposure) and to the field as applied (``/field/applied``: on a rig the field driver's record
of each write, in simulation the simulator's), assigns detections to robots and estimates every
robot's (x, y, α) and q/m ratio with ``core.tracking`` (ROS-free).  Each frame it publishes the
estimate predicted from the exposure to now (latency compensation) on ``/robots/poses`` (robot
order, for the planner), ``/<name>/pose_estimate`` with the covariance, and each robot's
estimated q/m on ``/robots/charge_to_mass_estimate``.  Interface: docs/ros-interface.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import MagneticField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..core.cdr import decode_pose_array, encode_pose_array, quaternion_from_yaw
from ..core.coil import LaggedField
from ..core.model import yaw_from_alpha
from ..core.tracking import Tracker, TrackerSettings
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

    def settings(self) -> TrackerSettings:
        """The estimator's settings from these parameters."""
        return TrackerSettings(position_std=self.detection_std, gate=self.gate,
                               initial_position_std=self.initial_position_std,
                               initial_heading_std=self.initial_heading_std,
                               charge_to_mass_std=self.charge_to_mass_std,
                               position_process_std=self.position_process_std,
                               heading_process_std=self.heading_process_std,
                               charge_to_mass_process_std=self.charge_to_mass_process_std,
                               acquire_turn=self.acquire_turn)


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
        self.poses_pub = self.create_publisher(PoseArray, "/robots/poses", qos.STATE)
        self.estimate_pubs = [self.create_publisher(PoseWithCovarianceStamped, f"/{n}/pose_estimate", qos.STATE)
                              for n in fleet.names] if fleet.n <= p.per_robot_pose_max else []
        self.qm_pub = self.create_publisher(Float64MultiArray, "/robots/charge_to_mass_estimate", qos.STATE)
        self.field_sub = self.create_subscription(MagneticField, p.field_topic, self._on_field, qos.EVENTS)
        # best effort: matches a reliable simulator and a best-effort camera driver alike
        self.create_subscription(PoseArray, p.detections_topic, self._on_detections, qos_profile_sensor_data,
                                 raw=True)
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

    def _drain_field(self) -> None:
        """Take every field change already received before a frame is used: the executor takes
        one message per subscription per round, so a burst of changes could straddle a frame."""
        sub = self.field_sub
        while True:
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                return
            self._on_field(got[0])

    def _on_detections(self, data: bytes) -> None:
        self._drain_field()
        stamp, frame, poses = decode_pose_array(data)
        if self.tracker is None:
            self.tracker = Tracker(self.fleet.initial, self.fleet.radius, self.fleet.charge_to_mass, self.field,
                                   stamp, self.params.settings())
        tracker = self.tracker
        if tracker.update(stamp, poses[:, :2]) is None:
            self.get_logger().warn(f"detections stamped {(tracker.t_ns - stamp) * 1e-6:.3f} ms before the "
                                   "previous frame: ignored", throttle_duration_sec=5.0)
            return
        self._report_acquired(tracker)
        oldest = min([h[0][0] for h in tracker.history if h] + [tracker.t_ns])
        self.field.prune(oldest)
        self._publish(tracker, max(self.get_clock().now().nanoseconds, stamp))

    def _report_acquired(self, tracker: Tracker) -> None:
        new = np.flatnonzero(tracker.acquired & ~self.reported)
        for i in new:
            x, P = tracker.x[i], tracker.P[i]
            self.get_logger().info(f"{self.fleet.names[i]}: heading acquired, yaw {float(yaw_from_alpha(x[2])):.4f} "
                                   f"rad (std {math.sqrt(P[2, 2]):.2g}), q/m x {x[3]:.4f} of the configured")
        self.reported[new] = True

    def _publish(self, tracker: Tracker, t_ns: int) -> None:
        """The estimate at ``t_ns``: predicted from the last frame under the known field."""
        x, P = tracker.predicted(t_ns)
        yaw = np.asarray(yaw_from_alpha(x[:, 2]))
        frame_id = self.params.frame_id
        self.poses_pub.publish(encode_pose_array(t_ns, frame_id, x[:, :2], yaw))
        self.qm_pub.publish(self._charge_to_mass_message(tracker, x[:, 3]))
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


    def _charge_to_mass_message(self, tracker: Tracker, ratio: np.ndarray) -> Float64MultiArray:
        """Estimated q/m [C/kg] per robot (robot order); NaN until the robot is acquired."""
        msg = Float64MultiArray()
        n = self.fleet.n
        msg.layout.dim = [MultiArrayDimension(label="robots", size=n, stride=n)]
        qm = np.where(tracker.acquired, ratio * self.fleet.charge_to_mass, np.nan)
        msg.data = qm.tolist()
        return msg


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


def main(args: list[str] | None = None) -> int:
    """Run the tracker bridge until Ctrl-C or SIGTERM."""
    return run_node(tracker_bridge, args)


if __name__ == "__main__":
    raise SystemExit(main())

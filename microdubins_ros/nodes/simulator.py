"""Simulator node: owns /clock, integrates every robot exactly under the received field.

Topics, services and parameters: docs/ros-interface.md.  The clock advances by
``real_time_factor`` × wall time at each tick (``publish_rate`` per wall second); field commands
on /field take effect exactly at their stamps (see ``field_queue`` for the supersede rule).
"""
from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import MagneticField
from std_srvs.srv import SetBool, Trigger

from ..core.model import yaw_from_alpha
from . import qos
from ..core.cdr import encode_pose_array, encode_pose_stamped_many
from .common import NS_PER_S, declare, declare_fleet, run_node, stamp_ns, to_stamp
from ..core.sim_core import Disturbance, FieldEvent, SimCore


class Simulator(Node):
    """Publishes /clock, /robots/poses and /<name>/pose; applies /field at the stamped instants."""

    def __init__(self) -> None:
        super().__init__("simulator")
        self.fleet = declare_fleet(self)
        self.field_magnitude = declare(self, "field_magnitude", 1.0,
                                       "|B| [T] used by the planner; the simulator uses the received Bz.",
                                       0.0, 1e6)
        rate = declare(self, "publish_rate", 50.0, "Ticks per wall second: /clock and pose publish rate [Hz].",
                       0.1, 1000.0)
        self.rtf = declare(self, "real_time_factor", 1.0, "Sim seconds per wall second.", 0.001, 1000.0)
        self.frame_id = declare(self, "frame_id", "map", "Frame of every published pose.")
        self.per_robot_max = declare(self, "per_robot_pose_max", 100,
                                     "Publish /<name>/pose only when there are at most this many robots.",
                                     0, 1_000_000)
        self.start_time = declare(self, "start_time", 1.0, "Sim time at start-up [s] (0 is 'unset' in ROS).",
                                  0.0, 1e9)
        dist = Disturbance(
            turn_rate_std=declare(self, "disturbance_turn_rate_std", 0.0,
                                  "Std of the turn-rate error while the field is on [rad/s]; 0 = off.", 0.0, 100.0),
            position_std=declare(self, "disturbance_position_std", 0.0,
                                 "Position random walk while the field is on [m/sqrt(s)]; 0 = off.", 0.0, 100.0),
            seed=declare(self, "disturbance_seed", 0, "Seed of the disturbance generator.", 0, 2**31 - 1))
        self.core = SimCore(self.fleet.initial, self.fleet.radius, self.fleet.charge_to_mass, dist,
                            t_ns=int(round(self.start_time * NS_PER_S)))
        self.paused = False
        self._wall = time.monotonic()
        self._sim_s = self.core.t_ns / NS_PER_S

        self.clock_pub = self.create_publisher(ClockMsg, "/clock", qos.CLOCK)
        self.poses_pub = self.create_publisher(PoseArray, "/robots/poses", qos.STATE)
        self.event_pub = self.create_publisher(PoseArray, "/robots/poses_at_events", qos.EVENTS)
        self.applied_pub = self.create_publisher(MagneticField, "/field/applied", qos.EVENTS)
        self.robot_pubs = []
        if self.fleet.n <= self.per_robot_max:
            self.robot_pubs = [self.create_publisher(PoseStamped, f"/{n}/pose", qos.STATE)
                               for n in self.fleet.names]
        self.create_subscription(MagneticField, "/field", self._on_field, qos.FIELD)
        self.create_service(Trigger, "/reset", self._on_reset)
        self.create_service(SetBool, "/pause", self._on_pause)
        self.create_timer(1.0 / rate, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"{self.fleet.n} robots, {rate:g} Hz, real-time factor {self.rtf:g}")
        self._publish_state(self.core.t_ns, self.core.state)

    # -- callbacks ---------------------------------------------------------------------------
    def _on_field(self, msg: MagneticField) -> None:
        bz = float(msg.magnetic_field.z)
        stamp = stamp_ns(msg.header.stamp)
        if 0 < stamp < self.core.t_ns:  # states after the stamp are already published
            self.get_logger().warn(f"field command {(self.core.t_ns - stamp) * 1e-6:.3f} ms late: "
                                   "applied now (raise the planner's command_lead_time)")
        try:
            event = self.core.command(stamp, bz)
        except ValueError as exc:
            self.get_logger().warn(f"ignored field command: {exc}")
            return
        if event is not None:
            self._publish_event(event)

    def _sim_now(self) -> int:
        """Advance the sim clock by the scaled wall time since the last call; sim time [ns]."""
        wall = time.monotonic()
        if not self.paused:
            self._sim_s += (wall - self._wall) * self.rtf
        self._wall = wall
        return max(self.core.t_ns, int(round(self._sim_s * NS_PER_S)))

    def _advance(self) -> int:
        """Integrate to the current sim time, publishing the exact states of due field changes."""
        t = self._sim_now()
        for event in self.core.advance(t):
            self._publish_event(event)
        return t

    def _tick(self) -> None:
        t = self._advance()
        clock = ClockMsg()
        to_stamp(t, clock.clock)
        self.clock_pub.publish(clock)
        self._publish_state(t, self.core.state)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.core.reset()
        self._publish_event(FieldEvent(self.core.t_ns, 0.0, self.core.state.copy()))
        response.success, response.message = True, "robots back at their initial states, field off"
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.paused = bool(request.data)
        response.success, response.message = True, "paused" if self.paused else "running"
        return response

    # -- output ------------------------------------------------------------------------------
    def _publish_event(self, event: FieldEvent) -> None:
        """Echo an applied field change and the exact states at that instant."""
        msg = MagneticField()
        to_stamp(event.stamp_ns, msg.header.stamp)
        msg.header.frame_id = self.frame_id
        msg.magnetic_field.z = event.bz
        self.applied_pub.publish(msg)
        self._publish_state(event.stamp_ns, event.states, event=True)

    def _publish_state(self, t_ns: int, states: np.ndarray, event: bool = False) -> None:
        yaw = np.asarray(yaw_from_alpha(states[:, 2]))
        data = encode_pose_array(t_ns, self.frame_id, states[:, :2], yaw)
        (self.event_pub if event else self.poses_pub).publish(data)
        if event:
            self.poses_pub.publish(data)
        if self.robot_pubs:
            for pub, msg in zip(self.robot_pubs, encode_pose_stamped_many(t_ns, self.frame_id, states[:, :2], yaw)):
                pub.publish(msg)

def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C or SIGTERM."""
    return run_node(Simulator, args)


if __name__ == "__main__":
    raise SystemExit(main())

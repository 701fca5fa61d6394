"""Simulator node: owns /clock, integrates every robot exactly under the received field.

Topics, services and parameters: docs/ros-interface.md.  The clock advances by
``real_time_factor`` × wall time at each tick (``publish_rate`` per wall second); field commands
on /field take effect exactly at their stamps (see ``field_queue`` for the supersede rule).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import MagneticField
from std_srvs.srv import SetBool, Trigger

from ..core.model import yaw_from_alpha
from ..core.cdr import encode_pose_array, encode_pose_stamped_many
from ..core.sim_core import Disturbance, FieldEvent, ScaledClock, SimCore
from ..core.units import NS_PER_S, to_ns
from . import qos
from .messages import stamp_ns, to_stamp
from .parameters import FleetParameters, declare_parameters, param, watch_parameters
from .runner import run_node


@dataclass(frozen=True)
class SimulatorParameters(FleetParameters):
    """The simulator's parameters: the live ones take effect at the next tick, the rest are read
    at start-up (read-only)."""

    field_magnitude: float = param(1.0, "|B| [T] used by the planner; the simulator uses the received Bz.",
                                   lo=0.0, hi=1e6, why="the simulator does not use it (it integrates the "
                                   "Bz it receives); set the planner's field_magnitude")
    max_field: float = param(1e3, "Field commands with |Bz| above this [T] are refused with a warning.",
                             lo=1e-12, hi=1e12, live=True)
    publish_rate: float = param(50.0, "Ticks per wall second: /clock and pose publish rate [Hz].",
                                lo=0.1, hi=1000.0, live=True)
    real_time_factor: float = param(1.0, "Sim seconds per wall second.", lo=0.001, hi=1000.0, live=True)
    frame_id: str = param("map", "Frame of every published pose.", live=True)
    per_robot_pose_max: int = param(100, "Publish /<name>/pose only when there are at most this many robots.",
                                    lo=0, hi=1_000_000, why="the per-robot publishers are created at start-up")
    start_time: float = param(1.0, "Sim time at start-up [s] (0 is 'unset' in ROS).", lo=0.0, hi=1e9,
                              why="sim time never jumps: it is where the clock starts")
    disturbance_turn_rate_std: float = param(
        0.0, "Std of the turn-rate error while the field is on [rad/s]; 0 = off.", lo=0.0, hi=100.0, live=True)
    disturbance_position_std: float = param(
        0.0, "Position random walk while the field is on [m/sqrt(s)]; 0 = off.", lo=0.0, hi=100.0, live=True)
    disturbance_seed: int = param(0, "Seed of the disturbance generator.", lo=0, hi=2**31 - 1,
                                  why="the generator is seeded once, so a run is one random sequence "
                                      "(reseeding mid-run would not reproduce anything: the draws follow the "
                                      "wall-clock ticks)")

    def disturbance(self) -> Disturbance:
        """The configured process noise."""
        return Disturbance(self.disturbance_turn_rate_std, self.disturbance_position_std, self.disturbance_seed)


class Simulator(Node):
    """Publishes /clock, /robots/poses and /<name>/pose; applies /field at the stamped instants."""

    def __init__(self) -> None:
        super().__init__("simulator")
        self.params = p = declare_parameters(self, SimulatorParameters)
        self.fleet = fleet = p.fleet()
        self.core = SimCore(fleet.initial, fleet.radius, fleet.charge_to_mass, p.disturbance(),
                            t_ns=to_ns(p.start_time), max_field=p.max_field)
        self.clock = ScaledClock(p.real_time_factor, self.core.t_ns)

        self.clock_pub = self.create_publisher(ClockMsg, "/clock", qos.CLOCK)
        self.poses_pub = self.create_publisher(PoseArray, "/robots/poses", qos.STATE)
        self.event_pub = self.create_publisher(PoseArray, "/robots/poses_at_events", qos.EVENTS)
        self.applied_pub = self.create_publisher(MagneticField, "/field/applied", qos.EVENTS)
        self.robot_pubs = [self.create_publisher(PoseStamped, f"/{n}/pose", qos.STATE)
                           for n in fleet.names] if fleet.n <= p.per_robot_pose_max else []
        self.create_subscription(MagneticField, "/field", self._on_field, qos.FIELD_APPLIER,
                                 event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_field_liveliness))
        self.create_service(Trigger, "/reset", self._on_reset)
        self.create_service(SetBool, "/pause", self._on_pause)
        self.tick_timer = self.create_timer(1.0 / p.publish_rate, self._tick,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        watch_parameters(self, lambda: self.params, lambda new, changed: None, self._apply_parameters)
        self.get_logger().info(f"{fleet.n} robots, {p.publish_rate:g} Hz, real-time factor {p.real_time_factor:g}")
        self._publish_state(self.core.t_ns, self.core.state)

    # -- callbacks ---------------------------------------------------------------------------
    def _on_field(self, msg: MagneticField) -> None:
        bz = float(msg.magnetic_field.z)
        stamp = stamp_ns(msg.header.stamp)
        if stamp < 0:
            self.get_logger().warn(f"field command with a negative stamp ({stamp / NS_PER_S:.9f} s): applied now")
        elif 0 < stamp < self.core.t_ns:  # states after the stamp are already published
            self.get_logger().warn(f"field command {(self.core.t_ns - stamp) * 1e-6:.3f} ms late: "
                                   "applied now (raise the planner's command_lead_time)")
        try:
            event = self.core.command(stamp, bz)
        except ValueError as exc:
            self.get_logger().warn(f"ignored field command: {exc}")
            return
        if event is not None:
            self._publish_event(event)

    def _on_field_liveliness(self, info: Any) -> None:
        """A /field publisher went away (died or left): nobody is in charge, so the field goes off."""
        if info.alive_count_change >= 0 and info.not_alive_count_change <= 0:
            return
        self._advance()
        event = self.core.stop()
        if event is not None:
            self.get_logger().warn("a /field publisher went away (liveliness lost): pending commands "
                                   "dropped, field off")
            self._publish_event(event)

    def _advance(self) -> int:
        """Integrate to the current sim time, publishing the exact states of due field changes."""
        t = self.clock.now_ns(self.core.t_ns)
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
        self.clock.paused = bool(request.data)
        response.success, response.message = True, "paused" if self.clock.paused else "running"
        return response

    def _apply_parameters(self, new: SimulatorParameters, changed: set[str]) -> None:
        """Live parameters (executor thread, like the tick): sim time so far runs at the old rate
        and with the old noise, the rest at the new."""
        self._advance()
        self.params = new
        self.clock.set_real_time_factor(new.real_time_factor)
        self.core.max_field = new.max_field
        self.core.disturbance = new.disturbance()
        if "publish_rate" in changed:
            self.tick_timer.timer_period_ns = int(round(1e9 / new.publish_rate))
            self.tick_timer.reset()

    # -- output ------------------------------------------------------------------------------
    def _publish_event(self, event: FieldEvent) -> None:
        """Echo an applied field change and the exact states at that instant."""
        msg = MagneticField()
        to_stamp(event.stamp_ns, msg.header.stamp)
        msg.header.frame_id = self.params.frame_id
        msg.magnetic_field.z = event.bz
        self.applied_pub.publish(msg)
        self._publish_state(event.stamp_ns, event.states, event=True)

    def _publish_state(self, t_ns: int, states: np.ndarray, event: bool = False) -> None:
        yaw = np.asarray(yaw_from_alpha(states[:, 2]))
        data = encode_pose_array(t_ns, self.params.frame_id, states[:, :2], yaw)
        (self.event_pub if event else self.poses_pub).publish(data)
        if event:
            self.poses_pub.publish(data)
        if self.robot_pubs:
            for pub, msg in zip(self.robot_pubs, encode_pose_stamped_many(t_ns, self.params.frame_id, states[:, :2], yaw)):
                pub.publish(msg)

def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C or SIGTERM."""
    return run_node(Simulator, args)


if __name__ == "__main__":
    raise SystemExit(main())

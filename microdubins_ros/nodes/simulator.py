"""Simulator node: owns /clock, integrates every robot exactly under the received field.

Topics, services and parameters: docs/ros-interface.md.  The clock advances by
``real_time_factor`` × wall time at each tick (``publish_rate`` per wall second); field commands
on /field take effect exactly at their stamps (see ``field_queue`` for the supersede rule).
Realism, all off by default: a first-order coil lag (``core.coil``), per-robot q/m errors the
planner does not know, and a camera (``core.camera``) that replaces /robots/poses by late,
noisy, unordered position detections on /camera/detections (``camera_rate``) or by late rendered
mono8 images on /camera/image_raw (``camera_image_rate``, ``core.render``); /robots/ground_truth
always has the exact states.
"""
from __future__ import annotations

import array
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.service_introspection import ServiceIntrospectionState
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, MagneticField
from std_srvs.srv import SetBool, Trigger

from ..core.camera import Camera, CameraModel, Frame, render_scene, simulator_camera, warm_up
from ..core.cdr import encode_pose_array, encode_pose_stamped_many
from ..core.model import yaw_from_alpha
from ..core.render import Renderer, RenderSettings, simulator_renderer
from ..core.sim_core import Disturbance, FieldEvent, ScaledClock, SimCore, advance_with_camera, true_charge_to_mass
from ..core.stamps import MAX_STAMP_NS
from ..core.units import NS_PER_S, to_ns
from . import qos
from .messages import contact_diagnostics, stamp_ns, to_stamp
from .parameters import (
    ArenaParameters,
    CameraViewParameters,
    FleetParameters,
    declare_parameters,
    param,
    watch_parameters,
)
from .runner import run_node

#: Wall time [s] one camera wake-up may spend rendering frames due together; the timer then waits
#: at least as long again, so rendering takes at most about half the executor's time.
RENDER_BUDGET_S = 0.05

_REALISM = "the simulated rig (coil, robots, camera) is built once at start-up; restart the simulator to change it"


@dataclass(frozen=True)
class SimulatorParameters(FleetParameters, CameraViewParameters, ArenaParameters):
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

    coil_time_constant: float = param(0.0, "Coil lag: the field follows the applied set-point with this first-order "
                                      "time constant [s]; 0 = it switches at once.", lo=0.0, hi=10.0,
                                      why=_REALISM)
    charge_to_mass_error: float = param(0.0, "Relative std of each robot's true q/m about the configured one "
                                             "(drawn once at start-up); 0 = exact.", lo=0.0, hi=1.0, why=_REALISM)
    charge_to_mass_seed: int = param(0, "Seed of the q/m errors.", lo=0, hi=2**31 - 1, why=_REALISM)
    camera_rate: float = param(0.0, "Camera frames per second of sim time [Hz]; > 0: /camera/detections "
                                    "replaces /robots/poses.", lo=0.0, hi=1000.0, why=_REALISM)
    camera_latency: float = param(0.0, "Delay from exposure to publication of a frame [s] (sim time).",
                                  lo=0.0, hi=10.0, why=_REALISM)
    camera_position_std: float = param(0.0, "Std of the detected positions per axis [m].", lo=0.0, hi=100.0,
                                       why=_REALISM)
    camera_dropout: float = param(0.0, "Probability that a robot is missing from a frame.", lo=0.0, hi=1.0,
                                  why=_REALISM)
    camera_seed: int = param(0, "Seed of the camera's noise, dropouts and order.", lo=0, hi=2**31 - 1,
                             why=_REALISM)
    camera_image_rate: float = param(0.0, "Rendered frames per second of sim time [Hz]; > 0: /camera/image_raw "
                                          "(mono8) replaces /robots/poses (not with camera_rate).",
                                     lo=0.0, hi=1000.0, why=_REALISM)
    camera_exposure: float = param(0.0, "Exposure of a rendered frame [s] (sim): a moving robot is smeared along "
                                        "its arc; the stamp is mid-exposure.", lo=0.0, hi=1.0, why=_REALISM)
    camera_pixel_noise: float = param(0.0, "Std of a rendered frame's grey-level noise.", lo=0.0, hi=255.0,
                                      why=_REALISM)
    camera_specks: int = param(0, "Dust specks (dots and fibres) drawn anew in each rendered frame.", lo=0,
                               hi=10000, why=_REALISM)
    camera_illumination: float = param(RenderSettings.illumination, "Unevenness of the rendered light: it falls "
                                       "to 1 - this at the far corner; 0 = even.", lo=0.0, hi=0.99, why=_REALISM)
    camera_markers: list[float] | None = param(None, "Optional: ArUco fiducials rendered on the floor, 5 numbers a "
                                                     "marker: id, x, y, size [m], yaw [rad].",
                                               unset_type="double[]", why=_REALISM)
    camera_frame_id: str = param("camera", "Frame of /camera/image_raw.", why=_REALISM)

    @property
    def renders(self) -> bool:
        """Whether the camera renders images (``camera_image_rate`` > 0) rather than detections."""
        return self.camera_image_rate > 0.0

    def camera(self) -> CameraModel:
        """The configured camera (rate 0: none); a rendered camera has no position noise (its
        pixels have) and is not allowed together with the detections camera."""
        return simulator_camera(self.camera_rate, self.camera_image_rate, self.camera_latency,
                                self.camera_position_std, self.camera_dropout, self.camera_seed)

    def renderer(self, body_radius: np.ndarray) -> Renderer:
        """The renderer of the configured camera view (ValueError naming the bad parameter)."""
        return simulator_renderer(self.plane_camera(), body_radius, self.camera_illumination, self.camera_pixel_noise,
                                  self.camera_specks, self.camera_seed, self.camera_markers or [])

    def true_charge_to_mass(self, configured: np.ndarray) -> np.ndarray:
        """Each robot's true q/m: configured × (1 + ε), ε ~ N(0, charge_to_mass_error²) drawn once
        (the factor is kept ≥ 0.05 so that every robot still turns the right way)."""
        return true_charge_to_mass(configured, self.charge_to_mass_error, self.charge_to_mass_seed)

    def disturbance(self) -> Disturbance:
        """The configured process noise."""
        return Disturbance(self.disturbance_turn_rate_std, self.disturbance_position_std, self.disturbance_seed)


class Simulator(Node):
    """Publishes /clock, /robots/poses (or camera detections), /robots/ground_truth and /<name>/pose;
    applies /field at the stamped instants."""

    def __init__(self) -> None:
        super().__init__("simulator")
        self.params = p = declare_parameters(self, SimulatorParameters)
        self.fleet = fleet = p.fleet()
        self.true_charge_to_mass = p.true_charge_to_mass(fleet.charge_to_mass)
        # the renderer first (OpenCV's import, markers, a first frame to warm it up): the clock
        # starts once that is done
        self.renderer = p.renderer(p.body_radius(fleet)) if p.renders else None
        if self.renderer is not None:
            warm_up(self.renderer, fleet.initial, fleet.radius, p.camera_exposure)
        self.frames_skipped = 0     # rendered frames dropped because rendering fell behind
        self.images = 0             # rendered frames published
        self.render_wall_s = 0.0    # wall time of the last frame's render [s]
        self.render_tick_s = 0.0    # wall time the last camera wake-up spent rendering [s]
        self.core = SimCore(fleet.initial, fleet.radius, self.true_charge_to_mass, p.disturbance(),
                            t_ns=to_ns(p.start_time), max_field=p.max_field,
                            coil_time_constant=p.coil_time_constant, arena=p.arena(),
                            body_radius=p.contact_radius(fleet))
        self.clock = ScaledClock(p.real_time_factor, self.core.t_ns)
        model = p.camera()
        self.camera = Camera(model, self.core.t_ns) if model.enabled else None

        self.clock_pub = self.create_publisher(ClockMsg, "/clock", qos.CLOCK)
        self.truth_pub = self.create_publisher(PoseArray, "robots/ground_truth", qos.STATE)
        self.applied_pub = self.create_publisher(MagneticField, "field/applied", qos.EVENTS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        if self.camera is None:  # exact states for the planner
            self.poses_pub: Publisher | None = self.create_publisher(PoseArray, "robots/poses", qos.STATE)
            self.event_pub: Publisher | None = self.create_publisher(PoseArray, "robots/poses_at_events", qos.EVENTS)
            self.robot_pubs = [self.create_publisher(PoseStamped, f"{n}/pose", qos.STATE)
                               for n in fleet.names] if fleet.n <= p.per_robot_pose_max else []
        else:  # a camera: the planner sees only what a tracker makes of the detections (or images)
            if self.renderer is None:
                self.detections_pub = self.create_publisher(PoseArray, "camera/detections", qos.STATE)
            else:
                self.image_pub = self.create_publisher(Image, "camera/image_raw", qos.STATE)
            self.poses_pub = self.event_pub = None
            self.robot_pubs = []
            self.camera_timer = self.create_timer(model.period_ns / 1e9 / p.real_time_factor, self._camera_tick,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.field_sub = self.create_subscription(
            MagneticField, "field", self._on_field, qos.FIELD_APPLIER,
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_field_liveliness))
        # its service events (/reset/_service_event), stamped with the sim time of the reset, tell the
        # planner (and a recorder) of each reset
        self.event_clock = ROSClock()
        self.event_clock._set_ros_time_is_active(True)  # (as a TimeSource drives a node's clock)
        self.create_service(Trigger, "reset", self._on_reset).configure_introspection(
            self.event_clock, qos.EVENTS, ServiceIntrospectionState.METADATA)
        self.at_end_of_time = False
        self.create_service(SetBool, "pause", self._on_pause)
        self.tick_timer = self.create_timer(1.0 / p.publish_rate, self._tick,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        watch_parameters(self, lambda: self.params, lambda new, changed: None, self._apply_parameters)
        self.get_logger().info(f"{fleet.n} robots, {p.publish_rate:g} Hz, real-time factor {p.real_time_factor:g}"
                               + self._realism_summary())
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

    def _take_received_commands(self) -> None:
        """Every /field command already received, queued before the clock moves on.  rclpy's
        executor runs a ready timer before a ready subscription, so on a loaded machine a tick
        integrated past a command waiting in the queue and then applied it late."""
        sub = self.field_sub
        for _ in range(qos.FIELD_DEPTH):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception:  # noqa: BLE001 - destroyed meanwhile, or another rclpy: the executor takes it
                return
            if taken is None:
                return
            self._on_field(taken[0])

    def _advance(self) -> int:
        """Integrate to the current sim time, publishing the exact states of due field changes
        (and taking each camera exposure due on the way, at its exact instant); the commands
        received so far are taken first."""
        self._take_received_commands()
        t = self.clock.now_ns(self.core.t_ns)
        if t > MAX_STAMP_NS:  # a ROS stamp holds no later instant: time stops there, it never wraps
            t = MAX_STAMP_NS
            if not self.at_end_of_time:
                self.at_end_of_time = True
                self.get_logger().error(f"sim time reached {MAX_STAMP_NS / NS_PER_S:.9f} s, the last instant a ROS "
                                        "stamp (int32 seconds) holds: the clock stops there")
        for event in advance_with_camera(self.core, self.camera, t, self.renderer is not None):
            self._publish_event(event)
        if self.core.contacts:
            self._publish_contacts()
        return t

    def _publish_contacts(self) -> None:
        """Each robot that touched an obstacle since the last tick: a warning and a /diagnostics status."""
        contacts = [(self.fleet.names[c.robot], c.obstacle, c.stamp_ns, c.point) for c in self.core.contacts]
        self.core.contacts.clear()
        for name, obstacle, t_ns, _ in contacts:
            self.get_logger().warn(f"{name} touched {obstacle} at t = {t_ns / NS_PER_S:.9f} s: it stops there")
        stamp = Time(nanoseconds=self.core.t_ns).to_msg()
        self.diagnostics_pub.publish(contact_diagnostics(contacts, stamp))

    def _camera_tick(self) -> None:
        """Publish the frames due by now; wake again when the next one is due (steady timer)."""
        camera = self.camera
        assert camera is not None  # the camera timer exists only with a camera
        t = self._advance()
        frame_id = self.params.frame_id
        frames = camera.release(t)
        wake = camera.next_release_ns()
        if self.renderer is not None:
            self.render_tick_s = 0.0
            self._publish_images(frames)
            self._render_ahead()
            wake = min(wake, camera.next_exposure_ns)  # to draw each frame while it waits for its release
        else:
            for frame in frames:
                n = frame.positions.shape[0]
                self.detections_pub.publish(encode_pose_array(frame.stamp_ns, frame_id, frame.positions, np.zeros(n)))
        wait = (wake - t) / NS_PER_S
        period = 0.05 if self.clock.paused else min(0.05, max(1e-4, wait / self.clock.rtf))
        if self.renderer is not None:  # rendering takes at most about half the executor's time
            period = max(period, self.render_tick_s)
        self.camera_timer.timer_period_ns = int(period * 1e9)
        self.camera_timer.reset()

    def _publish_images(self, frames: list[Frame]) -> None:
        """Publish the frames released now, in order, drawing those not drawn ahead; when more
        are still to draw than ``RENDER_BUDGET_S`` of rendering allows (rendering fell behind,
        e.g. at a high real-time factor), the oldest of them are skipped with a warning."""
        undrawn = [f for f in frames if f.pixels is None]
        keep = max(1, int(RENDER_BUDGET_S / max(self.render_wall_s, 1e-4)))
        if len(undrawn) > keep:
            skipped = {id(f) for f in undrawn[:-keep]}
            frames = [f for f in frames if id(f) not in skipped]
            if self.images:  # (the first release may hold the frames of the start-up)
                self.frames_skipped += len(skipped)
                self.get_logger().warn(f"rendering cannot keep up with camera_image_rate at this real_time_factor "
                                       f"(a frame takes {self.render_wall_s * 1e3:.0f} ms): {self.frames_skipped} "
                                       "frames skipped so far", throttle_duration_sec=5.0)
        for frame in frames:
            pixels = self._draw(frame)
            msg = Image()
            to_stamp(frame.stamp_ns, msg.header.stamp)
            msg.header.frame_id = self.params.camera_frame_id
            msg.height, msg.width = pixels.shape
            msg.encoding, msg.is_bigendian, msg.step = "mono8", 0, pixels.shape[1]
            msg.data = array.array("B", pixels.tobytes())
            self.image_pub.publish(msg)
            self.images += 1

    def _render_ahead(self) -> None:
        """Draw the frames exposed but not yet due (within the budget), so that each is published
        at its release rather than a render later."""
        assert self.camera is not None  # image mode has a camera
        for frame in self.camera.pending:
            if self.render_tick_s >= RENDER_BUDGET_S:
                return
            self._draw(frame)

    def _draw(self, frame: Frame) -> np.ndarray:
        """The frame's pixels, rendered now if not yet (the time it takes is counted)."""
        if frame.pixels is None:
            assert self.renderer is not None and frame.scene is not None  # rendered frames carry their scene
            start = time.monotonic()
            frame.pixels = render_scene(self.renderer, frame.scene, self.core.radius, self.params.camera_exposure)
            self.render_wall_s = time.monotonic() - start
            self.render_tick_s += self.render_wall_s
        return frame.pixels

    def _realism_summary(self) -> str:
        p = self.params
        parts = []
        if p.coil_time_constant > 0.0:
            parts.append(f"coil lag {p.coil_time_constant:g} s")
        if p.charge_to_mass_error > 0.0:
            factor = self.true_charge_to_mass / self.fleet.charge_to_mass
            parts.append(f"q/m error (true/configured) {', '.join(f'{f:.4f}' for f in factor[:10])}"
                         + (" ..." if factor.size > 10 else ""))
        if self.renderer is not None:
            cam = self.renderer.camera
            parts.append(f"camera images {p.camera_image_rate:g} Hz, {cam.width}x{cam.height}, latency "
                         f"{p.camera_latency:g} s, exposure {p.camera_exposure:g} s, noise {p.camera_pixel_noise:g}, "
                         f"specks {p.camera_specks}, dropout {p.camera_dropout:g} (on /camera/image_raw instead "
                         "of /robots/poses)")
        elif self.camera is not None:
            m = self.camera.model
            parts.append(f"camera {m.rate:g} Hz, latency {m.latency:g} s, std {m.position_std:g} m, "
                         f"dropout {m.dropout:g} (on /camera/detections instead of /robots/poses)")
        return "; " + "; ".join(parts) if parts else ""

    def _tick(self) -> None:
        t = self._advance()
        clock = ClockMsg()
        to_stamp(t, clock.clock)
        self.clock_pub.publish(clock)
        self._publish_state(t, self.core.state)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.core.reset()
        self.event_clock.set_ros_time_override(Time(nanoseconds=self.core.t_ns))  # the response's event stamp
        if self.camera is not None:
            self.camera.clear()  # frames exposed before the reset show robots that are no longer there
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
        self.truth_pub.publish(data)
        if self.poses_pub is None or self.event_pub is None:  # both None together: a camera
            return
        (self.event_pub if event else self.poses_pub).publish(data)
        if event:
            self.poses_pub.publish(data)
        if self.robot_pubs:
            msgs = encode_pose_stamped_many(t_ns, self.params.frame_id, states[:, :2], yaw)
            for pub, msg in zip(self.robot_pubs, msgs, strict=True):
                pub.publish(msg)

def main(args: list[str] | None = None) -> int:
    """Run the simulator node until Ctrl-C or SIGTERM."""
    return run_node(Simulator, args)


if __name__ == "__main__":
    raise SystemExit(main())

"""Visualizer node: RViz markers of the running stack on /robots/markers, at most 10 Hz of wall time.

It listens to what the stack publishes (poses, the applied field, goals, the planner's status
and plans), keeps it in a ``core.scene.Scene`` and publishes one visualization_msgs/MarkerArray
per wall-clock tick (a steady timer, also under ``use_sim_time``), serialized with numpy
(``core.markers``).  The arena (``arena_file``) does not change, so it is drawn once at start-up
on /arena/markers, latched (transient local): a late RViz gets it, and the 10 Hz frames do not
carry it again.  Topics and parameters: docs/ros-interface.md, "Visualizer".
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import MagneticField
from visualization_msgs.msg import MarkerArray

from ..core.fleet import Fleet
from ..core.markers import (
    DELETEALL,
    Marker,
    MarkerStyle,
    MarkerTracker,
    arena_markers,
    encode_marker_array,
    scene_markers,
)
from ..core.names import relative, resolve
from ..core.scene import GOAL, Scene
from ..core.units import NS_PER_S
from . import qos
from .messages import STATUS_NAME, stamp_ns
from .parameters import ArenaParameters, FleetParameters, declare_parameters, param, watch_parameters
from .runner import run_node

#: The MarkerArray topic.
MARKERS_TOPIC = "/robots/markers"
#: The arena's MarkerArray topic (latched: published once).
ARENA_MARKERS_TOPIC = "/arena/markers"
#: Most marker frames per wall second (the issue's limit; RViz redraws at its own rate anyway).
MAX_RATE = 10.0


@dataclass(frozen=True)
class VisualizerParameters(FleetParameters, ArenaParameters):
    """The visualizer's parameters: the robots, their bodies and the arena (shared ``/**`` block)
    and how they are drawn."""

    publish_rate: float = param(10.0, "MarkerArray frames per wall second [Hz].", lo=0.1, hi=MAX_RATE, live=True)
    frame_id: str = param("map", "Frame of the markers.", live=True)
    per_robot_pose_max: int = param(100, "Per-robot markers up to this many robots; above, one SPHERE_LIST.",
                                    lo=0, hi=1_000_000, why="the drawing is chosen at start-up")
    trail_seconds: float = param(5.0, "Length of each robot's fading trail [s of sim time].", lo=0.0, hi=3600.0,
                                 why="the trail buffer is allocated at start-up")
    trail_samples: int = param(100, "Samples per trail (ring buffer).", lo=2, hi=100_000,
                               why="the trail buffer is allocated at start-up")
    fleet_trail_points: int = param(20_000, "Most trail points drawn above per_robot_pose_max robots.",
                                    lo=0, hi=10_000_000, why="the drawing is chosen at start-up")
    max_plan_paths: int = param(32, "Listen to /<name>/plan and /<name>/goal of the first this many robots.",
                                lo=0, hi=100_000, why="the subscriptions are created at start-up")
    goal_topic: str = param("/goal_pose", "PoseStamped goal topic (as the planner's goal_topic).",
                            why="the subscription is created at start-up")

    def drawn_fleet(self) -> Fleet:
        """The robots as drawn: names and radii validated; initial states and q/m are not used
        (so ``robot_names`` and ``robot_radius`` alone are enough)."""
        n = len(self.robot_names)
        return Fleet.from_columns(self.robot_names, [0.0] * n, [0.0] * n, [0.0] * n, self.robot_radius, [1.0])


class Visualizer(Node):
    """Publishes /robots/markers from /robots/poses, /field/applied, goals, /diagnostics and plans."""

    def __init__(self) -> None:
        super().__init__("visualizer")
        self.params = p = declare_parameters(self, VisualizerParameters)
        fleet = p.drawn_fleet()
        self.scene = Scene(list(fleet.names), fleet.radius, trail_seconds=p.trail_seconds,
                           trail_samples=p.trail_samples)
        self.style = MarkerStyle(per_robot_max=p.per_robot_pose_max, fleet_trail_points=p.fleet_trail_points)
        self.tracker = MarkerTracker()
        self.scene.set_bodies(p.contact_radius(fleet))   # a bad robot_body_radius or arena_file:
        self.scene.set_arena(p.arena(), p.arena_file)    # one FATAL line, exit 2
        self.dirty = True
        self.arena_pub = self.create_publisher(MarkerArray, relative(ARENA_MARKERS_TOPIC), qos.MAP)
        self._publish_arena()
        # reliable, volatile, keep_last 5 (as the state topics): RViz's displays subscribe reliable
        self.markers_pub = self.create_publisher(MarkerArray, relative(MARKERS_TOPIC), qos.STATE)
        self.create_subscription(PoseArray, "robots/poses", self._on_poses, qos.STATE, raw=True)
        self.create_subscription(MagneticField, "field/applied", self._on_field, qos.EVENTS)
        self.create_subscription(PoseStamped, resolve(p.goal_topic, self.get_namespace()), self._on_goal_pose, qos.GOAL)
        self.create_subscription(PointStamped, "clicked_point", self._on_point, qos.GOAL)
        self.create_subscription(PoseArray, "robots/goals", self._on_fleet_goal, qos.GOAL)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_status, qos.DIAGNOSTICS)
        for name in fleet.names[:p.max_plan_paths]:
            self.create_subscription(PointStamped, f"{name}/goal", functools.partial(self._on_point, robot=name),
                                     qos.GOAL)
            self.create_subscription(Path, f"{name}/plan", functools.partial(self._on_plan, robot=name), qos.PLAN)
        self.timer = self.create_timer(1.0 / p.publish_rate, self._publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        watch_parameters(self, lambda: self.params, lambda new, changed: None, self._apply_parameters)
        self.get_logger().info(f"{fleet.n} robots, markers on {self.markers_pub.topic_name} at {p.publish_rate:g} Hz "
                               f"({'per robot' if fleet.n <= p.per_robot_pose_max else 'one SPHERE_LIST'})")

    # -- inputs ------------------------------------------------------------------------------
    def _on_poses(self, data: bytes) -> None:
        self.scene.update_pose_array(data)
        self.dirty = True

    def _on_field(self, msg: MagneticField) -> None:
        self.scene.update_field(stamp_ns(msg.header.stamp), msg.magnetic_field.z)
        self.dirty = True

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self.scene.set_goal("", msg.pose.position.x, msg.pose.position.y, GOAL, stamp_ns(msg.header.stamp))
        self.dirty = True

    def _on_point(self, msg: PointStamped, robot: str = "") -> None:
        self.scene.set_goal(robot, msg.point.x, msg.point.y, GOAL, stamp_ns(msg.header.stamp))
        self.dirty = True

    def _on_fleet_goal(self, msg: PoseArray) -> None:
        """Targets in pose order for the first robots (the planner's default fleet_robots); the
        planner's status then names the robots it addresses."""
        targets = np.array([(q.position.x, q.position.y) for q in msg.poses], dtype=float).reshape(-1, 2)
        names = [self.scene.names[k] if k < self.scene.n else f"#{k}" for k in range(len(targets))]
        self.scene.set_fleet_goals(names, targets, stamp_ns(msg.header.stamp))
        self.dirty = True

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == STATUS_NAME:
                self.scene.update_status({kv.key: kv.value for kv in status.values})
                self.dirty = True

    def _on_plan(self, msg: Path, robot: str) -> None:
        stamps = np.array([stamp_ns(ps.header.stamp) for ps in msg.poses], dtype=np.int64)
        xy = np.array([(ps.pose.position.x, ps.pose.position.y) for ps in msg.poses], dtype=float)
        self.scene.set_plan(robot, stamps, xy)
        self.dirty = True

    def _apply_parameters(self, new: VisualizerParameters, changed: set[str]) -> None:
        self.params = new
        if "publish_rate" in changed:
            self.timer.timer_period_ns = int(round(NS_PER_S / new.publish_rate))
            self.timer.reset()
        if "frame_id" in changed:
            self._publish_arena()
        self.dirty = True

    # -- output ------------------------------------------------------------------------------
    def _publish_arena(self) -> None:
        """The arena's markers (latched), after a DELETEALL (an RViz that saw another arena), stamped
        0: RViz then draws them with the newest transform of their frame, whatever the clock."""
        width = self.style.trail_width * float(np.median(self.scene.radius)) if self.scene.n else 0.04
        markers = [Marker("", 0, action=DELETEALL)] + arena_markers(self.scene.arena, width)
        self.arena_pub.publish(encode_marker_array(0, self.params.frame_id, markers))

    def _publish(self) -> None:
        """One MarkerArray frame, if anything changed since the last."""
        if not self.dirty:
            return
        self.dirty = False
        markers = self.tracker.frame(self.scene.generation, scene_markers(self.scene, self.style))
        self.markers_pub.publish(encode_marker_array(self.scene.stamp_ns, self.params.frame_id, markers))


def main(args: list[str] | None = None) -> int:
    """Run the visualizer node until Ctrl-C or SIGTERM, on the EventsExecutor (half the CPU of the
    single-threaded one here: 2.7 % against 5.2 % of a core with one robot, docs/benchmarks.md)."""
    return run_node(Visualizer, args, executor="events")


if __name__ == "__main__":
    raise SystemExit(main())

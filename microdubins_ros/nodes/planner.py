"""Planner node: turns goals into timed /field commands, executes them and reports on /diagnostics.

Goals come from /goal_pose (RViz/Foxglove "2D Goal Pose"), /clicked_point ("Publish Point") and
/<name>/goal; fleet goals (each robot to its own target) from /robots/goals; /rendezvous makes
the configured robots meet; /cancel turns the field off.  Each plan starts at now +
``command_lead_time`` from the state predicted at that instant under the field already
commanded; all its commands are published at once with their future stamps.
Planning runs on a worker thread fed by a latest-wins slot, so callbacks never block and goal
floods coalesce (every goal still gets one final verdict: a superseded one ``preempted``); fleet
plans (seconds of Python) run in a child process, so they do not hold the node's GIL either.
Measured poses stamped far from the node's clock are refused, and a clock that went back is
followed.  Interface reference: docs/ros-interface.md.
"""
from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import MagneticField
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ..core.arena import Arena
from ..core.cdr import decode_pose_array, yaw_from_quaternion
from ..core.charge_to_mass_estimate import ChargeToMassEstimate
from ..core.clock_estimate import ClockEstimate
from ..core.execution import (
    ActivePlan,
    PlannerState,
    PlanningError,
    PlanningProcess,
    Request,
    RequestSlot,
    fleet_goal_error,
    keep_after_failed_replan,
    note_applied,
    plan_on_clock,
    predicted_paths,
    same_goal,
    wait_for_state,
    within_queue,
)
from ..core.execution_check import check_execution
from ..core.fleet import Fleet
from ..core.goal_record import TERMINAL_STATES, GoalRecord, record_path
from ..core.model import alpha_from_yaw
from ..core.names import resolve
from ..core.planning import Limits
from ..core.pose_watch import PoseWatch, wait_for_known
from ..core.stamps import StampGuard, Throttle
from ..core.units import NS_PER_S, to_ns
from . import messages, qos
from .parameters import ArenaParameters, FleetParameters, declare_parameters, param, watch_parameters
from .runner import RUN_DIR_ENV, run_node

#: How long a plan waits for a /field subscriber (a restarted simulator is matched after its poses) [s wall].
FIELD_APPLIER_WAIT = 5.0
#: Why the plan limits are read-only.
LIMITS = "the limits (the camera's view) are fixed for the planner's life; restart it to change them"


@dataclass(frozen=True)
class PlannerParameters(FleetParameters, ArenaParameters):
    """The planner's parameters: the live ones take effect from the next plan, goal or check on,
    the rest are read at start-up (read-only)."""

    field_magnitude: float = param(1.0, "|B| applied as Bz = ±|B| [T], > 0.", lo=1e-12, hi=1e6, live=True)
    p: int = param(0, "Switch budget: at most 2p-1 switches; 0 = auto (smallest near-optimal).", lo=0, hi=64,
                   live=True)
    goal_tolerance: float = param(1e-3, "Arrival tolerance on the final error [m].", lo=0.0, hi=1e6, live=True)
    command_lead_time: float = param(0.3, "Sim time between planning and the first field command [s].",
                                     lo=0.0, hi=1e3, live=True)
    active_robot: str = param("", "Robot steered by /goal_pose and /clicked_point ('' = first).", live=True)
    rendezvous_robots: list[str] = param([""], "Robots /rendezvous makes meet (empty or [''] = all).", live=True)
    fleet_robots: list[str] = param([""], "Robots a /robots/goals PoseArray addresses, in its pose order "
                                          "(empty or [''] = all); the others are free.", live=True)
    fleet_time_limit: float = param(2.0, "Wall time for planning a fleet goal and certifying its bound [s].",
                                    lo=0.1, hi=3600.0, live=True)
    goal_topic: str = param("/goal_pose", "PoseStamped goal topic (RViz 2D Goal Pose).",
                            why="the goal subscription is created at start-up")
    frame_id: str = param("map", "Fixed frame of goals and paths.", live=True)
    closed_loop: bool = param(True, "Replan from measured states on deviation.", live=True)
    replan_threshold: float = param(0.02, "Deviation from the prediction that triggers a replan [m].",
                                    lo=0.0, hi=1e6, live=True)
    replan_min_remaining: float = param(0.5, "No deviation replan this close to the plan's end [s].",
                                        lo=0.0, hi=1e6, live=True)
    max_replans: int = param(10, "Replans per goal before reporting failure.", lo=0, hi=10_000, live=True)
    map_resolution: float = param(0.05, "Cell size of /map [m] when the arena has no map of its own (its "
                                        "obstacles rasterised; a map keeps its resolution).", lo=1e-4, hi=100.0,
                                  why="/map is published once, latched, at start-up")
    max_plan_paths: int = param(32, "/<name>/plan and /<name>/goal for the first this many robots.",
                                lo=0, hi=100_000, why="the per-robot publishers and subscriptions are created "
                                                      "at start-up")
    stop_field_on_start: bool = param(True, "Turn the field off when the planner (re)starts.",
                                      why="it acts once, at start-up")
    min_dwell: float = param(0.0, "Shortest field-on segment ever commanded [s] (what the amplifier can "
                                  "switch; 0 = no limit): every plan's limit, and a replan never cuts the "
                                  "segment in effect shorter.", lo=0.0, hi=3600.0, live=True)
    workspace: list[float] | None = param(None, "Optional: [x_min, y_min, x_max, y_max] every robot's whole path "
                                                "stays inside [m] (a camera's view; unset = none): a goal outside "
                                                "fails at once, a plan leaving it fails with the reason.",
                                          unset_type="double[]", why=LIMITS)
    min_distance: float = param(0.0, "No two robots closer than this at any time of a plan [m] (0 = no limit).",
                                lo=0.0, hi=1e6, why=LIMITS)
    max_segments: int = param(0, "At most this many field-on segments per plan (0 = no limit).", lo=0,
                              hi=1_000_000, why=LIMITS)
    turnable_end: bool = param(True, "With a workspace or an arena: every plan leaves each robot where one of "
                                     "its circles still fits them (else no later plan could steer it).", why=LIMITS)
    coil_time_constant: float = param(0.0, "First-order coil lag tau compensated in the command timing [s] "
                                           "(0 = off).", lo=0.0, hi=10.0, live=True)
    max_stamp_skew: float = param(10.0, "Measured poses stamped further than this from the node's clock (ahead "
                                        "or behind) are refused with a warning [s sim].", lo=1e-3, hi=1e9,
                                  why="the stamp check is set up at start-up")
    use_charge_to_mass_estimate: bool = param(True, "Plan and predict with the q/m on "
                                                    "/robots/charge_to_mass_estimate (the tracker bridge's) where "
                                                    "it is plausible and fresh, instead of robot_charge_to_mass.",
                                              live=True)
    charge_to_mass_estimate_band: float = param(5.0, "A q/m estimate is used only within [configured / band, "
                                                     "configured * band] (the tracker's own ratio bounds are "
                                                     "0.2 to 5); others are refused with a warning.",
                                                lo=1.0, hi=1e6, live=True)
    charge_to_mass_estimate_timeout: float = param(10.0, "A q/m estimate older than this [s] has expired (its "
                                                         "publisher stopped): the configured q/m again.",
                                                   lo=0.0, hi=1e6, live=True)
    pose_timeout: float = param(5.0, "How long [s] a goal waits for its robots' poses to be backed by a "
                                     "detection again (NaN: track lost) past the plan's end, or before "
                                     "planning, before it fails naming them.", lo=0.0, hi=3600.0, live=True)

    @property
    def limits(self) -> Limits:
        """Every plan's limits: min_dwell, max_segments, workspace, min_distance (ValueError if bad)."""
        w = self.workspace
        if w is not None and len(w) != 4:  # (an unset double[] comes as None; [] cannot be given)
            raise ValueError(f"parameter workspace must be [x_min, y_min, x_max, y_max], got {list(w)}")
        try:
            arena = self.arena()
            return Limits(self.min_dwell, self.max_segments or None, None if w is None else (w[0], w[1], w[2], w[3]),
                          self.min_distance, None if arena.is_empty else arena, self.turnable_end)
        except ValueError as exc:
            raise ValueError(f"parameter {exc}".replace("limits.", "", 1)) from None

    @property
    def clearance_radius(self) -> np.ndarray | float:
        """Each robot's disc that the arena keeps clear [m]: ``robot_body_radius`` (one or one per
        robot; checked against the fleet at start-up), else 0 (a point)."""
        return np.asarray(self.robot_body_radius, dtype=float) if self.robot_body_radius else 0.0

    @property
    def switch_budget(self) -> int | str:
        """p for the core planners: the number, or "auto" for 0."""
        return self.p if self.p > 0 else "auto"

    @property
    def frames(self) -> set[str]:
        """Accepted goal frames: the fixed frame, or none given."""
        return {self.frame_id, ""}

    def active_index(self, fleet: Fleet) -> int:
        """Index of the robot of /goal_pose and /clicked_point (ValueError if unknown)."""
        return _robot_index(fleet, self.active_robot, "active_robot") if self.active_robot else 0

    def rendezvous_indices(self, fleet: Fleet) -> tuple[int, ...]:
        """Indices of the robots /rendezvous brings together (all when none are named)."""
        named = [r for r in self.rendezvous_robots if r]
        return tuple(_robot_index(fleet, r, "rendezvous_robots") for r in named) if named \
            else tuple(range(fleet.n))

    def fleet_indices(self, fleet: Fleet) -> tuple[int, ...]:
        """Indices of the robots a fleet goal addresses, in pose order (all when none are named)."""
        named = [r for r in self.fleet_robots if r]
        if len(set(named)) != len(named):
            raise ValueError("fleet_robots: a robot is named twice")
        return tuple(_robot_index(fleet, r, "fleet_robots") for r in named) if named else tuple(range(fleet.n))


def _robot_index(fleet: Fleet, name: str, parameter: str) -> int:
    """``fleet.index(name)`` as a configuration error naming the parameter."""
    try:
        return fleet.index(name)
    except KeyError as exc:
        raise ValueError(f"{parameter}: {exc.args[0]}") from None


class Planner(Node):
    """Minimum-time goals and rendezvous for Dubins micro-robots, closed-loop over /robots/poses."""

    def __init__(self) -> None:
        super().__init__("planner")
        sim_time = self.has_parameter("use_sim_time") and bool(self.get_parameter("use_sim_time").value)
        if not sim_time:
            self.get_logger().warn("use_sim_time is false: the simulator's /clock will not be used")
        # sim time for placing plans: /clock extrapolated over the time the executor stood still
        self.clock_estimate = ClockEstimate() if sim_time else None
        self.params = p = declare_parameters(self, PlannerParameters)
        self.fleet = fleet = p.fleet()
        _ = p.limits, p.contact_radius(fleet)  # a bad workspace, limit, arena or body: one FATAL line at start-up
        self.active, self.rendezvous = p.active_index(fleet), p.rendezvous_indices(fleet)
        self.fleet_goal_robots = p.fleet_indices(fleet)
        self.state = PlannerState(sent_stop=not p.stop_field_on_start)
        self.slot = RequestSlot()
        self.goal_seq = itertools.count(1)  # one number per accepted request, kept through its replans
        self.stamp_guard = StampGuard(to_ns(p.max_stamp_skew))
        self.stamp_warning = Throttle(5.0)
        self.status_lock = threading.Lock()  # one status message at a time, in order
        self.verdicts: list[dict[str, str]] = []  # final verdicts of goals no longer current, not yet published
        self.finished: OrderedDict[int, None] = OrderedDict()  # seqs of the latest requests with a final verdict
        self.recorded_seq = 0  # the request the goal record holds
        self.status_seq = 0  # the request the current status is about (0: none)
        self.pose_floor = 0  # measured poses stamped before this are stale (the last /reset) [ns]
        self.fleet_planning = PlanningProcess()  # started on the first fleet goal
        self.record = GoalRecord(record_path(self.get_fully_qualified_name(), os.environ.get("ROS_DOMAIN_ID", "0"),
                                             os.environ.get(RUN_DIR_ENV), os.environ.get("ROS_HOME")))
        n_paths = min(fleet.n, p.max_plan_paths)

        self.field_matched_at = -math.inf  # when a /field reader last matched [s monotonic]
        self.applier_restarted_at: float | None = None  # the clock went back then [s monotonic]: a new reader is due
        self.field_pub = self.create_publisher(MagneticField, "field", qos.FIELD,
                                               event_callbacks=PublisherEventCallbacks(matched=self._on_field_matched))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.plan_pub = self.create_publisher(Path, "plan", qos.PLAN)
        self.path_pubs = [self.create_publisher(Path, f"{n}/plan", qos.PLAN) for n in fleet.names[:n_paths]]
        if self.clock_estimate is not None:
            self.create_subscription(ClockMsg, "/clock", self._on_clock, qos.CLOCK)
        self.create_subscription(PoseArray, "robots/poses", self._on_poses, qos.STATE, raw=True)
        self.create_subscription(PoseArray, "robots/poses_at_events", self._on_poses, qos.EVENTS, raw=True)
        self.create_subscription(MagneticField, "field/applied", self._on_applied, qos.EVENTS)
        self.create_subscription(PoseStamped, resolve(p.goal_topic, self.get_namespace()), self._on_goal_pose,
                                 qos.GOAL_INTAKE)
        self.create_subscription(PointStamped, "clicked_point", self._on_point, qos.GOAL_INTAKE)
        self.create_subscription(PoseArray, "robots/goals", self._on_fleet_goal, qos.GOAL_INTAKE)
        self.qm_estimate = ChargeToMassEstimate(fleet.charge_to_mass)  # /robots/charge_to_mass_estimate
        self.poses_known = PoseWatch(fleet.n)  # robots whose latest pose is finite (not a lost track)
        self.create_subscription(Float64MultiArray, "robots/charge_to_mass_estimate", self._on_qm_estimate,
                                 qos.STATE)
        for k, name in enumerate(fleet.names[:p.max_plan_paths]):
            self.create_subscription(PointStamped, f"{name}/goal",
                                     partial(self._on_point, robot=k), qos.GOAL_INTAKE)
        self.create_service(Trigger, "rendezvous", self._on_rendezvous)
        self.create_service(Trigger, "cancel", self._on_cancel)
        self.create_subscription(Trigger.Event, "reset/_service_event", self._on_reset_event, qos.EVENTS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, qos.DIAGNOSTICS)
        arena = p.arena()
        if p.workspace is not None or not arena.is_empty:
            self.fleet_planning.warm()  # every goal plans in it (a search may take seconds): ready for the first
        if not arena.is_empty:  # the arena for RViz's Map display and any map consumer (on a rig no simulator)
            self.map_pub = self.create_publisher(OccupancyGrid, "map", qos.MAP)
            self.map_pub.publish(self._map_message(arena, p))
        self.create_timer(1.0, self._publish_status, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(0.1, self._check_pose_timeout, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.worker = threading.Thread(target=self._work, name="planner-worker", daemon=True)
        self.worker.start()
        watch_parameters(self, lambda: self.params, self._check_parameters, self._apply_parameters)
        self._report_previous_goal(self.record.take())
        self._publish_status()

    def _map_message(self, arena: Arena, p: PlannerParameters) -> OccupancyGrid:
        """/map: the arena rasterised over its bounds and the workspace (a map keeps its cells' size)."""
        res = arena.grid.resolution if arena.grid is not None else p.map_resolution
        bounds = list(arena.bounds() or (0.0, 0.0, res, res))
        if p.workspace is not None:
            w = p.workspace
            bounds = [min(bounds[0], w[0]), min(bounds[1], w[1]), max(bounds[2], w[2]), max(bounds[3], w[3])]
        cells, origin = arena.occupancy_grid(res, bounds)
        return messages.occupancy_grid(cells, origin, res, p.frame_id, self.get_clock().now().to_msg())

    # -- live parameters (executor thread) ---------------------------------------------------
    def _check_parameters(self, new: PlannerParameters, changed: set[str]) -> None:
        """ValueError (the set is refused, with its message) for robots the planner does not know."""
        new.active_index(self.fleet)
        new.rendezvous_indices(self.fleet)
        new.fleet_indices(self.fleet)

    def _apply_parameters(self, new: PlannerParameters, changed: set[str]) -> None:
        """From now on: the next plan (p, |B|, lead, fleet time limit: each plan reads them once,
        and a fleet plan passes them to the planning process with its request), the next goal
        (robots, frame) and the next execution check (tolerance, closed loop, replan settings)."""
        self.active, self.rendezvous = new.active_index(self.fleet), new.rendezvous_indices(self.fleet)
        self.fleet_goal_robots = new.fleet_indices(self.fleet)
        self.params = new

    # -- inputs (executor thread; never block) -----------------------------------------------
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """The simulator's contacts: a robot of the executing plan touched an obstacle (it stopped
        there): a replan from the contact (closed loop, replans left), else the goal fails with it."""
        for st in msg.status:
            if st.name != messages.CONTACT_STATUS_NAME:
                continue
            with self.state.lock:
                plan = self.state.plan
            robot = self.fleet.names.index(st.hardware_id) if st.hardware_id in self.fleet.names else -1
            if plan is None or robot not in plan.request.robots and plan.request.kind != "fleet":
                continue
            why = st.message
            if self.params.closed_loop and plan.request.replans < self.params.max_replans:
                self._replan(plan, self._plan_fields(plan), why)
            elif self.state.end_plan(plan):
                self._command([(0, 0.0)])
                self._report("failed", self._plan_fields(plan), req=plan.request, reason=why)

    def _on_applied(self, msg: MagneticField) -> None:
        """The applier's report of a field change: the executing plan's field-off (its end moves
        with it when it came late), then its end is checked on the newest measured poses."""
        plan = note_applied(self.state, messages.stamp_ns(msg.header.stamp), float(msg.magnetic_field.z))
        if plan is None:
            return
        with self.state.lock:
            measured = self.state.measured
        if measured is not None and measured[0] >= plan.t_end_ns and not plan.replan_requested:
            self._check_execution(plan, measured[0], measured[1])  # (a pose past the planned end waited for this)

    def _on_clock(self, msg: ClockMsg) -> None:
        assert self.clock_estimate is not None
        self.clock_estimate.sample(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_poses(self, data: bytes) -> None:
        t, frame, poses = decode_pose_array(data)
        if not self._stamp_ok(t):
            return
        if poses.shape[0] != self.fleet.n:
            return
        states = np.empty((poses.shape[0], 3))
        states[:, :2] = poses[:, :2]
        with np.errstate(invalid="ignore"):
            states[:, 2] = np.asarray(alpha_from_yaw(yaw_from_quaternion(poses[:, 3:7])))
        self.poses_known.seen(t, states)  # a robot with a non-finite value is unknown (all NaN), no other
        with self.state.lock:
            if self.state.measured is not None and t < self.state.measured[0]:
                return
            self.state.measured = (t, states)
            plan = self.state.plan
        if not self.state.sent_stop and self.field_pub.get_subscription_count() > 0:
            self.state.sent_stop = True
            self._command([(0, 0.0)])
        if plan is not None and not plan.replan_requested:
            self._check_execution(plan, t, states)

    def _on_qm_estimate(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        if data.shape == (self.fleet.n,):
            band = self.params.charge_to_mass_estimate_band
            refused = self.qm_estimate.offer(data, self.get_clock().now().nanoseconds, band, self.fleet.names)
            if refused:
                self.get_logger().warn(f"/robots/charge_to_mass_estimate refused for {refused}: outside "
                                       "charge_to_mass_estimate_band, the configured q/m is used",
                                       throttle_duration_sec=5.0)

    def charge_to_mass(self, params: PlannerParameters) -> np.ndarray:
        """The q/m [C/kg] to plan with: the estimate where it is plausible and fresh (and wanted),
        else the configured."""
        if not params.use_charge_to_mass_estimate:
            return self.fleet.charge_to_mass
        return self.qm_estimate.current(self.get_clock().now().nanoseconds, params.charge_to_mass_estimate_band,
                                        params.charge_to_mass_estimate_timeout)

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        self._goal(msg.header, msg.pose.position.x, msg.pose.position.y, self.active)

    def _on_point(self, msg: PointStamped, robot: int | None = None) -> None:
        self._goal(msg.header, msg.point.x, msg.point.y, self.active if robot is None else robot)

    def _goal(self, header, x: float, y: float, robot: int) -> None:
        gid = f"{header.stamp.sec}.{header.stamp.nanosec:09d}"
        base = {"goal_id": gid, "kind": "goal", "robot": self.fleet.names[robot],
                "goal_x": f"{x:.9g}", "goal_y": f"{y:.9g}"}
        if not (math.isfinite(x) and math.isfinite(y)):
            self._report("failed", base, reason=f"goal ({x}, {y}) is not finite")
        elif header.frame_id not in self.params.frames:
            self._report("failed", base, reason=f"goal frame {header.frame_id!r} is not the fixed frame")
        else:
            self._enqueue(Request("goal", (robot,), (float(x), float(y)), gid, generation=self.state.generation,
                                  seq=next(self.goal_seq)))

    def _on_fleet_goal(self, msg: PoseArray) -> None:
        gid = f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
        robots = self.fleet_goal_robots
        names = [self.fleet.names[j] for j in robots]
        targets = np.array([(p.position.x, p.position.y) for p in msg.poses], dtype=float).reshape(-1, 2)
        base = {"goal_id": gid, "kind": "fleet", "robot": ",".join(names)}
        if (reason := fleet_goal_error(targets, names)) is None and msg.header.frame_id not in self.params.frames:
            reason = f"goal frame {msg.header.frame_id!r} is not the fixed frame"
        if reason is None:
            self._enqueue(Request("fleet", robots, None, gid, targets=tuple(map(tuple, targets.tolist())),
                                  generation=self.state.generation, seq=next(self.goal_seq)))
        else:
            self._report("failed", base | _coordinates("goal", targets), reason=reason)

    def _on_rendezvous(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if len(self.rendezvous) < 2:
            response.success, response.message = False, "rendezvous needs at least two robots"
            return response
        gid = f"rendezvous-{self.get_clock().now().nanoseconds}"
        self._enqueue(Request("rendezvous", self.rendezvous, None, gid, generation=self.state.generation,
                              seq=next(self.goal_seq)))
        names = ", ".join(self.fleet.names[j] for j in self.rendezvous)
        response.success, response.message = True, f"planning a rendezvous of {names} (goal_id {gid})"
        return response

    def _enqueue(self, req: Request) -> None:
        """Latest wins: ``req`` displaces the request waiting for the worker, which is ``preempted``
        (a waiting replan instead leaves its plan running until ``req``'s plan replaces it)."""
        old = self.slot.replace(req)
        if old is None or same_goal(old, req):
            return
        if old.replans > 0:
            self._replan_dropped(old)
        else:
            self._preempted(self._request_fields(old), old, req)

    def _on_cancel(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._stop_all("cancelled", "cancelled by /cancel")
        response.success, response.message = True, "field off"
        return response

    def _on_reset_event(self, msg: Trigger.Event) -> None:
        """The simulator's /reset (its service events, stamped with the sim time of the reset):
        robots teleported, field off, its pending commands dropped.  The plan made from states
        before it is void: ``cancelled``; goals that come after it are served (this event may reach
        the planner after the next goal: a plan made from a later state goes on)."""
        if msg.info.event_type != type(msg.info).RESPONSE_SENT:  # (service_msgs/ServiceEventInfo)
            return
        t_reset = messages.stamp_ns(msg.info.stamp)
        if (refused := self.stamp_guard.refusal(t_reset, self.get_clock().now().nanoseconds)) is not None:
            self.get_logger().warn(f"/reset event ignored: {refused}")  # (replayed, or not the simulator's)
            return
        self.pose_floor = max(self.pose_floor, t_reset)  # a pose from before it, arriving late, is stale
        plan = self.state.interrupted(t_reset)
        reason = (f"the simulator was reset (/reset at {t_reset / NS_PER_S:.9f} s): robots back at their "
                  "initial states, field off")
        if plan is not None:
            self._command([(0, 0.0)])  # (the simulator's field is off already; a field driver's too)
            self._report("cancelled", self._plan_fields(plan), reason=reason, req=plan.request)
        else:
            self.get_logger().info(reason)

    def _stop_all(self, verdict: str, reason: str, forget_motion: bool = False, report_idle: bool = True) -> None:
        """Field off now; the waiting request, the one being planned (once the worker sees it) and
        the executing plan each end with ``verdict``; the planner is idle and serves the next goal."""
        queued = self.slot.clear()
        plan = self.state.stop(verdict, reason, forget_motion)
        self._command([(0, 0.0)])
        if queued is not None and queued.replans == 0:
            self._final(verdict, self._request_fields(queued), queued, reason)
        if plan is not None or report_idle:
            self._report(verdict, self._plan_fields(plan) if plan else {}, reason=reason,
                         req=plan.request if plan else None)

    def _stamp_ok(self, t: int) -> bool:
        """The check of every measured pose's stamp ``t`` [ns] against the node's clock: refused
        (a throttled warning naming both) when further than ``max_stamp_skew`` from it, or before
        the clock runs; a clock that went back (a restarted simulator) ends every plan and is followed."""
        now = self.get_clock().now().nanoseconds
        back = self.stamp_guard.clock_went_back(now)
        if back > 0:
            why = (f"the clock went back {back / NS_PER_S:.3f} s, to {now / NS_PER_S:.9f} s (a restarted "
                   "simulator, or another /clock publisher): the plan was dropped")
            self.get_logger().warn(why)
            self._stop_all("aborted", why, forget_motion=True, report_idle=False)
            self.pose_floor = 0
            self.applier_restarted_at = time.monotonic()
        if now <= 0:
            return False
        reason = self.stamp_guard.refusal(t, now)
        if reason is not None and t > now and self.clock_estimate is not None:
            # "ahead" of a ROS time that stood still while planning held the GIL: judged against
            # the sim clock the estimate extrapolates instead
            reason = self.stamp_guard.refusal(t, self.clock_estimate.ahead_of(now))
        if reason is None:
            return t >= self.pose_floor  # (a pose from before the last /reset, arriving late: stale)
        more = self.stamp_warning.ready()
        if more is not None:
            self.get_logger().warn(f"measured poses refused: {reason}"
                                   + (f" ({more} more refused since the last warning)" if more else ""))
        return False

    # -- execution monitoring ----------------------------------------------------------------
    def _check_execution(self, plan: ActivePlan, t: int, states: np.ndarray) -> None:
        """Arrival at the plan's end; deviation-triggered replans while it runs (``core.execution_check``)."""
        if self.poses_known.unknown(plan.request.robots):
            return  # no verdict and no replan from a pose no detection backs (_check_pose_timeout waits)
        verdict = check_execution(plan, t, states, self.state, self.fleet.radius, self.params)
        if verdict is None:
            return
        fields = self._plan_fields(plan) | verdict.fields
        if verdict.action == "replan":
            self._replan(plan, fields, verdict.reason)
        elif self.state.end_plan(plan):  # (not if a newer plan replaced it meanwhile)
            self._report(verdict.action, fields, req=plan.request, reason=verdict.reason)

    def _check_pose_timeout(self) -> None:
        """A plan whose robots had no known pose for ``pose_timeout`` past its end fails, naming them
        (a lost track, or a silent tracker: no pose set can show an arrival)."""
        with self.state.lock:
            plan = self.state.plan
        if plan is None or plan.replan_requested:
            return
        params, now = self.params, self.get_clock().now().nanoseconds
        reason = self.poses_known.overdue(plan.request.robots, plan.t_end_ns, now, params.pose_timeout,
                                          self.fleet.names)
        if reason is None or not self.state.end_plan(plan):  # (not if a newer plan replaced it meanwhile)
            return
        self._report("failed", self._plan_fields(plan), reason=reason, req=plan.request)

    def _replan(self, plan: ActivePlan, fields: dict, why: str) -> None:
        r = plan.request
        if self.slot.put_replan(replace(r, replans=r.replans + 1)):
            plan.replan_requested = True
            self.get_logger().info(f"replanning goal {r.goal_id}: {why}")

    # -- planning (worker thread) ------------------------------------------------------------
    def _work(self) -> None:
        while rclpy_ok(self):
            req = self.slot.take(timeout=0.5)
            if req is None:
                continue
            try:
                self._plan(req)
            except PlanningError as exc:
                self._failed(req, str(exc))
            except Exception as exc:  # keep serving whatever happens
                self.get_logger().error(f"planning crashed: {exc!r}")
                self._failed(req, f"internal error: {exc!r}")
            finally:
                self.slot.done()
                if self.verdicts and not self.slot.pending():  # (else the next request's status carries them)
                    self._publish_status()

    def _plan(self, req: Request) -> None:
        """Plan ``req`` on the sim clock and send its commands (``core.execution.plan_on_clock``)."""
        wall0 = time.perf_counter()
        params = self.params  # one set of values for the whole plan, however they change meanwhile
        if req.replans == 0:
            self._report("planning", self._request_fields(req), req=req)

        def now() -> int:  # (the worker held the GIL while planning: the ROS time stood still meanwhile)
            ros = self.get_clock().now().nanoseconds
            return self.clock_estimate.ahead_of(ros) if self.clock_estimate is not None else ros
        generation = req.generation  # not the state's now: a /cancel after the goal came must drop it

        def superseded() -> bool:  # a newer goal waits (a replan never does: ``put_replan``), or a /cancel came
            return self.slot.pending() or self.state.generation != generation
        plan = None
        robots = range(self.fleet.n) if req.kind == "fleet" else req.robots

        def known() -> bool:  # every robot of ``req`` has a known pose (waits up to pose_timeout)
            return wait_for_known(self.state, self.poses_known, robots, self.fleet.names, now, params.pose_timeout,
                                  superseded)
        if wait_for_state(self.state, now, superseded) and known() and self._applier_listens(superseded):
            qm = self.charge_to_mass(params)  # one q/m for the whole plan: prediction, planning, checks
            plan = plan_on_clock(req, self.state, params, self.fleet.radius, qm, now, superseded, generation,
                                 wall0, qos.FIELD_DEPTH, lambda commands: self._command(commands, record=False),
                                 within_queue(self.fleet_planning.plan_request, qos.FIELD_DEPTH,
                                              params.field_magnitude, params.coil_time_constant),
                                 on_replaced=lambda old: self._preempted(self._plan_fields(old), old.request, req),
                                 wait_known=known)
        if plan is None:
            self._dropped(req)
            return
        self._report("executing", self._plan_fields(plan), req=req)
        self._publish_paths(plan, params.field_magnitude)

    def _on_field_matched(self, info: QoSPublisherMatchedInfo) -> None:
        if info.current_count_change > 0:
            self.field_matched_at = time.monotonic()

    def _applier_listens(self, superseded: Callable[[], bool]) -> bool:
        """True once a node subscribes to /field (a simulator or a field driver: a plan sent to
        nobody is lost, reliable or not, and its verdict would be about a field never applied)
        and, after the clock went back (a restarted simulator), once a reader matched around then
        (a killed simulator's reader stays matched until its lease ends: the count alone does not
        say the new one listens; without one within ``FIELD_APPLIER_WAIT`` s the plan goes out);
        False if superseded meanwhile; PlanningError if nobody subscribes within that time."""
        deadline = time.monotonic() + FIELD_APPLIER_WAIT
        while True:
            restarted = self.applier_restarted_at
            fresh = restarted is None or self.field_matched_at >= restarted - FIELD_APPLIER_WAIT
            if self.field_pub.get_subscription_count() > 0 and fresh:
                self.applier_restarted_at = None
                return True
            if superseded():
                return False
            if time.monotonic() > deadline:
                if self.field_pub.get_subscription_count() == 0:
                    raise PlanningError(f"nobody subscribes to {self.field_pub.topic_name} (no simulator or "
                                        f"field driver) within {FIELD_APPLIER_WAIT:g} s: no plan sent")
                self.applier_restarted_at = None
                return True
            time.sleep(0.02)

    def _dropped(self, req: Request) -> None:
        """``req`` was abandoned before it ran: cancelled (a /cancel, /reset or clock jump since it
        came) or preempted by the newer request waiting; a replan's plan runs on meanwhile."""
        if self.state.generation != req.generation:
            verdict, reason = self.state.stop_verdict
            if req.replans == 0:  # (a replan's plan got its verdict when it was stopped)
                self._final(verdict, self._request_fields(req), req, reason)
        elif req.replans > 0:
            self._replan_dropped(req)
        else:
            newer = self.slot.peek()
            self._preempted(self._request_fields(req), req, newer)

    def _failed(self, req: Request, reason: str) -> None:
        """``req`` could not be planned: ``failed``, except a replan while its goal's plan still
        runs (that plan runs on and may ask again: ``keep_after_failed_replan``).  A replan's plan
        then stops executing; a new goal that fails preempts nothing (the executing plan of
        another goal runs on)."""
        kept = keep_after_failed_replan(self.state, req, self.get_clock().now().nanoseconds,
                                        self.params.limits.workspace)
        if kept is not None:
            self.get_logger().warn(f"replan {req.replans} of goal {req.goal_id} failed ({reason}): "
                                   "the executing plan runs on")
            return
        with self.state.lock:
            plan = self.state.plan
            own = plan is not None and same_goal(plan.request, req)
            if own:
                self.state.plan = None
        if own:  # its plan's commands would run on with nobody watching them: the field goes off
            self._command([(0, 0.0)])
        self._report("failed", self._request_fields(req), reason=reason, req=req)

    def _replan_dropped(self, req: Request) -> None:
        """A replan of ``req``'s goal was displaced or abandoned: its plan may ask again."""
        with self.state.lock:
            plan = self.state.plan
            if plan is not None and same_goal(plan.request, req):
                plan.replan_requested = False

    def _preempted(self, fields: dict[str, str], req: Request, by: Request | None) -> None:
        """``req``'s goal was replaced by the newer ``by``: its final verdict ``preempted``."""
        by_id = by.goal_id if by is not None else ""
        self._final("preempted", fields | {"preempted_by": by_id}, req,
                    f"preempted by goal {by_id}" if by_id else "preempted by a newer goal")

    # -- outputs -----------------------------------------------------------------------------
    def _command(self, commands: list[tuple[int, float]], record: bool = True) -> None:
        """Publish timed field commands (and record them in the timeline unless done already)."""
        if record:
            now = self.get_clock().now().nanoseconds
            with self.state.lock:
                for stamp, bz in commands:
                    self.state.timeline.command(max(stamp, now), bz)
        for stamp, bz in commands:
            self.field_pub.publish(messages.field_command(stamp, bz, self.params.frame_id))

    def _publish_paths(self, plan: ActivePlan, field_magnitude: float) -> None:
        robots = sorted(set(range(len(self.path_pubs))) | {plan.request.robots[0]})
        assert plan.qm is not None  # (``start_plan`` sets it)
        times, states = predicted_paths(plan, self.fleet.radius, plan.qm,
                                        field_magnitude, robots)
        for j, path in zip(robots, messages.paths(plan.t_start_ns, times, states, self.params.frame_id), strict=True):
            if j == plan.request.robots[0]:
                self.plan_pub.publish(path)
            if j < len(self.path_pubs):
                self.path_pubs[j].publish(path)

    def _request_fields(self, req: Request) -> dict[str, str]:
        f = {"goal_id": req.goal_id, "kind": req.kind,
             "robot": ",".join(self.fleet.names[j] for j in req.robots), "replans": str(req.replans)}
        if req.targets is not None:
            f |= _coordinates("goal", req.targets)
        elif req.goal is not None:
            f |= _coordinates("goal", [req.goal])
        return f

    def _plan_fields(self, plan: ActivePlan) -> dict[str, str]:
        f = self._request_fields(plan.request)
        f |= {"plan_id": str(plan.plan_id), "t_start": f"{plan.t_start_ns / NS_PER_S:.9f}",
              "t_end": f"{plan.t_end_ns / NS_PER_S:.9f}"}
        f |= _coordinates("target", plan.targets) | {"switches": str(max(0, len(plan.commands) - 2))}
        if plan.qm is not None and not np.array_equal(plan.qm, self.fleet.charge_to_mass):
            f["charge_to_mass"] = ",".join(f"{v:.6g}" for v in plan.qm[list(plan.request.robots)])
        if plan.coil_time_constant > 0.0:  # lag-compensated: the field goes off before the motion ends
            f |= {"coil_time_constant": f"{plan.coil_time_constant:g}",
                  "t_field_off": f"{plan.commands[-1][0] / NS_PER_S:.9f}"}
        r = plan.result
        if r is not None:
            f |= {"T": f"{r.T:.12g}", "dubins_bound": f"{r.dubins_bound:.12g}", "lower_bound": f"{r.lower_bound:.12g}",
                  "gap": f"{r.gap:.12g}", "p": str(r.p), "residual": f"{r.residual:.12g}", "method": r.method}
        f["planning_ms"] = f"{plan.planning_ms:.12g}"
        return f

    def _report_previous_goal(self, fields: dict[str, str] | None) -> None:
        """A goal the previous planner process was executing when it died: ``aborted``."""
        if fields:
            self._report("aborted", {k: v for k, v in fields.items() if k not in ("state", "reason")},
                         reason="the planner process stopped while executing this goal; the field was "
                                "turned off by whoever applies it (the /field publisher went away)")

    def _first_verdict(self, req: Request | None) -> bool:
        """True the first time a final verdict is given for ``req`` (a goal gets exactly one)."""
        if req is None:
            return True
        with self.status_lock:
            if req.seq in self.finished:
                return False
            self.finished[req.seq] = None
            while len(self.finished) > 100_000:
                self.finished.popitem(last=False)
            return True

    def _final(self, state: str, fields: dict[str, str], req: Request, reason: str) -> None:
        """The final verdict of a goal that is no longer the current one (preempted, cancelled while
        waiting): published with the next status message, before the current status (if the current
        status is about it, the verdict replaces it instead)."""
        if req.seq == self.status_seq:
            self._report(state, fields, reason, req)
            return
        if not self._first_verdict(req):
            return
        if req.seq == self.recorded_seq:
            self.record.clear()
        with self.status_lock:
            self.verdicts.append({"state": state} | fields | {"reason": reason})
        self.get_logger().debug(f"{state}: goal_id={req.goal_id}: {reason}")

    def _report(self, state: str, fields: dict[str, str], reason: str = "", req: Request | None = None) -> None:
        """The current status (``req``: the request it is about), published with the verdicts pending."""
        if state in TERMINAL_STATES:
            if not self._first_verdict(req):
                return
        elif req is not None and req.seq in self.finished:
            return  # it ended (a /cancel) between its plan starting and this report
        if state == "executing":
            self.record.save(fields)
            self.recorded_seq = req.seq if req is not None else 0
        elif state in TERMINAL_STATES and (req is None or req.seq == self.recorded_seq):
            self.record.clear()
        with self.status_lock:
            self.state.status = {"state": state} | fields | ({"reason": reason} if reason else {})
            self.status_seq = req.seq if req is not None else 0
        text = f"{state}: " + ", ".join(f"{k}={v}" for k, v in fields.items()
                                        if k in ("goal_id", "T", "final_error")) + (f": {reason}" if reason else "")
        if state in ("failed", "aborted"):
            self.get_logger().error(text)
        elif state == "planning":  # on the goal-to-command path: no stdout + /rosout cost
            self.get_logger().debug(text)
        else:
            self.get_logger().info(text)
        self._publish_status()

    def _publish_status(self) -> None:
        """One /diagnostics message: the verdicts given since the last (one status each), then the
        current status; one summary log line for preempted goals."""
        with self.status_lock:
            verdicts, self.verdicts = self.verdicts, []
            self.diag_pub.publish(messages.diagnostics(dict(self.state.status), self.get_clock().now().to_msg(),
                                                       verdicts))
        preempted = [v for v in verdicts if v["state"] == "preempted"]
        if preempted:
            ids = preempted[0]["goal_id"] + (f" ... {preempted[-1]['goal_id']}" if len(preempted) > 1 else "")
            self.get_logger().info(f"preempted {len(preempted)} goal(s) ({ids}) by newer ones, the last by "
                                   f"{preempted[-1]['preempted_by']}")

    def close(self) -> None:
        """Stop the worker thread and the planning process."""
        self.slot.close()
        self.fleet_planning.close()


def _coordinates(prefix: str, points: Sequence[tuple[float, float]] | np.ndarray) -> dict[str, str]:
    """``{prefix}_x`` and ``{prefix}_y``: the points' coordinates, comma-separated (one per robot)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    return {f"{prefix}_x": ",".join(f"{v:.9g}" for v in pts[:, 0]),
            f"{prefix}_y": ",".join(f"{v:.9g}" for v in pts[:, 1])}


def rclpy_ok(node: Node) -> bool:
    """True while the node's context is alive."""
    return node.context.ok()


def main(args: list[str] | None = None) -> int:
    """Run the planner node until Ctrl-C or SIGTERM, on the EventsExecutor: lower goal-to-command
    latency (published p99 3.8-7.8 against 5.3-14.4 ms) at two thirds of the CPU (benchmarks.md)."""
    return run_node(Planner, args, executor="events")


if __name__ == "__main__":
    raise SystemExit(main())

"""The closed loop without ROS: simulator, camera detector, tracker bridge and planner of one stack, on a virtual clock.

``ClosedLoop(rig)`` plays what the nodes do, through the same core code, stepped from one
instant at which something happens to the next as fast as the CPU allows (no DDS, no threads):

* the simulator: ``sim_core.SimCore`` (exact arcs, coil lag, the true q/m drawn by
  ``sim_core.true_charge_to_mass``, disturbances, an arena) stepped by
  ``sim_core.advance_with_camera`` (the camera of ``core.camera``: detections with noise,
  latency and dropouts, or rendered frames); without a camera the exact poses go to the planner
  at each tick (``publish_rate`` ticks of ``real_time_factor / publish_rate`` sim seconds) and at
  each field event;
* a rendered camera (``camera_image_rate`` > 0, e.g. config/camera_sim.yaml) and the camera
  detector: each exposure's scene is drawn by ``render.simulator_renderer`` (``camera.render_scene``:
  smear, noise, specks, the renderer warmed up as the node does) and its blobs found and mapped
  to the map by ``blob_detector.detect_in_map`` (the detector's settings and its view from
  ``calibration_file`` or the shared ``camera_*`` parameters); the detections reach the tracker
  bridge at the frame's release (exposure + ``camera_latency``), as a detections camera's do;
* the tracker bridge (with a camera): ``tracking.Tracker`` through ``tracking.track_frame`` and
  ``tracking.published_estimate`` on each frame at its release, the applied field from the
  simulator's events (``coil.LaggedField``);
* the planner: ``execution.plan_on_clock`` (lag compensation, ``min_dwell``, the placement on the
  clock, the /field queue's depth), ``execution_check.check_execution`` (arrival, deviation
  replans), the q/m estimate (``charge_to_mass_estimate``) and ``pose_watch``.

What differs from the live stack is timing only (docs/campaigns.md#agreement-with-the-live-stack):
here a message is handled at the instant it is published (the live nodes get it after a DDS
delivery and, for the tracker bridge, stamp it with a /clock that lags by up to a tick), and
planning takes no sim time (live, the sim clock runs on meanwhile: a plan from rest starts later,
along the same path).  Rendering and detecting a frame take no sim time either: live, the
detections reach the tracker bridge after the frame's release plus the detector's processing
(a few ms of wall time, more sim time at a real-time factor > 1), and a detector that falls
behind drops frames (its latest-wins slot), as a simulator whose rendering falls behind skips
them; here every frame is rendered, detected and tracked.  ROS-free.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera, Frame, render_scene, warm_up
from .charge_to_mass_estimate import ChargeToMassEstimate
from .coil import LaggedField
from .execution import (
    ActivePlan,
    PlannerState,
    PlanningError,
    Request,
    keep_after_failed_replan,
    note_applied,
    plan_on_clock,
    plan_request,
    within_queue,
)
from .execution_check import check_execution
from .pose_watch import PoseWatch
from .rig_settings import Rig
from .sim_core import FieldEvent, SimCore, advance_with_camera, true_charge_to_mass
from .tracking import Tracker, published_estimate, track_frame
from .units import NS_PER_S, FloatArray, to_ns

#: The depth of the /field queue a plan must fit (``nodes/qos.FIELD_DEPTH``; a test checks they agree).
FIELD_DEPTH = 1000


@dataclass
class Outcome:
    """One goal's end: the planner's verdict and what it reported, and the true final error
    (the simulator's state once the robots are at rest past the plan's end)."""

    verdict: str  # arrived | failed | timeout
    reason: str = ""
    final_error: float = math.nan  # [m] true, the worst addressed robot
    final_errors: list[float] = field(default_factory=list)  # [m] true, each addressed robot
    reported_error: float = math.nan  # [m] the planner's, from its measured poses
    T: float = math.nan  # [s] the last plan's duration
    replans: int = 0
    planning_ms: float = 0.0  # [ms wall] every plan of the goal together (machine-dependent)
    sim_time: float = 0.0  # [s sim] from the goal to the verdict
    t_end: float = math.nan  # [s sim] the last plan's end
    goal_stamp_ns: int = 0  # when the goal was given [ns sim]


class FramePipeline:
    """The rendered camera's frames to detections: the simulator's renderer (warmed up as the node
    does at start-up) and the camera detector's blobs → map, the nodes' core code."""

    def __init__(self, rig: Rig) -> None:
        assert rig.pixels is not None  # (a rendered camera only)
        self.pixels = rig.pixels
        self.exposure = float(rig.simulator["camera_exposure"])
        self.renderer = rig.renderer()
        warm_up(self.renderer, rig.fleet.initial, rig.fleet.radius, self.exposure)
        self.frames = 0

    def detect(self, frame: Frame, radius: FloatArray) -> FloatArray:
        """The detections (M, 2) [m] of ``frame``: its scene rendered (robots of turning ``radius``)
        and the frame's blobs mapped through the detector's view."""
        from .blob_detector import detect_in_map

        assert frame.scene is not None  # (rendered frames carry their scene)
        pixels = render_scene(self.renderer, frame.scene, radius, self.exposure)
        self.frames += 1
        return detect_in_map(pixels, self.pixels.detector, self.pixels.detector_view)[1]


class ClosedLoop:
    """One stack's closed loop (``Rig``) from its configured initial states; ``run_goal`` gives it
    goals one after another, as a client of the live stack does."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        fleet, s = rig.fleet, rig.simulator
        self.fleet = fleet
        self.true_charge_to_mass = true_charge_to_mass(fleet.charge_to_mass, s["charge_to_mass_error"],
                                                       s["charge_to_mass_seed"])
        self.core = SimCore(fleet.initial, fleet.radius, self.true_charge_to_mass, rig.disturbance,
                            t_ns=to_ns(s["start_time"]), max_field=s["max_field"],
                            coil_time_constant=s["coil_time_constant"], arena=rig.arena,
                            body_radius=rig.body_radius)
        model = rig.camera
        self.camera = Camera(model, self.core.t_ns) if model.enabled else None
        self.frames = FramePipeline(rig) if rig.pixels is not None else None
        self.tick_ns = max(1, int(round(s["real_time_factor"] / s["publish_rate"] * NS_PER_S)))
        self.next_tick_ns = self.core.t_ns + self.tick_ns
        self.now = self.core.t_ns
        # the tracker bridge
        self.field = LaggedField(rig.tracker_coil_time_constant)
        self.field_known_ns: int | None = None
        self.tracker: Tracker | None = None
        # the planner
        self.settings = rig.planner
        self.state = PlannerState(sent_stop=True)
        self.qm_estimate = ChargeToMassEstimate(fleet.charge_to_mass)
        self.poses_known = PoseWatch(fleet.n)
        self.solver = within_queue(plan_request, FIELD_DEPTH, self.settings.field_magnitude,
                                   self.settings.coil_time_constant)
        self.goal_seq = 0
        self.waiting: Request | None = None  # a request waiting for its robots' poses, since when [ns]
        self.waiting_since = 0
        self.outcome: Outcome | None = None  # the current goal's, once it has its verdict
        self.planning_ms = 0.0  # wall time planning the current goal [ms]
        self.last_plan: ActivePlan | None = None
        self._command([(0, 0.0)])  # the planner's start-up field-off (stop_field_on_start)

    # -- the simulator -------------------------------------------------------------------------
    def _command(self, commands: list[tuple[int, float]]) -> None:
        """The planner's /field commands, received by the simulator at once."""
        for stamp, bz in commands:
            event = self.core.command(stamp, bz)
            if event is not None:
                self._on_event(event)

    def _on_event(self, event: FieldEvent) -> None:
        """/field/applied (to the tracker bridge and the planner) and /robots/poses_at_events (to
        the planner)."""
        self.field.applied(max(0, event.stamp_ns), event.bz)
        confirmed = note_applied(self.state, event.stamp_ns, event.bz)
        measured = self.state.measured
        if confirmed is not None and measured is not None and measured[0] >= confirmed.t_end_ns \
                and not confirmed.replan_requested:  # (a pose past the planned end waited for this)
            self._check(confirmed, *measured)
        if self.field_known_ns is None:
            self.field_known_ns = event.stamp_ns
            if self.tracker is not None:
                self.tracker.field_known_ns = event.stamp_ns
        if self.camera is None:
            self._on_poses(event.stamp_ns, event.states.copy())

    def step(self) -> None:
        """On to the next instant something is published: a camera frame's release, else a tick."""
        cam = self.camera
        t = cam.next_release_ns() if cam is not None else self.next_tick_ns
        self.now = t
        for event in advance_with_camera(self.core, cam, t, self.frames is not None):
            self._on_event(event)
        if cam is None:
            self.next_tick_ns = t + self.tick_ns
            self._on_poses(t, self.core.state.copy())
        else:
            for frame in cam.release(t):
                positions = frame.positions if self.frames is None else self.frames.detect(frame, self.core.radius)
                self._on_frame(frame.stamp_ns, positions, t)
        self._check_pose_timeout()

    def run_until(self, t_ns: int) -> None:
        """Step until sim time ``t_ns``."""
        while self.now < t_ns:
            self.step()

    # -- the tracker bridge --------------------------------------------------------------------
    def _on_frame(self, stamp_ns: int, positions: FloatArray, now: int) -> None:
        """/camera/detections (stamped at the exposure) taken by the tracker bridge ``now``."""
        if self.tracker is None:
            assert self.rig.tracker is not None  # (a camera comes with the tracker bridge: ``rig_from_blocks``)
            self.tracker = Tracker(self.fleet.initial, self.fleet.radius, self.fleet.charge_to_mass, self.field,
                                   stamp_ns, self.rig.tracker)
            self.tracker.field_known_ns = self.field_known_ns
        lost = track_frame(self.tracker, self.field, stamp_ns, positions)
        if lost is None:
            return
        t = max(now, stamp_ns)
        x, _, qm = published_estimate(self.tracker, t, lost)
        p = self.settings
        self.qm_estimate.offer(qm, self.now, p.charge_to_mass_estimate_band, self.fleet.names)
        self._on_poses(t, x[:, :3].copy())

    # -- the planner ---------------------------------------------------------------------------
    def _on_poses(self, t: int, states: FloatArray) -> None:
        self.poses_known.seen(t, states)
        measured = self.state.measured
        if measured is not None and t < measured[0]:
            return
        self.state.measured = (t, states)
        if self.waiting is not None:
            self._try_waiting()
        plan = self.state.plan
        if plan is None or plan.replan_requested or self.poses_known.unknown(plan.request.robots):
            return
        self._check(plan, t, states)

    def _check(self, plan: ActivePlan, t: int, states: FloatArray) -> None:
        """The planner node's ``_check_execution``: a replan, or the goal's verdict."""
        if self.poses_known.unknown(plan.request.robots):
            return
        verdict = check_execution(plan, t, states, self.state, self.fleet.radius, self.settings)
        if verdict is None:
            return
        if verdict.action == "replan":
            plan.replan_requested = True
            self._plan(dataclasses.replace(plan.request, replans=plan.request.replans + 1))
        elif self.state.end_plan(plan):
            fields = verdict.fields
            self._finish(verdict.action, verdict.reason, plan, float(fields.get("final_error", "nan")))

    def _check_pose_timeout(self) -> None:
        plan = self.state.plan
        if plan is None or plan.replan_requested:
            return
        reason = self.poses_known.overdue(plan.request.robots, plan.t_end_ns, self.now,
                                          self.settings.pose_timeout, self.fleet.names)
        if reason is not None and self.state.end_plan(plan):
            self._finish("failed", reason, plan)

    def _try_waiting(self) -> None:
        """A request waiting for its robots' poses (none yet, or a lost track): planned once known,
        failed after ``pose_timeout``."""
        req = self.waiting
        assert req is not None
        measured = self.state.measured
        robots = range(self.fleet.n) if req.kind == "fleet" else req.robots
        if measured is not None and all(np.all(np.isfinite(measured[1][r])) for r in robots):
            self.waiting = None
            self._plan(req)
        elif (self.now - self.waiting_since) / NS_PER_S > self.settings.pose_timeout:
            self.waiting = None
            self._finish("failed", "no known pose to plan from (pose_timeout)", None)

    def charge_to_mass(self) -> FloatArray:
        """The q/m to plan with (the planner node's ``charge_to_mass``)."""
        p = self.settings
        if not p.use_charge_to_mass_estimate:
            return self.fleet.charge_to_mass
        return self.qm_estimate.current(self.now, p.charge_to_mass_estimate_band,
                                        p.charge_to_mass_estimate_timeout)

    def _plan(self, req: Request) -> None:
        """The planner's worker on ``req``, at once: planning takes no sim time here."""
        measured = self.state.measured
        robots = range(self.fleet.n) if req.kind == "fleet" else req.robots
        if measured is None or not all(np.all(np.isfinite(measured[1][r])) for r in robots):
            if self.waiting is None:
                self.waiting, self.waiting_since = req, self.now
            return
        wall0 = time.perf_counter()
        try:
            plan = plan_on_clock(req, self.state, self.settings, self.fleet.radius, self.charge_to_mass(),
                                 lambda: self.now, lambda: False, req.generation, wall0, FIELD_DEPTH, self._command,
                                 self.solver)
        except PlanningError as exc:
            self.planning_ms += (time.perf_counter() - wall0) * 1e3
            if keep_after_failed_replan(self.state, req, self.now, self.settings.limits.workspace) is not None:
                return  # (the executing plan runs on, as in the planner node)
            if self.state.plan is not None:  # (the node's _failed: nobody watches its commands, field off)
                self._command([(0, 0.0)])
            self.state.plan = None
            self._finish("failed", str(exc), None, req=req)
            return
        self.planning_ms += (time.perf_counter() - wall0) * 1e3
        assert plan is not None  # never superseded nor cancelled here
        self.last_plan = plan

    def _finish(self, verdict: str, reason: str, plan: ActivePlan | None, reported: float = math.nan,
                req: Request | None = None) -> None:
        plan = plan or self.last_plan
        r = plan.result if plan is not None else None
        request = req or (plan.request if plan is not None else None)
        self.outcome = Outcome(verdict, reason, reported_error=reported,
                               T=float(r.T) if r is not None else math.nan,
                               replans=request.replans if request is not None else 0,
                               t_end=plan.t_end_ns / NS_PER_S if plan is not None else math.nan)

    # -- goals ---------------------------------------------------------------------------------
    def run_goal(self, targets: Sequence[tuple[float, float]], timeout: float = 300.0, rest: float = 0.5) -> Outcome:
        """Give a goal now (one target: robot 1's goal; one per robot: a fleet goal) and step until
        its verdict (``timeout`` [s sim]: "timeout"), then until ``rest`` [s] past the last plan's
        end; the outcome with the true final error."""
        self.goal_seq += 1
        pts = [(float(x), float(y)) for x, y in targets]
        if len(pts) == 1:
            req = Request("goal", (0,), pts[0], f"goal-{self.goal_seq}", generation=self.state.generation,
                          seq=self.goal_seq)
        else:
            req = Request("fleet", tuple(range(self.fleet.n)), None, f"goal-{self.goal_seq}", targets=tuple(pts),
                          generation=self.state.generation, seq=self.goal_seq)
        self.outcome, self.last_plan, self.planning_ms, self.waiting = None, None, 0.0, None
        t0 = self.now
        deadline = t0 + to_ns(timeout)
        self._plan(req)
        while self.outcome is None and self.now < deadline:
            self.step()
        out = self.outcome or Outcome("timeout", f"no verdict in {timeout:g} s (sim)")
        if self.outcome is None:
            plan = self.state.stop("cancelled", "timeout")
            if plan is not None:
                out.T, out.replans = float(plan.result.T) if plan.result else math.nan, plan.request.replans
            self._command([(0, 0.0)])
        out.sim_time = (self.now - t0) / NS_PER_S
        out.planning_ms = self.planning_ms
        out.goal_stamp_ns = t0
        end = out.t_end if math.isfinite(out.t_end) else self.now / NS_PER_S
        self.run_until(max(self.now, to_ns(end + rest)))
        truth = self.core.state[list(req.robots), :2]
        errs = np.hypot(*(truth - np.asarray(pts)).T)
        out.final_errors = [float(e) for e in errs]
        out.final_error = float(errs.max())
        return out

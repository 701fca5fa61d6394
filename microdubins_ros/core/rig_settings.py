"""A stack config's parameters as the closed-loop runner reads them, without ROS.

The runner (``core.closed_loop``) plays the simulator, the camera detector (on rendered frames),
the tracker bridge and the planner of one stack config.  Their parameters are declared by the
nodes' dataclasses (``nodes/``, which import rclpy); this module holds the subset the runner
models, with the same names, defaults and ranges (``test/test_closed_loop_ros.py`` checks them
against the nodes' declarations), and reads them from a config's ROS blocks as the nodes do:
``/**`` first, then the node's own block.
``Rig`` is the result; ``ValueError`` names a bad value.  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .arena import Arena, read_arena
from .camera import CameraModel, simulator_camera
from .camera_model import PlaneCamera, markers_from_flat
from .fleet import Fleet
from .planning import Limits
from .render import Renderer, RenderSettings, simulator_renderer
from .sim_core import Disturbance
from .tracking import TrackerSettings
from .units import FloatArray

if TYPE_CHECKING:  # (the blob detector imports OpenCV: only a rendered camera needs it)
    from .blob_detector import DetectorSettings

#: name: (default, lo, hi) of each simulator parameter the runner models (None: no range).
SIMULATOR: dict[str, tuple[Any, float | None, float | None]] = {
    "publish_rate": (50.0, 0.1, 1000.0),
    "real_time_factor": (1.0, 0.001, 1000.0),
    "start_time": (1.0, 0.0, 1e9),
    "max_field": (1e3, 1e-12, 1e12),
    "disturbance_turn_rate_std": (0.0, 0.0, 100.0),
    "disturbance_position_std": (0.0, 0.0, 100.0),
    "disturbance_seed": (0, 0, 2**31 - 1),
    "coil_time_constant": (0.0, 0.0, 10.0),
    "charge_to_mass_error": (0.0, 0.0, 1.0),
    "charge_to_mass_seed": (0, 0, 2**31 - 1),
    "camera_rate": (0.0, 0.0, 1000.0),
    "camera_latency": (0.0, 0.0, 10.0),
    "camera_position_std": (0.0, 0.0, 100.0),
    "camera_dropout": (0.0, 0.0, 1.0),
    "camera_seed": (0, 0, 2**31 - 1),
    "camera_image_rate": (0.0, 0.0, 1000.0),
    "camera_exposure": (0.0, 0.0, 1.0),
    "camera_pixel_noise": (0.0, 0.0, 255.0),
    "camera_specks": (0, 0, 10000),
    "camera_illumination": (RenderSettings.illumination, 0.0, 0.99),
    "camera_markers": (None, None, None),
}
#: The camera view shared under ``/**`` by the simulator (rendering) and the camera detector (pixel → map).
CAMERA_VIEW: dict[str, tuple[Any, float | None, float | None]] = {
    "camera_image_width": (640, 1, 16384),
    "camera_image_height": (480, 1, 16384),
    "camera_pixels_per_metre": (40.0, 1e-6, 1e9),
    "camera_view_center": ([0.0, 0.0], None, None),
    "camera_rotation": (0.0, -1e3, 1e3),
    "camera_homography": (None, None, None),
}
SIMULATOR |= CAMERA_VIEW
PLANNER: dict[str, tuple[Any, float | None, float | None]] = {
    "field_magnitude": (1.0, 1e-12, 1e6),
    "p": (0, 0, 64),
    "goal_tolerance": (1e-3, 0.0, 1e6),
    "command_lead_time": (0.3, 0.0, 1e3),
    "fleet_time_limit": (2.0, 0.1, 3600.0),
    "closed_loop": (True, None, None),
    "replan_threshold": (0.02, 0.0, 1e6),
    "replan_min_remaining": (0.5, 0.0, 1e6),
    "max_replans": (10, 0, 10_000),
    "min_dwell": (0.0, 0.0, 3600.0),
    "min_distance": (0.0, 0.0, 1e6),
    "max_segments": (0, 0, 1_000_000),
    "turnable_end": (True, None, None),
    "coil_time_constant": (0.0, 0.0, 10.0),
    "use_charge_to_mass_estimate": (True, None, None),
    "charge_to_mass_estimate_band": (5.0, 1.0, 1e6),
    "charge_to_mass_estimate_timeout": (10.0, 0.0, 1e6),
    "pose_timeout": (5.0, 0.0, 3600.0),
}
TRACKER: dict[str, tuple[Any, float | None, float | None]] = {
    "coil_time_constant": (0.0, 0.0, 10.0),
    "detection_std": (0.01, 1e-6, 100.0),
    "gate": (5.0, 1.0, 100.0),
    "initial_position_std": (0.25, 1e-6, 1e3),
    "initial_heading_std": (math.pi, 1e-6, 10.0),
    "charge_to_mass_std": (0.1, 0.0, 1.0),
    "position_process_std": (0.002, 0.0, 10.0),
    "heading_process_std": (0.01, 0.0, 10.0),
    "charge_to_mass_process_std": (0.001, 0.0, 1.0),
    "acquire_turn": (0.5, 0.01, 100.0),
    "track_timeout": (0.5, 1e-3, 3600.0),
    "reacquire_frames": (3, 1, 1000),
    "reacquire_ratio": (2.0, 1.0, 1e6),
}
CAMERA_DETECTOR: dict[str, tuple[Any, float | None, float | None]] = {
    "calibration_file": ("", None, None),
    "threshold": ("adaptive", None, None),
    "threshold_value": (128.0, 0.0, 255.0),
    "adaptive_block": (0, 0, 4095),
    "adaptive_offset": (20.0, 0.0, 255.0),
    "polarity": ("dark", None, None),
    "opening": (1, 0, 50),
    "expected_area": (0.0, 0.0, 1e8),
    "min_area": (0.5, 0.0, 100.0),
    "max_area": (1.6, 0.0, 100.0),
    "min_circularity": (0.6, 0.0, 1.0),
    "split_touching": (True, None, None),
    "margin": (2, 0, 50),
    "reject_border": (True, None, None),
    **CAMERA_VIEW,
}
#: The shared ``/**`` parameters: the robots, their bodies, the arena, the planner's workspace.
SHARED = ("robot_names", "robot_x", "robot_y", "robot_yaw", "robot_alpha", "robot_radius",
          "robot_charge_to_mass", "robot_body_radius", "arena_file", "workspace")
#: Every node's block the runner reads, with its table.
TABLES = {"simulator": SIMULATOR, "planner": PLANNER, "tracker_bridge": TRACKER, "camera_detector": CAMERA_DETECTOR}


def checked(node: str, name: str, value: Any) -> Any:
    """``value`` of ``node``'s parameter ``name`` converted to the default's type; ValueError
    (one line naming it) for a wrong type or a value outside the node's range."""
    default, lo, hi = TABLES[node][name]
    where = f"{node}.{name}"
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string, got {value!r}")
        return value
    if default is None or isinstance(default, list):
        return _numbers(where, value, default is None)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where} must be a number, got {value!r}")
    if isinstance(default, int) and (not isinstance(value, int) and not float(value).is_integer()):
        raise ValueError(f"{where} must be a whole number, got {value!r}")
    v: float | int = int(value) if isinstance(default, int) else float(value)
    if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f"{where} = {value!r} is out of range [{lo:g}, {hi:g}]")
    return v


def _numbers(where: str, value: Any, optional: bool) -> list[float] | None:
    """A list parameter's value: finite numbers (``optional``: None or [] for unset)."""
    if value is None and optional:
        return None
    ok = isinstance(value, (list, tuple)) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise ValueError(f"{where} must be a list of numbers, got {value!r}")
    return [float(v) for v in value] if value or not optional else None


def node_values(node: str, shared: Mapping[str, Any], own: Mapping[str, Any]) -> dict[str, Any]:
    """The values ``node`` runs with: its table's defaults, then ``/**``, then its own block
    (names the runner does not model are left out: they change nothing it simulates)."""
    table = TABLES[node]
    out = {k: v[0] for k, v in table.items()}
    for block in (shared, own):
        for k, v in block.items():
            if k in table:
                out[k] = checked(node, k, v)
    return out


@dataclass(frozen=True)
class PlannerSettings:
    """The planner's parameter values (``core.execution.PlanSettings`` and the execution check's)."""

    values: dict[str, Any]
    limits: Limits
    clearance_radius: FloatArray | float

    def __getattr__(self, name: str) -> Any:
        try:
            return self.values[name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def switch_budget(self) -> int | str:
        """p for the core planners: the number, or "auto" for 0."""
        p = int(self.values["p"])
        return p if p > 0 else "auto"


@dataclass(frozen=True, eq=False)
class Pixels:
    """The rendered camera (``simulator.camera_image_rate`` > 0) and the camera detector on its frames:
    the simulator's view it renders through, each robot's disc in the frames [m], the detector's
    pixel → map view (``calibration_file`` or its own ``camera_*`` parameters) and its settings."""

    view: PlaneCamera
    body_radius: FloatArray
    detector_view: PlaneCamera
    detector: DetectorSettings


@dataclass(frozen=True)
class Rig:
    """Everything the runner needs from one stack config."""

    fleet: Fleet
    simulator: dict[str, Any]
    planner: PlannerSettings
    tracker: TrackerSettings | None  # None: no tracker bridge (the planner sees exact poses)
    tracker_coil_time_constant: float = 0.0
    body_radius: FloatArray = field(default_factory=lambda: np.zeros(0))  # contact discs [m]
    arena: Arena | None = None
    pixels: Pixels | None = None  # a rendered camera and the camera detector (else detections or none)

    @property
    def camera(self) -> CameraModel:
        """The simulator's camera, detections or rendered frames (rate 0: none)."""
        s = self.simulator
        return simulator_camera(s["camera_rate"], s["camera_image_rate"], s["camera_latency"],
                                s["camera_position_std"], s["camera_dropout"], s["camera_seed"])

    def renderer(self) -> Renderer:
        """A new renderer of the simulator's rendered camera (its generator at the start)."""
        assert self.pixels is not None  # (a rendered camera only)
        s = self.simulator
        return simulator_renderer(self.pixels.view, self.pixels.body_radius, s["camera_illumination"],
                                  s["camera_pixel_noise"], s["camera_specks"], s["camera_seed"],
                                  s["camera_markers"] or [])

    @property
    def disturbance(self) -> Disturbance:
        s = self.simulator
        return Disturbance(s["disturbance_turn_rate_std"], s["disturbance_position_std"], s["disturbance_seed"])


def _fleet(shared: Mapping[str, Any]) -> Fleet:
    d: dict[str, Any] = {"robot_names": ["robot1"], "robot_x": [0.0], "robot_y": [0.0], "robot_yaw": [-0.5 * math.pi],
         "robot_radius": [1.0], "robot_charge_to_mass": [1.0]} | {k: v for k, v in shared.items() if k in SHARED}
    try:
        return Fleet.from_columns(d["robot_names"], d["robot_x"], d["robot_y"], d["robot_yaw"], d["robot_radius"],
                                  d["robot_charge_to_mass"], d.get("robot_alpha"))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"robots: {exc}") from None


def _bodies(values: Any, n: int) -> FloatArray | None:
    if not values:
        return None
    b = np.asarray(values, dtype=float).ravel()
    b = np.full(n, float(b[0])) if b.size == 1 else b
    if b.size != n or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise ValueError(f"robot_body_radius must be one value > 0 or one per robot, got {values!r}")
    return b


def _camera_bodies(values: Any, fleet: Fleet) -> FloatArray:
    """Each robot's disc as the camera sees it [m]: ``robot_body_radius``, else 0.1 R (``BodyParameters``)."""
    bodies = _bodies(values, fleet.n)
    return 0.1 * np.asarray(fleet.radius, dtype=float) if bodies is None else bodies


def _view(values: Mapping[str, Any]) -> PlaneCamera:
    """A node's camera view of its ``camera_*`` parameters (``CameraViewParameters.plane_camera``)."""
    return PlaneCamera.from_parameters(values["camera_image_width"], values["camera_image_height"],
                                       values["camera_pixels_per_metre"], values["camera_view_center"],
                                       values["camera_rotation"], values["camera_homography"] or ())


def _pixels(shared: Mapping[str, Any], own: Mapping[str, Mapping[str, Any]], sim: Mapping[str, Any],
            fleet: Fleet) -> Pixels:
    """The rendered camera and the detector, as the simulator and the camera detector build them."""
    from .blob_detector import detector_settings
    from .calibration import detector_camera

    values = node_values("camera_detector", shared, own["camera_detector"])
    body, seen = (_camera_bodies({**shared, **own[n]}.get("robot_body_radius"), fleet)
                  for n in ("simulator", "camera_detector"))
    try:
        view, _ = detector_camera(values["calibration_file"], values["camera_image_width"],
                                  values["camera_image_height"], lambda: _view(values))
        settings = detector_settings(view, float(np.median(seen)), values)
    except ValueError as exc:
        raise ValueError(f"camera_detector: {exc}") from None
    try:
        markers_from_flat(sim["camera_markers"] or [])
        return Pixels(_view(sim), body, view, settings)
    except ValueError as exc:
        raise ValueError(f"simulator: {exc}") from None


def rig_from_blocks(blocks: Mapping[str, Mapping[str, Any]], tracker_enabled: bool,
                    detector_enabled: bool = False) -> Rig:
    """The ``Rig`` of a config's parameter blocks (``{"/**": {...}, "simulator": {...}, ...}``:
    each the ``ros__parameters`` mapping); ``tracker_enabled``: the tracker bridge runs (its
    estimate is what the planner sees), ``detector_enabled``: the camera detector runs (on the
    rendered frames).  ValueError naming what the runner cannot model."""
    shared = dict(blocks.get("/**", {}))
    own = {n: {**blocks.get(n, {}), **blocks.get(f"/{n}", {})} for n in TABLES}
    fleet = _fleet({**shared, **own["planner"]})
    sim = node_values("simulator", shared, own["simulator"])
    plan = node_values("planner", shared, own["planner"])
    simulator_camera(sim["camera_rate"], sim["camera_image_rate"], 0.0, 0.0, 0.0, 0)  # (not both)
    rendered = sim["camera_image_rate"] > 0.0
    camera = rendered or sim["camera_rate"] > 0.0
    if rendered and not detector_enabled:
        raise ValueError("the simulator renders frames (camera_image_rate > 0) but the camera detector is not "
                         "enabled: nothing turns them into detections")
    if camera and not tracker_enabled:
        raise ValueError("the simulator's camera is on (camera_rate or camera_image_rate > 0) but the tracker "
                         "bridge is not enabled: the planner would get no poses")
    pixels = _pixels(shared, own, sim, fleet) if rendered else None
    arena_file = {**shared, **own["planner"]}.get("arena_file") or ""
    arena = read_arena(arena_file) if arena_file else None
    body = _bodies({**shared, **own["planner"]}.get("robot_body_radius"), fleet.n)
    workspace = {**shared, **own["planner"]}.get("workspace")
    if workspace is not None and (not isinstance(workspace, (list, tuple)) or len(workspace) != 4):
        raise ValueError(f"planner.workspace must be [x_min, y_min, x_max, y_max], got {workspace!r}")
    limits = Limits(plan["min_dwell"], plan["max_segments"] or None,
                    None if workspace is None else tuple(float(v) for v in workspace),  # type: ignore[arg-type]
                    plan["min_distance"], None if arena is None or arena.is_empty else arena, plan["turnable_end"])
    planner = PlannerSettings(plan, limits, 0.0 if body is None else body)
    tracker = None
    tau_bridge = 0.0
    if camera:
        t = node_values("tracker_bridge", shared, own["tracker_bridge"])
        tau_bridge = t["coil_time_constant"]
        tracker = TrackerSettings(position_std=t["detection_std"], gate=t["gate"],
                                  initial_position_std=t["initial_position_std"],
                                  initial_heading_std=t["initial_heading_std"],
                                  charge_to_mass_std=t["charge_to_mass_std"],
                                  position_process_std=t["position_process_std"],
                                  heading_process_std=t["heading_process_std"],
                                  charge_to_mass_process_std=t["charge_to_mass_process_std"],
                                  acquire_turn=t["acquire_turn"], track_timeout=t["track_timeout"],
                                  reacquire_frames=t["reacquire_frames"], reacquire_ratio=t["reacquire_ratio"])
    return Rig(fleet, sim, planner, tracker, tau_bridge, np.zeros(fleet.n) if body is None else body,
               None if arena is None or arena.is_empty else arena, pixels)

"""A stack config's parameters as the closed-loop runner reads them, without ROS.

The runner (``core.closed_loop``) plays the simulator, the tracker bridge and the planner of one
stack config.  Their parameters are declared by the nodes' dataclasses (``nodes/``, which import
rclpy); this module holds the subset the runner models, with the same names, defaults and
ranges (``test/test_closed_loop_ros.py`` checks them against the nodes' declarations), and reads
them from a config's ROS blocks as the nodes do: ``/**`` first, then the node's own block.
``Rig`` is the result; ``ValueError`` names a bad value.  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .arena import Arena, read_arena
from .camera import CameraModel
from .fleet import Fleet
from .planning import Limits
from .sim_core import Disturbance
from .tracking import TrackerSettings
from .units import FloatArray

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
}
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
#: The shared ``/**`` parameters: the robots, their bodies, the arena, the planner's workspace.
SHARED = ("robot_names", "robot_x", "robot_y", "robot_yaw", "robot_alpha", "robot_radius",
          "robot_charge_to_mass", "robot_body_radius", "arena_file", "workspace")
#: Every node's block the runner reads, with its table.
TABLES = {"simulator": SIMULATOR, "planner": PLANNER, "tracker_bridge": TRACKER}


def checked(node: str, name: str, value: Any) -> Any:
    """``value`` of ``node``'s parameter ``name`` converted to the default's type; ValueError
    (one line naming it) for a wrong type or a value outside the node's range."""
    default, lo, hi = TABLES[node][name]
    where = f"{node}.{name}"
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

    @property
    def camera(self) -> CameraModel:
        """The simulator's detections camera (rate 0: none)."""
        s = self.simulator
        return CameraModel(s["camera_rate"], s["camera_latency"], s["camera_position_std"], s["camera_dropout"],
                           s["camera_seed"])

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


def rig_from_blocks(blocks: Mapping[str, Mapping[str, Any]], tracker_enabled: bool) -> Rig:
    """The ``Rig`` of a config's parameter blocks (``{"/**": {...}, "simulator": {...}, ...}``:
    each the ``ros__parameters`` mapping); ``tracker_enabled``: the tracker bridge runs (its
    estimate is what the planner sees).  ValueError naming what the runner cannot model."""
    shared = dict(blocks.get("/**", {}))
    own = {n: {**blocks.get(n, {}), **blocks.get(f"/{n}", {})} for n in TABLES}
    fleet = _fleet({**shared, **own["planner"]})
    sim = node_values("simulator", shared, own["simulator"])
    plan = node_values("planner", shared, own["planner"])
    if sim["camera_image_rate"] > 0.0:
        raise ValueError("simulator.camera_image_rate > 0 (rendered frames): the runner models the detections "
                         "camera (camera_rate) only")
    camera = sim["camera_rate"] > 0.0
    if camera and not tracker_enabled:
        raise ValueError("the simulator's camera is on (camera_rate > 0) but the tracker bridge is not enabled: "
                         "the planner would get no poses")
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
               None if arena is None or arena.is_empty else arena)

"""ROS parameters declared from one frozen dataclass per node: name, default, description, range.

Each field is made with :func:`param`; :func:`declare_parameters` declares every field on the
node with a ``ParameterDescriptor`` (description, range, ``read_only``) and returns the
dataclass filled with the values the node was given.  The reference tables in
docs/ros-interface.md are checked against these declarations by a test.

A field is either **live** (``param(..., live=True)``: a set takes effect while the node runs)
or read-only (the default: read once at start-up; ROS refuses a set, and the descriptor's
``additional_constraints`` says why).  :func:`watch_parameters` validates each set of live
parameters (range by ROS, then the node's own check: a bad value is refused with the reason,
the node keeps running) and hands the node the new dataclass once ROS has stored the values.

Every value, at start-up and on each set, is also held to :func:`check_value`: a frame id or
topic name (``frame_id``, ``*_frame_id``, ``*_topic``) is not empty, a string has at most
``MAX_STRING`` characters and an array at most ``MAX_ARRAY`` entries; an empty list in a params
file (``robot_x: []``, which ROS reads as "not set") is refused with one line.
"""
from __future__ import annotations

import array
import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.arena import Arena, read_arena
from ..core.camera_model import PlaneCamera
from ..core.fleet import Fleet
from ..core.units import FloatArray


class _Dataclass(Protocol):
    """Any dataclass (what typeshed's DataclassInstance checks for)."""
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]


T = TypeVar("T", bound=_Dataclass)   # a node's parameter dataclass
#: Declared type of a parameter whose default is None (unset unless given).
ARRAY_TYPES = {"double[]": Parameter.Type.DOUBLE_ARRAY, "string[]": Parameter.Type.STRING_ARRAY}


#: Longest string parameter [characters] (a path, a regex, a line format) and longest array [entries].
MAX_STRING = 4096
MAX_ARRAY = 10000


def must_not_be_empty(name: str) -> bool:
    """True for the parameters an empty string breaks: frame ids and topic names."""
    return name == "frame_id" or name.endswith(("_frame_id", "_topic"))


def check_value(name: str, value: Any) -> None:
    """ValueError (one line naming the parameter) for an empty frame or topic, or a value too long."""
    if isinstance(value, str):
        if len(value) > MAX_STRING:
            raise ValueError(f"parameter {name}: {len(value)} characters, at most {MAX_STRING}")
        if must_not_be_empty(name) and not value.strip():
            raise ValueError(f"parameter {name}: must not be empty")
    elif isinstance(value, (list, tuple, array.array)):
        if len(value) > MAX_ARRAY:
            raise ValueError(f"parameter {name}: {len(value)} entries, at most {MAX_ARRAY}")
        for item in value:
            if isinstance(item, str) and len(item) > MAX_STRING:
                raise ValueError(f"parameter {name}: an entry of {len(item)} characters, at most {MAX_STRING}")


def _unset(f: dataclasses.Field) -> ValueError:
    """The error for a parameter given as an empty list (ROS reads ``[]`` as no value at all)."""
    hint = ' (for none, a list of one empty string: [""])' if default_of(f) == [""] else ""
    return ValueError(f"parameter {f.name}: an empty list has no type in a ROS params file: give at least one "
                      f"value{hint}")


#: Why a read-only parameter is, unless its field says otherwise.
START_UP_ONLY = "read at start-up only; set it in the launch config (or -p NAME:=VALUE) and restart the node"


def param(default: Any, description: str, *, lo: float | None = None, hi: float | None = None,
          live: bool = False, why: str = "", unset_type: str = "") -> Any:
    """A parameter field: ``live`` if a set takes effect while the node runs, else read-only
    (the default) with ``why`` as the reason a set is refused."""
    meta = {"description": description, "range": (lo, hi), "read_only": not live, "unset_type": unset_type,
            "why": "" if live else (why or START_UP_ONLY)}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def default_of(f: dataclasses.Field) -> Any:
    """The declared default of a parameter field."""
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def descriptor(f: dataclasses.Field) -> ParameterDescriptor:
    """The ROS descriptor of a parameter field: description, range and read-only flag."""
    meta = f.metadata
    desc = ParameterDescriptor(description=meta["description"], read_only=meta["read_only"],
                               additional_constraints=f"read-only: {meta['why']}" if meta["read_only"]
                               else "live: takes effect while the node runs")
    lo, hi = meta["range"]
    default = default_of(f)
    if lo is not None and hi is not None and not isinstance(default, bool):
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return desc


def declare_parameters(node: Node, cls: type[T]) -> T:
    """Declare every field of the dataclass ``cls`` on ``node``; the filled dataclass."""
    values = {}
    for f in dataclasses.fields(cls):
        default = default_of(f)
        if default is None:
            value = node.declare_parameter(f.name, ARRAY_TYPES[f.metadata["unset_type"]], descriptor(f)).value
        else:
            value = node.declare_parameter(f.name, default, descriptor(f)).value
            if value is None:
                raise _unset(f)
        check_value(f.name, value)
        values[f.name] = value
    return cls(**values)


def _plain(value: Any) -> Any:
    """A parameter value as the dataclass holds it (arrays as lists)."""
    return list(value) if not isinstance(value, (str, bytes, bool, int, float)) else value


def watch_parameters(node: Node, current: Callable[[], T], check: Callable[[T, set[str]], None],
                     apply: Callable[[T, set[str]], None]) -> None:
    """Make the live parameters of ``node`` take effect.

    On each set, the new dataclass (``current()`` with the new values) goes to
    ``check(new, changed_names)``, which raises ValueError to refuse the whole set (the
    message is the reason the caller gets); once ROS has stored the values,
    ``apply(new, changed_names)`` runs.  ``use_sim_time`` is refused once running (``SIM_TIME``);
    other parameters the dataclass does not declare are left to whoever handles them.
    """
    def new_values(params: Sequence[Parameter]) -> tuple[T, set[str]]:
        base = current()
        names = {f.name for f in dataclasses.fields(base)}
        changes = {p.name: _plain(p.value) for p in params if p.name in names}
        return dataclasses.replace(base, **changes), set(changes)

    def on_set(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "use_sim_time" and p.value != node.get_parameter("use_sim_time").value:
                return SetParametersResult(successful=False, reason=SIM_TIME)
        try:
            for p in params:
                check_value(p.name, p.value)
            new, changed = new_values(params)
            if changed:
                check(new, changed)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def post_set(params: list[Parameter]) -> None:
        new, changed = new_values(params)
        if changed:
            apply(new, changed)
            node.get_logger().info("parameters set: " + ", ".join(
                f"{n}={getattr(new, n)!r}" for n in sorted(changed)))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


#: Why ``use_sim_time`` cannot change while a node runs.
SIM_TIME = ("use_sim_time is fixed at start-up: every stamp, command and bag time of the stack is on one "
            "clock (the simulator's /clock); change the launch config and restart the stack")

#: Why the robot parameters are read-only.
ROBOTS = ("the robots are fixed for the node's life (its topics, publishers and state are built from them, "
          "and the simulator and the planner must agree); change the launch config and restart the stack")


@dataclasses.dataclass(frozen=True)
class FleetParameters:
    """The robots, shared by the simulator and the planner (the launch file's ``/**`` block)."""

    robot_names: list[str] = param(["robot1"], "Robot names (topic namespaces), one per robot.", why=ROBOTS)
    robot_x: list[float] = param([0.0], "Initial x of each robot [m] (map frame).", why=ROBOTS)
    robot_y: list[float] = param([0.0], "Initial y of each robot [m].", why=ROBOTS)
    robot_yaw: list[float] = param([-0.5 * math.pi],
                                   "Initial REP 103 heading of each robot [rad]; alpha = yaw + pi/2.", why=ROBOTS)
    robot_alpha: list[float] | None = param(None, "Optional: initial paper angle alpha of each robot "
                                                  "[rad]; overrides robot_yaw when set.", unset_type="double[]",
                                            why=ROBOTS)
    robot_radius: list[float] = param([1.0], "Turning radius R of each robot [m], > 0 (one value = all).", why=ROBOTS)
    robot_charge_to_mass: list[float] = param([1.0], "Charge-to-mass ratio q/m of each robot [C/kg], > 0.",
                                              why=ROBOTS)

    def fleet(self) -> Fleet:
        """The validated fleet (ValueError naming the bad parameter)."""
        return Fleet.from_columns(self.robot_names, self.robot_x, self.robot_y, self.robot_yaw,
                                  self.robot_radius, self.robot_charge_to_mass, self.robot_alpha)


_CAMERA = "the camera model is built once at start-up; restart the node to change it"
_BODY = "the robots' bodies are fixed for the node's life (the camera model and the arena are built from them)"
_ARENA = "the arena is read once at start-up; restart the stack to change it (every node reads the same file)"


@dataclasses.dataclass(frozen=True)
class BodyParameters:
    """Each robot's body disc, shared under ``/**``: what the camera sees and what the arena keeps clear."""

    robot_body_radius: list[float] | None = param(None, "Optional: radius of each robot's body [m] (one value = "
                                                        "all): the disc the camera sees and the arena keeps clear "
                                                        "of obstacles; unset: 0.1 R to the camera, a point to the "
                                                        "arena.", unset_type="double[]", why=_BODY)

    def body_radius(self, fleet: Fleet) -> FloatArray:
        """Each robot's body radius as the camera sees it [m]: ``robot_body_radius``, else 0.1 R."""
        values = self._body_values(fleet)
        return 0.1 * np.asarray(fleet.radius, dtype=float) if values is None else values

    def contact_radius(self, fleet: Fleet) -> FloatArray:
        """Each robot's disc that the arena keeps clear of obstacles [m]: ``robot_body_radius``, else 0."""
        values = self._body_values(fleet)
        return np.zeros(fleet.n) if values is None else values

    def _body_values(self, fleet: Fleet) -> FloatArray | None:
        """``robot_body_radius`` for each robot (one value or one per robot), None if unset; ValueError if bad."""
        if not self.robot_body_radius:
            return None
        values = np.asarray(self.robot_body_radius, dtype=float)
        if values.size == 1:
            values = np.full(fleet.n, float(values[0]))
        if values.size != fleet.n:
            raise ValueError(f"parameter robot_body_radius has {values.size} entries for {fleet.n} robots: "
                             "give one, or one per robot")
        if not (np.all(np.isfinite(values)) and np.all(values > 0)):
            raise ValueError(f"parameter robot_body_radius must be > 0, got {values.tolist()}")
        return values


@dataclasses.dataclass(frozen=True)
class ArenaParameters(BodyParameters):
    """The arena (obstacles, a map), shared under ``/**``: the simulator enforces it, the planner
    plans around it and publishes it on /map, the visualizer draws it (``core.arena``)."""

    arena_file: str = param("", "Optional: the arena, a YAML file of obstacles and/or a Nav2 map (docs/planners.md "
                                "#arenas); empty: an open plane.", why=_ARENA)

    def arena(self) -> Arena:
        """The configured arena (empty without ``arena_file``), read once per process; ArenaError (a
        ValueError) naming the bad item."""
        return _read_arena_once(self.arena_file) if self.arena_file else Arena.empty()


@functools.lru_cache(maxsize=4)
def _read_arena_once(path: str) -> Arena:
    """``read_arena``, once per path (every plan's limits hold the arena: never a file read each)."""
    return read_arena(path)


@dataclasses.dataclass(frozen=True)
class CameraViewParameters(BodyParameters):
    """The camera looking at the robots' plane, shared under ``/**`` so that the simulator that
    renders it and the detector that reads it agree by default (``core.camera_model``)."""

    camera_image_width: int = param(640, "Image width [px].", lo=1, hi=16384, why=_CAMERA)
    camera_image_height: int = param(480, "Image height [px].", lo=1, hi=16384, why=_CAMERA)
    camera_pixels_per_metre: float = param(40.0, "Image scale of a camera looking straight down [px/m].",
                                           lo=1e-6, hi=1e9, why=_CAMERA)
    camera_view_center: list[float] = param([0.0, 0.0], "Map point [x, y] at the image centre [m].", why=_CAMERA)
    camera_rotation: float = param(0.0, "Direction of the image's u axis in the map, counter-clockwise from "
                                        "map x [rad].", lo=-1e3, hi=1e3, why=_CAMERA)
    camera_homography: list[float] | None = param(None, "Optional: a general map -> pixel homography, 9 numbers "
                                                        "row-major (a tilted camera); replaces the four above.",
                                                  unset_type="double[]", why=_CAMERA)

    def plane_camera(self) -> PlaneCamera:
        """The configured camera (ValueError naming the bad parameter)."""
        return PlaneCamera.from_parameters(self.camera_image_width, self.camera_image_height,
                                           self.camera_pixels_per_metre, self.camera_view_center,
                                           self.camera_rotation, self.camera_homography or ())

"""ROS parameters declared from one frozen dataclass per node: name, default, description, range.

Each field is made with :func:`param`; :func:`declare_parameters` declares every field on the
node with a ``ParameterDescriptor`` (description, range, ``read_only``) and returns the
dataclass filled with the values the node was given.  The reference tables in
docs/ros-interface.md are checked against these declarations by a test.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.fleet import Fleet

T = TypeVar("T")
#: Declared type of a parameter whose default is None (unset unless given).
ARRAY_TYPES = {"double[]": Parameter.Type.DOUBLE_ARRAY, "string[]": Parameter.Type.STRING_ARRAY}


def param(default: Any, description: str, *, lo: float | None = None, hi: float | None = None,
          read_only: bool = True, unset_type: str = "") -> Any:
    """A parameter field; ``read_only`` (the default) for values read only at start-up."""
    meta = {"description": description, "range": (lo, hi), "read_only": read_only, "unset_type": unset_type}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def default_of(f: dataclasses.Field) -> Any:
    """The declared default of a parameter field."""
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def descriptor(f: dataclasses.Field) -> ParameterDescriptor:
    """The ROS descriptor of a parameter field: description, range and read-only flag."""
    meta = f.metadata
    desc = ParameterDescriptor(description=meta["description"], read_only=meta["read_only"])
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
        values[f.name] = value
    return cls(**values)


@dataclasses.dataclass(frozen=True)
class FleetParameters:
    """The robots, shared by the simulator and the planner (the launch file's ``/**`` block)."""

    robot_names: list[str] = param(["robot1"], "Robot names (topic namespaces), one per robot.")
    robot_x: list[float] = param([0.0], "Initial x of each robot [m] (map frame).")
    robot_y: list[float] = param([0.0], "Initial y of each robot [m].")
    robot_yaw: list[float] = param([-0.5 * math.pi],
                                   "Initial REP 103 heading of each robot [rad]; alpha = yaw + pi/2.")
    robot_alpha: list[float] | None = param(None, "Optional: initial paper angle alpha of each robot "
                                                  "[rad]; overrides robot_yaw when set.", unset_type="double[]")
    robot_radius: list[float] = param([1.0], "Turning radius R of each robot [m], > 0 (one value = all).")
    robot_charge_to_mass: list[float] = param([1.0], "Charge-to-mass ratio q/m of each robot [C/kg], > 0.")

    def fleet(self) -> Fleet:
        """The validated fleet (ValueError naming the bad parameter)."""
        return Fleet.from_columns(self.robot_names, self.robot_x, self.robot_y, self.robot_yaw,
                                  self.robot_radius, self.robot_charge_to_mass, self.robot_alpha)

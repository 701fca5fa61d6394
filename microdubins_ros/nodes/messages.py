"""Message helpers of the nodes: message classes by type name, stamps from/to nanoseconds, the
planner's paths, commands, diagnostics."""
from __future__ import annotations

import array
import importlib
import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path as FilePath  # nav_msgs' Path is the message
from types import ModuleType
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from sensor_msgs.msg import MagneticField

from ..core.cdr import quaternion_from_yaw
from ..core.model import yaw_from_alpha
from ..core.stamps import stamp_parts
from ..core.units import NS_PER_S

STATUS_NAME = "microdubins/planner"
#: The simulator's status of a robot that touched an obstacle of the arena (``contact_diagnostics``).
CONTACT_STATUS_NAME = "microdubins/simulator/contact"
LEVELS = {"idle": DiagnosticStatus.OK, "planning": DiagnosticStatus.OK, "executing": DiagnosticStatus.OK,
          "arrived": DiagnosticStatus.OK, "cancelled": DiagnosticStatus.OK, "failed": DiagnosticStatus.ERROR,
          "aborted": DiagnosticStatus.ERROR, "preempted": DiagnosticStatus.OK}

#: Interface kinds a topic type may name (``pkg/<kind>/Name``): only these modules are imported.
TYPE_KINDS = ("msg", "srv", "action")
#: Folders an interface package must be installed in (pip, Debian's Python, a ROS install).
INSTALL_FOLDERS = ("site-packages", "dist-packages")
_SRV_PARTS = ("_Event", "_Request", "_Response")
_ACTION_PARTS = {"_FeedbackMessage": ("FeedbackMessage",),
                 "_SendGoal_Event": ("SendGoalService", "Event"),
                 "_GetResult_Event": ("GetResultService", "Event")}


class TypeNameError(ImportError):
    """A type name that is not ``pkg/msg/Type`` (or a form below), or names no message class."""


def message_class(type_name: str) -> type:
    """The Python class of a topic type, imported by name (graph and bag types: the name is checked
    before anything is imported, and only installed rosidl packages are: :func:`interface_module`);
    TypeNameError for a bad name, ImportError if not installed.

    Understands ``pkg/msg/Type``, the pre-Foxy ``pkg/Type``, service types as rosbag2 Jazzy
    records service events (``pkg/srv/Name_Event``, also ``_Request``/``_Response``: rclpy's
    ``pkg.srv.Name.Event``) and the action topic types ``pkg/action/Name_...``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(part.isidentifier() for part in parts) or parts[1] not in TYPE_KINDS:
        raise TypeNameError(f"not a pkg/msg/Type name: {type_name}")
    package, kind, name = parts
    try:
        module = interface_module(package, kind)
    except ImportError as exc:
        raise ImportError(f"message type {type_name} is not installed: {exc}") from None
    try:
        cls = _interface_class(module, kind, name)
    except (ImportError, AttributeError, ValueError):
        raise ImportError(f"message type {type_name} is not installed") from None
    if not all(hasattr(cls, attr) for attr in ("get_fields_and_field_types", "_TYPE_SUPPORT",
                                                "__slots__")):
        raise TypeNameError(f"not a message type: {type_name}")
    return cls


def _install_folders() -> set[FilePath]:
    """The sys.path entries packages may be imported from: site-packages or dist-packages
    folders, never '' or the working directory (a bag or a hostile folder may be there)."""
    cwd = FilePath.cwd().resolve()
    folders = set()
    for entry in sys.path:
        if not entry or not os.path.isabs(entry) or FilePath(entry).name not in INSTALL_FOLDERS:
            continue
        folder = FilePath(entry).resolve()
        if folder != cwd and folder.is_dir():
            folders.add(folder)
    return folders


def interface_module(package: str, kind: str) -> ModuleType:
    """``package.kind`` (e.g. ``std_msgs.msg``) of an installed rosidl interface package; it is
    located without running any of its code (``importlib.util.find_spec`` of the top-level
    package) and imported only if it lies in a site-packages folder (:func:`_install_folders`)
    with rosidl's type support library beside it. ImportError (one line) otherwise."""
    not_installed = ImportError(f"{package} is not a ROS interface package installed in "
                                f"{' or '.join(INSTALL_FOLDERS)}")
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        raise not_installed from None
    if spec is None or spec.origin is None or not spec.submodule_search_locations:
        raise not_installed       # no package (e.g. the module ``this``), or a namespace one
    folder = FilePath(spec.origin).resolve().parent
    init = folder / kind / "__init__.py"
    if folder.parent not in _install_folders() or not init.is_file() \
            or not any(folder.glob(f"{package}_s__rosidl_typesupport_c*")):
        raise not_installed
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise not_installed from None
    if FilePath(getattr(module, "__file__", "") or "").resolve() != init.resolve():
        raise not_installed       # another copy came first on sys.path
    return module


def _interface_class(module: Any, kind: str, name: str) -> Any:
    """``name`` from an interface module, a service's or action's inner message class too."""
    if not hasattr(module, name):
        if kind == "srv":
            for suffix in _SRV_PARTS:
                if name.endswith(suffix):
                    return getattr(getattr(module, name[:-len(suffix)]), suffix[1:])
        if kind == "action":
            for suffix, path in _ACTION_PARTS.items():
                if name.endswith(suffix):
                    cls = getattr(module, name[:-len(suffix)]).Impl
                    for attr in path:
                        cls = getattr(cls, attr)
                    return cls
    return getattr(module, name)


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def to_stamp(t_ns: int, msg_stamp: Any) -> Any:
    """Fill a builtin_interfaces/Time from integer nanoseconds (returns it); ValueError for a
    time beyond int32 seconds (rclpy would wrap it to a negative stamp)."""
    msg_stamp.sec, msg_stamp.nanosec = stamp_parts(t_ns)
    return msg_stamp


def field_command(stamp_ns: int, bz: float, frame_id: str = "map") -> MagneticField:
    """A /field command: Bz [T] taking effect at ``stamp_ns`` (0 = on receipt)."""
    msg = MagneticField()
    to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.magnetic_field.z = float(bz)
    return msg


def paths(t_start_ns: int, times_ns: np.ndarray, states: np.ndarray, frame_id: str) -> list[Path]:
    """One nav_msgs/Path per robot column of ``states`` (K, M, 3: x, y, α), poses stamped at ``times_ns``."""
    quat = quaternion_from_yaw(np.asarray(yaw_from_alpha(states[..., 2])))
    out = []
    for col in range(states.shape[1]):
        path = Path()
        to_stamp(t_start_ns, path.header.stamp)
        path.header.frame_id = frame_id
        for k in range(times_ns.size):
            ps = PoseStamped()
            to_stamp(int(times_ns[k]), ps.header.stamp)
            ps.header.frame_id = frame_id
            ps.pose.position.x, ps.pose.position.y = float(states[k, col, 0]), float(states[k, col, 1])
            (ps.pose.orientation.x, ps.pose.orientation.y,
             ps.pose.orientation.z, ps.pose.orientation.w) = (float(v) for v in quat[k, col])
            path.poses.append(ps)
        out.append(path)
    return out


def diagnostics(status: dict[str, str], stamp, verdicts: Sequence[dict[str, str]] = ()) -> DiagnosticArray:
    """The planner's DiagnosticArray: the final ``verdicts`` of goals that are no longer current
    (preempted, cancelled while queued), then the current status, last; each a status named
    ``STATUS_NAME``, message = state, values = its key/values."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [_status(values) for values in [*verdicts, status]]
    return msg


def _status(values: dict[str, str]) -> DiagnosticStatus:
    st = DiagnosticStatus(name=STATUS_NAME, hardware_id="planner",
                          level=LEVELS.get(values["state"], DiagnosticStatus.OK), message=values["state"])
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return st


def contact_diagnostics(contacts: Sequence[tuple[str, str, int, tuple[float, float]]], stamp) -> DiagnosticArray:
    """The simulator's DiagnosticArray of new contacts, each (robot name, obstacle, sim time [ns],
    centre (x, y) [m]): a WARN status named ``CONTACT_STATUS_NAME`` per contact, hardware_id the robot."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    for robot, obstacle, t_ns, (x, y) in contacts:
        t = f"{t_ns / 1e9:.9f}"
        st = DiagnosticStatus(name=CONTACT_STATUS_NAME, hardware_id=robot, level=DiagnosticStatus.WARN,
                              message=f"{robot} touched {obstacle} at t = {t} s")
        st.values = [KeyValue(key=k, value=v) for k, v in (("robot", robot), ("obstacle", obstacle), ("t", t),
                                                            ("x", f"{x:.9g}"), ("y", f"{y:.9g}"))]
        msg.status.append(st)
    return msg


def occupancy_grid(cells, origin: tuple[float, float], resolution: float, frame_id: str, stamp) -> OccupancyGrid:
    """A ``nav_msgs/OccupancyGrid`` of ``cells`` (int8 (rows, cols), row 0 at ``origin`` (x, y) [m],
    the lower-left corner of cell (0, 0); 0 free, 100 occupied, −1 unknown), as map_server sends it."""
    msg = OccupancyGrid()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.info.map_load_time = stamp
    msg.info.resolution = float(resolution)
    msg.info.height, msg.info.width = (int(v) for v in cells.shape)
    msg.info.origin.position.x, msg.info.origin.position.y = float(origin[0]), float(origin[1])
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", cells.astype("int8").tobytes())
    return msg

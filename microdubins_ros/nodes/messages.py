"""Message helpers of the nodes: stamps from/to nanoseconds, the planner's paths, commands, diagnostics."""
from __future__ import annotations

from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import MagneticField

from ..core.model import yaw_from_alpha
from ..core.cdr import quaternion_from_yaw
from ..core.units import NS_PER_S

STATUS_NAME = "microdubins/planner"
LEVELS = {"idle": DiagnosticStatus.OK, "planning": DiagnosticStatus.OK, "executing": DiagnosticStatus.OK,
          "arrived": DiagnosticStatus.OK, "cancelled": DiagnosticStatus.OK, "failed": DiagnosticStatus.ERROR,
          "aborted": DiagnosticStatus.ERROR}


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def to_stamp(t_ns: int, msg_stamp: Any) -> Any:
    """Fill a builtin_interfaces/Time from integer nanoseconds (returns it)."""
    msg_stamp.sec, msg_stamp.nanosec = divmod(int(t_ns), NS_PER_S)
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


def diagnostics(status: dict[str, str], stamp) -> DiagnosticArray:
    """The planner's DiagnosticArray: one status, message = state, values = ``status``."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    st = DiagnosticStatus(name=STATUS_NAME, hardware_id="planner",
                          level=LEVELS.get(status["state"], DiagnosticStatus.OK), message=status["state"])
    st.values = [KeyValue(key=k, value=str(v)) for k, v in status.items()]
    msg.status = [st]
    return msg

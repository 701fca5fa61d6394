"""Fast CDR (de)serialisation of geometry_msgs/PoseArray with numpy, and yaw/quaternion maths.

Building 10,000 ``Pose`` objects in Python costs tens of milliseconds; writing the XCDR1 bytes
straight from an (N, 7) array costs well under one.  rclpy publishes ``bytes`` as a serialized
message (``Publisher.publish``) and delivers them with ``raw=True`` subscriptions.  ROS-free.
"""
from __future__ import annotations

import struct

import numpy as np

from .units import NS_PER_S, FloatArray

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian


def quaternion_from_yaw(yaw: FloatArray) -> FloatArray:
    """(…, 4) quaternions x, y, z, w of a rotation by ``yaw`` about z (REP 103)."""
    h = 0.5 * np.asarray(yaw, dtype=float)
    z = np.zeros_like(h)
    return np.stack([z, z, np.sin(h), np.cos(h)], axis=-1)


def yaw_from_quaternion(q: FloatArray) -> FloatArray:
    """Yaw of (…, 4) quaternions x, y, z, w (any rotation; its heading about z)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _pad(n: int, align: int) -> int:
    return (-n) % align


def encode_pose_array(stamp_ns: int, frame_id: str, xy: FloatArray, yaw: FloatArray) -> bytes:
    """Serialized PoseArray (z = 0, yaw-only orientations) from positions (N, 2) and yaws (N,)."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    name = frame_id.encode() + b"\x00"
    body = struct.pack("<iII", sec, nsec, len(name)) + name
    body += b"\x00" * _pad(len(body), 4)
    n = int(len(yaw))
    body += struct.pack("<I", n)
    if n:
        body += b"\x00" * _pad(len(body), 8)
    arr = np.zeros((n, 7))
    arr[:, 0:2] = xy
    h = 0.5 * np.asarray(yaw, dtype=float)
    arr[:, 5] = np.sin(h)
    arr[:, 6] = np.cos(h)
    return _ENCAPSULATION + body + arr.tobytes()


def leading_time_ns(data: bytes) -> int:
    """The builtin_interfaces/Time a serialized message begins with (rosgraph_msgs/Clock, or any
    message whose first field is a Header), in ns; either CDR byte order."""
    order = "<" if data[1:2] == b"\x01" else ">"
    sec, nsec = struct.unpack_from(order + "iI", data, 4)
    return int(sec) * NS_PER_S + int(nsec)


def decode_pose_array(data: bytes) -> tuple[int, str, FloatArray]:
    """(stamp [ns], frame_id, poses (N, 7): x y z qx qy qz qw) from a serialized PoseArray."""
    if data[:2] != b"\x00\x01":
        raise ValueError("only little-endian CDR is supported")
    body = memoryview(data)[4:]
    sec, nsec, ln = struct.unpack_from("<iII", body, 0)
    off = 12
    frame = bytes(body[off:off + ln - 1]).decode() if ln else ""
    off += ln
    off += _pad(off, 4)
    (n,) = struct.unpack_from("<I", body, off)
    off += 4
    if n:
        off += _pad(off, 8)
    poses = np.frombuffer(body, dtype="<f8", count=7 * n, offset=off).reshape(n, 7)
    return sec * NS_PER_S + nsec, frame, poses


def encode_pose_stamped_many(stamp_ns: int, frame_id: str, xy: FloatArray, yaw: FloatArray) -> list[bytes]:
    """Serialized geometry_msgs/PoseStamped, one per robot, all with the same header."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    name = frame_id.encode() + b"\x00"
    head = struct.pack("<iII", sec, nsec, len(name)) + name
    head = _ENCAPSULATION + head + b"\x00" * _pad(len(head), 8)
    arr = np.zeros((len(yaw), 7))
    arr[:, 0:2] = xy
    h = 0.5 * np.asarray(yaw, dtype=float)
    arr[:, 5] = np.sin(h)
    arr[:, 6] = np.cos(h)
    buf = arr.tobytes()
    return [head + buf[56 * k:56 * (k + 1)] for k in range(len(yaw))]

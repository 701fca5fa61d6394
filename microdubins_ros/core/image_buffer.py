"""Image buffers as they arrive (``sensor_msgs/Image`` fields, compressed bytes) → numpy arrays.

Everything a camera or a bag can get wrong is checked before OpenCV sees the data: the
encoding, the size (zero, or absurdly large for the buffer), and that ``step``, width, height
and the buffer's length agree.  A bad frame raises ``ImageError`` with one line, so that a node
warns and skips it.  ROS-free (the fields are passed as plain values).
"""
from __future__ import annotations

from typing import Any

import numpy as np

#: encoding → (channels, bytes per channel) of the encodings the detector reads; the generic
#: OpenCV-style names some drivers publish (8UC1, 16UC1, 8UC3, 8UC4) are read as mono8, mono16,
#: bgr8 and bgra8.
ENCODINGS: dict[str, tuple[int, int]] = {"mono8": (1, 1), "mono16": (1, 2), "bgr8": (3, 1), "rgb8": (3, 1),
                                         "bgra8": (4, 1), "rgba8": (4, 1),
                                         "8UC1": (1, 1), "16UC1": (1, 2), "8UC3": (3, 1), "8UC4": (4, 1)}
#: A frame of more pixels than this (8192 × 8192) is refused.
MAX_PIXELS = 8192 * 8192


class ImageError(ValueError):
    """A frame that cannot be read: one line saying why."""


def image_array(encoding: str, width: int, height: int, step: int, data: Any, is_bigendian: bool = False,
                max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """The frame as an array (H, W) or (H, W, C), uint8 or uint16 in native byte order; a view of
    ``data`` where it can be.

    Raises:
        ImageError: an unknown encoding, a zero or absurd size, or step/size/buffer disagreeing.
    """
    if encoding not in ENCODINGS:
        raise ImageError(f"unsupported image encoding '{encoding}' (supported: {', '.join(list(ENCODINGS)[:6])})")
    channels, depth = ENCODINGS[encoding]
    width, height, step = int(width), int(height), int(step)
    if width <= 0 or height <= 0:
        raise ImageError(f"image has zero size ({width}×{height})")
    if width * height > max_pixels:
        raise ImageError(f"image {width}×{height} is larger than {max_pixels} pixels")
    row = width * channels * depth
    if step < row:
        raise ImageError(f"image step {step} is less than width × bytes per pixel = {row} ({encoding})")
    try:
        buf = memoryview(data).cast("B")
    except TypeError:
        raise ImageError(f"image data is not a byte buffer ({type(data).__name__})") from None
    if len(buf) != step * height:
        raise ImageError(f"image data has {len(buf)} bytes, but step × height = {step} × {height} = {step * height}")
    raw = np.frombuffer(buf, dtype=np.uint8)
    rows = raw.reshape(height, step)[:, :row]
    if depth == 1:
        arr = rows.reshape(height, width, channels)
    else:
        dt = np.dtype(">u2" if is_bigendian else "<u2")
        arr = np.ascontiguousarray(rows).view(dt).reshape(height, width, channels).astype(np.uint16, copy=False)
    return arr[:, :, 0] if channels == 1 else arr


def to_gray(arr: np.ndarray, encoding: str) -> np.ndarray:
    """One grey channel (H, W), uint8 or uint16, of a frame from ``image_array`` (ITU-R BT.601 luma)."""
    if arr.ndim == 2:
        return arr
    first, g, last = arr[..., 0].astype(np.float32), arr[..., 1], arr[..., 2]
    r, b = (first, last) if encoding.startswith("rgb") else (last, first)
    gray = 0.299 * r + 0.587 * g + 0.114 * b
    out: np.ndarray = np.clip(np.rint(gray), 0, 255).astype(np.uint8)
    return out


def decode_compressed(fmt: str, data: Any, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """A ``sensor_msgs/CompressedImage`` (jpeg or png) decoded to one grey channel (H, W).

    Raises:
        ImageError: an unsupported format, or bytes that do not decode (a corrupt file).
    """
    import cv2

    if not any(k in fmt.lower() for k in ("jpeg", "jpg", "png")):
        raise ImageError(f"unsupported compressed image format '{fmt}' (jpeg or png)")
    buf = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    if buf.size == 0:
        raise ImageError("compressed image is empty")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise ImageError(f"compressed image ({fmt}, {buf.size} bytes) does not decode: corrupt?")
    if img.shape[0] * img.shape[1] > max_pixels:
        raise ImageError(f"image {img.shape[1]}×{img.shape[0]} is larger than {max_pixels} pixels")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img

"""A camera looking at the plane of the robots: a map → pixel homography, both ways.

Conventions (OpenCV's): a pixel's centre has integer coordinates, (0, 0) is the centre of the
top-left pixel, u runs right and v down, so the image centre is ((W − 1)/2, (H − 1)/2).  The
map is seen from above (z up).  With the shared parameters, ``camera_view_center`` is the map
point at the image centre, ``camera_pixels_per_metre`` the scale, and ``camera_rotation`` θ the
direction of the image's u axis in the map (counter-clockwise from map x): at θ = 0 map x is
image right and map y image up.  A general 9-number ``camera_homography`` (map → pixel,
row-major) replaces them for a tilted camera.  Fiducial markers (ArUco) lie on the same plane.
ROS-free and OpenCV-free (the simulator renders through it).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .units import BoolArray, FloatArray

#: A camera of more pixels than this (a 16384² frame) is refused as absurd.
MAX_PIXELS = 16384 * 16384


def homography_from_view(width: int, height: int, pixels_per_metre: float,
                         view_center: Sequence[float] = (0.0, 0.0), rotation: float = 0.0) -> FloatArray:
    """The map → pixel homography of a camera looking straight down (see the module's conventions)."""
    s = float(pixels_per_metre)
    c, sn = math.cos(rotation), math.sin(rotation)
    cx, cy = float(view_center[0]), float(view_center[1])
    cu, cv = (width - 1) / 2.0, (height - 1) / 2.0
    # u = cu + s (c dx + sn dy), v = cv + s (sn dx − c dy), d = p − centre
    return np.array([[s * c, s * sn, cu - s * (c * cx + sn * cy)],
                     [s * sn, -s * c, cv - s * (sn * cx - c * cy)],
                     [0.0, 0.0, 1.0]])


def apply_homography(h: FloatArray, points: FloatArray) -> FloatArray:
    """``points`` (..., 2) through the 3×3 ``h``; NaN where a point maps beyond the horizon (w ≤ 0)."""
    p = np.asarray(points, dtype=float)
    w = h[2, 0] * p[..., 0] + h[2, 1] * p[..., 1] + h[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_w = np.where(w > 1e-12, 1.0 / w, np.nan)
        out: FloatArray = np.stack([(h[0, 0] * p[..., 0] + h[0, 1] * p[..., 1] + h[0, 2]) * inv_w,
                                    (h[1, 0] * p[..., 0] + h[1, 1] * p[..., 1] + h[1, 2]) * inv_w], axis=-1)
    return out


def _matrix(values: Any, what: str) -> FloatArray:
    try:
        h = np.asarray(values, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 9 numbers (row-major 3×3), got {values!r}") from None
    if not np.all(np.isfinite(h)):
        raise ValueError(f"{what} must be finite")
    if abs(np.linalg.det(h)) <= 1e-12 * max(1e-300, np.abs(h).max()) ** 3:
        raise ValueError(f"{what} is singular (it maps the plane onto a line)")
    return h


@dataclass(frozen=True, eq=False)
class PlaneCamera:
    """A ``width`` × ``height`` camera whose pixels see the map plane through ``map_to_pixel`` (3×3).

    The matrix is scaled so that w = +1 at the map point under the image centre: map points
    with w ≤ 0 are behind the camera (their pixel is NaN).
    """

    width: int
    height: int
    map_to_pixel: FloatArray

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height or self.width < 1 or self.height < 1:
            raise ValueError(f"camera image size must be positive integers, got {self.width}×{self.height}")
        if self.width * self.height > MAX_PIXELS:
            raise ValueError(f"camera image {self.width}×{self.height} has more than {MAX_PIXELS} pixels")
        h = _matrix(self.map_to_pixel, "camera homography")
        g = np.linalg.inv(h)
        centre = g @ np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0, 1.0])
        if abs(centre[2]) <= 1e-12 * np.abs(centre).max():
            raise ValueError("camera homography: the image centre sees the horizon, not the plane")
        w = h[2] @ (centre / centre[2])
        h = h / w
        object.__setattr__(self, "map_to_pixel", h)
        object.__setattr__(self, "_pixel_to_map", np.linalg.inv(h))

    @classmethod
    def from_parameters(cls, width: int, height: int, pixels_per_metre: float = 1.0,
                        view_center: Sequence[float] = (0.0, 0.0), rotation: float = 0.0,
                        homography: Sequence[float] = ()) -> PlaneCamera:
        """The camera of the shared parameters: ``homography`` (9 numbers, map → pixel) if given,
        else a camera looking straight down with the scale, view centre and rotation.

        Raises:
            ValueError: one line naming the bad parameter.
        """
        if len(homography) not in (0, 9):
            raise ValueError(f"camera_homography must have 9 numbers (or none), got {len(homography)}")
        if len(homography) == 9:
            return cls(int(width), int(height), _matrix(homography, "camera_homography"))
        ppm = float(pixels_per_metre)
        if not math.isfinite(ppm) or ppm <= 0.0:
            raise ValueError(f"camera_pixels_per_metre must be > 0, got {pixels_per_metre}")
        if len(view_center) != 2 or not all(math.isfinite(float(v)) for v in view_center):
            raise ValueError(f"camera_view_center must be [x, y], got {list(view_center)}")
        if not math.isfinite(float(rotation)):
            raise ValueError(f"camera_rotation must be finite, got {rotation}")
        return cls(int(width), int(height), homography_from_view(int(width), int(height), ppm, view_center,
                                                                 float(rotation)))

    @property
    def pixel_to_map(self) -> FloatArray:
        """The inverse homography (pixel → map)."""
        g: FloatArray = self.__dict__["_pixel_to_map"]
        return g

    def to_pixel(self, xy: FloatArray) -> FloatArray:
        """Pixel coordinates (..., 2) of map points (..., 2) [m]."""
        return apply_homography(self.map_to_pixel, xy)

    def to_map(self, uv: FloatArray) -> FloatArray:
        """Map points (..., 2) [m] seen at pixel coordinates (..., 2)."""
        return apply_homography(self.pixel_to_map, uv)

    def pixels_per_metre_at(self, xy: FloatArray) -> FloatArray:
        """The local linear scale √|det J| (..., ) of map → pixel at map points (..., 2) [px/m]."""
        p = np.asarray(xy, dtype=float)
        h = self.map_to_pixel
        w = h[2, 0] * p[..., 0] + h[2, 1] * p[..., 1] + h[2, 2]
        # det of the Jacobian of a homography: det(H) / w³
        with np.errstate(divide="ignore", invalid="ignore"):
            scale: FloatArray = np.sqrt(np.abs(np.linalg.det(h) / w ** 3))
        return scale

    def blob_area(self, xy: FloatArray, radius: FloatArray | float) -> FloatArray:
        """Expected image area [px²] of a disc of ``radius`` [m] at map points ``xy`` (..., 2)."""
        area: FloatArray = math.pi * (np.asarray(radius, dtype=float) * self.pixels_per_metre_at(xy)) ** 2
        return area

    def in_view(self, xy: FloatArray, margin: float = 0.0) -> BoolArray:
        """Whether map points (..., 2) are seen at least ``margin`` px inside the image (bool array)."""
        uv = self.to_pixel(xy)
        with np.errstate(invalid="ignore"):
            inside: BoolArray = ((uv[..., 0] >= -0.5 + margin) & (uv[..., 0] <= self.width - 0.5 - margin)
                                  & (uv[..., 1] >= -0.5 + margin) & (uv[..., 1] <= self.height - 0.5 - margin))
        return inside

    def view_corners(self) -> FloatArray:
        """Map points (4, 2) seen at the image's outer corners (top-left, top-right, bottom-right,
        bottom-left): the polygon of the plane the camera sees."""
        w, h = self.width - 0.5, self.height - 0.5
        return self.to_map(np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]]))


@dataclass(frozen=True)
class Marker:
    """An ArUco fiducial on the plane: its id, centre (x, y) [m], side of its black square [m]
    and yaw [rad] (0: the marker's top towards map +y)."""

    id: int
    x: float
    y: float
    size: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if int(self.id) != self.id or self.id < 0:
            raise ValueError(f"marker id must be an integer >= 0, got {self.id!r}")
        for name in ("x", "y", "size", "yaw"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"marker {self.id}: {name} must be finite")
        if self.size <= 0.0:
            raise ValueError(f"marker {self.id}: size must be > 0, got {self.size}")

    def corners(self) -> FloatArray:
        """Map points (4, 2) of the black square's corners in ArUco's order (top-left, top-right,
        bottom-right, bottom-left of the marker image)."""
        h = 0.5 * self.size
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        out: FloatArray = local @ np.array([[c, s], [-s, c]]) + np.array([self.x, self.y])
        return out


def markers_from_yaml(doc: Any, what: str = "markers") -> list[Marker]:
    """Markers from a YAML document: a list of {id, x, y, size[, yaw]} or {markers: that list}.

    Raises:
        ValueError: one line saying which entry is wrong.
    """
    items = doc.get("markers") if isinstance(doc, dict) else doc
    if not isinstance(items, list) or not items:
        raise ValueError(f"{what}: expected a list of markers {{id, x, y, size[, yaw]}}")
    out = []
    for k, item in enumerate(items):
        if not isinstance(item, dict) or not {"id", "x", "y", "size"} <= set(item):
            raise ValueError(f"{what}: entry {k} must have id, x, y and size, got {item!r}")
        try:
            out.append(Marker(int(item["id"]), float(item["x"]), float(item["y"]), float(item["size"]),
                              float(item.get("yaw", 0.0))))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what}: entry {k}: {exc}") from None
    ids = [m.id for m in out]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what}: marker ids must be unique, got {ids}")
    return out


def markers_from_flat(values: Sequence[float], what: str = "camera_markers") -> list[Marker]:
    """Markers from a flat list of numbers, 5 a marker: id, x, y, size, yaw (a ROS parameter
    cannot hold a list of dicts).

    Raises:
        ValueError: one line: a length that is not a multiple of 5, or a bad marker.
    """
    if len(values) % 5:
        raise ValueError(f"{what} must hold 5 numbers a marker (id, x, y, size, yaw), got {len(values)}")
    items = [dict(zip(("id", "x", "y", "size", "yaw"), values[k:k + 5], strict=True))
             for k in range(0, len(values), 5)]
    for item in items:
        if float(item["id"]) != int(item["id"]):
            raise ValueError(f"{what}: marker id must be an integer, got {item['id']}")
    return markers_from_yaml(items, what) if items else []

"""Pixel → map calibration: a homography fitted to image↔map point pairs or to ArUco markers.

The fit (OpenCV ``findHomography``) is of map → pixel, where the measurement noise is: RANSAC
(a threshold in px) drops outliers, then a least-squares fit with Levenberg-Marquardt
refinement on the inliers minimises the reprojection error in px.  Its inverse maps pixels to the
map.  The fit reports its RMS in px (map points → image) and in m (pixels → map).  Fewer than 4
pairs, collinear points and a degenerate (singular) set are refused with one line
(``ValueError``).  The calibration file is YAML (``write_calibration``/``read_calibration``).
ROS-free.
"""
from __future__ import annotations

import datetime
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from .camera_model import Marker, PlaneCamera, apply_homography
from .render import ARUCO_DICTIONARY
from .units import FloatArray
from .yaml_file import read_yaml

#: Points whose spread across their main direction is below this share of the spread along it are collinear.
COLLINEAR = 1e-3


@dataclass(frozen=True, eq=False)
class Calibration:
    """A fitted pixel → map homography (3×3), its RMS errors, pairs used / given, and where it came from."""

    pixel_to_map: FloatArray
    rms_px: float
    rms_m: float
    inliers: int
    points: int
    image_size: tuple[int, int] | None = None  # (width, height) of the images it was fitted on
    source: str = ""

    def to_map(self, uv: FloatArray) -> FloatArray:
        """Map points (..., 2) [m] of pixels (..., 2)."""
        return apply_homography(self.pixel_to_map, uv)

    def to_pixel(self, xy: FloatArray) -> FloatArray:
        """Pixels (..., 2) of map points (..., 2) [m]."""
        return apply_homography(np.linalg.inv(self.pixel_to_map).astype(np.float64), xy)

    def camera(self, width: int | None = None, height: int | None = None) -> PlaneCamera:
        """The camera model of this calibration (its image size unless given)."""
        if width is None or height is None:
            if self.image_size is None:
                raise ValueError("calibration has no image size: give width and height")
            width, height = self.image_size
        return PlaneCamera(int(width), int(height), np.linalg.inv(self.pixel_to_map).astype(np.float64))


def _points(values: Any, what: str) -> FloatArray:
    try:
        p = np.asarray(values, dtype=float).reshape(-1, 2)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a list of [a, b] pairs of numbers") from None
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{what} must be finite")
    return p


def _collinear(p: FloatArray) -> bool:
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(sv[0] <= 0.0 or sv[1] <= COLLINEAR * sv[0])


def _normalise(p: FloatArray) -> FloatArray:
    """Hartley's normalisation: centroid at 0, mean distance √2 (3×3 similarity)."""
    c = p.mean(axis=0)
    d = float(np.mean(np.linalg.norm(p - c, axis=1))) or 1.0
    k = math.sqrt(2.0) / d
    return np.array([[k, 0.0, -k * c[0]], [0.0, k, -k * c[1]], [0.0, 0.0, 1.0]])


def _degenerate(src: FloatArray, dst: FloatArray) -> bool:
    """Whether the pairs leave the homography undetermined (the normalised DLT's null space is
    more than one-dimensional: e.g. three of four points on a line)."""
    ts, td = _normalise(src), _normalise(dst)
    a = apply_homography(ts, src)
    b = apply_homography(td, dst)
    rows = []
    for (x, y), (u, v) in zip(a, b, strict=True):
        rows.append([-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u])
        rows.append([0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v])
    sv = np.linalg.svd(np.array(rows), compute_uv=False)
    return bool(sv.size < 9 or sv[7] <= 1e-6 * sv[0]) if sv.size >= 8 else True


def fit_homography(pixels: FloatArray, map_points: FloatArray, ransac_px: float = 2.0,
                   image_size: tuple[int, int] | None = None, source: str = "") -> Calibration:
    """The pixel → map homography of ≥ 4 pairs ``pixels`` (N, 2) [px] ↔ ``map_points`` (N, 2) [m].

    Raises:
        ValueError: one line: fewer than 4 pairs, collinear points, a singular fit, or too few inliers.
    """
    px = _points(pixels, "pixel points")
    mp = _points(map_points, "map points")
    if px.shape != mp.shape:
        raise ValueError(f"{px.shape[0]} pixel points but {mp.shape[0]} map points")
    n = px.shape[0]
    if n < 4:
        raise ValueError(f"a homography needs at least 4 point pairs, got {n}")
    for name, p in (("pixel", px), ("map", mp)):
        if _collinear(p):
            raise ValueError(f"the {n} {name} points are collinear (or coincide): no homography")
    if _degenerate(mp, px):
        raise ValueError(f"the {n} point pairs are degenerate (three of four on a line?): singular fit")
    h, mask = cv2.findHomography(mp, px, cv2.RANSAC, float(ransac_px))
    if h is None or mask is None:
        raise ValueError(f"no homography fits the {n} point pairs (singular fit)")
    keep = mask.reshape(-1).astype(bool)
    if keep.sum() < 4:
        raise ValueError(f"RANSAC kept only {int(keep.sum())} of {n} point pairs (within {ransac_px:g} px)")
    h, _ = cv2.findHomography(mp[keep], px[keep], 0)  # least squares + LM refinement on the inliers
    if h is None or not np.all(np.isfinite(h)) or np.linalg.cond(h) > 1e12:
        raise ValueError(f"the fit to the {n} point pairs is singular")
    g = np.linalg.inv(h)
    g = g / g[2, 2] if abs(g[2, 2]) > 1e-12 else g
    rms_px = float(np.sqrt(np.mean(np.sum((apply_homography(h, mp[keep]) - px[keep]) ** 2, axis=1))))
    rms_m = float(np.sqrt(np.mean(np.sum((apply_homography(g, px[keep]) - mp[keep]) ** 2, axis=1))))
    if not (math.isfinite(rms_px) and math.isfinite(rms_m)):
        raise ValueError("the fit maps some points beyond the horizon (singular fit)")
    return Calibration(g, rms_px, rms_m, int(keep.sum()), n, image_size, source)


def detect_markers(gray: np.ndarray, dictionary: str = ARUCO_DICTIONARY) -> dict[int, FloatArray]:
    """ArUco markers in a grey frame: {id: its 4 corners (4, 2) [px]}, each the intersection of
    two of the black square's edges fitted sub-pixel (ArUco's own corner refinement is 3-4 times
    less accurate on small markers: 0.18 px RMS against 0.05 px on rendered frames)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    if hasattr(cv2.aruco, "ArucoDetector"):  # OpenCV ≥ 4.7
        corners, ids, _ = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(gray)
    else:  # OpenCV 4.6 (Ubuntu Noble's python3-opencv)
        old: Any = cv2.aruco  # the old API's functions, absent from the typing of the new one
        corners, ids, _ = old.detectMarkers(gray, d, parameters=old.DetectorParameters_create())
    if ids is None:
        return {}
    out: dict[int, FloatArray] = {}
    image = gray.astype(np.float32)
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        rough = np.asarray(c, dtype=float).reshape(4, 2)
        out.setdefault(int(i), _refine_corners(image, rough, d.markerSize + 2))
    return out


def _edge_line(image: np.ndarray, a: FloatArray, b: FloatArray, centre: FloatArray,
               module_px: float) -> tuple[FloatArray, FloatArray] | None:
    """(a point, the unit direction) of the line through the marker's outer edge from ``a`` to
    ``b``, between the black border and the white quiet zone: sub-pixel edge points along
    normals to the rough edge, fitted by total least squares."""
    length = float(np.linalg.norm(b - a))
    if length < 4.0:
        return None
    d = (b - a) / length
    n = np.array([-d[1], d[0]])
    if n @ (0.5 * (a + b) - centre) < 0:
        n = -n  # outwards
    reach = max(1.0, min(3.0, 0.45 * module_px))
    offsets = np.arange(-reach, reach + 1e-9, 0.125)
    ts = np.linspace(0.15, 0.85, max(8, int(length)))
    base = a[None, :] + ts[:, None] * (b - a)[None, :]
    pts = base[:, None, :] + offsets[None, :, None] * n[None, None, :]
    prof = cv2.remap(image, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(float)
    dark, light = prof[:, :3].mean(axis=1), prof[:, -3:].mean(axis=1)
    ok = light - dark >= 10.0
    if np.count_nonzero(ok) < 4:
        return None
    # the edge is where the black would end if it were a sharp step: the integral of the share of
    # black across the window (unbiased for area-sampled or blurred edges, unlike a half-level
    # crossing of interpolated samples, which is off by up to 0.1 px where edges follow pixel rows)
    black = np.clip((light[ok, None] - prof[ok]) / (light[ok] - dark[ok])[:, None], -0.5, 1.5)
    step = offsets[1] - offsets[0]
    depth = offsets[0] - 0.5 * step + black.sum(axis=1) * step
    e = base[ok] + depth[:, None] * n[None, :]
    c = e.mean(axis=0)
    _, _, vt = np.linalg.svd(e - c)
    return c, vt[0]


def _refine_corners(image: np.ndarray, rough: FloatArray, modules: int) -> FloatArray:
    """The 4 corners as intersections of the fitted outer edges (``rough`` where a fit fails)."""
    centre = rough.mean(axis=0)
    module_px = float(np.mean(np.linalg.norm(np.roll(rough, -1, axis=0) - rough, axis=1))) / modules
    lines = [_edge_line(image, rough[j], rough[(j + 1) % 4], centre, module_px) for j in range(4)]
    out: FloatArray = rough.copy()
    for j in range(4):
        l1, l2 = lines[j - 1], lines[j]  # corner j ends edge j − 1 and starts edge j
        if l1 is None or l2 is None:
            continue
        (p1, d1), (p2, d2) = l1, l2
        m = np.column_stack([d1, -d2])
        if abs(np.linalg.det(m)) < 1e-6:
            continue
        t = np.linalg.solve(m, p2 - p1)
        corner = p1 + t[0] * d1
        if np.linalg.norm(corner - rough[j]) < 2.0 * module_px:
            out[j] = corner
    return out


def fit_from_markers(gray: np.ndarray, markers: Sequence[Marker], dictionary: str = ARUCO_DICTIONARY,
                     ransac_px: float = 2.0) -> Calibration:
    """The pixel → map homography from the known ``markers`` seen in ``gray`` (4 corners each).

    Raises:
        ValueError: one line: no known marker seen, or what ``fit_homography`` refuses.
    """
    seen = detect_markers(gray, dictionary)
    known = {m.id: m for m in markers}
    used = sorted(set(seen) & set(known))
    if not used:
        raise ValueError(f"none of the {len(known)} known markers is seen in the image "
                         f"({len(seen)} other ArUco markers, dictionary {dictionary})")
    px = np.concatenate([seen[i] for i in used])
    mp = np.concatenate([known[i].corners() for i in used])
    missing = sorted(set(known) - set(seen))
    source = f"markers {used}" + (f", not seen {missing}" if missing else "")
    return fit_homography(px, mp, ransac_px, (int(gray.shape[1]), int(gray.shape[0])), source)


def pairs_from_yaml(doc: Any, what: str = "points") -> tuple[FloatArray, FloatArray]:
    """(pixels, map points) from a YAML document: a list of {pixel: [u, v], map: [x, y]} (or
    {points: that list}).

    Raises:
        ValueError: one line saying which entry is wrong.
    """
    items = doc.get("points") if isinstance(doc, dict) else doc
    if not isinstance(items, list) or not items:
        raise ValueError(f"{what}: expected a list of {{pixel: [u, v], map: [x, y]}} pairs")
    px, mp = [], []
    for k, item in enumerate(items):
        if not isinstance(item, dict) or "pixel" not in item or "map" not in item:
            raise ValueError(f"{what}: entry {k} must have pixel and map, got {item!r}")
        px.append(_points(item["pixel"], f"{what}: entry {k} pixel")[0:1])
        mp.append(_points(item["map"], f"{what}: entry {k} map")[0:1])
        if px[-1].shape[0] != 1 or mp[-1].shape[0] != 1:
            raise ValueError(f"{what}: entry {k}: pixel and map must be [a, b]")
    return np.concatenate(px), np.concatenate(mp)


def write_calibration(path: str | os.PathLike[str], cal: Calibration) -> None:
    """The calibration as YAML (``pixel_to_map``: 9 numbers, row-major, with its errors)."""
    doc: dict[str, Any] = {
        "pixel_to_map": [float(v) for v in cal.pixel_to_map.reshape(-1)],
        "rms_px": cal.rms_px, "rms_m": cal.rms_m, "inliers": cal.inliers, "points": cal.points,
    }
    if cal.image_size is not None:
        doc["image_width"], doc["image_height"] = int(cal.image_size[0]), int(cal.image_size[1])
    doc["source"] = cal.source
    doc["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    text = "# microdubins camera calibration: map = pixel_to_map · (u, v, 1), pixel centres at integers\n"
    Path(path).write_text(text + yaml.safe_dump(doc, sort_keys=False))


def detector_camera(calibration_file: str, width: int, height: int,
                    shared: Callable[[], PlaneCamera]) -> tuple[PlaneCamera, str]:
    """The camera detector's pixel → map camera and where it came from: ``calibration_file`` (its image
    size, else ``width`` × ``height``) if given, else ``shared()`` (the shared ``camera_*`` parameters)."""
    if not calibration_file:
        return shared(), "the shared camera_* parameters"
    cal = read_calibration(calibration_file)
    size = cal.image_size or (width, height)
    return cal.camera(*size), f"calibration {calibration_file} (RMS {cal.rms_px:.3g} px)"


def read_calibration(path: str | os.PathLike[str]) -> Calibration:
    """A calibration file written by ``write_calibration``.

    Raises:
        ValueError: one line: missing or unreadable file, not YAML, no 9 finite numbers, singular.
    """
    doc = read_yaml(path, "calibration file")
    if not isinstance(doc, dict) or "pixel_to_map" not in doc:
        raise ValueError(f"calibration file '{path}': no pixel_to_map (9 numbers)")
    try:
        g = np.asarray(doc["pixel_to_map"], dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        raise ValueError(f"calibration file '{path}': pixel_to_map must be 9 numbers") from None
    if not np.all(np.isfinite(g)):
        raise ValueError(f"calibration file '{path}': pixel_to_map must be finite")
    if np.linalg.cond(g) > 1e12:
        raise ValueError(f"calibration file '{path}': pixel_to_map is singular")
    size = None
    if "image_width" in doc and "image_height" in doc:
        try:
            size = (int(doc["image_width"]), int(doc["image_height"]))
        except (TypeError, ValueError):
            raise ValueError(f"calibration file '{path}': image_width and image_height must be integers") from None

    def num(key: str) -> float:
        try:
            return float(doc.get(key, math.nan))
        except (TypeError, ValueError):
            return math.nan

    return Calibration(g, num("rms_px"), num("rms_m"), int(num("inliers")) if math.isfinite(num("inliers")) else 0,
                       int(num("points")) if math.isfinite(num("points")) else 0, size, str(doc.get("source", "")))

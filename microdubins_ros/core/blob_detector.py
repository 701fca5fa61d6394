"""Robots as blobs in a grey frame (OpenCV): threshold, morphology, components, gates, centroids.

A pixel is foreground by a fixed grey level, Otsu's threshold or an adaptive (local mean + an
offset) one, for dark robots on a light floor or light on dark (``polarity``); an opening
removes single-pixel noise; connected components are gated on area (a dust dot is too small)
and circularity 4πA/P² (a hair or a scratch is too thin).  The centroid of each blob is the
intensity-weighted mean over the blob and a margin around it, with the floor's brightness
fitted as a plane on a ring around the blob and divided out, so that uneven light does not pull
it: sub-pixel, and unbiased by anti-aliased edges.  A blob of about k robots' area (k ≥ 2) is
split into k by k-means if it narrows between the parts (touching robots), or reported once
(``split_touching: false``); one that does not narrow is one robot smeared by its motion or
blurred.
ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from .camera_model import PlaneCamera
from .units import FloatArray, IntArray

THRESHOLDS = ("fixed", "otsu", "adaptive")
POLARITIES = ("dark", "light")


@dataclass(frozen=True)
class DetectorSettings:
    """The detector's knobs (areas in px², lengths in px, levels in 8-bit grey levels).

    ``expected_area`` is one robot's blob area (0: unknown, then only the absolute gates hold and
    no blob is split); ``min_area``/``max_area`` are fractions of it when it is known.
    """

    threshold: str = "adaptive"
    threshold_value: float = 128.0     # fixed: a robot is darker (dark polarity) / lighter than this
    adaptive_block: int = 0            # side of the local mean's window, odd; 0 = 4 robot diameters
    adaptive_offset: float = 20.0      # a robot differs from the local mean by more than this
    polarity: str = "dark"
    opening: int = 1                   # radius of the morphological opening; 0 = none
    expected_area: float = 0.0
    min_area: float = 0.5              # × expected_area (or px² when it is 0)
    max_area: float = 1.6              # × expected_area: larger is several touching robots (or px²)
    min_circularity: float = 0.6
    split_touching: bool = True
    max_waist: float = 0.75            # touching robots: the blob between them narrower than this × at them
    max_robots_per_blob: int = 3
    margin: int = 2                    # px around a blob in its centroid (anti-aliased edges, blur)
    reject_border: bool = True         # a blob touching the image's edge is a robot partly out of view
    max_blobs: int = 10_000            # components above this: the frame is noise, nothing reported

    def __post_init__(self) -> None:
        if self.threshold not in THRESHOLDS:
            raise ValueError(f"threshold must be one of {', '.join(THRESHOLDS)}, got '{self.threshold}'")
        if self.polarity not in POLARITIES:
            raise ValueError(f"polarity must be one of {', '.join(POLARITIES)}, got '{self.polarity}'")
        if self.adaptive_block and (self.adaptive_block < 3 or self.adaptive_block % 2 == 0):
            raise ValueError(f"adaptive_block must be odd and >= 3 (or 0 = auto), got {self.adaptive_block}")
        if self.expected_area < 0 or self.min_area < 0 or self.max_area <= self.min_area:
            raise ValueError("areas must be >= 0 with max_area > min_area")
        if not 0.0 <= self.min_circularity <= 1.0:
            raise ValueError(f"min_circularity must be in [0, 1], got {self.min_circularity}")
        if self.opening < 0 or self.margin < 0 or self.max_robots_per_blob < 1 or self.max_blobs < 1:
            raise ValueError("opening and margin must be >= 0, max_robots_per_blob and max_blobs >= 1")

    @property
    def area_gates(self) -> tuple[float, float]:
        """(smallest, largest single-robot) blob area [px²]."""
        e = self.expected_area
        return (self.min_area * e, self.max_area * e) if e > 0 else (self.min_area, self.max_area)

    @property
    def block(self) -> int:
        """The adaptive threshold's window side [px]."""
        if self.adaptive_block:
            return self.adaptive_block
        d = 2.0 * math.sqrt(self.expected_area / math.pi) if self.expected_area > 0 else 10.0
        return max(3, 2 * int(round(2.0 * d)) + 1)


def settings_for(camera: PlaneCamera, body_radius: float, **overrides: object) -> DetectorSettings:
    """Settings whose expected area is that of a robot of ``body_radius`` [m] at the image centre."""
    centre = camera.to_map(np.array([(camera.width - 1) / 2.0, (camera.height - 1) / 2.0]))
    s = DetectorSettings(expected_area=float(camera.blob_area(centre, body_radius)))
    return replace(s, **overrides)  # type: ignore[arg-type]


#: The camera detector's parameters that are ``DetectorSettings`` knobs of the same name.
DETECTOR_PARAMETERS = ("threshold", "threshold_value", "adaptive_block", "adaptive_offset", "polarity", "opening",
                       "min_area", "max_area", "min_circularity", "split_touching", "margin", "reject_border")


def detector_settings(camera: PlaneCamera, body_radius: float, values: Mapping[str, Any]) -> DetectorSettings:
    """The camera detector's settings from its parameter ``values`` (``expected_area`` 0: that of a
    robot of ``body_radius`` [m] at the image centre); ValueError naming what is wrong."""
    over: dict[str, object] = {k: values[k] for k in DETECTOR_PARAMETERS}
    if values.get("expected_area", 0.0) > 0:
        over["expected_area"] = values["expected_area"]
    return settings_for(camera, body_radius, **over)


@dataclass(frozen=True)
class Blobs:
    """Detections of one frame: centroids (M, 2) [px, (u, v)], areas [px²], circularities, robots
    per detection (1; k for k touching robots reported once), and the rejected components by reason."""

    pixels: FloatArray
    areas: FloatArray
    circularity: FloatArray
    robots: IntArray
    rejected: dict[str, int] = field(default_factory=dict)
    split: int = 0

    def __len__(self) -> int:
        return int(self.pixels.shape[0])


def _binary(gray8: np.ndarray, s: DetectorSettings) -> np.ndarray:
    fg = cv2.bitwise_not(gray8) if s.polarity == "dark" else gray8
    if s.threshold == "fixed":
        level = 255.0 - s.threshold_value if s.polarity == "dark" else s.threshold_value
        _, b = cv2.threshold(fg, level, 255, cv2.THRESH_BINARY)
    elif s.threshold == "otsu":
        _, b = cv2.threshold(fg, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    else:
        b = cv2.adaptiveThreshold(fg, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, s.block,
                                  -float(s.adaptive_offset))
    if s.opening > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * s.opening + 1, 2 * s.opening + 1))
        b = cv2.morphologyEx(b, cv2.MORPH_OPEN, k)
    return b


def _disc(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def detect_blobs(gray: np.ndarray, settings: DetectorSettings) -> Blobs:
    """The robots seen in one grey frame (H, W), uint8 or uint16 (see ``image_buffer.to_gray``)."""
    s = settings
    if gray.ndim != 2 or gray.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"detect_blobs needs a 2-D uint8 or uint16 image, got {gray.dtype} {gray.shape}")
    gray8 = gray if gray.dtype == np.uint8 else (gray // 257).astype(np.uint8)
    level = gray.astype(np.float32) * (255.0 / 65535.0) if gray.dtype == np.uint16 else gray
    binary = _binary(gray8, s)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    rejected = {"small": 0, "large": 0, "elongated": 0, "border": 0, "split_failed": 0}
    empty = Blobs(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), rejected)
    if len(contours) > s.max_blobs:
        rejected["noise_frame"] = len(contours)
        return empty
    lo, hi = s.area_gates
    e = s.expected_area
    reach = s.margin + 3  # the background ring lies between margin and margin + 3 px
    h, w = gray.shape
    pixels, areas, circ, robots = [], [], [], []
    split = 0
    for contour in contours:
        poly, perimeter = cv2.contourArea(contour), cv2.arcLength(contour, True)
        if poly + 0.5 * perimeter + 1.0 < 0.8 * lo:  # about the pixel count: clearly too small
            rejected["small"] += 1
            continue
        x0, y0, bw, bh = cv2.boundingRect(contour)
        if s.reject_border and (x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h):
            rejected["border"] += 1  # cut by the image's edge: its centroid would be pulled inwards
            continue
        u0, v0 = max(0, x0 - reach), max(0, y0 - reach)
        u1, v1 = min(w, x0 + bw + reach), min(h, y0 + bh + reach)
        comp = np.zeros((v1 - v0, u1 - u0), np.uint8)
        cv2.drawContours(comp, [contour], -1, 1, cv2.FILLED, offset=(-u0, -v0))
        area = float(np.count_nonzero(comp))
        if area < lo:
            rejected["small"] += 1
            continue
        k = 1
        if area > hi:
            k = max(2, int(round(area / e))) if e > 0 and s.max_robots_per_blob > 1 else 0
            if k == 0 or k > s.max_robots_per_blob:
                rejected["large"] += 1
                continue
        c = float(min(1.0, 4.0 * math.pi * poly / (perimeter * perimeter))) if perimeter > 0 else 0.0
        if c < s.min_circularity / k:
            rejected["elongated"] += 1
            continue
        fg = binary[v0:v1, u0:u1] > 0
        others = cv2.dilate((fg & (comp == 0)).astype(np.uint8), _disc(s.margin + 1))
        inner = cv2.dilate(comp, _disc(s.margin)) if s.margin > 0 else comp
        ring = (cv2.dilate(comp, _disc(reach)) > 0) & (inner == 0) & (others == 0)
        roi = level[v0:v1, u0:u1].astype(np.float64)
        weights = _weights(roi, inner > 0, ring, s.polarity)
        vv, uu = np.nonzero(inner)
        parts = _split(comp, k, uu, vv, weights) if k > 1 else None
        if parts is not None and not _waisted(comp, np.array([(pu, pv) for pu, pv, _ in parts]), s.max_waist):
            k, parts = 1, None  # no waist: one robot, smeared by its motion or blurred, not several
        if k == 1 or not s.split_touching:
            wsum = weights[vv, uu].sum()
            if wsum <= 0:
                rejected["small"] += 1
                continue
            pixels.append([u0 + (weights[vv, uu] * uu).sum() / wsum, v0 + (weights[vv, uu] * vv).sum() / wsum])
            areas.append(area)
            circ.append(c)
            robots.append(k)
            continue
        if parts is None or any(not 0.5 * e <= a <= s.max_area * e for _, _, a in parts):
            rejected["split_failed"] += 1
            continue
        split += 1
        for cu, cv, a in parts:
            pixels.append([u0 + cu, v0 + cv])
            areas.append(a)
            circ.append(c)
            robots.append(1)
    return Blobs(np.array(pixels, dtype=float).reshape(-1, 2), np.array(areas, dtype=float),
                 np.array(circ, dtype=float), np.array(robots, dtype=np.int64), rejected, split)


def _weights(roi: FloatArray, inner: np.ndarray, ring: np.ndarray, polarity: str) -> FloatArray:
    """Each pixel's share of a robot: its contrast with the floor (a plane fitted on ``ring``),
    relative to the floor for dark robots (uneven light divides out)."""
    vr, ur = np.nonzero(ring)
    if vr.size >= 6:
        a = np.column_stack([np.ones(vr.size), ur, vr])
        coef, *_ = np.linalg.lstsq(a, roi[vr, ur], rcond=None)
        vv, uu = np.mgrid[0:roi.shape[0], 0:roi.shape[1]]
        floor = coef[0] + coef[1] * uu + coef[2] * vv
    else:
        floor = np.full(roi.shape, float(np.median(roi[~inner])) if np.any(~inner) else float(roi.max()))
    if polarity == "dark":
        out: FloatArray = (floor - roi) / np.maximum(floor, 1.0)
    else:
        out = roi - floor
    return np.where(inner, out, 0.0)


def _waisted(comp: np.ndarray, centres: FloatArray, max_waist: float) -> bool:
    """Whether the blob narrows between each two neighbouring ``centres`` (ROI px) to at most
    ``max_waist`` of its width at them: touching discs do, one smeared or blurred disc does not."""
    v, u = np.nonzero(comp)
    pts = np.column_stack([u, v]).astype(float)
    axis = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
    order = centres[np.argsort(centres @ axis)]
    for p, q in zip(order[:-1], order[1:], strict=True):
        length = float(np.linalg.norm(q - p))
        if length < 2.0:
            return False
        d = (q - p) / length
        along, across = (pts - p) @ d, (pts - p) @ np.array([-d[1], d[0]])
        # the blob's extent across the line, in 1 px slices along it (pixel counts per slice
        # alternate along a diagonal; the extent does not)
        slices = np.floor(along + 0.5).astype(int)
        width = np.zeros(int(math.floor(length + 0.5)) + 1)
        for j in range(width.size):
            sel = across[slices == j]
            width[j] = sel.max() - sel.min() + 1.0 if sel.size else 0.0
        mid = width[int(round(0.3 * length)):int(round(0.7 * length)) + 1]
        ends = min(width[0], width[-1])
        if mid.size == 0 or ends <= 0 or mid.min() > max_waist * ends:
            return False
    return True


def _split(comp: np.ndarray, k: int, uu: IntArray, vv: IntArray,
           weights: FloatArray) -> list[tuple[float, float, float]] | None:
    """k-means of the blob's pixels into k robots: (u, v, area) of each in ROI pixels."""
    cv, cu = np.nonzero(comp)
    pts = np.column_stack([cu, cv]).astype(np.float32)
    if pts.shape[0] < 2 * k:
        return None
    cv2.setRNGSeed(0)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    _, lab, centres = cv2.kmeans(pts, k, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    lab = lab.reshape(-1)
    d = (uu[:, None] - centres[None, :, 0]) ** 2 + (vv[:, None] - centres[None, :, 1]) ** 2
    near = np.argmin(d, axis=1)
    wt = weights[vv, uu]
    out = []
    for j in range(k):
        sel = near == j
        wsum = wt[sel].sum()
        if wsum <= 0:
            return None
        out.append((float((wt[sel] * uu[sel]).sum() / wsum), float((wt[sel] * vv[sel]).sum() / wsum),
                    float(np.count_nonzero(lab == j))))
    return out


def detect_in_map(gray: np.ndarray, settings: DetectorSettings, camera: PlaneCamera) -> tuple[Blobs, FloatArray]:
    """The camera detector's work on one frame: its blobs, and their centroids mapped to the map
    (M, 2) [m] through ``camera`` (those beyond the horizon left out)."""
    blobs = detect_blobs(gray, settings)
    xy = camera.to_map(blobs.pixels).reshape(-1, 2)
    return blobs, xy[np.all(np.isfinite(xy), axis=1)]

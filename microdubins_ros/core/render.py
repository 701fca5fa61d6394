"""Rendered camera frames (mono8) of robots on the plane, from their exact states.

Each robot is a disc of its body radius on a light floor (or light on dark), drawn by area
sampling through the camera's homography (any tilt: a disc becomes an ellipse).  A robot moving
during the exposure is smeared along its arc: the frame is the mean of the discs at sub-steps
of the exact circular motion (``propagation.arc``) over [stamp − e/2, stamp + e/2], so the stamp
is mid-exposure.  On top: uneven illumination (multiplicative: a vignette and a gradient), dust
specks (small dots and thin fibres, drawn anew each frame: the detector's area and circularity
gates must reject them), optional ArUco markers at known map positions, Gaussian blur, and
grey-level noise.  OpenCV is needed only for markers and blur.  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from .camera_model import Marker, PlaneCamera, markers_from_flat
from .units import BoolArray, FloatArray, IntArray

#: The ArUco dictionary markers are drawn from (and the calibration detects) by default.
ARUCO_DICTIONARY = "DICT_4X4_50"


@dataclass(frozen=True)
class RenderSettings:
    """How frames look: grey levels of floor and robots under full light, illumination
    unevenness (0 = even; the light falls to 1 − this at the image's far corner), pixel noise std
    [grey levels], dust specks per frame, Gaussian blur σ [px], area sub-samples per pixel side,
    the largest smear between exposure sub-steps [px], and the seed of the noise and specks."""

    floor: float = 200.0
    robot: float = 40.0
    illumination: float = 0.3
    pixel_noise: float = 0.0
    specks: int = 0
    blur: float = 0.0
    supersample: int = 4
    max_substep_px: float = 0.25
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("floor", "robot"):
            if not 0.0 <= getattr(self, name) <= 255.0:
                raise ValueError(f"{name} grey level must be in [0, 255], got {getattr(self, name)}")
        if not 0.0 <= self.illumination < 1.0:
            raise ValueError(f"illumination unevenness must be in [0, 1), got {self.illumination}")
        if self.pixel_noise < 0.0 or self.blur < 0.0 or self.specks < 0:
            raise ValueError("pixel_noise, blur and specks must be >= 0")
        if not 1 <= self.supersample <= 16 or self.max_substep_px <= 0.0:
            raise ValueError("supersample must be in [1, 16] and max_substep_px > 0")


def exposure_times(exposure: float, substeps: int) -> FloatArray:
    """Sub-step instants (K,) relative to the stamp, the mid-points of K equal parts of the
    exposure [−e/2, e/2] (one instant, 0, for a zero exposure)."""
    k = max(1, int(substeps)) if exposure > 0.0 else 1
    times: FloatArray = ((np.arange(k) + 0.5) / k - 0.5) * float(exposure)
    return times


def exposure_positions(states: FloatArray, radius: FloatArray | float, turn_rate: FloatArray | float,
                       exposure: float, substeps: int) -> FloatArray:
    """Positions (K, N, 2) of N robots over an exposure centred on the instant of ``states`` (N, 3),
    each turning at ``turn_rate`` [rad/s] = (q/m) Bz on its circle of ``radius`` [m] (exact arcs;
    the field is taken as constant during the exposure)."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    rate = np.broadcast_to(np.asarray(turn_rate, dtype=float), (s.shape[0],))
    t = exposure_times(exposure, substeps)[:, None]  # (K, 1)
    dalpha = np.abs(t) * rate[None, :]                # the turn between the stamp and each instant
    chord = 2.0 * np.asarray(radius, dtype=float) * np.sin(0.5 * np.abs(dalpha))
    # forward in time: ``propagation.arc``'s chord along the mid-arc velocity; backward: the same
    # chord back from the stamp, along the velocity half-way between that instant and the stamp
    # (a robot always moves forwards: the field's sign turns it, it never reverses)
    ahead = np.sign(t)
    mid = s[None, :, 2] + 0.5 * dalpha * ahead
    out: FloatArray = np.stack([s[None, :, 0] + ahead * chord * np.sin(mid),
                                s[None, :, 1] - ahead * chord * np.cos(mid)], axis=-1)
    return out


def smear_substeps(camera: PlaneCamera, states: FloatArray, radius: FloatArray | float,
                   turn_rate: FloatArray | float, exposure: float, max_step_px: float = 0.25) -> int:
    """Sub-steps that keep every robot's motion between two of them under ``max_step_px`` pixels."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    path_m = np.abs(np.asarray(turn_rate, dtype=float) * np.asarray(radius, dtype=float)) * float(exposure)
    path_px = np.broadcast_to(path_m, (s.shape[0],)) * camera.pixels_per_metre_at(s[:, :2])
    worst = float(np.nanmax(path_px)) if path_px.size else 0.0
    return max(1, min(1000, int(math.ceil(worst / max_step_px))))


def _opencv() -> ModuleType:
    try:
        import cv2
    except ImportError:
        raise ImportError("rendering markers or blur needs OpenCV: pip install opencv-python-headless "
                          "(or apt install python3-opencv)") from None
    return cv2


def marker_bits(marker_id: int, dictionary: str = ARUCO_DICTIONARY) -> FloatArray:
    """The marker's modules, black border included, as reflectance 0 (black) / 1 (white), (n+2, n+2)."""
    cv2 = _opencv()
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    n = d.markerSize + 2
    draw = getattr(cv2.aruco, "generateImageMarker", None) or cv2.aruco.drawMarker  # OpenCV ≥ 4.7 / 4.6 (apt)
    img = draw(d, int(marker_id), n, borderBits=1)
    bits: FloatArray = img.astype(float) / 255.0
    return bits


class Renderer:
    """Draws frames of one camera: the floor (with markers and illumination) is built once."""

    def __init__(self, camera: PlaneCamera, body_radius: FloatArray | float, settings: RenderSettings | None = None,
                 markers: Sequence[Marker] = (), dictionary: str = ARUCO_DICTIONARY) -> None:
        self.camera = camera
        self.settings = st = settings or RenderSettings()
        self.body_radius = np.atleast_1d(np.asarray(body_radius, dtype=float))
        if np.any(self.body_radius <= 0.0) or not np.all(np.isfinite(self.body_radius)):
            raise ValueError("robot body radii must be finite and > 0")
        self.rng = np.random.default_rng(st.seed)
        h, w = camera.height, camera.width
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        # light: a vignette (radial, quadratic) and a gradient along u, 1 at the brightest point
        r2 = ((u - (w - 1) / 2) ** 2 + (v - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2 + 1e-9)
        shade = 0.6 * r2 + 0.4 * (u / max(1, w - 1))
        self.light = (1.0 - st.illumination * shade / max(1e-9, float(shade.max()))).astype(np.float32)
        self.floor = np.full((h, w), st.floor / 255.0, dtype=np.float32)
        for m in markers:
            self._draw_marker(m, dictionary)
        # specks are sized after the robots: dots below the area gate, fibres below the circularity gate
        centre = camera.to_map(np.array([(w - 1) / 2, (h - 1) / 2]))
        self.robot_px = float(np.median(self.body_radius) * camera.pixels_per_metre_at(centre))

    def render(self, positions: FloatArray, visible: BoolArray | None = None) -> np.ndarray:
        """A mono8 frame (H, W) of the robots at ``positions``: (N, 2) for a still frame, or
        (K, N, 2) sub-step positions over the exposure (``exposure_positions``); ``visible`` (N,)
        leaves out occluded robots."""
        st = self.settings
        pos = np.asarray(positions, dtype=float)
        pos = pos[None] if pos.ndim == 2 else pos
        refl = self.floor.copy()
        radii = np.broadcast_to(self.body_radius, (pos.shape[1],)) if self.body_radius.size == 1 \
            else self.body_radius
        for j in range(pos.shape[1]):
            if visible is not None and not visible[j]:
                continue
            self._draw_robot(refl, pos[:, j, :], float(radii[j]))
        for _ in range(st.specks):
            self._draw_speck(refl)
        img = refl * self.light * np.float32(255.0)
        if st.blur > 0.0:
            cv2 = _opencv()
            img = cv2.GaussianBlur(img, (0, 0), st.blur)
        if st.pixel_noise > 0.0:
            img += self.rng.standard_normal(img.shape, dtype=np.float32) * np.float32(st.pixel_noise)
        np.rint(img, out=img)  # in place: a frame's copies would cost more than its arithmetic
        np.clip(img, 0, 255, out=img)
        out: np.ndarray = img.astype(np.uint8)
        return out

    # -- drawing ----------------------------------------------------------------------------------
    def _roi(self, lo: FloatArray, hi: FloatArray) -> tuple[int, int, int, int] | None:
        u0, v0 = max(0, int(math.floor(lo[0]))), max(0, int(math.floor(lo[1])))
        u1, v1 = min(self.camera.width, int(math.ceil(hi[0])) + 1), min(self.camera.height, int(math.ceil(hi[1])) + 1)
        return (u0, v0, u1, v1) if u1 > u0 and v1 > v0 else None

    def _samples(self, roi: tuple[int, int, int, int], n: int) -> FloatArray:
        """Sub-pixel sample points (h, w, n², 2) [px] of the pixels of ``roi``."""
        u0, v0, u1, v1 = roi
        off = (np.arange(n) + 0.5) / n - 0.5
        ou, ov = np.meshgrid(off, off)
        v, u = np.mgrid[v0:v1, u0:u1].astype(float)
        pts: FloatArray = np.stack([u[..., None] + ou.reshape(-1), v[..., None] + ov.reshape(-1)], axis=-1)
        return pts

    def _draw_robot(self, refl: np.ndarray, path: FloatArray, radius: float) -> None:
        path = path[np.all(np.isfinite(path), axis=1)]
        if path.size == 0:
            return
        cam = self.camera
        scale = cam.pixels_per_metre_at(path)
        if not np.all(np.isfinite(scale)):
            return  # behind the camera
        uv = cam.to_pixel(path)
        reach = radius * float(scale.max()) * 1.5 + 2.0  # a tilted disc is an ellipse: generous
        roi = self._roi(uv.min(axis=0) - reach, uv.max(axis=0) + reach)
        if roi is None:
            return
        n = self.settings.supersample
        xy = cam.to_map(self._samples(roi, n))  # (h, w, n², 2) map points of the samples
        cover = np.zeros(xy.shape[:2])
        for k in range(path.shape[0]):  # the mean over sub-steps of each disc's sampled coverage
            d = np.hypot(xy[..., 0] - path[k, 0], xy[..., 1] - path[k, 1])
            # a sample's footprint is 1/n px wide: linear coverage across the edge (anti-aliased)
            cover += np.clip(0.5 - (d - radius) * scale[k] * n, 0.0, 1.0).mean(axis=-1)
        cover /= path.shape[0]
        u0, v0, u1, v1 = roi
        r = self.settings.robot / 255.0
        refl[v0:v1, u0:u1] = refl[v0:v1, u0:u1] * (1.0 - cover) + r * cover

    def _draw_speck(self, refl: np.ndarray) -> None:
        """A dust dot (radius 0.15–0.4 of a robot's) or a fibre (0.15–0.3 wide, 2–6 diameters long),
        of 30–100 % of a robot's contrast, anywhere in the image."""
        rng = self.rng
        w, h = self.camera.width, self.camera.height
        r = self.robot_px
        a = np.array([rng.uniform(0, w - 1), rng.uniform(0, h - 1)])
        if rng.random() < 0.5:
            b, half = a, max(0.5, rng.uniform(0.15, 0.4) * r)
        else:
            angle = rng.uniform(0, math.pi)
            b = a + rng.uniform(4.0, 12.0) * r * np.array([math.cos(angle), math.sin(angle)])
            half = max(0.35, 0.5 * rng.uniform(0.15, 0.3) * r)
        roi = self._roi(np.minimum(a, b) - half - 2, np.maximum(a, b) + half + 2)
        if roi is None:
            return
        n = 1  # a speck needs no exact edge: distance anti-aliasing at pixel centres
        pts = self._samples(roi, n)
        ab = b - a
        t = np.clip(((pts - a) @ ab) / max(1e-12, float(ab @ ab)), 0.0, 1.0) if np.any(ab) else np.zeros(pts.shape[:-1])
        d = np.linalg.norm(pts - (a + t[..., None] * ab), axis=-1)
        cover = np.clip(0.5 - (d - half) * n, 0.0, 1.0).mean(axis=-1)
        cover *= rng.uniform(0.3, 1.0)
        st = self.settings
        u0, v0, u1, v1 = roi
        refl[v0:v1, u0:u1] = refl[v0:v1, u0:u1] * (1.0 - cover) + (st.robot / 255.0) * cover

    def _draw_marker(self, m: Marker, dictionary: str) -> None:
        """The marker's modules inside a white quiet zone one module wide, drawn with each
        sub-sample's square footprint box-filtered over the module grid (edges exact to a few
        hundredths of a pixel: the calibration's corners are fitted to them)."""
        bits = marker_bits(m.id, dictionary)
        n = bits.shape[0]
        # modules: an outer ring of floor, the quiet zone, then the marker (row 0 at its top, +y)
        grid = np.full((n + 4, n + 4), self.settings.floor / 255.0)
        grid[1:-1, 1:-1] = 1.0
        grid[2:-2, 2:-2] = bits
        module = m.size / n  # [m]
        side = module * (n + 4)
        uv = self.camera.to_pixel(Marker(m.id, m.x, m.y, side, m.yaw).corners())
        if not np.all(np.isfinite(uv)):
            return
        roi = self._roi(uv.min(axis=0), uv.max(axis=0))
        if roi is None:
            return
        ss = self.settings.supersample
        xy = self.camera.to_map(self._samples(roi, ss)) - np.array([m.x, m.y])
        c, s = math.cos(m.yaw), math.sin(m.yaw)
        # sample positions in module units from the grid's top-left corner
        gx = (xy[..., 0] * c + xy[..., 1] * s) / module + 0.5 * (n + 4)
        gy = 0.5 * (n + 4) - (-xy[..., 0] * s + xy[..., 1] * c) / module
        centre = self.camera.to_map(np.array([(roi[0] + roi[2]) / 2.0, (roi[1] + roi[3]) / 2.0]))
        delta = 1.0 / (ss * float(self.camera.pixels_per_metre_at(centre)) * module)  # footprint [modules]
        inside = (gx >= 0) & (gx < n + 4) & (gy >= 0) & (gy < n + 4)

        def split(g: FloatArray) -> tuple[IntArray, FloatArray]:
            """The cell left of the footprint's right half, and the footprint's share beyond it."""
            j1 = np.floor(g + 0.5 * delta).astype(int)
            return j1 - 1, np.clip((g + 0.5 * delta - j1) / delta, 0.0, 1.0)

        (j0, wx), (i0, wy) = split(gx), split(gy)
        value = np.zeros(gx.shape)
        for di, fy in ((0, 1.0 - wy), (1, wy)):
            for dj, fx in ((0, 1.0 - wx), (1, wx)):
                value += fy * fx * grid[np.clip(i0 + di, 0, n + 3), np.clip(j0 + dj, 0, n + 3)]
        frac = np.mean(inside, axis=-1)
        mean_in = np.where(inside, value, 0.0).sum(axis=-1) / np.maximum(1, inside.sum(axis=-1))
        u0, v0, u1, v1 = roi
        floor = self.floor
        floor[v0:v1, u0:u1] = floor[v0:v1, u0:u1] * (1.0 - frac) + mean_in * frac


def simulator_renderer(camera: PlaneCamera, body_radius: FloatArray, illumination: float, pixel_noise: float,
                       specks: int, seed: int, markers: Sequence[float] = ()) -> Renderer:
    """The simulator's renderer of its ``camera_*`` parameters (``markers``: 5 numbers a marker, as
    ``camera_markers``); ValueError naming the bad parameter (markers without OpenCV too)."""
    settings = RenderSettings(illumination=illumination, pixel_noise=pixel_noise, specks=specks, seed=seed)
    flat = markers_from_flat(list(markers))
    try:
        return Renderer(camera, body_radius, settings, flat)
    except ImportError as exc:  # markers need OpenCV
        raise ValueError(f"camera_markers: {exc}") from None

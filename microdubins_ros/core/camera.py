"""A camera model: positions only, noisy, with dropouts, unordered, stamped at exposure, late.

Exposures are on a fixed grid of sim time (multiples of 1/rate).  A frame holds each robot's
position plus N(0, σ²) per axis, each robot missing with probability ``dropout``, in a random
order (a camera does not know which blob is which robot), and **no heading**.  It is stamped
with its exposure instant and released ``latency`` later.  One seeded generator draws
everything, so a run is reproducible for a given sequence of exposures.  The same schedule
serves a rendered camera: ``capture`` queues the exact scene of an exposure (states, turn rates,
which robots are occluded) and ``render_scene`` draws it (``core.render``) when it is released.
ROS-free.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .render import Renderer, exposure_positions, smear_substeps
from .units import NS_PER_S, BoolArray, FloatArray


@dataclass(frozen=True)
class CameraModel:
    """Camera settings: rate [Hz] (0 = no camera), latency [s], position noise std [m],
    dropout probability per robot per frame, and the seed of its generator."""

    rate: float = 0.0
    latency: float = 0.0
    position_std: float = 0.0
    dropout: float = 0.0
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return self.rate > 0.0

    @property
    def period_ns(self) -> int:
        return max(1, int(round(NS_PER_S / self.rate)))

    @property
    def latency_ns(self) -> int:
        return int(round(self.latency * NS_PER_S))


def simulator_camera(rate: float, image_rate: float, latency: float, position_std: float, dropout: float,
                     seed: int) -> CameraModel:
    """The simulator's camera: detections at ``rate`` or rendered frames at ``image_rate`` (rates 0: none);
    a rendered camera has no position noise (its pixels have).  ValueError for both rates > 0."""
    if image_rate > 0.0 and rate > 0.0:
        raise ValueError("camera_rate and camera_image_rate are both > 0: the simulator's camera publishes "
                         "either detections or images (set one of them to 0)")
    if image_rate > 0.0:
        return CameraModel(image_rate, latency, 0.0, dropout, seed)
    return CameraModel(rate, latency, position_std, dropout, seed)


@dataclass(frozen=True)
class Scene:
    """What a rendered frame shows: the exact states (N, 3) at its exposure, each robot's turn
    rate [rad/s] under the field in effect then, and which robots are seen (not occluded)."""

    states: FloatArray
    turn_rate: FloatArray
    visible: BoolArray


@dataclass
class Frame:
    """One exposure: its stamp, when it is released, the detected positions (M, 2) and, for a
    rendered camera, the scene to draw and, once drawn, its pixels."""

    stamp_ns: int
    release_ns: int
    positions: FloatArray
    scene: Scene | None = None
    pixels: np.ndarray | None = None


class Camera:
    """Exposure schedule, frame generation and the queue of frames not yet released."""

    def __init__(self, model: CameraModel, start_ns: int) -> None:
        if not model.enabled:
            raise ValueError("camera rate must be > 0")
        if not 0.0 <= model.dropout <= 1.0:
            raise ValueError(f"camera dropout must be in [0, 1], got {model.dropout}")
        self.model = model
        self.rng = np.random.default_rng(model.seed)
        period = model.period_ns
        self.next_exposure_ns = (int(start_ns) // period + 1) * period
        self.pending: deque[Frame] = deque()

    def exposures_until(self, t_ns: int) -> list[int]:
        """Exposure instants due by ``t_ns`` not yet taken (the caller takes each with ``expose``)."""
        out = []
        t = self.next_exposure_ns
        while t <= t_ns:
            out.append(t)
            t += self.model.period_ns
        return out

    def expose(self, stamp_ns: int, positions: FloatArray) -> Frame:
        """Take the exposure at ``stamp_ns`` of the exact ``positions`` (N, 2); queued for release."""
        m = self.model
        xy = np.asarray(positions, dtype=float)[:, :2]
        det = xy[self._seen(xy.shape[0])]
        if m.position_std > 0.0:
            det = det + self.rng.normal(0.0, m.position_std, det.shape)
        det = det[self.rng.permutation(det.shape[0])]
        return self._queue(Frame(int(stamp_ns), int(stamp_ns) + m.latency_ns, det))

    def capture(self, stamp_ns: int, states: FloatArray, turn_rate: FloatArray) -> Frame:
        """Take the exposure at ``stamp_ns`` for rendering: the exact ``states`` (N, 3) and turn
        rates (N,), each robot occluded with probability ``dropout`` (no position noise and no
        shuffling: the image is the measurement); queued for release."""
        s = np.array(states, dtype=float).reshape(-1, 3)
        seen = self._seen(s.shape[0])
        scene = Scene(s, np.broadcast_to(np.asarray(turn_rate, dtype=float), (s.shape[0],)).copy(), seen)
        return self._queue(Frame(int(stamp_ns), int(stamp_ns) + self.model.latency_ns, s[seen, :2], scene))

    def _seen(self, n: int) -> BoolArray:
        d = self.model.dropout
        seen: BoolArray = self.rng.random(n) >= d if d > 0.0 else np.ones(n, bool)
        return seen

    def _queue(self, frame: Frame) -> Frame:
        self.pending.append(frame)
        self.next_exposure_ns = max(self.next_exposure_ns, frame.stamp_ns + self.model.period_ns)
        return frame

    def release(self, t_ns: int) -> list[Frame]:
        """Frames whose release time has come by ``t_ns``, oldest first."""
        out = []
        while self.pending and self.pending[0].release_ns <= t_ns:
            out.append(self.pending.popleft())
        return out

    def next_release_ns(self) -> int:
        """When the next frame is due out: the oldest pending one, else the next exposure's."""
        if self.pending:
            return self.pending[0].release_ns
        return self.next_exposure_ns + self.model.latency_ns

    def clear(self) -> None:
        """Drop the frames not yet released (e.g. on reset)."""
        self.pending.clear()


def render_scene(renderer: Renderer, scene: Scene, radius: FloatArray, exposure: float) -> np.ndarray:
    """The mono8 frame of ``scene``: each robot smeared along its arc of turning ``radius`` [m]
    over the ``exposure`` [s] centred on the stamp (the field taken as constant during it), fine
    enough that no robot moves more than the renderer's ``max_substep_px`` between sub-steps."""
    k = smear_substeps(renderer.camera, scene.states, radius, scene.turn_rate, exposure,
                       renderer.settings.max_substep_px)
    return renderer.render(exposure_positions(scene.states, radius, scene.turn_rate, exposure, k), scene.visible)


def warm_up(renderer: Renderer, states: FloatArray, radius: FloatArray, exposure: float) -> None:
    """Render one still frame of ``states`` (N, 3), as the simulator does at start-up (OpenCV's import,
    the first frame's cost); it draws from the renderer's generator like any frame, so a runner that
    renders the same frames must take it too."""
    n = np.asarray(states).reshape(-1, 3).shape[0]
    render_scene(renderer, Scene(np.asarray(states, dtype=float), np.zeros(n), np.ones(n, bool)), radius, exposure)

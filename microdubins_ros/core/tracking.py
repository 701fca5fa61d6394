"""Tracking robots from unordered position detections and the known field: (x, y, α) and q/m.

A camera gives positions only.  Each robot's state is (x, y, α, k), where k is the ratio of its
true q/m to the configured one (a robot turns by ``k (q/m) ∫Bz dt``); the field history
(``core.coil.LaggedField``: the applied set-points and the coil lag) is known, so between frames
every robot moves on exact arcs and an extended Kalman filter predicts it exactly, with the
arc's Jacobian.  Detections are assigned to robots by the Hungarian method on the Mahalanobis
distance to the predicted positions, with a gate.

The heading is unknown until the robot has moved: until then α is the configured one carried
by the known turn (``α_0 + k (q/m) ψ``) with its prior variance, and position updates do not
touch α or k (a Schmidt "consider" update, so a wrong prior cannot corrupt them).  Once the
robot has turned ``acquire_turn`` radians (nominal) it is *acquired*: its stored detections are
fitted in closed form (positions along an arc are the canonical path of α = 0 rotated by α_0 and
shifted: a 2-D Procrustes problem for each k, k by a 1-D search), and the fit's state and
covariance start the full filter.

A track with no assigned detection for ``track_timeout`` seconds (or none yet) is *lost*: its
state is no measurement.  A lost track re-acquires from the detections no track claimed, when
the match is unambiguous (``core.reacquire``) for ``reacquire_frames`` frames in a row: its
position is reset to the detection, its heading and q/m are unknown again.  ROS-free.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from .coil import LaggedField
from .model import wrap_angle
from .propagation import arc
from .reacquire import Candidates, unambiguous_match
from .units import NS_PER_S, BoolArray, FloatArray, IntArray

K_MIN, K_MAX = 0.2, 5.0  # bounds of the q/m ratio estimate


@dataclass(frozen=True)
class TrackerSettings:
    """Noise model and thresholds of the tracker (SI units)."""

    position_std: float = 0.01            # camera noise per axis [m]
    gate: float = 5.0                     # association gate [Mahalanobis σ]
    initial_position_std: float = 0.25    # prior std of the configured positions [m]
    initial_heading_std: float = math.pi  # prior std of the configured heading [rad] (π: unknown)
    charge_to_mass_std: float = 0.1       # prior relative std of q/m
    position_process_std: float = 0.002   # [m per √rad of nominal turn]
    heading_process_std: float = 0.01     # [rad per √rad of nominal turn]
    charge_to_mass_process_std: float = 1e-3  # [per √rad of nominal turn]
    acquire_turn: float = 0.5             # nominal turn [rad] seen before the heading is fitted
    history: int = 200                    # detections kept per robot until it is acquired
    fits_per_frame: int = 4               # heading fits (~3 ms each) at most per frame; the rest wait
    track_timeout: float = 0.5            # [s] without an assigned detection before a track is lost
    reacquire_frames: int = 3             # frames in a row an unambiguous match must persist
    reacquire_ratio: float = 2.0          # second-best match at least this many times the best [m/m]


def arc_jacobian(state: FloatArray, radius: FloatArray, nominal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """States (N, 4: x, y, α, k) after turning by ``k · nominal`` [rad], and the Jacobians (N, 4, 4)."""
    x, y, a, k = state.T
    d = k * nominal
    half = 0.5 * np.abs(d)
    chord = 2.0 * radius * np.sin(half)
    mid = a + 0.5 * d
    sm, cm = np.sin(mid), np.cos(mid)
    dchord_dk = nominal * radius * np.cos(half) * np.sign(d)
    out = np.empty(state.shape[:1] + (4,))
    out[:, 0], out[:, 1], out[:, 2], out[:, 3] = x + chord * sm, y - chord * cm, a + d, k
    jac = np.zeros(state.shape[:1] + (4, 4))
    jac[:, 0, 0] = jac[:, 1, 1] = jac[:, 2, 2] = jac[:, 3, 3] = 1.0
    jac[:, 0, 2] = chord * cm
    jac[:, 1, 2] = chord * sm
    jac[:, 0, 3] = dchord_dk * sm + chord * cm * 0.5 * nominal
    jac[:, 1, 3] = -dchord_dk * cm + chord * sm * 0.5 * nominal
    jac[:, 2, 3] = nominal
    return out, jac


def associate(predicted: FloatArray, innovation_cov: FloatArray, detections: FloatArray,
              gate: float, inverse: FloatArray | None = None) -> IntArray:
    """Index of the detection assigned to each robot (−1: none): minimum total squared
    Mahalanobis distance, pairs beyond ``gate`` σ never assigned (``inverse``: the covariances'
    inverses, when the caller has them)."""
    n, m = predicted.shape[0], detections.shape[0]
    out = np.full(n, -1, dtype=int)
    if n == 0 or m == 0:
        return out
    inv = np.linalg.inv(innovation_cov) if inverse is None else inverse   # (N, 2, 2)
    diff = detections[None, :, :] - predicted[:, None, :]      # (N, M, 2)
    d2 = np.einsum("nmi,nij,nmj->nm", diff, inv, diff)
    big = gate * gate
    if n == 1:   # one robot: the nearest detection is the assignment (no Hungarian method needed)
        j = int(np.argmin(d2[0]))
        if d2[0, j] <= big:
            out[0] = j
        return out
    cost = np.where(d2 <= big, d2, big * 1e3 + d2)
    rows, cols = linear_sum_assignment(cost)
    ok = d2[rows, cols] <= big
    out[rows[ok]] = cols[ok]
    return out


def fit_heading(times: IntArray, positions: FloatArray, field: LaggedField, radius: float,
                charge_to_mass: float, k_bounds: tuple[float, float] = (0.5, 1.5)
                ) -> tuple[FloatArray, float, FloatArray]:
    """Least-squares (x0, y0, α0, k) of one robot from detections at ``times`` [ns] (sorted)
    under the known field; returns (state x, y, α, k at the last time, RMS residual [m],
    parameter covariance (4, 4) per unit measurement variance).

    Positions along the known turns are the canonical path (start (0, 0), α = 0) rotated by α0
    and shifted by (x0, y0): for each k a 2-D Procrustes fit; k by a grid and a finer grid.
    """
    pieces = [np.array(field.pieces(int(a), int(b))) * charge_to_mass
              for a, b in zip(times[:-1], times[1:], strict=True)]

    def canonical(ks: FloatArray) -> FloatArray:
        s = np.zeros((ks.size, 3))
        g = np.zeros((ks.size, times.size, 3))
        for j, ps in enumerate(pieces):
            for p in ps:
                s = arc(s, radius, ks * p)
            g[:, j + 1] = s
        return g

    z = np.asarray(positions, dtype=float)
    zc = z - z.mean(axis=0)

    def residuals(ks: FloatArray) -> tuple[FloatArray, FloatArray]:
        g = canonical(ks)[:, :, :2]
        gc = g - g.mean(axis=1, keepdims=True)
        dot = np.einsum("kni,ni->k", gc, zc)
        cross = np.einsum("kn,n->k", gc[:, :, 0], zc[:, 1]) - np.einsum("kn,n->k", gc[:, :, 1], zc[:, 0])
        res = (zc ** 2).sum() + (gc ** 2).sum(axis=(1, 2)) - 2.0 * np.hypot(dot, cross)
        return res, np.arctan2(cross, dot)

    ks = np.linspace(k_bounds[0], k_bounds[1], 101)
    res, _ = residuals(ks)
    best = ks[int(np.argmin(res))]
    step = ks[1] - ks[0]
    ks = np.linspace(best - step, best + step, 81)
    res, theta = residuals(ks)
    i = int(np.argmin(res))
    k, a0 = float(ks[i]), float(theta[i])
    g = canonical(np.array([k]))[0]
    rot = np.array([[math.cos(a0), -math.sin(a0)], [math.sin(a0), math.cos(a0)]])
    p0 = z.mean(axis=0) - rot @ g[:, :2].mean(axis=0)
    params = np.array([p0[0], p0[1], a0, k])

    def model(par: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted positions (n, 2) and the final state for parameters (x0, y0, α0, k)."""
        gg = canonical(np.array([par[3]]))[0]
        c, s_ = math.cos(par[2]), math.sin(par[2])
        pos = par[:2] + gg[:, :2] @ np.array([[c, s_], [-s_, c]])
        return pos, np.array([pos[-1, 0], pos[-1, 1], par[2] + gg[-1, 2], par[3]])

    pos, final = model(params)
    rms = float(np.sqrt(((pos - z) ** 2).sum(axis=1).mean()))
    jr, jf = np.zeros((z.size, 4)), np.zeros((4, 4))
    for j, h in enumerate((1e-6, 1e-6, 1e-7, 1e-7)):
        dp = np.zeros(4)
        dp[j] = h
        pp, fp = model(params + dp)
        pm, fm = model(params - dp)
        jr[:, j] = (pp - pm).ravel() / (2 * h)
        jf[:, j] = (fp - fm) / (2 * h)
    cov = jf @ np.linalg.pinv(jr.T @ jr) @ jf.T
    return final, rms, cov


class Tracker:
    """EKF of every robot's (x, y, α, k) from unordered position detections and the field."""

    def __init__(self, initial: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                 field: LaggedField, t_ns: int, settings: TrackerSettings = TrackerSettings()) -> None:
        init = np.asarray(initial, dtype=float).reshape(-1, 3)
        n = init.shape[0]
        self.n = n
        self.settings = s = settings
        self.radius = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
        self.charge_to_mass = np.broadcast_to(np.asarray(charge_to_mass, dtype=float), (n,)).copy()
        self.field = field
        self.t_ns = int(t_ns)
        self.x = np.column_stack([init, np.ones(n)])
        self.P = np.zeros((n, 4, 4))
        self.P[:, 0, 0] = self.P[:, 1, 1] = s.initial_position_std ** 2
        self.P[:, 2, 2] = s.initial_heading_std ** 2
        self.P[:, 3, 3] = s.charge_to_mass_std ** 2
        self.acquired = np.zeros(n, dtype=bool)
        self.history: list[deque[tuple[int, float, float]]] = [deque(maxlen=s.history) for _ in range(n)]
        self.last_seen_ns = np.full(n, -1, dtype=np.int64)
        self.frames = 0
        self.associations = 0
        self.candidates = Candidates(n)   # lost tracks' re-acquisition candidates
        # the field is known from this stamp on (None: not yet; a restarted bridge does not know
        # the field in effect until the next change): before it, only a robot at rest re-acquires
        self.field_known_ns: int | None = self.t_ns
        self.reacquired = np.zeros(n, dtype=np.int64)  # re-acquisitions per track

    # -- loss ----------------------------------------------------------------------------------
    def lost(self, t_ns: int) -> BoolArray:
        """Tracks with no assigned detection within ``track_timeout`` before ``t_ns`` (or never)."""
        timeout = int(round(self.settings.track_timeout * NS_PER_S))
        out: BoolArray = (self.last_seen_ns < 0) | (int(t_ns) - self.last_seen_ns > timeout)
        return out

    # -- prediction ----------------------------------------------------------------------------
    def _propagate(self, x: FloatArray, P: FloatArray, t0_ns: int, t1_ns: int) -> tuple[FloatArray, FloatArray]:
        s = self.settings
        loose = ~self.acquired  # heading unknown: the robot may go any way along its path
        any_loose = bool(loose.any())
        q_pos, q_head, q_k = s.position_process_std ** 2, s.heading_process_std ** 2, s.charge_to_mass_process_std ** 2
        for integral in self.field.pieces(t0_ns, t1_ns):
            nominal = self.charge_to_mass * integral
            path = self.radius * np.abs(x[:, 3] * nominal)
            x, F = arc_jacobian(x, self.radius, nominal)
            P = F @ P @ np.swapaxes(F, 1, 2)
            turn = np.abs(nominal)
            P[:, 0, 0] += q_pos * turn
            P[:, 1, 1] += q_pos * turn
            P[:, 2, 2] += q_head * turn
            P[:, 3, 3] += q_k * turn
            if any_loose:
                P[loose, 0, 0] += path[loose] ** 2  # (the linearised heading spread alone is one-sided)
                P[loose, 1, 1] += path[loose] ** 2
        x = x.copy()
        x[:, 2] = wrap_angle(x[:, 2])
        x[:, 3] = np.clip(x[:, 3], K_MIN, K_MAX)
        return x, P

    def predict_to(self, t_ns: int) -> None:
        """Move the filter to ``t_ns`` (no earlier than its time) under the known field."""
        if t_ns > self.t_ns:
            self.x, self.P = self._propagate(self.x, self.P, self.t_ns, t_ns)
            self.t_ns = int(t_ns)

    def predicted(self, t_ns: int) -> tuple[FloatArray, FloatArray]:
        """States (N, 4) and covariances (N, 4, 4) at ``t_ns`` ≥ the filter's time (filter unchanged)."""
        if t_ns <= self.t_ns:
            return self.x.copy(), self.P.copy()
        return self._propagate(self.x.copy(), self.P.copy(), self.t_ns, t_ns)

    # -- measurement ---------------------------------------------------------------------------
    def update(self, stamp_ns: int, detections: FloatArray) -> IntArray | None:
        """One frame: predict to its stamp, assign its detections (M, 2), correct; the assignment
        (detection index per robot, −1 none), or None for a frame older than the filter."""
        if stamp_ns < self.t_ns:
            return None
        self.predict_to(stamp_ns)
        z = np.asarray(detections, dtype=float).reshape(-1, 2)
        s = self.settings
        r2 = s.position_std ** 2
        S = self.P[:, :2, :2] + r2 * np.eye(2)
        S_inv = np.asarray(np.linalg.inv(S), dtype=float)
        lost_before = self.lost(stamp_ns)
        assign = associate(self.x[:, :2], S, z, s.gate, S_inv)
        idx = np.flatnonzero(assign >= 0)
        self.frames += 1
        self.associations += idx.size
        if idx.size:
            P = self.P[idx]
            K = P[:, :, :2] @ S_inv[idx]                        # (n, 4, 2)
            K[~self.acquired[idx], 2:, :] = 0.0                 # consider update before acquisition
            innov = z[assign[idx]] - self.x[idx, :2]
            self.x[idx] += np.einsum("nij,nj->ni", K, innov)
            A = np.broadcast_to(np.eye(4), P.shape).copy()
            A[:, :, :2] -= K
            self.P[idx] = A @ P @ np.swapaxes(A, 1, 2) + r2 * K @ np.swapaxes(K, 1, 2)
            self.last_seen_ns[idx] = stamp_ns
            fits = 0
            for i in idx:
                if not self.acquired[i]:
                    self.history[i].append((int(stamp_ns), float(z[assign[i], 0]), float(z[assign[i], 1])))
                    if fits < s.fits_per_frame:
                        fits += self._try_acquire(int(i))
        self._reacquire(int(stamp_ns), z, assign, lost_before & (assign < 0))
        self.x[:, 2] = wrap_angle(self.x[:, 2])
        return assign

    def _reacquire(self, stamp_ns: int, z: FloatArray, assign: IntArray, lost: BoolArray) -> None:
        """Match the lost tracks to the unclaimed detections; reset a track whose unambiguous
        match persisted ``reacquire_frames`` frames (moving no more than the robot can)."""
        s = self.settings
        tracks = np.flatnonzero(lost)
        n_free = z.shape[0] - int(np.count_nonzero(assign >= 0))  # (each detection is assigned once at most)
        pairs, free = None, None
        if tracks.size and n_free:   # (setdiff1d costs: only when a lost track may take a detection)
            free = np.setdiff1d(np.arange(z.shape[0]), assign[assign >= 0])
            pairs = unambiguous_match(self.x[tracks, :2], z[free], s.reacquire_ratio)
        matched = {} if pairs is None or free is None else {int(tracks[a]): z[free[b]] for a, b in pairs}
        c = self.candidates
        reach = {i: (self._reach(i, c.stamp(i), stamp_ns), self._reach(i, c.anchor(i), stamp_ns)) for i in matched}
        c.observe(stamp_ns, matched, reach, [int(i) for i in tracks],
                  ambiguous=pairs is None and tracks.size > 0 and n_free > 0,
                  counts=(int(tracks.size), n_free))
        settle = int(round(s.track_timeout * NS_PER_S))
        for i in c.ready(s.reacquire_frames, self.field_known_ns, stamp_ns, settle):
            self._reset(i, stamp_ns, matched[i])

    def _reach(self, i: int, t0_ns: int | None, t1_ns: int) -> float:
        """How far [m] robot ``i`` can have moved from ``t0_ns`` to ``t1_ns`` (an arc is no longer than
        R × the turn, the turn at most ``K_MAX`` × nominal), plus the detections' noise."""
        noise = 6.0 * self.settings.position_std
        if t0_ns is None or t1_ns <= t0_ns:
            return noise
        turn = abs(self.charge_to_mass[i]) * sum(abs(p) for p in self.field.pieces(int(t0_ns), int(t1_ns)))
        return float(self.radius[i] * K_MAX * turn + noise)

    def _reset(self, i: int, stamp_ns: int, position: FloatArray) -> None:
        """Track ``i`` restarts at the detection ``position``: heading and q/m unknown (the prior)."""
        s = self.settings
        self.x[i, :2] = position
        self.x[i, 3] = 1.0
        self.P[i] = np.diag([s.position_std ** 2, s.position_std ** 2, s.initial_heading_std ** 2,
                             s.charge_to_mass_std ** 2])
        self.acquired[i] = False
        self.history[i].clear()
        self.history[i].append((int(stamp_ns), float(position[0]), float(position[1])))
        self.last_seen_ns[i] = stamp_ns
        self.reacquired[i] += 1
        self.candidates.clear(i)

    def _try_acquire(self, i: int) -> bool:
        """Fit robot ``i``'s heading and q/m from its detections once it has turned enough;
        whether a fit was computed."""
        s = self.settings
        hist = self.history[i]
        if len(hist) < 5:
            return False
        t0, t1 = hist[0][0], hist[-1][0]
        turned = abs(self.charge_to_mass[i]) * sum(abs(p) for p in self.field.pieces(t0, t1))
        if turned < s.acquire_turn:
            return False
        times = np.array([h[0] for h in hist], dtype=np.int64)
        pos = np.array([(h[1], h[2]) for h in hist])
        final, rms, cov = fit_heading(times, pos, self.field, float(self.radius[i]), float(self.charge_to_mass[i]))
        if rms > 4.0 * max(s.position_std, 1e-6):  # a misassigned detection or an unmodelled motion
            for _ in range(len(hist) // 2):
                hist.popleft()
            return True
        self.x[i] = final
        self.x[i, 2] = wrap_angle(final[2])
        self.P[i] = cov * s.position_std ** 2 + np.diag([1e-12, 1e-12, 1e-10, 1e-10])
        self.acquired[i] = True
        hist.clear()
        return True


def track_frame(tracker: Tracker, field: LaggedField, stamp_ns: int, detections: FloatArray) -> BoolArray | None:
    """One detection frame (M, 2) stamped at exposure ``stamp_ns``: the tracker updated and the
    field history it no longer needs pruned; the lost mask (N,), or None for a frame older than
    the last (ignored).  The tracker bridge node and the closed-loop runner both take frames so."""
    if tracker.update(stamp_ns, detections) is None:
        return None
    oldest = min([h[0][0] for h in tracker.history if h] + [tracker.t_ns])
    field.prune(oldest)
    return tracker.lost(stamp_ns)


def lost_covariance() -> FloatArray:
    """The (4, 4) covariance of a lost track: x, y, α and k unknown (infinite variance)."""
    return np.diag([math.inf] * 4)


def published_estimate(tracker: Tracker, t_ns: int, lost: BoolArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """What the tracker bridge publishes at ``t_ns``: the states (N, 4) predicted from the last
    frame under the known field (NaN x, y, α for the ``lost`` robots), their covariances, and
    each robot's q/m estimate [C/kg] (NaN until acquired, and while lost)."""
    x, P = tracker.predicted(t_ns)
    x[lost, :3] = np.nan
    P[lost] = lost_covariance()
    qm = np.where(tracker.acquired, np.where(lost, np.nan, x[:, 3]) * tracker.charge_to_mass, np.nan)
    return x, P, qm

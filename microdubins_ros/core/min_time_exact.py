"""Closed-form global solution of the paper's minimum-time problem (IV-A) for a given p.

Why this works: at an optimum of the time-scaled problem, extending arc i moves the end point
by ``s_i J (G − C_i)`` (a rotation about the arc's centre C_i), so the KKT conditions put the
centres of all +1 arcs on one line and of all −1 arcs on a parallel line, with the goal G on
the midline.  Every arc after the first therefore sweeps the same angle φ, and G is where the
last arc ends (the paper's θ show it: 3.43, then 1.57, 1.57, 1.57).  Such a zig-zag of k equal
arcs of radius R moves exactly like one arc of radius kR and angle φ (same chord, same length
kRφ), so a candidate optimum is: first arc a on the start circle (centre C1), then one "big"
arc of radius kR whose centre Q = C1 + (k+1)R·u(a) lies on a circle of radius (k+1)R about C1
and must be at distance kR from G.  That is a circle–circle intersection: at most two
candidates for each first direction s and each k ≤ 2p − 1, all evaluated at once with numpy.
The optimum is the best of them (zero-length arcs and merged arcs are smaller k).

Units: radius 1 and turn rate 1 (positions divided by R, time in radians turned, eq. 10).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .units import TWO_PI, FloatArray

_ON_CIRCLE_TOL = 1e-12
#: Arcs at most this long [rad] are zero-length (dropped: their neighbours merge).
ZERO_ARC = 1e-12


@dataclass(frozen=True)
class ClosedFormCandidate:
    """One closed-form candidate: first direction, first arc a, k arcs of φ; T = a + kφ (all in
    the scaled time of a unit robot: radians turned)."""

    first_sign: int
    a: float
    k: int
    phi: float

    @property
    def T(self) -> float:
        return self.a + self.k * self.phi

    def theta(self) -> FloatArray:
        """Arc durations (a, φ, ..., φ) with alternating directions from ``first_sign`` (arcs of at
        most ``ZERO_ARC`` set to 0, so that they merge their neighbours)."""
        th = np.concatenate([[self.a], np.full(self.k, self.phi)])
        return np.where(th > ZERO_ARC, th, 0.0)

    @property
    def arcs(self) -> int:
        """How many arcs of positive length (field-on segments) the candidate has."""
        return int(np.count_nonzero(self.theta()))

    def meets_dwell(self, dwell: float) -> bool:
        """Whether every arc of positive length lasts at least ``dwell`` (scaled time)."""
        th = self.theta()
        return bool(np.all((th == 0.0) | (th >= dwell)))

    def lifted(self, dwell: float) -> FloatArray:
        """θ with every arc shorter than ``dwell`` lengthened by whole turns: the same path end, each arc ≥ dwell."""
        th = self.theta()
        short = (th > 0.0) & (th < dwell)
        lifted: FloatArray = th + np.where(short, TWO_PI * np.ceil((dwell - th) / TWO_PI), 0.0)
        return lifted


def start_centre(x0: float, y0: float, alpha0: float, sign: int) -> FloatArray:
    """Centre of the unit start circle for first direction ``sign`` (model.circle_centre)."""
    return np.array([x0 + sign * math.cos(alpha0), y0 + sign * math.sin(alpha0)])


def candidates(x0: float, y0: float, alpha0: float, gx: float, gy: float,
               max_k: dict[int, int]) -> list[ClosedFormCandidate]:
    """All closed-form candidates; ``max_k[s]`` is the largest k allowed for first direction s."""
    out: list[ClosedFormCandidate] = []
    for s, kmax in max_k.items():
        if kmax < 0:
            continue
        c1 = start_centre(x0, y0, alpha0, s)
        v = np.array([gx, gy]) - c1
        d = math.hypot(v[0], v[1])
        if abs(d - 1.0) <= _ON_CIRCLE_TOL:  # k = 0: the goal is on the start circle
            a = (s * (math.atan2(-s * v[1], -s * v[0]) - alpha0)) % TWO_PI
            out.append(ClosedFormCandidate(s, a, 0, 0.0))
        if kmax < 1 or d < 1.0 - _ON_CIRCLE_TOL or d == 0.0:
            continue
        k = np.arange(1, kmax + 1, dtype=float)
        r1, r2 = k + 1.0, k
        ok = d <= r1 + r2 + _ON_CIRCLE_TOL
        if not np.any(ok):
            continue
        k, r1, r2 = k[ok], r1[ok], r2[ok]
        # Circle(C1, r1) ∩ circle(G, r2): foot of the chord at distance l along v, half-chord h.
        l_ = (d * d + r1 * r1 - r2 * r2) / (2.0 * d)
        h = np.sqrt(np.maximum(r1 * r1 - l_ * l_, 0.0))
        e = v / d
        n = np.array([-e[1], e[0]])
        for side in (1.0, -1.0):
            q = c1[None, :] + l_[:, None] * e[None, :] + side * h[:, None] * n[None, :]
            u = (q - c1[None, :]) / r1[:, None]              # unit: C1 → first switch point
            alpha1 = np.arctan2(-s * u[:, 1], -s * u[:, 0])   # α at the first switch
            a = (s * (alpha1 - alpha0)) % TWO_PI
            w = (np.array([gx, gy])[None, :] - q) / r2[:, None]  # unit: Q → goal
            # Big arc of direction −s from −u to w.
            ang_from = np.arctan2(-u[:, 1], -u[:, 0])
            ang_to = np.arctan2(w[:, 1], w[:, 0])
            phi = (-s * (ang_to - ang_from)) % TWO_PI
            for ai, ki, fi in zip(a, k, phi, strict=True):
                out.append(ClosedFormCandidate(s, float(ai), int(ki), float(fi)))
    return out


def max_arcs_after_first(p: int, free_first: bool) -> dict[int, int]:
    """Largest k per first direction: 2p arcs in all; a −1 start costs θ_1 = 0 unless free."""
    return {1: 2 * p - 1, -1: 2 * p - 1 if free_first else 2 * p - 2}


def best_candidate(x0: float, y0: float, alpha0: float, gx: float, gy: float, p: int,
                   free_first: bool = False, min_dwell: float = 0.0,
                   max_arcs: int | None = None) -> ClosedFormCandidate | None:
    """The minimum-time candidate for switch budget p, or None when no path reaches the goal.

    ``max_arcs`` keeps only candidates with at most that many arcs (still the global optimum:
    an optimum with m arcs is a candidate with k = m − 1).  ``min_dwell`` (scaled time) keeps
    only those whose every arc lasts at least that long: a bound on the candidates, so the
    answer is the global optimum only when it is also the one without ``min_dwell``.
    """
    cands = [c for c in candidates(x0, y0, alpha0, gx, gy, max_arcs_after_first(p, free_first))
             if (max_arcs is None or c.arcs <= max_arcs) and c.meets_dwell(min_dwell)]
    if not cands:
        return None
    return min(cands, key=lambda c: (c.T, c.k))

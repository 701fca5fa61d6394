"""A certified lower bound from pairs of robots that turn at nearly the same rate.

Two robots whose rates differ by Δω move almost as copies: each one's motion, divided by its
R ω e^{iα0}, is W_k = ∫ e^{i ω_k ψ(τ)} dτ along the walk (τ: field-on time), so their targets
fix Δ = W_i − W_j, and the walk can change Δ only where |e^{iω_i ψ} − e^{iω_j ψ}| =
2|sin(Δω ψ / 2)| is not small, i.e. far out on the ψ-line.  For a walk that reaches
M = max |ψ| (docs/planners.md, "Near-identical robots", has the proof):

    T ≥ M + max(0, |Δ| − 2 E(M)) / h(M),   h(M) = 2 sin(min(Δω M / 2, π / 2)),
    E(M) = min(Δω M² / 2, Δω (M / ω_m + 2 / ω_m²), 2 / ω_i + 2 / ω_j),  ω_m = min(ω_i, ω_j),

and E, h grow with M, so on M ∈ [M_k, M_k+1] the right side is at least M_k + max(0, |Δ| −
2 E(M_k+1)) / h(M_k+1): the minimum of that over a grid of intervals covering [0, ∞) (the last
one, [M_K, ∞), bounded by M_K) bounds T with no sampling.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import FloatArray
from .fleet_bound import Robots

#: Pairs valued (those with the largest |Δ| / Δω: the others' bounds are small).
PAIRS = 64
#: Interval ratio of the first pass; the intervals within ``REFINE`` of its minimum are split ``SPLIT`` times.
RATIO = 1.01
REFINE = 1.02
SPLIT = 50
#: The grid spans [M* / SPREAD, M* · SPREAD] around M* = sqrt(|Δ| / Δω) (outside, the bound is larger).
SPREAD = 1e3
#: Relative margin taken off the result for floating-point rounding.
ROUNDING = 1e-9


@dataclass(frozen=True)
class PairBound:
    """The best pair bound [s] and its robots (indices into ``Robots``), or 0 and (−1, −1)."""

    value: float
    i: int = -1
    j: int = -1


def motions(robots: Robots) -> FloatArray:
    """(N,) complex: W_k = i d_k e^{−iα_k0} / (R_k ω_k), what ∫ e^{iω_k ψ} dτ must equal [s]."""
    d = robots.need @ np.array([1.0, 1j])
    w: FloatArray = 1j * d * np.exp(-1j * robots.states[:, 2]) / (robots.radius * robots.omega)
    return w


def _lower(delta: FloatArray, dw: FloatArray, wi: FloatArray, wj: FloatArray, m_lo: FloatArray,
           m_hi: FloatArray) -> FloatArray:
    """Bounds on T over walks with M = max|ψ| in [m_lo, m_hi] (broadcast)."""
    wm = np.minimum(wi, wj)
    e = np.minimum(np.minimum(dw * m_hi ** 2 / 2, dw * (m_hi / wm + 2 / wm ** 2)), 2 / wi + 2 / wj)
    h = 2 * np.sin(np.minimum(dw * m_hi / 2, math.pi / 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        extra = np.where(delta - 2 * e > 0, (delta - 2 * e) / h, 0.0)
    out: FloatArray = m_lo + extra
    return out


def pair_value(delta: float, dw: float, wi: float, wj: float) -> float:
    """The certified bound of one pair: |Δ| [s], Δω > 0, the two rates [rad/s]."""
    if delta <= 0 or dw <= 0:
        return 0.0
    star = math.sqrt(delta / dw)
    k = int(math.ceil(math.log(SPREAD ** 2) / math.log(RATIO)))
    edges = star / SPREAD * RATIO ** np.arange(k + 1)
    lo = np.concatenate([[0.0], edges[:-1]])
    low = _lower(np.float64(delta), np.float64(dw), np.float64(wi), np.float64(wj), lo, edges)
    first = float(min(low.min(), edges[-1]))  # [M_K, ∞): T ≥ M ≥ M_K
    cap = REFINE * first
    redo = np.flatnonzero(low < cap)
    tail = float(edges[-1])  # [M_K, ∞) is never split: its value stays in the minimum
    if redo.size == 0:
        return min(cap, tail) * (1 - ROUNDING)
    step = (edges[redo] - lo[redo]) / SPLIT
    sub = lo[redo][:, None] + step[:, None] * np.arange(SPLIT + 1)[None, :]
    sub[:, -1] = edges[redo]  # the intervals cover [lo, edge] exactly
    fine = _lower(np.float64(delta), np.float64(dw), np.float64(wi), np.float64(wj), sub[:, :-1], sub[:, 1:])
    return min(cap, tail, float(fine.min())) * (1 - ROUNDING)


def pair_bound(robots: Robots, pairs: int = PAIRS) -> PairBound:
    """The largest certified pair bound among the ``pairs`` most nearly identical pairs."""
    n = robots.omega.size
    if n < 2:
        return PairBound(0.0)
    w = motions(robots)
    iu, ju = np.triu_indices(n, 1)
    dw = np.abs(robots.omega[iu] - robots.omega[ju])
    delta = np.abs(w[iu] - w[ju])
    ok = dw > 0
    with np.errstate(divide="ignore"):
        score = np.where(ok, delta / np.where(ok, dw, 1.0), -1.0)
    best = PairBound(0.0)
    for p in np.argsort(-score)[:pairs]:
        if not ok[p]:
            continue
        i, j = int(iu[p]), int(ju[p])
        v = pair_value(float(delta[p]), float(dw[p]), float(robots.omega[i]), float(robots.omega[j]))
        if v > best.value:
            best = PairBound(v, i, j)
    return best

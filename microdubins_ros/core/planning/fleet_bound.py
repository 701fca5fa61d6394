"""A certified lower bound on the minimum time to send N robots each to its own target.

Every schedule is a walk on the ψ-line (``core/psi_walk``).  A walk whose range is [a, b] ∋ 0
traverses the side it reaches first twice and the other once (the *base*), plus any further
multiplicity μ(ψ) ≥ 0 inside the range; displacements are linear in the multiplicity:
Σ_k μ_k c(ψ_k) = d − D_base with columns c(ψ) = (R_i ω_i v(α_i0 + ω_i ψ))_i and cost Σ μ_k.
For a cell of ranges a ∈ [a1, a2], b ∈ [b1, b2] the base of (a2, b1) is certain and mass may
lie anywhere in [a1, b2]: a linear program (HiGHS) per cell.  Its dual λ, scaled so that
λ·c(ψ) ≤ 1 holds on the whole interval (grid maximum plus a Lipschitz term), bounds the cell
from below by weak duality; a branch and bound over cells bounds every walk.
"""
from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from ..psi_walk import interval_displacement

#: Penalty per metre of unmet displacement: keeps the LP feasible (a relaxation, still a bound).
SLACK_COST = 1e3


@dataclass(frozen=True)
class Robots:
    """What the bound needs: start states (N, 3), radii, turn rates ω [rad/s], displacements (N, 2)."""

    states: np.ndarray
    radius: np.ndarray
    omega: np.ndarray
    need: np.ndarray

    def columns(self, psi: np.ndarray) -> np.ndarray:
        """(2N, K): c(ψ_k) for every grid point."""
        alpha = self.states[:, 2][:, None] + self.omega[:, None] * psi[None, :]
        scale = (self.radius * self.omega)[:, None]
        return np.stack([scale * np.sin(alpha), -scale * np.cos(alpha)], axis=1).reshape(-1, psi.size)

    def lipschitz(self, lam: np.ndarray) -> float:
        """A bound on |d/dψ λ·c(ψ)|."""
        per = np.hypot(lam[0::2], lam[1::2])
        return float(np.sum(per * self.radius * self.omega ** 2))

    def base(self, a: float, b: float, a_first: bool) -> tuple[float, np.ndarray]:
        """(length, displacement (N, 2)) of the base walk of range [a, b]."""
        da = interval_displacement(self.states, self.radius, self.omega, a, 0.0)
        db = interval_displacement(self.states, self.radius, self.omega, 0.0, b)
        if a_first:
            return 2.0 * -a + b, 2.0 * da + db
        return 2.0 * b - a, da + 2.0 * db


@dataclass(order=True)
class Cell:
    """Ranges a ∈ [a1, a2] ≤ 0, b ∈ [b1, b2] ≥ 0 with one order; ``lower`` bounds every walk in it."""

    lower: float
    a1: float = field(compare=False)
    a2: float = field(compare=False)
    b1: float = field(compare=False)
    b2: float = field(compare=False)
    a_first: bool = field(compare=False)
    masses: tuple[np.ndarray, np.ndarray] | None = field(default=None, compare=False)


def cell_bound(robots: Robots, a1: float, a2: float, b1: float, b2: float, a_first: bool,
               step: float) -> tuple[float, tuple[np.ndarray, np.ndarray]]:
    """(certified lower bound, (grid ψ, LP masses μ)) of every walk in the cell."""
    length, disp = robots.base(a2, b1, a_first)
    rhs = (robots.need - disp).reshape(-1)
    k = max(2, int(math.ceil((b2 - a1) / step)) + 1)
    psi = np.linspace(a1, b2, k)
    cols = robots.columns(psi)
    m = rhs.size
    # μ ≥ 0 (cost 1 each) and slack s⁺, s⁻ ≥ 0 (cost SLACK_COST each): C μ + s⁺ − s⁻ = rhs
    a_eq = np.hstack([cols, np.eye(m), -np.eye(m)])
    cost = np.concatenate([np.ones(k), np.full(2 * m, SLACK_COST)])
    res = linprog(cost, A_eq=a_eq, b_eq=rhs, bounds=(0, None), method="highs")
    if res.status != 0:
        return length, (psi, np.zeros(k))
    lam = np.asarray(res.eqlin.marginals, dtype=float)
    fine = np.linspace(a1, b2, 8 * k)
    h = (b2 - a1) / max(1, fine.size - 1)
    worst = float(np.max(lam @ robots.columns(fine))) + 0.5 * h * robots.lipschitz(lam)
    value = float(lam @ rhs)
    # λ/max(1, worst) is dual feasible for every ψ in [a1, b2] (and |λ| ≤ SLACK_COST for the slack)
    certified = value / max(1.0, worst) if value > 0 else 0.0
    return length + max(0.0, certified), (psi, np.asarray(res.x[:k]))


@dataclass
class BoundResult:
    """The certified lower bound [s], the open cells with the lowest bounds (with their LP masses),
    the cells explored, and whether the bound reached ``upper`` within the tolerance."""

    lower: float
    best: list[Cell]
    cells: int
    complete: bool


def branch_and_bound(robots: Robots, upper: float, time_limit: float, rel_tol: float = 1e-3,
                     max_cells: int = 20000) -> BoundResult:
    """Lower bound of every walk shorter than ``upper``: split the cell with the lowest bound
    until it is within ``rel_tol`` of ``upper`` or time runs out (then the bound is that cell's)."""
    t_end = time.monotonic() + time_limit
    step = float(np.min(2 * math.pi / robots.omega)) / 48.0

    def make(a1: float, a2: float, b1: float, b2: float, a_first: bool) -> Cell:
        lower, masses = cell_bound(robots, a1, a2, b1, b2, a_first, step)
        return Cell(lower, a1, a2, b1, b2, a_first, masses)

    heap = [make(-upper, 0.0, 0.0, upper, first) for first in (True, False)]
    heapq.heapify(heap)
    explored = len(heap)
    while heap:
        cell = heap[0]
        if cell.lower >= upper * (1 - rel_tol) or time.monotonic() > t_end or explored >= max_cells:
            break
        heapq.heappop(heap)
        wa, wb = cell.a2 - cell.a1, cell.b2 - cell.b1
        if wa >= wb:
            mid = 0.5 * (cell.a1 + cell.a2)
            parts = [(cell.a1, mid, cell.b1, cell.b2), (mid, cell.a2, cell.b1, cell.b2)]
        else:
            mid = 0.5 * (cell.b1 + cell.b2)
            parts = [(cell.a1, cell.a2, cell.b1, mid), (cell.a1, cell.a2, mid, cell.b2)]
        for a1, a2, b1, b2 in parts:
            child = make(a1, a2, b1, b2, cell.a_first)
            explored += 1
            if child.lower < upper:
                heapq.heappush(heap, child)
    lower = min(upper, heap[0].lower) if heap else upper
    return BoundResult(lower, heapq.nsmallest(8, heap), explored,
                       not heap or heap[0].lower >= upper * (1 - rel_tol))

"""A certified lower bound on the minimum time to send N robots each to its own target.

Every schedule is a walk on the ψ-line (``core/psi_walk``).  A walk whose range is [a, b] ∋ 0
traverses the side it reaches first twice and the other once (the *base*), plus any further
multiplicity μ(ψ) ≥ 0 inside the range; displacements are linear in the multiplicity:
Σ_k μ_k c(ψ_k) = d − D_base with columns c(ψ) = (R_i ω_i v(α_i0 + ω_i ψ))_i and cost Σ μ_k.

For one range the linear program (HiGHS) over point masses gives ``range_value``: the length
walks with that range approach as their back-and-forths get finer (a point mass is the limit
of ever smaller zig-zags), so the best range value is the infimum over all walks.  For a cell
of ranges a ∈ [a1, a2], b ∈ [b1, b2] the base of (a2, b1) is certain and mass may lie anywhere
in [a1, b2]; any dual vector λ then bounds the cell by weak duality, λ·rhs / max λ·c(ψ) over
the interval, the maximum certified on a grid by a curvature term.  A best-first branch and
bound over cells brackets the infimum from below and (through range values) from above.
"""
from __future__ import annotations

import heapq
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

try:
    import highspy
except ImportError:  # no rosdep key: a ROS install may lack it; scipy's linprog then solves each LP
    highspy = None  # type: ignore[assignment]  # optional: grid_lp tests for None

from ..psi_walk import interval_displacement
from ..units import FloatArray, IntArray

#: Penalty per metre of unmet displacement: keeps the LP feasible; its dual still certifies.
SLACK_COST = 1e4
#: Unmet displacement [m] below which a range LP counts as feasible.
SLACK_TOL = 1e-9
#: Grid points per shortest turn period in the range LPs: finer grids give better range values,
#: coarser ones cheaper LPs; beyond ``MANY_ROBOTS`` robots (LPs of 2N rows) the cheaper LPs win.
POINTS_PER_PERIOD = 48
POINTS_PER_PERIOD_MANY = 24
MANY_ROBOTS = 10
#: Beyond ``DEVEX_ROBOTS`` robots, fewer still: at N = 50 (spans to 400 s, ~4600 columns at 24) the
#: LPs are most of the time limit; 12 points a period gave the same search 2.5× faster and, within
#: 60 s, gaps of 5.9 % instead of 15.6 % and 100 % instead of 200 % (issue 20, benchmarks.md).
POINTS_PER_PERIOD_LARGE = 12
#: Cells narrower than this share of the LP grid's step are not split (their bound is the grid's:
#: halving them further, down to 1e-6 s, took up to half a search and never raised it).
MIN_WIDTH = 1.0 / 256
#: Dual excess over 1 between grid points that sends the point into the LP (exchange method).
EXCHANGE_TOL = 5e-4
#: Beyond this many robots the range LPs price by Devex instead of Dantzig: at N = 50 (100 rows,
#: ~4600 grid columns) Dantzig's pivots are many and slow (issue 20: 1.5× faster search, same cells).
DEVEX_ROBOTS = 20


@dataclass(frozen=True)
class Robots:
    """What the bound needs: start states (N, 3), radii, turn rates ω [rad/s], displacements (N, 2)."""

    states: FloatArray
    radius: FloatArray
    omega: FloatArray
    need: FloatArray

    @property
    def step(self) -> float:
        """ψ grid spacing of the range LPs [s]."""
        n = self.omega.size
        per = POINTS_PER_PERIOD if n <= MANY_ROBOTS else POINTS_PER_PERIOD_MANY if n <= DEVEX_ROBOTS \
            else POINTS_PER_PERIOD_LARGE
        return float(np.min(2 * math.pi / self.omega)) / per

    def columns(self, psi: FloatArray) -> FloatArray:
        """(2N, K): c(ψ_k) for every grid point."""
        alpha = self.states[:, 2][:, None] + self.omega[:, None] * psi[None, :]
        scale = (self.radius * self.omega)[:, None]
        return np.stack([scale * np.sin(alpha), -scale * np.cos(alpha)], axis=1).reshape(-1, psi.size)

    def curvature(self, lam: FloatArray) -> float:
        """A bound on |d²/dψ² λ·c(ψ)|: each robot's term is R ω |λ_i| sin(ω ψ + φ)."""
        per = np.hypot(lam[0::2], lam[1::2])
        return float(np.sum(per * self.radius * self.omega ** 3))

    def base(self, a: float, b: float, a_first: bool) -> tuple[float, FloatArray]:
        """(length, displacement (N, 2)) of the base walk of range [a, b]."""
        da = interval_displacement(self.states, self.radius, self.omega, a, 0.0)
        db = interval_displacement(self.states, self.radius, self.omega, 0.0, b)
        if a_first:
            return 2.0 * -a + b, 2.0 * da + db
        return 2.0 * b - a, da + 2.0 * db

    def rhs(self, a: float, b: float, a_first: bool) -> tuple[float, FloatArray]:
        """(base length, displacement still needed (2N,)) for range [a, b]."""
        length, disp = self.base(a, b, a_first)
        return length, (self.need - disp).reshape(-1)


@dataclass(frozen=True)
class RangeLP:
    """A solved point-mass LP on [lo, hi]: grid ψ, masses μ, dual λ, cost Σμ, unmet displacement."""

    psi: FloatArray
    mu: FloatArray
    lam: FloatArray
    mass: float
    slack: float


def _highs() -> highspy.Highs:
    """A silent HiGHS instance (the library prints a banner on stdout when the first is made)."""
    global _BANNER_SHOWN
    # a typed view: highspy leaves Highs.__init__ unannotated (no-untyped-call under --strict)
    new_highs: Callable[[], highspy.Highs] = highspy.Highs
    if not _BANNER_SHOWN:
        sys.stdout.flush()
        saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        try:
            h = new_highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(null)
        _BANNER_SHOWN = True
    else:
        h = new_highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)  # these LPs are tiny: a thread pool only adds ~0.08 ms per solve (measured)
    h.setOptionValue("presolve", "off")  # keeps the basis between solves (a hot start)
    h.setOptionValue("solver", "simplex")
    h.setOptionValue("simplex_strategy", 4)  # primal: ~25 pivots from the last basis (dual: up to 120)
    h.setOptionValue("simplex_primal_edge_weight_strategy", 0)  # Dantzig pricing: cheaper pivots here
    h.setOptionValue("simplex_scale_strategy", 0)  # columns are O(1) already: −10–25 % per solve (measured)
    return h


_BANNER_SHOWN = False


class GridLP:
    """One HiGHS model for every range LP of a search: point-mass columns on a fixed ψ grid
    over [−span, span] and penalised slack.  A range switches its columns on through their
    bounds and sets the rows' right-hand side; HiGHS starts each solve from the last basis,
    which makes the thousands of LPs of a search cheap (a few pivots each).

    Columns: the grid (``n0``), the slack s⁺, s⁻ (2N each), then points added later."""

    def __init__(self, robots: Robots, span: float) -> None:
        self.robots = robots
        self.lattice = Lattice(robots)
        k = int(math.ceil(span / robots.step)) + 1
        # numpy's stubs type an int array times a float as floating[Any]; it is float64
        self.psi = cast(FloatArray, np.arange(-k, k + 1) * robots.step)
        self.n0 = self.psi.size
        self.m = m = 2 * robots.need.shape[0]
        self.rows = np.arange(m, dtype=np.int32)
        cols = np.hstack([robots.columns(self.psi), np.eye(m), -np.eye(m)])
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = cols.shape[1], m
        lp.col_cost_ = np.concatenate([np.ones(self.n0), np.full(2 * m, SLACK_COST)])
        lp.col_lower_ = np.zeros(cols.shape[1])
        lp.col_upper_ = np.concatenate([np.zeros(self.n0), np.full(2 * m, highspy.kHighsInf)])
        lp.row_lower_ = np.zeros(m)
        lp.row_upper_ = np.zeros(m)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.arange(0, m * cols.shape[1] + 1, m, dtype=np.int32)
        lp.a_matrix_.index_ = np.tile(self.rows, cols.shape[1])
        lp.a_matrix_.value_ = cols.T.reshape(-1)
        self.h = _highs()
        if robots.omega.size > DEVEX_ROBOTS:
            self.h.setOptionValue("simplex_primal_edge_weight_strategy", 1)
        self.h.passModel(lp)
        self.on = np.zeros(self.n0, dtype=bool)

    def _column(self, i: IntArray) -> NDArray[np.int32]:
        """Model column of grid point i."""
        return np.where(i < self.n0, i, i + 2 * self.m).astype(np.int32)

    def add_points(self, points: FloatArray) -> None:
        """More mass columns (off until a range includes them)."""
        n = points.size
        self.h.addCols(n, np.ones(n), np.zeros(n), np.zeros(n), n * self.m,
                       np.arange(0, n * self.m, self.m, dtype=np.int32), np.tile(self.rows, n),
                       self.robots.columns(points).T.reshape(-1))
        self.psi = np.concatenate([self.psi, points])
        self.on = np.concatenate([self.on, np.zeros(n, dtype=bool)])

    def range_lp(self, lo: float, hi: float, rhs: FloatArray) -> RangeLP:
        """min Σμ s.t. Σ μ_k c(ψ_k) + s⁺ − s⁻ = rhs over the grid points ψ_k ∈ [lo, hi]."""
        want = (self.psi >= lo - 1e-12) & (self.psi <= hi + 1e-12)
        flip = np.flatnonzero(want != self.on)
        if flip.size:
            self.h.changeColsBounds(flip.size, self._column(flip), np.zeros(flip.size),
                                    np.where(want[flip], highspy.kHighsInf, 0.0))
            self.on = want
        # changeRowsBounds is bound at run time but missing from highspy's _core stub
        self.h.changeRowsBounds(self.m, self.rows, rhs, rhs)  # type: ignore[attr-defined]
        self.h.run()
        if self.h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return RangeLP(self.psi[want], np.zeros(int(want.sum())), np.zeros(self.m), math.inf, math.inf)
        sol = self.h.getSolution()
        x = np.asarray(sol.col_value, dtype=float)
        mass = np.concatenate([x[:self.n0], x[self.n0 + 2 * self.m:]])[want]
        return RangeLP(self.psi[want], mass, np.asarray(sol.row_dual, dtype=float), float(mass.sum()),
                       float(x[self.n0:self.n0 + 2 * self.m].sum()))


class ScipyGridLP:
    """``GridLP``'s interface on scipy's linprog (HiGHS too, but a fresh solve each time: several
    times slower), for installs without the ``highspy`` package."""

    def __init__(self, robots: Robots, span: float) -> None:
        self.robots = robots
        self.lattice = Lattice(robots)
        k = int(math.ceil(span / robots.step)) + 1
        # numpy's stubs type an int array times a float as floating[Any]; it is float64
        self.psi = cast(FloatArray, np.arange(-k, k + 1) * robots.step)
        self.m = 2 * robots.need.shape[0]

    def add_points(self, points: FloatArray) -> None:
        """More mass columns."""
        self.psi = np.concatenate([self.psi, points])

    def range_lp(self, lo: float, hi: float, rhs: FloatArray) -> RangeLP:
        """min Σμ s.t. Σ μ_k c(ψ_k) + s⁺ − s⁻ = rhs over the grid points ψ_k ∈ [lo, hi]."""
        psi = self.psi[(self.psi >= lo - 1e-12) & (self.psi <= hi + 1e-12)]
        k, m = psi.size, self.m
        a_eq = np.hstack([self.robots.columns(psi), np.eye(m), -np.eye(m)])
        cost = np.concatenate([np.ones(k), np.full(2 * m, SLACK_COST)])
        res = linprog(cost, A_eq=a_eq, b_eq=rhs, bounds=(0, None), method="highs")
        if res.status != 0:
            return RangeLP(psi, np.zeros(k), np.zeros(m), math.inf, math.inf)
        x = np.asarray(res.x, dtype=float)
        return RangeLP(psi, x[:k], np.asarray(res.eqlin.marginals, dtype=float), float(x[:k].sum()),
                       float(x[k:].sum()))


def grid_lp(robots: Robots, span: float) -> GridLP | ScipyGridLP:
    """The LP engine of a search: one kept HiGHS model if ``highspy`` is installed, else linprog."""
    return GridLP(robots, span) if highspy is not None else ScipyGridLP(robots, span)


class Lattice:
    """The certification grid: ψ = j h (h a quarter of the LP grid's step) with every
    column c(ψ) computed once, so that λ·c over any interval is one matrix product (the
    search certifies thousands of intervals; recomputing their sines took ~15 % of it)."""

    def __init__(self, robots: Robots) -> None:
        self.robots = robots
        self.h = robots.step / 4.0
        self.j0 = 0  # index of the first cached point
        self.cols = np.zeros((2 * robots.need.shape[0], 0))

    def _cover(self, j1: int, j2: int) -> None:
        """Cache the columns of points j1 … j2 (grown to twice what is asked: spans widen)."""
        have = self.j0 + self.cols.shape[1] - 1
        if self.cols.shape[1] and self.j0 <= j1 and j2 <= have:
            return
        lo = min(j1, self.j0) if self.cols.shape[1] else j1
        hi = max(j2, have) if self.cols.shape[1] else j2
        lo, hi = lo - (hi - lo) // 2, hi + (hi - lo) // 2
        self.j0, self.cols = lo, self.robots.columns(np.arange(lo, hi + 1) * self.h)

    def values(self, lam: FloatArray, lo: float, hi: float) -> tuple[FloatArray, FloatArray]:
        """(ψ, λ·c(ψ)) at the lattice points in [lo, hi] and at lo and hi themselves: no two
        neighbours more than h apart."""
        j1, j2 = int(math.ceil(lo / self.h)), int(math.floor(hi / self.h))
        ends = np.array([lo, hi])
        g_ends = lam @ self.robots.columns(ends)
        if j2 < j1:
            return ends, g_ends
        self._cover(j1, j2)
        psi = np.concatenate([[lo], np.arange(j1, j2 + 1) * self.h, [hi]])
        inner = lam @ self.cols[:, j1 - self.j0:j2 - self.j0 + 1]
        return psi, np.concatenate([[g_ends[0]], inner, [g_ends[1]]])


def dual_lp(grid: GridLP | ScipyGridLP, lo: float, hi: float, rhs: FloatArray, lp: RangeLP | None = None,
            rounds: int = 3) -> FloatArray:
    """A dual λ of the LP on [lo, hi] that is (nearly) feasible between grid points too: the
    points where λ·c(ψ) exceeds 1 on the fine grid join the columns and the LP is solved again
    (an exchange method for the semi-infinite LP); ``lp`` is the grid LP if already solved."""
    lp = lp or grid.range_lp(lo, hi, rhs)
    for _ in range(rounds):
        fine, g = grid.lattice.values(lp.lam, lo, hi)
        over = fine[(g > 1.0 + EXCHANGE_TOL) & (g >= np.maximum(np.roll(g, 1), np.roll(g, -1)))]
        if over.size == 0:
            break
        grid.add_points(over)
        lp = grid.range_lp(lo, hi, rhs)
    return lp.lam


def certify(lattice: Lattice, lam: FloatArray, rhs: FloatArray, lo: float, hi: float) -> float:
    """A lower bound on Σμ over every μ ≥ 0 on [lo, hi] (any ψ, not just a grid) meeting rhs.

    Weak duality for the scaled dual λ / w, w ≥ max_ψ λ·c(ψ): between grid points h apart a
    function exceeds the larger end value by at most h²/8 times its curvature bound.
    """
    value = float(lam @ rhs)
    if value <= 0.0:
        return 0.0
    _, g = lattice.values(lam, lo, hi)
    worst = float(np.max(g)) + lattice.h ** 2 / 8.0 * lattice.robots.curvature(lam)
    if not math.isfinite(worst) or not math.isfinite(value):
        return 0.0  # nothing certified
    return value / worst if worst > 0.0 else math.inf


@dataclass(frozen=True)
class Range:
    """A walk range [a, b] and which end comes first; ``value`` is the infimum of its walks [s]."""

    value: float
    a: float
    b: float
    a_first: bool
    lp: RangeLP | None = None


def range_value(grid: GridLP | ScipyGridLP, a: float, b: float, a_first: bool) -> Range:
    """The infimum of walks with exactly range [a, b] (inf when no mass in it meets the targets)."""
    robots = grid.robots
    length, rhs = robots.rhs(a, b, a_first)
    lp = grid.range_lp(a, b, rhs)
    value = length + lp.mass if lp.slack <= SLACK_TOL * max(1.0, float(np.max(robots.radius))) else math.inf
    return Range(value, a, b, a_first, lp)


@dataclass(order=True)
class Cell:
    """Ranges a ∈ [a1, a2] ≤ 0, b ∈ [b1, b2] ≥ 0 with one order; ``lower`` bounds every walk in it."""

    lower: float
    a1: float = field(compare=False)
    a2: float = field(compare=False)
    b1: float = field(compare=False)
    b2: float = field(compare=False)
    a_first: bool = field(compare=False)
    lam: FloatArray | None = field(default=None, compare=False)
    hint: tuple[float, float] | None = field(default=None, compare=False)  # where the LP put its mass

    @property
    def width(self) -> float:
        return max(self.a2 - self.a1, self.b2 - self.b1)


def cell_bound(grid: GridLP | ScipyGridLP, a1: float, a2: float, b1: float, b2: float, a_first: bool,
               lam: FloatArray | None = None, enough: float = math.inf) -> Cell:
    """The cell with its certified bound: from ``lam`` (a parent's dual) alone if given, else
    from its own LP's dual, refined by the exchange method unless it already reaches ``enough``."""
    robots = grid.robots
    length, rhs = robots.rhs(a2, b1, a_first)
    hint = None
    if lam is None:
        lp = grid.range_lp(a1, b2, rhs)
        lam = lp.lam
        support = lp.psi[lp.mu > 1e-9]
        if support.size:  # the range a walk through the LP's masses would have
            hint = (min(a2, float(support.min())), max(b1, float(support.max())))
        bound = certify(grid.lattice, lam, rhs, a1, b2)
        # only then can an exchange prune (its bound ≤ the LP value)
        if length + bound < enough <= length + float(lam @ rhs):
            lam = dual_lp(grid, a1, b2, rhs, lp)
            bound = certify(grid.lattice, lam, rhs, a1, b2)
    else:
        bound = certify(grid.lattice, lam, rhs, a1, b2)
    return Cell(length + bound, a1, a2, b1, b2, a_first, lam, hint)


def _split(cell: Cell) -> list[tuple[float, float, float, float]]:
    """The two halves of a cell along its wider side."""
    if cell.a2 - cell.a1 >= cell.b2 - cell.b1:
        mid = 0.5 * (cell.a1 + cell.a2)
        return [(cell.a1, mid, cell.b1, cell.b2), (mid, cell.a2, cell.b1, cell.b2)]
    mid = 0.5 * (cell.b1 + cell.b2)
    return [(cell.a1, cell.a2, cell.b1, mid), (cell.a1, cell.a2, mid, cell.b2)]


class RangeSearch:
    """Best-first branch and bound over ranges a ∈ [−span, 0], b ∈ [0, span], both orders.

    Each step pops the cell with the lowest bound, values its centre range (an upper bound on
    the infimum) and splits it; cells whose bound reaches the best value (less ``rel_tol``)
    are dropped.  Every walk shorter than ``span`` lies in an open or dropped cell, so
    ``lower`` is certified; ``run`` can be called again to tighten it.  ``floor`` is a bound
    already proved for every walk (by a search with a shorter span): each cell starts from it.
    """

    def __init__(self, robots: Robots, span: float, rel_tol: float = 1e-3, keep: int = 6,
                 min_width: float | None = None, floor: float = 0.0) -> None:
        self.robots, self.span, self.rel_tol, self.keep = robots, span, rel_tol, keep
        self.min_width = robots.step * MIN_WIDTH if min_width is None else min_width
        self.floor = floor
        self.upper = math.inf  # the length of a walk known from elsewhere (a polished schedule)
        self.grid = grid_lp(robots, span)
        self.heap = [cell_bound(self.grid, -span, 0.0, 0.0, span, first) for first in (True, False)]
        for cell in self.heap:
            cell.lower = max(cell.lower, floor)
        heapq.heapify(self.heap)
        self.cells = len(self.heap)
        self.dropped = math.inf  # the lowest bound of a cell dropped without splitting
        self.ranges: list[Range] = []  # the best distinct ranges valued so far, best first

    @property
    def best(self) -> Range | None:
        return self.ranges[0] if self.ranges else None

    @property
    def incumbent(self) -> float:
        """The shortest walk length known: the best range value or ``upper``."""
        return min(self.upper, self.best.value if self.best else math.inf)

    def _target(self) -> float:
        """Cells whose bound reaches this are dropped (walks beyond ``span`` are in no cell)."""
        return min(self.span, self.incumbent) * (1 - self.rel_tol)

    @property
    def lower(self) -> float:
        """Certified: no walk is shorter (walks longer than ``span`` are beyond every cell;
        ``floor`` holds for every walk)."""
        return max(self.floor, min(self.heap[0].lower if self.heap else math.inf, self.dropped, self.span))

    @property
    def complete(self) -> bool:
        """Whether the bound has reached the incumbent within ``rel_tol``."""
        return self.lower >= self.incumbent * (1 - self.rel_tol)

    @property
    def stalled(self) -> bool:
        """Whether the bound can rise no further: a cell split down to ``min_width`` holds it
        (what is left is the LP grid's resolution there; more cells would only repeat it)."""
        return not self.complete and self.dropped <= (self.heap[0].lower if self.heap else math.inf)

    @property
    def exhausted(self) -> bool:
        """Whether every walk shorter than ``span`` is ruled out (a longer span may still help)."""
        return not self.complete and self.lower >= self.span * (1 - self.rel_tol)

    def widened(self, span: float) -> RangeSearch:
        """A search over a longer span that starts from this one's bound and ranges."""
        wider = RangeSearch(self.robots, span, self.rel_tol, self.keep, self.min_width, floor=self.lower)
        wider.upper = self.upper
        for found in self.ranges:
            wider.offer(found)
        return wider

    def offer(self, found: Range) -> None:
        """Keep ``found`` among the best ranges (one per cell of the current split)."""
        if not math.isfinite(found.value):
            return
        self.ranges.append(found)
        self.ranges.sort(key=lambda r: r.value)
        del self.ranges[self.keep:]

    def run(self, seconds: float, until: float | None = None, cells: int | None = None) -> None:
        """Search for ``seconds`` or until complete (or until lower/best ≥ 1 − ``until``, or
        ``cells`` cells have been split: a slice that ends at the same point on any machine)."""
        t_end = time.monotonic() + seconds
        grid = self.grid
        popped = 0
        while self.heap and time.monotonic() < t_end and (cells is None or popped < cells):
            popped += 1
            cell = self.heap[0]
            if cell.lower >= self._target():
                break
            if until is not None and self.best and self.lower >= self.best.value * (1 - until):
                break
            heapq.heappop(self.heap)
            a, b = cell.hint or (0.5 * (cell.a1 + cell.a2), 0.5 * (cell.b1 + cell.b2))
            self.offer(range_value(grid, a, b, cell.a_first))
            if cell.width < self.min_width:
                self.dropped = min(self.dropped, cell.lower)  # a point: nothing left to split
                continue
            for part in _split(cell):
                child = cell_bound(grid, *part, cell.a_first, cell.lam)
                if child.lower < self._target():
                    own = cell_bound(grid, *part, cell.a_first, enough=self._target())  # the parent's was not enough
                    if own.lower > child.lower:
                        child = own
                child.lower = max(child.lower, cell.lower)  # every walk of the child is one of the parent
                self.cells += 1
                if child.lower < self._target():
                    heapq.heappush(self.heap, child)
                else:
                    self.dropped = min(self.dropped, child.lower)

"""A cost-to-go that guides the arena planner's tree: each robot's distance to its target around
the obstacles, on a grid (Dijkstra over 8-neighbour cells whose centre keeps the body clear).

Only a heuristic (the search's ordering); the lower bound on T is ``arena_bound``'s exact
visibility graph, not this grid.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..units import FloatArray
from .arena_geometry import Obstacles, body_radius
from .problem import Problem

#: Grid cells per turning radius R (the largest), and the most cells along a side.
CELLS_PER_R = 6
MAX_SIDE = 240


class Guide:
    """``cost(states)``: max over targeted robots of (grid distance to target) / (R ω) [s], plus a
    tenth of their mean (ties broken towards every robot's progress)."""

    def __init__(self, problem: Problem, obstacles: Obstacles, region: FloatArray) -> None:
        assert problem.goals is not None
        self.problem = problem
        lo, hi = np.asarray(region[:2], dtype=float), np.asarray(region[2:], dtype=float)
        h = max(float(problem.radius.max()) / CELLS_PER_R, float(np.max(hi - lo)) / MAX_SIDE)
        nx, ny = (np.ceil((hi - lo) / h).astype(int) + 1)
        self.lo, self.h, self.shape = lo, h, (int(nx), int(ny))
        xs, ys = lo[0] + h * np.arange(nx), lo[1] + h * np.arange(ny)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        centres = np.c_[gx.ravel(), gy.ravel()]
        clear = obstacles.clearance(centres) if obstacles.count else np.full(centres.shape[0], np.inf)
        body = body_radius(problem)
        self.fields: dict[int, FloatArray] = {}
        speed = problem.radius * problem.omega
        self.speed = speed
        cache: dict[float, csr_matrix] = {}
        for j in np.flatnonzero(problem.targeted):
            r = float(body[j])
            if r not in cache:
                cache[r] = self._graph(clear >= r)
            goal = self._cell(problem.goals[j][None])[0]
            self.fields[int(j)] = dijkstra(cache[r], indices=goal)

    def _graph(self, free: np.ndarray) -> csr_matrix:
        nx, ny = self.shape
        idx = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, w = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            x0, x1, y0, y1 = max(0, -dx), nx - max(0, dx), max(0, -dy), ny - max(0, dy)
            a, b = idx[x0:x1, y0:y1], idx[x0 + dx:x1 + dx, y0 + dy:y1 + dy]
            ok = free[a.ravel()] & free[b.ravel()]
            rows.append(a.ravel()[ok])
            cols.append(b.ravel()[ok])
            w.append(np.full(int(ok.sum()), self.h * float(np.hypot(dx, dy))))
        r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        n = nx * ny
        return csr_matrix((np.r_[ww, ww], (np.r_[r, c], np.r_[c, r])), shape=(n, n))

    def _cell(self, xy: FloatArray) -> np.ndarray:
        k = np.rint((np.asarray(xy, dtype=float) - self.lo) / self.h).astype(int)
        k[:, 0] = np.clip(k[:, 0], 0, self.shape[0] - 1)
        k[:, 1] = np.clip(k[:, 1], 0, self.shape[1] - 1)
        out: np.ndarray = k[:, 0] * self.shape[1] + k[:, 1]
        return out

    def cost(self, states: FloatArray) -> float:
        """The cost-to-go of every robot's position in ``states`` (N, 3) [s]; inf off the free grid."""
        return float(self.costs(np.asarray(states)[None])[0])

    def costs(self, states: FloatArray) -> FloatArray:
        """``cost`` of each of several fleet states (C, N, 3) at once, (C,) [s]."""
        s = np.asarray(states, dtype=float)
        v = np.stack([f[self._cell(s[:, j, :2])] / float(self.speed[j]) for j, f in self.fields.items()], axis=1)
        out: FloatArray = v.max(axis=1) + 0.1 * v.mean(axis=1)
        return out

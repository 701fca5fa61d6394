"""Sampled clearance from an arena's obstacles, for planners: signed distances and their gradients.

An arena (``core/arena.py``: polygons with CCW ``vertices`` (k, 2), circles with ``center`` and
``radius``, occupied map cells as rectangles ``boxes()`` (M, 4) of x_min, y_min, x_max, y_max) is
seen here as a list of obstacles, each with a signed distance d(p) [m] (< 0 inside) whose
gradient is the unit vector away from the nearest boundary point.  These are for search and
for the SLSQP rows of the mender (``arena_mend``) only: whether a schedule is clear is decided
by ``problem.limits.violation``, the exact check on the arcs.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..units import FloatArray, IntArray
from .problem import Problem


def arena_of(problem: Problem) -> Any | None:
    """``problem.limits.arena`` when it holds any obstacle or occupied cell, else None."""
    arena = getattr(problem.limits, "arena", None)
    if arena is None:
        return None
    if len(getattr(arena, "polygons", ())) or len(getattr(arena, "circles", ())):
        return arena
    return arena if len(arena_boxes(arena)) else None


def arena_boxes(arena: Any) -> FloatArray:
    """The arena's occupied map cells as rectangles (M, 4) [m] (none without a map)."""
    boxes = getattr(arena, "boxes", None)
    out = np.zeros((0, 4)) if boxes is None else np.asarray(boxes(), dtype=float).reshape(-1, 4)
    return out


def body_radius(problem: Problem) -> FloatArray:
    """Each robot's body radius (N,) [m] (0: a point, when the problem has none)."""
    r = getattr(problem, "body_radius", None)
    return np.zeros(problem.n) if r is None else np.broadcast_to(np.asarray(r, dtype=float), (problem.n,)).copy()


@dataclass(frozen=True)
class Obstacles:
    """Every obstacle of an arena for vectorised distances: polygon edges (E, 2, 2) with the
    polygon of each edge, circles (C, 3) (x, y, r) and boxes (B, 4)."""

    edges: FloatArray
    edge_of: IntArray
    polygons: int
    circles: FloatArray
    boxes: FloatArray

    @classmethod
    def of(cls, arena: Any) -> Obstacles:
        edges, owner = [], []
        polys = list(getattr(arena, "polygons", ()))
        for k, poly in enumerate(polys):
            v = np.asarray(poly.vertices, dtype=float).reshape(-1, 2)
            edges.append(np.stack([v, np.roll(v, -1, axis=0)], axis=1))
            owner.append(np.full(v.shape[0], k))
        circles = np.array([[*np.asarray(c.center, dtype=float), float(c.radius)]
                            for c in getattr(arena, "circles", ())]).reshape(-1, 3)
        return cls(np.concatenate(edges) if edges else np.zeros((0, 2, 2)),
                   np.concatenate(owner) if owner else np.zeros(0, dtype=int), len(polys), circles,
                   arena_boxes(arena))

    @property
    def count(self) -> int:
        """How many obstacles: polygons, then circles, then boxes (the column order of ``distances``)."""
        return int(self.polygons + self.circles.shape[0] + self.boxes.shape[0])

    def distances(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Signed distance (K, O) [m] of each point (K, 2) to each obstacle, and its gradient (K, O, 2)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        parts = [f(p) for f, count in ((self._polygons, self.polygons), (self._circles, self.circles.shape[0]),
                                       (self._boxes, self.boxes.shape[0])) if count]
        if not parts:
            return np.zeros((p.shape[0], 0)), np.zeros((p.shape[0], 0, 2))
        return np.concatenate([d for d, _ in parts], axis=1), np.concatenate([g for _, g in parts], axis=1)

    def clearance(self, points: FloatArray) -> FloatArray:
        """The smallest signed distance (K,) [m] of each point to any obstacle (inf without any)."""
        d, _ = self.distances(points)
        out: FloatArray = np.min(d, axis=1, initial=np.inf)
        return out

    def _polygons(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        k = p.shape[0]
        if self.polygons == 0:
            return np.zeros((k, 0)), np.zeros((k, 0, 2))
        a, b = self.padded[..., 0, :], self.padded[..., 1, :]               # (P, E, 2)
        ab = b - a
        ll = np.maximum(np.einsum("pej,pej->pe", ab, ab), 1e-300)
        rel = p[:, None, None, :] - a[None]                                  # (K, P, E, 2)
        s = np.clip(np.einsum("kpej,pej->kpe", rel, ab) / ll, 0.0, 1.0)
        diff = rel - s[..., None] * ab[None]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        e = np.argmin(dist, axis=2)                                          # (K, P)
        d = np.take_along_axis(dist, e[..., None], axis=2)[..., 0]
        g = np.take_along_axis(diff, e[..., None, None], axis=2)[:, :, 0] / np.maximum(d, 1e-300)[..., None]
        # even-odd crossings of a ray to +x (the padding's degenerate edges never straddle)
        ya, yb = a[None, ..., 1], b[None, ..., 1]
        py, px = p[:, 1, None, None], p[:, 0, None, None]
        straddle = (ya > py) != (yb > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[None, ..., 0] + (py - ya) * ab[None, ..., 0] / (yb - ya)
        inside = np.count_nonzero(straddle & (px < xc), axis=2) % 2 == 1
        sign = np.where(inside, -1.0, 1.0)
        return d * sign, g * sign[..., None]

    @property
    def padded(self) -> FloatArray:
        """Polygon edges (P, E, 2, 2), each polygon padded to the longest by degenerate edges at its
        first vertex (they change no distance and cross no ray)."""
        cached = self.__dict__.get("_padded")
        if cached is None:
            counts = np.bincount(self.edge_of, minlength=self.polygons)
            out = np.empty((self.polygons, int(counts.max()), 2, 2))
            for j in range(self.polygons):
                e = self.edges[self.edge_of == j]
                out[j, :e.shape[0]] = e
                out[j, e.shape[0]:] = e[0, 0]
            object.__setattr__(self, "_padded", out)
            cached = out
        result: FloatArray = cached
        return result

    def _circles(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        c = self.circles
        diff = p[:, None, :] - c[None, :, :2]
        r = np.hypot(diff[..., 0], diff[..., 1])
        return r - c[None, :, 2], diff / np.maximum(r, 1e-300)[..., None]

    def _boxes(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        b = self.boxes
        x, y = p[:, 0:1], p[:, 1:2]
        dx = np.maximum(np.maximum(b[None, :, 0] - x, x - b[None, :, 2]), 0.0)
        dy = np.maximum(np.maximum(b[None, :, 1] - y, y - b[None, :, 3]), 0.0)
        sx = np.where(x < b[None, :, 0], -1.0, 1.0)
        sy = np.where(y < b[None, :, 1], -1.0, 1.0)
        out = np.hypot(dx, dy)
        g = np.stack([sx * dx, sy * dy], axis=-1) / np.maximum(out, 1e-300)[..., None]
        # inside: minus the distance to the nearest side, gradient towards it
        sides = np.stack([x - b[None, :, 0], y - b[None, :, 1], b[None, :, 2] - x, b[None, :, 3] - y], axis=-1)
        k = np.argmin(sides, axis=-1)
        inner = -np.take_along_axis(sides, k[..., None], axis=-1)[..., 0]
        normals = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
        inside = out <= 0.0
        return np.where(inside, inner, out), np.where(inside[..., None], normals[k], g)

"""A lower bound on T among obstacles: each robot's shortest path around them at its speed R·ω.

A robot's centre must keep its body radius r from every obstacle (and from the workspace's
edges), so its path avoids the obstacles inflated by r.  The shortest such path from its start
to its target is a polyline through the inflated obstacles' vertices (a visibility graph,
Dijkstra by ``scipy.sparse.csgraph``); at its speed R·ω no schedule brings it there sooner.

Shapely approximates the inflation by polygons; the bound stays valid because every obstacle
used here lies *inside* its true inflation (circles are inscribed polygons, the buffer distance
is r cos(π / 2n) for n segments per quarter circle, whatever side of the arcs shapely puts its
vertices): fewer or smaller obstacles only shorten the shortest path.  Edges are tested against
the obstacles shrunk by a hair more, so that a path grazing a vertex is not cut by rounding.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Point
from shapely.geometry import Polygon as ShapelyPolygon

from ..units import FloatArray
from .arena_geometry import arena_boxes, body_radius
from .problem import Problem

#: Segments per quarter circle of the polygons standing for circles and round buffers.
QUAD_SEGS = 4
#: Edges are tested against the obstacles shrunk by this much more [relative to the scene's size].
GRAZE = 1e-9


@dataclass(frozen=True)
class PathBound:
    """Each robot's shortest obstacle-avoiding path length [m] (nan: no target; inf: no path) and
    the bound it gives on T [s] (``times``); ``T`` the largest, ``robot`` whose (0-based)."""

    lengths: FloatArray
    times: FloatArray

    @property
    def T(self) -> float:
        t = self.times[np.isfinite(self.lengths) | np.isinf(self.lengths)]
        return float(np.max(t, initial=0.0))

    @property
    def robot(self) -> int:
        t = np.where(np.isnan(self.times), -np.inf, self.times)
        return int(np.argmax(t))

    def blocked(self) -> int | None:
        """The first robot (0-based) with no path at all, or None."""
        bad = np.flatnonzero(np.isinf(self.lengths))
        return int(bad[0]) if bad.size else None


def obstacle_shapes(arena: Any) -> list[Any]:
    """The arena's obstacles as shapely polygons, each inside the true one (circles inscribed)."""
    shapes: list[Any] = [ShapelyPolygon(np.asarray(p.vertices, dtype=float)) for p in getattr(arena, "polygons", ())]
    shapes += [Point(*np.asarray(c.center, dtype=float)).buffer(float(c.radius), quad_segs=QUAD_SEGS)
               for c in getattr(arena, "circles", ())]
    shapes += list(shapely.box(*arena_boxes(arena).T)) if len(arena_boxes(arena)) else []
    return [s if s.is_valid else s.buffer(0) for s in shapes]


def inflated(shapes: list[Any], r: float) -> Any:
    """The union of ``shapes`` grown by r [m], inside the true Minkowski sum (see the module doc)."""
    union = shapely.union_all(shapes)
    if r <= 0:
        return union
    return union.buffer(r * math.cos(math.pi / (2 * QUAD_SEGS)), quad_segs=QUAD_SEGS)


def shortest_path(start: FloatArray, goal: FloatArray, blocker: Any, box: FloatArray | None, scale: float) -> float:
    """Length [m] of the shortest path from start to goal avoiding the interior of ``blocker``
    within ``box`` (x_min, y_min, x_max, y_max, convex; None: the plane); inf if there is none."""
    return route(start, goal, blocker, box, scale)[0]


def route(start: FloatArray, goal: FloatArray, blocker: Any, box: FloatArray | None,
          scale: float) -> tuple[float, FloatArray]:
    """``shortest_path``'s length [m] and its polyline (K, 2) from start to goal (empty if none)."""
    tight = blocker.buffer(-GRAZE * scale) if not blocker.is_empty else blocker
    s, g = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if tight.is_empty or not shapely.intersects(shapely.linestrings([s, g]), tight):
        return float(np.hypot(*(g - s))), np.array([s, g])
    region = blocker if box is None else shapely.box(*box).difference(blocker)
    rings = []
    for poly in getattr(region, "geoms", [region]):
        if poly.is_empty:
            continue
        rings.append(np.asarray(poly.exterior.coords)[:-1])
        rings += [np.asarray(h.coords)[:-1] for h in poly.interiors]
    v = np.concatenate([s[None], g[None], *rings])
    keep = np.ones(v.shape[0], dtype=bool)
    if box is not None:
        tol = GRAZE * scale
        keep &= np.all(v >= box[:2] - tol, axis=1) & np.all(v <= box[2:] + tol, axis=1)
    keep[2:] &= ~shapely.contains_xy(tight, v[2:, 0], v[2:, 1])
    v = v[keep]
    i, j = np.triu_indices(v.shape[0], 1)
    lines = shapely.linestrings(np.stack([v[i], v[j]], axis=1))
    shapely.prepare(tight)
    free = ~shapely.intersects(lines, tight)
    w = np.hypot(*(v[i] - v[j]).T)[free]
    n = v.shape[0]
    graph = csr_matrix((np.r_[w, w] + 1e-300, (np.r_[i[free], j[free]], np.r_[j[free], i[free]])), shape=(n, n))
    d, pred = dijkstra(graph, indices=[0], return_predecessors=True)
    d, pred = d[0], pred[0]
    if not np.isfinite(d[1]):
        return math.inf, np.zeros((0, 2))
    chain = [1]
    while chain[-1] != 0:
        chain.append(int(pred[chain[-1]]))
    return float(d[1]), v[chain[::-1]]


def path_bound(problem: Problem, arena: Any) -> PathBound:
    """Every targeted robot's shortest path around the arena inflated by its body radius, and
    that length over its speed R·ω as a lower bound on T."""
    shapes = obstacle_shapes(arena)
    body = body_radius(problem)
    lengths = np.full(problem.n, np.nan)
    assert problem.goals is not None
    pts = np.r_[problem.starts[:, :2], problem.goals[problem.targeted]]
    scale = max(1.0, float(np.max(np.abs(pts))))
    w = problem.limits.workspace
    cache: dict[float, Any] = {}
    for j in np.flatnonzero(problem.targeted):
        r = float(body[j])
        if r not in cache:
            cache[r] = inflated(shapes, r)
        box = None if w is None else np.array([w[0] + r, w[1] + r, w[2] - r, w[3] - r])
        if box is not None and not (box[0] <= box[2] and box[1] <= box[3]):
            lengths[j] = math.inf
            continue
        lengths[j] = shortest_path(problem.starts[j, :2], problem.goals[j], cache[r], box, scale)
    speed = problem.radius * problem.omega
    return PathBound(lengths, lengths / speed)

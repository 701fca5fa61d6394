"""An arena rasterised onto a grid of square cells (for ``nav_msgs/OccupancyGrid`` and drawing).

A cell is occupied when an obstacle overlaps its interior: polygons by shapely's intersection
test (intersects and not only touches), discs when the centre is nearer than the radius to the
cell, map boxes when their open extents overlap.  Every point of an obstacle lies in an occupied
cell.  ROS-free.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .units import BoolArray

if TYPE_CHECKING:
    from .arena import Arena


def _span(lo: float, hi: float, start: float, res: float, n: int, strict: bool) -> tuple[int, int]:
    """Cells [a, b) whose extent [start + i res, start + (i + 1) res] overlaps [lo, hi] (open: ``strict``)."""
    a = math.floor((lo - start) / res)
    b = math.ceil((hi - start) / res) if strict else math.floor((hi - start) / res) + 1
    return max(0, a), min(n, b)


def rasterise(arena: Arena, x0: float, y0: float, res: float, rows: int, cols: int) -> BoolArray:
    """(rows, cols) bool: the cells of the grid at (x0, y0) with ``res`` [m] that an obstacle overlaps."""
    grid = np.zeros((rows, cols), dtype=bool)
    for bx0, by0, bx1, by1 in arena.boxes():
        c0, c1 = _span(bx0, bx1, x0, res, cols, True)
        r0, r1 = _span(by0, by1, y0, res, rows, True)
        grid[r0:r1, c0:c1] = True
    for circle in arena.circles:
        (cx, cy), r = circle.center, circle.radius
        c0, c1 = _span(cx - r, cx + r, x0, res, cols, True)
        r0, r1 = _span(cy - r, cy + r, y0, res, rows, True)
        if c0 >= c1 or r0 >= r1:
            continue
        xs0 = x0 + np.arange(c0, c1) * res
        ys0 = y0 + np.arange(r0, r1) * res
        dx = np.maximum(np.maximum(xs0 - cx, cx - (xs0 + res)), 0.0)
        dy = np.maximum(np.maximum(ys0 - cy, cy - (ys0 + res)), 0.0)
        grid[r0:r1, c0:c1] |= (dy[:, None] ** 2 + dx[None, :] ** 2) < r * r
    if arena.polygons:
        import shapely
        for poly in arena.polygons:
            px0, py0, px1, py1 = poly.bounds()
            c0, c1 = _span(px0, px1, x0, res, cols, True)
            r0, r1 = _span(py0, py1, y0, res, rows, True)
            if c0 >= c1 or r0 >= r1:
                continue
            shape = shapely.Polygon(poly.vertices)
            shapely.prepare(shape)
            cc, rr = np.meshgrid(np.arange(c0, c1), np.arange(r0, r1))
            cells = shapely.box(x0 + cc * res, y0 + rr * res, x0 + (cc + 1) * res, y0 + (rr + 1) * res)
            hit = shapely.intersects(shape, cells) & ~shapely.touches(shape, cells)
            grid[r0:r1, c0:c1] |= hit
    return grid

"""The arena as drawable shapes: polygon triangles and outlines, circle rings, map boxes as triangles.

What every view of the arena shares (the RViz markers, the Foxglove scene, the plots), so that
they draw the same geometry: a polygon is filled by a triangulation of exactly its vertices (no
point added: the triangles' union is the polygon), its outline is the closed vertex ring, a
circle is its centre and radius (a renderer's cylinder or patch) and the map is its occupied
cells merged into rectangles (``OccupancyMap.cell_boxes``), two triangles each.  ROS-free.
"""
from __future__ import annotations

import numpy as np

from .arena import Arena, ArenaError, OccupancyMap, Polygon
from .units import FloatArray

#: Most merged map rectangles drawn as triangles (a checkerboard map of 16 M cells would be 8 M
#: rectangles, 48 M points: far more than a view can take); past it ``map_triangles`` is cut.
MAX_DRAWN_BOXES = 200_000


def polygon_triangles(polygon: Polygon) -> FloatArray:
    """(k − 2, 3, 2): a triangulation of the polygon from its own vertices, each triangle
    counter-clockwise.  shapely's constrained Delaunay triangulation (shapely ≥ 2.1), else ear
    clipping."""
    v = polygon.vertices
    if len(v) == 3:
        one: FloatArray = np.array(v[None], dtype=float)
        return one
    import shapely
    if hasattr(shapely, "constrained_delaunay_triangles"):
        rings = shapely.get_coordinates(shapely.constrained_delaunay_triangles(shapely.Polygon(v)))
        tris = np.asarray(rings, dtype=float).reshape(-1, 4, 2)[:, :3]   # each ring closed: 4 points
    else:  # pragma: no cover - shapely 2.0
        tris = ear_clip(v)
    return _ccw(tris)


def ear_clip(vertices: FloatArray) -> FloatArray:
    """(k − 2, 3, 2): ear clipping of a simple counter-clockwise polygon (O(k²) per ear found;
    the fall-back of ``polygon_triangles``)."""
    pts = np.asarray(vertices, dtype=float)
    idx = list(range(len(pts)))
    out: list[FloatArray] = []
    guard = 0
    while len(idx) > 3 and guard < 4 * len(pts) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            a, b, c = pts[idx[k - 1]], pts[idx[k]], pts[idx[(k + 1) % n]]
            if _cross(a, b, c) <= 0:
                continue  # reflex or flat corner
            others = pts[[i for i in idx if i not in (idx[k - 1], idx[k], idx[(k + 1) % n])]]
            if len(others) and np.any(_inside(others, a, b, c)):
                continue
            out.append(np.array([a, b, c]))
            del idx[k]
            break
        else:
            break  # no ear: degenerate input
    if len(idx) == 3:
        out.append(pts[idx])
    return np.array(out, dtype=float).reshape(-1, 3, 2)


def _cross(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _inside(p: FloatArray, a: FloatArray, b: FloatArray, c: FloatArray) -> np.ndarray:
    """Which points (P, 2) lie in the closed triangle a b c (counter-clockwise)."""
    def side(u: FloatArray, w: FloatArray) -> FloatArray:
        d: FloatArray = (w[0] - u[0]) * (p[:, 1] - u[1]) - (w[1] - u[1]) * (p[:, 0] - u[0])
        return d
    return (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)


def _ccw(tris: FloatArray) -> FloatArray:
    """The triangles with every one counter-clockwise (a renderer's front face up)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    out: FloatArray = np.array(tris, dtype=float)
    out[cw] = tris[cw][:, ::-1]
    return out


def polygon_outline(polygon: Polygon) -> FloatArray:
    """(k + 1, 2): the vertex ring, closed (the first vertex again at the end)."""
    v = polygon.vertices
    return np.concatenate([v, v[:1]])


def box_triangles(boxes: FloatArray) -> FloatArray:
    """(2M, 3, 2): each rectangle x0, y0, x1, y1 as two counter-clockwise triangles."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    x0, y0, x1, y1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    lower = np.stack([np.column_stack([x0, y0]), np.column_stack([x1, y0]), np.column_stack([x1, y1])], axis=1)
    upper = np.stack([np.column_stack([x0, y0]), np.column_stack([x1, y1]), np.column_stack([x0, y1])], axis=1)
    return np.stack([lower, upper], axis=1).reshape(-1, 3, 2)


def arena_triangles(arena: Arena) -> FloatArray:
    """(T, 3, 2): every polygon's triangles."""
    parts = [polygon_triangles(p) for p in arena.polygons]
    return np.concatenate(parts) if parts else np.zeros((0, 3, 2))


def map_boxes(arena: Arena) -> tuple[FloatArray, bool]:
    """(the map's merged occupied rectangles (M, 4) drawn, at most ``MAX_DRAWN_BOXES``; True if cut)."""
    boxes = arena.boxes()
    return boxes[:MAX_DRAWN_BOXES], len(boxes) > MAX_DRAWN_BOXES


def circle_ring(center: tuple[float, float], radius: float, segments: int = 48) -> FloatArray:
    """(segments + 1, 2): a closed ring of the circle's points."""
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    ring: FloatArray = np.column_stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)])
    return ring


def map_from_grid(data: bytes | np.ndarray, width: int, height: int, resolution: float,
                  origin: tuple[float, float], yaw: float = 0.0, source: str = "/map") -> OccupancyMap:
    """An ``OccupancyMap`` from a ``nav_msgs/OccupancyGrid``'s fields (row-major int8 ``data``,
    row 0 at the origin): a cell blocks unless it is free (0), as ``core.arena`` reads a map;
    ArenaError for a size that does not match, a bad resolution or a rotated origin."""
    cells = np.frombuffer(bytes(data), dtype=np.int8) if isinstance(data, (bytes, bytearray)) \
        else np.asarray(data, dtype=np.int8).reshape(-1)
    if cells.size != width * height or cells.size == 0:
        raise ArenaError(f"{source}: {cells.size} cells for {width} x {height}")
    return OccupancyMap(cells.reshape(height, width) != 0, resolution, (origin[0], origin[1], yaw), source=source)

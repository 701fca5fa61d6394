"""The arena: obstacles (polygons, circles) and an occupancy map, from one YAML format.

The format (a file of its own, ``read_arena``, or the same keys inside a fleet problem)::

    obstacles:
      - polygon: [[x, y], [x, y], ...]        # simple polygon, either orientation [m]
      - circle: {center: [x, y], radius: r}   # [m]
      - {polygon: [...], name: wall}          # an optional name for the messages
    map: maze.yaml    # optional: a Nav2 map_server YAML, relative to the file that names it

The map is read with map_server's own rules (nav2_map_server ``map_io.cpp``): the image path is
absolute or relative to the map YAML; ``resolution``, ``origin``, ``negate``,
``occupied_thresh`` and ``free_thresh`` are required, ``mode`` (trinary, scale, raw) is optional
(trinary); a pixel's shade is the mean of its R, G, B channels (and, in trinary mode, its alpha)
on [0, 1]; occ = shade if ``negate`` else 1 − shade; trinary: occ > occupied_thresh → 100,
occ < free_thresh → 0, else unknown; scale: a pixel that is not opaque → unknown, then the same
thresholds with the values in between mapped linearly to rint(0..100); raw: round(255 · shade),
0..100 kept, else unknown; image row 0 is the map's top row (largest y).  A cell counts as an
obstacle unless map_server would publish it free (0): occupied, unknown and partly occupied
cells all block (a robot is not sent where the map does not say it is free).  A rotated map
(origin yaw ≠ 0) is refused.

Every bad item is an ``ArenaError`` (a ValueError) with one line naming it.  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .node_source import suggest
from .units import BoolArray, FloatArray, IntArray
from .yaml_file import read_yaml

#: The keys of an arena (in a file of its own or a problem file).
ARENA_KEYS = ("obstacles", "map")
#: The keys of one obstacle item.
OBSTACLE_KEYS = ("polygon", "circle", "name")
#: The keys of a map_server YAML (``mode`` optional, the rest required as map_server requires them).
MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
MAP_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
MAP_MODES = ("trinary", "scale", "raw")
#: Most obstacles in an arena and vertices in one polygon (the checks grow with both).
MAX_OBSTACLES = 10_000
MAX_VERTICES = 10_000
#: Most cells of a map image or of a rasterised grid (16.7 M: a 4096 × 4096 image).
MAX_CELLS = 1 << 24


class ArenaError(ValueError):
    """A bad arena item: the message is one line naming it."""


def _finite(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArenaError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _point(where: str, value: Any) -> tuple[float, float]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ArenaError(f"{where} must be [x, y], got {value!r}")
    return _finite(f"{where}[0]", value[0]), _finite(f"{where}[1]", value[1])


# ---- the obstacles ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Circle:
    """A solid disc: ``center`` (x, y) [m], ``radius`` > 0 [m]; ``label`` names it in messages."""

    center: tuple[float, float]
    radius: float
    label: str = "circle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point("circle center", self.center))
        r = _finite("circle radius", self.radius)
        if r <= 0:
            raise ArenaError(f"circle radius must be > 0, got {r:g}")
        object.__setattr__(self, "radius", r)

    def bounds(self) -> tuple[float, float, float, float]:
        (x, y), r = self.center, self.radius
        return x - r, y - r, x + r, y + r


@dataclass(frozen=True, eq=False)
class Polygon:
    """A solid simple polygon: ``vertices`` (k, 2) [m], k ≥ 3, stored counter-clockwise without a
    repeated closing vertex or repeated neighbours; ``label`` names it in messages."""

    vertices: FloatArray
    label: str = "polygon"

    def __post_init__(self) -> None:
        raw = self.vertices.tolist() if isinstance(self.vertices, np.ndarray) else self.vertices
        if not isinstance(raw, (list, tuple)):
            raise ArenaError(f"polygon must be a list of [x, y] vertices, got {raw!r}")
        if len(raw) > MAX_VERTICES:
            raise ArenaError(f"polygon has {len(raw)} vertices, at most {MAX_VERTICES}")
        v = np.array([_point(f"polygon vertex {i + 1}", p) for i, p in enumerate(raw)], dtype=float).reshape(-1, 2)
        keep = np.any(v != np.roll(v, 1, axis=0), axis=1) if len(v) > 1 else np.ones(len(v), dtype=bool)
        v = v[keep]  # the closing vertex and repeated neighbours
        if len(v) < 3:
            raise ArenaError(f"polygon needs at least 3 distinct vertices, got {len(v)}")
        import shapely
        ring = shapely.LinearRing(v)
        if not ring.is_simple:
            raise ArenaError("polygon self-intersects")
        poly = shapely.Polygon(ring)
        if not poly.is_valid or not poly.area > 0:
            raise ArenaError("polygon self-intersects or has no area")
        if not ring.is_ccw:
            v = v[::-1].copy()
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)

    def edges(self) -> FloatArray:
        """(k, 2, 2): every edge from vertex i to vertex i + 1 (the last one back to the first)."""
        return np.stack([self.vertices, np.roll(self.vertices, -1, axis=0)], axis=1)

    def bounds(self) -> tuple[float, float, float, float]:
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """An occupancy grid: ``occupied`` (rows, cols) bool, row 0 at the origin's y and column 0 at
    its x (map_server's cell order, not the image's), square cells of ``resolution`` [m];
    ``origin`` (x, y, yaw) of the lower-left corner of cell (0, 0) — yaw must be 0."""

    occupied: BoolArray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    source: str = "map"

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool)
        if occ.ndim != 2 or occ.size == 0:
            raise ArenaError(f"{self.source}: the occupancy grid must be a non-empty 2-D array, got shape {occ.shape}")
        if occ.size > MAX_CELLS:
            raise ArenaError(f"{self.source}: {occ.shape[0]} x {occ.shape[1]} cells, at most {MAX_CELLS}")
        res = _finite(f"{self.source}: resolution", self.resolution)
        if res <= 0:
            raise ArenaError(f"{self.source}: resolution must be > 0, got {res:g}")
        o = self.origin
        if not isinstance(o, (list, tuple)) or len(o) != 3:
            raise ArenaError(f"{self.source}: origin must be [x, y, yaw], got {o!r}")
        origin = tuple(_finite(f"{self.source}: origin[{i}]", v) for i, v in enumerate(o))
        if origin[2] != 0.0:
            raise ArenaError(f"{self.source}: origin yaw must be 0 (a rotated map is not supported), got {origin[2]:g}")
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "resolution", res)
        object.__setattr__(self, "origin", origin)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.occupied.shape[0]), int(self.occupied.shape[1])

    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) [m] of the whole map, free cells included."""
        rows, cols = self.shape
        x0, y0 = self.origin[0], self.origin[1]
        return x0, y0, x0 + cols * self.resolution, y0 + rows * self.resolution

    @cached_property
    def cell_boxes(self) -> tuple[FloatArray, IntArray]:
        """The occupied cells merged into axis-aligned rectangles: (boxes (M, 4) x0, y0, x1, y1 [m],
        cells (M, 4) row0, col0, row1, col1, end-exclusive): runs of each row, stacked where
        consecutive rows have the same run."""
        occ = self.occupied
        rows, cols = occ.shape
        padded = np.zeros((rows, cols + 2), dtype=np.int8)
        padded[:, 1:-1] = occ
        d = np.diff(padded, axis=1)
        r_on, c_on = np.nonzero(d == 1)
        _, c_off = np.nonzero(d == -1)   # row-major order: the k-th start and end pair up
        open_runs: dict[tuple[int, int], int] = {}
        done: list[tuple[int, int, int, int]] = []
        k = 0
        for r in range(rows):
            here: dict[tuple[int, int], int] = {}
            while k < r_on.size and r_on[k] == r:
                run = (int(c_on[k]), int(c_off[k]))
                here[run] = open_runs.pop(run, r)
                k += 1
            done.extend((r0, c0, r, c1) for (c0, c1), r0 in open_runs.items())
            open_runs = here
        done.extend((r0, c0, rows, c1) for (c0, c1), r0 in open_runs.items())
        cells = np.array(sorted(done), dtype=np.int64).reshape(-1, 4)
        res, (x0, y0) = self.resolution, self.origin[:2]
        boxes = np.stack([x0 + cells[:, 1] * res, y0 + cells[:, 0] * res,
                          x0 + cells[:, 3] * res, y0 + cells[:, 2] * res], axis=1).astype(float)
        return boxes, cells

    def cell_at(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of the cell holding (x, y) [m], clipped to the map."""
        rows, cols = self.shape
        r = int(np.clip(math.floor((y - self.origin[1]) / self.resolution), 0, rows - 1))
        c = int(np.clip(math.floor((x - self.origin[0]) / self.resolution), 0, cols - 1))
        return r, c


@dataclass(frozen=True, eq=False)
class Arena:
    """Everything a robot's disc must stay clear of: ``polygons``, ``circles`` and an optional
    occupancy ``grid``."""

    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    grid: OccupancyMap | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygons", tuple(self.polygons))
        object.__setattr__(self, "circles", tuple(self.circles))
        if len(self.polygons) + len(self.circles) > MAX_OBSTACLES:
            raise ArenaError(f"{len(self.polygons) + len(self.circles)} obstacles, at most {MAX_OBSTACLES}")

    @classmethod
    def empty(cls) -> Arena:
        return cls()

    @property
    def is_empty(self) -> bool:
        """True when nothing blocks (no obstacle, no occupied cell)."""
        return not self.polygons and not self.circles and (self.grid is None or not self.grid.occupied.any())

    def boxes(self) -> FloatArray:
        """(M, 4) the map's occupied cells merged into rectangles x0, y0, x1, y1 [m] ((0, 4) without a map)."""
        return np.zeros((0, 4)) if self.grid is None else self.grid.cell_boxes[0]

    def bounds(self) -> tuple[float, float, float, float] | None:
        """(x0, y0, x1, y1) [m] around every obstacle and the whole map, or None for an empty arena."""
        return self._bounds

    @cached_property
    def _bounds(self) -> tuple[float, float, float, float] | None:
        parts = [p.bounds() for p in self.polygons] + [c.bounds() for c in self.circles]
        if self.grid is not None:
            parts.append(self.grid.extent())
        if not parts:
            return None
        a = np.array(parts)
        return float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max())

    def occupancy_grid(self, resolution: float, bounds: Sequence[float] | None = None
                       ) -> tuple[np.ndarray[Any, np.dtype[np.int8]], tuple[float, float]]:
        """Everything rasterised for a ``nav_msgs/OccupancyGrid``: (int8 (rows, cols) of 0 / 100,
        row 0 at the bottom, and the origin (x, y) [m] of cell (0, 0)'s lower-left corner).
        A cell is occupied (100) when an obstacle overlaps its interior (a conservative cover:
        every obstacle point lies in an occupied cell). ``bounds`` defaults to ``bounds()``."""
        res = _finite("resolution", resolution)
        if res <= 0:
            raise ArenaError(f"resolution must be > 0, got {res:g}")
        b = self.bounds() if bounds is None else tuple(_finite(f"bounds[{i}]", v) for i, v in enumerate(bounds))
        if b is None:
            b = (0.0, 0.0, res, res)
        if len(b) != 4 or not (b[0] < b[2] and b[1] < b[3]):
            raise ArenaError(f"bounds must be [x0, y0, x1, y1] with x0 < x1 and y0 < y1, got {list(b)}")
        cols = max(1, math.ceil((b[2] - b[0]) / res - 1e-9))
        rows = max(1, math.ceil((b[3] - b[1]) / res - 1e-9))
        if rows * cols > MAX_CELLS:
            raise ArenaError(f"an occupancy grid of {rows} x {cols} cells at {res:g} m: more than {MAX_CELLS}")
        from .arena_raster import rasterise
        grid = rasterise(self, b[0], b[1], res, rows, cols)
        return np.where(grid, 100, 0).astype(np.int8), (b[0], b[1])

    @cached_property
    def geometry(self) -> ArenaGeometry:
        """The obstacles as the checks use them (edges, discs, boxes; cached)."""
        return ArenaGeometry.of(self)


@dataclass(frozen=True, eq=False)
class ArenaGeometry:
    """The arena as arrays. Owners (what a contact names) are numbered polygons first, then
    circles, then map boxes; ``labels`` has the polygons' and circles' names."""

    edges: FloatArray        # (E, 2, 2) polygon edges
    edge_owner: IntArray     # (E,) owner of each edge
    poly_edges: IntArray     # (P + 1,) polygon p's edges are edges[poly_edges[p]:poly_edges[p + 1]]
    discs: FloatArray        # (Q, 3) x, y, r
    boxes: FloatArray        # (B, 4) x0, y0, x1, y1
    owner_bounds: FloatArray  # (P + Q + B, 4)
    labels: tuple[str, ...]  # (P + Q,)

    @property
    def n_polygons(self) -> int:
        return int(self.poly_edges.size - 1)

    @property
    def n_discs(self) -> int:
        return int(self.discs.shape[0])

    @classmethod
    def of(cls, arena: Arena) -> ArenaGeometry:
        edges = [p.edges() for p in arena.polygons]
        counts = np.array([0] + [len(e) for e in edges], dtype=np.int64)
        e = np.concatenate(edges) if edges else np.zeros((0, 2, 2))
        owner = np.repeat(np.arange(len(edges)), counts[1:])
        discs = np.array([[*c.center, c.radius] for c in arena.circles], dtype=float).reshape(-1, 3)
        boxes = arena.boxes()
        ob = np.concatenate([np.array([p.bounds() for p in arena.polygons]).reshape(-1, 4),
                             np.array([c.bounds() for c in arena.circles]).reshape(-1, 4), boxes])
        labels = tuple(p.label if p.label != "polygon" else f"polygon {i + 1}" for i, p in enumerate(arena.polygons)) \
            + tuple(c.label if c.label != "circle" else f"circle {i + 1}" for i, c in enumerate(arena.circles))
        return cls(e, owner, np.cumsum(counts), discs, boxes, ob, labels)


# ---- loading ---------------------------------------------------------------------------------

def load_arena(data: Mapping[str, Any], base_dir: Path | str, *, deadline: float = math.inf) -> Arena:
    """The arena of ``data``'s ``obstacles`` and ``map`` keys (other keys are the caller's); the
    map YAML is found relative to ``base_dir``.  ArenaError naming the bad item."""
    items = data.get("obstacles")
    polygons: list[Polygon] = []
    circles: list[Circle] = []
    if items is not None:
        if not isinstance(items, list):
            raise ArenaError(f"obstacles must be a list of {{polygon: ...}} or {{circle: ...}} items, got {items!r}")
        if len(items) > MAX_OBSTACLES:
            raise ArenaError(f"{len(items)} obstacles, at most {MAX_OBSTACLES}")
        for k, item in enumerate(items, start=1):
            ob = _obstacle(k, item)
            (polygons if isinstance(ob, Polygon) else circles).append(ob)  # type: ignore[arg-type]
    grid = None
    if data.get("map") is not None:
        name = data["map"]
        if not isinstance(name, str) or not name.strip():
            raise ArenaError(f"map must be the path of a map_server YAML, got {name!r}")
        grid = read_map(Path(base_dir) / name, deadline=deadline)
    return Arena(tuple(polygons), tuple(circles), grid)


def _obstacle(k: int, item: Any) -> Polygon | Circle:
    where = f"obstacle {k}"
    if not isinstance(item, dict):
        raise ArenaError(f"{where}: must be {{polygon: [[x, y], ...]}} or {{circle: {{center: [x, y], radius: r}}}}, "
                         f"got {item!r}")
    for key in item:
        if key not in OBSTACLE_KEYS:
            raise ArenaError(f"{where}: unknown key {key!r}{suggest(str(key), OBSTACLE_KEYS)}")
    kinds = [key for key in ("polygon", "circle") if key in item]
    if len(kinds) != 1:
        raise ArenaError(f"{where}: give exactly one of polygon and circle")
    name = item.get("name")
    if name is not None and not isinstance(name, (str, int)):
        raise ArenaError(f"{where}: name must be text, got {name!r}")
    label = f"{where} ({kinds[0]}{'' if name is None else f' {str(name)!r}'})"
    try:
        if kinds[0] == "polygon":
            return Polygon(item["polygon"], label)
        c = item["circle"]
        if not isinstance(c, dict):
            raise ArenaError(f"circle must be {{center: [x, y], radius: r}}, got {c!r}")
        for key in c:
            if key not in ("center", "radius"):
                raise ArenaError(f"circle: unknown key {key!r}{suggest(str(key), ('center', 'radius'))}")
        if "center" not in c or "radius" not in c:
            raise ArenaError("circle needs center and radius")
        return Circle(c["center"], c["radius"], label)
    except ArenaError as exc:
        raise ArenaError(f"{where}: {exc}") from None


def read_arena(path: Path | str, *, deadline: float = math.inf) -> Arena:
    """The arena in a YAML file holding only the arena keys (``obstacles``, ``map``)."""
    data = read_yaml(path, "arena file", ArenaError, deadline=deadline)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ArenaError(f"arena file '{path}': must be a mapping with obstacles and/or map")
    for key in data:
        if key not in ARENA_KEYS:
            raise ArenaError(f"arena file '{path}': unknown key {key!r}{suggest(str(key), ARENA_KEYS)}")
    try:
        return load_arena(data, Path(path).parent, deadline=deadline)
    except ArenaError as exc:
        raise ArenaError(f"arena file '{path}': {exc}") from None


def read_map(path: Path | str, *, deadline: float = math.inf) -> OccupancyMap:
    """A map_server YAML and its image, interpreted as map_server does (module docstring)."""
    p = Path(path)
    what = f"map {p.name}"
    data = read_yaml(p, "map", ArenaError, deadline=deadline)
    if not isinstance(data, dict):
        raise ArenaError(f"{what}: must be a map_server YAML mapping ({', '.join(MAP_REQUIRED)})")
    for key in data:
        if key not in MAP_KEYS:
            raise ArenaError(f"{what}: unknown key {key!r}{suggest(str(key), MAP_KEYS)}")
    missing = [k for k in MAP_REQUIRED if k not in data]
    if missing:
        raise ArenaError(f"{what}: missing {', '.join(missing)} (map_server requires {', '.join(MAP_REQUIRED)})")
    image = data["image"]
    if not isinstance(image, str) or not image:
        raise ArenaError(f"{what}: image must be a file name, got {image!r}")
    res = _finite(f"{what}: resolution", data["resolution"])
    if res <= 0:
        raise ArenaError(f"{what}: resolution must be > 0, got {res:g}")
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ArenaError(f"{what}: origin must be [x, y, yaw], got {origin!r}")
    origin_t = tuple(_finite(f"{what}: origin[{i}]", v) for i, v in enumerate(origin))
    negate = data["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise ArenaError(f"{what}: negate must be 0 or 1 (or false/true), got {negate!r}")
    occ_th = _finite(f"{what}: occupied_thresh", data["occupied_thresh"])
    free_th = _finite(f"{what}: free_thresh", data["free_thresh"])
    if not (0.0 <= free_th <= occ_th <= 1.0):
        raise ArenaError(f"{what}: needs 0 <= free_thresh <= occupied_thresh <= 1, got {free_th:g} and {occ_th:g}")
    mode = data.get("mode", "trinary")
    if mode not in MAP_MODES:
        raise ArenaError(f"{what}: mode must be one of {', '.join(MAP_MODES)}, got {mode!r}")
    image_path = Path(image) if Path(image).is_absolute() else p.parent / image
    shade, alpha = read_image(image_path, what)
    values = map_values(shade, alpha, bool(negate), occ_th, free_th, mode)
    return OccupancyMap(np.flipud(values != 0), res, origin_t, what)  # type: ignore[arg-type]


def read_image(path: Path, what: str) -> tuple[FloatArray, FloatArray | None]:
    """(shade (rows, cols) on [0, 1]: the mean of R, G, B; alpha (rows, cols) on [0, 1] or None
    for an image without transparency) of a PGM/PNG/... file, image row 0 at the top."""
    from PIL import Image
    if not path.is_file():
        raise ArenaError(f"{what}: image {path.name} missing ({path})")
    try:
        with Image.open(path) as img:
            w, h = img.size
            if w * h > MAX_CELLS or w * h == 0:
                raise ArenaError(f"{what}: image {path.name} is {w} x {h} pixels (1 to {MAX_CELLS} allowed)")
            if img.mode in ("I;16", "I;16B", "I;16L", "I"):
                return np.asarray(img, dtype=float) / 65535.0, None
            has_alpha = "A" in img.mode or "transparency" in img.info
            px = np.asarray(img.convert("RGBA" if has_alpha else "RGB"), dtype=float) / 255.0
    except ArenaError:
        raise
    except Exception as exc:  # Pillow raises many kinds (OSError, SyntaxError, DecompressionBombError, ...)
        raise ArenaError(f"{what}: image {path.name} unreadable ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    return px[..., :3].mean(axis=-1), (px[..., 3] if has_alpha else None)


def map_values(shade: FloatArray, alpha: FloatArray | None, negate: bool, occupied_thresh: float,
               free_thresh: float, mode: str) -> np.ndarray[Any, np.dtype[np.int8]]:
    """map_server's cell values (image order) from the pixels: 100 occupied, 0 free, −1 unknown,
    1..99 (scale) or 0..100 (raw) in between."""
    if mode == "trinary" and alpha is not None:
        shade = (3.0 * shade + alpha) / 4.0  # map_server averages the alpha in with R, G, B
    occ = shade if negate else 1.0 - shade
    out = np.full(shade.shape, -1, dtype=np.int8)
    if mode == "raw":
        v = np.round(shade * 255.0)
        inside = (v >= 0) & (v <= 100)
        out[inside] = v[inside].astype(np.int8)
        return out
    full, free = occ > occupied_thresh, occ < free_thresh
    if mode == "scale":
        between = ~full & ~free
        span = occupied_thresh - free_thresh
        scaled = np.rint((occ - free_thresh) / (span if span > 0 else 1.0) * 100.0)
        out[between] = np.clip(scaled[between], 0, 100).astype(np.int8)
    out[full] = 100
    out[free] = 0
    if mode == "scale" and alpha is not None:
        out[alpha < 1.0] = -1
    return out

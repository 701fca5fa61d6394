"""RViz markers of a :class:`~.scene.Scene`, and their visualization_msgs/MarkerArray CDR bytes.

ROS-free: markers are plain records with numpy points, serialized straight to XCDR1 (as
``core.cdr`` does for PoseArray), because building 10,000 ``geometry_msgs/Point`` objects
through rclpy's message classes costs far more than the whole frame (docs/benchmarks.md,
"Visualizer markers").  Up to ``per_robot_max`` robots each gets a disc of diameter 2R
centred on it, a heading arrow, its name, a fading trail, its planned path and, while the
field is on, the circle it turns on, and its body disc when one is known; above that the robots are
one SPHERE_LIST and their trails one POINTS.  The arena (``arena_markers``) is drawn once, muted,
on a latched topic of its own: polygons filled (TRIANGLE_LIST) and outlined (LINE_STRIP), circles
as thin CYLINDERs, the map's occupied cells merged into rectangles as one TRIANGLE_LIST.
Namespaces and ids are stable, so RViz replaces markers instead of accumulating them;
:class:`MarkerTracker` deletes what is no longer drawn (DELETEALL when the robot set changes).
"""
from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .arena import Arena
from .arena_shapes import arena_triangles, box_triangles, circle_ring, map_boxes, polygon_outline
from .scene import MEETING, Scene
from .units import NS_PER_S, FloatArray

# visualization_msgs/Marker types and actions
ARROW, CUBE, SPHERE, CYLINDER, LINE_STRIP, LINE_LIST, CUBE_LIST, SPHERE_LIST, POINTS, TEXT_VIEW_FACING = range(10)
TRIANGLE_LIST = 11
ADD, DELETE, DELETEALL = 0, 2, 3

#: Robot colours (RGB), one per robot in turn.
PALETTE = np.array([(0.12, 0.47, 0.71), (1.0, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
                    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50),
                    (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)])
#: Goal colours by the planner's state (the rest: not yet planned / in progress).
STATE_COLOURS = {"arrived": (0.1, 0.8, 0.2), "failed": (0.9, 0.1, 0.1), "aborted": (0.9, 0.1, 0.1),
                 "cancelled": (0.5, 0.5, 0.5)}
GOAL_COLOUR, MEETING_COLOUR = (1.0, 0.85, 0.0), (0.85, 0.2, 0.85)
FIELD_COLOURS = {1: (0.2, 0.8, 0.2), -1: (1.0, 0.55, 0.1), 0: (0.7, 0.7, 0.7)}
CIRCLE_POINTS = 49  # closed polygon of the turning circle (48 segments)
#: The arena's colours (muted: obstacles are the background of the robots): fill and outline.
ARENA_FILL, ARENA_EDGE = (0.45, 0.47, 0.52, 0.85), (0.22, 0.24, 0.28, 1.0)
#: Height of the arena's drawing below the robots' plane [m] (the robot discs sit at z ≈ 0).
ARENA_Z = -0.02


@dataclass
class Marker:
    """One visualization_msgs/Marker (the header is the array's): pose x y z qx qy qz qw,
    scale, colour r g b a, points (P, 3) and per-point colours (P, 4), text."""

    ns: str
    id: int
    type: int = SPHERE
    action: int = ADD
    pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    points: FloatArray | None = None
    colors: NDArray[np.float32] | None = None
    text: str = ""

    @property
    def key(self) -> tuple[str, int]:
        return self.ns, self.id


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> tuple[float, ...]:
    return (float(x), float(y), float(z), 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def _rgba(rgb: Sequence[float] | FloatArray, a: float) -> tuple[float, float, float, float]:
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), float(a))


def _xyz(xy: FloatArray, z: float = 0.0) -> FloatArray:
    out = np.full((len(xy), 3), z)
    out[:, :2] = xy
    return out


@dataclass
class MarkerStyle:
    """Sizes relative to a robot's radius R and the fleet limits."""

    per_robot_max: int = 100
    disc_alpha: float = 0.25
    arrow_length: float = 1.0      # × R
    text_height: float = 0.35      # × R
    trail_width: float = 0.04      # × R
    fleet_trail_points: int = 20_000


#: The style ``scene_markers`` draws with unless given one.
DEFAULT_STYLE = MarkerStyle()


def scene_markers(scene: Scene, style: MarkerStyle = DEFAULT_STYLE) -> list[Marker]:
    """Every marker of ``scene`` (robots, trails, field, goals), without deletions."""
    out: list[Marker] = []
    if scene.has_poses and scene.n:
        out += robot_markers(scene, style) if scene.n <= style.per_robot_max else fleet_markers(scene, style)
        out.append(field_marker(scene))
    if scene.n <= style.per_robot_max:
        out += plan_markers(scene, style)
    out += goal_markers(scene, style)
    return out


def plan_markers(scene: Scene, style: MarkerStyle) -> list[Marker]:
    """Each robot's planned path (its /<name>/plan) as a thin line in its colour."""
    out: list[Marker] = []
    for i, name in enumerate(scene.names):
        plan = scene.plans.get(name)
        if plan is not None and len(plan.xy) >= 2:
            width = 0.5 * style.trail_width * float(scene.radius[i])
            out.append(Marker("plans", i, LINE_STRIP, scale=(width, 0.0, 0.0),
                              color=_rgba(PALETTE[i % len(PALETTE)], 0.5), points=_xyz(plan.xy)))
    return out


def robot_markers(scene: Scene, style: MarkerStyle) -> list[Marker]:
    """Per robot: disc (diameter 2R), heading arrow, name, fading trail, turning circle."""
    out: list[Marker] = []
    t, trail = scene.trail()
    fade = scene.trail_fade(t)
    sign = scene.field_sign
    centres = scene.circle_centres() if sign else None
    ring = np.linspace(0.0, 2.0 * math.pi, CIRCLE_POINTS)
    bodies = scene.bodies
    for i, name in enumerate(scene.names):
        x, y, yaw, r = float(scene.xy[i, 0]), float(scene.xy[i, 1]), float(scene.yaw[i]), float(scene.radius[i])
        rgb = PALETTE[i % len(PALETTE)]
        lost = bool(scene.lost[i]) if i < len(scene.lost) else False
        out.append(Marker("robots/disc", i, CYLINDER, pose=_pose(x, y, -0.005 * r), scale=(2 * r, 2 * r, 0.01 * r),
                          color=_rgba(rgb, style.disc_alpha * (0.3 if lost else 1.0))))
        body = float(bodies[i])
        if body > 0:
            out.append(Marker("robots/body", i, CYLINDER, pose=_pose(x, y, 0.0), scale=(2 * body, 2 * body, 0.02 * r),
                              color=_rgba(rgb, 0.8 * (0.3 if lost else 1.0))))
        out.append(Marker("robots/heading", i, ARROW, pose=_pose(x, y, 0.01 * r, yaw),
                          scale=(style.arrow_length * r, 0.1 * r, 0.1 * r), color=_rgba(rgb, 1.0)))
        out.append(Marker("robots/name", i, TEXT_VIEW_FACING, pose=_pose(x, y + 1.25 * r, 0.2 * r),
                          scale=(0.0, 0.0, style.text_height * r), color=(1.0, 1.0, 1.0, 1.0),
                          text=f"{name} (lost)" if lost else name))
        if len(t) >= 2:
            colors = np.empty((len(t), 4), dtype=np.float32)
            colors[:, :3], colors[:, 3] = rgb, fade
            out.append(Marker("robots/trail", i, LINE_STRIP, scale=(style.trail_width * r, 0.0, 0.0),
                              color=_rgba(rgb, 1.0), points=_xyz(trail[:, i]), colors=colors))
        if centres is not None:
            cx, cy = centres[i]
            pts = np.column_stack([cx + r * np.cos(ring), cy + r * np.sin(ring)])
            out.append(Marker("robots/circle", i, LINE_STRIP, scale=(0.5 * style.trail_width * r, 0.0, 0.0),
                              color=_rgba(rgb, 0.6), points=_xyz(pts)))
    return out


def fleet_markers(scene: Scene, style: MarkerStyle) -> list[Marker]:
    """Many robots: one SPHERE_LIST (diameter 2 × the median R) and one POINTS trail of at most
    ``fleet_trail_points`` points (the newest samples first)."""
    r = float(np.median(scene.radius))
    out = [Marker("fleet/robots", 0, SPHERE_LIST, scale=(2 * r, 2 * r, 2 * r), color=_rgba(PALETTE[0], 0.6),
                  points=_xyz(scene.xy))]
    t, trail = scene.trail()
    keep = min(len(t) - 1, style.fleet_trail_points // max(scene.n, 1))  # the current pose is the robot
    if keep >= 1:
        idx = np.linspace(0, len(t) - 2, keep).round().astype(int) if keep < len(t) - 1 else np.arange(len(t) - 1)
        fade = scene.trail_fade(t[idx])
        colors = np.empty((len(idx), scene.n, 4), dtype=np.float32)
        colors[..., :3] = PALETTE[0]
        colors[..., 3] = fade[:, None]
        out.append(Marker("fleet/trail", 0, POINTS, scale=(0.1 * r, 0.1 * r, 0.0), color=_rgba(PALETTE[0], 1.0),
                          points=_xyz(trail[idx].reshape(-1, 2)), colors=colors.reshape(-1, 4)))
    return out


def field_marker(scene: Scene) -> Marker:
    """The field direction as text above the robots."""
    r = float(scene.radius.max())
    x = 0.5 * float(scene.xy[:, 0].min() + scene.xy[:, 0].max())
    y = float(scene.xy[:, 1].max()) + 2.5 * r
    return Marker("field", 0, TEXT_VIEW_FACING, pose=_pose(x, y, 0.5 * r), scale=(0.0, 0.0, 0.5 * r),
                  color=_rgba(FIELD_COLOURS[scene.field_sign], 1.0), text=scene.field_text())


def goal_markers(scene: Scene, style: MarkerStyle) -> list[Marker]:
    """Goals and fleet targets (a sphere and a label each, or one SPHERE_LIST for many) and the
    meeting point (magenta), coloured by the planner's state."""
    goals, pts = scene.goal_points()
    if not goals:
        return []
    r = float(scene.radius.max()) if scene.n else scene.default_radius
    colours = np.array([STATE_COLOURS.get(g.state, MEETING_COLOUR if g.kind == MEETING else GOAL_COLOUR)
                        for g in goals])
    if len(goals) > style.per_robot_max:
        colors = np.ones((len(goals), 4), dtype=np.float32)
        colors[:, :3] = colours
        return [Marker("goals", 0, SPHERE_LIST, scale=(0.3 * r,) * 3, color=_rgba(GOAL_COLOUR, 1.0),
                       points=_xyz(pts), colors=colors)]
    out: list[Marker] = []
    for k, (g, rgb) in enumerate(zip(goals, colours, strict=True)):
        ns, size, label = ("meeting", 0.5, f"meeting point {g.robot}") if g.kind == MEETING else \
            ("goals", 0.3, f"{'target' if g.kind == 'fleet' else 'goal'} {g.robot}".rstrip())
        if g.state:
            label += f" ({g.state})"
        out.append(Marker(ns, k, SPHERE, pose=_pose(g.x, g.y, 0.0), scale=(size * r,) * 3, color=_rgba(rgb, 0.9)))
        out.append(Marker(f"{ns}/label", k, TEXT_VIEW_FACING, pose=_pose(g.x, g.y - 0.6 * r, 0.2 * r),
                          scale=(0.0, 0.0, style.text_height * r), color=_rgba(rgb, 1.0), text=label))
    return out


def arena_markers(arena: Arena, line_width: float) -> list[Marker]:
    """The arena, muted, just below the robots: ``arena/polygons`` (one TRIANGLE_LIST: every
    polygon triangulated from its own vertices), ``arena/outlines`` (a closed LINE_STRIP per
    polygon, then per circle, ``line_width`` [m] wide), ``arena/circles`` (a thin CYLINDER per
    circle) and ``arena/map`` (one TRIANGLE_LIST: the occupied cells merged into rectangles, two
    triangles each, exact cell edges; at most ``arena_shapes.MAX_DRAWN_BOXES``).  Empty for an
    empty arena."""
    out: list[Marker] = []
    tris = arena_triangles(arena)
    if len(tris):
        out.append(Marker("arena/polygons", 0, TRIANGLE_LIST, pose=_pose(0.0, 0.0, ARENA_Z), color=ARENA_FILL,
                          points=_xyz(tris.reshape(-1, 2))))
    rings = [polygon_outline(p) for p in arena.polygons] + [circle_ring(c.center, c.radius) for c in arena.circles]
    out += [Marker("arena/outlines", k, LINE_STRIP, pose=_pose(0.0, 0.0, ARENA_Z), scale=(line_width, 0.0, 0.0),
                   color=ARENA_EDGE, points=_xyz(ring)) for k, ring in enumerate(rings)]
    out += [Marker("arena/circles", j, CYLINDER, pose=_pose(c.center[0], c.center[1], ARENA_Z),
                   scale=(2 * c.radius, 2 * c.radius, line_width), color=ARENA_FILL)
            for j, c in enumerate(arena.circles)]
    boxes, _ = map_boxes(arena)
    if len(boxes):
        out.append(Marker("arena/map", 0, TRIANGLE_LIST, pose=_pose(0.0, 0.0, ARENA_Z), color=ARENA_FILL,
                          points=_xyz(box_triangles(boxes).reshape(-1, 2))))
    return out


@dataclass
class MarkerTracker:
    """What RViz holds from the previous frames: adds the deletions a new frame needs."""

    generation: int | None = None
    published: set[tuple[str, int]] = field(default_factory=set)

    def frame(self, generation: int, markers: list[Marker]) -> list[Marker]:
        """``markers`` preceded by a DELETEALL (the robot set changed since the last frame) or by
        a DELETE of every marker the last frame had and this one has not."""
        keys = {m.key for m in markers}
        if generation != self.generation:
            head = [Marker("", 0, action=DELETEALL)]
        else:
            head = [Marker(ns, i, action=DELETE) for ns, i in sorted(self.published - keys)]
        self.generation, self.published = generation, keys
        return head + markers


# -- CDR ---------------------------------------------------------------------------------------
class _Writer:
    """XCDR1 little-endian writer (alignment relative to the start of the payload)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf += b"\x00" * ((-len(self.buf)) % n)

    def pack(self, align: int, fmt: str, *values: object) -> None:
        self.align(align)
        self.buf += struct.pack(fmt, *values)

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.pack(4, "<I", len(data))
        self.buf += data

    def array(self, count: int, align: int, data: bytes) -> None:
        self.pack(4, "<I", count)
        if count:
            self.align(align)
            self.buf += data


def _header(w: _Writer, sec: int, nsec: int, frame: str) -> None:
    w.pack(4, "<iI", sec, nsec)
    w.string(frame)


def encode_marker_array(stamp_ns: int, frame_id: str, markers: list[Marker]) -> bytes:
    """Serialized visualization_msgs/MarkerArray (every marker with this header, lifetime 0
    = forever, not frame-locked, no texture or mesh)."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    w = _Writer()
    w.pack(4, "<I", len(markers))
    for m in markers:
        _header(w, sec, nsec, frame_id)
        w.string(m.ns)
        w.pack(4, "<iii", m.id, m.type, m.action)
        w.pack(8, "<10d", *m.pose, *m.scale)
        w.pack(4, "<4f", *m.color)
        w.pack(4, "<iI?", 0, 0, False)            # lifetime, frame_locked
        pts = np.ascontiguousarray(m.points, dtype="<f8") if m.points is not None else np.zeros((0, 3))
        w.array(len(pts), 8, pts.tobytes())
        cols = np.ascontiguousarray(m.colors, dtype="<f4") if m.colors is not None else np.zeros((0, 4), "<f4")
        w.array(len(cols), 4, cols.tobytes())
        w.string("")                              # texture_resource
        _header(w, 0, 0, "")                      # texture: header, format, data
        w.string("")
        w.array(0, 1, b"")
        w.array(0, 4, b"")                        # uv_coordinates
        w.string(m.text)
        w.string("")                              # mesh_resource
        w.string("")                              # mesh_file: filename, data
        w.array(0, 1, b"")
        w.pack(1, "<?", False)                    # mesh_use_embedded_materials
    return b"\x00\x01\x00\x00" + bytes(w.buf)


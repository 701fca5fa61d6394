"""The scene model (``core.scene.Scene``) drawn as one ``foxglove.SceneUpdate`` in the ``map`` frame.

Entities, each replaced whole by the next update (same id): ``robots`` (a translucent disc of
diameter 2R per robot, R being the only size a robot has here, as the RViz markers draw it; plus
its heading arrow of length R and its name for small fleets), ``circles`` (each robot's turning circle under the
current field, +1 while it is off), ``trails`` (fading line segments of the last seconds),
``goals`` (a sphere per goal, target or meeting point, with a label), ``plans`` (each planned
path as a line), ``field`` (the field direction and the planner's state as text) and ``arena``
(the obstacles, muted: polygons filled with triangles of their own vertices and outlined,
circles as thin cylinders, the map's occupied cells merged into rectangles as triangles; sent
when it changes and every ``ARENA_EVERY`` updates, not in each: it does not move).  A robot
whose body radius is known also gets its body disc in ``robots``.  Large
fleets keep the cost bounded: above ``DETAIL_MAX`` robots only discs and short trails are drawn.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from ..core.arena import Arena
from ..core.arena_shapes import arena_triangles, box_triangles, circle_ring, map_boxes, polygon_outline
from ..core.scene import FLEET, MEETING, Scene
from ..core.units import NS_PER_S

FRAME = "map"
#: Goal spheres: this fraction of the median R.
GOAL_FRACTION = 0.2
#: Above this many robots: no arrows, names or turning circles, and trails of few samples.
DETAIL_MAX = 100
#: Trail points drawn at most (samples per robot shrink as the fleet grows, at least 2).
TRAIL_POINTS = 5000
#: Segments of a drawn turning circle.
CIRCLE_SEGMENTS = 48

ROBOT = Color(r=0.20, g=0.45, b=0.90, a=0.35)
ARROW = Color(r=0.95, g=0.95, b=0.95, a=1.0)
CIRCLE = Color(r=0.6, g=0.6, b=0.6, a=0.6)
PLAN = Color(r=0.0, g=0.8, b=0.8, a=0.9)
TEXT = Color(r=1.0, g=1.0, b=1.0, a=1.0)
GOAL_COLORS = {"arrived": Color(r=0.2, g=0.85, b=0.2, a=0.9), "failed": Color(r=0.9, g=0.2, b=0.2, a=0.9)}
PENDING = Color(r=1.0, g=0.8, b=0.1, a=0.9)
MEETING_COLOR = Color(r=0.75, g=0.3, b=0.9, a=0.9)
ARENA_FILL = Color(r=0.45, g=0.47, b=0.52, a=0.85)
ARENA_EDGE = Color(r=0.22, g=0.24, b=0.28, a=1.0)
BODY = Color(r=0.10, g=0.25, b=0.60, a=0.8)
#: Below the robots' plane [m] (the robot discs sit at z = 0).
ARENA_Z = -0.02
#: The arena entity goes out with every this many scene updates (1 s at 10 Hz: a new app gets it).
ARENA_EVERY = 10
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _stamp(ns: int) -> Timestamp:
    sec, nsec = divmod(int(ns), NS_PER_S)
    return Timestamp(sec, nsec)


def _yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _at(x: float, y: float, z: float = 0.0, orientation: Quaternion = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=z), orientation=orientation)


def _entity(name: str, stamp: Timestamp, **primitives) -> SceneEntity:
    return SceneEntity(timestamp=stamp, frame_id=FRAME, id=name, **primitives)


def robots_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """A disc per robot (diameter 2R, centred on it); with at most ``DETAIL_MAX`` robots also
    a heading arrow (length R) and the robot's name."""
    discs, arrows, texts = [], [], []
    detail = scene.n <= DETAIL_MAX
    bodies = scene.bodies
    for k in range(scene.n if scene.has_poses else 0):
        x, y, r = float(scene.xy[k, 0]), float(scene.xy[k, 1]), float(scene.radius[k])
        discs.append(CylinderPrimitive(pose=_at(x, y), size=Vector3(x=2 * r, y=2 * r, z=0.01 * r),
                                       bottom_scale=1.0, top_scale=1.0, color=ROBOT))
        b = float(bodies[k])
        if b > 0:
            discs.append(CylinderPrimitive(pose=_at(x, y, 0.005 * r), size=Vector3(x=2 * b, y=2 * b, z=0.02 * r),
                                           bottom_scale=1.0, top_scale=1.0, color=BODY))
        if detail:
            arrows.append(ArrowPrimitive(pose=_at(x, y, 0.02 * r, _yaw_quaternion(float(scene.yaw[k]))),
                                         shaft_length=0.7 * r, shaft_diameter=0.04 * r,
                                         head_length=0.3 * r, head_diameter=0.12 * r, color=ARROW))
            texts.append(TextPrimitive(pose=_at(x, y + 0.3 * r, 0.05 * r), billboard=True, font_size=14.0,
                                       scale_invariant=True, color=TEXT, text=scene.names[k]))
    return _entity("robots", stamp, cylinders=discs, arrows=arrows, texts=texts)


def _unit_circle(radius: float) -> list[Point3]:
    a = np.linspace(0.0, 2.0 * math.pi, CIRCLE_SEGMENTS, endpoint=False)
    return [Point3(x=float(radius * math.cos(t)), y=float(radius * math.sin(t)), z=0.0) for t in a]


def circles_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """Each robot's turning circle (radius R, centred where the current field turns it); none
    above ``DETAIL_MAX`` robots."""
    lines = []
    if scene.has_poses and scene.n <= DETAIL_MAX:
        centres = scene.circle_centres()
        shapes: dict[float, list[Point3]] = {}
        for k in range(scene.n):
            r = float(scene.radius[k])
            points = shapes.setdefault(r, _unit_circle(r))
            lines.append(LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=_at(*centres[k]),
                                       thickness=1.5, scale_invariant=True, points=points, color=CIRCLE))
    return _entity("circles", stamp, lines=lines)


def trails_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """The trails as one line list, each segment's colour fading with its age; at most
    ``TRAIL_POINTS`` points (fewer samples per robot for large fleets)."""
    t, xy = scene.trail()
    if len(t) < 2 or scene.n == 0:
        return _entity("trails", stamp)
    keep = max(2, min(len(t), TRAIL_POINTS // scene.n))
    pick = np.unique(np.linspace(0, len(t) - 1, keep).round().astype(int))
    t, xy = t[pick], xy[pick]                                  # (K,), (K, N, 2)
    k, n = xy.shape[0], xy.shape[1]
    fade = scene.trail_fade(t)
    colors_k = [Color(r=1.0, g=0.55, b=0.1, a=float(a)) for a in fade]
    flat = xy.transpose(1, 0, 2).reshape(-1, 2)                # robot-major: robot j, sample i at j*K + i
    points = [Point3(x=float(px), y=float(py), z=0.0) for px, py in flat]
    colors = colors_k * n
    base = (np.arange(n)[:, None] * k + np.arange(k - 1)[None, :]).reshape(-1)
    indices = np.column_stack([base, base + 1]).reshape(-1).tolist()
    line = LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=2.0, scale_invariant=True,
                         points=points, colors=colors, indices=indices)
    return _entity("trails", stamp, lines=[line])


def goals_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """A sphere per goal (colour by the planner's state: pending, arrived, failed; meeting points
    purple) with a label naming its robot and kind."""
    goals, _ = scene.goal_points()
    size = GOAL_FRACTION * (float(np.median(scene.radius)) if scene.n else scene.default_radius)
    spheres, texts = [], []
    for g in goals:
        color = MEETING_COLOR if g.kind == MEETING else GOAL_COLORS.get(g.state, PENDING)
        spheres.append(SpherePrimitive(pose=_at(g.x, g.y), size=Vector3(x=size, y=size, z=size), color=color))
        label = {MEETING: "meeting point", FLEET: "target"}.get(g.kind, "goal")
        who = f"{g.robot} " if g.robot else ""
        texts.append(TextPrimitive(pose=_at(g.x, g.y - 1.2 * size, 0.1 * size), billboard=True, font_size=12.0,
                                   scale_invariant=True, color=color,
                                   text=f"{who}{label}" + (f" ({g.state})" if g.state else "")))
    return _entity("goals", stamp, spheres=spheres, texts=texts)


def plans_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """Every robot's planned path as a line strip."""
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=2.0, scale_invariant=True,
                           points=[Point3(x=float(x), y=float(y), z=0.0) for x, y in plan.xy], color=PLAN)
             for _, plan in sorted(scene.plans.items()) if len(plan.xy) >= 2]
    return _entity("plans", stamp, lines=lines)


def field_entity(scene: Scene, stamp: Timestamp) -> SceneEntity:
    """The field direction (and the planner's state) as text above the fleet's top-left corner."""
    if scene.has_poses and scene.n:
        x, y = float(scene.xy[:, 0].min()), float(scene.xy[:, 1].max()) + float(scene.radius.max())
    else:
        x, y = 0.0, scene.default_radius
    text = scene.field_text() + (f"; planner {scene.planner_state}" if scene.planner_state else "")
    return _entity("field", stamp, texts=[TextPrimitive(pose=_at(x, y), billboard=True, font_size=16.0,
                                                        scale_invariant=True, color=TEXT, text=text)])


def _points(xy: np.ndarray, z: float = 0.0) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=z) for x, y in xy]


def arena_entity(arena: Arena, stamp: Timestamp) -> SceneEntity:
    """The arena: ``triangles`` (the polygons' triangulation, then the map's rectangles, two
    triangles each), ``lines`` (a loop per polygon, then per circle) and ``cylinders`` (a thin
    one per circle), all just below the robots' plane."""
    triangles, lines, cylinders = [], [], []
    origin = _at(0.0, 0.0, ARENA_Z)
    for tris in (arena_triangles(arena), box_triangles(map_boxes(arena)[0])):
        if len(tris):
            triangles.append(TriangleListPrimitive(pose=origin, points=_points(tris.reshape(-1, 2)), color=ARENA_FILL))
    rings = [polygon_outline(p)[:-1] for p in arena.polygons] + \
        [circle_ring(c.center, c.radius, CIRCLE_SEGMENTS)[:-1] for c in arena.circles]
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=origin, thickness=1.5, scale_invariant=True,
                           points=_points(ring), color=ARENA_EDGE) for ring in rings]
    cylinders = [CylinderPrimitive(pose=_at(c.center[0], c.center[1], ARENA_Z),
                                   size=Vector3(x=2 * c.radius, y=2 * c.radius, z=0.01 * c.radius),
                                   bottom_scale=1.0, top_scale=1.0, color=ARENA_FILL) for c in arena.circles]
    return _entity("arena", stamp, triangles=triangles, lines=lines, cylinders=cylinders)


@functools.lru_cache(maxsize=2)
def cached_arena_entity(arena: Arena) -> SceneEntity:
    """``arena_entity`` built once per arena (stamp 0: it does not move): 40,000 map rectangles
    take about 2 s to build as foxglove objects, so the periodic resend must not rebuild them."""
    return arena_entity(arena, _stamp(0))


def scene_update(scene: Scene, clear: bool = False, arena: bool = True) -> SceneUpdate:
    """The whole scene as one update; ``clear`` first deletes everything drawn before (a new
    robot set: its entities are rebuilt anyway, this also drops a renderer's stale state) and
    then always carries the arena; ``arena`` False leaves the arena entity out (it stays drawn)."""
    stamp = _stamp(scene.stamp_ns)
    deletions = [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)] if clear else []
    entities = [robots_entity(scene, stamp), circles_entity(scene, stamp), trails_entity(scene, stamp),
                goals_entity(scene, stamp), plans_entity(scene, stamp), field_entity(scene, stamp)]
    if arena or clear:
        entities.append(cached_arena_entity(scene.arena))
    return SceneUpdate(deletions=deletions, entities=entities)

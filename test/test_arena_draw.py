"""Seeing the arena (issue 19, point 4): RViz markers, the Foxglove scene, the plots.

ROS-free checks build one arena (an L-shaped wall, a triangle, a pillar, a map of two blocks)
and compare what each view draws with its geometry exactly: triangles made of the polygons' own
vertices whose areas add up to the polygons', outlines equal to the vertex rings, circles at
their centres and radii, map rectangles covering exactly the occupied cells.  One ROS test
starts the visualizer alone with an arena file and a body radius and reads its latched
/arena/markers as a late subscriber.
"""
from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

import helpers
from microdubins_ros.core import markers as mk
from microdubins_ros.core.arena import Arena, ArenaError, Circle, OccupancyMap, Polygon, read_arena
from microdubins_ros.core.arena_shapes import box_triangles, ear_clip, map_from_grid, polygon_triangles
from microdubins_ros.core.scene import Scene

L_WALL = [(-4.0, -6.0), (4.0, -6.0), (4.0, -4.0), (-2.0, -4.0), (-2.0, 3.0), (-4.0, 3.0)]
TRIANGLE = [(6.0, -2.0), (5.0, 0.0), (7.0, 0.0)]      # clockwise on purpose
PILLAR = ((6.0, 4.0), 1.0)
ARENA_YAML = """obstacles:
  - polygon: [[-4, -6], [4, -6], [4, -4], [-2, -4], [-2, 3], [-4, 3]]
  - polygon: [[6, -2], [5, 0], [7, 0]]
  - {circle: {center: [6.0, 4.0], radius: 1.0}, name: pillar}
"""


def _occupied() -> np.ndarray:
    occ = np.zeros((8, 10), dtype=bool)
    occ[1:3, 2:6] = True      # a 2 x 4 block
    occ[5, 7:9] = True        # a 1 x 2 block
    return occ


def make_arena() -> Arena:
    grid = OccupancyMap(_occupied(), 0.5, (8.0, -8.0, 0.0))
    return Arena((Polygon(L_WALL), Polygon(TRIANGLE)), (Circle(*PILLAR),), grid)


def area(tris: np.ndarray) -> np.ndarray:
    d, e = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    return 0.5 * (d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0])


def polygon_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# -- the shared shapes ---------------------------------------------------------------------------
@pytest.mark.parametrize("triangulate", [polygon_triangles, lambda p: ear_clip(p.vertices)],
                         ids=["shapely", "ear_clip"])
def test_a_polygon_is_triangulated_from_its_own_vertices_exactly(triangulate):
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    star = Polygon(np.column_stack([(1 + 0.5 * (np.arange(40) % 2)) * np.cos(a),
                                    (1 + 0.5 * (np.arange(40) % 2)) * np.sin(a)]))
    for poly in (Polygon(L_WALL), Polygon(TRIANGLE), star):
        tris = triangulate(poly)
        assert tris.shape == (len(poly.vertices) - 2, 3, 2)
        assert np.all(area(tris) > 0)                                  # counter-clockwise, none flat
        assert math.isclose(area(tris).sum(), polygon_area(poly.vertices), rel_tol=1e-12)
        vertices = {tuple(v) for v in poly.vertices}
        assert {tuple(p) for p in tris.reshape(-1, 2)} <= vertices     # no point added


def test_map_rectangles_cover_exactly_the_occupied_cells():
    arena = make_arena()
    tris = box_triangles(arena.boxes())
    assert math.isclose(area(tris).sum(), _occupied().sum() * 0.25)
    centres = tris.mean(axis=1)
    cells = {arena.grid.cell_at(x, y) for x, y in centres}
    assert cells <= {tuple(c) for c in np.argwhere(_occupied())}


def test_a_map_from_an_occupancy_grid_blocks_every_cell_that_is_not_free():
    cells = np.zeros((3, 4), dtype=np.int8)
    cells[0, 1], cells[2, 3] = 100, -1
    grid = map_from_grid(cells.tobytes(), 4, 3, 0.5, (1.0, 2.0))
    assert grid.shape == (3, 4) and grid.origin == (1.0, 2.0, 0.0)
    assert {tuple(c) for c in np.argwhere(grid.occupied)} == {(0, 1), (2, 3)}
    with pytest.raises(ArenaError, match="12 cells for 5 x 3"):
        map_from_grid(cells.tobytes(), 5, 3, 0.5, (0.0, 0.0))
    with pytest.raises(ArenaError, match="yaw"):
        map_from_grid(cells.tobytes(), 4, 3, 0.5, (0.0, 0.0), 0.3)


# -- RViz markers --------------------------------------------------------------------------------
def by_ns(markers: list[mk.Marker]) -> dict[str, list[mk.Marker]]:
    out: dict[str, list[mk.Marker]] = {}
    for m in markers:
        out.setdefault(m.ns, []).append(m)
    return out


def check_arena_markers(msg: Any, arena: Arena, width: float) -> None:
    """A decoded visualization_msgs/MarkerArray of ``arena_markers(arena, width)``: counts, frame, geometry."""
    ns: dict[str, list[Any]] = {}
    for m in msg.markers:
        if m.action == mk.ADD:
            ns.setdefault(m.ns, []).append(m)
    assert msg.markers[0].action == mk.DELETEALL
    assert {m.header.frame_id for m in msg.markers[1:]} == {"map"}
    want = ["arena/circles", "arena/outlines", "arena/polygons"] + (["arena/map"] if arena.grid is not None else [])
    assert sorted(ns) == sorted(want)
    (fill,) = ns["arena/polygons"]
    assert fill.type == mk.TRIANGLE_LIST
    pts = np.array([(p.x, p.y) for p in fill.points]).reshape(-1, 3, 2)
    assert len(pts) == sum(len(p.vertices) - 2 for p in arena.polygons)
    assert math.isclose(area(pts).sum(), sum(polygon_area(p.vertices) for p in arena.polygons), rel_tol=1e-12)
    outlines = ns["arena/outlines"]
    assert [m.id for m in outlines] == list(range(len(arena.polygons) + len(arena.circles)))
    for m, poly in zip(outlines, arena.polygons, strict=False):
        ring = np.array([(p.x, p.y) for p in m.points])
        assert m.type == mk.LINE_STRIP and m.scale.x == width
        assert np.array_equal(ring[:-1], poly.vertices) and np.array_equal(ring[-1], poly.vertices[0])
    for m, c in zip(outlines[len(arena.polygons):], arena.circles, strict=True):
        ring = np.array([(p.x, p.y) for p in m.points])
        assert np.allclose(np.hypot(ring[:, 0] - c.center[0], ring[:, 1] - c.center[1]), c.radius)
    (cyl,) = ns["arena/circles"]
    (c,) = arena.circles
    assert cyl.type == mk.CYLINDER and (cyl.pose.position.x, cyl.pose.position.y) == c.center
    assert cyl.scale.x == cyl.scale.y == 2 * c.radius and cyl.scale.z == width
    assert all(m.pose.position.z < 0 for m in (fill, cyl))    # under the robots
    if arena.grid is not None:
        (cells,) = ns["arena/map"]
        box = np.array([(p.x, p.y) for p in cells.points]).reshape(-1, 3, 2)
        assert cells.type == mk.TRIANGLE_LIST and len(box) == 2 * len(arena.boxes()) and cells.pose.position.z < 0
        assert math.isclose(area(box).sum(), arena.grid.occupied.sum() * arena.grid.resolution ** 2)


def test_arena_markers_encode_the_arena_exactly():
    from visualization_msgs.msg import MarkerArray
    arena = make_arena()
    markers = [mk.Marker("", 0, action=mk.DELETEALL)] + mk.arena_markers(arena, 0.05)
    assert {k: len(v) for k, v in by_ns(markers).items()} == {
        "": 1, "arena/polygons": 1, "arena/outlines": 3, "arena/circles": 1, "arena/map": 1}
    check_arena_markers(deserialize_message(mk.encode_marker_array(0, "map", markers), MarkerArray), arena, 0.05)
    assert mk.arena_markers(Arena.empty(), 0.05) == []


def test_body_discs_are_drawn_where_a_body_radius_is_known():
    scene = Scene(["a", "b"], [1.0, 2.0])
    scene.update_poses(1, np.array([[0.0, 0.0], [3.0, 1.0]]), np.zeros(2))
    assert "robots/body" not in by_ns(mk.scene_markers(scene))
    scene.set_bodies([0.1, 0.3])
    bodies = by_ns(mk.scene_markers(scene))["robots/body"]
    assert [(m.id, m.type, m.pose[:2], m.scale[:2]) for m in bodies] == [
        (0, mk.CYLINDER, (0.0, 0.0), (0.2, 0.2)), (1, mk.CYLINDER, (3.0, 1.0), (0.6, 0.6))]
    scene.update_poses(2, np.zeros((3, 2)), np.zeros(3))           # another robot set: no stale bodies
    assert "robots/body" not in by_ns(mk.scene_markers(scene))
    with pytest.raises(ValueError, match="2 body radii for 3 robots"):
        scene.set_bodies([0.1, 0.2])


# -- the Foxglove scene --------------------------------------------------------------------------
def _decode_scene(update: Any) -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    schema = type(update).get_schema()
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))
    return cls.FromString(update.encode())


def test_the_scene_update_draws_the_arena_and_the_bodies():
    pytest.importorskip("foxglove")
    from microdubins_ros.view.scene_update import scene_update
    arena = make_arena()
    scene = Scene(["a"], [1.0])
    scene.update_poses(1, np.array([[1.0, 2.0]]), np.zeros(1))
    scene.set_bodies(0.25)
    scene.set_arena(arena, "test")
    entities = {e.id: e for e in _decode_scene(scene_update(scene)).entities}
    got = entities["arena"]
    assert got.frame_id == "map"
    fill, cells = got.triangles
    pts = np.array([(p.x, p.y) for p in fill.points]).reshape(-1, 3, 2)
    assert math.isclose(area(pts).sum(), sum(polygon_area(p.vertices) for p in arena.polygons), rel_tol=1e-12)
    assert {tuple(p) for p in pts.reshape(-1, 2)} <= {tuple(v) for p in arena.polygons for v in p.vertices}
    box = np.array([(p.x, p.y) for p in cells.points]).reshape(-1, 3, 2)
    assert math.isclose(area(box).sum(), arena.grid.occupied.sum() * 0.25)
    assert len(got.lines) == 3
    for line, poly in zip(got.lines, arena.polygons, strict=False):
        assert np.array_equal([(p.x, p.y) for p in line.points], poly.vertices)
    (cyl,) = got.cylinders
    assert (cyl.pose.position.x, cyl.pose.position.y, cyl.size.x) == (6.0, 4.0, 2.0)
    discs = entities["robots"].cylinders
    assert [(d.pose.position.x, d.pose.position.y, d.size.x) for d in discs] == [(1.0, 2.0, 2.0), (1.0, 2.0, 0.5)]
    assert "arena" not in {e.id for e in _decode_scene(scene_update(scene, arena=False)).entities}
    assert "arena" in {e.id for e in _decode_scene(scene_update(scene, clear=True, arena=False)).entities}


def test_the_view_draws_map_cells_unless_it_has_the_arena_file(tmp_path: Path):
    pytest.importorskip("foxglove")
    from nav_msgs.msg import OccupancyGrid

    from microdubins_ros.nodes.messages import occupancy_grid
    from microdubins_ros.view.server import SceneFeed, ViewServer
    cells, origin = make_arena().occupancy_grid(0.5)
    data = serialize_message(occupancy_grid(cells, origin, 0.5, "map", OccupancyGrid().header.stamp))
    scene = Scene(["a"], [1.0])
    SceneFeed(scene).handler("/map")(data)
    assert scene.arena_source == "/map" and not scene.arena.polygons
    assert np.array_equal(scene.arena.grid.occupied, cells != 0) and scene.arena.grid.origin[:2] == origin

    class Stub:   # the view's state that reading the stack's arena_file uses
        _arena_fixed = False
        said: list[str] = []

        def say(self, text: str) -> None:
            self.said.append(text)
    stub = Stub()
    stub.scene = scene
    path = tmp_path / "arena.yaml"
    path.write_text(ARENA_YAML)
    ViewServer._read_stack_arena(stub, str(path))
    assert scene.arena_source == str(path) and len(scene.arena.polygons) == 2 and scene.arena.grid is None
    SceneFeed(scene).handler("/map")(data)              # the exact arena stays
    assert scene.arena_source == str(path)
    other, other.scene = Stub(), Scene()
    ViewServer._read_stack_arena(other, str(tmp_path / "missing.yaml"))
    assert other.scene.arena.is_empty and len(other.said) == 1 and "drawing /map instead" in other.said[0]


# -- plots ---------------------------------------------------------------------------------------
def _capture_axes(monkeypatch) -> dict[str, Any]:
    """Make ``plotting._save`` remember where data points land in the written PNG's pixels."""
    from microdubins_ros import plotting
    seen: dict[str, Any] = {}
    save = plotting._save

    def spy(plt, fig, path):
        fig.tight_layout()
        ax = fig.axes[0]
        scale = 110 / fig.dpi            # _save writes at 110 dpi
        height = fig.get_size_inches()[1] * 110

        def pixel(x: float, y: float) -> tuple[int, int]:
            px, py = ax.transData.transform((x, y)) * scale
            return int(round(height - py)), int(round(px))  # (row, column)
        seen["pixel"] = pixel
        save(plt, fig, path)
    monkeypatch.setattr(plotting, "_save", spy)
    return seen


def _colour_at(path: Path, row: int, col: int) -> tuple[float, ...]:
    import matplotlib.image
    img = matplotlib.image.imread(str(path))
    return tuple(float(v) for v in img[row, col, :3])


def _is_obstacle_colour(rgb: tuple[float, ...]) -> bool:
    from microdubins_ros.plotting import ARENA_COLOUR
    return all(abs(a - b) < 2.5 / 255 for a, b in zip(rgb, ARENA_COLOUR, strict=True))


def test_the_fleet_plot_draws_the_obstacles_and_the_bodies(tmp_path: Path, monkeypatch):
    from microdubins_ros.core.schedule import Schedule
    from microdubins_ros.plotting import plot_schedule
    seen = _capture_axes(monkeypatch)
    out = tmp_path / "fleet.png"
    plot_schedule(str(out), np.array([[0.0, 0.0, 0.0], [2.0, 1.0, 0.0]]), [1.0, 0.5], [1.0, 1.0],
                  Schedule(np.array([1.0, 2.0, 0.5]), np.array([1, -1, 0])), 1.0,
                  goals=np.array([[1.0, 1.0], [3.0, 0.0]]), arena=make_arena(), body_radius=[0.2, 0.2])
    assert out.stat().st_size > 0
    for x, y in [(-3.0, -5.0), (6.0, 4.0), (9.5, -7.0), (6.0, -0.5)]:  # wall, pillar, map block, triangle
        assert _is_obstacle_colour(_colour_at(out, *seen["pixel"](x, y))), (x, y)
    assert not _is_obstacle_colour(_colour_at(out, *seen["pixel"](0.5, -2.5)))  # open floor


def write_bag_with_map(folder: Path, arena: Arena) -> None:
    from geometry_msgs.msg import Pose, PoseArray

    from microdubins_ros.bag.writer import BagWriter
    from microdubins_ros.nodes.messages import occupancy_grid
    cells, origin = arena.occupancy_grid(0.25)
    with BagWriter(folder) as w:
        poses_id = w.add_topic("/robots/poses", "geometry_msgs/msg/PoseArray")
        map_id = w.add_topic("/map", "nav_msgs/msg/OccupancyGrid")
        grid = occupancy_grid(cells, origin, 0.25, "map", PoseArray().header.stamp)
        w.write(map_id, serialize_message(grid), 1, 1)
        for k in range(5):
            msg = PoseArray()
            msg.header.stamp.sec = k + 1
            pose = Pose()
            pose.position.x, pose.position.y = 0.5 * k, 0.0
            msg.poses.append(pose)
            w.write(poses_id, serialize_message(msg), 10 + k, 10 + k)


def test_a_bag_with_map_is_plotted_with_its_cells_and_arena_overrides_it(tmp_path: Path, monkeypatch):
    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run
    from microdubins_ros.plotting import plot_bag
    arena = Arena((Polygon([(3.0, -3.0), (6.0, -3.0), (6.0, 3.0), (3.0, 3.0)]),))
    write_bag_with_map(tmp_path / "run", arena)
    with BagReader(tmp_path / "run") as bag:
        run = load_run(bag)
    cells, origin = arena.occupancy_grid(0.25)
    assert run.map is not None and np.array_equal(run.map.occupied, cells != 0)
    assert run.map.origin[:2] == origin
    seen = _capture_axes(monkeypatch)
    out = tmp_path / "run.png"
    plot_bag(tmp_path / "run", out, "map")
    assert out.stat().st_size > 0 and _is_obstacle_colour(_colour_at(out, *seen["pixel"](4.5, 0.0)))
    path = tmp_path / "arena.yaml"
    path.write_text(ARENA_YAML)
    out2 = tmp_path / "run2.png"
    assert helpers.microdubins_here("plot", str(tmp_path / "run"), "-o", str(out2), "--arena", str(path),
                                    "--body-radius", "0.3").returncode == 0
    assert _is_obstacle_colour(_colour_at(out2, *seen["pixel"](-3.0, 0.0)))     # the file's wall
    assert not _is_obstacle_colour(_colour_at(out2, *seen["pixel"](4.5, 1.5)))  # not the bag's /map


@pytest.mark.parametrize("command", ["plot", "view"])
@pytest.mark.parametrize("text, says", [("obstacles: [{circle: {center: [0, 0], radius: -1}}]", "radius must be > 0"),
                                        ("obstacles: [", "arena file"),
                                        (None, "missing.yaml")])
def test_a_bad_arena_file_is_one_line_and_exit_2(tmp_path: Path, command, text, says):
    path = tmp_path / "missing.yaml"
    if text is not None:
        path = tmp_path / "bad.yaml"
        path.write_text(text)
    args = [command, str(tmp_path), "-o", str(tmp_path / "x.png")] if command == "plot" else [command]
    res = helpers.microdubins_here(*args, "--arena", str(path))
    lines = [line for line in (res.stdout + res.stderr).splitlines() if line.strip()]
    assert res.returncode == 2 and len(lines) == 1 and says in lines[0] and "Traceback" not in lines[0], res


# -- the visualizer node -------------------------------------------------------------------------
@pytest.mark.ros
def test_the_visualizer_latches_the_arena_and_draws_the_bodies(tmp_path: Path):
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from microdubins_ros.core.cdr import encode_pose_array
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.visualizer import ARENA_MARKERS_TOPIC, MARKERS_TOPIC
    path = tmp_path / "arena.yaml"
    path.write_text(ARENA_YAML)
    with helpers.Processes() as procs:
        proc = procs.start([helpers.PYTHON, "-m", "microdubins_ros.nodes.visualizer", "--ros-args",
                            "-p", "robot_names:=[a, b]", "-p", "robot_radius:=[1.0, 2.0]",
                            "-p", f"arena_file:={path}", "-p", "robot_body_radius:=[0.2, 0.4]"])
        node = helpers.PrivateNode("arena_draw_test")
        try:
            poses_pub = node.node.create_publisher(PoseArray, "/robots/poses", qos.STATE)
            # a late subscriber: the node has published its arena before this one exists
            assert node.spin_until(lambda: poses_pub.get_subscription_count() > 0, 60.0), proc.poll()
            got: dict[str, list[Any]] = {ARENA_MARKERS_TOPIC: [], MARKERS_TOPIC: []}
            node.node.create_subscription(MarkerArray, ARENA_MARKERS_TOPIC, got[ARENA_MARKERS_TOPIC].append, qos.MAP)
            node.node.create_subscription(MarkerArray, MARKERS_TOPIC, got[MARKERS_TOPIC].append,
                                          QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
            assert node.spin_until(lambda: got[ARENA_MARKERS_TOPIC], 30.0)
            (msg,) = got[ARENA_MARKERS_TOPIC]
            width = mk.DEFAULT_STYLE.trail_width * 1.5           # the median turning radius
            check_arena_markers(msg, read_arena(path), width)

            def bodies() -> list[Any]:
                poses_pub.publish(encode_pose_array(5, "map", np.array([[1.0, 2.0], [3.0, 4.0]]), np.zeros(2)))
                for frame in got[MARKERS_TOPIC]:
                    found = [m for m in frame.markers if m.ns == "robots/body"]
                    if found:
                        return found
                return []
            found = node.spin_until(bodies, 30.0)
            assert [(m.pose.position.x, m.pose.position.y, m.scale.x) for m in found] == [(1.0, 2.0, 0.4),
                                                                                         (3.0, 4.0, 0.8)]
        finally:
            node.close()
            helpers.stop(proc)



@pytest.mark.ros
def test_the_view_draws_the_stacks_arena_file_and_bodies(tmp_path: Path):
    """The view asks the simulator for its arena_file and robot_body_radius (the same node that
    names the robots) and draws them in /scene."""
    pytest.importorskip("foxglove")
    from microdubins_ros.view.server import ViewServer
    path = tmp_path / "arena.yaml"
    path.write_text(ARENA_YAML)
    with helpers.Processes() as procs:
        proc = procs.start([helpers.PYTHON, "-m", "microdubins_ros.nodes.simulator", "--ros-args",
                            "-p", "robot_names:=[a, b]", "-p", "robot_x:=[0.0, 3.0]", "-p", "robot_y:=[0.0, 0.0]",
                            "-p", "robot_yaw:=[0.0, 0.0]", "-p", f"arena_file:={path}",
                            "-p", "robot_body_radius:=[0.2]"])
        log = io.StringIO()
        with ViewServer(port=0, out=log) as view:
            assert helpers.wait_until(lambda: view.scene.arena_source == str(path)
                                      and list(view.scene.bodies) == [0.2, 0.2], 60.0), \
                (view.scene.arena_source, view.scene.bodies, proc.poll(), log.getvalue())
            assert view.scene.names == ["a", "b"] and len(view.scene.arena.polygons) == 2
        helpers.stop(proc)


@pytest.mark.ros
def test_a_bad_arena_file_stops_the_visualizer_with_one_fatal_line(tmp_path: Path):
    import subprocess
    path = tmp_path / "bad.yaml"
    path.write_text("obstacles: [{polygon: [[0, 0], [1, 1], [1, 0], [0, 1]]}]")   # a bow tie
    out = subprocess.run([helpers.PYTHON, "-m", "microdubins_ros.nodes.visualizer", "--ros-args",
                          "-p", f"arena_file:={path}"],
                         capture_output=True, text=True, timeout=60, env=helpers.ros_env())
    lines = [line for line in (out.stdout + out.stderr).splitlines() if line.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0] and "self-intersects" in lines[0], out

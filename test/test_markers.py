"""RViz markers (issue 12): the visualizer's /robots/markers against the simulator's poses, and
the ROS-free scene model and marker encoding behind it.

One stack for the module (sim time 20x wall time): three robots of radii 0.5, 1 and 1.5 m, the
bundled visualizer (on ``use_sim_time``), and a second visualizer (``visualizer_fleet``,
``per_robot_pose_max: 2``, remapped to ``/robots/markers_fleet``) that draws the same robots
the fleet way (one SPHERE_LIST).  Markers are compared with the poses of the same instant (a
frame's stamp is the stamp of the poses it was drawn from), so positions must agree exactly.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

import helpers
from microdubins_ros.core import markers as mk
from microdubins_ros.core.cdr import decode_pose_array, encode_pose_array, yaw_from_quaternion
from microdubins_ros.core.model import alpha_from_yaw, circle_centre
from microdubins_ros.core.scene import FLEET, GOAL, MEETING, Scene
from microdubins_ros.core.units import NS_PER_S
from microdubins_ros.launch import load_config

NAMES = ["robot1", "robot2", "robot3"]
RADII = [0.5, 1.0, 1.5]
START = [(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (8.0, 0.0, 0.0)]  # x, y, alpha
FLEET_TOPIC = "/robots/markers_fleet"
TIMEOUT = 30.0


# -- unit tests of the scene model ---------------------------------------------------------------
def _moving_scene(n: int = 2, steps: int = 50, dt_ns: int = 50_000_000, **kw: Any) -> Scene:
    scene = Scene([f"r{i}" for i in range(n)], [1.0] * n, **kw)
    for k in range(steps):
        scene.update_poses(k * dt_ns, np.column_stack([np.full(n, 0.1 * k), np.arange(n)]), np.full(n, 0.01 * k))
    return scene


def test_trail_is_a_ring_buffer_of_the_last_trail_seconds_ending_at_the_current_pose():
    scene = _moving_scene(trail_seconds=1.0, trail_samples=11)  # stamps 0 .. 2.45 s every 50 ms
    t, xy = scene.trail()
    assert t[-1] == scene.stamp_ns == 49 * 50_000_000 and np.array_equal(xy[-1], scene.xy)
    assert np.all(np.diff(t) > 0) and t[0] >= scene.stamp_ns - NS_PER_S
    assert np.all(np.diff(t)[:-1] >= scene.trail_spacing_ns)  # buffered samples are spaced
    assert len(t) <= scene.trail_samples + 1 and xy.shape == (len(t), 2, 2)
    assert np.allclose(xy[:, 0, 0], t / NS_PER_S * 2.0)     # x = 0.1 per 50 ms: the right samples
    fade = scene.trail_fade(t)
    assert fade[-1] == 1.0 and np.all(np.diff(fade) > 0) and fade[0] < 0.2


def test_a_lost_track_stays_where_it_was_last_seen_and_is_marked_lost():
    """NaN rows (the tracker bridge's lost tracks) never reach a marker: the robot is drawn at its
    last known pose, faded and named "(lost)"; the other robots move on."""
    scene = _moving_scene(n=2, steps=5)
    before = scene.xy.copy()
    scene.update_poses(10 * 50_000_000, np.array([[np.nan, np.nan], [9.0, 9.0]]), np.array([np.nan, 0.5]))
    assert scene.lost.tolist() == [True, False]
    assert np.array_equal(scene.xy[0], before[0]) and np.array_equal(scene.xy[1], [9.0, 9.0])
    markers = mk.robot_markers(scene, mk.DEFAULT_STYLE)
    assert all(np.isfinite(m.pose).all() and (m.points is None or np.isfinite(m.points).all()) for m in markers)
    names = [m.text for m in markers if m.ns == "robots/name"]
    assert names == ["r0 (lost)", "r1"]
    scene.update_poses(11 * 50_000_000, np.array([[1.0, 1.0], [9.0, 9.0]]), np.array([0.0, 0.5]))
    assert not scene.lost.any() and np.array_equal(scene.xy[0], [1.0, 1.0])


def test_trail_restarts_when_time_goes_back_and_the_robot_set_changes_generation():
    scene = _moving_scene()
    gen = scene.generation
    scene.update_poses(0, np.zeros((2, 2)), np.zeros(2))  # clock reset / replay loop
    t, _ = scene.trail()
    assert list(t) == [0] and scene.generation == gen
    scene.update_poses(1, np.zeros((3, 2)), np.zeros(3))  # a third robot: new set
    assert scene.generation == gen + 1 and scene.names == ["robot_0", "robot_1", "robot_2"]
    assert np.all(scene.radius == scene.default_radius)
    scene.set_robots(["a", "b", "c"], [0.5, 1.0, 2.0])
    assert scene.generation == gen + 2 and list(scene.radius) == [0.5, 1.0, 2.0] and not scene.has_poses


def test_pose_array_bytes_field_and_turning_circles():
    scene = Scene(["a", "b"], [1.0, 2.0])
    yaw = np.array([0.3, -2.0])
    scene.update_pose_array(encode_pose_array(7 * NS_PER_S, "map", np.array([[1.0, 2.0], [3.0, 4.0]]), yaw))
    assert scene.stamp_ns == 7 * NS_PER_S and np.allclose(scene.yaw, yaw) and scene.xy[1, 1] == 4.0
    assert scene.field_sign == 0 and "off" in scene.field_text()
    scene.update_field(8, -1.0)
    assert scene.field_sign == -1 and "CW" in scene.field_text()
    want = circle_centre(scene.xy[:, 0], scene.xy[:, 1], np.asarray(alpha_from_yaw(yaw)), scene.radius, -1)
    assert np.allclose(scene.circle_centres(), want)
    assert np.allclose(np.hypot(*(scene.circle_centres() - scene.xy).T), [1.0, 2.0])


@pytest.mark.ros
def test_goals_from_topics_and_from_the_planners_status():
    scene = Scene(["a", "b", "c"], [1.0])
    scene.set_goal("", 1.0, 2.0)
    assert [(g.robot, g.x, g.y, g.kind) for g in scene.goals.values()] == [("", 1.0, 2.0, GOAL)]
    scene.update_status({"state": "executing", "kind": "goal", "robot": "b", "goal_id": "5.000000007",
                         "goal_x": "1", "goal_y": "2", "target_x": "1", "target_y": "2"})
    (g,) = scene.goals.values()  # the planner's view replaces the topic's
    assert (g.robot, g.state, g.stamp_ns) == ("b", "executing", 5 * NS_PER_S + 7)
    scene.update_status({"state": "executing", "kind": "fleet", "robot": "a,c", "target_x": "1,3",
                         "target_y": "2,4", "goal_id": "6.0"})
    assert {k: (g.x, g.y, g.kind) for k, g in scene.goals.items()} == {"a": (1.0, 2.0, FLEET), "c": (3.0, 4.0, FLEET)}
    scene.update_status({"state": "arrived", "kind": "rendezvous", "robot": "a,b", "target_x": "3.5",
                         "target_y": "6.06", "goal_id": "rendezvous-9"})
    assert scene.meeting_point == (3.5, 6.06) and [g.kind for g in scene.goals.values()] == [MEETING]
    scene.update_status({"state": "idle"})
    assert scene.meeting_point == (3.5, 6.06) and scene.planner_state == "idle"
    scene.update_status({"state": "cancelled", "kind": "goal", "robot": "a", "target_x": "1", "target_y": "1"})
    assert scene.goals == {}
    scene.set_fleet_goals(["a", "b"], [[1.0, float("nan")], [2.0, 3.0]])
    assert list(scene.goals) == ["b"]  # a non-finite target is not drawn
    scene.set_plan("a", [1, 2, 3], [[0, 0], [1, 1], [2, 0]])
    assert scene.plans["a"].end == (2.0, 0.0)


# -- unit tests of the markers -------------------------------------------------------------------
def _decoded(scene: Scene, style: mk.MarkerStyle, tracker: mk.MarkerTracker | None = None):
    from visualization_msgs.msg import MarkerArray
    markers = (tracker or mk.MarkerTracker()).frame(scene.generation, mk.scene_markers(scene, style))
    data = mk.encode_marker_array(scene.stamp_ns, "map", markers)
    msg = deserialize_message(data, MarkerArray)
    again = serialize_message(msg)  # rclpy's own bytes: the same layout (padding bytes may differ)
    assert len(again) == len(data) and deserialize_message(again, MarkerArray) == msg
    return msg


@pytest.mark.ros
def test_marker_bytes_are_rclpys_and_per_robot_markers_follow_the_scene():
    scene = _moving_scene(n=3)
    scene.update_field(1, 1.0)
    scene.set_goal("r1", 5.0, 6.0)
    scene.set_plan("r0", [1, 2], [[0.0, 0.0], [1.0, 1.0]])
    msg = _decoded(scene, mk.MarkerStyle(per_robot_max=3))
    by_ns: dict[str, list[Any]] = {}
    for m in msg.markers:
        by_ns.setdefault(m.ns, []).append(m)
    assert by_ns[""][0].action == mk.DELETEALL and msg.markers[0].ns == ""
    assert [m.id for m in by_ns["robots/disc"]] == [0, 1, 2]
    for m, (x, y) in zip(by_ns["robots/disc"], scene.xy, strict=True):
        assert (m.type, m.pose.position.x, m.pose.position.y, m.scale.x) == (mk.CYLINDER, x, y, 2.0)
    assert [m.text for m in by_ns["robots/name"]] == ["r0", "r1", "r2"]
    for m, yaw in zip(by_ns["robots/heading"], scene.yaw, strict=True):
        assert math.isclose(2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w), yaw, abs_tol=1e-12)
    trail = by_ns["robots/trail"][2]
    assert trail.type == mk.LINE_STRIP and len(trail.points) == len(trail.colors) >= 2
    assert (trail.points[-1].x, trail.points[-1].y) == tuple(scene.xy[2])
    assert trail.colors[-1].a == 1.0 and trail.colors[0].a < trail.colors[-1].a
    assert len(by_ns["robots/circle"]) == 3 and len(by_ns["plans"]) == 1
    assert by_ns["field"][0].text.startswith("field +1")
    assert (by_ns["goals"][0].pose.position.x, by_ns["goals"][0].pose.position.y) == (5.0, 6.0)
    assert by_ns["goals/label"][0].text == "goal r1"
    keys = [(m.ns, m.id) for m in msg.markers]
    assert len(keys) == len(set(keys))  # RViz flags duplicate (ns, id) pairs


@pytest.mark.ros
def test_above_per_robot_max_one_sphere_list_and_a_capped_points_trail():
    scene = _moving_scene(n=4)
    msg = _decoded(scene, mk.MarkerStyle(per_robot_max=3, fleet_trail_points=10))
    assert {m.ns for m in msg.markers} == {"", "fleet/robots", "fleet/trail", "field"}
    (spheres,) = [m for m in msg.markers if m.ns == "fleet/robots"]
    assert spheres.type == mk.SPHERE_LIST and spheres.scale.x == 2.0
    assert [(p.x, p.y) for p in spheres.points] == [tuple(r) for r in scene.xy]
    (trail,) = [m for m in msg.markers if m.ns == "fleet/trail"]
    assert trail.type == mk.POINTS and 0 < len(trail.points) <= 10 and len(trail.points) % 4 == 0
    assert len(trail.colors) == len(trail.points)


def test_tracker_deletes_what_a_frame_no_longer_draws():
    tracker = mk.MarkerTracker()
    a = [mk.Marker("goals", 0), mk.Marker("goals", 1)]
    first = tracker.frame(1, a)
    assert first[0].action == mk.DELETEALL and first[1:] == a
    second = tracker.frame(1, a[:1])
    assert [(m.ns, m.id, m.action) for m in second] == [("goals", 1, mk.DELETE), ("goals", 0, mk.ADD)]
    assert tracker.frame(1, a[:1]) == a[:1]
    assert tracker.frame(2, a[:1])[0].action == mk.DELETEALL  # new robot set


@pytest.mark.ros
def test_the_bundled_launch_config_has_the_visualizer_entry():
    import importlib.util
    (node,) = [n for n in load_config().nodes if n.name == "visualizer"]
    assert node.module == "microdubins_ros.nodes.visualizer"
    assert importlib.util.find_spec(node.module) is not None


def test_visualizer_parameter_table_matches_its_declarations():
    import dataclasses

    import test_docs_reference as ref

    from microdubins_ros.nodes.parameters import FleetParameters, default_of
    from microdubins_ros.nodes.visualizer import VisualizerParameters
    rows = ref.parameter_rows("visualizer")
    own = {f.name: f for f in dataclasses.fields(VisualizerParameters)
           if f.name not in {g.name for g in dataclasses.fields(FleetParameters)}}
    assert set(rows) == set(own)
    for name, f in own.items():
        row = rows[name]
        assert row["Type"] == ref.ros_type(f), name
        assert ref.same(ref.documented_default(row["Default"]), default_of(f)), name
        assert ref.documented_range(row["Range"]) == tuple(None if v is None else float(v)
                                                           for v in f.metadata["range"]), name
        assert row["Live"] == ("no" if f.metadata["read_only"] else "yes"), name


# -- the running stack ---------------------------------------------------------------------------
class Watch:
    """Markers of both visualizers and the poses, received on the client's node."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import PoseArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from visualization_msgs.msg import MarkerArray
        reliable = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        self.frames: dict[str, list[tuple[float, Any]]] = {"/robots/markers": [], FLEET_TOPIC: []}
        self.poses: dict[int, np.ndarray] = {}  # stamp -> (N, 3) x, y, yaw
        for topic in self.frames:
            node.create_subscription(MarkerArray, topic, lambda m, t=topic: self._on_markers(t, m), reliable)
        node.create_subscription(PoseArray, "/robots/poses", self._on_poses, reliable, raw=True)

    def _on_markers(self, topic: str, msg: Any) -> None:
        with self.lock:
            self.frames[topic].append((time.monotonic(), msg))
            del self.frames[topic][:-200]

    def _on_poses(self, data: bytes) -> None:
        t, _, p = decode_pose_array(data)
        with self.lock:
            self.poses[t] = np.column_stack([p[:, :2], yaw_from_quaternion(p[:, 3:7])])
            if len(self.poses) > 2000:
                del self.poses[min(self.poses)]

    def matched(self, topic: str, accept=lambda msg: True) -> tuple[Any, np.ndarray] | None:
        """The newest frame of ``topic`` that ``accept``s and whose instant's poses were received."""
        with self.lock:
            for _, msg in reversed(self.frames[topic]):
                if msg.markers and accept(msg):
                    stamp = helpers.header_ns(msg.markers[-1])
                    if stamp in self.poses:
                        return msg, self.poses[stamp]
        return None

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.frames[topic])


def by_ns(msg: Any) -> dict[str, list[Any]]:
    """The markers a frame adds (or replaces), by namespace; deletions left out."""
    out: dict[str, list[Any]] = {}
    for m in msg.markers:
        if m.action == mk.ADD:
            out.setdefault(m.ns, []).append(m)
    return out


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """The stack with both visualizers, its client, and the marker watch."""
    fleet_node = {"module": "microdubins_ros.nodes.visualizer", "enabled": True, "respawn": False,
                  "args": ["--ros-args", "-r", f"/robots/markers:={FLEET_TOPIC}"]}
    cfg = helpers.stack_config([(n, x, y, a) for n, (x, y, a) in zip(NAMES, START, strict=True)], robot_radius=RADII,
                               planner={"p": 0, "rendezvous_robots": NAMES[:2]},
                               nodes={"visualizer": {"module": "microdubins_ros.nodes.visualizer", "enabled": True},
                                      "visualizer_fleet": fleet_node})
    cfg["visualizer"] = {"ros__parameters": {"use_sim_time": True}}  # its timer stays on wall time
    cfg["visualizer_fleet"] = {"ros__parameters": {"per_robot_pose_max": 2}}
    with helpers.ready_stack(cfg, tmp_path_factory.mktemp("markers"), "markers_test_client") as (stack, client):
        watch = Watch(client.node)
        assert helpers.wait_until(lambda: watch.matched("/robots/markers") and watch.matched(FLEET_TOPIC),
                                  TIMEOUT), stack.log()[-3000:]
        yield stack, client, watch


def check_robots(msg: Any, poses: np.ndarray) -> dict[str, list[Any]]:
    """Per-robot markers against the poses of their instant: count, positions, radii, names."""
    ns = by_ns(msg)
    for kind in ("robots/disc", "robots/heading", "robots/name"):
        assert [m.id for m in ns[kind]] == [0, 1, 2], kind
    per_robot = zip(ns["robots/disc"], ns["robots/heading"], ns["robots/name"], strict=True)
    for i, (disc, arrow, name) in enumerate(per_robot):
        x, y, yaw = poses[i]
        assert (disc.type, disc.header.frame_id) == (mk.CYLINDER, "map")
        assert (disc.pose.position.x, disc.pose.position.y) == (x, y)
        assert disc.scale.x == disc.scale.y == 2 * RADII[i]
        assert (arrow.pose.position.x, arrow.pose.position.y) == (x, y)
        assert math.isclose(math.remainder(2 * math.atan2(arrow.pose.orientation.z, arrow.pose.orientation.w) - yaw,
                                           2 * math.pi), 0.0, abs_tol=1e-9)
        assert name.type == mk.TEXT_VIEW_FACING and name.text == NAMES[i]
        assert math.isclose(name.pose.position.x, x) and name.pose.position.y > y
    return ns


@pytest.mark.ros
def test_markers_match_the_poses_of_their_instant_at_rest(live):
    stack, client, watch = live
    msg, poses = watch.matched("/robots/markers")
    check_robots(msg, poses)
    assert np.allclose(poses[:, :2], [s[:2] for s in START])
    ns = by_ns(msg)
    assert ns["field"][0].text.startswith("field off")
    assert "robots/circle" not in ns  # no turning circle while the field is off


@pytest.mark.ros
def test_at_most_10_frames_per_wall_second_under_sim_time_at_20x(live):
    stack, client, watch = live
    start, t0 = watch.count("/robots/markers"), time.monotonic()
    helpers.wait_until(lambda: time.monotonic() - t0 > 4.0 and watch.count("/robots/markers") - start >= 30, 20.0)
    with watch.lock:
        times = [t for t, _ in watch.frames["/robots/markers"] if t >= t0]
    assert len(times) >= 10, len(times)  # it does publish
    # counted over >= 4 s on arrival, with two frames of slack: a loaded machine delivers a late
    # frame together with the next one (a 20 Hz visualizer would show some 80 frames here)
    span = times[-1] - times[0]
    assert len(times) - 1 <= 10.0 * span + 2, (len(times), span)


@pytest.mark.ros
def test_goal_marker_and_moving_markers_follow_the_robot(live):
    stack, client, watch = live
    goal = (2.0, 1.5)
    gid = client.send_goal(*goal, robot="robot1")

    def moving_frame(msg):
        ns = by_ns(msg)
        return "goals" in ns and "robots/circle" in ns and ns["field"][0].text.startswith("field ")\
            and not ns["field"][0].text.startswith("field off")
    start = [s[:2] for s in START]

    def moved() -> tuple[Any, np.ndarray] | None:
        """A frame with the field on whose robots have left the start (the first frame of a plan
        can be drawn at the switching instant itself, robots still at the start)."""
        found = watch.matched("/robots/markers", moving_frame)
        return found if found is not None and not np.allclose(found[1][:, :2], start) else None
    found = helpers.wait_until(moved, TIMEOUT)
    assert found, stack.log()[-3000:]  # the robots moved, and the markers show it
    msg, poses = found
    ns = check_robots(msg, poses)
    (sphere,) = ns["goals"]
    assert (sphere.pose.position.x, sphere.pose.position.y) == goal
    for i, trail in enumerate(ns["robots/trail"]):
        assert (trail.points[-1].x, trail.points[-1].y) == tuple(poses[i, :2])
        assert trail.colors[-1].a == 1.0 and trail.colors[0].a < 1.0
    for i, circle in enumerate(ns["robots/circle"]):  # on the circle the robot turns on
        pts = np.array([(p.x, p.y) for p in circle.points])
        centre = pts[:-1].mean(axis=0)
        assert math.isclose(np.hypot(*(poses[i, :2] - centre)), RADII[i], rel_tol=1e-6)
    verdict = client.verdict(gid, TIMEOUT)
    assert verdict is not None and verdict["state"] == "arrived", verdict
    arrived = helpers.wait_until(lambda: watch.matched(
        "/robots/markers", lambda m: any("(arrived)" in x.text for x in by_ns(m).get("goals/label", []))), TIMEOUT)
    assert arrived, stack.log()[-3000:]
    assert by_ns(arrived[0])["goals/label"][0].text == "goal robot1 (arrived)"


@pytest.mark.ros
def test_meeting_point_marker_of_a_rendezvous(live):
    stack, client, watch = live
    response = client.call("/rendezvous")
    assert response is not None and response.success, response
    gid = response.message.split("goal_id ")[1].rstrip(")")
    verdict = client.verdict(gid, TIMEOUT, states=("executing", "arrived", "failed"))
    assert verdict is not None and verdict["state"] != "failed", verdict
    target = (float(verdict["target_x"]), float(verdict["target_y"]))
    found = helpers.wait_until(lambda: watch.matched("/robots/markers", lambda m: "meeting" in by_ns(m)), TIMEOUT)
    assert found, stack.log()[-3000:]
    ns = by_ns(found[0])
    assert (ns["meeting"][0].pose.position.x, ns["meeting"][0].pose.position.y) == target
    assert ns["meeting/label"][0].text.startswith("meeting point robot1,robot2")
    assert "goals" not in ns  # the rendezvous replaced the goal: deleted, not drawn
    assert client.verdict(gid, TIMEOUT) is not None


@pytest.mark.ros
def test_above_per_robot_pose_max_the_robots_are_one_sphere_list(live):
    stack, client, watch = live
    msg, poses = watch.matched(FLEET_TOPIC)
    ns = by_ns(msg)
    assert not any(k.startswith("robots/") for k in ns), sorted(ns)
    (spheres,) = ns["fleet/robots"]
    assert spheres.type == mk.SPHERE_LIST and spheres.header.frame_id == "map"
    assert [(p.x, p.y) for p in spheres.points] == [tuple(p) for p in poses[:, :2]]
    assert spheres.scale.x == 2 * float(np.median(RADII))


# -- the shipped RViz config ---------------------------------------------------------------------
def test_rviz_config_shows_the_markers_with_the_publishers_qos_and_the_planners_goal_tools():
    import yaml

    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.planner import PlannerParameters
    from microdubins_ros.nodes.visualizer import MARKERS_TOPIC
    cfg = yaml.safe_load((helpers.ROOT / "config" / "microdubins.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "map"
    displays = {d["Class"].split("/")[-1] + ":" + str(d.get("Topic", {}).get("Value", "")): d for d in vm["Displays"]}
    words = {"Reliable": "RELIABLE", "Volatile": "VOLATILE", "Transient Local": "TRANSIENT_LOCAL"}

    def same_qos(topic: dict, profile) -> bool:
        return (words[topic["Reliability Policy"]] == profile.reliability.name
                and words[topic["Durability Policy"]] == profile.durability.name)
    markers = displays[f"MarkerArray:{MARKERS_TOPIC}"]
    assert same_qos(markers["Topic"], qos.STATE) and markers["Enabled"]
    namespaces = {"field", "fleet/robots", "fleet/trail", "goals", "goals/label", "meeting", "meeting/label",
                  "plans", "robots/body", "robots/circle", "robots/disc", "robots/heading", "robots/name",
                  "robots/trail"}
    assert set(markers["Namespaces"]) == namespaces
    from microdubins_ros.nodes.visualizer import ARENA_MARKERS_TOPIC
    arena = displays[f"MarkerArray:{ARENA_MARKERS_TOPIC}"]   # latched: a late RViz gets the arena
    assert same_qos(arena["Topic"], qos.MAP) and arena["Enabled"] and arena["Topic"]["Depth"] == qos.MAP.depth
    assert set(arena["Namespaces"]) == {"arena/polygons", "arena/outlines", "arena/circles", "arena/map"}
    grid = displays["Map:/map"]                               # the planner's /map, as map_server's
    assert same_qos(grid["Topic"], qos.MAP) and grid["Enabled"] and grid["Topic"]["Depth"] == qos.MAP.depth
    assert same_qos(displays["PoseArray:/robots/poses"]["Topic"], qos.STATE)
    for topic in ("/plan", "/robot1/plan", "/robot2/plan", "/robot3/plan"):
        assert same_qos(displays[f"Path:{topic}"]["Topic"], qos.PLAN), topic
    tools = {t["Class"].split("/")[-1]: t for t in vm["Tools"]}
    assert tools["SetGoal"]["Topic"]["Value"] == PlannerParameters().goal_topic == "/goal_pose"
    assert tools["PublishPoint"]["Topic"]["Value"] == "/clicked_point"
    for tool in ("SetGoal", "PublishPoint"):
        assert same_qos(tools[tool]["Topic"], qos.GOAL) and tools[tool]["Topic"]["Depth"] == qos.GOAL.depth


def test_the_rviz_image_displays_show_the_cameras_topics_best_effort():
    """The overlay (enabled) and the raw frames (the fall-back): topics the camera detector
    publishes and subscribes to, best effort like a camera (which matches a reliable publisher too)."""
    import yaml

    from microdubins_ros.nodes.camera_detector import OVERLAY_TOPIC, CameraDetectorParameters
    cfg = yaml.safe_load((helpers.ROOT / "config" / "microdubins.rviz").read_text())
    images = {d["Topic"]["Value"]: d for d in cfg["Visualization Manager"]["Displays"]
              if d["Class"] == "rviz_default_plugins/Image"}
    assert set(images) == {OVERLAY_TOPIC, CameraDetectorParameters().image_topic}
    assert images[OVERLAY_TOPIC]["Enabled"]
    for display in images.values():
        assert display["Topic"]["Reliability Policy"] == "Best Effort", display


def test_every_marker_namespace_is_in_the_rviz_config():
    import yaml
    cfg = yaml.safe_load((helpers.ROOT / "config" / "microdubins.rviz").read_text())
    (markers,) = [d for d in cfg["Visualization Manager"]["Displays"]
                  if d["Class"].endswith("/MarkerArray") and d["Topic"]["Value"] == "/robots/markers"]
    scene = _moving_scene(n=3)
    scene.set_bodies(0.1)
    scene.update_field(1, 1.0)
    scene.set_plan("r0", [1, 2], [[0.0, 0.0], [1.0, 1.0]])
    scene.set_goal("r1", 5.0, 6.0)
    drawn = {m.ns for m in mk.scene_markers(scene, mk.MarkerStyle(per_robot_max=3))}
    scene.set_goal("r0,r1", 1.0, 1.0, MEETING)
    drawn |= {m.ns for m in mk.scene_markers(scene, mk.MarkerStyle(per_robot_max=3))}
    drawn |= {m.ns for m in mk.scene_markers(scene, mk.MarkerStyle(per_robot_max=2))}
    assert drawn == set(markers["Namespaces"])


@pytest.mark.ros
def test_visualizer_topics_and_parameters_are_the_documented_ones(live):
    import dataclasses
    import io

    import test_docs_reference as ref

    from microdubins_ros.nodes.visualizer import VisualizerParameters
    stack, client, watch = live
    graph = ref.Graph(client.node, NAMES, io.StringIO())
    want = ref.documented_endpoints(graph, "visualizer")
    assert want["pub"] and want["sub"]

    def got() -> dict[str, set[tuple[str, str]]]:
        found = graph.endpoints("visualizer")
        found["sub"].discard(("/clock", "rosgraph_msgs/msg/Clock"))  # this one is on use_sim_time
        return found
    helpers.wait_until(lambda: got() == want, TIMEOUT)
    found = got()
    for kind in ("pub", "sub", "srv"):  # no services but the standard ones
        assert found[kind] == want[kind], (kind, sorted(found[kind] ^ want[kind]))
    names = graph.parameter_names("visualizer")
    assert names is not None
    assert names - ref.STANDARD_PARAMETERS == {f.name for f in dataclasses.fields(VisualizerParameters)}


@pytest.mark.ros
@pytest.mark.slow
def test_live_parameters_take_effect_and_start_up_ones_are_refused(live):
    from microdubins_ros.commands.param import ParamClient
    stack, client, watch = live
    params = ParamClient(client.node, "visualizer_fleet", TIMEOUT)
    try:
        assert params.set("publish_rate", 2.0) == (True, "")
        t0 = time.monotonic() + 0.6  # a frame of the old period may still come

        def since() -> list[float]:
            with watch.lock:
                return [t for t, _ in watch.frames[FLEET_TOPIC] if t >= t0]
        # 2 Hz: frames over arrival span, over 5 s (a loaded machine delays some frames and hands
        # them over in a burst: that moves single gaps, not the count; 10 Hz would give 50)
        assert helpers.wait_until(lambda: len(since()) >= 11, 30.0), since()
        times = since()
        rate = (len(times) - 1) / (times[-1] - times[0])
        assert 1.5 < rate < 2.7, (rate, np.diff(times))
        assert params.set("frame_id", "odom") == (True, "")
        assert helpers.wait_until(lambda: watch.matched(
            FLEET_TOPIC, lambda m: m.markers[-1].header.frame_id == "odom"), TIMEOUT)
        ok, reason = params.set("trail_seconds", 1.0)
        assert not ok and "read-only" in reason, reason
    finally:
        params.set("publish_rate", 10.0)
        params.set("frame_id", "map")


@pytest.mark.ros
def test_names_and_radii_are_enough_and_a_bad_radius_list_is_one_fatal_line():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.nodes.visualizer", "--ros-args",
                          "-p", "robot_names:=[a, b, c]", "-p", "robot_radius:=[1.0, 2.0]"],
                         capture_output=True, text=True, timeout=60, env=helpers.ros_env())
    lines = [line for line in (out.stdout + out.stderr).splitlines() if line.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0], out
    assert "robot_radius has 2 entries for 3 robots" in lines[0]
    from microdubins_ros.nodes.visualizer import VisualizerParameters
    fleet = VisualizerParameters(robot_names=["a", "b", "c"], robot_radius=[0.5]).drawn_fleet()
    assert fleet.names == ["a", "b", "c"] and list(fleet.radius) == [0.5] * 3

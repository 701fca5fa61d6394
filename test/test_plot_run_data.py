"""What `microdubins plot` reads from a bag: names, exact switch points, field steps, goals.

A two-robot run is written with BagWriter the way the stack publishes it (sim-time stamps,
wall-clock log times), including a cancel stamped 0 ("on receipt") and a rendezvous status.
"""
from __future__ import annotations

import math
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import MagneticField

from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.trajectory import load_run
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.commands.plot import plot_bag
from microdubins_ros.core.units import NS_PER_S

WALL0 = 1_800_000_000_000_000_000   # log times: wall clock, far from the sim-time stamps


def stamped(msg, t_ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, NS_PER_S)
    return msg


def poses(t_ns: int, points: list[tuple[float, float]]) -> PoseArray:
    msg = PoseArray()
    for x, y in points:
        pose = Pose()
        pose.position.x, pose.position.y = x, y
        msg.poses.append(pose)
    return stamped(msg, t_ns)


def field(t_ns: int, bz: float) -> MagneticField:
    msg = MagneticField()
    msg.magnetic_field.z = bz
    return stamped(msg, t_ns)


def write_run(folder: Path) -> None:
    # robot2 is index 0 of the PoseArray, robot1 index 1: names must come from /<name>/pose
    track = {t: [(0.1 * t, 1.0), (0.1 * t, -1.0)] for t in range(1, 11)}
    with BagWriter(folder) as w:
        ids = {name: w.add_topic(name, kind) for name, kind in [
            ("/robots/poses", "geometry_msgs/msg/PoseArray"),
            ("/robots/poses_at_events", "geometry_msgs/msg/PoseArray"),
            ("/robot2/pose", "geometry_msgs/msg/PoseStamped"),
            ("/robot1/pose", "geometry_msgs/msg/PoseStamped"),
            ("/field", "sensor_msgs/msg/MagneticField"),
            ("/robots/goals", "geometry_msgs/msg/PoseArray"),
            ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")]}

        def put(topic: str, msg, k: int) -> None:
            w.write(ids[topic], serialize_message(msg), WALL0 + k * 10_000_000, WALL0)

        k = 0
        status = DiagnosticStatus(name="microdubins/planner", values=[
            KeyValue(key="state", value="executing"), KeyValue(key="kind", value="rendezvous"),
            KeyValue(key="target_x", value="0.5"), KeyValue(key="target_y", value="0")])
        put("/diagnostics", DiagnosticArray(status=[status]), k)
        put("/robots/goals", poses(0, [(3.0, 1.0), (4.0, -1.0)]), k)  # a fleet goal: one target per robot
        put("/field", field(0, 0.0), k)                  # the planner's start-up "off" (stamp 0)
        for t, points in track.items():
            k += 1
            if t > 1:    # the first PoseArray was lost (best effort): t = 2 names the robots
                put("/robots/poses", poses(t * NS_PER_S, points), k)
            single = PoseStamped()
            single.pose.position.x, single.pose.position.y = points[1]
            put("/robot1/pose", stamped(single, t * NS_PER_S), k)
            single = PoseStamped()
            single.pose.position.x, single.pose.position.y = points[0]
            put("/robot2/pose", stamped(single, t * NS_PER_S), k)
            if t == 2:   # the whole schedule, published ahead: +1 at 2.5 s, -1 at 4.5 s, off at 6.5 s
                for when, bz in [(2.5, 1.0), (4.5, -1.0), (6.5, 0.0)]:
                    put("/field", field(int(when * NS_PER_S), bz), k)
            if t in (4, 6):  # exact event poses at the switch instants, between ticks
                put("/robots/poses_at_events", poses(int((t + 0.5) * NS_PER_S), [(9.0, 9.0), (8.0, 8.0)]), k)
        put("/field", field(0, 1.0), k + 1)              # stamp 0 = on receipt: at the newest stamp


def test_load_run_names_switches_and_goals(tmp_path: Path) -> None:
    write_run(tmp_path / "run")
    with BagReader(tmp_path / "run") as bag:
        run = load_run(bag)
    assert run.names == ["robot2", "robot1"]
    assert run.field_source == "/field"
    # steps in sim time from the first change (2.5 s); the leading "off" is dropped; the final
    # stamp-0 command sits at the newest state stamp (10 s), never at its wall-clock log time
    assert run.field_signs == [1, -1, 0, 1]
    assert [round(t, 9) for t in run.field_times] == [0.0, 2.0, 4.0, 7.5]
    assert run.switch_times == [2.0]                      # only +1 -> -1 is a switch
    assert run.switch_points[1] == [(8.0, 8.0)]           # the exact event pose at 4.5 s
    assert run.stop_points[0] == [(9.0, 9.0)]             # field off at 6.5 s
    assert run.goals == [("meeting point", 0.5, 0.0), ("fleet target 1", 3.0, 1.0), ("fleet target 2", 4.0, -1.0)]
    assert math.isclose(run.end_time, 7.5)


def test_plot_bag_writes_a_png(tmp_path: Path) -> None:
    write_run(tmp_path / "run")
    out = tmp_path / "run.png"
    plot_bag(tmp_path / "run", out, "two robots")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000

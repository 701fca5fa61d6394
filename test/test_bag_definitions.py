"""Schema text: rosbag2's rule (root verbatim, then each dependency once, depth-first, sorted,
after 80 '=' and 'MSG: pkg/Type'). Two nested types are checked against texts written out
by hand from the installed .msg files; every type the stack publishes is checked section
by section; and a recorded bag must carry exactly that text."""
from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from microdubins_ros.bag.msgdefs import message_definition, msg_dependencies, package_share, split_type
from microdubins_ros.bag.writer import BagWriter

SEP = "=" * 80

TIME_TEXT = (
    "# This message communicates ROS Time defined here:\n"
    "# https://design.ros2.org/articles/clock_and_time.html\n"
    "\n"
    "# The seconds component, valid over all int32 values.\n"
    "int32 sec\n"
    "\n"
    # the installed Time.msg has a trailing space on this line
    "# The nanoseconds component, valid in the range [0, 1e9), to be added to the seconds "
    "component. \n"
    "# e.g.\n"
    "# The time -1.7 seconds is represented as {sec: -2, nanosec: 3e8}\n"
    "# The time 1.7 seconds is represented as {sec: 1, nanosec: 7e8}\n"
    "uint32 nanosec\n")

HEADER_TEXT = (
    "# Standard metadata for higher-level stamped data types.\n"
    "# This is generally used to communicate timestamped data\n"
    "# in a particular coordinate frame.\n"
    "\n"
    "# Two-integer timestamp that is expressed as seconds and nanoseconds.\n"
    "builtin_interfaces/Time stamp\n"
    "\n"
    "# Transform frame with which this data is associated.\n"
    "string frame_id\n")

POSE_ARRAY_EXPECTED = (
    "# An array of poses with a header for global reference.\n"
    "\n"
    "std_msgs/Header header\n"
    "\n"
    "Pose[] poses\n"
    "\n" + SEP + "\nMSG: geometry_msgs/Pose\n"
    "# A representation of pose in free space, composed of position and orientation.\n"
    "\n"
    "Point position\n"
    "Quaternion orientation\n"
    "\n" + SEP + "\nMSG: geometry_msgs/Point\n"
    "# This contains the position of a point in free space\n"
    "float64 x\n"
    "float64 y\n"
    "float64 z\n"
    "\n" + SEP + "\nMSG: geometry_msgs/Quaternion\n"
    "# This represents an orientation in free space in quaternion form.\n"
    "\n"
    "float64 x 0\n"
    "float64 y 0\n"
    "float64 z 0\n"
    "float64 w 1\n"
    "\n" + SEP + "\nMSG: std_msgs/Header\n" + HEADER_TEXT +
    "\n" + SEP + "\nMSG: builtin_interfaces/Time\n" + TIME_TEXT)

DIAGNOSTIC_ARRAY_EXPECTED = (
    "# This message is used to send diagnostic information about the state of the robot.\n"
    "std_msgs/Header header # for timestamp\n"
    "DiagnosticStatus[] status # an array of components being reported on\n"
    "\n" + SEP + "\nMSG: diagnostic_msgs/DiagnosticStatus\n"
    "# This message holds the status of an individual component of the robot.\n"
    "\n"
    "# Possible levels of operations.\n"
    "byte OK=0\n"
    "byte WARN=1\n"
    "byte ERROR=2\n"
    "byte STALE=3\n"
    "\n"
    "# Level of operation enumerated above.\n"
    "byte level\n"
    "# A description of the test/component reporting.\n"
    "string name\n"
    "# A description of the status.\n"
    "string message\n"
    "# A hardware unique string.\n"
    "string hardware_id\n"
    "# An array of values associated with the status.\n"
    "KeyValue[] values\n"
    "\n"
    "\n" + SEP + "\nMSG: diagnostic_msgs/KeyValue\n"
    "# What to label this value when viewing.\n"
    "string key\n"
    "# A value to track over time.\n"
    "string value\n"
    "\n" + SEP + "\nMSG: std_msgs/Header\n" + HEADER_TEXT +
    "\n" + SEP + "\nMSG: builtin_interfaces/Time\n" + TIME_TEXT)

# Dependency order worked out by hand from the .msg files (sorted at each level, DFS, once).
SECTIONS = {
    "geometry_msgs/msg/PoseArray": ["geometry_msgs/Pose", "geometry_msgs/Point",
                                    "geometry_msgs/Quaternion", "std_msgs/Header",
                                    "builtin_interfaces/Time"],
    "geometry_msgs/msg/PoseStamped": ["geometry_msgs/Pose", "geometry_msgs/Point",
                                      "geometry_msgs/Quaternion", "std_msgs/Header",
                                      "builtin_interfaces/Time"],
    "geometry_msgs/msg/PointStamped": ["geometry_msgs/Point", "std_msgs/Header",
                                       "builtin_interfaces/Time"],
    "sensor_msgs/msg/MagneticField": ["geometry_msgs/Vector3", "std_msgs/Header",
                                      "builtin_interfaces/Time"],
    "nav_msgs/msg/Path": ["geometry_msgs/PoseStamped", "geometry_msgs/Pose",
                          "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/Header",
                          "builtin_interfaces/Time"],
    "rosgraph_msgs/msg/Clock": ["builtin_interfaces/Time"],
    "diagnostic_msgs/msg/DiagnosticArray": ["diagnostic_msgs/DiagnosticStatus",
                                            "diagnostic_msgs/KeyValue", "std_msgs/Header",
                                            "builtin_interfaces/Time"],
}


def _msg_file(type_name: str) -> str:
    package, name = split_type(type_name)
    share = package_share(package)
    assert share is not None, package
    return (share / "msg" / f"{name}.msg").read_text(encoding="utf-8")


def test_pose_array_text_by_hand() -> None:
    d = message_definition("geometry_msgs/msg/PoseArray")
    assert d.encoding == "ros2msg"
    assert d.text == POSE_ARRAY_EXPECTED


def test_diagnostic_array_text_by_hand() -> None:
    d = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert d.encoding == "ros2msg"
    assert d.text == DIAGNOSTIC_ARRAY_EXPECTED


@pytest.mark.parametrize("type_name", sorted(SECTIONS))
def test_sections_in_rosbag2_order(type_name: str) -> None:
    text = message_definition(type_name).text
    parts = text.split("\n" + SEP + "\n")
    assert parts[0] == _msg_file(type_name)
    names = []
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        assert head.startswith("MSG: ")
        names.append(head[5:])
        assert body == _msg_file(head[5:]), head
    assert names == SECTIONS[type_name]


def test_dependency_regex_skips_primitives_and_prefixes_bare_names() -> None:
    text = "int32 a\nPose p\nstd_msgs/Header[] h\nfloat64[9] c # Foo bar\nstring<=5 s\n"
    assert msg_dependencies(text, "geometry_msgs") == ["geometry_msgs/Pose", "std_msgs/Header"]


def test_unknown_type_has_unknown_encoding() -> None:
    assert message_definition("no_such_pkg/msg/Nothing").encoding == "unknown"
    assert message_definition("not a type").encoding == "unknown"


@pytest.mark.ros
def test_bag_schema_is_the_rule_text_and_decodes(tmp_path: Path) -> None:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    path_msg = PathMsg(poses=[PoseStamped()])
    path_msg.poses[0].pose.position.x = 4.25
    with BagWriter(tmp_path / "defs") as writer:
        ids = {t: writer.add_topic(f"/t{i}", t) for i, t in enumerate(sorted(SECTIONS))}
        writer.write(ids["nav_msgs/msg/Path"], serialize_message(path_msg), 10, 9)
        writer.write(ids["rosgraph_msgs/msg/Clock"], serialize_message(Clock()), 11, 9)
    with open(tmp_path / "defs" / "defs_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        by_name = {s.name: s for s in summary.schemas.values()}
        for type_name in SECTIONS:
            assert by_name[type_name].encoding == "ros2msg"
            assert by_name[type_name].data.decode() == message_definition(type_name).text
        decoded = [m for *_, m in reader.iter_decoded_messages()]
    assert decoded[0].poses[0].pose.position.x == 4.25

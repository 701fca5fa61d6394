"""ros2's verbs without ROS (issue 22, item 5): the parsers, the YAML setter, the output shapes
(``topic hz``, ``topic info -v``, ``node list``/``info``), and bad input refused before any ROS
context (one line, exit 2): unknown types, bad YAML, fields that do not exist, rates <= 0."""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
from geometry_msgs.msg import PoseArray, PoseStamped
from sensor_msgs.msg import MagneticField
from std_msgs.msg import ByteMultiArray, Int8, String
from std_srvs.srv import SetBool

from microdubins_ros.cli import build_parser
from microdubins_ros.commands import msg_values, node_info, node_list, service_call, topic_hz, topic_info
from microdubins_ros.commands.tool_args import UsageError


# -- parsing -----------------------------------------------------------------------------------
def test_the_verbs_parse_with_ros2s_flags() -> None:
    args = build_parser("topic").parse_args(
        ["topic", "pub", "/x", "std_msgs/msg/String", "{data: a}", "-t", "3", "-r", "5", "--qos-reliability",
         "best_effort", "-w", "2"])
    assert (args.verb, args.topic, args.values, args.times, args.rate, args.qos_reliability,
            args.wait_matching_subscriptions) == ("pub", "/x", "{data: a}", 3, 5.0, "best_effort", 2)
    assert build_parser("topic").parse_args(["topic", "info", "-v", "/x"]).verbose
    assert build_parser("topic").parse_args(["topic", "hz", "/a", "/b", "-w", "5"]).topics == ["/a", "/b"]
    assert build_parser("node").parse_args(["node", "list", "-a", "-c"]).count_nodes
    call = build_parser("service").parse_args(["service", "call", "/s", "std_srvs/srv/SetBool", "{data: true}"])
    assert (call.first, call.second) == ("std_srvs/srv/SetBool", "{data: true}")


@pytest.mark.parametrize(("words", "expected"), [
    ([], (None, "{}")), (["{data: true}"], (None, "{data: true}")),
    (["std_srvs/srv/SetBool"], ("std_srvs/srv/SetBool", "{}")), (["std_srvs/SetBool"], ("std_srvs/SetBool", "{}")),
    (["std_srvs/srv/SetBool", "data: true"], ("std_srvs/srv/SetBool", "data: true")),
])
def test_service_call_tells_a_type_from_yaml(words: list[str], expected: tuple[Any, str]) -> None:
    assert service_call.split_arguments(words) == expected


# -- the YAML setter ---------------------------------------------------------------------------
def test_values_fill_nested_messages_sequences_and_stamps() -> None:
    msg = PoseArray()
    stamps = msg_values.set_fields(msg, msg_values.parse_values(
        "{header: auto, poses: [{position: {x: 1, y: 2.5}}, {orientation: {w: 0.5}}]}"))
    assert [(p.position.x, p.position.y, p.orientation.w) for p in msg.poses] == [(1.0, 2.5, 1.0), (0.0, 0.0, 0.5)]
    assert isinstance(msg.poses[0].position.x, float)
    msg_values.stamp_all(stamps, 3_000_000_007)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 7)
    pose = PoseStamped()
    assert len(msg_values.set_fields(pose, {"header": {"stamp": "now", "frame_id": "map"}})) == 1
    assert pose.header.frame_id == "map"
    field = MagneticField()
    msg_values.set_fields(field, msg_values.parse_values("{magnetic_field: {z: -1e-3}}"))   # PyYAML's text 1e-3
    assert field.magnetic_field.z == -1e-3
    raw = ByteMultiArray()
    msg_values.set_fields(raw, {"data": [1, 255]})
    assert raw.data == [b"\x01", b"\xff"]  # rosidl's form of a byte sequence


@pytest.mark.parametrize(("cls", "text", "words"), [
    (String, "{nope: 1}", "std_msgs/msg/String has no field 'nope'"),
    (PoseStamped, "{pose: {position: {w: 1}}}", "has no field 'pose.position.w'"),
    (PoseStamped, "{pose: 3}", "field 'pose' is a geometry_msgs/Pose message"),
    (Int8, "{data: 300}", "out of range -128 to 127"),
    (Int8, "{data: 1.5}", "give a whole number"),
    (SetBool.Request, "{data: 1}", "give true or false"),
    (MagneticField, "{magnetic_field_covariance: [1, 2]}", "give exactly 9 items"),
    (PoseArray, "{poses: [3]}", "item 0 of field 'poses' must be a mapping"),
    (String, "{data: [1, 2]}", "give a text"),
    (String, "{data: 'a", "bad YAML values"),
    (String, "- a list", "must be a YAML mapping"),
])
def test_a_mistake_in_the_values_is_one_usage_error(cls: Any, text: str, words: str) -> None:
    with pytest.raises(UsageError, match="") as caught:
        msg_values.set_fields(cls(), msg_values.parse_values(text))
    assert words in str(caught.value) and "\n" not in str(caught.value)


def test_service_types_by_name() -> None:
    assert msg_values.service_class("std_srvs/srv/SetBool") is SetBool
    assert msg_values.service_class("std_srvs/SetBool") is SetBool
    for name, words in (("std_msgs/msg/String", "not a service type"), ("std_srvs/srv/Nope", "not installed"),
                        ("os/srv/path", "not installed"), ("../x", "not a service type")):
        with pytest.raises(UsageError, match=words):
            msg_values.service_class(name)


# -- output shapes -----------------------------------------------------------------------------
def test_hz_statistics_and_ros2s_lines() -> None:
    stats = topic_hz.HzStats(window=3)
    assert stats.take() is None
    for t in (0, 100_000_000, 200_000_000, 400_000_000, 500_000_000):   # intervals .1 .1 .2 .1 s
        stats.add(t)
    rate, lo, hi, std, n = stat = stats.take()
    assert n == 3 and lo == pytest.approx(0.1) and hi == pytest.approx(0.2)   # the last 3 intervals
    assert rate == pytest.approx(1 / (0.4 / 3)) and std == pytest.approx(0.0471404, rel=1e-5)
    assert stats.take() is None                                              # nothing new since
    assert topic_hz.format_stat(stat) == ("average rate: 7.500\n\tmin: 0.100s max: 0.200s std dev: 0.04714s "
                                          "window: 3")
    table = topic_hz.format_table([("/a", stat), ("/long_topic", (20.0, 0.05, 0.05, 0.0, 9))]).splitlines()
    assert table[0].split() == ["topic", "rate", "min_delta", "max_delta", "std_dev", "window"]
    assert set(table[1]) == {"="} and len(table[1]) == len(table[0])
    assert table[3].split() == ["/long_topic", "20.000", "0.050", "0.050", "0.00000", "9"]
    stats.add(100)                                                           # the clock went back
    assert stats.take() is None


def _endpoint(kind: str) -> Any:
    policy = SimpleNamespace
    qos = SimpleNamespace(history=policy(name="KEEP_LAST"), depth=5, reliability=policy(name="RELIABLE"),
                          durability=policy(name="VOLATILE"), lifespan="Infinite", deadline="Infinite",
                          liveliness=policy(name="AUTOMATIC"), liveliness_lease_duration="Infinite")
    return SimpleNamespace(node_name="n", node_namespace="/lab1", topic_type="std_msgs/msg/String",
                           topic_type_hash="RIHS01_ab", endpoint_type=policy(name=kind),
                           endpoint_gid=[1, 15, 171], qos_profile=qos)


def test_topic_info_blocks_as_ros2_prints_them() -> None:
    plain = topic_info.info_text(["std_msgs/msg/String"], [_endpoint("PUBLISHER")], [], False)
    assert plain == "Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 0\n"
    verbose = topic_info.info_text(["std_msgs/msg/String"], [_endpoint("PUBLISHER")],
                                   [_endpoint("SUBSCRIPTION")], True)
    assert verbose.startswith("Type: std_msgs/msg/String\n\nPublisher count: 1\n\nNode name: n\n"
                              "Node namespace: /lab1\nTopic type: std_msgs/msg/String\n"
                              "Topic type hash: RIHS01_ab\nEndpoint type: PUBLISHER\nGID: 01.0f.ab\n"
                              "QoS profile:\n  Reliability: RELIABLE\n  History (Depth): KEEP_LAST (5)\n"
                              "  Durability: VOLATILE\n  Lifespan: Infinite\n  Deadline: Infinite\n"
                              "  Liveliness: AUTOMATIC\n  Liveliness lease duration: Infinite\n\n"
                              "Subscription count: 1\n\nNode name: n\n"), verbose
    assert verbose.endswith("Liveliness lease duration: Infinite\n\n")


def test_node_names_and_info_layout() -> None:
    pairs = [("planner", "/"), ("_hidden", "/"), ("sim", "/lab1"), ("microdubins_node_list", "/"), ("planner", "/")]
    assert node_list.node_names(pairs, False, "/microdubins_node_list") == ["/lab1/sim", "/planner", "/planner"]
    assert "/_hidden" in node_list.node_names(pairs, True, "/microdubins_node_list")
    sections: list[list[tuple[str, list[str]]]] = [[("/in", ["std_msgs/msg/String"])], [],
                                                   [("/p/_hidden", ["x/srv/Y"])], [], [], []]
    text = node_info.info_text("/p", sections, include_hidden=False)
    assert text == ("/p\n  Subscribers:\n    /in: std_msgs/msg/String\n  Publishers:\n\n  Service Servers:\n\n"
                    "  Service Clients:\n\n  Action Servers:\n\n  Action Clients:\n\n")


# -- bad input before ROS ---------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "words"), [
    (("topic", "pub", "/x", "std_msgs/msg/Nope"), "message type 'std_msgs/msg/Nope' is not installed"),
    (("topic", "pub", "/x", "no_such_pkg/msg/X"), "is not installed"),
    (("topic", "pub", "/x", "not-a-type"), "not a message type"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "{data: [1"), "bad YAML values"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "{date: hi}"), "has no field 'date'"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "-r", "0"), "argument -r/--rate: must be > 0"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "-r", "1e-300"), "--rate must be at least"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "--max-wait-time-secs", "2"), "--max-wait-time-secs needs"),
    (("topic", "pub", "/x", "std_msgs/msg/String", "--once", "-t", "2"), "not allowed with argument"),
    (("topic", "hz", "/x", "-w", "0"), "must be >= 1"),
    (("topic", "hz", "/x", "--filter", "m.data =="), "invalid --filter expression"),
    (("topic", "hz", "/x", "--duration", "0"), "must be > 0"),
    (("topic", "nope"), "invalid choice: 'nope'"),
    (("service", "call", "/s", "std_srvs/srv/Nope"), "service type 'std_srvs/srv/Nope' is not installed"),
    (("service", "call", "/s", "std_msgs/msg/String"), "not a service type"),
    (("service", "call", "/s", "std_srvs/srv/SetBool", "{data: maybe}"), "give true or false"),
    (("service", "call", "/s", "std_srvs/srv/SetBool", "{x: 1}"), "has no field 'x'"),
    (("service", "call", "/s", "std_srvs/srv/SetBool", "-r", "-2"), "argument -r/--rate"),
    (("service", "call", "/s", "std_srvs/srv/SetBool", "{}", "extra"), "unrecognized arguments: extra"),
    (("node", "list", "--wait", "0"), "must be > 0"),
])
def test_bad_input_is_one_line_exit_2_before_ros(argv: tuple[str, ...], words: str, capsys: Any,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from microdubins_ros.cli import main
    from microdubins_ros.commands import graph

    def no_ros(*_a: Any, **_k: Any) -> Any:
        raise AssertionError(f"{argv} reached ROS (make_node)")
    monkeypatch.setattr(graph, "make_node", no_ros)
    capsys.readouterr()
    try:
        status = main(list(argv))
    except SystemExit as exc:          # argparse's own errors
        status = exc.code
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and words in lines[0], (status, err)
    assert "Traceback" not in err

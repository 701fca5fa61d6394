"""Service events as Jazzy records them, and bag info / replay of bags that hold them.

Schema: a ``<service>/_service_event`` topic of type ``pkg/srv/Name_Event`` gets the service's
``.srv`` text after an 80-'=' line and ``SRV: pkg/srv/Name``, then each dependency (``MSG:``,
or the IDL fallback); expected texts are put together here from the installed files. ``bag
info`` lists such topics under Services (Event Count; -v: distinct requests and responses by
client gid and sequence number) and leaves them out of Messages and of ``-t``. A bag in the
style of rosbag2's ``bag_with_topics_and_service_events`` (two topics, two services, client
and server events) replays to a listener with equal values; and `microdubins record` of a
live service with introspection on writes the same layout."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

from helpers import PYTHON, PrivateNode, assert_all_same, microdubins_here, stop
from microdubins_ros.bag.info import event_info
from microdubins_ros.bag.msgdefs import definition_type, is_service_event_topic, message_definition
from microdubins_ros.bag.writer import BagWriter

SEP = "=" * 80
SHARE = Path(sys.prefix) / "share"
T0 = 1_700_000_000_000_000_000


def share_text(relative: str) -> str:
    with open(SHARE / relative, encoding="utf-8", newline="") as handle:
        return handle.read()


# -- schema text -----------------------------------------------------------------------------
def test_service_event_topics_are_told_apart_as_rosbag2_does() -> None:
    assert is_service_event_topic("/params/_service_event", "rcl_interfaces/srv/GetParameters_Event")
    assert not is_service_event_topic("/params/events", "rcl_interfaces/srv/GetParameters_Event")
    assert not is_service_event_topic("/_service_event", "rcl_interfaces/srv/GetParameters_Event")
    assert not is_service_event_topic("/a/_service_event", "rcl_interfaces/msg/Log")
    assert not is_service_event_topic("/a/_service_event", "rcl_interfaces/srv/GetParameters")
    assert definition_type("/p/_service_event", "rcl_interfaces/srv/GetParameters_Event") == \
        "rcl_interfaces/srv/GetParameters"
    assert definition_type("/chatter", "std_msgs/msg/String") == "std_msgs/msg/String"


def test_service_schema_is_srv_text_then_dependencies() -> None:
    d = message_definition("rcl_interfaces/srv/GetParameters")
    assert d.encoding == "ros2msg"
    assert d.text == (SEP + "\nSRV: rcl_interfaces/srv/GetParameters\n"
                      + share_text("rcl_interfaces/srv/GetParameters.srv")
                      + "\n" + SEP + "\nMSG: rcl_interfaces/ParameterValue\n"
                      + share_text("rcl_interfaces/msg/ParameterValue.msg"))
    # request and response dependencies, sorted, depth-first, each once
    d = message_definition("rcl_interfaces/srv/SetParameters")
    assert d.encoding == "ros2msg"
    assert d.text == (SEP + "\nSRV: rcl_interfaces/srv/SetParameters\n"
                      + share_text("rcl_interfaces/srv/SetParameters.srv")
                      + "\n" + SEP + "\nMSG: rcl_interfaces/Parameter\n"
                      + share_text("rcl_interfaces/msg/Parameter.msg")
                      + "\n" + SEP + "\nMSG: rcl_interfaces/ParameterValue\n"
                      + share_text("rcl_interfaces/msg/ParameterValue.msg")
                      + "\n" + SEP + "\nMSG: rcl_interfaces/SetParametersResult\n"
                      + share_text("rcl_interfaces/msg/SetParametersResult.msg"))
    assert d.text.count("MSG: rcl_interfaces/ParameterValue") == 1


def test_primitive_only_service_is_labelled_unknown_like_jazzy() -> None:
    # Jazzy sets the encoding from the dependencies found: none for Trigger, so "unknown"
    d = message_definition("std_srvs/srv/Trigger")
    assert d.encoding == "unknown"
    assert d.text == SEP + "\nSRV: std_srvs/srv/Trigger\n" + share_text("std_srvs/srv/Trigger.srv")


def test_missing_service_and_event_type_as_root_are_empty() -> None:
    assert message_definition("no_such_pkg/srv/Nope").text == ""
    # a *_Event type on a topic that is not a service-event topic: rosbag2 finds no .srv
    d = message_definition("rcl_interfaces/srv/GetParameters_Event")
    assert (d.encoding, d.text) == ("unknown", "")


def test_idl_fallback_of_a_service_dependency(tmp_path: Path, monkeypatch) -> None:
    """A dependency with only an .idl: rosbag2 has already written "MSG: dep" when the .msg
    lookup fails, so an empty MSG section precedes the IDL one."""
    pkg = tmp_path / "share" / "md_fake_srvs"
    (pkg / "srv").mkdir(parents=True)
    (pkg / "msg").mkdir()
    (pkg / "srv" / "UsesIdl.srv").write_text("md_fake_srvs/OnlyIdl req\n---\nbool ok\n")
    idl = ("module md_fake_srvs {\n  module msg {\n    struct OnlyIdl {\n      float x;\n"
           "    };\n  };\n};\n")
    (pkg / "msg" / "OnlyIdl.idl").write_text(idl)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    d = message_definition("md_fake_srvs/srv/UsesIdl")
    assert d.encoding == "ros2idl"
    assert d.text == (SEP + "\nSRV: md_fake_srvs/srv/UsesIdl\n"
                      "md_fake_srvs/OnlyIdl req\n---\nbool ok\n"
                      "\n" + SEP + "\nMSG: md_fake_srvs/OnlyIdl\n"
                      "\n" + SEP + "\nIDL: md_fake_srvs/OnlyIdl\n" + idl)


# -- a bag with topics and service events ----------------------------------------------------
GID_CLIENT = list(range(1, 17))
GID_OTHER = [7] * 16


def event(cls: Any, kind: int, gid: list[int], seq: int, sec: int) -> Any:
    """One service event: ``kind`` 0..3 (request sent/received, response sent/received)."""
    msg = cls.Event()
    msg.info.event_type = kind
    msg.info.stamp.sec = sec
    msg.info.client_gid = gid
    msg.info.sequence_number = seq
    if kind < 2:
        msg.request = [cls.Request(names=[f"p{seq}"])] if cls is GetParameters else [cls.Request()]
    else:
        msg.response = [cls.Response()] if cls is GetParameters else \
            [cls.Response(success=True, message=f"ok {seq}")]
    return msg


def bag_messages() -> list[tuple[str, str, Any]]:
    """(topic, type, message) in time order: /chatter and /robots/status topics; /params with
    client and server introspection (each call seen twice), /trigger from two clients."""
    out: list[tuple[str, str, Any]] = []
    params, trig = "/params/_service_event", "/trigger/_service_event"
    for seq in (1, 2):
        out.append(("/chatter", "std_msgs/msg/String", String(data=f"hello {seq}")))
        for kind in range(4):   # client sent, server received, server sent, client received
            out.append((params, "rcl_interfaces/srv/GetParameters_Event",
                        event(GetParameters, kind, GID_CLIENT, seq, seq)))
    for gid in (GID_CLIENT, GID_OTHER):       # same sequence number, two clients: two calls
        out.append((trig, "std_srvs/srv/Trigger_Event", event(Trigger, 0, gid, 1, 5)))
        out.append((trig, "std_srvs/srv/Trigger_Event", event(Trigger, 3, gid, 1, 5)))
    out.append(("/robots/status", "std_msgs/msg/String", String(data="status")))
    return out


MESSAGES = bag_messages()
PAYLOADS = [serialize_message(m) for _, _, m in MESSAGES]


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("srv") / "with_services"
    with BagWriter(folder) as writer:
        ids = {}
        for topic, type_name, _ in MESSAGES:
            if topic not in ids:
                ids[topic] = writer.add_topic(topic, type_name)
        for i, ((topic, _, _), data) in enumerate(zip(MESSAGES, PAYLOADS, strict=True)):
            writer.write(ids[topic], data, T0 + i * 1_000_000, T0 + i * 1_000_000)
    return folder


def test_recorded_schemas_have_the_jazzy_service_layout(bag: Path) -> None:
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        summary = make_reader(stream).get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    params = schemas["rcl_interfaces/srv/GetParameters_Event"]
    assert params.encoding == "ros2msg"
    assert params.data.decode() == message_definition("rcl_interfaces/srv/GetParameters").text
    assert params.data.decode().startswith(SEP + "\nSRV: rcl_interfaces/srv/GetParameters\n")
    trigger = schemas["std_srvs/srv/Trigger_Event"]
    assert (trigger.encoding, trigger.data.decode()) == \
        ("unknown", SEP + "\nSRV: std_srvs/srv/Trigger\n" + share_text("std_srvs/srv/Trigger.srv"))
    assert schemas["std_msgs/msg/String"].data.decode() == share_text("std_msgs/msg/String.msg")


def test_event_info_is_read_from_the_cdr_prefix() -> None:
    msg = event(SetParameters, 2, GID_OTHER, 123456789012, 9)
    assert event_info(serialize_message(msg)) == (2, bytes(GID_OTHER), 123456789012)
    assert event_info(b"\x00\x01\x00\x00") is None


def test_bag_info_lists_services_apart_from_topics(bag: Path) -> None:
    r = microdubins_here("bag", "info", str(bag))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "Messages:          3" in lines              # topic messages only (12 events apart)
    assert "Topic information: Topic: /chatter | Type: std_msgs/msg/String | Count: 2 | " \
           "Serialization Format: cdr" in lines
    assert "                   Topic: /robots/status | Type: std_msgs/msg/String | Count: 1 | " \
           "Serialization Format: cdr" in lines
    assert not any(line.lstrip().startswith("Topic: /params") for line in lines)
    assert "Service:           2" in lines
    assert ("Service information: Service: /params | Type: rcl_interfaces/srv/GetParameters | "
            "Event Count: 8 | Serialization Format: cdr") in lines
    assert ("                     Service: /trigger | Type: std_srvs/srv/Trigger | "
            "Event Count: 4 | Serialization Format: cdr") in lines


def test_bag_info_verbose_counts_requests_and_responses(bag: Path) -> None:
    r = microdubins_here("bag", "info", "-v", str(bag))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "Messages:          3" in lines and "Service:           2" in lines
    # /params: 2 calls seen by client and server (gid, seq pairs once); /trigger: 2 clients
    assert ("Service information: Service: /params | Type: rcl_interfaces/srv/GetParameters | "
            "Request Count: 2 | Response Count: 2 | Serialization Format: cdr") in lines
    assert ("                     Service: /trigger | Type: std_srvs/srv/Trigger | "
            "Request Count: 2 | Response Count: 2 | Serialization Format: cdr") in lines


def test_bag_info_topic_names(bag: Path) -> None:
    r = microdubins_here("bag", "info", "--topic-name", str(bag))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["/chatter", "/robots/status"]
    r = microdubins_here("bag", "info", "-t", "-v", str(bag))   # -v wins, as in ros2
    assert r.returncode == 0 and "Request Count: 2" in r.stdout and "-t is ignored" in r.stderr


@pytest.mark.ros
def test_replay_bag_with_topics_and_service_events(bag: Path, procs) -> None:
    listener = PrivateNode("service_event_listener")
    got: dict[str, list[Any]] = {}
    try:
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for topic, cls in [("/chatter", String), ("/robots/status", String),
                           ("/params/_service_event", GetParameters.Event),
                           ("/trigger/_service_event", Trigger.Event)]:
            listener.node.create_subscription(
                cls, topic, lambda msg, topic=topic: got.setdefault(topic, []).append(msg), qos)
        topics = ["/chatter", "/robots/status", "/params/_service_event", "/trigger/_service_event"]
        proc = procs.replay(str(bag), "--topics", *topics, "--wait-for-subscribers")
        listener.spin_while(proc, timeout=30)
        rc, _, err = stop(proc, timeout=10)
        assert rc == 0, err
        assert f"published {len(MESSAGES)} messages on 4 topics" in err
        for topic in topics:
            assert_all_same(got.get(topic, []), [m for t, _, m in MESSAGES if t == topic], topic)
    finally:
        listener.close()


@pytest.mark.ros
def test_recorder_writes_live_service_events_in_the_jazzy_layout(tmp_path: Path, procs) -> None:
    """A GetParameters service with introspection (contents) on; the recorder records its
    event topic; three calls give six events, bag info -v counts 3 requests, 3 responses."""
    from rclpy.service_introspection import ServiceIntrospectionState
    node = PrivateNode("md_srv_server")
    topic = "/md_srv/get/_service_event"
    try:
        server = node.node.create_service(
            GetParameters, "/md_srv/get",
            lambda req, resp: resp)
        server.configure_introspection(node.node.get_clock(), QoSProfile(depth=100),
                                       ServiceIntrospectionState.CONTENTS)
        client = node.node.create_client(GetParameters, "/md_srv/get")
        bag = tmp_path / "live"
        proc = procs.start([PYTHON, "-m", "microdubins_ros.cli", "record", "-o", str(bag),
                            "--topics", topic])
        assert node.spin_until(lambda: node.node.count_subscribers(topic) > 0 or
                               proc.poll() is not None, timeout=30), "recorder never subscribed"
        assert proc.poll() is None, stop(proc, 0)
        assert node.spin_until(lambda: client.service_is_ready(), timeout=30)
        written = node.recorder_written()
        for i in range(3):
            future = client.call_async(GetParameters.Request(names=[f"p{i}"]))
            assert node.spin_until(future.done, timeout=30)
        # stop once the recorder's status shows the six events written (an answered call does
        # not mean the recorder has taken its events yet); the bag below tells what it wrote
        node.spin_until(lambda: written().get(topic, 0) >= 6, 30)
        rc, _, err = stop(proc, timeout=20)
        assert rc == 0, err
    finally:
        node.close()
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        summary = make_reader(stream).get_summary()
    (schema,) = summary.schemas.values()
    assert schema.name == "rcl_interfaces/srv/GetParameters_Event"
    assert (schema.encoding, schema.data.decode()) == (
        "ros2msg", message_definition("rcl_interfaces/srv/GetParameters").text)
    r = microdubins_here("bag", "info", "-v", str(bag))
    assert r.returncode == 0, r.stderr
    assert ("Service information: Service: /md_srv/get | Type: rcl_interfaces/srv/GetParameters"
            " | Request Count: 3 | Response Count: 3 | Serialization Format: cdr") in r.stdout, \
        r.stdout
    assert "Messages:          0" in r.stdout

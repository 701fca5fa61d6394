"""``microdubins view`` as a full ROS connection (issue 22 item 2): services, parameters, the
connection graph and time, through a plain WebSocket client that speaks the Foxglove WebSocket
protocol and checks each message's fields and types against the protocol's spec (docs/spec.md
of foxglove/ws-protocol, its last version: serverInfo, advertiseServices, the binary
serviceCallResponse, serviceCallFailure, parameterValues, connectionGraphUpdate, the binary
time message).

One stack (sim time: the simulator publishes /clock; the recorder on, for its private services)
and one view process serve the whole module.
"""
from __future__ import annotations

import json
import struct
from collections.abc import Callable
from typing import Any

import pytest

from helpers import Processes, ready_stack, stack_config, stop, wait_until

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
ROBOTS = [("robot1", 0.0, 0.0, 0.0), ("robot2", 3.0, 0.0, 0.0)]
STACK_SERVICES = {"/reset": "std_srvs/srv/Trigger", "/pause": "std_srvs/srv/SetBool",
                  "/cancel": "std_srvs/srv/Trigger", "/rendezvous": "std_srvs/srv/Trigger",
                  "/recorder/split_bagfile": "std_srvs/srv/Trigger", "/recorder/pause": "std_srvs/srv/Empty",
                  "/planner/set_parameters": "rcl_interfaces/srv/SetParameters"}


class Client:
    """A Foxglove WebSocket client that keeps what these tests read: serverInfo, channels,
    services by name, statuses, parameterValues, connectionGraphUpdates, time, service replies
    (by call id), message data (by subscription id, with its log time)."""

    def __init__(self, connection: Any) -> None:
        self.ws = connection
        self.infos: list[dict[str, Any]] = []
        self.channels: dict[str, dict[str, Any]] = {}
        self.services: dict[str, dict[str, Any]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.params: list[dict[str, Any]] = []
        self.graphs: list[dict[str, Any]] = []
        self.times: list[int] = []
        #: call id -> ("ok", (service id, encoding, payload)) or ("failure", serviceCallFailure)
        self.replies: dict[int, tuple[str, Any]] = {}
        self.data: dict[int, list[tuple[int, bytes]]] = {}

    def pump(self, until: Callable[[], Any], timeout: float) -> Any:
        def step() -> Any:
            try:
                frame = self.ws.recv(timeout=0.05)
            except TimeoutError:
                return until()
            if isinstance(frame, str):
                self._text(json.loads(frame))
            else:
                self._binary(frame)
            return until()
        return wait_until(step, timeout, interval=0.0)

    def _text(self, msg: dict[str, Any]) -> None:
        op = msg["op"]
        if op == "serverInfo":
            self.infos.append(msg)
        elif op == "advertise":
            self.channels.update({c["topic"]: c for c in msg["channels"]})
        elif op == "advertiseServices":
            self.services.update({s["name"]: s for s in msg["services"]})
        elif op == "unadvertiseServices":
            self.services = {k: s for k, s in self.services.items() if s["id"] not in msg["serviceIds"]}
        elif op == "status":
            self.statuses.append(msg)
        elif op == "parameterValues":
            self.params.append(msg)
        elif op == "connectionGraphUpdate":
            self.graphs.append(msg)
        elif op == "serviceCallFailure":
            assert set(msg) == {"op", "serviceId", "callId", "message"}, msg
            assert isinstance(msg["serviceId"], int) and isinstance(msg["message"], str)
            self.replies[msg["callId"]] = ("failure", msg)

    def _binary(self, frame: bytes) -> None:
        if frame[0] == 0x01:              # message data: u32 subscription, u64 log time, payload
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            self.data.setdefault(sub, []).append((log_time, frame[13:]))
        elif frame[0] == 0x02:            # time: u64 ns, nothing else
            assert len(frame) == 9, frame
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        elif frame[0] == 0x03:            # service call response: u32 service, u32 call, u32 len, encoding, payload
            service_id, call_id, n = struct.unpack_from("<III", frame, 1)
            self.replies[call_id] = ("ok", (service_id, frame[13:13 + n].decode(), frame[13 + n:]))
        else:
            raise AssertionError(f"unexpected binary opcode {frame[0]}")

    def send(self, obj: dict[str, Any]) -> None:
        self.ws.send(json.dumps(obj))

    def call(self, service_id: int, call_id: int, payload: bytes, encoding: str = "cdr") -> tuple[str, Any]:
        """Service call request (binary opcode 2); the reply, waited for."""
        self.ws.send(struct.pack("<BIII", 0x02, service_id, call_id, len(encoding)) + encoding.encode() + payload)
        assert self.pump(lambda: call_id in self.replies, 40), f"no reply to call {call_id}"
        return self.replies[call_id]

    def request_params(self, op: str, key: str, value: Any, request_id: str) -> dict[str, Any]:
        self.send({"op": op, key: value, "id": request_id})
        found = self.pump(lambda: next((m for m in self.params if m.get("id") == request_id), None), 20)
        assert found, f"no parameterValues for {request_id}: {self.statuses[-3:]}"
        return found


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    """(stack client, view url): the stack with its recorder, and ``microdubins view --port 0``."""
    pytest.importorskip("foxglove")
    tmp = tmp_path_factory.mktemp("view_connection")
    cfg = stack_config(ROBOTS, nodes={"recorder": {"enabled": True}})
    cfg["recorder"] = {"ros__parameters": {"output": str(tmp / "bag"), "topics": ["/field"]}}
    with ready_stack(cfg, tmp, client="view_connection_test") as (_, client), Processes() as procs:
        proc, url = procs.view()
        yield client, url
        status, _, err = stop(proc, timeout=15)
        assert status == 0, f"view exited {status}: {err[-2000:]}"
        assert "Traceback" not in err, err[-3000:]


@pytest.fixture
def ws(view):
    websockets_sync = pytest.importorskip("websockets.sync.client")
    with websockets_sync.connect(view[1], subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None,
                                 max_queue=None) as conn:   # (unread time messages would hold up the close)
        client = Client(conn)
        # the view found the stack's clock and services (a fresh view renews the session then)
        assert client.pump(lambda: client.infos and "time" in client.infos[-1]["capabilities"]
                           and set(STACK_SERVICES) <= set(client.services), 30), \
            (client.infos[-1:], sorted(client.services))
        yield client


def _ros_call(client: Any, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
    """Call a ROS service from the test's own node (spun by the stack client); the response."""
    cli = client.node.create_client(srv_type, name)
    assert cli.wait_for_service(timeout_sec=timeout), name
    future = cli.call_async(request)
    assert wait_until(future.done, timeout, interval=0.005), f"no answer from {name}"
    return future.result()


def _cdr(msg: Any) -> bytes:
    from rclpy.serialization import serialize_message
    return bytes(serialize_message(msg))


def _decode(payload: bytes, cls: Any) -> Any:
    from rclpy.serialization import deserialize_message
    return deserialize_message(payload, cls)


@pytest.mark.ros
def test_server_info_offers_the_ros_capabilities_and_ros_distro(ws):
    """serverInfo (spec: op, name, capabilities, supportedEncodings, metadata, sessionId) offers
    what foxglove_bridge offers for ROS 2, and metadata names the distro."""
    info = ws.infos[-1]
    assert {"op", "name", "capabilities", "supportedEncodings", "metadata", "sessionId"} <= set(info)
    assert isinstance(info["name"], str) and isinstance(info["sessionId"], str)
    assert {"clientPublish", "services", "parameters", "parametersSubscribe", "connectionGraph", "time"} \
        <= set(info["capabilities"])
    assert all(isinstance(e, str) for e in info["supportedEncodings"]) and "cdr" in info["supportedEncodings"]
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in info["metadata"].items())
    assert info["metadata"]["ROS_DISTRO"] == "jazzy"


@pytest.mark.ros
def test_the_stacks_services_are_advertised_with_ros2msg_schemas(ws):
    """advertiseServices (spec: id, name, type, request/response {encoding, schemaName,
    schemaEncoding, schema}): every service of the stack, with the .srv halves as ros2msg."""
    from microdubins_ros.bag.msgdefs import service_part_definition
    for name, type_name in STACK_SERVICES.items():
        s = ws.services[name]
        assert isinstance(s["id"], int) and s["type"] == type_name, s
        for part, suffix in (("request", "_Request"), ("response", "_Response")):
            assert s[part] == {"encoding": "cdr", "schemaName": type_name + suffix, "schemaEncoding": "ros2msg",
                               "schema": service_part_definition(type_name + suffix).text}, s
    assert "bool data" in ws.services["/pause"]["request"]["schema"]
    assert "MSG: rcl_interfaces/ParameterValue" in ws.services["/planner/set_parameters"]["request"]["schema"]
    assert not [n for n in ws.services if n.startswith("/microdubins_view/")]   # not its own


@pytest.mark.ros
def test_services_called_from_the_app_reach_the_stack(ws, view):
    """serviceCallResponse (opcode 3: service id, call id, encoding, CDR payload) answers
    /pause (the clock stops, then runs on), /cancel and the recorder's ~/split_bagfile; a request
    that does not decode and an unknown service get serviceCallFailure; the view goes on."""
    from std_srvs.srv import SetBool, Trigger
    client = view[0]
    pause = ws.services["/pause"]["id"]
    status, (sid, encoding, payload) = ws.call(pause, 1, _cdr(SetBool.Request(data=True)))
    assert (status, sid, encoding) == ("ok", pause, "cdr")
    assert _decode(payload, SetBool.Response).success
    times = len(ws.times)
    assert ws.pump(lambda: len(ws.times) > times + 5, 10)
    assert len(set(ws.times[-3:])) == 1, ws.times[-5:]          # paused: the clock stands still
    status, (_, _, payload) = ws.call(pause, 2, _cdr(SetBool.Request(data=False)))
    assert status == "ok" and _decode(payload, SetBool.Response).success
    assert ws.pump(lambda: ws.times[-1] > ws.times[times], 10)
    status, (_, _, payload) = ws.call(ws.services["/cancel"]["id"], 3, _cdr(Trigger.Request()))
    assert status == "ok" and _decode(payload, Trigger.Response) == Trigger.Response(success=True, message="field off")
    status, (_, _, payload) = ws.call(ws.services["/recorder/split_bagfile"]["id"], 4, b"\x00\x01\x00\x00")
    assert status == "ok" and _decode(payload, Trigger.Response).success   # an empty request as some apps write it

    status, failure = ws.call(pause, 5, b"\x00\x01")
    assert status == "failure" and failure["serviceId"] == pause and "not a CDR SetBool request" in failure["message"]
    status, failure = ws.call(987654, 6, b"")
    assert status == "failure" and failure["serviceId"] == 987654
    assert client.wait_for(lambda: client.poses is not None, 5)
    status, _ = ws.call(pause, 7, _cdr(SetBool.Request(data=False)))
    assert status == "ok"


@pytest.mark.ros
def test_parameters_get_set_and_subscribe_through_the_nodes(ws, view):
    """parameterValues (spec: parameters [{name, value, type?}], id echoed): names are
    /node.param; a live parameter set from the app takes effect in the node (an integer for a
    double is made a double); a bad or read-only value is refused with the node's reason (a
    warning status) and the node's value is answered; a subscribed parameter set by another ROS
    tool is pushed without an id; a get of no names lists every node's parameters."""
    client = view[0]
    got = ws.request_params("getParameters", "parameterNames",
                            ["/recorder.max_bag_duration", "/simulator.robot_names", "/planner.active_robot"], "g1")
    values = {p["name"]: p for p in got["parameters"]}
    assert values["/recorder.max_bag_duration"] == {"name": "/recorder.max_bag_duration", "type": "float64",
                                                    "value": 0.0}
    assert values["/simulator.robot_names"]["value"] == ["robot1", "robot2"]
    assert "type" not in values["/simulator.robot_names"]
    active = values["/planner.active_robot"]["value"]
    for p in got["parameters"]:
        assert set(p) <= {"name", "value", "type"} and isinstance(p["name"], str)

    ws.send({"op": "subscribeParameterUpdates", "parameterNames": ["/recorder.max_bag_duration",
                                                                   "/planner.active_robot"]})
    done = ws.request_params("setParameters", "parameters",
                             [{"name": "/recorder.max_bag_duration", "value": 3600}], "s1")
    assert done["parameters"] == [{"name": "/recorder.max_bag_duration", "type": "float64", "value": 3600.0}]
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    held = _ros_call(client, GetParameters, "/recorder/get_parameters",
                     GetParameters.Request(names=["max_bag_duration"])).values[0]
    assert (held.type, held.double_value) == (ParameterType.PARAMETER_DOUBLE, 3600.0)   # in the node

    statuses = len(ws.statuses)
    refused = ws.request_params("setParameters", "parameters",
                                [{"name": "/planner.active_robot", "value": "nobody"},
                                 {"name": "/recorder.compression", "value": "zstd"},
                                 {"name": "/recorder.max_bag_duration", "value": -1, "type": "float64"}], "s2")
    now = {p["name"]: p["value"] for p in refused["parameters"]}
    assert now == {"/planner.active_robot": active, "/recorder.compression": "none",
                   "/recorder.max_bag_duration": 3600.0}
    assert ws.pump(lambda: len(ws.statuses) > statuses, 5)
    text = " | ".join(s["message"] for s in ws.statuses[statuses:])
    assert all(s["level"] == 1 for s in ws.statuses[statuses:])
    assert "/planner.active_robot: " in text and "nobody" in text
    assert "/recorder.compression: " in text and "/recorder.max_bag_duration: " in text

    pushed = len([m for m in ws.params if "id" not in m])
    robot2 = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="robot2")
    result = _ros_call(client, SetParameters, "/planner/set_parameters",     # another ROS tool sets it
                       SetParameters.Request(parameters=[Parameter(name="active_robot", value=robot2)])).results[0]
    assert result.successful, result.reason
    assert ws.pump(lambda: any(p == {"name": "/planner.active_robot", "value": "robot2"}
                               for m in [m for m in ws.params if "id" not in m][pushed:] for p in m["parameters"]), 10)
    ws.request_params("setParameters", "parameters", [{"name": "/planner.active_robot", "value": active}], "s3")

    every = ws.request_params("getParameters", "parameterNames", [], "all")
    names = {p["name"] for p in every["parameters"]}
    assert {"/simulator.real_time_factor", "/planner.active_robot", "/recorder.output",
            "/simulator.use_sim_time"} <= names
    assert not [n for n in names if n.startswith("/microdubins_view.")]


@pytest.mark.ros
def test_connection_graph_follows_the_graph(ws):
    """connectionGraphUpdate (spec: publishedTopics [{name, publisherIds}], subscribedTopics
    [{name, subscriberIds}], advertisedServices [{name, providerIds}], removedTopics,
    removedServices): the stack's nodes by fully qualified name; a node that comes and goes is
    added and then removed, and its service is advertised to the app and then withdrawn."""
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from helpers import PrivateNode
    ws.send({"op": "subscribeConnectionGraph"})
    graph: dict[str, dict[str, set[str]]] = {"pub": {}, "sub": {}, "srv": {}}

    def apply() -> None:
        for m in ws.graphs[len(applied):]:
            assert set(m) == {"op", "publishedTopics", "subscribedTopics", "advertisedServices",
                              "removedTopics", "removedServices"}, m
            graph["pub"].update({t["name"]: set(t["publisherIds"]) for t in m["publishedTopics"]})
            graph["sub"].update({t["name"]: set(t["subscriberIds"]) for t in m["subscribedTopics"]})
            graph["srv"].update({s["name"]: set(s["providerIds"]) for s in m["advertisedServices"]})
            for name in m["removedTopics"]:
                graph["pub"].pop(name, None)
                graph["sub"].pop(name, None)
            for name in m["removedServices"]:
                graph["srv"].pop(name, None)
            applied.append(m)
    applied: list[dict[str, Any]] = []

    def seen(check: Callable[[], bool]) -> Callable[[], bool]:
        return lambda: (apply(), check())[1]
    assert ws.pump(seen(lambda: "/simulator" in graph["pub"].get("/robots/poses", set())
                        and "/simulator" in graph["sub"].get("/field", set())
                        and graph["srv"].get("/reset") == {"/simulator"}
                        and "/planner" in graph["sub"].get("/goal_pose", set())), 15), graph
    extra = PrivateNode("graph_probe")
    try:
        extra.node.create_publisher(String, "/graph_probe_topic", 1)
        extra.node.create_service(Trigger, "/graph_probe_service", lambda req, resp: resp)
        assert ws.pump(seen(lambda: graph["pub"].get("/graph_probe_topic") == {"/graph_probe"}
                            and graph["srv"].get("/graph_probe_service") == {"/graph_probe"}
                            and "/graph_probe_service" in ws.services), 15), graph["pub"]
    finally:
        extra.node.destroy_node()
        extra.context.try_shutdown()
    # the topic has no publisher (it stays with none if the view had subscribed to it, else it is
    # removed); the service is removed, and no longer offered to the app
    assert ws.pump(seen(lambda: graph["pub"].get("/graph_probe_topic", set()) == set()
                        and any("/graph_probe_service" in m["removedServices"] for m in applied)
                        and "/graph_probe_service" not in ws.services), 15), graph["pub"].get("/graph_probe_topic")


@pytest.mark.ros
def test_time_is_the_stacks_sim_time(ws, view):
    """The time message (opcode 2, u64 ns) follows /clock, and message data is logged at that
    time too (the spec's one time source): a subscribed /clock message's log time is its own
    stamp, and the poses' log times lie within the broadcast times."""
    from rosgraph_msgs.msg import Clock
    ws.send({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": ws.channels["/clock"]["id"]},
                                                  {"id": 2, "channelId": ws.channels["/robots/poses"]["id"]}]})
    assert ws.pump(lambda: len(ws.data.get(1, [])) > 10 and len(ws.data.get(2, [])) > 10 and len(ws.times) > 10, 20)
    assert ws.times == sorted(ws.times)
    for log_time, payload in ws.data[1][-5:]:
        msg = _decode(payload, Clock)
        assert log_time == msg.clock.sec * 10**9 + msg.clock.nanosec
    log_times = [t for t, _ in ws.data[2]]
    assert ws.times[0] - 10**9 <= min(log_times) and max(log_times) <= ws.times[-1] + 10**9
    assert ws.times[-1] < 10**6 * 10**9           # sim time (the stack starts it at 0), not wall time
    ws.send({"op": "unsubscribe", "subscriptionIds": [1, 2]})


# ---- ROS-free: the conversions behind the messages above --------------------------------------

def test_parameter_names_and_values_convert_as_the_nodes_hold_them() -> None:
    """``/node.param`` splits at the first dot; app values become the node's type where JSON
    cannot tell (an integer for a double, an empty list); ROS values come back with the spec's
    type hints (float64, float64_array, byte_array)."""
    pytest.importorskip("foxglove")
    from foxglove.websocket import Parameter
    from foxglove.websocket import ParameterType as FoxType
    from rcl_interfaces.msg import ParameterType as T
    from rcl_interfaces.msg import ParameterValue

    from microdubins_ros.view.parameters import ParameterError, split_name, to_foxglove, to_ros
    assert split_name("/lab1/planner.qos_overrides./clock.depth") == ("/lab1/planner", "qos_overrides./clock.depth")
    for bad in ("planner.x", "/planner", "/planner."):
        with pytest.raises(ParameterError):
            split_name(bad)
    cases = [(Parameter("/n.a", value=3), T.PARAMETER_DOUBLE, T.PARAMETER_DOUBLE, 3.0),
             (Parameter("/n.a", value=3), T.PARAMETER_NOT_SET, T.PARAMETER_INTEGER, 3),
             (Parameter("/n.a", value=3, type=FoxType.Float64), T.PARAMETER_NOT_SET, T.PARAMETER_DOUBLE, 3.0),
             (Parameter("/n.a", value=True), T.PARAMETER_NOT_SET, T.PARAMETER_BOOL, True),
             (Parameter("/n.a", value=[1, 2]), T.PARAMETER_DOUBLE_ARRAY, T.PARAMETER_DOUBLE_ARRAY, [1.0, 2.0]),
             (Parameter("/n.a", value=[1, 2]), T.PARAMETER_NOT_SET, T.PARAMETER_INTEGER_ARRAY, [1, 2]),
             (Parameter("/n.a", value=[1, 2.5]), T.PARAMETER_NOT_SET, T.PARAMETER_DOUBLE_ARRAY, [1.0, 2.5]),
             (Parameter("/n.a", value=[]), T.PARAMETER_STRING_ARRAY, T.PARAMETER_STRING_ARRAY, []),
             (Parameter("/n.a", value=["x"]), T.PARAMETER_NOT_SET, T.PARAMETER_STRING_ARRAY, ["x"]),
             (Parameter("/n.a", value="x"), T.PARAMETER_NOT_SET, T.PARAMETER_STRING, "x")]
    for param, held, kind, value in cases:
        ros = to_ros(param, held)
        assert ros.type == kind, (param.get_value(), held)
        back = to_foxglove("/n.a", ros)
        assert back is not None and back.get_value() == value
    assert to_ros(Parameter("/n.a"), T.PARAMETER_DOUBLE).type == T.PARAMETER_NOT_SET    # the node refuses it
    for value in ([], [1, "x"], {"k": 1}):
        with pytest.raises(ParameterError):
            to_ros(Parameter("/n.a", value=value))
    double = to_foxglove("/n.d", ParameterValue(type=T.PARAMETER_DOUBLE, double_value=1.0))
    assert double is not None and double.type == FoxType.Float64
    raw = to_foxglove("/n.b", ParameterValue(type=T.PARAMETER_BYTE_ARRAY, byte_array_value=[b"a", b"b"]))
    assert raw is not None and raw.type == FoxType.ByteArray and raw.get_value() == b"ab"
    assert to_foxglove("/n.u", ParameterValue()) is None


def test_service_halves_and_server_info_detection() -> None:
    """The request and response schemas are the two halves of the .srv with their
    dependencies; the gate rewrites serverInfo only."""
    pytest.importorskip("websockets")
    from microdubins_ros.bag.msgdefs import DELIMITER, service_part_definition
    from microdubins_ros.view.gate import is_server_info
    request = service_part_definition("std_srvs/srv/SetBool_Request")
    assert (request.encoding, request.text.strip()) == ("ros2msg", "bool data # e.g. for hardware enabling / disabling")
    assert service_part_definition("std_srvs/srv/Empty_Response").text == ""
    params = service_part_definition("rcl_interfaces/srv/GetParameters_Response").text
    assert "ParameterValue[] values" in params
    assert f"{DELIMITER}MSG: rcl_interfaces/ParameterValue\n" in params
    assert service_part_definition("no_such_pkg/srv/Nope_Request").encoding == "unknown"
    assert service_part_definition("std_srvs/msg/SetBool").encoding == "unknown"
    assert is_server_info('{"op":"serverInfo","name":"x"}') and is_server_info('{"op": "serverInfo"}')
    assert not is_server_info('{"op":"status","message":"serverInfo"}')

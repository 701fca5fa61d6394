"""The stack's ROS parameters, offered to the app (``parameters`` and ``parametersSubscribe``).

Names are spelled as foxglove_bridge spells them: the node's fully qualified name, a dot, the
parameter's name (``/planner.active_robot``; node names hold no dot, so the first one splits).
Every get and set goes through the node's own parameter services (``get_parameters``,
``set_parameters``, ``list_parameters``: the clients are made on the executor thread as nodes
appear, ``sync``), so the node's checks apply: a live parameter takes effect, a read-only or bad
value is refused with the node's reason, which the view sends to the app as a warning status
(and the value answered is the node's unchanged one).  A get of no names asks every node for
all of its parameters (what the apps ask every few seconds).  Values the app sends are made the
type the node holds (``3`` for a double is ``3.0``; ``[1, 2]`` for a double array).
Subscriptions follow ``/parameter_events``: each change of a subscribed parameter is published
to the apps that subscribed to it.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from foxglove.websocket import Parameter
from foxglove.websocket import ParameterType as FoxType
from rcl_interfaces.msg import Parameter as RosParameter
from rcl_interfaces.msg import ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.node import Node
from rclpy.qos import qos_profile_parameter_events

#: How long one request to a node's parameter service may take [s], sent at most ATTEMPTS times.
TIMEOUT = 4.0
ATTEMPTS = 2
#: How long a request waits for a parameter service in the graph to be ready [s].
READY_TIMEOUT = 2.0
SEPARATOR = "."
EVENTS_TOPIC = "/parameter_events"
_SCALAR = {ParameterType.PARAMETER_BOOL: "bool_value", ParameterType.PARAMETER_INTEGER: "integer_value",
           ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_STRING: "string_value"}
_ARRAY = {ParameterType.PARAMETER_BYTE_ARRAY: "byte_array_value",
          ParameterType.PARAMETER_BOOL_ARRAY: "bool_array_value",
          ParameterType.PARAMETER_INTEGER_ARRAY: "integer_array_value",
          ParameterType.PARAMETER_DOUBLE_ARRAY: "double_array_value",
          ParameterType.PARAMETER_STRING_ARRAY: "string_array_value"}


class ParameterError(ValueError):
    """A value the view cannot turn into a ROS parameter (the reason in one line)."""


def split_name(full: str) -> tuple[str, str]:
    """``/ns/node.param.sub`` -> (``/ns/node``, ``param.sub``); ParameterError without a dot."""
    node, sep, name = full.partition(SEPARATOR)
    if not sep or not node.startswith("/") or not name:
        raise ParameterError(f"{full!r} is not /node{SEPARATOR}parameter")
    return node, name


def to_foxglove(full: str, value: ParameterValue) -> Parameter | None:
    """The app's parameter of a ROS value (None for an unset one)."""
    kind = value.type
    if kind in _SCALAR:
        native = getattr(value, _SCALAR[kind])
        return Parameter(full, value=float(native), type=FoxType.Float64) \
            if kind == ParameterType.PARAMETER_DOUBLE else Parameter(full, value=native)
    if kind == ParameterType.PARAMETER_BYTE_ARRAY:
        return Parameter(full, value=bytes(b if isinstance(b, int) else ord(b) for b in value.byte_array_value),
                         type=FoxType.ByteArray)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return Parameter(full, value=[float(v) for v in value.double_array_value], type=FoxType.Float64Array)
    if kind in _ARRAY:
        return Parameter(full, value=list(getattr(value, _ARRAY[kind])))
    return None


def to_ros(param: Parameter, current: int = ParameterType.PARAMETER_NOT_SET) -> ParameterValue:
    """The ROS value of an app's parameter, made the node's type ``current`` where the app's
    JSON cannot tell (integers for doubles, an empty list); ParameterError if it has no ROS type."""
    native = param.get_value()
    out = ParameterValue()
    if native is None:
        return out                                    # NOT_SET: the node decides (it refuses)
    if isinstance(native, bool):
        out.type, out.bool_value = ParameterType.PARAMETER_BOOL, native
    elif isinstance(native, int) and param.type != FoxType.Float64 and current != ParameterType.PARAMETER_DOUBLE:
        out.type, out.integer_value = ParameterType.PARAMETER_INTEGER, native
    elif isinstance(native, (int, float)):
        out.type, out.double_value = ParameterType.PARAMETER_DOUBLE, float(native)
    elif isinstance(native, str):
        out.type, out.string_value = ParameterType.PARAMETER_STRING, native
    elif isinstance(native, (bytes, bytearray)):
        out.type, out.byte_array_value = ParameterType.PARAMETER_BYTE_ARRAY, [bytes([b]) for b in native]
    elif isinstance(native, list):
        items: list[Any] = list(native)
        out.type = _array_type(items, param.type == FoxType.Float64Array, current)
        setattr(out, _ARRAY[out.type], [float(v) for v in items] if out.type == ParameterType.PARAMETER_DOUBLE_ARRAY
                else items)
    else:
        raise ParameterError(f"{param.name}: a {type(native).__name__} value has no ROS parameter type")
    return out


def _array_type(values: list[Any], doubles: bool, current: int) -> int:
    if not values:
        if current in _ARRAY and current != ParameterType.PARAMETER_BYTE_ARRAY:
            return current
        raise ParameterError("an empty list: its ROS type is not known")
    if all(isinstance(v, bool) for v in values):
        return ParameterType.PARAMETER_BOOL_ARRAY
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    if numbers and (doubles or current == ParameterType.PARAMETER_DOUBLE_ARRAY
                    or not all(isinstance(v, int) for v in values)):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    if numbers:
        return ParameterType.PARAMETER_INTEGER_ARRAY
    if all(isinstance(v, str) for v in values):
        return ParameterType.PARAMETER_STRING_ARRAY
    raise ParameterError("a list of mixed types has no ROS parameter type")


@dataclass
class _NodeClients:
    get: Any
    set: Any
    list: Any


def _wait(client: Any, request: Any, what: str) -> Any:
    """Call ``client`` from a non-executor thread and wait for the answer (ParameterError).  A
    request left without answer is sent once more (parameter services are idempotent): Fast DDS
    drops the reply to a client whose reply reader the server has not matched yet."""
    if not client.wait_for_service(timeout_sec=READY_TIMEOUT):
        raise ParameterError(f"{what}: the service is not ready")
    for _ in range(ATTEMPTS):
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _, done=done: done.set())
        if done.wait(TIMEOUT / ATTEMPTS) and future.result() is not None:
            return future.result()
        client.remove_pending_request(future)
    raise ParameterError(f"{what}: no answer within {TIMEOUT:g} s")


class ParameterBridge:
    """Parameter clients per node (``sync`` on the executor thread) and the app's requests
    (SDK threads)."""

    def __init__(self, node: Node, server: Any, warn: Callable[[str], None]) -> None:
        self.node = node
        self.server = server
        self.warn = warn
        self.lock = threading.Lock()
        self.nodes: dict[str, _NodeClients] = {}
        self.subscribed: set[str] = set()
        self.unset: dict[str, set[str]] = {}      # node -> parameters without a value (rclpy)
        self.own = node.get_fully_qualified_name()
        node.create_subscription(ParameterEvent, EVENTS_TOPIC, self._on_event, qos_profile_parameter_events)

    def sync(self, services: set[str]) -> None:
        """Clients for every node that now offers the three parameter services (executor thread)."""
        for name in services:
            if not name.endswith("/get_parameters"):
                continue
            fqn = name[:-len("/get_parameters")]
            if fqn in self.nodes or fqn == self.own or not fqn or \
                    not {f"{fqn}/set_parameters", f"{fqn}/list_parameters"} <= services:
                continue
            clients = _NodeClients(self.node.create_client(GetParameters, f"{fqn}/get_parameters"),
                                   self.node.create_client(SetParameters, f"{fqn}/set_parameters"),
                                   self.node.create_client(ListParameters, f"{fqn}/list_parameters"))
            with self.lock:
                self.nodes[fqn] = clients

    def _clients(self, fqn: str) -> _NodeClients:
        with self.lock:
            clients = self.nodes.get(fqn)
        if clients is None:
            raise ParameterError(f"no node {fqn} with parameter services")
        return clients

    def _node_values(self, fqn: str, names: Sequence[str]) -> list[tuple[str, ParameterValue]]:
        """(name, value) of ``names`` of one node (all of them when empty).  rclpy answers a
        request naming an undeclared or an unset parameter with no values at all, so those
        (remembered per node) are asked one by one, and left out when they have no value."""
        clients = self._clients(fqn)
        if not names:
            names = list(_wait(clients.list, ListParameters.Request(), f"{fqn} list_parameters").result.names)
        with self.lock:
            alone = self.unset.setdefault(fqn, set())
            batch = [n for n in names if n not in alone]
        values = _wait(clients.get, GetParameters.Request(names=batch), f"{fqn} get_parameters").values \
            if batch else []
        if len(values) != len(batch):     # one of them has no value: ask each alone
            batch, values, alone = [], [], set(names)
        got = dict(zip(batch, values, strict=True))
        for name in [n for n in names if n in alone]:
            one = _wait(clients.get, GetParameters.Request(names=[name]), f"{fqn} get_parameters").values
            if one:
                got[name] = one[0]
            else:
                with self.lock:
                    self.unset[fqn].add(name)
        return [(n, got[n]) for n in names if n in got]

    def get(self, full_names: Sequence[str]) -> list[Parameter]:
        """The app's ``getParameters``: the values of ``full_names`` (every node's all when empty);
        a node that does not answer is left out (and said)."""
        by_node: dict[str, list[str]] = {}
        if full_names:
            for full in full_names:
                try:
                    node, name = split_name(full)
                except ParameterError:
                    continue
                by_node.setdefault(node, []).append(name)
        else:
            with self.lock:
                by_node = {fqn: [] for fqn, c in self.nodes.items() if c.get.service_is_ready()}
        results: dict[str, list[tuple[str, ParameterValue]]] = {}
        errors: list[str] = []

        def ask(fqn: str, names: list[str]) -> None:
            try:
                results[fqn] = self._node_values(fqn, names)
            except ParameterError as exc:
                if full_names:
                    errors.append(str(exc))
        threads = [threading.Thread(target=ask, args=item, daemon=True) for item in by_node.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if errors:
            self.warn("parameters: " + "; ".join(errors))
        out = []
        for fqn, pairs in sorted(results.items()):
            out += [p for name, value in pairs if (p := to_foxglove(f"{fqn}{SEPARATOR}{name}", value)) is not None]
        return out

    def set(self, params: Sequence[Parameter]) -> list[Parameter]:
        """The app's ``setParameters``: each node sets its own (its checks apply); refusals are
        said as a warning with the node's reason; the answer is the values after the set."""
        by_node: dict[str, list[tuple[str, Parameter]]] = {}
        reasons: list[str] = []
        for param in params:
            try:
                node, name = split_name(param.name)
            except ParameterError as exc:
                reasons.append(str(exc))
                continue
            by_node.setdefault(node, []).append((name, param))
        for fqn, items in by_node.items():
            names = [name for name, _ in items]
            try:
                current = dict(self._node_values(fqn, names))
                ros = []
                for name, param in items:
                    try:
                        held = current.get(name, ParameterValue()).type
                        ros.append(RosParameter(name=name, value=to_ros(param, held)))
                    except ParameterError as exc:
                        reasons.append(f"{fqn}{SEPARATOR}{name}: {exc}")
                if not ros:
                    continue
                results = _wait(self._clients(fqn).set, SetParameters.Request(parameters=ros),
                                f"{fqn} set_parameters").results
            except ParameterError as exc:
                reasons.append(str(exc))
                continue
            reasons += [f"{fqn}{SEPARATOR}{p.name}: {r.reason or 'refused'}"
                        for p, r in zip(ros, results, strict=False) if not r.successful]
        if reasons:
            self.warn("parameter not set: " + "; ".join(reasons))
        return self.get([p.name for p in params]) if params else []

    def subscribe(self, full_names: Sequence[str]) -> None:
        with self.lock:
            self.subscribed.update(full_names)

    def unsubscribe(self, full_names: Sequence[str]) -> None:
        with self.lock:
            self.subscribed.difference_update(full_names)

    def _on_event(self, msg: ParameterEvent) -> None:
        """A node's parameter change (executor thread): published if an app subscribed to it."""
        with self.lock:
            if not self.subscribed:
                return
            wanted = set(self.subscribed)
        changed = []
        for p in list(msg.new_parameters) + list(msg.changed_parameters):
            full = f"{msg.node}{SEPARATOR}{p.name}"
            if full in wanted and (fox := to_foxglove(full, p.value)) is not None:
                changed.append(fox)
        if changed:
            self.server.publish_parameter_values(changed)

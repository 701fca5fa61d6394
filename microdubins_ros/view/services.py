"""The stack's ROS services, offered to the app (the ws-protocol ``services`` capability).

Every service in the graph (hidden ones and the view's own left out) is advertised with its
type and, as foxglove_bridge does for ROS 2, request and response schemas in ``ros2msg``
(``pkg/srv/Name_Request`` and ``_Response``: ``bag.msgdefs.service_part_definition``) and the
message encoding ``cdr``, which Foxglove and Lichtblick then use for the call (the request's
encoding wins over ``supportedEncodings``).  A call from the app (an SDK thread) decodes the CDR
request, calls the ROS service through a client the executor thread made when the service
appeared, and answers with the CDR response; a request that does not decode, a service that is
gone or not ready, or no answer within ``CALL_TIMEOUT`` s raises, which the SDK sends to the app
as ``serviceCallFailure`` with the message.  Services are advertised and withdrawn as the graph
changes (``sync``, on the view's discovery timer).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import foxglove
from foxglove.websocket import MessageSchema, Service, ServiceRequest, ServiceSchema
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from ..bag.msgdefs import service_part_definition
from ..bag.selection import is_hidden
from ..nodes.messages import interface_module

#: How long a call from the app waits for the ROS service's answer [s].
CALL_TIMEOUT = 30.0
#: How long a call waits for a service that is in the graph but not ready yet [s].
READY_TIMEOUT = 5.0
ENCODING = "cdr"


class ServiceCallError(RuntimeError):
    """A call the view cannot complete: its message reaches the app as serviceCallFailure."""


def service_class(type_name: str) -> Any:
    """The rclpy class of a ``pkg/srv/Name`` service type; ImportError if not installed."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "srv" or not all(p.isidentifier() for p in parts):
        raise ImportError(f"not a pkg/srv/Name type: {type_name}")
    cls = getattr(interface_module(parts[0], "srv"), parts[2], None)
    if cls is None or not hasattr(cls, "Request") or not hasattr(cls, "Response"):
        raise ImportError(f"service type {type_name} is not installed")
    return cls


def service_schema(type_name: str) -> ServiceSchema:
    """The advertised schema: the type, and cdr request/response with their ros2msg text."""
    def part(suffix: str) -> MessageSchema:
        definition = service_part_definition(type_name + suffix)
        return MessageSchema(encoding=ENCODING, schema=foxglove.Schema(
            name=type_name + suffix, encoding="ros2msg", data=definition.text.encode()))
    return ServiceSchema(type_name, request=part("_Request"), response=part("_Response"))


def decode_request(cls: Any, payload: bytes) -> Any:
    """The ROS request of a CDR payload; an empty request type takes any payload (apps differ on
    how an empty CDR message looks).  ServiceCallError if it does not decode."""
    if not cls.Request.get_fields_and_field_types():
        return cls.Request()
    try:
        return deserialize_message(bytes(payload), cls.Request)
    except Exception:             # rclpy raises various errors on bad bytes
        raise ServiceCallError(f"the request is not a CDR {cls.__name__} request ({len(payload)} bytes)") from None


def served_services(node: Node) -> dict[str, list[str]]:
    """Service name -> types, of the services some other node serves (the graph's list of
    service names also holds those that only have clients, such as the view's own)."""
    out: dict[str, list[str]] = {}
    own = (node.get_name(), node.get_namespace())
    for name, namespace in node.get_node_names_and_namespaces():
        if (name, namespace) == own:
            continue
        try:
            services = node.get_service_names_and_types_by_node(name, namespace)
        except Exception:      # the node left between the two calls
            continue
        for service, types in services:
            out.setdefault(service, [])
            out[service] += [t for t in types if t not in out[service]]
    return out


class ServiceBridge:
    """The advertised services and their ROS clients (``sync`` on the executor thread,
    ``handle`` on SDK threads)."""

    def __init__(self, node: Node, server: Any, say: Callable[[str], None]) -> None:
        self.node = node
        self.server = server
        self.say = say
        self.lock = threading.Lock()
        self.advertised: dict[str, str] = {}            # name -> type
        self.clients: dict[tuple[str, str], Any] = {}   # (name, type) -> rclpy client
        self._skipped: set[tuple[str, str]] = set()

    def sync(self, served: dict[str, list[str]]) -> None:
        """Advertise new services, withdraw gone ones (or ones whose type changed); ``served``:
        :func:`served_services`."""
        current = {name: types[0] for name, types in served.items() if len(types) == 1 and not is_hidden(name)}
        gone = [name for name, type_name in self.advertised.items() if current.get(name) != type_name]
        if gone:
            with self.lock:
                for name in gone:
                    del self.advertised[name]
            self.server.remove_services(gone)
        new = []
        for name, type_name in sorted(current.items()):
            if name in self.advertised or (name, type_name) in self._skipped:
                continue
            try:
                cls = service_class(type_name)
                schema = service_schema(type_name)
            except ImportError as exc:
                self._skipped.add((name, type_name))
                self.say(f"service {name} not offered: {exc}")
                continue
            if (name, type_name) not in self.clients:
                self.clients[(name, type_name)] = self.node.create_client(cls, name)
            new.append((name, type_name, Service(name, schema=schema, handler=self.handle)))
        if new:
            with self.lock:
                self.advertised.update({name: type_name for name, type_name, _ in new})
            self.server.add_services([service for _, _, service in new])

    def handle(self, request: ServiceRequest) -> bytes:
        """One call from the app (SDK thread): the CDR response, or ServiceCallError."""
        name = request.service_name
        with self.lock:
            type_name = self.advertised.get(name)
            client = self.clients.get((name, type_name or ""))
        if type_name is None or client is None:
            raise ServiceCallError(f"service {name} is gone")
        if request.encoding != ENCODING:
            raise ServiceCallError(f"encoding {request.encoding!r} is not supported: {name} takes {ENCODING}")
        cls = service_class(type_name)
        ros_request = decode_request(cls, request.payload)
        if not client.wait_for_service(timeout_sec=READY_TIMEOUT):
            raise ServiceCallError(f"service {name} is not available")
        done = threading.Event()
        future = client.call_async(ros_request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(CALL_TIMEOUT):
            client.remove_pending_request(future)
            raise ServiceCallError(f"no answer from {name} within {CALL_TIMEOUT:g} s")
        if future.exception() is not None:
            raise ServiceCallError(f"{name} failed: {future.exception()}")
        return bytes(serialize_message(future.result()))

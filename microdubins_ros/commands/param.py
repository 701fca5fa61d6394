"""List, get and set a running node's parameters (like `ros2 param list|get|set`).

  microdubins param list NODE              every parameter, one name a line (read-only ones marked)
  microdubins param get NODE NAME          "<Type> value is: <value>", as ros2 param get prints it
  microdubins param set NODE NAME VALUE    VALUE is YAML (3, 0.5, 1e-3, true, map, "[a, b]"); an int
                                           for a double parameter is taken as that double

`set` prints "Set parameter successful" (exit 0), or "Setting parameter failed: <reason>" (exit 1):
a read-only parameter (with why, from its descriptor), a value out of range, or one the node's
own check refuses.  Bad arguments, an unknown node or parameter, or a value of the wrong type
(checked against the declared type before anything is sent): one line, exit 2.  Which
parameters are live: docs/ros-interface.md.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import yaml

from ..core.names import resolve
from .tool_args import UsageError, add_namespace_argument, positive_float, ros_env

VERBS = ("list", "get", "set")
#: What `get` prints before the value (ros2 param get's wording), by ParameterType value.
TYPE_WORDS = {1: "Boolean value is", 2: "Integer value is", 3: "Double value is", 4: "String value is",
              5: "Byte values are", 6: "Boolean values are", 7: "Integer values are", 8: "Double values are",
              9: "String values are"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("verb", choices=VERBS, help="list, get or set")
    parser.add_argument("node", help="node name, e.g. planner or /planner")
    parser.add_argument("name", nargs="?", help="parameter name (get, set)")
    parser.add_argument("value", nargs="?", help="new value, YAML (set)")
    parser.add_argument("--timeout", type=positive_float, default=5.0, metavar="S",
                        help="seconds to wait for the node's parameter services (default 5)")
    add_namespace_argument(parser)   # planner is NS/planner


def check_arguments(args: argparse.Namespace) -> None:
    """UsageError for the wrong number of arguments for the verb."""
    want = {"list": 0, "get": 1, "set": 2}[args.verb]
    given = [a for a in (args.name, args.value) if a is not None]
    if len(given) != want:
        usage = {"list": "list NODE", "get": "get NODE NAME", "set": "set NODE NAME VALUE"}[args.verb]
        raise UsageError(f"usage: param {usage}")
    if not args.node.strip("/"):
        raise UsageError("empty node name")


class ParamClient:
    """The parameter services of one node, called from ``node`` (any rclpy node, spun here)."""

    def __init__(self, node: Any, target: str, timeout: float = 5.0) -> None:
        from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
        self.node, self.timeout = node, timeout
        self.executor = None
        if node.executor is None:  # nobody spins it: spin it here while waiting for answers
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=node.context)
            self.executor.add_node(node)
        self.target = "/" + target.strip("/")
        self.types = {"list": ListParameters, "get": GetParameters, "set": SetParameters,
                      "describe": DescribeParameters}
        self.settled: set[str] = set()
        self.clients = {k: node.create_client(t, f"{self.target}/{s}") for k, t, s in (
            ("list", ListParameters, "list_parameters"), ("get", GetParameters, "get_parameters"),
            ("set", SetParameters, "set_parameters"), ("describe", DescribeParameters, "describe_parameters"))}

    def _call(self, kind: str, request: Any) -> Any:
        """The answer to ``request``.  A client's first call waits ``CLIENT_SETTLE_S`` after the
        server is found, and a request without answer after a third of the timeout is sent again
        (every parameter service is idempotent): Fast DDS drops a reply whose reader the server
        has not matched yet."""
        client = self.clients[kind]
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise LookupError(f"no node {self.target} (no {client.srv_name} service within {self.timeout:g} s)")
        if kind not in self.settled:
            from ..nodes.client import CLIENT_SETTLE_S
            self._spin_for(CLIENT_SETTLE_S)
            self.settled.add(kind)
        deadline = time.monotonic() + self.timeout
        while True:
            future = client.call_async(request)
            resend = min(deadline, time.monotonic() + self.timeout / 3)
            while not future.done() and time.monotonic() < resend:
                self._spin_for(0.01)
            if future.done():
                return future.result()
            if time.monotonic() >= deadline:
                raise LookupError(f"{self.target} did not answer {client.srv_name} within {self.timeout:g} s")

    def _spin_for(self, seconds: float) -> None:
        """Let ``seconds`` pass, spinning the node if nobody else does."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.executor is not None:
                self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))
            else:
                time.sleep(0.002)

    def names(self) -> list[str]:
        """Every declared parameter name."""
        return sorted(self._call("list", self.types["list"].Request()).result.names)

    def describe(self, *names: str) -> list[Any]:
        """The ParameterDescriptors of ``names`` (LookupError if the node does not declare one)."""
        unknown = sorted(set(names) - set(self.names()))
        if unknown:
            raise LookupError(f"{self.target} has no parameter {unknown[0]!r}")
        return list(self._call("describe", self.types["describe"].Request(names=list(names))).descriptors)

    def close(self) -> None:
        """Destroy the service clients (and the executor made here)."""
        for client in self.clients.values():
            self.node.destroy_client(client)
        if self.executor is not None:
            self.executor.shutdown()

    def get(self, name: str) -> Any:
        """The ParameterValue of ``name`` (LookupError if not declared)."""
        values = self._call("get", self.types["get"].Request(names=[name])).values
        if not values or values[0].type == 0:
            raise LookupError(f"{self.target} has no parameter {name!r}")
        return values[0]

    def set(self, name: str, value: Any) -> tuple[bool, str]:
        """Set ``name`` to the Python ``value`` (converted to the declared type where that is
        lossless); (successful, reason)."""
        from rclpy.parameter import Parameter
        kind = Parameter.Type(self.describe(name)[0].type)  # declared type (also of an unset parameter)
        param = Parameter(name, kind, convert(value, kind))
        result = self._call("set", self.types["set"].Request(parameters=[param.to_parameter_msg()])).results[0]
        return bool(result.successful), result.reason


def convert(value: Any, kind: Any) -> Any:
    """``value`` (from YAML) as a value of the parameter type ``kind``; ValueError if it is not one."""
    from rclpy.parameter import Parameter
    T = Parameter.Type
    scalar = {T.BOOL: bool, T.INTEGER: int, T.DOUBLE: float, T.STRING: str}
    arrays = {T.BOOL_ARRAY: bool, T.INTEGER_ARRAY: int, T.DOUBLE_ARRAY: float, T.STRING_ARRAY: str}

    def one(v: Any, want: type) -> Any:
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            return float(v)
        if want is float and isinstance(v, str):  # YAML 1.1 reads 1e-3 (no dot) as a string
            try:
                return float(v)
            except ValueError:
                pass
        if want is str and not isinstance(v, str):
            raise ValueError(f"{v!r} is not a string (quote it)")
        if type(v) is not want:
            raise ValueError(f"{v!r} is not of type {want.__name__} (the parameter is {kind.name.lower()})")
        return v

    if kind in scalar:
        return one(value, scalar[kind])
    if kind in arrays:
        if not isinstance(value, list):
            raise ValueError(f"{value!r} is not a list (write [a, b])")
        return [one(v, arrays[kind]) for v in value]
    raise ValueError(f"parameters of type {kind.name} cannot be set here")


def show(value: Any) -> str:
    """A ParameterValue as `ros2 param get` prints it."""
    from rclpy.parameter import parameter_value_to_python
    v = parameter_value_to_python(value)
    if isinstance(v, (list, tuple)) or hasattr(v, "tolist"):
        v = list(v)
    return f"{TYPE_WORDS.get(value.type, 'Value is')}: {v}"


def run(args: argparse.Namespace) -> int:
    check_arguments(args)
    value: Any = None
    if args.verb == "set":
        try:
            value = yaml.safe_load(args.value)
        except yaml.YAMLError:
            raise UsageError(f"value is not YAML: {args.value!r}") from None
    ros_env()
    from .graph import make_node
    ctx, node = make_node("microdubins_param", args.namespace)
    try:
        client = ParamClient(node, resolve(args.node, args.namespace), args.timeout)
        try:
            if args.verb == "list":
                names = client.names()
                # the reply comes from the other node (rclpy answers [] if a name vanished meanwhile)
                for name, desc in zip(names, client.describe(*names), strict=False):
                    print(f"  {name}" + (" (read-only)" if desc.read_only else ""))
                return 0
            if args.verb == "get":
                print(show(client.get(args.name)))
                return 0
            try:
                ok, reason = client.set(args.name, value)
            except ValueError as exc:
                raise UsageError(f"{args.name}: {exc}") from None
            if ok:
                print("Set parameter successful")
                return 0
            desc = client.describe(args.name)[0]
            why = f" ({desc.additional_constraints})" if desc.read_only and desc.additional_constraints else ""
            print(f"Setting parameter failed: {reason}{why}")
            return 1
        except LookupError as exc:
            raise UsageError(str(exc.args[0])) from None
        finally:
            client.close()
    finally:
        node.destroy_node()
        ctx.try_shutdown()

"""Call a service, as ``ros2 service call`` does: ``service call SERVICE [TYPE] [YAML]``.

TYPE (``pkg/srv/Name``) may be left out: it is read from the graph (waiting up to --wait s).
YAML fills the request (``'{data: true}'``; ``now`` for a Time field). It prints ``requester:
making request: <request>`` and ``response:`` with the response; -r HZ calls again at HZ until
Ctrl-C. An unknown service or type, bad YAML or a field the request does not have: one line,
exit 2 (before anything is sent); no response within --timeout S: exit 1.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from .graph_tools import add_wait_argument
from .msg_values import looks_like_type, parse_values, service_class, set_fields, stamp_all
from .tool_args import MAX_SECONDS, UsageError, positive_float


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", help="service name, e.g. /reset")
    parser.add_argument("first", nargs="?", metavar="TYPE",
                        help="service type, e.g. std_srvs/srv/SetBool (default: the graph's)")
    parser.add_argument("second", nargs="?", metavar="YAML",
                        help="the request's fields as YAML, e.g. '{data: true}' (default: none set)")
    parser.add_argument("-r", "--rate", type=positive_float, metavar="HZ",
                        help="call again at HZ until Ctrl-C (> 0)")
    parser.add_argument("--timeout", type=positive_float, metavar="S",
                        help="give up waiting for a response after S s (exit 1; default: wait)")
    add_wait_argument(parser, 5.0, "the service")


def split_arguments(words: list[str]) -> tuple[str | None, str]:
    """(TYPE or None, YAML) of the words after SERVICE: one word is a TYPE if it looks like
    ``pkg/srv/Name``, else the YAML."""
    if len(words) == 2:
        return words[0], words[1]
    if len(words) == 1 and looks_like_type(words[0]):
        return words[0], "{}"
    return None, words[0] if words else "{}"


def request_of(cls: Any, values: dict[str, Any]) -> tuple[Any, list[Any]]:
    """A request of the service ``cls`` filled from ``values``; its stamps (``now``)."""
    request = cls.Request()
    return request, set_fields(request, values)


def run(args: argparse.Namespace) -> int:
    type_name, text = split_arguments([w for w in (args.first, args.second) if w is not None])
    if args.rate is not None and args.rate < 1 / MAX_SECONDS:
        raise UsageError(f"--rate must be at least {1 / MAX_SECONDS:g} Hz")
    values = parse_values(text)
    cls = service_class(type_name) if type_name else None
    if cls is not None:
        request_of(cls, values)            # every mistake in the values: exit 2 before ROS
    from rclpy.executors import SingleThreadedExecutor

    from .graph_tools import close_node, open_node, resolve
    ctx, node = open_node("microdubins_service_call", args)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        name = resolve(node, args.service, args, service=True)
        if cls is None:
            cls = _graph_type(node, name, args.wait)
        request, stamps = request_of(cls, values)
        client = node.create_client(cls, name)
        executor.add_node(node)
        if not client.service_is_ready():
            print("waiting for service to become available...", flush=True)
            if not client.wait_for_service(timeout_sec=args.wait):
                raise UsageError(f"service {name} is not available (waited {args.wait:g} s)")
        from ..nodes.client import CLIENT_SETTLE_S
        time.sleep(CLIENT_SETTLE_S)   # the server matches our reply reader, else it drops the reply
        return _calls(executor, node, client, request, stamps, args)
    finally:
        executor.shutdown(timeout_sec=1.0)
        close_node(ctx, node)


def _graph_type(node: Any, name: str, wait: float) -> Any:
    """The service class of ``name``'s one type on the graph (UsageError if none within ``wait``)."""
    from .graph_tools import wait_for
    types = wait_for(lambda: dict(node.get_service_names_and_types()).get(name), wait)
    if not types:
        raise UsageError(f"unknown service {name} (not on the graph within {wait:g} s; "
                         "give its TYPE to call one that is still starting)")
    if len(types) > 1:
        raise UsageError(f"service {name} has more than one type ({', '.join(types)}): give the TYPE")
    return service_class(types[0])


def _calls(executor: Any, node: Any, client: Any, request: Any, stamps: list[Any],
           args: argparse.Namespace) -> int:
    """Call once, or at ``--rate`` until Ctrl-C; 1 if a response did not come in time."""
    period = None if args.rate is None else 1.0 / args.rate
    while True:
        started = time.monotonic()
        stamp_all(stamps, node.get_clock().now().nanoseconds)
        print(f"requester: making request: {request!r}\n", flush=True)
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=args.timeout)
        if not future.done():
            print(f"no response from {client.srv_name} within {args.timeout:g} s", file=sys.stderr)
            return 1
        print(f"response:\n{future.result()!r}\n", flush=True)
        if period is None:
            return 0
        time.sleep(max(0.0, started + period - time.monotonic()))

"""Print a topic's type and endpoint counts (-v: each endpoint's QoS), as ``ros2 topic info``.

-v adds each publisher's and subscription's node, type, GID and QoS profile (reliability,
history (depth), durability, lifespan, deadline, liveliness and its lease duration).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

from .graph_tools import add_wait_argument
from .tool_args import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic name, e.g. /robots/poses")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also each endpoint: node name and namespace, topic type and its hash, "
                             "endpoint type, GID and QoS profile")
    add_wait_argument(parser, 2.0, "the topic")


def _name(policy: Any) -> str:
    """A QoS policy's name (an rclpy enum) or the text given."""
    return str(getattr(policy, "name", policy))


def endpoint_text(info: Any) -> str:
    """One endpoint as ``ros2 topic info -v`` prints it (rclpy's TopicEndpointInfo layout)."""
    profile = info.qos_profile
    history = _name(profile.history)
    if history == "KEEP_LAST":
        history = f"{history} ({profile.depth})"
    gid = ".".join(format(byte, "02x") for byte in info.endpoint_gid)
    return "\n".join([
        f"Node name: {info.node_name}",
        f"Node namespace: {info.node_namespace}",
        f"Topic type: {info.topic_type}",
        f"Topic type hash: {getattr(info, 'topic_type_hash', 'unknown')}",
        f"Endpoint type: {_name(info.endpoint_type)}",
        f"GID: {gid}",
        "QoS profile:",
        f"  Reliability: {_name(profile.reliability)}",
        f"  History (Depth): {history}",
        f"  Durability: {_name(profile.durability)}",
        f"  Lifespan: {profile.lifespan}",
        f"  Deadline: {profile.deadline}",
        f"  Liveliness: {_name(profile.liveliness)}",
        f"  Liveliness lease duration: {profile.liveliness_lease_duration}",
    ])


def info_text(types: list[str], publishers: list[Any], subscriptions: list[Any], verbose: bool) -> str:
    """The whole output: ``Type:``, ``Publisher count:``, ``Subscription count:`` (with -v each
    endpoint after its count, every block followed by a blank line, as ros2 does)."""
    end = "\n\n" if verbose else "\n"
    type_text = types[0] if len(types) == 1 else str(types)
    out = f"Type: {type_text}{end}Publisher count: {len(publishers)}{end}"
    if verbose:
        out += "".join(endpoint_text(i) + end for i in publishers)
    out += f"Subscription count: {len(subscriptions)}{end}"
    if verbose:
        out += "".join(endpoint_text(i) + end for i in subscriptions)
    return out


def run(args: argparse.Namespace) -> int:
    from .graph_tools import close_node, open_node, resolve, wait_for
    ctx, node = open_node("microdubins_topic_info", args)
    started = time.monotonic()
    try:
        topic = resolve(node, args.topic, args)
        types = wait_for(lambda: dict(node.get_topic_names_and_types()).get(topic), args.wait)
        # the rest of the wait: endpoints of other processes may still be on their way (as `topics`)
        time.sleep(max(0.0, started + args.wait - time.monotonic()))
        if not types:
            raise UsageError(f"unknown topic {topic!r} (not on the graph within {args.wait:g} s)")
        text = info_text(types, node.get_publishers_info_by_topic(topic),
                         node.get_subscriptions_info_by_topic(topic), args.verbose)
    finally:
        close_node(ctx, node)
    print(text, end="")
    return 0

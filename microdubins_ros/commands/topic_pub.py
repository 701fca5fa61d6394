"""Publish messages on a topic, as ``ros2 topic pub`` does.

The values are YAML (``'{data: hi}'``, ``'{header: auto, pose: {position: {x: 1.0}}}'``;
``now`` for a Time field, ``auto`` for a Header: stamped at each publication), checked
against the type before ROS starts. Without --once/--times it publishes at --rate Hz until
Ctrl-C; with them it first waits for a matching subscription (-w N, up to
--max-wait-time-secs) as ros2 does, then publishes and exits. It prints ``publisher:
beginning loop`` and ``publishing #N: <message>`` (every -p N-th).
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from .echo import QOS_DURABILITY, QOS_HISTORY, QOS_LIVELINESS, QOS_PROFILES, QOS_RELIABILITY, choose_qos
from .graph_tools import add_namespace
from .msg_values import parse_values, set_fields, stamp_all
from .tool_args import MAX_SECONDS, UsageError, count, positive_float, seconds

#: How often the wait for subscriptions checks them [s], and says so (every 10th check).
WAIT_STEP_S = 0.1


def add_qos_arguments(parser: argparse.ArgumentParser, verb: str, default: str) -> None:
    """ros2's ``--qos-*`` options (the preset and its overrides), as ``echo`` spells them."""
    parser.add_argument("--qos-profile", choices=QOS_PROFILES, default=default,
                        help=f"QoS preset to {verb} with (default: {default})")
    parser.add_argument("--qos-depth", type=count, metavar="N", help="queue depth (overrides the preset's)")
    parser.add_argument("--qos-history", choices=QOS_HISTORY, help="history (overrides the preset's)")
    parser.add_argument("--qos-reliability", choices=QOS_RELIABILITY, help="reliability (overrides the preset's)")
    parser.add_argument("--qos-durability", choices=QOS_DURABILITY, help="durability (overrides the preset's)")
    parser.add_argument("--qos-liveliness", choices=QOS_LIVELINESS, help="liveliness (overrides the preset's)")
    parser.add_argument("--qos-liveliness-lease-duration-seconds", type=positive_float, metavar="S",
                        help="liveliness lease duration (overrides the preset's)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic to publish on, e.g. /goal_pose")
    parser.add_argument("message_type", help="message type, e.g. std_msgs/msg/String")
    values = parser.add_mutually_exclusive_group()
    values.add_argument("values", nargs="?", default="{}",
                        help="field values as YAML, e.g. '{data: hi}' (default: all defaults)")
    values.add_argument("--stdin", action="store_true", help="read the YAML values from stdin")
    parser.add_argument("-r", "--rate", type=positive_float, default=1.0, metavar="HZ",
                        help="publishing rate [Hz] (> 0; default 1)")
    parser.add_argument("-p", "--print", dest="print_nth", type=count, default=1, metavar="N",
                        help="print every N-th message published (0: none; default 1)")
    times = parser.add_mutually_exclusive_group()
    times.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    times.add_argument("-t", "--times", type=count, default=0, metavar="N",
                       help="publish N messages and exit (0: until Ctrl-C)")
    parser.add_argument("-w", "--wait-matching-subscriptions", type=count, default=None, metavar="N",
                        help="first wait for N matching subscriptions (default 1 with --once or "
                             "--times, else 0)")
    parser.add_argument("--max-wait-time-secs", type=positive_float, default=None, metavar="S",
                        help="give up waiting for subscriptions after S s (exit 1; default: wait)")
    parser.add_argument("--keep-alive", type=seconds, default=0.1, metavar="S",
                        help="stay S s after the last message, so that it reaches the wire (default 0.1)")
    parser.add_argument("-n", "--node-name", default="microdubins_topic_pub", help="the publishing node's name")
    add_qos_arguments(parser, "publish", "default")
    add_namespace(parser)


def prepare(args: argparse.Namespace) -> tuple[Any, list[Any]]:
    """The message to publish and its stamps to set (``now``/``auto``): every mistake in the
    type or values is a UsageError here, before ROS starts."""
    if args.rate < 1 / MAX_SECONDS:
        raise UsageError(f"--rate must be at least {1 / MAX_SECONDS:g} Hz")
    from .graph import import_type  # rclpy: only once the arguments are parsed
    cls = import_type(args.message_type)
    if args.max_wait_time_secs is not None and matching(args) == 0:
        raise UsageError("--max-wait-time-secs needs --wait-matching-subscriptions, --once or --times")
    msg = cls()
    stamps = set_fields(msg, parse_values(sys.stdin.read() if args.stdin else args.values))
    return msg, stamps


def times(args: argparse.Namespace) -> int:
    """How many messages to publish (0: until stopped)."""
    return 1 if args.once else args.times


def matching(args: argparse.Namespace) -> int:
    """Subscriptions to wait for before the first message (ros2's default: 1 with an end)."""
    if args.wait_matching_subscriptions is not None:
        return int(args.wait_matching_subscriptions)
    return int(times(args) != 0)


def run(args: argparse.Namespace) -> int:
    msg, stamps = prepare(args)
    from .graph_tools import close_node, open_node, resolve
    ctx, node = open_node(args.node_name, args)
    try:
        pub = node.create_publisher(type(msg), resolve(node, args.topic, args), choose_qos(args, []))
        if not _wait_for_subscriptions(pub, matching(args), args.max_wait_time_secs):
            return 1
        return _loop(node, pub, msg, stamps, args)
    finally:
        close_node(ctx, node)


#: How long, after the last message, a reliable publisher waits for the subscriptions to have it [s]
#: (a loaded CI run's listener got 1 of 3 messages when the tool exited after its 0.1 s keep-alive).
ACK_WAIT_S = 5.0


def _wait_for_subscriptions(pub: Any, wanted: int, max_wait: float | None) -> bool:
    """Wait until ``pub`` has ``wanted`` matching subscriptions; False (a line on stderr) after
    ``max_wait`` s."""
    start, checks = time.monotonic(), 0
    while pub.get_subscription_count() < wanted:
        if checks % 10 == 0:
            print(f"Waiting for at least {wanted} matching subscription(s)...", flush=True)
        if max_wait is not None and time.monotonic() - start >= max_wait:
            print(f"Timed out waiting for subscribers: Expected {wanted} subscribers but only got "
                  f"{pub.get_subscription_count()} subscribers", file=sys.stderr)
            return False
        checks += 1
        time.sleep(WAIT_STEP_S)
    return True


def _loop(node: Any, pub: Any, msg: Any, stamps: list[Any], args: argparse.Namespace) -> int:
    """Publish at ``--rate`` (the first at once) until ``times`` are out or Ctrl-C."""
    print("publisher: beginning loop", flush=True)
    period, total = 1.0 / args.rate, times(args)
    start, published = time.monotonic(), 0
    while total == 0 or published < total:
        if published:
            time.sleep(max(0.0, start + published * period - time.monotonic()))
        stamp_all(stamps, node.get_clock().now().nanoseconds)
        pub.publish(msg)
        published += 1
        if args.print_nth and published % args.print_nth == 0:
            print(f"publishing #{published}: {msg!r}\n", flush=True)
    from rclpy.duration import Duration
    pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))  # reliable: every message delivered before exiting
    time.sleep(args.keep_alive)
    return 0

"""Record topics into a rosbag2-compatible MCAP bag folder (like ``ros2 bag record``).

Stops cleanly on Ctrl-C or SIGTERM (summary and metadata.yaml written). After a SIGKILL,
run ``microdubins bag reindex BAG``. When the disk fills it stops with exit status 1 and one
line: how many messages the bag keeps (its complete chunks) and, if even the summary could not
be written, to run ``bag reindex`` after freeing space. Status: ``/recorder/status``
(diagnostic_msgs/DiagnosticArray).
"""
from __future__ import annotations

import argparse

from microdubins_ros.bag.writer import COMPRESSION, check_new_bag_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags named as in ``ros2 bag record``."""
    parser.add_argument("topics_positional", nargs="*", metavar="TOPIC",
                        help="topics to record (same as --topics)")
    parser.add_argument("-o", "--output", default="", help="bag folder to create "
                        "(default rosbag2_YYYY_MM_DD-HH_MM_SS); never overwritten")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="topics to record")
    parser.add_argument("-a", "--all", action="store_true", help="record all topics")
    parser.add_argument("-e", "--regex", default="", help="record topics matching this regex")
    parser.add_argument("--exclude-regex", "-x", default="",
                        help="exclude topics matching this regex")
    parser.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC",
                        help="exclude these topics")
    parser.add_argument("--include-hidden-topics", action="store_true",
                        help="also record hidden (/_name) topics with --all or --regex")
    parser.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                        help="split when a file reaches this size (0: no split)")
    parser.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="S",
                        help="split after this many seconds (0: no split)")
    parser.add_argument("--compression-format", default="none",
                        choices=[c for c in COMPRESSION if c],
                        help="MCAP chunk compression (default none)")
    parser.add_argument("--use-sim-time", action="store_true",
                        help="stamp with /clock time; messages before the first /clock "
                             "are dropped and counted")
    parser.add_argument("--polling-interval", type=float, default=0.1, metavar="S",
                        help="how often to look for new topics (default 0.1 s)")
    parser.add_argument("--custom-data", nargs="+", default=[], metavar="KEY=VALUE",
                        help="stored in the bag metadata")


def parameter_overrides(args: argparse.Namespace) -> list:
    """The recorder node's parameters for these flags."""
    from rclpy.parameter import Parameter
    topics = list(args.topics) + list(args.topics_positional)
    values = {
        "output": args.output, "topics": topics or [""], "all": bool(args.all),
        "regex": args.regex, "exclude_regex": args.exclude_regex,
        "exclude_topics": list(args.exclude_topics) or [""],
        "include_hidden_topics": bool(args.include_hidden_topics),
        "max_bag_size": int(args.max_bag_size), "max_bag_duration": float(args.max_bag_duration),
        "compression": args.compression_format, "topic_polling_interval":
        float(args.polling_interval), "custom_data": list(args.custom_data) or [""],
        "use_sim_time": bool(args.use_sim_time)}
    return [Parameter(name, value=value) for name, value in values.items()]


def run(args: argparse.Namespace) -> int:
    """Check the output first (exit 2, one line), then run the recorder node."""
    if not (args.all or args.topics or args.topics_positional or args.regex):
        raise ValueError("nothing to record: give --topics, -e/--regex or -a/--all")
    if args.max_bag_size < 0 or args.max_bag_duration < 0:
        raise ValueError("--max-bag-size and --max-bag-duration must be >= 0")
    if args.output:
        check_new_bag_folder(args.output)
    from microdubins_ros.nodes.recorder import run as run_recorder
    return run_recorder([], parameter_overrides(args))

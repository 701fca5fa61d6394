"""Inspect, repair or convert a bag: ``info`` (like ``ros2 bag info``), ``reindex`` (after a crash)
and ``convert IN OUT`` (a rosbag2 sqlite3 ``.db3`` bag, or any bag read here, to MCAP)."""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Sub-subcommands info and reindex, each taking one bag path."""
    sub = parser.add_subparsers(dest="bag_command", required=True,
                                parser_class=type(parser))
    info = sub.add_parser("info", help="files, size, duration, times, topics, services, counts")
    info.add_argument("bag", help="bag folder, .mcap or .db3 file")
    info.add_argument("-s", "--storage", choices=("mcap",), default="mcap",
                      help="storage of the bag (only mcap)")
    info.add_argument("-t", "--topic-name", action="store_true",
                      help="only the topic names, one a line (service events left out)")
    info.add_argument("-v", "--verbose", action="store_true",
                      help="each service's request and response counts (reads every service "
                           "event); -t is then ignored")
    reindex = sub.add_parser("reindex", help="rebuild damaged files and metadata.yaml "
                             "from what is on disk (after SIGKILL, power loss or a full "
                             "disk; needs free space for the largest damaged file)")
    reindex.add_argument("bag", help="bag folder")
    convert = sub.add_parser("convert", help="write a bag (e.g. rosbag2 sqlite3 .db3) as a new "
                             "MCAP bag folder, payloads and offered QoS unchanged")
    convert.add_argument("input", help="bag folder, .db3 or .mcap file")
    convert.add_argument("output", help="MCAP bag folder to create (never overwritten)")
    convert.add_argument("--compression", choices=("none", "zstd", "lz4"), default="none",
                         help="MCAP chunk compression (default none, as rosbag2)")


def run(args: argparse.Namespace) -> int:
    """Print info or reindex; bag errors propagate as ValueError (one line, exit 2)."""
    if args.bag_command == "info":
        from microdubins_ros.bag.info import info_text, topic_names
        from microdubins_ros.bag.reader import BagReader
        if args.topic_name and args.verbose:
            print("warning: both -t and -v given; -t is ignored", file=sys.stderr)
        with BagReader(args.bag) as bag:
            if args.topic_name and not args.verbose:
                names = topic_names(bag)
                if names:
                    print(names)
            else:
                print(info_text(bag, verbose=args.verbose))
        return 0
    if args.bag_command == "convert":
        from microdubins_ros.bag.convert import convert
        meta = convert(args.input, args.output, args.compression)
        print(f"wrote {args.output}: {meta.message_count} messages, {len(meta.topics)} topics, "
              f"{len(meta.files)} file(s)")
        return 0
    from microdubins_ros.bag.reindex import reindex
    for report in reindex(args.bag):
        action = "rebuilt" if report.rewritten else "intact"
        print(f"{report.path.name}: {action}, {report.messages} messages")
    print(f"wrote {args.bag}/metadata.yaml", file=sys.stderr)
    return 0

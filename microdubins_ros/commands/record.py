"""Record topics into a rosbag2-compatible MCAP bag folder (like ``ros2 bag record``).

Pause and resume: the node's ~/pause, ~/resume, ~/toggle_paused (std_srvs/Empty) and
~/is_paused (std_srvs/Trigger) services, --start-paused, and SPACE when stdin is a terminal.
~/split_bagfile (std_srvs/Trigger) starts the next file; with --snapshot-mode nothing is
written until ~/snapshot (std_srvs/Trigger) writes the ring buffer.

Stops cleanly on Ctrl-C or SIGTERM (summary and metadata.yaml written). After a SIGKILL,
run ``microdubins bag reindex BAG``. When the disk fills it stops with exit status 1 and one
line: how many messages the bag keeps (its complete chunks) and, if even the summary could not
be written, to run ``bag reindex`` after freeing space; so it does (without that advice) when
the bag folder is deleted or moved while recording. Status: ``/recorder/status``
(diagnostic_msgs/DiagnosticArray).
"""
from __future__ import annotations

import argparse
import re
import sys
import threading
from pathlib import Path
from typing import Any

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos_overrides import load_qos_overrides
from microdubins_ros.bag.selection import TopicSelection
from microdubins_ros.bag.writer import CHUNK_SIZE, check_new_bag_folder
from microdubins_ros.core.yaml_file import read_yaml

from .tool_args import add_namespace_argument, add_selection_arguments, node_args, ros_env

#: rosbag2_storage_mcap's presets: (chunk compression, chunk size). ``fastwrite`` (libmcap:
#: no chunks) keeps chunks here (crash recovery needs them), uncompressed.
PRESETS = {"none": ("none", CHUNK_SIZE), "fastwrite": ("none", CHUNK_SIZE),
           "zstd_fast": ("zstd", CHUNK_SIZE), "zstd_small": ("zstd", 4 * 1024 * 1024)}
#: McapWriterOptions keys rosbag2's MCAP storage config accepts.
_CONFIG_COMPRESSION = {"None": "none", "Zstd": "zstd", "Lz4": "lz4"}
_CONFIG_LEVELS = ("Fastest", "Fast", "Default", "Slow", "Slowest")
_CONFIG_FLAGS = ("noChunkCRC", "noAttachmentCRC", "enableDataCRC", "noSummaryCRC", "noChunking",
                 "noMessageIndex", "noSummary", "forceCompression", "noRepeatedSchemas",
                 "noRepeatedChannels", "noAttachmentIndex", "noMetadataIndex", "noChunkIndex",
                 "noStatistics", "noSummaryOffsets")
#: Flags whose "true" would drop what a readable, recoverable bag needs: ignored, one warning.
_KEPT = ("noChunking", "noMessageIndex", "noSummary", "noChunkIndex", "noStatistics",
         "noSummaryOffsets")
_NODE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags named as in ``ros2 bag record`` (Jazzy)."""
    parser.add_argument("topics_positional", nargs="*", metavar="TOPIC",
                        help="topics to record (same as --topics)")
    parser.add_argument("-o", "--output", default="", help="bag folder to create "
                        "(default rosbag2_YYYY_MM_DD-HH_MM_SS); never overwritten")
    parser.add_argument("-s", "--storage", default="mcap", choices=["mcap"],
                        help="storage plugin (only mcap, the default)")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="topics to record")
    parser.add_argument("-a", "--all", action="store_true",
                        help="record all topics and services (not hidden topics)")
    parser.add_argument("--all-topics", action="store_true", help="record all topics")
    parser.add_argument("--all-services", action="store_true",
                        help="record all services (their event topics; the server or client "
                             "must have service introspection on)")
    add_selection_arguments(parser, "record", " (with -a, --all-topics, --all-services or -e)")
    parser.add_argument("--include-hidden-topics", action="store_true",
                        help="also record hidden (/_name) topics with --all or --regex")
    parser.add_argument("-p", "--polling-interval", type=int, default=100, metavar="MS",
                        help="milliseconds between looks for new topics (default 100)")
    parser.add_argument("--qos-profile-overrides-path", default="", metavar="FILE",
                        help="YAML of topic: QoS profile, used for those subscriptions")
    parser.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                        help="split when a file reaches this size (0: no split)")
    parser.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="S",
                        help="split after this many seconds (0: no split)")
    parser.add_argument("--max-cache-size", type=int, default=100 * 1024 * 1024,
                        metavar="BYTES", help="with --snapshot-mode the ring buffer's size; else "
                        "rosbag2's write cache (accepted; messages go straight into the open MCAP "
                        "chunk, see --help's table)")
    parser.add_argument("--max-cache-duration", type=float, default=0.0, metavar="S",
                        help="with --snapshot-mode: keep at most S seconds of log time (0: no limit)")
    parser.add_argument("--snapshot-mode", action="store_true",
                        help="keep messages in a ring buffer (--max-cache-size, --max-cache-duration); "
                             "nothing is written until /NODE/snapshot (std_srvs/Trigger) is called")
    parser.add_argument("--storage-preset-profile", default="none", choices=list(PRESETS),
                        help="MCAP preset: zstd_fast (zstd chunks), zstd_small (zstd, 4 MiB "
                             "chunks), fastwrite (uncompressed), none (default)")
    parser.add_argument("--storage-config-file", default="", metavar="FILE",
                        help="YAML of MCAP writer options (compression: None|Zstd|Lz4, "
                             "chunkSize, ...), applied over the preset")
    parser.add_argument("--compression-mode", default="none",
                        choices=["none", "file", "message"],
                        help="rosbag2's file/message compression: refused with a reason "
                             "(use --storage-preset-profile for MCAP chunk compression)")
    parser.add_argument("--compression-format", default="", choices=["zstd"],
                        help="with --compression-mode (which is refused)")
    parser.add_argument("--start-paused", action="store_true",
                        help="start paused; /NODE/resume (std_srvs/Empty) starts writing")
    parser.add_argument("--disable-keyboard-controls", action="store_true",
                        help="no SPACE (pause/resume) even when stdin is a terminal")
    add_namespace_argument(parser)
    parser.add_argument("--node-name", default="recorder",
                        help="the recorder node's name (default recorder)")
    parser.add_argument("--use-sim-time", action="store_true",
                        help="stamp with /clock time; messages before the first /clock "
                             "are dropped and counted")
    parser.add_argument("--custom-data", nargs="+", default=[], metavar="KEY=VALUE",
                        help="stored in the bag metadata")


def storage_options(preset: str, config_file: str) -> tuple[str, int]:
    """(chunk compression, chunk size) from the preset and the storage config file laid over
    it, as rosbag2_storage_mcap reads them; BagError (one line) for what it cannot honour."""
    compression, chunk_size = PRESETS[preset]
    if not config_file:
        return compression, chunk_size
    data = read_yaml(config_file, "storage config", BagError)
    if data is None:
        return compression, chunk_size
    if not isinstance(data, dict):
        raise BagError(f"storage config '{config_file}': expected a mapping of MCAP options")
    ignored = []
    for key, value in data.items():
        where = f"storage config '{config_file}': {key}"
        if key == "compression":
            if value not in _CONFIG_COMPRESSION:
                raise BagError(f"{where} must be None, Zstd or Lz4, not {value!r}")
            compression = _CONFIG_COMPRESSION[value]
        elif key == "chunkSize":
            if isinstance(value, bool) or not isinstance(value, int) or value < 1024:
                raise BagError(f"{where} must be an integer >= 1024 bytes")
            chunk_size = value
        elif key == "compressionLevel":
            if value not in _CONFIG_LEVELS:
                raise BagError(f"{where} must be one of {', '.join(_CONFIG_LEVELS)}")
            ignored.append(key)
        elif key in _CONFIG_FLAGS:
            if not isinstance(value, bool):
                raise BagError(f"{where} must be true or false")
            if value and key in _KEPT:
                ignored.append(key)
        elif key in ("profile", "library"):
            pass                      # rosbag2 ignores these too
        else:
            raise BagError(f"{where}: not an MCAP writer option")
    if ignored:
        print(f"record: warning: {', '.join(ignored)} not applied (chunks, indexes and summary "
              "are always written; zstd uses its default level)", file=sys.stderr)
    return compression, chunk_size


def _check(args: argparse.Namespace) -> tuple[str, int]:
    """ros2bag's argument rules (exit 2, one line); the MCAP (compression, chunk size)."""
    if not (args.all or args.all_topics or args.all_services or args.topics
            or args.topics_positional or args.services or args.regex):
        raise ValueError("nothing to record: give --topics, --services, -e/--regex, -a/--all, "
                         "--all-topics or --all-services")
    TopicSelection(regex=args.regex, exclude_regex=args.exclude_regex, all=True)  # bad regex
    broad = args.all or args.all_topics or args.regex
    if args.exclude_regex and not (broad or args.all_services):
        raise ValueError("--exclude-regex needs -a/--all, --all-topics, --all-services or -e")
    if args.exclude_topics and not broad:
        raise ValueError("--exclude-topics needs -a/--all, --all-topics or -e/--regex")
    if args.exclude_services and not (args.all or args.all_services or args.regex):
        raise ValueError("--exclude-services needs -a/--all, --all-services or -e/--regex")
    if args.max_bag_size < 0 or args.max_bag_duration < 0:
        raise ValueError("--max-bag-size and --max-bag-duration must be >= 0")
    if args.max_cache_size < 0 or args.max_cache_duration < 0:
        raise ValueError("--max-cache-size and --max-cache-duration must be >= 0")
    if args.snapshot_mode and not (args.max_cache_size or args.max_cache_duration):
        raise ValueError("--snapshot-mode needs --max-cache-size > 0 or --max-cache-duration > 0 "
                         "(the ring buffer's bound)")
    if not 10 <= args.polling_interval <= 3_600_000:
        raise ValueError("-p/--polling-interval must be 10..3600000 ms")
    if not _NODE_NAME.fullmatch(args.node_name):
        raise ValueError(f"--node-name '{args.node_name}' is not a valid ROS node name")
    if args.compression_format and args.compression_mode == "none":
        raise ValueError("cannot specify --compression-format without --compression-mode "
                         "(for MCAP chunk compression use --storage-preset-profile zstd_fast)")
    if args.compression_mode == "message":
        raise ValueError("--compression-mode message: the MCAP storage does not support message "
                         "compression (rosbag2 refuses it too); use --storage-preset-profile "
                         "zstd_fast")
    if args.compression_mode == "file":
        raise ValueError("--compression-mode file is not supported (rosbag2 would write "
                         "BAG_0.mcap.zstd, which bag info, replay and Foxglove here cannot "
                         "open); use --storage-preset-profile zstd_fast for MCAP chunk "
                         "compression")
    for custom in args.custom_data:
        if "=" not in custom:
            raise ValueError(f"--custom-data '{custom}' is not KEY=VALUE")
    if args.qos_profile_overrides_path:
        load_qos_overrides(args.qos_profile_overrides_path)
    return storage_options(args.storage_preset_profile, args.storage_config_file)


def parameter_overrides(args: argparse.Namespace, compression: str = "none",
                        chunk_size: int = CHUNK_SIZE) -> list:
    """The recorder node's parameters for these flags."""
    from rclpy.parameter import Parameter
    topics = list(args.topics) + list(args.topics_positional)
    values: dict[str, Any] = {
        "output": args.output, "topics": topics or [""],
        "all": bool(args.all or args.all_topics),
        "regex": args.regex, "exclude_regex": args.exclude_regex,
        "exclude_topics": list(args.exclude_topics) or [""],
        "include_hidden_topics": bool(args.include_hidden_topics),
        "max_bag_size": int(args.max_bag_size), "max_bag_duration": float(args.max_bag_duration),
        "compression": compression, "chunk_size": int(chunk_size),
        "topic_polling_interval": args.polling_interval / 1000.0,
        "custom_data": list(args.custom_data) or [""],
        "services": list(args.services) or [""],
        "all_services": bool(args.all or args.all_services),
        "exclude_services": list(args.exclude_services) or [""],
        "qos_profile_overrides_path": str(Path(args.qos_profile_overrides_path).resolve())
        if args.qos_profile_overrides_path else "",
        "start_paused": bool(args.start_paused),
        "snapshot_mode": bool(args.snapshot_mode), "max_cache_size": int(args.max_cache_size),
        "max_cache_duration": float(args.max_cache_duration),
        "use_sim_time": bool(args.use_sim_time)}
    return [Parameter(name, value=value) for name, value in values.items()]


def run(args: argparse.Namespace) -> int:
    """Check the flags and the output first (exit 2, one line), then run the recorder node."""
    compression, chunk_size = _check(args)
    if args.output:
        check_new_bag_folder(args.output)
    ros_env()
    from microdubins_ros.nodes.recorder import Recorder
    from microdubins_ros.nodes.runner import run_node

    from .keys import terminal_keys
    overrides = parameter_overrides(args, compression, chunk_size)
    made: list[Any] = []
    early = [0]                     # SPACEs typed before the node existed (the banner comes first)
    lock = threading.Lock()

    def toggle(node: Any) -> None:
        node.paused = not node.paused
        node.get_logger().info(f"{'Pausing' if node.paused else 'Resuming'} recording.")

    def recorder() -> Any:
        node = Recorder(overrides)
        with lock:
            made.append(node)
            if early[0] % 2:
                toggle(node)
        return node

    def on_input(data: bytes) -> bytes:
        if b" " in data:            # SPACE: pause/resume, as ros2 bag record's keyboard
            with lock:
                if made:
                    toggle(made[-1])
                else:
                    early[0] += 1
        return b""

    with terminal_keys(on_input, "record: Press SPACE for pausing/resuming",
                       not args.disable_keyboard_controls):
        extra = node_args(args.namespace)[1:]   # in NS: records NS's topics (bag/selection.py)
        return run_node(recorder, ["--ros-args", "-r", f"__node:={args.node_name}", *extra])

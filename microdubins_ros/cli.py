"""The ``microdubins`` command: one entry point, one module per subcommand."""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any, NoReturn

from microdubins_ros.commands.tool_args import UsageError

# Subcommand name -> module defining ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: dict[str, str] = {
    "plan": "microdubins_ros.commands.plan",
    "rendezvous": "microdubins_ros.commands.rendezvous",
    "fleet": "microdubins_ros.commands.fleet",
    "launch": "microdubins_ros.commands.launch",
    "configs": "microdubins_ros.commands.configs",
    "demo": "microdubins_ros.commands.demo",
    "goal": "microdubins_ros.commands.goal",
    "rendezvous-request": "microdubins_ros.commands.rendezvous_request",
    "topics": "microdubins_ros.commands.topics",
    "echo": "microdubins_ros.commands.echo",
    "record": "microdubins_ros.commands.record",
    "replay": "microdubins_ros.commands.replay",
    "bag": "microdubins_ros.commands.bag",
    "plot": "microdubins_ros.commands.plot",
    "calibrate": "microdubins_ros.commands.calibrate",
    "param": "microdubins_ros.commands.param",
    "view": "microdubins_ros.commands.view",
    "topic": "microdubins_ros.commands.topic",        # ros2's verbs: topic pub|hz|info|list|echo,
    "service": "microdubins_ros.commands.service",    # service call|list|type,
    "node": "microdubins_ros.commands.node",          # node list|info
    "trials": "microdubins_ros.commands.trials",
}


#: What differs from ros2 (the table at the end of ``microdubins --help``): one
#: ``(command, difference)`` row each; append rows, the table is laid out from them.
ROS2_DIFFERENCES: list[tuple[str, str]] = [
    ("topics", "no daemon (--no-daemon is a no-op): --wait/--spin-time S (default 2)"),
    ("echo", "the graph's type is awaited --wait S (default 5), QoS chosen after it"),
    ("echo", "--timeout S: exit 1 if nothing came (ros2: stop after S, exit 0)"),
    ("echo", "sequences cut at --max-items N (default 16) unless -l N or -f"),
    ("echo", "lost-message reports go to stderr; echo and topics refuse -s/--use-sim-time"),
    ("bag info", "adds a Compression line after Storage id (MCAP chunk); -s mcap only"),
    ("bag info", "-v: a service split over files is one row, rows sorted by name"),
    ("record", "-s mcap only; --compression-mode file|message refused (use a zstd preset)"),
    ("record", "fastwrite keeps chunks+indexes; zstd level fixed; --max-cache-size: snapshots only"),
    ("record", "node recorder; ~/pause, ~/resume, ~/is_paused are std_srvs Empty/Trigger"),
    ("record", "~/toggle_paused extra; ~/split_bagfile and ~/snapshot are std_srvs Trigger"),
    ("record", "refused: --topic-types --exclude-topic-types --include-unpublished-topics"),
    ("record", "refused: --no-discovery --ignore-leaf-topics -f/--serialization-format"),
    ("record", "refused: --log-level --compression-queue-size --compression-threads[-priority]"),
    ("replay", "node player; control services are std_srvs/rcl_interfaces types (see docs)"),
    ("replay", "burst/seek/play: SetParameters, get_rate: GetParameters; -d once, not per loop"),
    ("replay", "--services plays event topics; --clock drops the bag's own /clock"),
    ("replay", "waits --discovery-wait (3 s); skips /field, goals while a simulator runs"),
    ("replay", "refused: --read-ahead-queue-size --storage-config-file --clock-topics[-all]"),
    ("replay", "refused: --wait-for-all-acked --disable-loan-message --log-level"),
    ("replay", "refused: --publish-service-requests --service-requests-source"),
    ("replay", "keys (and record's) only if stdin and stdout are a terminal (ros2: stdin)"),
    ("param", "NODE required; list marks (read-only); --timeout S default 5 (ros2: 1)"),
    ("param", "set: a value of the wrong type exits 2 before anything is sent (one line)"),
    ("param", "refused: --hide-type --param-type --param-prefixes --filter --include-hidden-nodes"),
    ("param", "refused: -s/--use-sim-time --no-daemon --spin-time (--timeout S waits)"),
    ("topic pub", "YAML checked before ROS starts (exit 2); no -s/--use-sim-time"),
    ("topic hz", "--duration S stops it (extra); --wait S for the type; no -s/--use-sim-time"),
    ("service call", "TYPE optional (the graph's); --wait S (default 5) then exit 2; --timeout S"),
    ("node info", "--wait S for the node (default 5); unknown node: exit 2"),
]


def differences_table(rows: Sequence[tuple[str, str]] = ()) -> str:
    """The help's table of what differs from ros2."""
    rows = list(rows or ROS2_DIFFERENCES)
    width = max(len("command"), *(len(c) for c, _ in rows))
    lines = ["differs from ros2:", f"  {'command'.ljust(width)}  difference",
             f"  {'-' * width}  {'-' * 10}"]
    lines += [f"  {c.ljust(width)}  {d}" for c, d in rows]
    return "\n".join(lines)


class _NegativeNumber:
    """argparse's test for "a negative number, not an option", for every float spelling."""

    @staticmethod
    def match(text: str) -> bool:
        """True for -3, -1e3, -1.5e-2, -.5, -inf, -nan (argparse knows only -3 and -.5)."""
        if not text.startswith("-") or text != text.strip():
            return False
        try:
            float(text)
        except ValueError:
            return False
        return True


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and negative numbers in any float spelling as values."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # argparse only calls .match() on it and tests the result (typeshed: a compiled Pattern)
        self._negative_number_matcher = _NegativeNumber()  # type: ignore[assignment]

    def _parse_optional(self, arg_string: str) -> Any:
        # A negative number is a value before any option abbreviation is tried (-inf is not -i nf).
        if self._negative_number_matcher.match(arg_string) and not self._has_negative_number_optionals:
            return None
        return super()._parse_optional(arg_string)

    def error(self, message: str) -> NoReturn:  # one line, exit 2, like argparse but terse
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``only`` the one subcommand's module imported (the others are
    bare names): importing every module costs about a second (scipy, matplotlib, rclpy) that a
    single command need not pay."""
    parser = _Parser(prog="microdubins", description=__doc__, epilog=differences_table(),
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name)
            continue
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()
        p = sub.add_parser(name, help=doc[0] if doc else None, description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _prog=p.prog)
    return parser


#: Exit status after the reader of stdout went away (``| head``): 128 + SIGPIPE, what the
#: shell reports for a command that SIGPIPE ended.
BROKEN_PIPE = 128 + 13


def main(argv: Sequence[str] | None = None) -> int:
    # Ctrl-C / SIGINT raises KeyboardInterrupt in every subcommand, even when the shell started
    # this process with SIGINT ignored (``cmd &`` in a script): Python then installs no handler.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return _main(argv)
    except BrokenPipeError:  # stdout closed by its reader: stop quietly, as `cat | head` does
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return BROKEN_PIPE


def _main(argv: Sequence[str] | None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(words[0] if words and words[0] in COMMANDS else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # --help (or a usage error): its text is out before the exit status
        sys.stdout.flush()
        raise
    try:
        status = int(args._run(args) or 0)
    except (UsageError, ValueError) as exc:
        print(f"{args._prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
    return status


if __name__ == "__main__":
    sys.exit(main())

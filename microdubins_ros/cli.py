"""The ``microdubins`` command: one entry point, one module per subcommand."""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any, Sequence

# Subcommand name -> module defining ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: dict[str, str] = {
    "plan": "microdubins_ros.commands.plan",
    "rendezvous": "microdubins_ros.commands.rendezvous",
    "fleet": "microdubins_ros.commands.fleet",
    "launch": "microdubins_ros.commands.launch",
    "demo": "microdubins_ros.commands.demo",
    "goal": "microdubins_ros.commands.goal",
    "rendezvous-request": "microdubins_ros.commands.rendezvous_request",
    "topics": "microdubins_ros.commands.topics",
    "echo": "microdubins_ros.commands.echo",
    "record": "microdubins_ros.commands.record",
    "replay": "microdubins_ros.commands.replay",
    "bag": "microdubins_ros.commands.bag",
    "plot": "microdubins_ros.commands.plot",
    "param": "microdubins_ros.commands.param",
}


#: What differs from ros2 (the table at the end of ``microdubins --help``): one
#: ``(command, difference)`` row each; append rows, the table is laid out from them.
ROS2_DIFFERENCES: list[tuple[str, str]] = [
    ("topics", "no daemon (--no-daemon is a no-op): --wait/--spin-time S (default 2)"),
    ("echo", "the graph's type is awaited --wait S (default 5), QoS chosen after it"),
    ("echo", "--timeout S: exit 1 if nothing came (ros2: stop after S, exit 0)"),
    ("echo", "sequences cut at --max-items N (default 16) unless -l N or -f"),
    ("echo", "lost-message reports go to stderr"),
    ("bag info", "adds a Compression line (MCAP chunk compression); -s mcap only"),
    ("bag info", "-v: a service split over files is one row, rows sorted by name"),
    ("record", "-s mcap only; --compression-mode file|message refused (use a zstd preset)"),
    ("record", "fastwrite keeps chunks+indexes; zstd level fixed; --max-cache-size no-op"),
    ("record", "node recorder; ~/pause etc. are std_srvs Empty/Trigger; no snapshot mode"),
    ("replay", "node player; control services are std_srvs/rcl_interfaces types (see docs)"),
    ("replay", "no burst/seek/stop/get_rate services (rate: parameter); -d once, not per loop"),
    ("replay", "--services plays event topics; no --publish-service-requests, --clock-topics"),
]


def differences_table(rows: Sequence[tuple[str, str]] = ()) -> str:
    """The help's table of what differs from ros2."""
    rows = list(rows or ROS2_DIFFERENCES)
    width = max(len("command"), *(len(c) for c, _ in rows))
    lines = ["differs from ros2:", f"  {'command'.ljust(width)}  difference",
             f"  {'-' * width}  {'-' * 10}"]
    lines += [f"  {c.ljust(width)}  {d}" for c, d in rows]
    return "\n".join(lines)


class UsageError(ValueError):
    """A user error: printed as one line, exit status 2."""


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
        self._negative_number_matcher = _NegativeNumber()

    def _parse_optional(self, arg_string: str) -> Any:
        # A negative number is a value before any option abbreviation is tried (-inf is not -i nf).
        if self._negative_number_matcher.match(arg_string) and not self._has_negative_number_optionals:
            return None
        return super()._parse_optional(arg_string)

    def error(self, message: str) -> None:  # one line, exit 2, like argparse but terse
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="microdubins", description=__doc__, epilog=differences_table(),
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()
        p = sub.add_parser(name, help=doc[0] if doc else None, description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _prog=p.prog)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ValueError) as exc:
        print(f"{args._prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

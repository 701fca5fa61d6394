"""Argument types, the usage error and environment defaults of the command-line tools (ROS-free)."""
from __future__ import annotations

import argparse
import math
import os

from ..core import transport
from ..core.names import check_namespace


class UsageError(ValueError, argparse.ArgumentTypeError):
    """A user error: one line, exit status 2. Raised by a command's ``run`` (``cli`` prints it)
    or by an argument type (argparse prints its message as it is)."""


#: The longest duration a time option takes [s] (about 32 years): its nanoseconds fit an int64.
MAX_SECONDS = 1e9


def ros_env() -> None:
    """Keep DDS on loopback unless the user chose a discovery range (discovery and, through
    the bundled Fast DDS profile, every socket: ``core.transport``); before any rclpy.init.
    UsageError if it asks for DDS security this Fast DDS lacks."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.update(transport.loopback_env(os.environ))
    refusal = transport.security_refusal(os.environ)
    if refusal:
        raise UsageError(refusal)


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"must be finite: {text!r}")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    v = finite_float(text)
    if v <= 0:
        raise UsageError(f"must be > 0: {text!r}")
    return v


def seconds(text: str) -> float:
    """argparse type: a duration from 0 to ``MAX_SECONDS`` [s]."""
    v = finite_float(text)
    if not 0 <= v <= MAX_SECONDS:
        raise UsageError(f"must be from 0 to {MAX_SECONDS:g} s: {text!r}")
    return v


def count(text: str) -> int:
    """argparse type: a whole number >= 0."""
    try:
        v = int(text)
    except ValueError:
        raise UsageError(f"not a whole number: {text!r}") from None
    if v < 0:
        raise UsageError(f"must be >= 0: {text!r}")
    return v


def add_selection_arguments(parser: argparse.ArgumentParser, verb: str, exclude_note: str = "") -> None:
    """The topic and service selection options ``ros2 bag record`` and ``ros2 bag play`` share
    (same names, same meaning); ``verb`` ("record", "replay") words their help."""
    parser.add_argument("--services", nargs="+", default=[], metavar="SERVICE",
                        help=f"{verb} these services' event topics (<service>/_service_event)")
    parser.add_argument("-e", "--regex", default="", help=f"{verb} only topics and services matching this regex")
    parser.add_argument("-x", "--exclude-regex", default="",
                        help=f"do not {verb} topics and services matching this regex")
    parser.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC",
                        help=f"do not {verb} these topics{exclude_note}")
    parser.add_argument("--exclude-services", nargs="+", default=[], metavar="SERVICE",
                        help=f"do not {verb} these services' events{exclude_note}")


def namespace(text: str) -> str:
    """argparse type of --namespace: ``""`` (the root) or ``/lab1`` (``core.names.check_namespace``)."""
    try:
        return check_namespace(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def add_namespace_argument(parser: argparse.ArgumentParser, default: str | None = "") -> None:
    """``--namespace NS`` (the one option every tool that talks to a stack takes): the stack's
    names are resolved in NS (``/robots/poses`` means ``NS/robots/poses``; ``core/names``).
    ``default`` None: unset (the launcher's config decides).  The value is ``args.namespace``:
    give it to :func:`node_args` (a tool's node), ``StackClient(namespace=...)`` or
    ``core.names.resolve``."""
    parser.add_argument("--namespace", type=namespace, default=default, metavar="NS",
                        help="the stack's namespace, e.g. /lab1 (its topics, services and nodes are "
                             "looked up in it; /clock and /diagnostics too; default: the root)")


def node_args(ns: str) -> list[str]:
    """rclpy command-line arguments (``--ros-args ...``, or none) that put a tool's node in the
    namespace ``ns``: its relative names, ``/clock`` and ``/diagnostics`` are the stack's there."""
    from ..core.names import ros_args
    rules = ros_args(ns)
    return ["--ros-args", *rules] if rules else []

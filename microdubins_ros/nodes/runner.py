"""The one entry point of every node: init, construct, spin until SIGINT/SIGTERM, clean shutdown.

``run_node(Simulator)`` is each node module's ``main``; commands start their nodes through it too
(the replay's player with its playback loop in the foreground).  Signals only set a flag that the spin
loop checks between callbacks (rclpy's own handler shuts the context down from another thread,
which can fail a ``take_message`` in progress).  A node started by the launcher also stops
when the launcher dies (even by SIGKILL).  A configuration error raised while the node is
constructed (a ``ValueError``, or rclpy's parameter type/range errors), or a params file rcl
cannot parse (e.g. YAML aliases), is one FATAL log line and exit status 2, and so is another
node of the same name found on the graph during the first seconds (two stacks on one
ROS_DOMAIN_ID).
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
import rclpy.executors
import rclpy.logging
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .spinning import spin_thread

#: Set by the launcher in its children's environment: the launcher's process id.
PARENT_ENV = "MICRODUBINS_PARENT_PID"
#: Executor of the spin loop: "events" (rclpy.experimental.EventsExecutor) or "single".  Each
#: node's ``main`` picks the one measured best for it (docs/benchmarks.md, "Executors"); this
#: environment variable overrides that choice for every node (for benchmarks).
EXECUTOR_ENV = "MICRODUBINS_EXECUTOR"
DEFAULT_EXECUTOR = "single"
#: Set by the launcher: a folder that lives as long as the launcher (across respawns).
RUN_DIR_ENV = "MICRODUBINS_RUN_DIR"
#: Set by the launcher when it restarts a node: the dead one may linger on the graph until its
#: DDS lease ends, so the duplicate-name check is skipped.
RESPAWN_ENV = "MICRODUBINS_RESPAWN"
#: Seconds after start-up during which another node of the same name makes this one exit; the
#: first ``DISCOVERY_WAIT`` of them pass before the first callback runs (a new node sees the
#: running ones within 40-120 ms on loopback here), so a second stack publishes no clock.  The
#: window counts from when the node first saw another node (a loaded CI machine's second stack
#: discovered the first only after its 3 s and ran on), at most ``DUPLICATE_WINDOW_MAX`` s.
DUPLICATE_WINDOW = 3.0
DUPLICATE_WINDOW_MAX = 10.0
DISCOVERY_WAIT = 0.25
#: Exit status of a configuration error (the launcher does not respawn it).
CONFIG_ERROR = 2


class StopRequest:
    """SIGINT/SIGTERM set ``requested``; the spin loop stops within one period."""

    def __init__(self) -> None:
        self.requested = False
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum: int, frame: Any) -> None:
        self.requested = True


def watch_parent(stop: StopRequest, period: float = 0.2) -> None:
    """When started by the launcher, request a stop as soon as the launcher is gone.

    A SIGKILLed launcher cannot forward signals; this keeps its nodes from living on as orphans.
    """
    parent = os.environ.get(PARENT_ENV, "")
    if not parent.isdigit():
        return

    def loop() -> None:
        while os.getppid() == int(parent) and not stop.requested:
            time.sleep(period)
        stop.requested = True

    threading.Thread(target=loop, name="parent-watch", daemon=True).start()


def make_executor(kind: str = DEFAULT_EXECUTOR) -> rclpy.executors.Executor:
    """The spin loop's executor: ``$MICRODUBINS_EXECUTOR`` if set, else ``kind``."""
    kind = os.environ.get(EXECUTOR_ENV) or kind
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == "single":
        return rclpy.executors.SingleThreadedExecutor()
    raise ValueError(f"{EXECUTOR_ENV} must be 'events' or 'single', got {kind!r}")


def parameter_error(exc: ParameterException) -> str:
    """rclpy's parameter exception ("<message>: <names>") as one line that starts with the name."""
    message, _, names = str(exc).rpartition(": ")
    return f"parameter {names}: {' '.join(message.split())}" if message else " ".join(str(exc).split())


class UniqueName:
    """Watches the graph for another node of this node's name during the ``window`` seconds after
    it first saw any other node (the graph is being discovered until then), at most ``longest``
    seconds after start-up; a ``window`` of 0: no watch."""

    def __init__(self, node: Node, window: float, every: float = 0.02, longest: float = DUPLICATE_WINDOW_MAX) -> None:
        self.node = node
        self.start = time.monotonic()
        self.window = window
        self.until = self.start + (max(window, longest) if window > 0 else 0.0)
        self.seen_others = False
        self.every = every
        self.next = self.start
        self.duplicate = False

    def ok(self) -> bool:
        """False once a duplicate was seen (after one FATAL line); checks at most every ``every`` s."""
        now = time.monotonic()
        if self.duplicate or now >= self.until or now < self.next:
            return not self.duplicate
        self.next = now + self.every
        me = (self.node.get_name(), self.node.get_namespace())
        entries = self.node.get_node_names_and_namespaces()
        if not self.seen_others and any(entry != me for entry in entries):
            self.seen_others = True
            self.until = min(self.until, now + self.window)
        if sum(1 for entry in entries if entry == me) > 1:
            self.duplicate = True
            self.node.get_logger().fatal(
                f"another node named {self.node.get_fully_qualified_name()} is already running on "
                f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}: refusing to run a second one")
        return not self.duplicate

    def wait_before_spinning(self) -> bool:
        """True while the start-up discovery wait lasts and no duplicate was seen (sleeps a step)."""
        if time.monotonic() >= min(self.until, self.start + DISCOVERY_WAIT) or not self.ok():
            return False
        time.sleep(self.every)
        return True


def exit_status(node: Node | None) -> int | None:
    """The status a node asks to exit with (its ``exit_status``, e.g. the recorder on a full
    disk), or None while it wants to run (and for no node)."""
    return getattr(node, "exit_status", None)


def _node_name(factory: Callable[..., Node]) -> str:
    """Logger name for a node that failed to construct: its class name, lower case."""
    return getattr(getattr(factory, "func", factory), "__name__", "node").lower()


def _spin_in_thread(spinner: rclpy.executors.Executor, period: float) -> Callable[[], None]:
    """Spin ``spinner`` on a daemon thread (the calling one runs a foreground loop); returns the
    function that stops it, so the node can be destroyed while nothing spins it."""
    done = threading.Event()
    thread = spin_thread(spinner, lambda: not done.is_set() and rclpy.ok(), period, "microdubins", "node-executor")

    def stop() -> None:
        done.set()
        thread.join(5.0)
    return stop


NodeT = TypeVar("NodeT", bound=Node)


def run_node(factory: Callable[[], NodeT], args: Sequence[str] | None = None,
             period: float = 0.1, executor: str = DEFAULT_EXECUTOR, *,
             foreground: Callable[[NodeT], int] | None = None) -> int:
    """Run the node ``factory()`` builds with ``executor`` ("single" or "events") until
    SIGINT/SIGTERM or ROS shutdown; the exit status.

    A node stops itself by setting ``exit_status``; its ``close()`` (if any) runs before it is
    destroyed, whatever happened.  With ``foreground`` (a command's own loop, e.g. the replay's
    playback) the executor spins on a background thread while ``foreground(node)`` runs on this
    one and returns the exit status; signals then stay as the caller set them (the CLI's Ctrl-C
    raises KeyboardInterrupt, passed on once the node is gone) and no duplicate-name check runs.
    """
    try:
        rclpy.init(args=list(args) if args is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:  # a params file rcl cannot parse (aliases, bad YAML): one line
        text = " ".join(str(exc).split()).split(", at /")[0].strip()
        if "params file" not in text:
            raise
        rclpy.logging.get_logger(_node_name(factory)).fatal(text)
        return CONFIG_ERROR
    stop = StopRequest() if foreground is None else None
    if stop is not None:
        watch_parent(stop)
    stop_spinning: Callable[[], None] | None = None
    node: NodeT | None = None
    try:
        try:
            spinner = make_executor(executor)
            node = factory()
        except (ValueError, ParameterException) as exc:  # bad configuration: one line, no traceback
            text = parameter_error(exc) if isinstance(exc, ParameterException) else str(exc)
            rclpy.logging.get_logger(_node_name(factory)).fatal(text)
            return CONFIG_ERROR
        spinner.add_node(node)
        gc.freeze()  # start-up objects out of the cyclic collector: no 25-50 ms gen-2 pauses
        if foreground is not None:
            stop_spinning = _spin_in_thread(spinner, period)
            return foreground(node)
        assert stop is not None  # made whenever there is no foreground
        unique = UniqueName(node, 0.0 if os.environ.get(RESPAWN_ENV) else DUPLICATE_WINDOW)
        while not stop.requested and rclpy.ok() and unique.wait_before_spinning():
            pass
        while not stop.requested and rclpy.ok() and unique.ok() and exit_status(node) is None:
            spinner.spin_once(timeout_sec=period)
        if unique.duplicate:
            return CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        if foreground is not None:
            raise
    finally:
        if stop_spinning is not None:
            stop_spinning()
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return exit_status(node) or 0  # after close(): a bag that could not be finished counts too

"""Serve the running stack to Foxglove or Lichtblick (Foxglove WebSocket); Ctrl-C stops it.

Open connection → Foxglove WebSocket → ws://localhost:8765.  Every topic of the stack is
forwarded as raw CDR with its ros2msg schema (new topics are advertised as they appear), a
scene is drawn on /scene (foxglove.SceneUpdate: robots, turning circles, trails, goals, planned
paths, the field), and goals published from the app's 3D panel on /goal_pose (or Foxglove's
default /move_base_simple/goal) and /clicked_point go to the planner.  Binds 127.0.0.1 unless
--host says otherwise.  At most --max-clients apps at once (one more gets HTTP 503); each app's
queue holds --client-queue MiB (the oldest messages are dropped past it, counted and said), and
an app that takes nothing for --stall-timeout s is disconnected.  Image topics (sensor_msgs
Image and CompressedImage, for the Image panel) are forwarded at most --image-rate frames/s
each.  The arena is drawn in /scene from --arena FILE, else from the stack's arena_file
parameter (exact polygons and circles), else from the planner's /map (its occupied cells); /map
itself is forwarded too, which the 3D panel draws as an occupancy grid.  As foxglove_bridge,
it also offers the stack's services (the Service Call panel), its nodes' parameters
(/node.param: get, set, subscribe), the connection graph, and sim time from /clock.  Needs the
foxglove extra: pip install microdubins_ros[foxglove].
"""
from __future__ import annotations

import argparse
import ipaddress
import sys
import threading
from typing import Any

from .tool_args import UsageError, add_namespace_argument, finite_float, positive_float, ros_env

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"
#: As ``view.server``'s defaults (not imported from there: that module needs foxglove).
MAX_CLIENTS = 8
CLIENT_QUEUE_MIB = 8.0
STALL_TIMEOUT = 10.0
IMAGE_RATE = 10.0
MISSING_EXTRA = "install the foxglove extra: pip install microdubins_ros[foxglove]"


def port_number(text: str) -> int:
    """argparse type of --port: 0 (any free port) to 65535."""
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise UsageError(f"must be from 0 to 65535: {text!r}")
    return value


def client_count(text: str) -> int:
    """argparse type of --max-clients: a whole number from 1 to 1000."""
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"not a whole number: {text!r}") from None
    if not 1 <= value <= 1000:
        raise UsageError(f"must be from 1 to 1000: {text!r}")
    return value


def host_address(text: str) -> str:
    """argparse type of --host: an IP address or 'localhost' (no name is looked up)."""
    if text == "localhost":
        return text
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise UsageError(f"not an IP address: {text!r} (e.g. 127.0.0.1, or 0.0.0.0 for every interface)") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=port_number, default=DEFAULT_PORT,
                        help=f"TCP port to listen on (default {DEFAULT_PORT}; 0 = any free port)")
    parser.add_argument("--host", type=host_address, default=DEFAULT_HOST,
                        help=f"address to bind (default {DEFAULT_HOST}: this machine only); another "
                             "address lets other machines connect (a warning is printed)")
    parser.add_argument("--max-clients", type=client_count, default=MAX_CLIENTS,
                        help=f"apps connected at once (default {MAX_CLIENTS}); one more gets HTTP 503")
    parser.add_argument("--client-queue", type=positive_float, default=CLIENT_QUEUE_MIB, metavar="MIB",
                        help=f"messages waiting for one app [MiB] (default {CLIENT_QUEUE_MIB:g}); past it "
                             "the oldest are dropped, counted and said")
    parser.add_argument("--stall-timeout", type=positive_float, default=STALL_TIMEOUT, metavar="S",
                        help=f"disconnect an app that took nothing for S seconds while messages waited "
                             f"(default {STALL_TIMEOUT:g})")
    parser.add_argument("--image-rate", type=image_rate, default=IMAGE_RATE, metavar="HZ",
                        help=f"frames per second forwarded per image topic at most (default {IMAGE_RATE:g}; "
                             "0 = every frame): a 30-200 Hz camera would saturate a browser")
    add_namespace_argument(parser)
    parser.add_argument("--arena", type=arena_file, default=None, metavar="FILE",
                        help="arena YAML (obstacles, map) drawn in /scene; default: the stack's arena_file "
                             "parameter, else the planner's /map")


def arena_file(text: str) -> Any:
    """argparse type of --arena: the arena read now (a bad file: one line, exit 2)."""
    from ..core.arena import ArenaError, read_arena
    try:
        return text, read_arena(text)
    except ArenaError as exc:
        raise UsageError(str(exc)) from None


def image_rate(text: str) -> float:
    """argparse type of --image-rate: 0 (every frame) to 1000 Hz."""
    value = finite_float(text)
    if not 0.0 <= value <= 1000.0:
        raise UsageError(f"must be from 0 to 1000 Hz: {text!r}")
    return value


def is_loopback(host: str) -> bool:
    """True for 'localhost' and loopback addresses."""
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def url(host: str, port: int) -> str:
    """The address to open in the app (localhost for a loopback bind)."""
    shown = "localhost" if is_loopback(host) else (f"[{host}]" if ":" in host else host)
    return f"ws://{shown}:{port}"


def start(host: str, port: int, out: Any = None, **limits: Any) -> Any:
    """A started ``view.server.ViewServer`` (``limits``: its max_clients, client_queue_mib,
    stall_timeout, image_rate, namespace); ValueError (exit 2) without the foxglove extra, RuntimeError when the port
    cannot be bound.  A non-loopback ``host`` prints a warning."""
    try:
        import foxglove  # noqa: F401
    except ImportError:
        raise ValueError(MISSING_EXTRA) from None
    ros_env()
    from ..view.server import ViewServer
    if not is_loopback(host):
        print(f"microdubins view: warning: listening on {host}: anyone who reaches this machine can "
              "watch the stack and send goals", file=sys.stderr)
    try:
        return ViewServer(host, port, out, **limits)
    except (OSError, RuntimeError) as exc:
        raise RuntimeError(f"cannot listen on {host}:{port}: {exc}") from None
    except Exception as exc:   # foxglove-sdk reports a busy port as its own error type
        if type(exc).__module__.startswith("foxglove"):
            raise RuntimeError(f"cannot listen on {host}:{port}: {exc}") from None
        raise


def wait_for_interrupt(stop: threading.Event | None = None) -> None:
    """Block until Ctrl-C (KeyboardInterrupt, caught here) or until ``stop`` is set."""
    stop = stop or threading.Event()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass


def run(args: argparse.Namespace) -> int:
    try:
        view = start(args.host, args.port, max_clients=args.max_clients,
                     client_queue_mib=args.client_queue, stall_timeout=args.stall_timeout,
                     image_rate=args.image_rate, namespace=args.namespace,
                     **({"arena": args.arena[1], "arena_source": args.arena[0]} if args.arena else {}))
    except RuntimeError as exc:
        print(f"microdubins view: {exc}", file=sys.stderr)
        return 1
    try:
        print(f"microdubins view: {url(args.host, view.port)} (Foxglove or Lichtblick: Open connection → "
              "Foxglove WebSocket); Ctrl-C stops", flush=True)
        wait_for_interrupt()
    finally:
        view.close()
    return 0

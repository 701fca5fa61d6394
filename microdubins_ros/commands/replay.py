"""Replay a bag: republish the recorded CDR bytes with their original timing and QoS.

Plays bags written by this stack and MCAP bags written by rosbag2 (a folder or a bare
.mcap). Each topic is re-offered with its recorded QoS (rosbag2's player rule), so latched
(transient_local) topics stay latched.

Matching: before the first message the player gives DDS discovery --discovery-wait seconds
(default 3 s: on loopback Fast DDS sometimes needs up to ~2.5 s to discover a participant
that started earlier), then waits until every subscriber that the ROS graph shows on a
replayed topic has matched its publisher, plus 0.5 s for the subscriber's side to match
(at most --match-timeout s); so a subscriber that is already listening receives every
message. --wait-for-subscribers [TOPIC ...] instead waits (up to --wait-timeout)
until those topics (all if none named) have a matched subscriber, then starts at once.
Reliable topics are flushed (wait for acknowledgements) before exit.

Commands: while a simulator or field driver is live (a node named ``simulator``, or any
subscriber to /field), /field and the goal topics (/goal_pose, /clicked_point,
/move_base_simple/goal, /<name>/goal) are not replayed, so a bag cannot drive the live
robots; one line on stderr names them. --allow-commands replays them anyway (as rosbag2 does).
The graph is checked once, after discovery (at least --discovery-wait s after start-up).

Control while playing, like ``ros2 bag play``: the player node (``player``) serves ~/pause,
~/resume, ~/toggle_paused (std_srvs/Empty), ~/is_paused (std_srvs/Trigger, success = paused),
~/play_next (std_srvs/Trigger) and ~/set_rate (rcl_interfaces/SetParameters with a double
``rate``; the node's ``rate`` parameter is the same). When stdin is a terminal: SPACE
pauses/resumes, CURSOR_UP/CURSOR_DOWN change the rate by 0.1, CURSOR_RIGHT plays the next
message while paused (--disable-keyboard-controls turns the keys off).
"""
from __future__ import annotations

import argparse
import math
import re
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.playback import PlaybackClock, PlaybackControl, play
from microdubins_ros.bag.qos import playback_profile
from microdubins_ros.bag.qos_overrides import load_qos_overrides
from microdubins_ros.bag.reader import BagReader, RawMessage
from microdubins_ros.bag.selection import TopicSelection, normalize
from microdubins_ros.core.units import NS_PER_S

from .keys import terminal_keys
from .tool_args import MAX_SECONDS, count, positive_float, seconds

CLOCK_TOPIC = "/clock"
#: After our side matched, the subscriber's side may still be matching (a message sent then is
#: lost); 0.25 s lost the first message a few times in loaded test runs.
SETTLE_S = 0.5
READ_AHEAD_MESSAGES = 20_000      # read-ahead buffer bounds (whichever is reached first)
READ_AHEAD_BYTES = 64 << 20
#: Topics that command the robots (``/<name>/goal`` as well): skipped while a driver is live.
COMMAND_TOPICS = ("/field", "/goal_pose", "/clicked_point", "/move_base_simple/goal")
LIVE_NODE = "simulator"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags named as in ``ros2 bag play``."""
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument("-s", "--storage", default="mcap", choices=["mcap"],
                        help="storage plugin of the bag (only mcap, the default)")
    parser.add_argument("-r", "--rate", type=positive_float, default=1.0, help="playback rate (> 0)")
    parser.add_argument("-l", "--loop", action="store_true", help="play again and again")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="replay only these topics")
    parser.add_argument("--start-offset", type=seconds, default=0.0, metavar="S",
                        help="skip the first S seconds of the bag")
    parser.add_argument("--clock", nargs="?", type=positive_float, const=40.0, default=None,
                        metavar="HZ", help="publish /clock from bag time at HZ (default 40); "
                        "the bag's own /clock is not replayed")
    parser.add_argument("-d", "--delay", type=seconds, default=0.0, metavar="S",
                        help="sleep S seconds after matching, before the first message")
    parser.add_argument("--wait-for-subscribers", nargs="*", default=None, metavar="TOPIC",
                        help="wait until these topics (all replayed if none given) have a "
                             "subscriber")
    parser.add_argument("--wait-timeout", type=seconds, default=30.0, metavar="S",
                        help="give up waiting for subscribers after S s (exit 2)")
    parser.add_argument("--match-timeout", type=seconds, default=3.0, metavar="S",
                        help="longest wait for known subscribers to match (default 3 s)")
    parser.add_argument("--realtime-priority", type=count, default=0, metavar="P",
                        help="run the publishing loop under SCHED_FIFO priority P (1-99; needs "
                             "CAP_SYS_NICE): other processes then cannot delay it (default 0: "
                             "off)")
    parser.add_argument("--discovery-wait", type=seconds, default=3.0, metavar="S",
                        help="time given to DDS discovery before the first message "
                             "(default 3 s; skipped with --wait-for-subscribers unless the "
                             "graph is checked for a live driver)")
    parser.add_argument("-p", "--start-paused", action="store_true",
                        help="start paused (~/resume, ~/toggle_paused or SPACE plays)")
    parser.add_argument("--services", nargs="+", default=[], metavar="SERVICE",
                        help="replay these services' event topics (<service>/_service_event)")
    parser.add_argument("-e", "--regex", default="",
                        help="replay only topics and services matching this regex")
    parser.add_argument("-x", "--exclude-regex", default="",
                        help="do not replay topics and services matching this regex")
    parser.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC",
                        help="do not replay these topics")
    parser.add_argument("--exclude-services", nargs="+", default=[], metavar="SERVICE",
                        help="do not replay these services' events")
    parser.add_argument("-m", "--remap", nargs="+", default=[], metavar="OLD:=NEW",
                        help="publish topic OLD as NEW")
    parser.add_argument("--qos-profile-overrides-path", default="", metavar="FILE",
                        help="YAML of topic: QoS profile, offered instead of the recorded one")
    parser.add_argument("--playback-duration", type=float, default=-1.0, metavar="S",
                        help="play only S seconds of bag time from the start (offset); "
                             "negative: no limit (default)")
    until = parser.add_mutually_exclusive_group()
    until.add_argument("--playback-until-sec", type=float, default=-1.0, metavar="T",
                       help="stop at bag time T (seconds since the epoch); negative: off")
    until.add_argument("--playback-until-nsec", type=int, default=-1, metavar="T",
                       help="stop at bag time T (nanoseconds since the epoch); negative: off")
    parser.add_argument("--disable-keyboard-controls", action="store_true",
                        help="no keyboard controls even when stdin is a terminal")
    parser.add_argument("--allow-commands", action="store_true",
                        help="replay /field and the goal topics even while a simulator or field "
                             "driver is live (by default they are skipped then)")


@dataclass
class _Out:
    publisher: Any
    reliable: bool


def _validate(args: argparse.Namespace) -> None:
    """What the argument types leave: bounds that keep bag and wall times finite."""
    if args.rate < 1 / MAX_SECONDS:
        raise ValueError(f"--rate must be at least {1 / MAX_SECONDS:g}")
    if args.clock is not None and args.clock < 1 / MAX_SECONDS:
        raise ValueError(f"--clock rate must be at least {1 / MAX_SECONDS:g} Hz")
    if args.realtime_priority > 99:
        raise ValueError("--realtime-priority must be 0..99")
    if not math.isfinite(args.playback_duration) or args.playback_duration > MAX_SECONDS:
        raise ValueError(f"--playback-duration must be finite and at most {MAX_SECONDS:g} s")
    if not math.isfinite(args.playback_until_sec):
        raise ValueError("--playback-until-sec must be finite")
    args.remap_rules = {}
    for rule in args.remap:
        old, sep, new = rule.partition(":=")
        if not sep or not old.strip() or not new.strip() or ":=" in new:
            raise ValueError(f"--remap '{rule}' is not OLD:=NEW")
        args.remap_rules[normalize(old)] = normalize(new)
    args.qos_overrides = load_qos_overrides(args.qos_profile_overrides_path) \
        if args.qos_profile_overrides_path else {}


def _end_ns(start_ns: int, args: argparse.Namespace) -> int | None:
    """Last bag time played (None: the end), as rosbag2's player combines them: the later of
    start + --playback-duration and --playback-until-*; a duration of 0 plays nothing."""
    duration = args.playback_duration
    until = int(args.playback_until_sec * NS_PER_S) if args.playback_until_sec >= 0 \
        else args.playback_until_nsec if args.playback_until_nsec >= 0 else -1
    if duration < 0 and until < 0:
        return None
    from_duration = -1 if duration < 0 else start_ns + int(duration * NS_PER_S)
    if duration == 0:
        from_duration = 0
    end = max(from_duration, until)
    return -1 if end == 0 else end     # -1: before every message


def run(args: argparse.Namespace) -> int:
    """Open the bag (errors exit 2 before ROS starts), then play it."""
    _validate(args)
    bag = BagReader(args.bag)
    try:
        return _play(bag, args)
    finally:
        bag.close()


def _absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def _topics_to_play(bag: BagReader, args: argparse.Namespace) -> list[str]:
    """Bag topic names to replay. Old rosbag2 bags may store relative names (``chatter``);
    ``--topics`` matches them with or without the leading slash."""
    if args.topics is None:
        names = list(bag.topics)
    else:
        by_absolute = {_absolute(t): t for t in bag.topics}
        names = []
        for wanted in args.topics:
            if wanted in bag.topics:
                names.append(wanted)
            elif _absolute(wanted) in by_absolute:
                names.append(by_absolute[_absolute(wanted)])
            else:
                raise BagError(f"topic not in bag: {_absolute(wanted)}")
    filtered = bool(args.topics is not None or args.services or args.regex)
    selection = TopicSelection(topics=[_absolute(t) for t in names] if args.topics is not None
                               else [], regex=args.regex, exclude_regex=args.exclude_regex,
                               exclude_topics=args.exclude_topics, all=not filtered,
                               include_hidden=True, services=args.services,
                               all_services=not filtered,
                               exclude_services=args.exclude_services)
    names = [t for t in names if selection.wants(_absolute(t))]
    if args.clock is not None:
        names = [t for t in names if _absolute(t) != CLOCK_TOPIC]
    return names


def _play(bag: BagReader, args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from microdubins_ros.nodes.recorder import message_class, qos_to_rclpy

    names = _topics_to_play(bag, args)
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("player")
    started = time.monotonic()
    spinner: Any = None
    try:
        outs: dict[str, _Out] = {}
        for name in names:
            topic = bag.topics[name]
            try:
                cls = message_class(topic.type)
            except (ImportError, AttributeError):
                print(f"replay: skipping {name}: type {topic.type} not installed",
                      file=sys.stderr)
                continue
            qos = args.qos_overrides.get(_absolute(name)) \
                or playback_profile(topic.offered_qos_profiles)
            published_as = args.remap_rules.get(_absolute(name), name)
            outs[name] = _Out(node.create_publisher(cls, published_as, qos_to_rclpy(qos)),
                              qos.reliability == "reliable")
        clock_pub = None
        if args.clock is not None:
            clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(
                depth=1, history=HistoryPolicy.KEEP_LAST,
                reliability=ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.VOLATILE))
        start_ns = bag.start_ns + int(args.start_offset * NS_PER_S)
        clock = PlaybackClock(origin_ns=start_ns, rate=args.rate)
        control = PlaybackControl(clock, paused=args.start_paused,
                                  on_change=lambda text: print(f"replay: {text}", file=sys.stderr))
        spinner, set_rate = _serve_controls(node, control)   # served from now on, as rosbag2's
        if args.wait_for_subscribers is not None:
            _wait_for_subscribers(node, outs, args.wait_for_subscribers, args.wait_timeout)
        _wait_for_matching(node, outs, args.match_timeout,
                           0.0 if args.wait_for_subscribers is not None else args.discovery_wait)
        if not args.allow_commands:
            _skip_commands(node, outs, started + args.discovery_wait)
        if args.delay:
            time.sleep(args.delay)
        with _keyboard(control, set_rate, not args.disable_keyboard_controls):
            played = _loop(bag, outs, clock_pub, args, control)
        for out in outs.values():
            if out.reliable:
                out.publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
        if clock_pub is not None:
            time.sleep(0.05)
        print(f"replay: published {played} messages on {len(outs)} topics", file=sys.stderr)
        return 0
    finally:
        if spinner is not None:      # stop serving before the node goes
            spinner.shutdown(timeout_sec=2.0)
            spinner.thread.join(5.0)
        node.destroy_node()
        rclpy.try_shutdown()


def _serve_controls(node: Any, control: PlaybackControl) -> Any:
    """The player's control services (and its ``rate`` parameter), served by an executor in
    a daemon thread; returns the executor (shut it down at the end) and ``set_rate(r) -> bool``
    (through the parameter, so it always shows the rate)."""
    from rcl_interfaces.msg import ParameterType, SetParametersResult
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from microdubins_ros.nodes.control import add_pause_services

    add_pause_services(node, lambda paused: (control.pause if paused else control.resume)(),
                       lambda: control.paused, "play",
                       lambda paused: f"{'paused' if paused else 'playing'}, "
                                      f"{control.played} messages published")

    def rate_result(value: Any) -> Any:
        ok = isinstance(value, float) and control.set_rate(value)
        return SetParametersResult(successful=ok, reason="" if ok else "rate must be a double "
                                   "in (0, 1e6]")

    node.declare_parameter("rate", float(control.rate))
    node.add_on_set_parameters_callback(
        lambda params: next((rate_result(p.value) for p in params if p.name == "rate"),
                            SetParametersResult(successful=True)))

    def set_rate(request: Any, response: Any) -> Any:
        results = []
        for p in request.parameters:
            if p.name != "rate" or p.value.type != ParameterType.PARAMETER_DOUBLE:
                results.append(SetParametersResult(successful=False, reason="give one double "
                                                   "parameter named rate"))
                continue
            results.append(apply_rate(p.value.double_value))
        response.results = results or [SetParametersResult(successful=False,
                                                           reason="no rate given")]
        return response

    def play_next(request: Any, response: Any) -> Any:
        response.success = control.play_next()
        response.message = "played the next message" if response.success else \
            ("not paused" if not control.paused else "no message left")
        return response

    def apply_rate(rate: float) -> Any:
        return node.set_parameters([Parameter("rate", Parameter.Type.DOUBLE, float(rate))])[0]

    node.create_service(SetParameters, "~/set_rate", set_rate)
    node.create_service(Trigger, "~/play_next", play_next)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    executor.thread = threading.Thread(target=_spin, args=(executor,), name="player-services",
                                       daemon=True)
    executor.thread.start()
    return executor, lambda rate: apply_rate(rate).successful


def _spin(executor: Any) -> None:
    try:
        executor.spin()
    except Exception:  # noqa: BLE001 - shutdown while spinning
        pass


#: Key sequences (as a terminal sends them) -> control.
KEYS = {b" ": "toggle", b"\x1b[A": "up", b"\x1bOA": "up", b"\x1b[B": "down",
        b"\x1bOB": "down", b"\x1b[C": "next", b"\x1bOC": "next"}


def handle_keys(data: bytes, control: PlaybackControl,
                set_rate: Any = None) -> bytes:
    """Act on the complete key sequences in ``data``; the incomplete rest (to prepend to the
    next read). ``set_rate`` (default ``control.set_rate``) changes the rate."""
    set_rate = set_rate or control.set_rate
    while data:
        for seq, action in KEYS.items():
            if data.startswith(seq):
                data = data[len(seq):]
                if action == "toggle":
                    control.toggle_paused()
                elif action == "up":
                    set_rate(round(control.rate + 0.1, 6))
                elif action == "down":
                    set_rate(round(control.rate - 0.1, 6))
                elif control.paused:
                    threading.Thread(target=control.play_next, daemon=True).start()
                else:
                    print("replay: Called play next, but not in paused state.", file=sys.stderr)
                break
        else:
            if data.startswith(b"\x1b") and len(data) < 3 and any(
                    s.startswith(data) for s in KEYS):
                return data            # the rest of an arrow key is still to come
            data = data[1:]            # any other key: ignored
    return b""


@contextmanager
def _keyboard(control: PlaybackControl, set_rate: Any, enabled: bool) -> Any:
    """Keyboard controls while the block runs, when stdin is a terminal in the foreground
    (:func:`~microdubins_ros.commands.keys.terminal_keys`)."""
    with terminal_keys(lambda data: handle_keys(data, control, set_rate),
                       "replay: Press SPACE for Pause/Resume, CURSOR_RIGHT for Play Next "
                       "Message, CURSOR_UP for Increase Rate 10%, CURSOR_DOWN for Decrease "
                       "Rate 10%", enabled):
        yield


def _is_command(topic: str) -> bool:
    """True for /field and the goal topics (``COMMAND_TOPICS`` and ``/<name>/goal``)."""
    name = _absolute(topic)
    return name in COMMAND_TOPICS or re.fullmatch(r"/[^/]+/goal", name) is not None


def _live_driver(node: Any) -> str | None:
    """Who drives live robots on the graph (a node named ``simulator``, a /field subscriber), or None."""
    for name, namespace in node.get_node_names_and_namespaces():
        if name == LIVE_NODE:
            return f"node {namespace.rstrip('/')}/{name} is running"
    for info in node.get_subscriptions_info_by_topic("/field"):
        return f"{info.node_namespace.rstrip('/')}/{info.node_name} subscribes to /field"
    return None


def _skip_commands(node: Any, outs: dict[str, _Out], discovered_at: float) -> None:
    """Drop the command topics from ``outs`` (one line on stderr) if a driver is live by
    ``discovered_at`` (monotonic time)."""
    commands = [t for t, o in outs.items() if _is_command(o.publisher.topic_name)]
    if not commands:
        return
    time.sleep(max(0.0, discovered_at - time.monotonic()))
    live = _live_driver(node)
    if live is None:
        return
    for topic in commands:
        node.destroy_publisher(outs.pop(topic).publisher)
    print(f"replay: not replaying {', '.join(_absolute(t) for t in commands)}: {live} (a live "
          "simulator or field driver); --allow-commands replays them", file=sys.stderr)


def _wait_for_subscribers(node: Any, outs: dict[str, _Out], topics: list[str],
                          timeout: float) -> None:
    by_absolute = {_absolute(t): t for t in outs}
    unknown = [_absolute(t) for t in topics if _absolute(t) not in by_absolute]
    if unknown:
        raise BagError(f"--wait-for-subscribers: {unknown[0]} is not replayed")
    wanted = [by_absolute[_absolute(t)] for t in topics] or list(outs)
    deadline = time.monotonic() + timeout
    while True:
        waiting = [t for t in wanted if outs[t].publisher.get_subscription_count() == 0]
        if not waiting:
            return
        if time.monotonic() > deadline:
            raise BagError(f"no subscriber on {waiting[0]} after {timeout:g} s")
        time.sleep(0.02)


def _wait_for_matching(node: Any, outs: dict[str, _Out], timeout: float,
                       discovery: float) -> None:
    """Give discovery ``discovery`` s, then wait until every subscriber the graph shows has
    matched our publisher (at most ``timeout`` s in all), then let the other side settle."""
    start = time.monotonic()
    while True:
        elapsed = time.monotonic() - start
        pending = [t for t, o in outs.items()      # the published (maybe remapped) name
                   if o.publisher.get_subscription_count() < node.count_subscribers(o.publisher.topic_name)]
        if (not pending and elapsed >= discovery) or elapsed >= max(timeout, discovery):
            break
        time.sleep(0.02)
    if any(o.publisher.get_subscription_count() for o in outs.values()):
        time.sleep(SETTLE_S)


def _loop(bag: BagReader, outs: dict[str, _Out], clock_pub: Any,
          args: argparse.Namespace, control: PlaybackControl) -> int:
    """Publish every message at its due time (:func:`~microdubins_ros.bag.playback.play`:
    a read-ahead thread reads and parses the bag; this thread only sleeps and publishes)."""
    from rosgraph_msgs.msg import Clock
    clock = control.clock
    start_ns = clock.origin_ns
    end_ns = _end_ns(start_ns, args)
    period_ns = int(NS_PER_S / args.clock) if args.clock else 0
    next_tick = [0]
    publishers = {name: out.publisher.publish for name, out in outs.items()}
    topics = list(outs)

    def tick() -> None:
        if clock.now_ns() < next_tick[0]:
            return
        ns = control.bag_time_ns()
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, NS_PER_S)
        clock_pub.publish(msg)
        next_tick[0] = clock.now_ns() + period_ns

    def restart() -> None:
        next_tick[0] = 0

    def publish(message: RawMessage) -> None:
        publishers[message.topic](message.data)

    def messages() -> Any:
        for message in bag.messages(topics=topics, start_ns=start_ns):
            if end_ns is not None and message.log_time_ns > end_ns:
                return
            yield message

    return play(messages, publish,
                lambda m: m.log_time_ns, clock, loop=args.loop,
                between=tick if clock_pub is not None else None, on_pass=restart,
                max_items=READ_AHEAD_MESSAGES, max_bytes=READ_AHEAD_BYTES,
                size=lambda m: len(m.data), realtime_priority=args.realtime_priority,
                warn=lambda text: print(f"replay: warning: {text}", file=sys.stderr),
                control=control)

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
until those topics (all if none named) have a matched subscriber, then 0.5 s more.
Reliable topics are flushed (wait for acknowledgements) before exit.

Commands: while a stack is live (a node named as one of the stack's or the camera detector,
or a node that applies /field: it subscribes to /field and publishes /field/applied; a plain
/field listener such as ``microdubins echo /field`` does not count), the topics that command
the robots or feed the planner (``core/stack_inputs.py``:
/field, goals of every kind, poses, detections, /clock, q/m estimates, service events of
/cancel, /reset, ...), and those a live stack node publishes (a live detector's
/camera/detections; not its images, which are replayed into it), are not replayed, so a bag
cannot drive the live robots; one line on
stderr names them. --allow-commands replays them anyway (as rosbag2 does). The graph is
checked after discovery (at least --discovery-wait s after start-up) and again right before
the first such message would be published (then at most every 0.2 s).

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
import sys
import threading
import time
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.playback import PlaybackControl
from microdubins_ros.bag.qos_overrides import load_qos_overrides
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.selection import TopicSelection, absolute, normalize
from microdubins_ros.core.names import resolve, stack_namespace, strip
from microdubins_ros.core.units import NS_PER_S

from .keys import terminal_keys
from .tool_args import (
    MAX_SECONDS,
    add_namespace_argument,
    add_selection_arguments,
    count,
    node_args,
    positive_float,
    ros_env,
    seconds,
)

if TYPE_CHECKING:
    from microdubins_ros.nodes.player import Player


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
    add_selection_arguments(parser, "replay")
    add_namespace_argument(parser)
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
                        help="replay the topics that command or feed a stack (/field, goals, "
                             "poses, detections, /clock, q/m estimates, service events of "
                             "/cancel, /reset, ...) even while a stack is live (by default "
                             "they are not published then)")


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


def _topics_to_play(bag: BagReader, args: argparse.Namespace) -> list[str]:
    """Bag topic names to replay. Old rosbag2 bags may store relative names (``chatter``);
    ``--topics`` matches them with or without the leading slash."""
    from microdubins_ros.nodes.player import CLOCK_TOPIC

    if args.topics is None:
        names = list(bag.topics)
    else:
        by_absolute = {absolute(t): t for t in bag.topics}
        names = []
        for wanted in args.topics:
            if wanted in bag.topics:
                names.append(wanted)
            elif absolute(wanted) in by_absolute:
                names.append(by_absolute[absolute(wanted)])
            else:
                raise BagError(f"topic not in bag: {absolute(wanted)}")
    filtered = bool(args.topics is not None or args.services or args.regex)
    selection = TopicSelection(topics=[absolute(t) for t in names] if args.topics is not None
                               else [], regex=args.regex, exclude_regex=args.exclude_regex,
                               exclude_topics=args.exclude_topics, all=not filtered,
                               include_hidden=True, services=args.services,
                               all_services=not filtered,
                               exclude_services=args.exclude_services)
    names = [t for t in names if selection.wants(absolute(t))]
    if args.clock is not None:
        names = [t for t in names if absolute(t) != CLOCK_TOPIC]
    return names


def namespaced(topics: list[str], remap: dict[str, str], namespace: str, recorded_in: str) -> dict[str, str]:
    """``--remap`` rules (absolute bag name -> published) for a replay into ``namespace``:
    each topic (remapped first) goes to ``namespace/<its name at the root>``, a bag recorded in
    a namespace (``recorded_in``, e.g. ``/lab1``) having that namespace replaced; the rules
    as they are without ``--namespace``."""
    if not namespace:
        return remap
    out = {}
    for topic in topics:
        name = remap.get(absolute(topic), absolute(topic))
        out[absolute(topic)] = resolve(strip(name, recorded_in) or name, namespace)
    return out


def _say(text: str) -> None:
    """One line for the user on stderr."""
    print(f"replay: {text}", file=sys.stderr)


def _play(bag: BagReader, args: argparse.Namespace) -> int:
    """Run the player node (``nodes/player.py``) with the playback in the foreground."""
    ros_env()
    from rclpy.parameter import Parameter

    from microdubins_ros.nodes.player import Playback, Player
    from microdubins_ros.nodes.runner import run_node

    start_ns = bag.start_ns + int(args.start_offset * NS_PER_S)
    topics = _topics_to_play(bag, args)
    remap = namespaced(topics, args.remap_rules, args.namespace, stack_namespace(bag.topics))
    playback = Playback(topics=topics, remap=remap,
                        qos_overrides=args.qos_overrides, clock_hz=args.clock, start_ns=start_ns,
                        end_ns=_end_ns(start_ns, args), loop=args.loop,
                        start_paused=args.start_paused, realtime_priority=args.realtime_priority)
    rate = [Parameter("rate", Parameter.Type.DOUBLE, float(args.rate))]
    # Without --namespace the player stands in the bag's own namespace (a /lab1 bag's /lab1/field
    # goes to /lab1's rig), so that its guard looks for that rig's simulator or field driver.
    player_ns = args.namespace or stack_namespace(bag.topics)
    return run_node(lambda: Player(bag, playback, _say, rate), node_args(player_ns),
                    foreground=lambda player: _session(player, args))


def _session(player: Player, args: argparse.Namespace) -> int:
    """The replay once the player is up (its controls served from now on, as rosbag2's): wait
    for subscribers and matching, skip the stack's inputs if a stack is live, play (checking
    again before the first input), flush; the exit status."""
    if args.wait_for_subscribers is not None:
        player.wait_for_subscribers(args.wait_for_subscribers, args.wait_timeout)
    player.wait_for_matching(args.match_timeout,
                             0.0 if args.wait_for_subscribers is not None else args.discovery_wait)
    if not args.allow_commands:
        player.skip_commands(player.started + args.discovery_wait)
    if args.delay:
        time.sleep(args.delay)
    with _keyboard(player.control, player.set_rate, not args.disable_keyboard_controls):
        played = player.play()
    player.flush()
    _say(f"published {played} messages on {len(player.outs)} topics")
    return 0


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

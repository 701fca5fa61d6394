"""Player node: a bag's recorded CDR bytes republished with their original timing and QoS.

``microdubins replay`` (``commands/replay.py``: the flags, the bag, the topics) starts it through
:func:`~microdubins_ros.nodes.runner.run_node`: the executor serves the controls on a thread of
its own (~/pause, ~/resume, ~/toggle_paused, ~/is_paused from ``nodes/control``, ~/play_next,
~/set_rate and the ``rate`` parameter, ~/burst, ~/seek, ~/play, ~/stop, ~/get_rate) while the
command's foreground waits for matching and plays (:meth:`Player.play`).  Lines for the user go
to ``say`` (the command prints them).

rosbag2's ``rosbag2_interfaces`` are not on PyPI: a service that takes values uses
``rcl_interfaces/srv/SetParameters`` with parameters named after rosbag2's request fields
(``num_messages``, ``time``, ``start_offset``, ...), ``~/get_rate`` answers as
``rcl_interfaces/srv/GetParameters``, ``~/stop`` is ``std_srvs/srv/Empty``.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Empty, Trigger

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.playback import PlaybackClock, PlaybackControl, play
from microdubins_ros.bag.qos import QosProfile, playback_profile
from microdubins_ros.bag.reader import BagReader, RawMessage
from microdubins_ros.bag.selection import absolute
from microdubins_ros.core import stack_inputs
from microdubins_ros.core.stack_inputs import INFRASTRUCTURE_TOPICS, LIVE_NODES, STACK_NODES, is_stack_input
from microdubins_ros.core.units import NS_PER_S
from microdubins_ros.nodes import qos as stack_qos
from microdubins_ros.nodes.control import add_pause_services
from microdubins_ros.nodes.messages import message_class
from microdubins_ros.nodes.parameters import declare_parameters, param

NODE_NAME = "player"
CLOCK_TOPIC = "/clock"
#: After our side matched, the subscriber's side may still be matching (a message sent then is
#: lost); 0.25 s lost the first message a few times in loaded test runs.
SETTLE_S = 0.5
READ_AHEAD_MESSAGES = 20_000      # read-ahead buffer bounds (whichever is reached first)
READ_AHEAD_BYTES = 64 << 20
#: While playing, the graph is checked again for a live stack before an input message is
#: published, at most this often (the first one always), so a stack that starts late is kept safe.
RECHECK_S = 0.2


@dataclass(frozen=True)
class PlayerParameters:
    """The player's ROS parameter (the rest of ``ros2 bag play``'s options are :class:`Playback`)."""

    rate: float = param(1.0, "playback rate, in (0, 1e6]; ~/set_rate sets it too", live=True)


@dataclass(frozen=True)
class Playback:
    """What the player plays and how: bag topic names, their published names and QoS, the time span."""

    topics: Sequence[str]
    remap: Mapping[str, str] = field(default_factory=dict)                # absolute bag name -> published
    qos_overrides: Mapping[str, QosProfile] = field(default_factory=dict)  # absolute bag name -> offered
    clock_hz: float | None = None       # publish /clock from bag time at this rate (None: no /clock)
    start_ns: int = 0                   # bag time of the start
    end_ns: int | None = None           # last bag time played (None: the end; -1: before every message)
    loop: bool = False
    start_paused: bool = False
    realtime_priority: int = 0          # SCHED_FIFO priority of the publishing loop (0: off)


@dataclass
class _Out:
    publisher: Any
    reliable: bool


def _request_values(request: Any) -> dict[str, Any]:
    """A SetParameters request as {name: value} (integers, doubles, bools, strings)."""
    out: dict[str, Any] = {}
    for p in request.parameters:
        v = p.value
        out[p.name] = {ParameterType.PARAMETER_INTEGER: v.integer_value,
                       ParameterType.PARAMETER_DOUBLE: v.double_value,
                       ParameterType.PARAMETER_BOOL: v.bool_value,
                       ParameterType.PARAMETER_STRING: v.string_value}.get(v.type)
    return out


def _answer(response: Any, ok: bool, reason: str) -> Any:
    response.results = [SetParametersResult(successful=ok, reason=reason)]
    return response


def _real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _time_ns(value: Any) -> int | None:
    """A bag time given as integer ns or double s (>= 0), or None."""
    if not _real(value) or value < 0:
        return None
    return int(value) if isinstance(value, int) else int(round(value * NS_PER_S))


def is_command(topic: str, namespace: str = "") -> bool:
    """True for a topic that commands or feeds the stack (in ``namespace``:
    :func:`~microdubins_ros.core.stack_inputs.is_stack_input`)."""
    return is_stack_input(absolute(topic), namespace)


class Player(Node):
    """Re-offers each bag topic with its recorded QoS and publishes its raw messages on time."""

    def __init__(self, bag: BagReader, playback: Playback, say: Callable[[str], None],
                 parameter_overrides: Sequence[Parameter] = ()) -> None:
        super().__init__(NODE_NAME, parameter_overrides=list(parameter_overrides))
        self.started = time.monotonic()
        self.bag, self.playback, self.say = bag, playback, say
        self.outs: dict[str, _Out] = {}
        for name in playback.topics:
            topic = bag.topics[name]
            try:
                cls = message_class(topic.type)
            except ImportError as exc:      # not an installed ROS interface: nothing imported
                say(f"skipping {name}: {exc}")
                continue
            qos = playback.qos_overrides.get(absolute(name)) or playback_profile(topic.offered_qos_profiles)
            published_as = playback.remap.get(absolute(name), name)
            self.outs[name] = _Out(self.create_publisher(cls, published_as, stack_qos.qos_to_rclpy(qos)),
                                   qos.reliability == "reliable")
        self.clock_pub = None if playback.clock_hz is None \
            else self.create_publisher(Clock, CLOCK_TOPIC, stack_qos.CLOCK)
        rate = declare_parameters(self, PlayerParameters).rate
        self.control = PlaybackControl(PlaybackClock(origin_ns=playback.start_ns, rate=rate),
                                       paused=playback.start_paused, on_change=say)
        self.guarded = False               # the stack's inputs are checked for a live stack
        self.blocked = False               # a live stack was found: they are not replayed
        self.withheld = 0                  # input messages not published since
        self._checked_at = -float("inf")
        self._add_controls()

    # ---- controls (executor thread) ---------------------------------------------------------
    def _add_controls(self) -> None:
        """~/pause, ~/resume, ~/toggle_paused, ~/is_paused, ~/play_next, ~/set_rate; the ``rate``
        parameter checked and applied on every set."""
        control = self.control
        add_pause_services(self, lambda paused: (control.pause if paused else control.resume)(),
                           lambda: control.paused, "play",
                           lambda paused: f"{'paused' if paused else 'playing'}, "
                                          f"{control.played} messages published")

        def rate_result(value: Any) -> SetParametersResult:
            ok = isinstance(value, float) and control.set_rate(value)
            return SetParametersResult(successful=ok, reason="" if ok else "rate must be a double "
                                       "in (0, 1e6]")

        self.add_on_set_parameters_callback(
            lambda params: next((rate_result(p.value) for p in params if p.name == "rate"),
                                SetParametersResult(successful=True)))
        self.create_service(SetParameters, "~/set_rate", self._set_rate_service)
        self.create_service(Trigger, "~/play_next", self._play_next_service)
        self.create_service(SetParameters, "~/burst", self._burst_service)
        self.create_service(SetParameters, "~/seek", self._seek_service)
        self.create_service(SetParameters, "~/play", self._play_service)
        self.create_service(Empty, "~/stop", self._stop_service)
        self.create_service(GetParameters, "~/get_rate", self._get_rate_service)

    # ---- rosbag2's burst, seek, play, stop, get_rate ----------------------------------------
    def _burst_service(self, request: Any, response: Any) -> Any:
        """Burst (``uint64 num_messages`` -> ``uint64 actually_burst``): parameter
        ``num_messages`` (integer >= 0; 0 or none: the rest of the bag); ``reason`` is
        ``actually_burst: N``, ``successful`` whether the player was paused."""
        values = _request_values(request)
        count = values.get("num_messages", 0)
        if isinstance(count, bool) or not isinstance(count, int) or count < 0 or set(values) - {"num_messages"}:
            return _answer(response, False, "give one integer parameter num_messages >= 0")
        if not self.control.paused:
            return _answer(response, False, "actually_burst: 0 (not paused)")
        return _answer(response, True, f"actually_burst: {self.control.burst(count)}")

    def _seek_service(self, request: Any, response: Any) -> Any:
        """Seek (``builtin_interfaces/Time time`` -> ``bool success``): parameter ``time``, bag
        time as integer ns or double s since the epoch; before the bag's start it is the start
        (rosbag2 clamps too)."""
        values = _request_values(request)
        when = _time_ns(values.get("time"))
        if when is None or set(values) != {"time"}:
            return _answer(response, False, "give one parameter time: integer ns or double s (bag time)")
        self.control.seek(max(when, self.bag.start_ns))
        return _answer(response, True, f"bag time {max(when, self.bag.start_ns)}")

    def _play_service(self, request: Any, response: Any) -> Any:
        """Play (``start_offset``, ``playback_duration``, ``playback_until_timestamp`` -> ``bool
        success``): play again from the bag's start + ``start_offset`` s (default 0) up to the later
        of start + ``playback_duration`` s and ``playback_until_timestamp`` (double s or integer ns;
        negative or absent: no limit), resuming if paused."""
        values = _request_values(request)
        known = {"start_offset", "playback_duration", "playback_until_timestamp"}
        offset = values.get("start_offset", 0.0)
        duration = values.get("playback_duration", -1.0)
        until = values.get("playback_until_timestamp", -1)
        if set(values) - known or not (_real(offset) and offset >= 0) or not _real(duration) or not _real(until):
            return _answer(response, False, "parameters: start_offset >= 0 [s], playback_duration [s], "
                                            "playback_until_timestamp [s or ns] (negative: no limit)")
        start = self.bag.start_ns + int(offset * NS_PER_S)
        ends = [start + int(duration * NS_PER_S)] if duration >= 0 else []
        ends += [t for t in [_time_ns(until)] if t is not None]
        self.control.end_ns = max(ends) if ends else None
        self.control.seek(start)
        if self.control.paused:
            self.control.resume()
        return _answer(response, True, f"playing from bag time {start}")

    def _stop_service(self, request: Any, response: Any) -> Any:
        self.control.stop()
        return response

    def _get_rate_service(self, request: Any, response: Any) -> Any:
        """GetRate (``-> float64 rate``): ``values[0].double_value``, whatever names are asked."""
        response.values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(self.control.rate))]
        return response

    def _set_rate_service(self, request: Any, response: Any) -> Any:
        results = []
        for p in request.parameters:
            if p.name != "rate" or p.value.type != ParameterType.PARAMETER_DOUBLE:
                results.append(SetParametersResult(successful=False, reason="give one double "
                                                   "parameter named rate"))
                continue
            results.append(self._apply_rate(p.value.double_value))
        response.results = results or [SetParametersResult(successful=False, reason="no rate given")]
        return response

    def _play_next_service(self, request: Any, response: Any) -> Any:
        control = self.control
        response.success = control.play_next()
        response.message = "played the next message" if response.success else \
            ("not paused" if not control.paused else "no message left")
        return response

    def _apply_rate(self, rate: float) -> SetParametersResult:
        return self.set_parameters([Parameter("rate", Parameter.Type.DOUBLE, float(rate))])[0]

    def set_rate(self, rate: float) -> bool:
        """Change the rate through the ``rate`` parameter (so it always shows the rate); False if refused."""
        return self._apply_rate(rate).successful

    # ---- before playing (foreground) --------------------------------------------------------
    def wait_for_subscribers(self, topics: Sequence[str], timeout: float) -> None:
        """Wait until each of ``topics`` (every replayed one if none) has a matched subscriber,
        then let the subscribers' side of the match settle (as after discovery); BagError for a
        topic not replayed or after ``timeout`` s."""
        outs = self.outs
        by_absolute = {absolute(t): t for t in outs}
        unknown = [absolute(t) for t in topics if absolute(t) not in by_absolute]
        if unknown:
            raise BagError(f"--wait-for-subscribers: {unknown[0]} is not replayed")
        wanted = [by_absolute[absolute(t)] for t in topics] or list(outs)
        deadline = time.monotonic() + timeout
        while True:
            waiting = [t for t in wanted if outs[t].publisher.get_subscription_count() == 0]
            if not waiting:
                time.sleep(SETTLE_S)
                return
            if time.monotonic() > deadline:
                raise BagError(f"no subscriber on {waiting[0]} after {timeout:g} s")
            time.sleep(0.02)

    def wait_for_matching(self, timeout: float, discovery: float) -> None:
        """Give discovery ``discovery`` s, then wait until every subscriber the graph shows has
        matched our publisher (at most ``timeout`` s in all), then let the other side settle."""
        start = time.monotonic()
        while True:
            elapsed = time.monotonic() - start
            pending = [t for t, o in self.outs.items()      # the published (maybe remapped) name
                       if o.publisher.get_subscription_count() < self.count_subscribers(o.publisher.topic_name)]
            if (not pending and elapsed >= discovery) or elapsed >= max(timeout, discovery):
                break
            time.sleep(0.02)
        if any(o.publisher.get_subscription_count() for o in self.outs.values()):
            time.sleep(SETTLE_S)

    def live_driver(self) -> str | None:
        """Who runs a live stack on the graph, or None: a node named as one of the stack's (the
        camera detector included) in this node's namespace, or a node that applies field commands
        (it subscribes to ``field`` and publishes ``field/applied``, resolved in this namespace:
        ``core/stack_inputs.py``). A node that only listens to the field command (an echo, a
        plotter) applies nothing and is not counted."""
        for name, namespace in self.get_node_names_and_namespaces():
            if name in LIVE_NODES and namespace == self.get_namespace():   # another rig's is not live here
                return f"node {namespace.rstrip('/')}/{name} is running"
        command = self.resolve_topic_name(stack_inputs.COMMAND_TOPIC.lstrip("/"))   # /field, or this namespace's
        applied = self.resolve_topic_name(stack_inputs.APPLIED_TOPIC.lstrip("/"))
        appliers = {(i.node_name, i.node_namespace) for i in self.get_publishers_info_by_topic(applied)}
        for info in self.get_subscriptions_info_by_topic(command):
            if (info.node_name, info.node_namespace) in appliers:
                return (f"node {info.node_namespace.rstrip('/')}/{info.node_name} applies {command} "
                        f"(subscribes to it and publishes {applied})")
        return None

    def _live_inputs(self) -> set[str]:
        """Topics the live stack nodes subscribe to (renamed inputs, e.g. a planner's goal_topic)
        and those every live node publishes (a live detector's /camera/detections: two sources
        on one topic would interleave); a sensor node's subscriptions (images) are not inputs."""
        topics: set[str] = set()
        for name, namespace in self.get_node_names_and_namespaces():
            if name not in LIVE_NODES or namespace != self.get_namespace():
                continue
            try:
                if name in STACK_NODES:
                    topics.update(t for t, _ in self.get_subscriber_names_and_types_by_node(name, namespace))
                topics.update(t for t, _ in self.get_publisher_names_and_types_by_node(name, namespace)
                              if t not in INFRASTRUCTURE_TOPICS)
            except Exception:  # noqa: BLE001 - gone again (NodeNameNonExistentError)
                continue
        return topics

    def _inputs(self) -> list[str]:
        """The replayed bag topics that are stack inputs (by their published names)."""
        live = self._live_inputs()
        return [t for t, o in self.outs.items()
                if is_command(o.publisher.topic_name, self.get_namespace()) or o.publisher.topic_name in live]

    def skip_commands(self, discovered_at: float) -> None:
        """Stop replaying the stack's inputs (one line to ``say``) if a stack is live by
        ``discovered_at`` (monotonic time); :meth:`play` checks again before the first one."""
        self.guarded = True
        if not self._inputs() and self.clock_pub is None:
            return
        time.sleep(max(0.0, discovered_at - time.monotonic()))
        self._check_live()

    def _check_live(self) -> bool:
        """True (and the inputs' publishers destroyed, one line said) once a stack is live."""
        if self.blocked:
            return True
        self._checked_at = time.monotonic()
        live = self.live_driver()
        if live is None:
            return False
        self.blocked = True
        inputs = self._inputs()
        for topic in inputs:
            self.destroy_publisher(self.outs.pop(topic).publisher)
        names = [absolute(t) for t in inputs]
        if self.clock_pub is not None:
            self.destroy_publisher(self.clock_pub)
            self.clock_pub = None
            names.append(f"{CLOCK_TOPIC} (--clock)")
        if names:
            self.say(f"not replaying {', '.join(names)}: {live} (a live stack: these topics "
                     "command or feed it); --allow-commands replays them")
        return True

    def allows_input(self) -> bool:
        """Whether an input message may be published now (checks the graph again, at most every
        RECHECK_S; always for the first one)."""
        if not self.guarded:
            return True
        return not (self.blocked or (time.monotonic() - self._checked_at >= RECHECK_S
                                     and self._check_live()))

    # ---- playing (foreground) ---------------------------------------------------------------
    def play(self) -> int:
        """Publish every message at its due time; how many (:func:`~microdubins_ros.bag.playback.play`:
        a read-ahead thread reads and parses the bag; this thread only sleeps and publishes)."""
        control, playback, clock_pub = self.control, self.playback, self.clock_pub
        clock = control.clock
        start_ns = clock.origin_ns
        control.end_ns = playback.end_ns       # ~/play may change it
        period_ns = int(NS_PER_S / playback.clock_hz) if playback.clock_hz else 0
        next_tick = [0]
        publishers = {name: out.publisher.publish for name, out in self.outs.items()}
        topics = list(self.outs)
        inputs = set(self._inputs()) if self.guarded else set()
        self._checked_at = -float("inf")      # check again right before the first input goes out

        def tick() -> None:
            assert clock_pub is not None  # tick is passed to play() only with a /clock publisher
            if clock.now_ns() < next_tick[0] or self.clock_pub is None or not self.allows_input():
                return
            ns = control.bag_time_ns()
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(ns, NS_PER_S)
            clock_pub.publish(msg)
            next_tick[0] = clock.now_ns() + period_ns

        def restart() -> None:
            next_tick[0] = 0

        def publish(message: RawMessage) -> None:
            if (message.topic in inputs and not self.allows_input()) or \
                    (self.blocked and message.topic not in self.outs):
                self.withheld += 1
                return
            publishers[message.topic](message.data)

        def messages(from_ns: int | None = None) -> Any:
            for message in self.bag.messages(topics=topics, start_ns=start_ns if from_ns is None else from_ns):
                end_ns = control.end_ns
                if end_ns is not None and message.log_time_ns > end_ns:
                    return
                yield message

        played = play(messages, publish,
                    lambda m: m.log_time_ns, clock, loop=playback.loop,
                    between=tick if clock_pub is not None else None, on_pass=restart,
                    max_items=READ_AHEAD_MESSAGES, max_bytes=READ_AHEAD_BYTES,
                    size=lambda m: len(m.data), realtime_priority=playback.realtime_priority,
                    warn=lambda text: self.say(f"warning: {text}"),
                    control=control, seek_source=messages)
        return played - self.withheld

    def flush(self) -> None:
        """Wait (2 s at most each) until the reliable topics' subscribers acknowledged everything,
        and let the last /clock go out."""
        for out in self.outs.values():
            if out.reliable:
                out.publisher.wait_for_all_acked(Duration(seconds=2.0))
        if self.clock_pub is not None:
            time.sleep(0.05)

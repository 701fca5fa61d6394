"""Recorder node: raw subscriptions to the chosen topics, written untouched to an MCAP bag.

Run: ``python -m microdubins_ros.nodes.recorder --ros-args --params-file config/recorder.yaml``.
The file layer is :mod:`microdubins_ros.bag`; this node only discovers topics, subscribes
with rosbag2's QoS rule, stamps messages and publishes ``~/status`` (DiagnosticArray).
When the bag cannot be written any more (a full disk), the node stops (``exit_status`` 1),
closes the bag with what is complete and logs one error line; so it does, within the chunk
timer's period (at most 0.25 s), when the bag folder is deleted or moved while it records.

rosbag2's recorder services beside pause/resume (standard types, as ``nodes/control`` explains):
``~/split_bagfile`` (std_srvs/Trigger; rosbag2: ``SplitBagfile``, empty) closes the current file
with its summary and continues in the next; with ``snapshot_mode`` messages wait in a ring
buffer (:mod:`microdubins_ros.bag.snapshot`) and ``~/snapshot`` (std_srvs/Trigger; rosbag2:
``Snapshot``, ``bool success``) writes it to the bag.
"""
from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.msgdefs import installed_type_hash
from microdubins_ros.bag.qos import adapt_request
from microdubins_ros.bag.qos_overrides import load_qos_overrides
from microdubins_ros.bag.selection import TopicSelection
from microdubins_ros.bag.snapshot import SnapshotBuffer
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.nodes.control import add_pause_services
from microdubins_ros.nodes.messages import message_class
from microdubins_ros.nodes.parameters import declare_parameters, param, watch_parameters
from microdubins_ros.nodes.qos import qos_from_rclpy, qos_to_rclpy
from microdubins_ros.nodes.runner import run_node

NODE_NAME = "recorder"
DRAIN_MAX = 5000     # messages taken per executor callback at most
STATUS_TOPIC = "~/status"


def default_bag_name() -> str:
    """rosbag2's default folder name: rosbag2_YYYY_MM_DD-HH_MM_SS."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


@dataclass
class _Counter:
    topic_id: int
    received: int = 0
    lost: int = 0          # reported lost by the middleware (message_lost event)
    dropped: int = 0       # received but not written (no valid sim clock yet, write error)


class _TopicSink:
    """The two-argument raw callback for one topic (a bound method, not a closure).

    The executor hands over one message per callback, at a cost of tens of µs of Python per
    dispatch; so after writing it the sink drains the subscription itself with
    ``take_message`` (what the executor calls) until the queue is empty or ``DRAIN_MAX``
    messages were taken (so timers and the stop flag are still served under a flood).
    """

    def __init__(self, recorder: Recorder, counter: _Counter) -> None:
        self.recorder = recorder
        self.counter = counter
        self.subscription: Any = None      # set once created; None = no draining

    def __call__(self, data: bytes, info: dict[str, Any]) -> None:
        if self.recorder.paused:        # ~/pause: what arrives is not written (rosbag2 too)
            self._drain_rest(keep=False)
        elif self.recorder.use_sim_time:
            self.recorder.on_message(self.counter, data, info)
            self._drain_rest(keep=True)
        else:
            self._drain_fast(data, info)

    def _drain_fast(self, data: bytes, info: dict[str, Any]) -> None:
        """Wall-clock recording: log time = received timestamp; per message only the take,
        two dict lookups and the writer call (pre-bound, no per-message allocation here)."""
        counter = self.counter
        sub = self.subscription
        taken = 0
        try:
            write = self.recorder.write_message     # the writer's, or the snapshot buffer's
            topic_id = counter.topic_id
            if sub is None:
                taken = 1
                write(topic_id, data, info["received_timestamp"] or time.time_ns(),
                      info["source_timestamp"] or 0)
                return
            handle = sub.handle
            with handle:    # keeps the handle alive for the whole drain (one enter/exit)
                take, msg_type = handle.take_message, sub.msg_type
                while True:
                    taken += 1
                    write(topic_id, data, info["received_timestamp"] or time.time_ns(),
                          info["source_timestamp"] or 0)
                    if taken >= DRAIN_MAX:
                        return
                    got = take(msg_type, True)
                    if got is None:
                        return
                    data, info = got
        except (BagError, OSError) as exc:      # the failed message; the rest stay queued
            counter.dropped += 1
            self.recorder.write_failed(exc)
        except InvalidHandle:                   # subscription destroyed (shutdown)
            pass
        finally:
            counter.received += taken

    def _drain_rest(self, keep: bool) -> None:
        """Take what else is queued now: written if ``keep`` (sim time), else dropped (paused)."""
        sub = self.subscription
        if sub is None:
            return
        try:
            with sub.handle:
                for _ in range(DRAIN_MAX - 1):
                    got = sub.handle.take_message(sub.msg_type, True)
                    if got is None:
                        return
                    if keep:
                        self.recorder.on_message(self.counter, got[0], got[1])
        except InvalidHandle:
            return

    def lost(self, info: Any) -> None:
        self.counter.lost += int(getattr(info, "total_count_change", 0))


def _nonempty(values: Sequence[str]) -> list[str]:
    """A string-array parameter without its empty placeholders (ROS has no empty-list default)."""
    return [v for v in (values or []) if v]


#: Why the recorder's selection and bag settings are read-only.
SELECTION = "the topic selection is fixed for a bag, as in ros2 bag record; start a new recording"
BAG = "fixed for a bag (its metadata records it); start a new recording"


@dataclass(frozen=True)
class RecorderParameters:
    """The recorder's parameters, named after ``ros2 bag record``'s options: the split, chunk and
    timer settings are live, the selection and the bag's identity read-only."""

    output: str = param("", "bag folder to create (default rosbag2_<date>)", why=BAG)
    topics: list[str] = param([""], "topics to record (exact names)", why=SELECTION)
    regex: str = param("", "also record topics matching this regex (search)", why=SELECTION)
    exclude_regex: str = param("", "never record topics matching this regex", why=SELECTION)
    exclude_topics: list[str] = param([""], "never record these topics", why=SELECTION)
    all: bool = param(False, "record every topic (hidden ones need include_hidden_topics)", why=SELECTION)
    include_hidden_topics: bool = param(False, "also record /_hidden topics", why=SELECTION)
    max_bag_size: int = param(0, "split when a file reaches this many bytes (0 off)", lo=0, hi=2**62, live=True)
    max_bag_duration: float = param(0.0, "split after this many seconds (0 off)", lo=0.0, hi=1e9, live=True)
    compression: str = param("none", "MCAP chunk compression: none, zstd or lz4", why=BAG)
    topic_polling_interval: float = param(0.1, "graph re-check period, s", lo=0.01, hi=3600.0, live=True)
    chunk_max_age: float = param(0.5, "close an MCAP chunk at least this often, s", lo=0.01, hi=3600.0, live=True)
    status_period: float = param(1.0, "~/status publish period, s", lo=0.01, hi=3600.0, live=True)
    qos_depth: int = param(1000, "subscription keep_last depth", lo=1, hi=100000,
                           why="the subscriptions are created with it (ROS cannot change a history depth)")
    custom_data: list[str] = param([""], "key=value pairs stored in metadata", why=BAG)
    services: list[str] = param([""], "services to record (their service event topics)", why=SELECTION)
    all_services: bool = param(False, "record every service's event topic", why=SELECTION)
    exclude_services: list[str] = param([""], "never record these services", why=SELECTION)
    chunk_size: int = param(768 * 1024, "MCAP chunk size, bytes", lo=1024, hi=2**40, why=BAG)
    qos_profile_overrides_path: str = param("", "YAML of topic: QoS profile for subscriptions",
                                            why="the subscriptions are created with these profiles")
    start_paused: bool = param(False, "start paused (~/resume starts writing)",
                               why="it acts once, at start-up; use ~/pause and ~/resume while recording")
    snapshot_mode: bool = param(False, "keep messages in a ring buffer; ~/snapshot writes it", why=BAG)
    max_cache_size: int = param(100 * 1024 * 1024, "snapshot ring buffer size, bytes of payload (0: no limit)",
                                lo=0, hi=2**62, why=BAG)
    max_cache_duration: float = param(0.0, "snapshot ring buffer span, s of log time (0: no limit)",
                                      lo=0.0, hi=1e9, why=BAG)


class Recorder(Node):
    """Records selected topics into a rosbag2-compatible MCAP bag folder."""

    def __init__(self, parameter_overrides: Sequence[Parameter] = ()) -> None:
        super().__init__(NODE_NAME, parameter_overrides=list(parameter_overrides))
        self.params = p = declare_parameters(self, RecorderParameters)
        self.selection = TopicSelection(
            topics=_nonempty(p.topics), regex=p.regex, exclude_regex=p.exclude_regex,
            exclude_topics=_nonempty(p.exclude_topics), all=p.all, include_hidden=p.include_hidden_topics,
            always_exclude=[self.resolve_topic_name(STATUS_TOPIC)], services=_nonempty(p.services),
            all_services=p.all_services, exclude_services=_nonempty(p.exclude_services),
            namespace=self.get_namespace())   # a recorder in /lab1 records /lab1's stack
        self.qos_overrides = load_qos_overrides(p.qos_profile_overrides_path) \
            if p.qos_profile_overrides_path else {}
        self.paused = bool(p.start_paused)
        add_pause_services(self, lambda paused: setattr(self, "paused", paused),
                           lambda: self.paused, "recording")
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self.output = p.output or default_bag_name()
        self.writer = BagWriter(self.output, max_bag_size=p.max_bag_size, max_bag_duration_s=p.max_bag_duration,
                                compression=p.compression.lower(), chunk_size=p.chunk_size,
                                chunk_max_age_s=p.chunk_max_age,
                                custom_data=dict(kv.split("=", 1) for kv in _nonempty(p.custom_data) if "=" in kv))
        self.writer.open()
        self.snapshot: SnapshotBuffer | None = None
        if p.snapshot_mode:
            try:
                self.snapshot = SnapshotBuffer(p.max_cache_size, int(p.max_cache_duration * 1e9))
            except ValueError as exc:
                self.writer.close()
                raise BagError(str(exc)) from None
            self.create_service(Trigger, "~/snapshot", self._snapshot_service)
        self.write_message = self.snapshot.push if self.snapshot is not None else self.writer.write
        self.create_service(Trigger, "~/split_bagfile", self._split_service)
        self.counters: dict[str, _Counter] = {}
        self._raw_subs: list[Any] = []
        self._warned: set[str] = set()
        self.write_error: Exception | None = None    # the first failed write: recording stops
        self.snapshot_written = 0                     # messages written by ~/snapshot
        self.status_pub = self.create_publisher(
            DiagnosticArray, STATUS_TOPIC,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.timers_by_parameter = {
            "topic_polling_interval": self.create_timer(p.topic_polling_interval, self.discover),
            "chunk_max_age": self.create_timer(min(0.25, p.chunk_max_age / 2), self.flush_stale_chunk),
            "status_period": self.create_timer(p.status_period, self.publish_status)}
        watch_parameters(self, lambda: self.params, lambda new, changed: None, self._apply_parameters)
        self.get_logger().info(f"recording to '{self.output}'")
        self.discover()

    def _apply_parameters(self, new: RecorderParameters, changed: set[str]) -> None:
        """Live parameters: the split limits from the next message on, the timers from now."""
        self.params = new
        self.writer.max_bag_size = int(new.max_bag_size)
        self.writer.max_bag_duration_ns = int(new.max_bag_duration * 1e9)
        self.writer.chunk_max_age_s = float(new.chunk_max_age)
        periods = {"topic_polling_interval": new.topic_polling_interval,
                   "chunk_max_age": min(0.25, new.chunk_max_age / 2), "status_period": new.status_period}
        for name in changed & set(periods):
            timer = self.timers_by_parameter[name]
            timer.timer_period_ns = int(round(periods[name] * 1e9))
            timer.reset()

    # ---- discovery ----------------------------------------------------------------------
    def discover(self) -> None:
        """Subscribe to every wanted topic that has publishers and is not recorded yet."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.counters or not self.selection.wants(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, publishers: list[Any]) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError):
            if topic not in self._warned:
                self._warned.add(topic)
                self.get_logger().warning(f"skipping {topic}: type {type_name} not installed")
            return
        offers = [qos_from_rclpy(pub.qos_profile) for pub in publishers]
        hashes = {str(pub.topic_type_hash) for pub in publishers}
        type_hash = hashes.pop() if len(hashes) == 1 else installed_type_hash(type_name)
        if not type_hash.startswith("RIHS01_"):
            type_hash = installed_type_hash(type_name)
        topic_id = self.writer.add_topic(topic, type_name, offers, type_hash)
        counter = _Counter(topic_id)
        self.counters[topic] = counter
        sink = _TopicSink(self, counter)
        request = self.qos_overrides.get(topic) or adapt_request(offers, depth=self.params.qos_depth)
        sub = self.create_subscription(  # rclpy 7.1 types the callback (msg) only; it also calls (msg, info)
            cls, topic, sink, qos_to_rclpy(request), raw=True,  # type: ignore[arg-type]
            event_callbacks=SubscriptionEventCallbacks(message_lost=sink.lost))
        sink.subscription = sub
        self._raw_subs.append(sub)
        self.get_logger().info(
            f"subscribed to {topic} [{type_name}] {request.reliability}/{request.durability}")

    # ---- messages -----------------------------------------------------------------------
    def on_message(self, counter: _Counter, data: bytes, info: dict[str, Any]) -> None:
        """Write one raw message: log time = receive time (sim: ROS clock), publish = source."""
        counter.received += 1
        source = int(info.get("source_timestamp") or 0)
        if self.use_sim_time:
            log_time = self.get_clock().now().nanoseconds
            if log_time <= 0:     # no /clock yet: dropped (as rosbag2 Jazzy does), counted
                counter.dropped += 1
                return
        else:
            log_time = int(info.get("received_timestamp") or 0) or time.time_ns()
        try:
            self.write_message(counter.topic_id, data, log_time, source)
        except (BagError, OSError) as exc:
            counter.dropped += 1
            self.write_failed(exc)

    # ---- split and snapshot services ------------------------------------------------------
    def _split_service(self, request: Any, response: Any) -> Any:
        """~/split_bagfile: finish the current file (summary, metadata) and go on in the next."""
        if self.write_error is not None:
            response.success, response.message = False, f"not recording: {self.write_error}"
            return response
        try:
            self.writer.split()
        except BagError as exc:
            self.write_failed(exc)
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = f"now writing {self.writer.file_paths[-1].name}"
        self.get_logger().info(f"split: {response.message}")
        return response

    def _snapshot_service(self, request: Any, response: Any) -> Any:
        """~/snapshot: write the ring buffer to the bag (log-time order) and empty it."""
        assert self.snapshot is not None
        if self.write_error is not None:
            response.success, response.message = False, f"not recording: {self.write_error}"
            return response
        evicted = self.snapshot.evicted
        messages = self.snapshot.take()
        try:
            for m in messages:
                self.writer.write(m.topic_id, m.data, m.log_time_ns, m.publish_time_ns)
        except (BagError, OSError) as exc:
            self.write_failed(exc)
            response.success, response.message = False, str(exc)
            return response
        self.snapshot_written += len(messages)
        response.success = True
        response.message = (f"wrote {len(messages)} messages to {self.writer.file_paths[-1].name} "
                            f"({evicted} older ones had left the buffer)")
        self.get_logger().info(f"snapshot: {response.message}")
        return response

    def flush_stale_chunk(self) -> None:
        """Timer: stop if the bag folder was deleted, close a chunk that is too old (crash
        recovery); a failure stops the node."""
        if self.write_error is not None:
            return
        try:
            self.writer.check_in_place()
            self.writer.flush_stale_chunk()
        except BagError as exc:
            self.write_failed(exc)

    def write_failed(self, exc: Exception) -> None:
        """Writing stopped (each failed message is counted as dropped): the node stops; close()
        then finishes the bag and logs the one error line."""
        if self.write_error is None:
            self.write_error = exc

    @property
    def exit_status(self) -> int | None:
        """1 once the bag could not be written (run_node then stops the node), else None."""
        return None if self.write_error is None else 1

    # ---- status and shutdown ------------------------------------------------------------
    def totals(self) -> tuple[int, int]:
        """(messages written, messages lost or dropped) over all topics."""
        written = sum(c.received - c.dropped for c in self.counters.values())
        return written, sum(c.lost + c.dropped for c in self.counters.values())

    def publish_status(self) -> None:
        """Publish ~/status: one DiagnosticStatus with totals and per-topic counts."""
        written, lost = self.totals()
        status = DiagnosticStatus(name=f"{self.get_name()}: bag {self.writer.name}",
                                  hardware_id=self.get_fully_qualified_name())
        status.level = DiagnosticStatus.WARN if lost else DiagnosticStatus.OK
        status.message = f"recording {len(self.counters)} topics, {lost} lost or dropped"
        status.values = [KeyValue(key="output", value=str(self.output)),
                         KeyValue(key="file", value=str(self.writer.file_paths[-1].name)),
                         KeyValue(key="messages", value=str(written)),
                         KeyValue(key="lost_or_dropped", value=str(lost))]
        if self.snapshot is not None:   # per-topic counts are then messages taken (buffered or written)
            status.message = f"snapshot mode: {len(self.snapshot)} messages buffered; " + status.message
            status.values += [KeyValue(key="snapshot_buffered", value=str(len(self.snapshot))),
                              KeyValue(key="snapshot_written", value=str(self.snapshot_written))]
        for topic, c in sorted(self.counters.items()):
            status.values.append(KeyValue(key=f"{topic}",
                                          value=f"{c.received - c.dropped} written, "
                                                f"{c.lost} lost, {c.dropped} dropped"))
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(msg)

    def close(self) -> None:
        """Close the bag (summary + metadata.yaml) and log per-topic counts (on every exit path);
        if writing stopped, one error line instead: what was kept, whether to reindex."""
        try:
            self.writer.close()
        except BagError as exc:     # says what was kept and whether to reindex
            self.write_error = exc
        if self.write_error is not None:
            self.get_logger().error(str(self.write_error))
            return
        written, lost = self.totals()
        parts = [f"{t}: {c.received - c.dropped}"
                 + (f" (+{c.lost} lost, {c.dropped} dropped)" if c.lost or c.dropped else "")
                 for t, c in sorted(self.counters.items())]
        if self.snapshot is not None:
            self.get_logger().info(f"bag '{self.output}' closed: {self.snapshot_written} messages "
                                   f"written by snapshots, {len(self.snapshot)} still buffered "
                                   f"(not written, as rosbag2); {written} taken")
            return
        self.get_logger().info(f"bag '{self.output}' closed: {written} messages, {lost} lost or "
                               f"dropped; " + ("; ".join(parts) or "no topics"))


def run(args: Sequence[str] | None = None, parameter_overrides: Sequence[Parameter] = ()) -> int:
    """Run the recorder until SIGINT/SIGTERM, ROS shutdown or a failed write; the exit status
    (1 when the bag could not be written to the end, e.g. a full disk)."""
    return run_node(functools.partial(Recorder, parameter_overrides), args)


def main(args: Sequence[str] | None = None) -> None:
    """Console entry point (``recorder_node``)."""
    sys.exit(run(args))


if __name__ == "__main__":
    main()

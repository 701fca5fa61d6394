"""``ros2 bag info``-style text for a bag: files, size, duration, times, topics, services.

As Jazzy's ``ros2 bag info``: service-event topics (``<service>/_service_event`` of type
``pkg/srv/Name_Event``) are listed under Services, not Topics, and ``Messages`` counts topic
messages only. ``topic_names`` is ``-t`` (topic names only); ``service_counts`` is ``-v``
(each service's requests and responses, read from the events' ``ServiceEventInfo``).
"""
from __future__ import annotations

import struct
import time
from dataclasses import dataclass

from microdubins_ros.bag.msgdefs import is_service_event_topic, service_name, service_type
from microdubins_ros.bag.reader import BagReader, TopicSummary
from microdubins_ros.core.units import NS_PER_S

PAD = 19                                   # "Topic information: " is the longest label
SERVICE_LABEL = "Service information: "
#: ServiceEventInfo.event_type values
REQUEST_SENT, REQUEST_RECEIVED, RESPONSE_SENT, RESPONSE_RECEIVED = range(4)


@dataclass
class ServiceCounts:
    """Requests and responses of one service: distinct (client gid, sequence number) pairs."""

    requests: int = 0
    responses: int = 0


def event_info(data: bytes) -> tuple[int, bytes, int] | None:
    """(event_type, client_gid, sequence_number) from the ServiceEventInfo at the start of a
    CDR service event (``info`` is the event's first field), or None if too short."""
    if len(data) < 4 + 40:
        return None
    endian = "<" if data[1] & 1 else ">"
    body = data[4:]
    event_type = body[0]
    gid = bytes(body[12:28])                       # after uint8 + pad and Time (2 x 4 bytes)
    (sequence,) = struct.unpack(endian + "q", body[32:40])    # int64, aligned to 8
    return event_type, gid, sequence


def human_size(size: int) -> str:
    """Bytes as B / KiB / MiB / GiB with one decimal, like ros2 bag info."""
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{size} B"
        value /= 1024
    return f"{size} B"


def format_time(ns: int) -> str:
    """Local date plus seconds.nanoseconds since the epoch, as rosbag2 prints it: the day
    padded with a space (``Nov  7 2023``, strftime's ``%e``)."""
    sec, nsec = divmod(ns, NS_PER_S)
    local = time.localtime(sec)
    date = time.strftime(f"%b {local.tm_mday:2d} %Y %H:%M:%S", local)
    return f"{date}.{nsec:09d} ({sec}.{nsec:09d})"


def split_topics(bag: BagReader) -> tuple[list[TopicSummary], list[TopicSummary]]:
    """(topics, service-event topics), each sorted by name."""
    topics = sorted(bag.topics.values(), key=lambda t: t.name)
    events = [t for t in topics if is_service_event_topic(t.name, t.type)]
    return [t for t in topics if not is_service_event_topic(t.name, t.type)], events


def topic_names(bag: BagReader) -> str:
    """``-t``: one topic name a line, service-event topics left out."""
    return "\n".join(t.name for t in split_topics(bag)[0])


def service_counts(bag: BagReader) -> dict[str, ServiceCounts]:
    """Requests and responses per service-event topic, as Jazzy's ``bag info -v`` counts them:
    a request is a REQUEST_SENT or REQUEST_RECEIVED event, a response a RESPONSE_* one, each
    (client gid, sequence number) once (client and server introspection both see it)."""
    events = [t.name for t in split_topics(bag)[1]]
    seen: dict[str, tuple[set[tuple[bytes, int]], set[tuple[bytes, int]]]] = {name: (set(), set()) for name in events}
    counts = {name: ServiceCounts() for name in events}
    if events:
        for message in bag.messages(events):
            info = event_info(message.data)
            if info is None:
                continue
            kind, gid, sequence = info
            if kind in (REQUEST_SENT, REQUEST_RECEIVED):
                seen[message.topic][0].add((gid, sequence))
            elif kind in (RESPONSE_SENT, RESPONSE_RECEIVED):
                seen[message.topic][1].add((gid, sequence))
    for name, (requests, responses) in seen.items():
        counts[name].requests, counts[name].responses = len(requests), len(responses)
    return counts


def info_text(bag: BagReader, verbose: bool = False) -> str:
    """The multi-line info report (``verbose``: services with request and response counts)."""
    pad = PAD
    topics, events = split_topics(bag)
    lines = []
    names = [f.path.name for f in bag.file_summaries]
    lines.append("Files:".ljust(pad) + (names[0] if names else ""))
    lines += [" " * pad + n for n in names[1:]]
    lines.append("Bag size:".ljust(pad) + human_size(sum(f.size for f in bag.file_summaries)))
    lines.append("Storage id:".ljust(pad) + bag.storage_id)
    comps = sorted({c or "none" for f in bag.file_summaries for c in f.compressions}) or ["none"]
    lines.append("Compression:".ljust(pad) + ", ".join(comps)
                 + (" (MCAP chunk)" if bag.storage_id == "mcap" else ""))
    distro = bag.metadata.ros_distro if bag.metadata else ""
    lines.append("ROS Distro:".ljust(pad) + (distro or "unknown"))
    duration = bag.end_ns - bag.start_ns
    lines.append("Duration:".ljust(pad) + f"{duration / NS_PER_S:.9f}s")
    lines.append("Start:".ljust(pad) + format_time(bag.start_ns))
    lines.append("End:".ljust(pad) + format_time(bag.end_ns))
    lines.append("Messages:".ljust(pad) + str(sum(t.message_count for t in topics)))
    rows = [f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
            f"Serialization Format: {t.serialization_format}" for t in topics]
    lines.append("Topic information:".ljust(pad) + (rows[0] if rows else ""))
    lines += [" " * pad + r for r in rows[1:]]
    lines.append("Service:".ljust(pad) + str(len(events)))
    if verbose:
        counts = service_counts(bag)
        rows = [f"Service: {service_name(t.name)} | Type: {service_type(t.type)} | "
                f"Request Count: {counts[t.name].requests} | "
                f"Response Count: {counts[t.name].responses} | "
                f"Serialization Format: {t.serialization_format}" for t in events]
    else:
        rows = [f"Service: {service_name(t.name)} | Type: {service_type(t.type)} | "
                f"Event Count: {t.message_count} | "
                f"Serialization Format: {t.serialization_format}" for t in events]
    lines.append(SERVICE_LABEL + (rows[0] if rows else ""))
    lines += [" " * len(SERVICE_LABEL) + r for r in rows[1:]]
    return "\n".join(lines)

"""``ros2 bag info``-style text for a bag: files, size, duration, times, topics, compression."""
from __future__ import annotations

import time

from microdubins_ros.bag.reader import BagReader
from microdubins_ros.core.units import NS_PER_S


def human_size(size: int) -> str:
    """Bytes as B / KiB / MiB / GiB with one decimal, like ros2 bag info."""
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{size} B"
        value /= 1024
    return f"{size} B"


def format_time(ns: int) -> str:
    """Local date plus seconds.nanoseconds since the epoch."""
    sec, nsec = divmod(ns, NS_PER_S)
    date = time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec))
    return f"{date}.{nsec:09d} ({sec}.{nsec:09d})"


def info_text(bag: BagReader) -> str:
    """The multi-line info report."""
    pad = 19
    lines = []
    names = [f.path.name for f in bag.file_summaries]
    lines.append("Files:".ljust(pad) + (names[0] if names else ""))
    lines += [" " * pad + n for n in names[1:]]
    lines.append("Bag size:".ljust(pad) + human_size(sum(f.size for f in bag.file_summaries)))
    lines.append("Storage id:".ljust(pad) + "mcap")
    distro = bag.metadata.ros_distro if bag.metadata else ""
    lines.append("ROS Distro:".ljust(pad) + (distro or "unknown"))
    duration = bag.end_ns - bag.start_ns
    lines.append("Duration:".ljust(pad) + f"{duration / NS_PER_S:.9f}s")
    lines.append("Start:".ljust(pad) + format_time(bag.start_ns))
    lines.append("End:".ljust(pad) + format_time(bag.end_ns))
    lines.append("Messages:".ljust(pad) + str(bag.message_count))
    comps = sorted({c or "none" for f in bag.file_summaries for c in f.compressions}) or ["none"]
    lines.append("Compression:".ljust(pad) + ", ".join(comps) + " (MCAP chunk)")
    topics = sorted(bag.topics.values(), key=lambda t: t.name)
    rows = [f"Topic: {t.name} | Type: {t.type} | Count: {t.message_count} | "
            f"Serialization Format: {t.serialization_format}" for t in topics]
    lines.append("Topic information:".ljust(pad) + (rows[0] if rows else ""))
    lines += [" " * pad + r for r in rows[1:]]
    return "\n".join(lines)

"""The recorder's snapshot-mode ring buffer (rosbag2's ``--snapshot-mode``), ROS-free.

Messages are kept in memory, oldest dropped first, within ``max_bytes`` of payload (rosbag2's
``--max-cache-size``; a message larger than the whole buffer is refused, as rosbag2's
``MessageCacheCircularBuffer`` drops it) and ``max_duration_ns`` of log time between the oldest
and the newest (``--max-cache-duration``; 0 = no limit). Nothing reaches the bag until
:meth:`SnapshotBuffer.take` hands the whole buffer over (the ``~/snapshot`` service), which
empties it; what is buffered at exit is not written (rosbag2 neither).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Buffered:
    """One message waiting in the buffer (what :meth:`BagWriter.write` takes)."""

    topic_id: int
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class SnapshotBuffer:
    """A byte- and time-bounded ring of messages; ``push`` has BagWriter.write's signature."""

    def __init__(self, max_bytes: int = 0, max_duration_ns: int = 0) -> None:
        if max_bytes < 0 or max_duration_ns < 0:
            raise ValueError("snapshot cache size and duration must be >= 0")
        if not (max_bytes or max_duration_ns):
            raise ValueError("snapshot mode needs a cache size or duration > 0 "
                             "(--max-cache-size / --max-cache-duration)")
        self.max_bytes = int(max_bytes)
        self.max_duration_ns = int(max_duration_ns)
        self._ring: deque[Buffered] = deque()
        self.bytes = 0
        self.evicted = 0     # messages dropped to make room (or too old), since the last take
        self.refused = 0     # messages larger than the whole buffer (never kept)

    def __len__(self) -> int:
        return len(self._ring)

    def push(self, topic_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> bool:
        """Keep one message, dropping the oldest beyond the limits; False if it alone is larger
        than the buffer (it is dropped)."""
        size = len(data)
        if self.max_bytes and size > self.max_bytes:
            self.refused += 1
            return False
        ring = self._ring
        ring.append(Buffered(topic_id, bytes(data), log_time_ns, publish_time_ns))
        self.bytes += size
        while self.max_bytes and self.bytes > self.max_bytes:
            self._pop()
        if self.max_duration_ns:
            newest = max(log_time_ns, ring[-1].log_time_ns)
            while ring and newest - ring[0].log_time_ns > self.max_duration_ns:
                self._pop()
        return True

    def _pop(self) -> None:
        self.bytes -= len(self._ring.popleft().data)
        self.evicted += 1

    def take(self) -> list[Buffered]:
        """Everything buffered, in log-time order (the order received when equal); empties it."""
        out = sorted(self._ring, key=lambda m: m.log_time_ns)
        self._ring.clear()
        self.bytes = 0
        self.evicted = 0
        return out

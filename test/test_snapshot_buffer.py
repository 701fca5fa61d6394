"""The snapshot-mode ring buffer (``bag/snapshot.py``), ROS-free: bounded by payload bytes and by
log-time span, oldest out first, an oversized message refused, ``take`` empties it."""
from __future__ import annotations

import pytest

from microdubins_ros.bag.snapshot import SnapshotBuffer


def test_bytes_bound_keeps_the_newest_messages_that_fit() -> None:
    ring = SnapshotBuffer(max_bytes=30)
    for k in range(10):
        assert ring.push(0, bytes([k]) * 10, k, k)
    assert len(ring) == 3 and ring.bytes == 30 and ring.evicted == 7
    assert not ring.push(1, b"x" * 31, 10, 10) and ring.refused == 1   # larger than the buffer
    taken = ring.take()
    assert [m.log_time_ns for m in taken] == [7, 8, 9] and taken[0].data == bytes([7]) * 10
    assert len(ring) == 0 and ring.bytes == 0 and ring.take() == []


def test_duration_bound_and_log_time_order() -> None:
    ring = SnapshotBuffer(max_duration_ns=5)
    for t in (0, 2, 4, 3, 9, 10):
        ring.push(t % 2, b"m", t, 0)
    assert [m.log_time_ns for m in ring.take()] == [9, 10]   # 10 - 5: older ones left
    ring.push(0, b"a", 4, 0)
    ring.push(0, b"b", 3, 0)                                 # out of order: sorted on take
    assert [m.data for m in ring.take()] == [b"b", b"a"]


def test_a_buffer_needs_a_bound() -> None:
    with pytest.raises(ValueError, match="--max-cache-size"):
        SnapshotBuffer()
    with pytest.raises(ValueError, match=">= 0"):
        SnapshotBuffer(max_bytes=-1)

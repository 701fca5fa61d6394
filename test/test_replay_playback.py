"""The ROS-free replay core: clock arithmetic, sleep-then-spin, the read-ahead buffer and the
play loop (no DDS, no subprocesses)."""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator

import pytest

from microdubins_ros.bag.playback import (
    PASS_END,
    SPIN_NS,
    PlaybackClock,
    ReadAhead,
    fine_gil_switching,
    play,
    realtime_thread,
    sleep_until,
)
from microdubins_ros.core.units import NS_PER_S


class FakeTime:
    """A clock that only advances when slept on (and by ``step`` per reading)."""

    def __init__(self, step: int = 0) -> None:
        self.t = 0
        self.step = step
        self.sleeps: list[float] = []
        self.readings = 0

    def now(self) -> int:
        self.t += self.step
        self.readings += 1
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += int(seconds * NS_PER_S)


def test_clock_maps_log_time_at_rate() -> None:
    fake = FakeTime()
    clock = PlaybackClock(origin_ns=10**18, rate=2.0, now_ns=fake.now)
    fake.t = 5_000
    clock.start()
    assert clock.target_ns(10**18) == 5_000
    assert clock.target_ns(10**18 + 1_000_000_000) == 5_000 + 500_000_000
    fake.t += 100_000_000
    assert clock.bag_time_ns() == 10**18 + 200_000_000
    exact = PlaybackClock(origin_ns=1_700_000_000_123_456_789, now_ns=fake.now)
    exact.start()
    assert exact.target_ns(1_700_000_000_123_456_790) == fake.t + 1   # integer, no rounding
    with pytest.raises(ValueError, match="rate must be > 0"):
        PlaybackClock(origin_ns=0, rate=0.0)


def test_sleep_until_sleeps_then_spins_the_last_half_millisecond() -> None:
    fake = FakeTime(step=1_000)        # every reading costs 1 µs
    calls: list[int] = []
    sleep_until(25_000_000, now_ns=fake.now, sleep=fake.sleep,
                between=lambda: calls.append(fake.t))
    assert fake.t >= 25_000_000 and fake.t - 25_000_000 <= 2_000
    assert fake.sleeps and all(s <= 0.01 for s in fake.sleeps)
    slept_until = sum(int(s * NS_PER_S) for s in fake.sleeps)
    assert 25_000_000 - SPIN_NS - 50_000 <= slept_until <= 25_000_000 - SPIN_NS + 50_000
    assert len(calls) == len(fake.sleeps)        # the hook runs before each coarse sleep
    fake2 = FakeTime(step=1_000)
    sleep_until(-5, now_ns=fake2.now, sleep=fake2.sleep)     # already due: returns at once
    assert fake2.sleeps == [] and fake2.readings == 1


def test_sleep_until_real_clock_is_on_time() -> None:
    late = []
    for _ in range(5):
        deadline = time.perf_counter_ns() + 3_000_000
        sleep_until(deadline)
        late.append(time.perf_counter_ns() - deadline)
    assert all(x >= 0 for x in late)
    assert sorted(late)[2] < 2_000_000, late      # median; the tail depends on the machine


def test_read_ahead_order_bounds_and_end() -> None:
    produced: list[int] = []

    def source() -> Iterator[int]:
        for i in range(100):
            produced.append(i)
            yield i

    with ReadAhead(source, max_items=10) as ahead:
        time.sleep(0.2)  # the behaviour under test: the reader thread gets time to run ahead
        assert len(produced) <= 11                  # bounded: 10 buffered + 1 being put
        got = list(ahead)
    assert got == [*range(100), PASS_END]


def test_read_ahead_bounds_bytes() -> None:
    produced: list[bytes] = []

    def source() -> Iterator[bytes]:
        for _ in range(50):
            produced.append(b"x" * 1000)
            yield produced[-1]

    with ReadAhead(source, max_items=1000, max_bytes=5000, size=len) as ahead:
        time.sleep(0.2)  # the behaviour under test: the reader thread gets time to run ahead
        assert len(produced) <= 6
        assert sum(1 for item in ahead if item is not PASS_END) == 50


def test_read_ahead_loops_with_pass_markers() -> None:
    with ReadAhead(lambda: iter("ab"), loop=True, max_items=4) as ahead:
        got = [ahead.get() for _ in range(9)]
    assert got == ["a", "b", PASS_END] * 3


def test_read_ahead_raises_source_error_in_consumer() -> None:
    def source() -> Iterator[int]:
        yield 1
        raise ValueError("corrupt chunk")

    with ReadAhead(source) as ahead:
        assert ahead.get() == 1
        with pytest.raises(ValueError, match="corrupt chunk"):
            ahead.get()


def test_read_ahead_close_stops_a_blocked_reader() -> None:
    def endless() -> Iterator[int]:
        i = 0
        while True:
            yield i
            i += 1

    before = threading.active_count()
    ahead = ReadAhead(endless, max_items=5)
    assert ahead.get() == 0
    ahead.close()
    assert not ahead._thread.is_alive()
    assert threading.active_count() == before


def test_play_publishes_in_order_on_time_and_loops() -> None:
    gaps_ns = [0, 2_000_000, 3_000_000, 1_000_000, 4_000_000]
    stamps = [1_000 + sum(gaps_ns[:i + 1]) for i in range(len(gaps_ns))]
    clock = PlaybackClock(origin_ns=stamps[0])
    got: list[tuple[int, int]] = []
    restarts: list[int] = []
    played = play(lambda: iter(stamps), lambda s: got.append((s, time.perf_counter_ns())),
                  lambda s: s, clock, on_pass=lambda: restarts.append(len(got)))
    assert played == len(stamps) and [s for s, _ in got] == stamps and restarts == [0]
    wall = [t - got[0][1] for _, t in got]
    for w, s in zip(wall, stamps, strict=True):
        assert w >= s - stamps[0] - 200_000            # never early (beyond start jitter)
    assert wall[-1] < (stamps[-1] - stamps[0]) + 50_000_000

    looped: list[int] = []

    class Stop(Exception):
        pass

    def publish(s: int) -> None:
        looped.append(s)
        if len(looped) == 7:
            raise Stop

    with pytest.raises(Stop):
        play(lambda: iter([5, 6, 7]), publish, lambda s: s, PlaybackClock(origin_ns=5),
             loop=True)
    assert looped == [5, 6, 7, 5, 6, 7, 5]


def test_play_empty_source_and_empty_loop_terminate() -> None:
    clock = PlaybackClock(origin_ns=0)
    assert play(lambda: iter([]), lambda s: None, lambda s: s, clock) == 0
    assert play(lambda: iter([]), lambda s: None, lambda s: s, clock, loop=True) == 0


def test_gil_switching_is_restored() -> None:
    old = sys.getswitchinterval()
    with fine_gil_switching(0.0001):
        assert sys.getswitchinterval() <= 0.0001
    assert sys.getswitchinterval() == old


def test_realtime_thread_off_or_refused_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    with realtime_thread(0) as on:
        assert on is False
    warnings: list[str] = []

    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with realtime_thread(10, warnings.append) as on:
        assert on is False
    assert warnings and "real-time priority 10" in warnings[0]


def test_a_burst_right_after_a_seek_plays_from_the_seek() -> None:
    """Paused: a seek and, before the play loop has taken it, a burst of one: the burst waits for
    the seek and publishes the message at the seek point (it returned 0 at once, seeing the seek
    pending, on a CI run: `test_player_services`)."""
    from microdubins_ros.bag.playback import PlaybackControl
    stamps = [1_000 + k * 1_000_000_000 for k in range(20)]  # 1 s apart: nothing due by itself
    clock = PlaybackClock(origin_ns=stamps[0])
    control = PlaybackControl(clock, paused=True)
    got: list[int] = []
    thread = threading.Thread(target=play, daemon=True, kwargs=dict(
        messages=lambda: iter(stamps), publish=got.append, log_time=lambda s: s, clock=clock,
        control=control, seek_source=lambda ns: iter([s for s in stamps if s >= ns])))
    thread.start()
    try:
        assert control.burst(2) == 2 and got == stamps[:2]
        for k in (10, 5, 15):
            control.seek(stamps[k])
            assert control.burst(1) == 1, got     # at once: the seek is still pending here
            assert got[-1] == stamps[k], got
    finally:
        control.stop()
        thread.join(5)
    assert not thread.is_alive()

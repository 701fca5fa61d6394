"""Replay timing without ROS: bag log times mapped to monotonic wall times (integer ns) at a
rate, an accurate sleep, and a read-ahead thread so the publishing loop never parses.

Timing: :func:`sleep_until` sleeps in slices until ``spin_ns`` (0.5 ms) before the deadline,
then busy-waits on ``time.perf_counter_ns`` (``time.sleep`` alone overshoots by 0.05-1 ms).

Reading: :class:`ReadAhead` iterates the bag in a background thread into a buffer bounded
by message count and bytes. Parsing a new MCAP chunk (decompression plus record parsing in
Python) takes milliseconds; done on the publishing thread it delayed the next publish by
that much. Because both threads share the GIL, :func:`fine_gil_switching` lowers the
interpreter's switch interval while playing, so the publisher gets the GIL back within
~0.1 ms when it wakes up while the reader is parsing.
"""
from __future__ import annotations

import contextlib
import functools
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Generic, TypeVar

SPIN_NS = 500_000          # busy-wait the last 0.5 ms
SLICE_NS = 10_000_000      # coarse sleeps at most 10 ms (the `between` hook runs each slice)
SWITCH_INTERVAL_S = 0.0001  # GIL switch interval while playing (CPython default: 5 ms)

T = TypeVar("T")


@dataclass
class PlaybackClock:
    """Bag time ``origin_ns`` plays at wall time ``start()``; ``rate`` scales every gap.

    All times are integer nanoseconds of ``now_ns`` (``time.perf_counter_ns``).
    :meth:`reanchor` (a rate change, a resume) maps a given bag time to now from then on."""

    origin_ns: int
    rate: float = 1.0
    now_ns: Callable[[], int] = time.perf_counter_ns
    _wall0: int = field(default=0, init=False)
    _bag0: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError("rate must be > 0")
        self._bag0 = self.origin_ns

    def start(self) -> None:
        """Start (or restart, when looping) playback at the current wall time."""
        self.reanchor(self.origin_ns)

    def reanchor(self, bag_ns: int) -> None:
        """From now on, bag time ``bag_ns`` is now."""
        self._wall0, self._bag0 = self.now_ns(), bag_ns

    def target_ns(self, log_time_ns: int) -> int:
        """Wall time (``now_ns`` clock) at which a message of this log time is due."""
        offset = log_time_ns - self._bag0
        return self._wall0 + (offset if self.rate == 1.0 else int(offset / self.rate))

    def bag_time_ns(self) -> int:
        """The bag time that corresponds to now (for /clock)."""
        elapsed = self.now_ns() - self._wall0
        return self._bag0 + (elapsed if self.rate == 1.0 else int(elapsed * self.rate))


MAX_RATE = 1e6


class PlaybackControl:
    """Pause, resume, rate, play-next, burst, seek and stop for a :func:`play` in progress, from
    any thread (services, keyboard); what rosbag2's player offers. While paused the bag time
    stands still; :meth:`play_next` publishes the next message at once and moves the bag time to
    it, :meth:`burst` does so for N; a rate change keeps the current bag time; :meth:`seek` moves
    the bag time (paused or not) and playback goes on from the first message at or after it;
    :meth:`stop` ends the playback. ``on_change(text)`` hears each change."""

    def __init__(self, clock: PlaybackClock, paused: bool = False,
                 on_change: Callable[[str], None] | None = None) -> None:
        self.clock = clock
        self._cond = threading.Condition()
        self._paused = bool(paused)
        self._paused_at = clock.origin_ns
        self._generation = 0            # bumped on every change: a waiting publisher re-plans
        self._next_wanted = 0           # play_next requests not yet served
        self._served = 0                # messages published for play_next
        self._finished = False
        self.played = 0                 # messages published so far (set by play())
        self._on_change = on_change or (lambda text: None)
        self._seek_to: int | None = None   # a seek play() has not acted on yet
        self._seeks = 0                     # seeks requested so far (a burst ends at a new one)
        self._stopped = False
        self.end_ns: int | None = None     # last bag time played (None: the end); the player reads it

    # ---- the controls ------------------------------------------------------------------
    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def rate(self) -> float:
        return self.clock.rate

    def pause(self) -> None:
        with self._cond:
            if not self._paused:
                self._paused_at = self.clock.bag_time_ns()
                self._paused = True
                self._changed()
        self._on_change("Pausing play.")

    def resume(self) -> None:
        with self._cond:
            if self._paused:
                self.clock.reanchor(self._paused_at)
                self._paused = False
                self._changed()
        self._on_change("Resuming play.")

    def toggle_paused(self) -> None:
        (self.resume if self._paused else self.pause)()

    def set_rate(self, rate: float) -> bool:
        """False (nothing changes) unless 0 < rate <= 1e6."""
        if not (isinstance(rate, (int, float)) and 0 < rate <= MAX_RATE):
            self._on_change(f"Failed to set rate to invalid value {rate}")
            return False
        with self._cond:
            if not self._paused:
                self.clock.reanchor(self.clock.bag_time_ns())
            self.clock.rate = float(rate)
            self._changed()
        self._on_change(f"Set rate to {rate:g}")
        return True

    def play_next(self, timeout: float = 5.0) -> bool:
        """While paused: publish the next message now; True once it was published (False
        when not paused, or nothing is left)."""
        with self._cond:
            if not self._paused or self._finished:
                return False
            target = self._served + self._next_wanted + 1
            self._next_wanted += 1
            self._changed()
            self._cond.wait_for(lambda: self._served >= target or self._finished
                                or not self._paused, timeout)
            if self._served >= target:
                return True
            self._next_wanted = max(0, self._next_wanted - 1)
            return False

    def burst(self, count: int, timeout: float = 60.0) -> int:
        """While paused: publish the next ``count`` messages at once (0: all that are left), as
        rosbag2's ``burst``; how many were published (0 when not paused)."""
        with self._cond:
            if not self._paused or self._finished or self._stopped:
                return 0
            want = count if count > 0 else 1 << 62
            before, seeks = self._served, self._seeks   # a seek still pending is served first
            target = self._served + self._next_wanted + want
            self._next_wanted += want
            self._changed()
            self._cond.wait_for(lambda: self._served >= target or self._finished or not self._paused
                                or self._stopped or self._seeks != seeks, timeout)
            self._next_wanted = max(0, self._next_wanted - max(0, target - self._served))
            return self._served - before

    def seek(self, bag_ns: int) -> None:
        """Go on from bag time ``bag_ns`` (the first message at or after it is next): paused, the
        bag time stands there; playing, it runs on from there."""
        with self._cond:
            self._seek_to = int(bag_ns)
            self._seeks += 1
            self._next_wanted = 0
            if self._paused:
                self._paused_at = int(bag_ns)
            else:
                self.clock.reanchor(int(bag_ns))
            self._changed()
        self._on_change(f"Seeking to {bag_ns / 1e9:.9f}")

    def take_seek(self) -> int | None:
        """The bag time of a seek requested since the last call (for play()), or None."""
        with self._cond:
            seek, self._seek_to = self._seek_to, None
            return seek

    def stop(self) -> None:
        """End the playback (play() returns), as rosbag2's ``stop``."""
        with self._cond:
            self._stopped = True
            self._changed()
        self._on_change("Stopping play.")

    @property
    def stopped(self) -> bool:
        return self._stopped

    def bag_time_ns(self) -> int:
        """Bag time now (stands still while paused)."""
        return self._paused_at if self._paused else self.clock.bag_time_ns()

    # ---- used by play() ----------------------------------------------------------------
    def _changed(self) -> None:
        self._generation += 1
        self._cond.notify_all()

    def started(self) -> None:
        """The clock (re)started: a paused playback stands at its origin."""
        with self._cond:
            if self._paused:
                self._paused_at = self.clock.origin_ns

    def finish(self) -> None:
        with self._cond:
            self._finished = True
            self._changed()

    def wait_due(self, log_time_ns: int, between: Callable[[], None] | None) -> bool:
        """Wait until a message of this log time is due (or asked for by play_next); True if
        it is published for play_next (call :meth:`published` after publishing it)."""
        while True:
            with self._cond:
                if self._stopped or self._seek_to is not None:
                    return False      # play() looks at the control before publishing
                if self._paused:
                    if self._next_wanted:
                        self._next_wanted -= 1
                        self._paused_at = log_time_ns
                        return True
                    self._cond.wait(SLICE_NS / 1e9)
                    generation = -1
                else:
                    generation = self._generation
                    deadline = self.clock.target_ns(log_time_ns)
            if between is not None:
                between()
            if generation < 0:
                continue
            now = self.clock.now_ns()
            remaining = deadline - now
            if remaining <= 0:
                return False
            if remaining > SPIN_NS:
                with self._cond:
                    if generation == self._generation:
                        self._cond.wait(min(SLICE_NS, remaining - SPIN_NS) / 1e9)
                continue
            while self.clock.now_ns() < deadline and generation == self._generation:
                pass
            if generation == self._generation:
                return False

    def published(self) -> None:
        with self._cond:
            self._served += 1
            self._cond.notify_all()


def sleep_until(deadline_ns: int, now_ns: Callable[[], int] = time.perf_counter_ns,
                between: Callable[[], None] | None = None, spin_ns: int = SPIN_NS,
                slice_ns: int = SLICE_NS, sleep: Callable[[float], None] = time.sleep) -> None:
    """Sleep until ``deadline_ns``: coarse sleeps (``between`` runs before each) until
    ``spin_ns`` before it, then a busy-wait on ``now_ns``."""
    while True:
        remaining = deadline_ns - now_ns()
        if remaining <= 0:
            return
        if remaining > spin_ns:
            if between is not None:
                between()
                remaining = deadline_ns - now_ns()
            if remaining > spin_ns:
                sleep(min(slice_ns, remaining - spin_ns) / 1e9)
                continue
        while now_ns() < deadline_ns:
            pass
        return


@contextmanager
def fine_gil_switching(interval_s: float = SWITCH_INTERVAL_S) -> Iterator[None]:
    """Lower ``sys.setswitchinterval`` for the block (restored after)."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(min(old, interval_s))
    try:
        yield
    finally:
        sys.setswitchinterval(old)


@contextmanager
def realtime_thread(priority: int, warn: Callable[[str], None] | None = None) -> Iterator[bool]:
    """Run the calling thread under SCHED_FIFO ``priority`` (1-99) for the block, so other
    processes cannot preempt the publishing loop; threads started earlier keep their policy.
    Needs CAP_SYS_NICE (or an rtprio limit); without it ``warn`` is told and nothing changes.
    Yields whether it is in effect. ``priority`` 0 = off."""
    if not priority:
        yield False
        return
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, ValueError) as exc:
        if warn is not None:
            warn(f"cannot use real-time priority {priority}: {exc}")
        yield False
        return
    try:
        yield True
    finally:
        try:
            os.sched_setscheduler(0, old_policy, old_param)
        except OSError:
            pass


class PassEnd:
    """Marker yielded by :class:`ReadAhead` after each complete pass over the source."""

    def __repr__(self) -> str:
        return "PASS_END"


PASS_END = PassEnd()


class ReadAhead(Generic[T]):
    """Iterate ``source()`` in a daemon thread, ahead of the consumer.

    The buffer holds at most ``max_items`` items and (beyond the first item) ``max_bytes``
    bytes as counted by ``size``. With ``loop`` the source is read again and again; each
    pass ends with :data:`PASS_END`. An exception in the thread is raised by :meth:`get`.
    Use as a context manager (or call :meth:`close`) so the thread always stops.
    """

    def __init__(self, source: Callable[[], Iterable[T]], *, loop: bool = False,
                 max_items: int = 20_000, max_bytes: int = 64 << 20,
                 size: Callable[[T], int] = lambda item: 0) -> None:
        self._source = source
        self._loop = loop
        self._max_items = max(1, max_items)
        self._max_bytes = max_bytes
        self._size = size
        self._buffer: deque[tuple[T | PassEnd, int]] = deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self._finished = False
        self._error: BaseException | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="bag-read-ahead", daemon=True)
        self._thread.start()

    def __enter__(self) -> ReadAhead[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _full(self) -> bool:
        return bool(self._buffer) and (len(self._buffer) >= self._max_items
                                       or self._bytes >= self._max_bytes)

    def _low(self) -> bool:
        return (len(self._buffer) <= self._max_items // 2
                and self._bytes <= self._max_bytes // 2)

    def _put(self, item: T | PassEnd, nbytes: int) -> bool:
        with self._cond:
            if self._full():          # full: wait until half empty, then refill in one go
                while not self._low() and not self._stop:
                    self._cond.wait()
            if self._stop:
                return False
            self._buffer.append((item, nbytes))
            self._bytes += nbytes
            self._cond.notify_all()
            return True

    def _run(self) -> None:
        size = self._size
        try:
            while True:
                for item in self._source():
                    if not self._put(item, size(item)):
                        return
                if not self._put(PASS_END, 0) or not self._loop:
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            with self._cond:
                self._error = exc
        finally:
            with self._cond:
                self._finished = True
                self._cond.notify_all()

    def get(self) -> T | PassEnd | None:
        """The next item, :data:`PASS_END`, or None when the source is exhausted."""
        with self._cond:
            while not self._buffer:
                if self._finished:
                    if self._error is not None:
                        raise self._error
                    return None
                self._cond.wait()
            item, nbytes = self._buffer.popleft()
            self._bytes -= nbytes
            if self._low() or not self._buffer:
                self._cond.notify_all()
            return item

    def __iter__(self) -> Iterator[T | PassEnd]:
        while True:
            item = self.get()
            if item is None:
                return
            yield item

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread (it finishes the item it is reading) and wait for it."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)


def play(messages: Callable[[], Iterable[T]], publish: Callable[[T], None],
         log_time: Callable[[T], int], clock: PlaybackClock, *, loop: bool = False,
         between: Callable[[], None] | None = None, on_pass: Callable[[], None] | None = None,
         max_items: int = 20_000, max_bytes: int = 64 << 20,
         size: Callable[[T], int] = lambda item: 0, realtime_priority: int = 0,
         warn: Callable[[str], None] | None = None,
         control: PlaybackControl | None = None,
         seek_source: Callable[[int], Iterable[T]] | None = None) -> int:
    """Publish every item of ``messages()`` at ``clock.target_ns(log_time(item))``; returns
    how many. A :class:`ReadAhead` thread reads; this thread only sleeps and publishes.
    ``between`` runs during sleeps and before each publish (the /clock publisher);
    ``on_pass`` after each (re)start of the clock. With ``loop`` it plays until interrupted
    (or a pass turns out empty). ``realtime_priority`` > 0 runs this thread (not the reader)
    under SCHED_FIFO, see :func:`realtime_thread`. With ``control`` (built on ``clock``) the
    playback can be paused, resumed, stepped, re-rated, stopped and (with ``seek_source(bag_ns)``,
    the messages from that bag time on) moved while it runs; after a seek the pass goes on from
    there, the next loop pass starts over with ``messages()``."""
    played = 0
    reads: list[ReadAhead[T]] = []

    def reader(first: Callable[[], Iterable[T]]) -> ReadAhead[T]:
        passes = [0]

        def source() -> Iterable[T]:       # the first pass from ``first``, the next ones in full
            passes[0] += 1
            return first() if passes[0] == 1 else messages()
        reads.append(ReadAhead(source, loop=loop, max_items=max_items, max_bytes=max_bytes, size=size))
        return reads[-1]

    def close_readers() -> None:
        for r in reads:
            r.close()

    with fine_gil_switching(), contextlib.ExitStack() as cleanup, \
            realtime_thread(realtime_priority, warn):
        cleanup.callback(close_readers)
        source = reader(messages)
        item = source.get()        # the clock starts once the first item is at hand
        clock.start()
        if control is not None:
            control.started()
        if on_pass is not None:
            on_pass()
        pass_start = 0
        while item is not None:
            if item is PASS_END:
                if not loop or played == pass_start:
                    break
                pass_start = played
                item = source.get()
                clock.start()
                if control is not None:
                    control.started()
                if on_pass is not None:
                    on_pass()
                continue
            if control is None:
                sleep_until(clock.target_ns(log_time(item)), between=between)  # type: ignore[arg-type]
                stepped = False
            else:
                stepped = control.wait_due(log_time(item), between)  # type: ignore[arg-type]
                if control.stopped:
                    break
                seek = control.take_seek()
                if seek is not None:
                    if seek_source is None:     # nowhere to read from: wait for this one again
                        continue
                    source.close()
                    source = reader(functools.partial(seek_source, seek))
                    item = source.get()
                    continue
            if between is not None:
                between()
            publish(item)          # type: ignore[arg-type]
            played += 1
            if control is not None:
                control.played = played
            if stepped:
                control.published()  # type: ignore[union-attr]
            item = source.get()
    if control is not None:
        control.finish()
    return played

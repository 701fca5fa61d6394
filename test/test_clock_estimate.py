"""core.clock_estimate: the sim clock a node's executor could not read while a thread held the GIL."""
from __future__ import annotations

from microdubins_ros.core.clock_estimate import ClockEstimate

MS = 1_000_000


def ticks(est: ClockEstimate, rtf: float, wall_ms: range, sim0: int = 0) -> None:
    for w in wall_ms:
        est.sample(sim0 + int(rtf * w * MS), w * MS)


def test_extrapolates_at_the_recent_rate_from_the_newest_sample() -> None:
    est = ClockEstimate()
    assert est.now(0) is None and est.rate() == 0.0
    ticks(est, 20.0, range(0, 500, 10))                     # real-time factor 20, a tick per 10 ms
    assert abs(est.rate() - 20.0) < 1e-9
    # the executor stood still 100 ms after the last tick (490 ms): 2 s of sim time went by
    assert est.now(590 * MS) == int(20 * 490 * MS) + 2_000 * MS
    # the node's ROS time is the last tick it processed: the estimate is later
    assert est.ahead_of(int(20 * 490 * MS), 590 * MS) == int(20 * 590 * MS)


def test_a_paused_clock_does_not_run_on_and_a_stopped_one_runs_on_for_one_window_only() -> None:
    est = ClockEstimate(window=1.0)
    ticks(est, 1.0, range(0, 2000, 20), sim0=5_000 * MS)   # paused: the same stamp each tick
    est2 = ClockEstimate(window=1.0)
    for w in range(0, 2000, 20):
        est2.sample(5_000 * MS, w * MS)
    assert est2.rate() == 0.0 and est2.now(3_000 * MS) == 5_000 * MS
    # a clock whose messages stopped (the simulator died): at most one window of wall time added
    last = 5_000 * MS + 1_980 * MS
    assert est.now(60_000 * MS) == last + 1_000 * MS


def test_a_clock_that_went_back_is_followed_not_overridden() -> None:
    est = ClockEstimate()
    ticks(est, 10.0, range(0, 300, 10), sim0=100_000 * MS)
    # a /reset moved the node's ROS time back before a sample after the jump came: kept as is
    assert est.ahead_of(1_000 * MS, 300 * MS) == 1_000 * MS
    est.sample(1_000 * MS, 310 * MS)                          # the first sample after the jump
    est.sample(1_100 * MS, 320 * MS)
    assert est.rate() == 10.0 and est.now(320 * MS) == 1_100 * MS
    assert est.ahead_of(1_100 * MS, 330 * MS) == 1_200 * MS

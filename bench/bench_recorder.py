"""Recorder benchmark (run by hand): sustained zero-drop throughput vs a bare mcap loop, and
replay timing accuracy. Usage: ``python bench/bench_recorder.py [--quick] [--executor events]``.

Each case publishes raw CDR at a fixed rate from a child process to the real recorder node
(another child process) on loopback, then counts what the bag holds and how much CPU the
recorder process used while the publisher ran.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 40))

from bench_simulator import cpu_seconds  # noqa: E402
from executor_option import add_executor_option, use_executor  # noqa: E402


def child_env() -> dict[str, str]:
    """Environment of the child processes, read when each starts (``--executor`` changes it)."""
    return dict(os.environ, PYTHONPATH=str(ROOT))

PUBLISHER = r'''
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from geometry_msgs.msg import PoseArray, Pose
from rclpy.serialization import serialize_message
n_poses, rate, count, burst = (int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]),
                               int(sys.argv[4]))
rclpy.init(); node = rclpy.create_node("bench_pub")
pub = node.create_publisher(PoseArray, "/bench", QoSProfile(depth=1000,
      reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST))
data = serialize_message(PoseArray(poses=[Pose() for _ in range(n_poses)]))
waited = time.perf_counter() + 60
while pub.get_subscription_count() == 0:
    if time.perf_counter() > waited: sys.exit("no subscriber in 60 s")
    time.sleep(0.01)
time.sleep(0.5)
print("go", flush=True)
t0 = time.perf_counter()
publish = pub.publish
if burst <= 1:                      # steady: busy-wait each message's due time (one core)
    for i in range(count):
        target = t0 + i / rate
        while time.perf_counter() < target: pass
        publish(data)
else:                               # bursts of `burst` messages, sleeping in between
    for first in range(0, count, burst):
        delay = t0 + first / rate - time.perf_counter()
        if delay > 0: time.sleep(delay)
        for i in range(min(burst, count - first)):
            publish(data)
elapsed = time.perf_counter() - t0
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
print(f"{count} {elapsed:.4f} {len(data)}", flush=True)
time.sleep(0.3)
'''


QOS_DEPTH = 1000     # the recorder's default qos_depth; --qos-depth changes it
STOP_TIMEOUT = 60.0  # seconds a recorder may take to stop after SIGINT before it is SIGKILLed
HUNG = -1000         # Case.recorder_status of a recorder that had to be SIGKILLed
PATCH_SINK = False   # --patch-sink: run the recorder through PATCHED_RECORDER

#: rclpy's EventsExecutor (7.1.6) calls a subscription callback that takes (message, info)
#: with ONE argument, the (message, info) tuple, where the Python executors pass two: the
#: recorder then stops at its first message ("SystemError: null argument to internal
#: routine").  This runs the recorder with its per-topic callback made to accept both forms
#: (rclpy still sees the two-argument signature), the fix proposed in docs/benchmarks.md.
PATCHED_RECORDER = r'''
import inspect
from microdubins_ros.nodes import recorder
call = recorder._TopicSink.__call__
def tolerant(self, data, info=None):
    if info is None:
        data, info = data
    call(self, data, info)
tolerant.__signature__ = inspect.signature(call)
recorder._TopicSink.__call__ = tolerant
recorder.main()
'''


@dataclass
class Case:
    """One fixed-rate recording run."""

    published: int
    recorded: int
    seconds: float           # publishing time
    size: int                # message bytes
    recorder_cpu: float      # recorder CPU seconds from the first publish to 0.5 s after the last
    recorder_status: int     # the recorder's exit status (0: clean stop; HUNG: killed)

    @property
    def rate(self) -> float:
        return self.published / self.seconds


def _cpu(pid: int) -> float:
    try:
        return cpu_seconds(pid)
    except (OSError, IndexError, ValueError):
        return float("nan")


def record_case(n_poses: int, rate: float, count: int, burst: int = 1) -> Case:
    """Publish ``count`` messages at ``rate`` to a recorder process; what the bag holds."""
    from microdubins_ros.bag.reader import BagReader
    node = ["-c", PATCHED_RECORDER] if PATCH_SINK else ["-m", "microdubins_ros.nodes.recorder"]
    with tempfile.TemporaryDirectory() as tmp:
        bag, log = Path(tmp) / "b", Path(tmp) / "recorder.log"
        with open(log, "wb") as logfile:
            rec = subprocess.Popen([sys.executable, *node,
                                    "--ros-args", "-p", f"output:={bag}", "-p", "topics:=[/bench]",
                                    "-p", f"qos_depth:={QOS_DEPTH}"], env=child_env(),
                                   stdout=logfile, stderr=subprocess.STDOUT)
        try:
            pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(n_poses), str(rate),
                                    str(count), str(burst)], env=child_env(),
                                   stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            assert pub.stdout is not None
            if pub.stdout.readline().strip() != "go":   # subscribed, about to publish
                pub.wait()
                raise RuntimeError("the publisher saw no recorder; recorder log:\n"
                                   + log.read_text(errors="replace")[-2000:])
            cpu0 = _cpu(rec.pid)
            out = pub.communicate(timeout=300)[0].split()
            time.sleep(0.5)
            cpu1 = _cpu(rec.pid)
        finally:
            status = stop_recorder(rec)
        if status:
            print(f"  recorder exit status {status}, its last log line: "
                  f"{(log.read_text(errors='replace').strip().splitlines() or [''])[-1]}", flush=True)
        recorded = 0
        if status != HUNG:   # a SIGKILLed recorder leaves an unfinished file
            with BagReader(bag) as reader:
                recorded = reader.topics["/bench"].message_count if "/bench" in reader.topics else 0
    return Case(int(out[0]), recorded, float(out[1]), int(out[2]), cpu1 - cpu0, status)


def stop_recorder(rec: subprocess.Popen) -> int:
    """SIGINT, then SIGKILL after STOP_TIMEOUT; the exit status, or HUNG if it was killed."""
    rec.send_signal(signal.SIGINT)
    try:
        return rec.wait(timeout=STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        rec.kill()
        rec.wait()
        print(f"  recorder did not stop within {STOP_TIMEOUT:g} s of SIGINT: SIGKILLed", flush=True)
        return HUNG


def writer_loop(size: int, count: int) -> float:
    """Messages per second of our BagWriter.write (the recorder's per-message file work)."""
    from microdubins_ros.bag.qos import QosProfile
    from microdubins_ros.bag.writer import BagWriter
    data = bytes(size)
    with tempfile.TemporaryDirectory() as tmp:
        with BagWriter(Path(tmp) / "w") as w:
            t = w.add_topic("/bench", "geometry_msgs/msg/PoseArray", [QosProfile()])
            t0 = time.perf_counter()
            for i in range(count):
                w.write(t, data, i, i)
            return count / (time.perf_counter() - t0)


def bare_loop(size: int, count: int) -> float:
    """Messages per second of mcap.Writer alone writing the same bytes to a file."""
    from mcap.writer import CompressionType, Writer
    data = bytes(size)
    with tempfile.TemporaryDirectory() as tmp:
        with open(Path(tmp) / "bare.mcap", "wb") as f:
            w = Writer(f, chunk_size=768 * 1024, compression=CompressionType.NONE)
            w.start("ros2", "bare")
            s = w.register_schema("geometry_msgs/msg/PoseArray", "ros2msg", b"")
            c = w.register_channel("/bench", "cdr", s)
            t0 = time.perf_counter()
            for i in range(count):
                w.add_message(c, i, data, i)
            w.finish()
            return count / (time.perf_counter() - t0)


def sweep(n_poses: int, rates: list[float], seconds: float, burst_s: float = 0.0,
          stop_at_loss: bool = True) -> tuple[float, int, list[Case]]:
    """Highest rate with zero drops, the message size and every run; prints each run.
    ``burst_s`` > 0: the publisher sends rate * burst_s messages back to back every burst_s
    seconds and sleeps in between.  ``stop_at_loss``: no higher rate after a lossy one."""
    best, size, cases = 0.0, 0, []
    for rate in rates:
        count = int(rate * seconds)
        burst = max(1, int(rate * burst_s))
        case = record_case(n_poses, rate, count, burst)
        cases.append(case)
        size = case.size
        print(f"  poses={n_poses} target={rate:.0f}/s burst={burst} achieved={case.rate:.0f}/s "
              f"published={case.published} recorded={case.recorded} "
              f"drops={case.published - case.recorded} recorder CPU "
              f"{case.recorder_cpu / case.seconds:.2f} cores"
              + (f" (recorder exit status {case.recorder_status})" if case.recorder_status else ""),
              flush=True)
        if case.recorded == case.published:
            best = max(best, case.rate)
        elif stop_at_loss:
            break
    return best, size, cases


def replay_bag(folder: Path, n: int, n_poses: int) -> list[float]:
    """Write a bag of n PoseArray messages (``n_poses`` poses) with random 1-20 ms gaps;
    returns the gaps in seconds."""
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import serialize_message

    from microdubins_ros.bag.qos import QosProfile
    from microdubins_ros.bag.writer import BagWriter
    rng = random.Random(1)
    gaps = [rng.uniform(0.001, 0.02) for _ in range(n - 1)]
    with BagWriter(folder) as w:
        t = w.add_topic("/bench", "geometry_msgs/msg/PoseArray", [QosProfile()])
        stamp = 10**18
        data = serialize_message(PoseArray(poses=[Pose() for _ in range(n_poses)]))
        w.write(t, data, stamp, stamp)
        for g in gaps:
            stamp += int(g * 1e9)
            w.write(t, data, stamp, stamp)
    return gaps


def replay_timing(n: int, n_poses: int = 0, realtime: int = 0) -> list[float]:
    """|replayed gap - recorded gap| in ms, seen by a listener's DDS receive timestamps, for
    n messages with random 1-20 ms gaps (PoseArray with ``n_poses`` poses: 0 = one 28 kB
    chunk in all; 2000 = 112 kB each, a new 768 KiB chunk every 7 messages)."""
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "r"
        gaps = replay_bag(bag, n, n_poses)
        rclpy.init()
        node = rclpy.create_node("bench_listener")
        times: list[int] = []
        node.create_subscription(PoseArray, "/bench",
                                 lambda m, info: times.append(info["received_timestamp"]),
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
        proc = subprocess.Popen([sys.executable, "-m", "microdubins_ros.cli", "replay", str(bag),
                                 "--wait-for-subscribers", "--realtime-priority",
                                  str(realtime)], env=child_env(), stderr=subprocess.DEVNULL)
        try:
            while proc.poll() is None or len(times) < n:
                rclpy.spin_once(node, timeout_sec=0.01)
                if proc.poll() is not None and len(times) < n:
                    for _ in range(50):
                        rclpy.spin_once(node, timeout_sec=0.01)
                    break
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            node.destroy_node()
            rclpy.try_shutdown()
    recv = [(b - a) / 1e9 for a, b in zip(times, times[1:], strict=False)]
    return [abs(r - g) * 1e3 for r, g in zip(recv, gaps, strict=False)] if len(times) == n else []


def player_lateness(n: int, n_poses: int, realtime: int = 0,
                    read_ahead: bool = True) -> list[float]:
    """The player loop alone (no DDS): ms between each message's due time and the moment
    the loop hands it to publish, reading the bag through the read-ahead thread (or, with
    ``read_ahead=False``, inline on the same thread, as the player did before)."""
    from microdubins_ros.bag.playback import PlaybackClock, play, sleep_until
    from microdubins_ros.bag.reader import BagReader
    late: list[float] = []
    now = time.perf_counter_ns
    with tempfile.TemporaryDirectory() as tmp:
        replay_bag(Path(tmp) / "r", n, n_poses)
        with BagReader(Path(tmp) / "r") as bag:
            clock = PlaybackClock(origin_ns=bag.start_ns)
            if read_ahead:
                play(bag.messages,
                     lambda m: late.append((now() - clock.target_ns(m.log_time_ns)) / 1e6),
                     lambda m: m.log_time_ns, clock, size=lambda m: len(m.data),
                     realtime_priority=realtime, warn=print)
            else:
                clock.start()
                for m in bag.messages():
                    sleep_until(clock.target_ns(m.log_time_ns))
                    late.append((now() - clock.target_ns(m.log_time_ns)) / 1e6)
    return late


def percentiles(values: list[float]) -> str:
    spread = sorted(values)
    p = lambda q: spread[min(len(spread) - 1, int(q * len(spread)))]  # noqa: E731
    return f"p50 {p(0.5):.3f} ms, p99 {p(0.99):.3f} ms, max {spread[-1]:.3f} ms"


class StallWatch:
    """Context for timing numbers: a child process that sleeps 1 ms at a time and counts
    wake-ups later than 0.5 / 1 ms (CPU contention, vCPU steal) while a case runs."""

    SCRIPT = r'''
import sys, time
n = time.perf_counter_ns
late = [0, 0]
wakes = 0
end = n() + int(float(sys.argv[1]) * 1e9)
try:
    while n() < end:
        t = n(); time.sleep(0.001); d = n() - t - 1_000_000; wakes += 1
        late[0] += d > 500_000; late[1] += d > 1_000_000
except KeyboardInterrupt:
    pass
print(wakes, late[0], late[1], flush=True)
'''

    def __init__(self, seconds: float = 600.0) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", self.SCRIPT, str(seconds)],
                                     stdout=subprocess.PIPE, text=True)
        self.t0 = time.monotonic()
        self.result = ""

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        self.result = out

    def report(self) -> str:
        parts = self.result.split()
        if len(parts) != 3:
            return "stall watch: no result"
        wakes, late05, late1 = (int(x) for x in parts)
        return (f"meanwhile a 1 ms sleep loop woke >0.5 ms late {late05}x and >1 ms late "
                f"{late1}x in {wakes} sleeps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--cases", nargs="+", default=["small", "large", "replay"],
                        choices=["small", "large", "replay"])
    parser.add_argument("--small-rates", nargs="+", type=float,
                        default=[5000, 10000, 20000, 30000])
    parser.add_argument("--large-rates", nargs="+", type=float, default=[25, 50, 100, 150])
    parser.add_argument("--burst-ms", type=float, default=0.0,
                        help="small case: publish in bursts every this many ms (0: steady)")
    parser.add_argument("--qos-depth", type=int, default=QOS_DEPTH,
                        help="recorder qos_depth (default: the recorder's default, 1000)")
    parser.add_argument("--realtime-priority", type=int, default=0, metavar="P",
                        help="replay: also measure with the player under SCHED_FIFO P")
    add_executor_option(parser)
    parser.add_argument("--patch-sink", action="store_true",
                        help="run the recorder with the callback fix EventsExecutor needs "
                             "(PATCHED_RECORDER)")
    args = parser.parse_args()
    globals()["QOS_DEPTH"] = args.qos_depth
    globals()["PATCH_SINK"] = args.patch_sink
    print(f"recorder executor: {use_executor(args.executor)}"
          + (" (patched sink)" if args.patch_sink else ""))
    secs = 2.0 if args.quick else 5.0
    if "small" in args.cases:
        print("small messages (PoseArray, 1 pose):")
        small_rate, small_size, _ = sweep(1, args.small_rates, secs, args.burst_ms / 1e3)
        bare_small = bare_loop(small_size, 100_000)
        ours = writer_loop(small_size, 100_000)
        print(f"  best zero-drop {small_rate:.0f} msg/s; bare mcap loop {bare_small:.0f} msg/s;"
              f" ratio {small_rate / bare_small:.2f}; BagWriter.write alone {ours:.0f} msg/s "
              f"(ratio {ours / bare_small:.2f})")
    if "large" in args.cases:
        print("large messages (PoseArray, 18724 poses = ~1 MB):")
        large_rate, large_size, _ = sweep(18724, args.large_rates, secs)
        bare_large = bare_loop(large_size, 300)
        ours_large = writer_loop(large_size, 300)
        mb = large_size / 1e6
        print(f"  best zero-drop {large_rate * mb:.0f} MB/s; bare mcap loop "
              f"{bare_large * mb:.0f} MB/s; ratio {large_rate / bare_large:.2f}; BagWriter alone "
              f"{ours_large * mb:.0f} MB/s (ratio {ours_large / bare_large:.2f})")
    if "replay" not in args.cases:
        return
    for n_poses, label in [(0, "empty PoseArray, one chunk"),
                           (2000, "112 kB PoseArray, a new chunk every 7 messages")]:
        print(f"replay timing (500 messages, {label}, random 1-20 ms gaps, rate 1):")
        for rt in ([0, args.realtime_priority] if args.realtime_priority else [0]):
            how = f"--realtime-priority {rt}" if rt else "default scheduling"
            stalls = StallWatch()
            spread = replay_timing(500, n_poses, rt)
            late = player_lateness(500, n_poses, rt)
            stalls.stop()
            print(f"  {how}: listener |gap error| {percentiles(spread)}" if spread
                  else f"  {how}: listener missed messages")
            print(f"  {how}: player loop alone (no DDS), publish lateness {percentiles(late)}")
            print(f"  ({stalls.report()})")
        if n_poses:
            late = player_lateness(500, n_poses, args.realtime_priority, read_ahead=False)
            how = f"--realtime-priority {args.realtime_priority}, " \
                if args.realtime_priority else ""
            print(f"  {how}player loop alone, NO read-ahead (reading inline, as before): "
                  f"publish lateness {percentiles(late)}")


if __name__ == "__main__":
    main()

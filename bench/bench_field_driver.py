"""Field driver timing through a pty: (line written − command stamp) at real time, and the
latency from a /field commander's SIGKILL to the field 0 line.

Run by hand (not a test)::

    timeout 900 .venv/bin/python bench/bench_field_driver.py --commands 1000 --kills 20 --early-kills 20 \
        [--write docs/benchmarks.md]

One driver process (``python -m microdubins_ros.nodes.field_driver``, system time, no
acknowledgement) writes to the fake amplifier of ``test/test_field_driver.py`` (a pty read by a
thread that timestamps every line).  The commands are streamed like a planner at 100 Hz: each
published ``--lead`` s before its stamp.  "written" is the stamp of the driver's /field/applied
echo (the ROS-clock instant its write returned); "read" is when the fake device read the line.
Each kill trial starts a commander process (field on), SIGKILLs it and times the field 0 line
on the device.  Figures go to stdout, and with ``--write`` to the "Field driver" section.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for sub in ("test", "bench", ""):
    sys.path.insert(0, str(ROOT / sub))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))

from bench_common import write_section  # noqa: E402
from test_field_driver import COMMANDER, Commander, FakeDevice  # noqa: E402

from helpers import PYTHON, Processes, stop, wait_for_line, wait_until  # noqa: E402

BEGIN, END = "<!-- field_driver:begin -->", "<!-- field_driver:end -->"


def percentiles(ns: list[int]) -> str:
    """median / p99 / max of nanosecond samples, in ms."""
    ms = sorted(x / 1e6 for x in ns)
    p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]
    return f"{statistics.median(ms):.3f} / {p99:.3f} / {ms[-1]:.3f}"


def stream(cmd: Commander, device: FakeDevice, n: int, period: float, lead: float) -> tuple[list[int], list[int], int]:
    """Publish ``n`` commands ``period`` apart, each ``lead`` s before its stamp; (written − stamp,
    read − stamp) [ns] of each line, and how many commands got no line (skipped: a later one was
    due too when the writer woke, or lost)."""
    start, a0 = len(device.lines), len(cmd.applied)
    stamp_of: dict[float, int] = {}
    t0 = time.time_ns() + int(lead * 1e9)
    for k in range(n):
        stamp = t0 + int(k * period * 1e9)
        while time.time_ns() < stamp - int(lead * 1e9):
            time.sleep(0.0005)
        bz = (1e-3 + 1e-6 * k) * (1 if k % 2 else -1)
        cmd.command(bz, stamp)
        stamp_of[bz] = stamp
    last = bz
    assert wait_until(lambda: any(v == last for _, v in cmd.applied[a0:]), 10.0), "the last command was not written"
    assert wait_until(lambda: f"BZ {last:.6e}" in device.texts(start), 5.0)
    applied = [(t, v) for t, v in cmd.applied[a0:] if v in stamp_of]
    written = [t - stamp_of[v] for t, v in applied]
    by_text = {f"BZ {v:.6e}": s for v, s in stamp_of.items()}
    read = [t - by_text[x] for t, x in device.lines[start:] if x in by_text]
    return written, read, n - len(applied)


def kill_trials(procs: Processes, device: FakeDevice, trials: int, alive: float) -> list[float]:
    """SIGKILL → field 0 line [ms] for ``trials`` commander processes, each killed once it has
    commanded for ``alive`` s (0: as soon as its first command is written)."""
    out = []
    for k in range(trials):
        start = len(device.lines)
        plan = ["0.002@0", *([f"0.003@{alive}"] if alive else []), f"0.004@{alive + 5}"]  # the last one pending
        commander = procs.start([PYTHON, "-c", COMMANDER, *plan])
        wait_for_line(commander, "commander: published", 30)
        assert wait_until(lambda start=start: ("BZ 3.000000e-03" if alive else "BZ 2.000000e-03")
                          in [x for _, x in device.lines[start:]], 10)
        on = len(device.lines)
        killed = time.time_ns()
        commander.kill()
        got = wait_until(lambda on=on: next((t for t, x in device.lines[on:] if x == "BZ 0.000000e+00"), None), 5.0)
        assert got is not None, "no field 0 after the kill"
        out.append((got - killed) / 1e6)
        commander.wait(5)
        print(f"  kill {k + 1}: {out[-1]:.1f} ms", flush=True)
    return out


def start_driver(procs: Processes, device: FakeDevice, priority: int) -> subprocess.Popen[str]:
    """A driver on ``device`` (node ``bench_field_driver_<priority>``), once active."""
    driver = procs.start([PYTHON, "-m", "microdubins_ros.nodes.field_driver", "--ros-args",
                          "-p", f"port:={device.path}", "-p", f"realtime_priority:={priority}",
                          "-p", "keepalive_rate:=0.0",  # keep-alive repeats would blur the read latencies
                          "-r", f"__node:=bench_field_driver_{priority}"])
    wait_for_line(driver, "active: applying", 30)
    return driver


def row(what: str, ns: list[int]) -> str:
    return f"| {what} | " + " | ".join(percentiles(ns).split(" / ")) + " |"


def kill_row(what: str, ms: list[float]) -> str:
    return f"| {what}, {len(ms)} trials | {statistics.median(ms):.1f} | — | {max(ms):.1f} |" if ms else ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=1000)
    parser.add_argument("--period", type=float, default=0.01, help="s between command stamps (100 Hz)")
    parser.add_argument("--lead", type=float, default=0.1, help="s a command is published before its stamp")
    parser.add_argument("--kills", type=int, default=20, help="commanders killed after 0.5 s")
    parser.add_argument("--early-kills", type=int, default=20, help="killed right after the first command")
    parser.add_argument("--priorities", type=int, nargs="+", default=[0, 50],
                        help="the driver's realtime_priority, one streaming run each (kills: the first)")
    parser.add_argument("--write", metavar="MD", help="replace/append the section of this Markdown file")
    a = parser.parse_args()
    device = FakeDevice(ack=False)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    rows, notes, kills, early = [], [], [], []
    try:
        with Processes() as procs:
            cmd = Commander("bench_field_commander")
            try:
                for i, priority in enumerate(a.priorities):
                    driver = start_driver(procs, device, priority)
                    assert wait_until(lambda: cmd.field.get_subscription_count() > 0, 20)
                    stream(cmd, device, 50, a.period, a.lead)  # warm-up, not counted
                    written, read, missing = stream(cmd, device, a.commands, a.period, a.lead)
                    load = os.getloadavg()[0]
                    scheduler = " (SCHED_FIFO)" if priority else " (normal scheduler)"
                    name = f"realtime_priority {priority}{scheduler}"
                    print(f"{name}: written - stamp {percentiles(written)}; read - stamp {percentiles(read)}; "
                          f"early {sum(w < 0 for w in written)}, without an echo {missing}, load {load:.2f}",
                          flush=True)
                    rows += [row(f"{name}: line written − command stamp [ms]", written),
                             row(f"{name}: line read by the device − command stamp [ms]", read)]
                    notes.append(f"{name}: {sum(w < 0 for w in written)} early writes, {missing} commands without a "
                                 f"/field/applied echo, 1-min load average {load:.2f} at the end.")
                    if i == 0:
                        kills = kill_trials(procs, device, a.kills, 0.5)
                        print("commanders killed right after their first command:")
                        early = kill_trials(procs, device, a.early_kills, 0.0)
                    stop(driver)
                    assert wait_until(lambda: cmd.field.get_subscription_count() == 0, 10)
            finally:
                cmd.close()
    finally:
        device.close()
    rows += [kill_row("commander SIGKILL after 0.5 s of commanding → field 0 line read [ms]", kills),
             kill_row("commander SIGKILL right after its first command → field 0 line read [ms]", early)]
    body = "\n".join([
        "## Field driver (issue 11, part 4)",
        "",
        f"`timeout 900 .venv/bin/python bench/bench_field_driver.py --commands {a.commands} --kills {a.kills} "
        f"--early-kills {a.early_kills} --priorities {' '.join(map(str, a.priorities))}` on {commit} "
        f"(Python {platform.python_version()}, {os.cpu_count()} cores shared with other sessions' test runs).",
        "The driver (system time, default template, no acknowledgement) writes to a pty read by a thread of the",
        f"bench; {a.commands} commands {a.period * 1e3:g} ms apart, each published {a.lead * 1e3:g} ms before its "
        "stamp; \"written\" is the /field/applied stamp (the instant the write returned).",
        "",
        "| Measure | median | p99 | max |",
        "|---|---|---|---|",
        *[r for r in rows if r],
        "",
        *notes,
        f"Kill trials (ms): {', '.join(f'{k:.0f}' for k in kills)}; right after the first command: "
        f"{', '.join(f'{k:.0f}' for k in early)}.",
    ])
    print("\n" + body)
    if a.write:
        write_section(a.write, body, BEGIN, END)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

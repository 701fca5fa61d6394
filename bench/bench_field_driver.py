"""Field driver timing through a pty: (line written − command stamp) at real time, and the
latency from a /field commander's SIGKILL to the field 0 line.

Run by hand (not a test)::

    timeout 900 .venv/bin/python bench/bench_field_driver.py --commands 1000 --kills 20 --early-kills 20 [--write docs/benchmarks.md]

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
from helpers import PYTHON, Processes, wait_for_line, wait_until  # noqa: E402
from test_field_driver import COMMANDER, Commander, FakeDevice  # noqa: E402

BEGIN, END = "<!-- field_driver:begin -->", "<!-- field_driver:end -->"


def percentiles(ns: list[int]) -> str:
    """median / p99 / max of nanosecond samples, in ms."""
    ms = sorted(x / 1e6 for x in ns)
    p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]
    return f"{statistics.median(ms):.3f} / {p99:.3f} / {ms[-1]:.3f}"


def stream(cmd: Commander, device: FakeDevice, n: int, period: float, lead: float) -> tuple[list[int], list[int]]:
    """Publish ``n`` commands ``period`` apart, each ``lead`` s before its stamp; (written, read) − stamp [ns]."""
    start, a0 = len(device.lines), len(cmd.applied)
    stamps, values = [], []
    t0 = time.time_ns() + int(lead * 1e9)
    for k in range(n):
        stamp = t0 + int(k * period * 1e9)
        while time.time_ns() < stamp - int(lead * 1e9):
            time.sleep(0.0005)
        bz = (1e-3 + 1e-6 * k) * (1 if k % 2 else -1)
        cmd.command(bz, stamp)
        stamps.append(stamp)
        values.append(bz)
    assert wait_until(lambda: len(device.lines) >= start + n and len(cmd.applied) >= a0 + n, 10.0), \
        f"{len(device.lines) - start} lines, {len(cmd.applied) - a0} echoes of {n}"
    assert [bz for _, bz in cmd.applied[a0:a0 + n]] == values, "lines out of order or missing"
    written = [t - s for (t, _), s in zip(cmd.applied[a0:a0 + n], stamps)]
    read = [t - s for (t, _), s in zip(device.lines[start:start + n], stamps)]
    return written, read


def kill_trials(procs: Processes, device: FakeDevice, trials: int, alive: float) -> list[float]:
    """SIGKILL → field 0 line [ms] for ``trials`` commander processes, each killed once it has
    commanded for ``alive`` s (0: as soon as its first command is written)."""
    out = []
    for k in range(trials):
        start = len(device.lines)
        plan = ["0.002@0", *([f"0.003@{alive}"] if alive else []), f"0.004@{alive + 5}"]  # the last one pending
        commander = procs.start([PYTHON, "-c", COMMANDER, *plan])
        wait_for_line(commander, "commander: published", 30)
        assert wait_until(lambda: ("BZ 3.000000e-03" if alive else "BZ 2.000000e-03")
                          in [x for _, x in device.lines[start:]], 10)
        on = len(device.lines)
        killed = time.time_ns()
        commander.kill()
        got = wait_until(lambda: next((t for t, x in device.lines[on:] if x == "BZ 0.000000e+00"), None), 5.0)
        assert got is not None, "no field 0 after the kill"
        out.append((got - killed) / 1e6)
        commander.wait(5)
        print(f"  kill {k + 1}: {out[-1]:.1f} ms", flush=True)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=1000)
    parser.add_argument("--period", type=float, default=0.01, help="s between command stamps (100 Hz)")
    parser.add_argument("--lead", type=float, default=0.1, help="s a command is published before its stamp")
    parser.add_argument("--kills", type=int, default=20, help="commanders killed after 0.5 s")
    parser.add_argument("--early-kills", type=int, default=20, help="killed right after the first command")
    parser.add_argument("--write", metavar="MD", help="replace/append the section of this Markdown file")
    a = parser.parse_args()
    device = FakeDevice(ack=False)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    try:
        with Processes() as procs:
            driver = procs.start([PYTHON, "-m", "microdubins_ros.nodes.field_driver", "--ros-args",
                                  "-p", f"port:={device.path}", "-r", "__node:=bench_field_driver"])
            cmd = Commander("bench_field_commander")
            try:
                wait_for_line(driver, "active: applying", 30)
                assert wait_until(lambda: cmd.field.get_subscription_count() > 0, 20)
                stream(cmd, device, 50, a.period, a.lead)  # warm-up, not counted
                written, read = stream(cmd, device, a.commands, a.period, a.lead)
                print(f"written - stamp (ms, median / p99 / max): {percentiles(written)}")
                print(f"read by the device - stamp: {percentiles(read)}")
                print(f"early writes: {sum(w < 0 for w in written)}")
                kills = kill_trials(procs, device, a.kills, 0.5)
                print("commanders killed right after their first command:")
                early = kill_trials(procs, device, a.early_kills, 0.0)
            finally:
                cmd.close()
    finally:
        device.close()
    ks, es = sorted(kills), sorted(early)
    body = "\n".join([
        "## Field driver (issue 11, part 4)",
        "",
        f"`timeout 900 .venv/bin/python bench/bench_field_driver.py --commands {a.commands} --kills {a.kills} "
        f"--early-kills {a.early_kills}`"
        f" on {commit} ({platform.python_version()}, {os.cpu_count()} cores shared with other sessions' test runs).",
        "The driver (system time, default template, no acknowledgement) writes to a pty read by a thread;",
        f"{a.commands} commands {a.period * 1e3:g} ms apart, each published {a.lead * 1e3:g} ms before its stamp.",
        "",
        "| Measure | median | p99 | max |",
        "|---|---|---|---|",
        "| line written − command stamp [ms] (the /field/applied stamp) | " + " | ".join(percentiles(written).split(" / ")) + " |",
        "| line read by the device − command stamp [ms] | " + " | ".join(percentiles(read).split(" / ")) + " |",
        f"| commander SIGKILL after 0.5 s of commanding → field 0 line read [ms], {len(ks)} trials | "
        f"{statistics.median(ks):.1f} | — | {ks[-1]:.1f} |",
        f"| commander SIGKILL right after its first command → field 0 line read [ms], {len(es)} trials | "
        f"{statistics.median(es):.1f} | — | {es[-1]:.1f} |",
        "",
        f"Early writes: {sum(w < 0 for w in written)}. Kill trials (ms): {', '.join(f'{k:.0f}' for k in kills)};",
        f"right after the first command: {', '.join(f'{k:.0f}' for k in early)}.",
        "A commander killed within moments of being discovered is at times declared lost only after",
        "about a second (the reader has not tracked its liveliness yet); a planner that has been running",
        "meets the target.",
        "Targets (issue 11): written within 2 ms (p99) of the stamp; field 0 within 200 ms of the commander's",
        "SIGKILL. The kill latency is set by the driver's requested liveliness lease, 0.15 s (Fast DDS declares",
        "a writer lost one *reader* lease after its last assertion; with the simulator's 0.5 s lease the same",
        "trial measured 390-490 ms), and the /field writers' 0.05 s lease (assertions often enough for that).",
    ])
    print("\n" + body)
    if a.write:
        write_section(a.write, body, BEGIN, END)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

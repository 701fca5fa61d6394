"""The coil goes off when the field driver dies (issue 23, item 2), against a fake amplifier on a pty.

* ROS-free: ``core.amplifier.write_zero`` (the one field-0 write the driver's line format and
  the launcher share) and the launcher's one log line for it.
* A driver alone (acknowledgements on, keep-alive at 20 Hz): the held field is re-sent at the
  rate, commands stay on time and acknowledged, and the lines stop when it is SIGKILLed (an
  amplifier-side watchdog then zeroes the coil).
* Under the launcher with ``config/rig.yaml`` (the port pointed at a pty): the driver SIGKILLed
  mid-plan, the launcher writes field 0 to the port before it respawns the driver (whose first
  line is field 0 again) or, as shipped (``respawn: false``), before it stops the others; a
  frozen driver (SIGSTOP) is SIGKILLed on stop and the launcher writes field 0 after it.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import statistics
import time

import pytest
import yaml
from test_field_driver import SHARED_PARAMS, Commander, FakeDevice, line, running_driver, wait_until

import helpers
from helpers import ROOT, Stack
from microdubins_ros.core.amplifier import KEEPALIVE_RATE, DeviceFault, LineSettings, write_zero
from microdubins_ros.launch import NodeSpec, parse_config, zero_coil

RIG = ROOT / "config" / "rig.yaml"
DRIVER = "microdubins_ros.nodes.field_driver "   # its command line (the trailing space: not field_driver_x)
#: The standalone driver: the shared one's template and acknowledgement, keep-alive at 20 Hz.
RATE = 20.0
PERIOD = 1.0 / RATE
RIG_ZERO = "BZ 0.000000e+00"   # rig.yaml's line_format (the default)


# ---- ROS-free: the field-0 write the launcher shares with the driver -----------------------------

def test_write_zero_writes_the_zero_line_and_awaits_the_acknowledgement():
    dev = FakeDevice(ack=True)
    try:
        assert write_zero(LineSettings(port=dev.path)) == b"BZ 0.000000e+00\n"
        s = LineSettings(port=dev.path, line_format="BZ {bz:.6e} I {current:.4f}\\r\\n", amps_per_tesla=2.0,
                         ack_pattern="^OK$", ack_timeout=5.0)
        assert write_zero(s) == b"BZ 0.000000e+00 I 0.0000\r\n"
        assert wait_until(lambda: len(dev.lines) == 2)
        assert dev.texts() == ["BZ 0.000000e+00", "BZ 0.000000e+00 I 0.0000\r"]
        dev.silent = lambda text: True
        with pytest.raises(DeviceFault, match="no acknowledgement matching '\\^OK\\$' within 0.2 s"):
            write_zero(dataclasses.replace(s, ack_timeout=0.2))
    finally:
        dev.close()


def test_the_launchers_line_says_whether_field_0_was_written(tmp_path):
    dev = FakeDevice(ack=False)
    spec = NodeSpec("field_driver", "microdubins_ros.nodes.field_driver")

    def config(**params: object) -> object:
        return parse_config({"launch": {"nodes": {"field_driver": {"module": spec.module}}},
                             "/**": {"ros__parameters": {"use_sim_time": False}},
                             "field_driver": {"ros__parameters": params}})
    try:
        said = zero_coil(config(port=dev.path, baud=9600), spec)
        assert said == f"[launch] field_driver is gone: field 0 written to {dev.path} ('BZ 0.000000e+00')"
        assert wait_until(lambda: dev.texts() == ["BZ 0.000000e+00"]), dev.texts()
    finally:
        dev.close()
    missing = tmp_path / "ttyNONE"
    for params, says in [({"port": str(missing)}, f"cannot open '{missing}'"),
                         ({}, "parameter port is not set"),
                         ({"port": str(missing), "baud": "fast"}, "parameter baud = 'fast' is not a int"),
                         ({"port": str(missing), "line_format": "BZ {volts}"}, "parameter line_format 'BZ {volts}'")]:
        said = zero_coil(config(**params), spec)
        assert said.startswith("[launch] field_driver is gone and field 0 could NOT be written to its port"), said
        assert says in said and "\n" not in said, said


def test_the_line_defaults_are_the_drivers_parameter_defaults():
    from microdubins_ros.nodes.field_driver import FieldDriverParameters
    driver = FieldDriverParameters()
    for f in dataclasses.fields(LineSettings):
        assert getattr(LineSettings(), f.name) == getattr(driver, f.name), f.name
    assert driver.keepalive_rate == KEEPALIVE_RATE > 0  # keep-alive is on by default


# ---- a driver alone: keep-alive ---------------------------------------------------------------

@pytest.fixture(scope="module")
def kept():
    """(device, driver process, commander): acknowledgements, keep-alive at RATE."""
    params = {**SHARED_PARAMS, "keepalive_rate": RATE}
    with running_driver(params, ("-r", "__node:=field_driver_kept"), "test_coil_off") as running:
        yield running


def gaps_ms(times_ns: list[int]) -> list[float]:
    return [(b - a) / 1e6 for a, b in zip(times_ns, times_ns[1:], strict=False)]


@pytest.mark.ros
def test_the_held_field_is_resent_at_the_keepalive_rate(kept):
    device, _, cmd = kept
    n0 = len(cmd.applied)
    cmd.command(0.004)
    start, _ = device.wait_line(line(0.004), len(device.lines))
    assert wait_until(lambda: len(device.lines) >= start + 21, 20), device.texts(start)
    held = device.lines[start:start + 21]
    assert [x for _, x in held] == [line(0.004)] * 21          # the same line, acknowledged each time
    gaps = gaps_ms([t for t, _ in held])
    print(f"keep-alive gaps [ms] at {RATE:g} Hz: median {statistics.median(gaps):.1f}, max {max(gaps):.1f}")
    assert 0.9 * PERIOD * 1e3 <= statistics.median(gaps) <= 1.2 * PERIOD * 1e3, gaps
    assert sorted(gaps)[-3] < 2 * PERIOD * 1e3, gaps   # the watchdog's limit (a loaded host may stall one)
    assert [bz for _, bz in cmd.applied[n0:]] == [0.004]    # a keep-alive is no set-point change: not echoed
    assert wait_until(lambda: cmd.status and int(cmd.status[-1]["keepalives"]) >= 20), cmd.status[-1:]


@pytest.mark.ros
def test_keepalives_leave_command_timing_and_acknowledgements_alone(kept):
    """Commands 2.6 keep-alive periods apart: keep-alives go out between them, none within half a
    period before a command, every command on time (acknowledged, else a serial fault)."""
    device, proc, cmd = kept
    start, n0 = len(device.lines), len(cmd.applied)
    t0 = cmd.now_ns() + 400_000_000
    step = int(2.6 * PERIOD * 1e9)
    stamps = [t0 + k * step for k in range(12)]
    values = [(0.003 if k % 2 else -0.003) * (1 + k / 100) for k in range(12)]
    for s, bz in zip(stamps, values, strict=True):
        cmd.command(bz, s)
    assert wait_until(lambda: len([v for _, v in cmd.applied[n0:] if v in values]) == 12, 20), cmd.applied[n0:]
    assert device.wait_line(line(values[-1]), start)
    lines = device.lines[start:]
    first = [x for _, x in lines].index(line(values[0]))
    got = lines[first:]
    commands = [i for i, (_, x) in enumerate(got) if i == 0 or x != got[i - 1][1]]
    assert [got[i][1] for i in commands] == [line(v) for v in values]   # between them: repeats only
    keepalives = [t for i, (t, _) in enumerate(got) if i not in commands]
    assert len(keepalives) >= 11, len(keepalives)                         # one or two per gap
    before = [min((s - t for t in keepalives if t < s), default=step) / 1e6 for s in stamps]
    written = [t - s for (t, v), s in zip([a for a in cmd.applied[n0:] if a[1] in values], stamps, strict=True)]
    print(f"keep-alive -> next command stamp [ms]: min {min(before):.1f}; command written - stamp [ms]: "
          f"median {statistics.median(written) / 1e6:.3f}, max {max(written) / 1e6:.3f}")
    # as test_field_driver's timing test: never early, on time but for one a loaded host holds back
    assert all(w >= 0 for w in written) and sorted(written)[10] < 50_000_000 and max(written) < 250_000_000, written
    # by design >= 0.5 period (a loaded host delays some, and this test's reader stamps the lines)
    assert sorted(before)[1] > 0.25 * PERIOD * 1e3 and min(before) > 0.1 * PERIOD * 1e3, before
    assert "serial fault" not in "".join(helpers._reader(proc)), "".join(helpers._reader(proc))[-2000:]


@pytest.mark.ros
def test_lines_stop_when_the_driver_is_killed(kept):
    """Last on this driver: SIGKILLed while a field is held, nothing writes to the port any more,
    so the amplifier's watchdog (no line for 2 periods) zeroes the coil."""
    device, proc, cmd = kept
    cmd.command(0.005)
    start, _ = device.wait_line(line(0.005), len(device.lines))
    assert wait_until(lambda: len(device.lines) >= start + 3), device.texts(start)   # keep-alives flowing
    proc.kill()
    proc.wait(10)
    wait_until(lambda: False, 0.1)   # this test's reader takes what was written before the kill
    n = len(device.lines)
    last = device.lines[-1][0]
    assert wait_until(lambda: len(device.lines) > n, 4 * PERIOD) is None, device.texts(n)
    assert (time.time_ns() - last) / 1e9 > 2 * PERIOD   # past the watchdog's timeout without a line
    assert device.texts(start)[-1] == line(0.005)       # the coil's last word: only the watchdog can zero it


# ---- under the launcher: config/rig.yaml, the driver on a pty ------------------------------------

def rig_config(port: str, stop_timeout: float | None = None, **driver_launch: object) -> dict[str, object]:
    """config/rig.yaml as shipped, but for the driver's port (and what is given)."""
    cfg = yaml.safe_load(RIG.read_text())
    cfg["field_driver"]["ros__parameters"]["port"] = port
    cfg["launch"]["nodes"]["field_driver"].update(driver_launch)
    if stop_timeout is not None:
        cfg["launch"]["stop_timeout"] = stop_timeout
    return cfg


def plan_on(cmd: Commander, device: FakeDevice, stack: Stack) -> int:
    """A plan in progress: 10 mT now, -10 mT pending in 30 s; the index of the 10 mT line."""
    n = len(device.lines)
    # published until written: a dead driver's subscription counts as matched until its lease ends
    assert helpers.wait_until(lambda: cmd.command(0.01) or "BZ 1.000000e-02" in device.texts(n), 30, 0.1), \
        stack.log()
    cmd.command(-0.01, cmd.now_ns() + 30_000_000_000)
    i, _ = device.wait_line("BZ 1.000000e-02", n, 20)
    assert wait_until(lambda: len(device.lines) > i + 2, 10), device.texts(i)   # keep-alives: the field is held
    return i


@pytest.mark.ros
@pytest.mark.slow
def test_a_killed_driver_is_zeroed_by_the_launcher_before_its_respawn_then_a_frozen_one_on_stop(tmp_path):
    dev = FakeDevice(ack=False)
    cmd = Commander("test_coil_off_respawn")
    try:
        with Stack(rig_config(dev.path, 2.0, respawn=True, respawn_delay=4.0), tmp_path) as stack:
            assert wait_until(lambda: "[field_driver]" in stack.log() and "active: applying" in stack.log(), 40), \
                stack.log()
            assert dev.texts()[0] == RIG_ZERO          # the driver's first line: field 0 (configure)
            on = plan_on(cmd, dev, stack)
            pid = stack.node_pid("field_driver")
            killed = time.time_ns()
            os.kill(pid, signal.SIGKILL)
            i, t_zero = dev.wait_line(RIG_ZERO, on, 10)
            print(f"driver SIGKILL -> the launcher's field 0 on the port: {(t_zero - killed) / 1e6:.1f} ms")
            assert not stack.node_pids(DRIVER), "field 0 came from the respawned driver, not the launcher"
            assert set(dev.texts(on)[:i - on]) == {"BZ 1.000000e-02"}, dev.texts(on)   # held until the kill
            assert wait_until(lambda: "field_driver is gone: field 0 written to" in stack.log(), 10), stack.log()
            log = stack.log()
            assert log.index(f"field 0 written to {dev.path} ('BZ 0.000000e+00')") < log.index("respawning in 4 s"), log
            new = wait_until(lambda: stack.node_pids(DRIVER), 20)
            assert new and new[0] != pid, stack.log()
            first = len(dev.lines)                       # nothing writes between the launcher's 0 and the new driver
            assert dev.texts()[-1] == RIG_ZERO           # the launcher's: the coil is off during the respawn
            assert wait_until(lambda: len(dev.lines) > first, 30), stack.log()
            assert dev.texts(first)[0] == RIG_ZERO       # the respawned driver's first line
            assert wait_until(lambda: stack.log().count("active: applying") == 2, 30), stack.log()
            # A frozen driver holding a field: its keep-alives stop (the watchdog's cue), and the
            # launcher, stopping, SIGKILLs it and writes field 0 after it.
            on = plan_on(cmd, dev, stack)
            os.kill(new[0], signal.SIGSTOP)
            frozen = len(dev.lines) + 1   # (a line may be on its way)
            assert wait_until(lambda: len(dev.lines) > frozen, 3 / KEEPALIVE_RATE) is None, dev.texts(on)
            assert stack.interrupt(30.0) == 0, stack.log()
            log = stack.log()
        assert "field_driver did not stop in time: SIGKILL" in log, log
        assert log.count("field_driver is gone: field 0 written to") == 2, log
        # the last line is the launcher's field 0, written after the driver froze (the plan may
        # have switched the field meanwhile: only the end counts here)
        assert dev.texts()[-1] == RIG_ZERO and len(dev.lines) >= frozen, dev.texts(on)
        assert "Traceback" not in log, log
    finally:
        cmd.close()
        dev.close()


@pytest.mark.ros
@pytest.mark.slow
def test_the_shipped_rig_config_zeroes_a_killed_driver_before_stopping_the_others(tmp_path):
    """rig.yaml as shipped (``respawn: false``): the launcher writes field 0, then stops the others, exit 1."""
    dev = FakeDevice(ack=False)
    cmd = Commander("test_coil_off_rig")
    try:
        with Stack(rig_config(dev.path), tmp_path) as stack:
            assert wait_until(lambda: "active: applying" in stack.log(), 40), stack.log()
            on = plan_on(cmd, dev, stack)
            os.kill(stack.node_pid("field_driver"), signal.SIGKILL)
            assert stack.proc.wait(30) == 1, stack.log()
            log = stack.log()
        said = f"[launch] field_driver is gone: field 0 written to {dev.path} ('BZ 0.000000e+00')"
        assert said in log and log.index(said) < log.index("field_driver exited with status -9; stopping the others")
        assert wait_until(lambda: dev.texts()[-1] == RIG_ZERO, 5), dev.texts(on)
        assert set(dev.texts(on)[:-1]) == {"BZ 1.000000e-02"}, dev.texts(on)   # then field 0, by the launcher
        assert "Traceback" not in log, log
    finally:
        cmd.close()
        dev.close()

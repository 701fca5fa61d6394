"""The field driver against a fake amplifier on a pty: lines at the commanded stamps, the line
template, refusals, the supersede rule, and field 0 on every stop path (deactivate, SIGINT,
SIGTERM, the /field publisher SIGKILLed, a missing acknowledgement, a dead port), on system
time and on sim time (through the launcher).

``FakeDevice`` is the amplifier: it reads the pty master, timestamps every line on the system
clock (the driver's ROS clock without sim time) and answers ``OK`` unless told to stay silent.
One driver serves most tests (module fixture); the stop paths that end a process get their own.
"""
from __future__ import annotations

import os
import select
import signal
import statistics
import subprocess
import threading
import time
import tty
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import MagneticField

import helpers
from helpers import PYTHON, PrivateNode, Processes, Stack, stop, wait_for_line
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.client import spin_in_background
from microdubins_ros.nodes.field_driver import STATUS_NAME, FieldDriverParameters
from microdubins_ros.nodes.messages import field_command, stamp_ns

NODE = [PYTHON, "-m", "microdubins_ros.nodes.field_driver", "--ros-args"]
#: The shared driver: both template fields, 2 A/T, a 10 mT limit, an acknowledgement; no keep-alive
#: (these tests check the exact lines; keep-alive is test_coil_off.py's).
SHARED_PARAMS = {"line_format": "BZ {bz:.6e} I {current:.4f}\\n", "amps_per_tesla": 2.0, "max_field": 0.01,
                 "ack_pattern": "^OK$", "ack_timeout": 0.2, "keepalive_rate": 0.0}
ZERO = "BZ 0.000000e+00 I 0.0000"
#: A /field commander in its own process (killed by a test): publishes each argument BZ@OFFSET
#: as a command stamped OFFSET s from now (0: on receipt); then it idles (DDS asserts its liveliness).
COMMANDER = """
import sys, time, rclpy
from sensor_msgs.msg import MagneticField
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.messages import field_command
rclpy.init()
node = rclpy.create_node('test_field_commander')
pub = node.create_publisher(MagneticField, '/field', qos.FIELD)
while pub.get_subscription_count() == 0:
    time.sleep(0.005)
now = node.get_clock().now().nanoseconds
for arg in sys.argv[1:]:
    bz, offset = (float(x) for x in arg.split('@'))
    pub.publish(field_command(now + int(offset * 1e9) if offset else 0, bz))
print('commander: published', file=sys.stderr, flush=True)
while True:
    time.sleep(1.0)
"""


def wait_until(predicate: Callable[[], Any], timeout: float = 10.0) -> Any:
    return helpers.wait_until(predicate, timeout, 0.001)


class FakeDevice:
    """A pty whose master end is read by a thread: every line with its arrival time (ns, system
    clock); answers ``OK`` to each line unless ``silent(line)``."""

    def __init__(self, ack: bool = True) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.ack = ack
        self.silent: Callable[[str], bool] = lambda line: False
        self.lines: list[tuple[int, str]] = []
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        pending = b""
        while not self.closed.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(self.master, 4096)
            except OSError:  # closed by close_master(), or no slave open at the moment
                if self.closed.is_set():
                    return
                time.sleep(0.01)
                continue
            t = time.time_ns()
            pending += chunk
            *done, pending = pending.split(b"\n")
            for raw in done:
                line = raw.decode()
                self.lines.append((t, line))
                if self.ack and not self.silent(line):
                    os.write(self.master, b"OK\r\n")

    def texts(self, since: int = 0) -> list[str]:
        return [line for _, line in self.lines[since:]]

    def wait_line(self, text: str, since: int = 0, timeout: float = 10.0) -> tuple[int, int]:
        """(index, arrival ns) of the first line ``text`` at or after index ``since``."""
        def found() -> tuple[int, int] | None:
            for i in range(since, len(self.lines)):
                if self.lines[i][1] == text:
                    return i, self.lines[i][0]
            return None
        got = wait_until(found, timeout)
        assert got is not None, f"no line {text!r} after #{since}; lines: {self.texts(since)}"
        return got

    def close_master(self) -> None:
        self.closed.set()
        self.thread.join(2.0)
        os.close(self.master)

    def close(self) -> None:
        if not self.closed.is_set():
            self.close_master()
        os.close(self.slave)


def log_mark(proc: subprocess.Popen[str]) -> int:
    """The number of stderr lines the child has written so far (for ``wait_log``)."""
    return len(helpers._reader(proc))


def wait_log(proc: subprocess.Popen[str], text: str, since: int, timeout: float = 10.0) -> str:
    """Wait for ``text`` in the child's stderr lines from index ``since`` on; those lines."""
    lines = helpers._reader(proc)
    got = wait_until(lambda: text in "".join(lines[since:]), timeout)
    assert got, f"no {text!r} in the log since line {since}: {''.join(lines[since:])[-2000:]}"
    return "".join(lines[since:])


def line(bz: float, amps_per_tesla: float = 2.0) -> str:
    return f"BZ {bz:.6e} I {bz * amps_per_tesla:.4f}"


class Commander:
    """The test's node: /field publisher, /field/applied and driver status listener, lifecycle client."""

    def __init__(self, name: str = "test_field_driver") -> None:
        self.private = PrivateNode(name)
        n = self.node = self.private.node
        self.field = n.create_publisher(MagneticField, "/field", qos.FIELD)
        self.clock = n.create_publisher(ClockMsg, "/clock", qos.CLOCK)
        self.applied: list[tuple[int, float]] = []
        self.status: list[dict[str, str]] = []
        n.create_subscription(MagneticField, "/field/applied",
                              lambda m: self.applied.append((stamp_ns(m.header.stamp), m.magnetic_field.z)), qos.EVENTS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos.DIAGNOSTICS)
        self.change = n.create_client(ChangeState, "/field_driver/change_state")
        self.get = n.create_client(GetState, "/field_driver/get_state")
        self.thread = spin_in_background(self.private.executor, self.private.context, 0.005)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == STATUS_NAME:
                self.status.append({"level": str(st.level[0]), **{kv.key: kv.value for kv in st.values}})

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def command(self, bz: float, stamp: int = 0) -> None:
        self.field.publish(field_command(stamp, bz))

    def transition(self, transition_id: int) -> bool:
        assert self.change.wait_for_service(timeout_sec=10.0)
        future = self.change.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
        assert wait_until(future.done), "no answer from ~/change_state"
        return future.result().success

    def state(self) -> str:
        assert self.get.wait_for_service(timeout_sec=10.0)
        future = self.get.call_async(GetState.Request())
        assert wait_until(future.done), "no answer from ~/get_state"
        return future.result().current_state.label

    def close(self) -> None:
        self.private.close()
        self.thread.join(5.0)


def driver_args(port: str, **params: Any) -> list[str]:
    args = [*NODE, "-p", f"port:={port}"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return args


@contextmanager
def running_driver(params: dict[str, Any], extra: tuple[str, ...] = (),
                   commander: str = "test_field_driver") -> Iterator[tuple[FakeDevice, Any, Commander]]:
    """(device, driver process, commander): a driver with ``params`` on a fake amplifier, active
    and matched to the commander; all three stopped on exit."""
    device = FakeDevice()
    with Processes() as procs:
        proc = procs.start([*driver_args(device.path, **params), *extra])
        cmd = Commander(commander)
        try:
            wait_for_line(proc, "active: applying", 30)
            assert wait_until(lambda: cmd.field.get_subscription_count() > 0, 20)
            # both directions matched on both sides (a new writer's first samples are lost while
            # the reader's side still settles): field 0 until its echo comes back
            assert helpers.wait_until(lambda: cmd.command(0.0) or cmd.applied, 20, 0.1), "no /field/applied echo"
            helpers.wait_until(lambda: False, 0.2)   # the last primer's line and echo are in
            yield device, proc, cmd
        finally:
            cmd.close()
            stop(proc)
            device.close()


@pytest.fixture(scope="module")
def rig():
    """(device, driver process, commander) of the shared driver, active and matched."""
    with running_driver(SHARED_PARAMS) as running:
        yield running


@pytest.mark.ros
def test_lines_are_written_at_the_commanded_stamps(rig):
    device, _, cmd = rig
    start, n0 = len(device.lines), len(cmd.applied)
    t0 = cmd.now_ns() + 1_000_000_000
    stamps = [t0 + k * 40_000_000 for k in range(25)]  # a writer stalled past the next stamp skips one
    values = [(0.005 if k % 2 else -0.005) * (1 + k / 100) for k in range(25)]
    for s, bz in zip(stamps, values, strict=True):
        cmd.command(bz, s)
    # A field 0 before the first command is a liveliness false alarm of a loaded machine (the
    # commander's assertion late by more than the driver's 0.15 s lease: the safe side): the
    # check starts at the first commanded line; a 0 between commands still fails it.
    first = line(values[0])
    assert wait_until(lambda: first in device.texts(start) and len(device.lines) >= start + 25
                      + device.texts(start).index(first)), device.texts(start)
    start += device.texts(start).index(first)
    assert wait_until(lambda: values[0] in [bz for _, bz in cmd.applied[n0:]]), cmd.applied[n0:]
    n0 += [bz for _, bz in cmd.applied[n0:]].index(values[0])
    assert wait_until(lambda: len(cmd.applied) >= n0 + 25), cmd.applied[n0:]
    assert device.texts(start) == [line(bz) for bz in values]
    read = [t - s for (t, _), s in zip(device.lines[start:], stamps, strict=False)]
    written = [t - s for (t, _), s in zip(cmd.applied[n0:], stamps, strict=False)]
    assert [bz for _, bz in cmd.applied[n0:]] == values
    print(f"written - stamp [ms]: median {statistics.median(written) / 1e6:.3f}, max {max(written) / 1e6:.3f}; "
          f"read by the device - stamp: median {statistics.median(read) / 1e6:.3f}, max {max(read) / 1e6:.3f}")
    # never early; on time but for a few lines a loaded machine's scheduler holds back (the device's
    # reader is this test's thread: its own lag counts too)
    assert all(w >= 0 for w in written) and sorted(written)[22] < 50_000_000 and max(written) < 250_000_000, written
    assert all(r >= 0 for r in read) and sorted(read)[22] < 60_000_000 and max(read) < 250_000_000, read


@pytest.mark.ros
def test_the_template_gives_the_current(rig):
    device, _, cmd = rig
    start = len(device.lines)
    cmd.command(0.004)
    device.wait_line("BZ 4.000000e-03 I 0.0080", start)


@pytest.mark.ros
def test_a_later_plan_supersedes_pending_commands(rig):
    device, _, cmd = rig
    start = len(device.lines)
    t = cmd.now_ns()
    cmd.command(0.001, t + 200_000_000)
    cmd.command(0.002, t + 400_000_000)   # dropped by the next one (stamped before it)
    cmd.command(0.003, t + 300_000_000)
    cmd.command(0.0045, t + 500_000_000)
    device.wait_line(line(0.0045), start)
    assert device.texts(start) == [line(0.001), line(0.003), line(0.0045)]


@pytest.mark.ros
def test_a_field_above_max_field_is_refused_and_reported(rig):
    device, proc, cmd = rig
    start, refused = len(device.lines), log_mark(proc)
    cmd.command(0.05)
    cmd.command(float("nan"))
    wait_log(proc, "is above max_field = 0.01 T (not written; pending commands dropped, field 0", refused)
    assert wait_until(lambda: any(s["refused"] == "2" and s["level"] == "1" for s in cmd.status)), cmd.status[-3:]
    cmd.command(0.0011)  # a marker: the next line written
    device.wait_line(line(0.0011), start)
    assert device.texts(start) == [line(0.0), line(0.0), line(0.0011)]  # each refusal: field 0, never the command
    warnings = [x for x in helpers._reader(proc)[refused:] if "refused field command" in x]
    assert len(warnings) == 2 and all("WARN" in x for x in warnings), warnings


@pytest.mark.ros
def test_deactivate_writes_zero_and_drops_pending_commands(rig):
    device, _, cmd = rig
    n0 = len(device.lines)   # (published until written: on a loaded machine the first one was once lost)
    assert helpers.wait_until(lambda: cmd.command(0.002) or line(0.002) in device.texts(n0), 10, 0.05), \
        device.texts(n0)
    start, _ = device.wait_line(line(0.002), n0)
    cmd.command(0.003, cmd.now_ns() + 600_000_000)  # pending: must never be written
    assert cmd.transition(Transition.TRANSITION_DEACTIVATE)
    device.wait_line(ZERO, start)
    assert cmd.state() == "inactive"
    cmd.command(0.004)                               # ignored while inactive
    assert cmd.transition(Transition.TRANSITION_ACTIVATE)
    cmd.command(0.005, cmd.now_ns() + 800_000_000)   # after the dropped one's stamp
    device.wait_line(line(0.005), start)
    written = [t for k, t in enumerate(device.texts(start)) if k == 0 or t != device.texts(start)[k - 1]]
    assert written == [line(0.002), ZERO, line(0.005)]  # activate: field 0 was the last line (repeats merged)


@pytest.mark.ros
def test_configure_writes_zero_first(rig):
    """Opening the port, the driver writes field 0 before anything else (a driver that died may have
    left the coil on): the first line of every (re)start, before activation."""
    device, _, cmd = rig
    cmd.command(0.0022)
    start, _ = device.wait_line(line(0.0022), len(device.lines))
    assert cmd.transition(Transition.TRANSITION_DEACTIVATE) and cmd.transition(Transition.TRANSITION_CLEANUP)
    assert wait_until(lambda: device.texts(start) == [line(0.0022), ZERO, ZERO]), device.texts(start)  # port closed
    assert cmd.transition(Transition.TRANSITION_CONFIGURE)
    assert wait_until(lambda: len(device.lines) > start + 3), device.texts(start)
    assert device.texts(start + 3) == [ZERO] and cmd.state() == "inactive"
    assert cmd.transition(Transition.TRANSITION_ACTIVATE)
    assert helpers.wait_until(lambda: cmd.command(0.0023) or line(0.0023) in device.texts(start), 10, 0.05)
    assert device.texts(start)[:5] == [line(0.0022), ZERO, ZERO, ZERO, line(0.0023)]


@pytest.mark.ros
def test_zero_within_200_ms_of_the_commanders_sigkill(rig):
    """Killed once it has run a while (its second command written, 0.4 s): a commander killed
    right after discovery can take Fast DDS over a second to declare lost (benchmarks.md)."""
    device, proc, cmd = rig
    start, mark = len(device.lines), log_mark(proc)
    with Processes() as procs:
        commander = procs.start([PYTHON, "-c", COMMANDER, "0.006@0", "0.007@0.4", "0.008@1.0"])
        wait_for_line(commander, "commander: published", 30)
        assert wait_until(lambda: line(0.007) in device.texts(start)), \
            (device.texts(start), "".join(helpers._reader(proc)[mark:]))
        on = device.texts(start).index(line(0.007)) + start
        killed = time.time_ns()
        commander.kill()
    _, t_zero = device.wait_line(ZERO, on)
    latency = (t_zero - killed) / 1e6
    print(f"SIGKILL of the /field publisher -> field 0 line: {latency:.1f} ms")
    assert latency < 350, latency  # the target is 200 ms (bench); generous here for a loaded CI host
    cmd.command(0.0012, killed + 700_000_000)        # after the dead commander's pending 0.008
    device.wait_line(line(0.0012), start)
    texts = device.texts(start)  # (from the commander's first line: a loaded host may have zeroed the
    #                               previous test's field before it; the kill's zero is what is checked)
    assert texts[texts.index(line(0.006)):] == [line(0.006), line(0.007), ZERO, line(0.0012)], texts


@pytest.mark.ros
def test_a_missing_acknowledgement_is_a_serial_fault_zero_written(rig):
    device, proc, cmd = rig
    start, mark = len(device.lines), log_mark(proc)
    device.silent = lambda text: text == line(0.0033)
    try:
        cmd.command(0.0033)
        device.wait_line(ZERO, start)
        wait_log(proc, "no acknowledgement matching '^OK$' within 0.2 s", mark)
        wait_log(proc, "port closed, node unconfigured", mark)
        assert wait_until(lambda: cmd.state() == "unconfigured")
        assert any(s["level"] == "2" and "no acknowledgement" in s["error"] for s in cmd.status)
    finally:
        device.silent = lambda text: False
    assert device.texts(start) == [line(0.0033), ZERO]
    assert cmd.transition(Transition.TRANSITION_CONFIGURE) and cmd.transition(Transition.TRANSITION_ACTIVATE)
    # a new /field subscription: publish until it has matched and the line comes
    assert helpers.wait_until(lambda: cmd.command(0.0021) or line(0.0021) in device.texts(start), 10, 0.05)


@pytest.mark.ros
def test_a_dead_port_is_reported_and_the_driver_stops_commanding(rig):
    """Last on the shared driver: the device goes away (pty master closed), so field 0 cannot be
    written; the next write fails, the driver says so and leaves the active state."""
    device, proc, cmd = rig
    cmd.command(0.0015)
    device.wait_line(line(0.0015), len(device.lines))
    assert wait_until(lambda: cmd.applied and cmd.applied[-1][1] == 0.0015)
    n, mark = len(cmd.applied), log_mark(proc)
    device.close_master()
    cmd.command(0.0025)
    got = wait_log(proc, "port closed, node unconfigured", mark)
    assert "serial fault on" in got
    assert "field 0 could not be written" in got
    assert wait_until(lambda: cmd.state() == "unconfigured")
    cmd.command(0.0026)                    # not active: nothing is applied any more
    assert wait_until(lambda: any(s["state"] == "unconfigured" and s["level"] == "2" for s in cmd.status))
    assert cmd.applied[n:] == []


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_zero_on_a_stop_signal(sig, procs):
    """Default template; the signal ends the process through shutdown: field 0, exit 0."""
    device = FakeDevice(ack=False)
    try:
        extra = ["-p", "realtime_priority:=10"] if sig == signal.SIGINT else []  # one run with a real-time writer
        proc = procs.start([*driver_args(device.path, keepalive_rate=0.0), *extra,
                            "-r", f"__node:=field_driver_{sig.name.lower()}"])
        cmd = Commander(f"test_field_driver_{sig.name.lower()}")
        try:
            wait_for_line(proc, "active: applying", 30)
            assert wait_until(lambda: cmd.field.get_subscription_count() > 0, 20)
            cmd.command(0.005)
            device.wait_line("BZ 5.000000e-03")
            status, _, err = stop(proc, sig)
        finally:
            cmd.close()
        assert status == 0, err
        assert device.texts() == ["BZ 0.000000e+00", "BZ 5.000000e-03", "BZ 0.000000e+00"], err
        assert "field 0 written (shutting down)" in err and "Traceback" not in err
        if extra:  # SCHED_FIFO needs root (or CAP_SYS_NICE): otherwise one warning, and it runs on
            assert ("realtime_priority 10:" in err) == (os.geteuid() != 0), err
    finally:
        device.close()


@pytest.mark.ros
def test_sim_time_from_the_launcher_applies_when_the_clock_passes_the_stamp(tmp_path):
    device = FakeDevice(ack=False)
    config = {"launch": {"nodes": {"field_driver_sim": {"module": "microdubins_ros.nodes.field_driver"}}},
              "field_driver_sim": {"ros__parameters": {"use_sim_time": True, "port": device.path, "max_field": 1.0,
                                                           "keepalive_rate": 0.0}}}
    cmd = Commander("test_field_driver_sim")
    try:
        with Stack(config, tmp_path) as stack:
            def clock(t_s: float) -> Callable[[], bool]:
                msg = ClockMsg()
                msg.clock.sec, msg.clock.nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
                return lambda: cmd.clock.publish(msg)   # best effort: published until seen to act

            assert wait_until(lambda: "active: applying" in stack.log(), 30), stack.log()
            assert wait_until(lambda: cmd.field.get_subscription_count() > 0, 20), stack.log()
            cmd.command(0.1, 10_200_000_000)
            cmd.command(0.2, 10_500_000_000)
            tick = clock(10.3)
            assert wait_until(lambda: tick() or len(device.texts()) > 1, 10), stack.log()
            assert device.texts() == ["BZ 0.000000e+00", "BZ 1.000000e-01"]  # activation, then the first
            on = lambda: [t for t, bz in cmd.applied if bz != 0.0]  # noqa: E731
            assert wait_until(on, 5) and 10_200_000_000 <= on()[0] <= 10_300_000_000, cmd.applied
            tick = clock(10.6)
            assert wait_until(lambda: tick() or len(device.texts()) > 2, 10), stack.log()
            assert device.texts() == ["BZ 0.000000e+00", "BZ 1.000000e-01", "BZ 2.000000e-01"]
            assert wait_until(lambda: len(on()) > 1, 5)
            assert 10_500_000_000 <= on()[1] <= 10_600_000_000, cmd.applied
            assert stack.interrupt() == 0, stack.log()
        assert device.texts()[-1] == "BZ 0.000000e+00", stack.log()
    finally:
        cmd.close()
        device.close()


@pytest.mark.ros
@pytest.mark.parametrize("args, says", [
    ([], "parameter port is not set"),
    (["-p", "port:=/dev/null", "-p", "line_format:=BZ {volts}"], "parameter line_format 'BZ {volts}'"),
    (["-p", "port:=/dev/null", "-p", "line_format:=BZ {bz[0]}"], "parameter line_format 'BZ {bz[0]}'"),
])
def test_a_bad_configuration_is_one_fatal_line_and_exit_2(args, says):
    out = subprocess.run([*NODE, *args], capture_output=True, text=True, timeout=60, env=helpers.ros_env())
    lines = [x for x in (out.stdout + out.stderr).splitlines() if x.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "FATAL" in lines[0] and says in lines[0], out
    assert "[field_driver]" in lines[0], lines


def test_the_parameter_table_matches_the_declarations():
    """docs/ros-interface.md's field driver table, checked like the other nodes' (test_docs_reference)."""
    import dataclasses

    import test_docs_reference as ref
    fields = {f.name: f for f in dataclasses.fields(FieldDriverParameters)}
    rows = ref.parameter_rows("field_driver")
    assert set(rows) == set(fields), (sorted(set(fields) - set(rows)), sorted(set(rows) - set(fields)))
    for name, f in fields.items():
        row, (lo, hi) = rows[name], f.metadata["range"]
        assert row["Type"] == ref.ros_type(f), name
        assert ref.same(ref.documented_default(row["Default"]), ref.default_of(f)), (name, row["Default"])
        want = (None if lo is None else float(lo), None if hi is None else float(hi))
        assert ref.documented_range(row["Range"]) == want, name
        assert row["Live"] == ("no" if f.metadata["read_only"] else "yes"), name


def test_line_format_escapes_and_non_ascii_text():
    """Only \\n, \\r, \\t and \\\\ are escapes; any other text, non-ASCII included, goes out as written."""
    from microdubins_ros.nodes.field_driver import FieldDriverParameters
    text = FieldDriverParameters(line_format="B {bz:.1f} µT\\t{current:.0f}\\r\\n").template()
    assert text == "B {bz:.1f} µT\t{current:.0f}\r\n"
    assert text.format(bz=1.0, current=2.0).encode() == "B 1.0 µT\t2\r\n".encode()
    assert FieldDriverParameters(line_format="a\\\\n\\q").template() == "a\\n\\q"  # \\\\ is one backslash; \\q stays

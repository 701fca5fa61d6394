"""Field driver node: applies /field commands at their stamps and writes each to a coil
amplifier's serial port as one text line.

A lifecycle node (``rclpy.lifecycle.Node``): *configure* opens the port and writes field 0 (the
first line of every (re)start), *activate* starts applying commands, *deactivate*, *cleanup*
and *shutdown* write field 0; with ``autostart``
(the default, Nav2's convention) it configures and activates itself once it spins.  Commands
follow the simulator's rule exactly (``core/field_queue.py``: a stamp at or before now takes
effect on receipt, a future one supersedes every pending command stamped at or after it).

Timing: a dedicated writer thread sleeps until each command's stamp on the node's ROS clock
(system time, or sim time from /clock with ``use_sim_time``: then it wakes at every /clock
message and writes once the clock has passed the stamp).  Each line written is echoed on
/field/applied, stamped with the instant it was written.  Keep-alive: while active, the last
field is re-sent when no line went out for ``1 / keepalive_rate`` s (not echoed), so that an
amplifier-side watchdog (firmware/coil_watchdog) zeroes the coil when the lines stop.

Safety: field 0 is written on deactivate, cleanup, shutdown (SIGINT/SIGTERM end the process
through shutdown), when a /field publisher's liveliness is lost (the planner died: nobody is in
charge of the field), and on a serial fault (a write error or a missing acknowledgement), after
which the node goes through ErrorProcessing to *unconfigured* (port closed) and says so.  A
driver process that dies cannot write: the launcher then writes field 0 to its port
(``core.amplifier.write_zero``, the same line format).
Topics, parameters and stop paths: docs/ros-interface.md ("Field driver").
"""
from __future__ import annotations

import math
import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import MagneticField

from ..core.amplifier import (
    KEEPALIVE_RATE,
    AmplifierPort,
    DeviceFault,
    LineSettings,
    ack_matcher,
    template,
)
from ..core.field_queue import FieldQueue
from ..core.units import NS_PER_S
from . import qos
from .messages import field_command, stamp_ns
from .parameters import declare_parameters, param, watch_parameters
from .runner import run_node

STATUS_NAME = "microdubins/field_driver"
SUCCESS, FAILURE, ERROR = (TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE,
                           TransitionCallbackReturn.ERROR)
#: The writer thread's longest wait on sim time between two /clock messages (it is woken by each).
SIM_POLL_S = 0.1
#: Python's GIL switch interval in the driver process: a writer thread woken at its stamp waits at
#: most this long for the executor thread to hand over the interpreter (the default is 5 ms).
SWITCH_INTERVAL_S = 0.0002
#: The serial line's defaults (``core.amplifier``: the launcher's field-0 write uses the same).
LINE = LineSettings()


@dataclass(frozen=True)
class FieldDriverParameters:
    """The driver's parameters: ``max_field`` is live, the rest are read at start-up."""

    port: str = param("", "Serial device of the coil amplifier, e.g. /dev/ttyACM0 (required).")
    baud: int = param(LINE.baud, "Baud rate of the serial port.", lo=50, hi=4_000_000)
    line_format: str = param(LINE.line_format, "Line written per command: a Python format string with {bz} [T] "
                                               "and {current} [A]; backslash escapes (\\n, \\r) are understood.")
    amps_per_tesla: float = param(LINE.amps_per_tesla, "Coil constant: {current} = Bz × this [A/T].",
                                  lo=-1e9, hi=1e9)
    max_field: float = param(0.05, "Field commands with |Bz| above this [T] (or non-finite) are refused "
                                   "and reported; nothing is written.", lo=0.0, hi=1e6, live=True)
    ack_pattern: str = param(LINE.ack_pattern, "Acknowledgement the device sends after each line: a regular "
                                               "expression searched in each line it sends back (text that is not "
                                               "a valid expression is matched literally); empty = none expected.")
    ack_timeout: float = param(LINE.ack_timeout, "Seconds to wait for the acknowledgement; a missing one is "
                                                 "a serial fault.", lo=0.001, hi=60.0)
    write_timeout: float = param(LINE.write_timeout, "Seconds a line may take to be accepted by the port; "
                                                     "longer is a serial fault.", lo=0.001, hi=60.0)
    realtime_priority: int = param(0, "SCHED_FIFO priority of the writer thread (1-99; needs root or "
                                      "CAP_SYS_NICE, else one warning); 0 = the normal scheduler.", lo=0, hi=99)
    keepalive_rate: float = param(KEEPALIVE_RATE, "Keep-alive [Hz]: while active, the last field written is "
                                                  "re-sent when no line went out for 1/rate s, so an amplifier-side "
                                                  "watchdog can zero the coil when lines stop; 0 = off.",
                                  lo=0.0, hi=1000.0)
    autostart: bool = param(True, "Configure and activate at start-up (Nav2's convention); false: wait for "
                                  "~/change_state.")

    def template(self) -> str:
        """``line_format`` decoded and checked (``core.amplifier.template``; a ValueError names it)."""
        return template(self.line_format)

    def ack(self) -> re.Pattern[str] | None:
        """The acknowledgement matcher (None: no acknowledgement)."""
        return ack_matcher(self.ack_pattern)

    def line_settings(self) -> LineSettings:
        """The serial line's settings (``core.amplifier``, shared with the launcher's field-0 write)."""
        return LineSettings(self.port, self.baud, self.line_format, self.amps_per_tesla, self.ack_pattern,
                            self.ack_timeout, self.write_timeout)


class FieldDriver(LifecycleNode):
    """Applies /field at the stamped instants through a serial amplifier; echoes /field/applied."""

    def __init__(self) -> None:
        super().__init__("field_driver")
        self.params = p = declare_parameters(self, FieldDriverParameters)
        if not p.port:
            raise ValueError("parameter port is not set: give the amplifier's serial device "
                             "(-p port:=/dev/ttyACM0)")
        self.template = p.template()
        ack = p.ack()   # None without an ack_pattern
        if ack is not None and ack.pattern != p.ack_pattern:
            self.get_logger().info(f"ack_pattern {p.ack_pattern!r} is not a regular expression: matched literally")
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.device: AmplifierPort | None = None
        self.field_sub: Any = None
        self.error = ""                  # the serial fault being handled ('' = none)
        self.bz: float | None = None     # last value written (None: unknown, e.g. before the first line)
        self.frame_id = "map"
        self.counts = {"lines": 0, "keepalives": 0, "refused": 0, "skipped": 0, "ignored": 0}
        self.keepalive_period = 1.0 / p.keepalive_rate if p.keepalive_rate > 0.0 else 0.0
        self.last_line = 0.0             # time.monotonic() of the last line written (keep-alive timing)
        self.last_refused = ""
        # the writer thread's state, under `cond`; `io` keeps one line on the wire at a time
        self.cond = threading.Condition()
        self.io = threading.Lock()
        self.queue = FieldQueue()
        self.immediate: float | None = None   # a command that took effect on receipt, not yet written
        self.active = False
        self.stopping = False
        self.epoch = 0                        # bumped by every stop: a command taken before is stale

        self.applied_pub = self.create_publisher(MagneticField, "field/applied", qos.EVENTS)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.status_pub = self.create_publisher(DiagnosticArray, "~/status", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_status, clock=steady)
        self.fault_guard = self.create_guard_condition(self._on_fault)
        self.jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None), post_callback=self._on_clock)
        watch_parameters(self, lambda: self.params, lambda new, changed: None, self._apply_parameters)
        self.writer = threading.Thread(target=self._write_loop, name="field-writer", daemon=True)
        self.writer.start()
        if p.autostart:  # once spinning (after the runner's start-up wait), like a lifecycle manager
            self.autostart_timer = self.create_timer(0.0, self._autostart, clock=steady)
        self._publish_status()

    # -- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Open the port and write field 0 at once (the first line of a (re)started driver: one
        that died may have left the coil on), then subscribe to /field (commands count only once
        active)."""
        try:
            self.device = AmplifierPort(self.params.line_settings())
        except DeviceFault as exc:
            self.get_logger().error(f"configure failed: {exc}; still unconfigured")
            self.error = str(exc)
            self._publish_status()
            return FAILURE
        self.error, self.bz = "", None
        with self.io:
            try:
                self._send(0.0)
            except DeviceFault as exc:
                self.error = str(exc)
        if self.error:
            self._close()
            self.get_logger().error(f"configure failed: cannot write field 0 to {self.params.port}: {self.error}; "
                                    "port closed, still unconfigured")
            self._publish_status()
            return FAILURE
        self.field_sub = self.create_subscription(
            MagneticField, "field", self._on_field, qos.FIELD_DRIVER,
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._on_liveliness))
        self.get_logger().info(f"configured: {self.params.port} at {self.params.baud} baud")
        self._publish_status()
        return SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Field 0 on the port (written again unless it was the last line), then apply commands."""
        with self.io:
            try:
                if self.bz != 0.0:   # configure wrote 0, deactivate too: the coil is off unless a write failed
                    self._send(0.0)
            except DeviceFault as exc:
                self.error = str(exc)
                self.get_logger().error(f"activate failed: cannot write field 0 to {self.params.port}: {exc}")
                return ERROR
        with self.cond:
            self.epoch += 1
            self.queue.clear()
            self.immediate = None
            self.active = True
            self.cond.notify()
        self.get_logger().info("active: applying /field commands at their stamps")
        self._publish_status()
        return SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Stop applying and write field 0; ERROR (to ErrorProcessing) after a serial fault."""
        if self.error:  # a fault: field 0 was already tried; close the port in on_error
            self._halt()
            return ERROR
        ok = self._stop("deactivated")
        self._publish_status()
        return SUCCESS if ok else ERROR

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        ok = self._stop("cleaned up")
        self._close()
        self._publish_status()
        return SUCCESS if ok else ERROR

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        if self.device is not None:
            self._stop("shutting down")
        self._close()
        self._publish_status()
        return SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        """ErrorProcessing: close the port; the node is unconfigured (configure to try again)."""
        self._halt()
        self._close()
        self.get_logger().error(f"ErrorProcessing after {self.error or 'a failed transition'}: port closed, "
                                "node unconfigured (configure and activate it to resume)")
        self._publish_status()
        return SUCCESS

    def _autostart(self) -> None:
        self.destroy_timer(self.autostart_timer)
        if self.trigger_configure() == SUCCESS:
            self.trigger_activate()

    def state_label(self) -> str:
        """The lifecycle state: unconfigured, inactive, active or finalized."""
        return str(self._state_machine.current_state[1])

    def close(self) -> None:
        """Shut down (field 0, port closed) whatever the state; the runner calls it on SIGINT/SIGTERM."""
        if self.state_label() in ("unconfigured", "inactive", "active"):
            self.trigger_shutdown()
        with self.cond:
            self.stopping = True
            self.cond.notify()
        self.writer.join(timeout=2.0)

    # -- commands ----------------------------------------------------------------------------
    def _on_field(self, msg: MagneticField) -> None:
        if not self.active:
            self.counts["ignored"] += 1
            return
        bz = float(msg.magnetic_field.z)
        if not math.isfinite(bz) or abs(bz) > self.params.max_field:
            self.counts["refused"] += 1
            self.last_refused = f"|Bz| = {abs(bz):.3g} T is above max_field = {self.params.max_field:g} T"
            self.get_logger().warn(f"refused field command: {self.last_refused} (not written; pending commands "
                                   "dropped, field 0: a commander out of bounds is not trusted with the rest)")
            self._stop("refused command", keep_active=True)
            self._publish_status(refused=True)
            return
        stamp, now = stamp_ns(msg.header.stamp), self.now_ns()
        if stamp < 0:
            self.get_logger().warn(f"field command with a negative stamp ({stamp / NS_PER_S:.9f} s): applied now")
        elif 0 < stamp < now:
            self.get_logger().warn(f"field command {(now - stamp) * 1e-6:.3f} ms late: applied now "
                                   "(raise the planner's command_lead_time)")
        self.frame_id = msg.header.frame_id or self.frame_id
        with self.cond:
            if self.queue.push(stamp, bz, now):
                self.immediate = bz
            self.cond.notify()

    def _on_liveliness(self, info: Any) -> None:
        """A /field publisher went away (died or left): nobody is in charge, so the field goes off."""
        if info.alive_count_change >= 0 and info.not_alive_count_change <= 0:
            return
        with self.cond:
            on = self.active and (len(self.queue) > 0 or self.immediate is not None or self.bz != 0.0)
        if on:
            self.get_logger().warn(f"a /field publisher went away (liveliness lost; {info.alive_count} alive, "
                                   f"{info.not_alive_count} not): pending commands dropped, field off")
            self._stop("liveliness lost", keep_active=True)

    def _on_clock(self, jump: Any) -> None:
        """Sim time moved: the writer re-checks what is due."""
        with self.cond:
            self.cond.notify()

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # -- the writer thread -------------------------------------------------------------------
    def _write_loop(self) -> None:
        """Sleep until the first pending stamp on the ROS clock, write it, repeat."""
        if self.params.realtime_priority:
            try:  # pid 0: this thread (Linux), so only the writer is real-time
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.params.realtime_priority))
            except (OSError, AttributeError) as exc:
                self.get_logger().warn(f"realtime_priority {self.params.realtime_priority}: {exc} "
                                       "(the writer thread runs on the normal scheduler)")
        try:
            while True:
                with self.cond:
                    taken = self._next_due()
                    if taken is None:
                        return
                if taken[0] is None:
                    self._keepalive(taken[1])
                else:
                    self._write(taken[0], taken[1])
        except Exception as exc:  # noqa: BLE001 - a dead writer would leave the last field on: fault, field 0
            self._fault(f"writer thread failed: {type(exc).__name__}: {exc}")

    def _next_due(self) -> tuple[float | None, int] | None:
        """(Bz, epoch) of the command due now, or (None, epoch) for a keep-alive, waiting for
        either (under ``cond``); None to stop."""
        while not self.stopping:
            if not self.active:
                self.cond.wait()
                continue
            if self.immediate is not None:
                bz, self.immediate = self.immediate, None
                return bz, self.epoch
            wait: float | None = None   # seconds to the next command (None: none pending)
            if self.queue:
                now = self.now_ns()
                wait_ns = self.queue.stamps[0] - now
                if wait_ns <= 0:
                    due = self.queue.pop_due(now)
                    self.counts["skipped"] += len(due) - 1  # superseded by a later one already due
                    return due[-1][1], self.epoch
                wait = wait_ns / NS_PER_S
            keepalive = self._keepalive_wait(wait)
            if keepalive is not None and keepalive <= 0.0:
                return None, self.epoch
            # system time: sleep to the stamp; sim time: until the next /clock (it wakes us)
            if wait is not None and self.sim_time:
                wait = min(wait, SIM_POLL_S)
            self.cond.wait(min(w for w in (wait, keepalive) if w is not None)
                           if wait is not None or keepalive is not None else None)
        return None

    def _keepalive_wait(self, command_in: float | None) -> float | None:
        """Seconds until a keep-alive is due (<= 0: now; None: off, or nothing written yet).

        Due once no line went out for a period; a command due within half a period after that
        (``command_in`` s from now, ROS clock) is the keep-alive instead, unless it has not gone
        out 1.5 periods after the last line (a stalled sim clock): the watchdog's 2 periods
        always see a line.  (Under ``cond``.)"""
        period = self.keepalive_period
        if period <= 0.0 or self.bz is None:
            return None
        due = period - (time.monotonic() - self.last_line)
        if command_in is not None and command_in <= due + 0.5 * period:
            due += 0.5 * period
        return due

    def _write(self, bz: float, epoch: int) -> bool:
        """Write one line unless a stop came in between; a failure is a serial fault."""
        with self.io:
            with self.cond:
                if epoch != self.epoch or self.device is None:
                    return False
            try:
                self._send(bz)
                return True
            except DeviceFault as exc:
                fault = str(exc)
            except Exception as exc:  # noqa: BLE001 - any failure to write is a fault: field 0, stop commanding
                fault = f"{type(exc).__name__}: {exc}"
        self._fault(fault)
        return False

    def _keepalive(self, epoch: int) -> None:
        """Re-send the last field written (not echoed on /field/applied: no set-point change),
        unless a stop or a command came in between; a failure is a serial fault."""
        with self.io:
            with self.cond:
                if epoch != self.epoch or self.device is None or self.bz is None:
                    return
                if time.monotonic() - self.last_line < 0.5 * self.keepalive_period:
                    return   # a command line went out meanwhile
            try:
                self._send(self.bz, keepalive=True)
                return
            except DeviceFault as exc:
                fault = str(exc)
            except Exception as exc:  # noqa: BLE001 - as for a command line
                fault = f"{type(exc).__name__}: {exc}"
        self._fault(f"keep-alive: {fault}")

    def _send(self, bz: float, keepalive: bool = False) -> None:
        """Format, write (under ``io``) and echo one line on /field/applied (a keep-alive: counted only)."""
        line = self.template.format(bz=bz, current=bz * self.params.amps_per_tesla).encode()
        if self.device is None:  # callers check under ``io``, which _close takes to drop the port
            raise DeviceFault(f"writing {line!r}: the port is not open")
        t = self.device.send(line, self.now_ns)
        self.last_line = time.monotonic()
        if keepalive:
            self.counts["keepalives"] += 1
            return
        self.bz = bz
        self.counts["lines"] += 1
        try:  # the line is out; a failed echo is no serial fault
            self.applied_pub.publish(field_command(t, bz, self.frame_id))
        except Exception as exc:  # noqa: BLE001
            self.get_logger().warn(f"/field/applied not published: {type(exc).__name__}: {exc}")

    # -- stopping ----------------------------------------------------------------------------
    def _halt(self, keep_active: bool = False) -> None:
        """Drop everything pending and stop the writer from writing what it has taken (nor a
        keep-alive of the old field before the caller's field 0)."""
        with self.cond:
            self.epoch += 1
            self.last_line = time.monotonic()
            self.queue.clear()
            self.immediate = None
            self.active = self.active and keep_active
            self.cond.notify()

    def _stop(self, why: str, keep_active: bool = False) -> bool:
        """Halt and write field 0; False (and a serial fault) if that failed."""
        self._halt(keep_active)
        with self.io:
            if self.device is None:
                return True
            try:
                self._send(0.0)
                self.get_logger().info(f"field 0 written ({why})")
                return True
            except DeviceFault as exc:
                fault = str(exc)
        self._fault(fault, zero_tried=True)
        return False

    def _fault(self, what: str, zero_tried: bool = False) -> None:
        """A serial fault (any thread): halt, try field 0, report, and leave for ErrorProcessing."""
        self._halt()
        zero = "field 0 could not be written (the port failed)"
        if not zero_tried:
            with self.io:
                try:
                    if self.device is not None:
                        self._send(0.0)
                        zero = "field 0 written"
                except DeviceFault as exc:
                    zero = f"field 0 could not be written ({exc})"
        self.error = what
        self.get_logger().error(f"serial fault on {self.params.port}: {what}; {zero}; stopped commanding, "
                                "deactivating through ErrorProcessing")
        self._publish_status()
        self.fault_guard.trigger()

    def _on_fault(self) -> None:
        """Executor thread: take an active node through deactivate -> ErrorProcessing -> unconfigured."""
        if self.error and self.state_label() == "active":
            self.trigger_deactivate()

    def _close(self) -> None:
        with self.io:
            if self.device is not None:
                self.device.close()
                self.device = None
        if self.field_sub is not None:
            self.destroy_subscription(self.field_sub)
            self.field_sub = None

    def _apply_parameters(self, new: FieldDriverParameters, changed: set[str]) -> None:
        self.params = new

    # -- status ------------------------------------------------------------------------------
    def _publish_status(self, refused: bool = False) -> None:
        """/diagnostics and latched ~/status: state, port, last Bz written, counts, last error;
        level ERROR while a serial fault stands, WARN when not active and for a refusal."""
        state = self.state_label()
        level = (DiagnosticStatus.ERROR if self.error else
                 DiagnosticStatus.WARN if state != "active" or refused else DiagnosticStatus.OK)
        values = {"state": state, "port": self.params.port,
                  "bz": "unknown" if self.bz is None else repr(self.bz), **self.counts,
                  "last_refused": self.last_refused, "error": self.error}
        st = DiagnosticStatus(name=STATUS_NAME, hardware_id=self.params.port, level=level,
                              message=state + (f": {self.error}" if self.error else ""),
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
        self.status_pub.publish(msg)


def field_driver() -> FieldDriver:
    """The node (named like it, so that a configuration error is logged as ``[field_driver]``)."""
    return FieldDriver()


def main(args: list[str] | None = None) -> int:
    """Run the field driver until Ctrl-C or SIGTERM (field 0 written on the way out)."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    return run_node(field_driver, args)


if __name__ == "__main__":
    raise SystemExit(main())

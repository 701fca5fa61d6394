"""The coil amplifier's serial line: the line format, the port, and "write field 0 to this port".

Shared by the field driver node (which writes every command through ``AmplifierPort``) and the
launcher (ROS-free: when a driver process dies it writes field 0 itself with ``write_zero``,
from the driver's parameters in the launch config).  The defaults here are the driver's
parameter defaults.  ROS-free (pyserial only).
"""
from __future__ import annotations

import math
import re
import termios
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import serial

#: The default line per command (``{bz}`` in tesla).
LINE_FORMAT = "BZ {bz:.6e}\n"
#: The default keep-alive rate [Hz]: the current field is re-sent this often (0 = off), so an
#: amplifier-side watchdog can zero the coil when no line came for ``WATCHDOG_PERIODS / rate``.
KEEPALIVE_RATE = 10.0
#: Keep-alive periods without a line after which the reference watchdog (firmware/) zeroes the coil.
WATCHDOG_PERIODS = 2.0
#: The escapes ``line_format`` understands (a serial line needs its terminator: write it as \n).
ESCAPE = re.compile(r"\\(.)")
ESCAPES = {"n": "\n", "r": "\r", "t": "\t", "\\": "\\"}


class DeviceFault(Exception):
    """The serial port failed: it cannot be opened, a write error or timeout, a missing acknowledgement."""


def template(line_format: str) -> str:
    """``line_format`` with its escapes \\n, \\r, \\t and \\\\ decoded (other text, non-ASCII
    included, as written), checked: any failure is a ValueError naming the parameter."""
    text = ESCAPE.sub(lambda m: ESCAPES.get(m[1], m[0]), line_format)
    try:
        text.format(bz=0.0, current=0.0)
    except Exception as exc:  # noqa: BLE001 - KeyError, IndexError, ValueError, TypeError, AttributeError...
        raise ValueError(f"parameter line_format {line_format!r}: not a format of {{bz}} and "
                         f"{{current}}: {type(exc).__name__}: {exc}") from None
    return text


def ack_matcher(pattern: str) -> re.Pattern[str] | None:
    """The acknowledgement matcher of ``ack_pattern`` (None: no acknowledgement; text that is not
    a regular expression is matched literally)."""
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error:
        return re.compile(re.escape(pattern))


@dataclass(frozen=True)
class LineSettings:
    """What it takes to write a line to the amplifier (the driver's parameters of the same names)."""

    port: str = ""
    baud: int = 115200
    line_format: str = LINE_FORMAT
    amps_per_tesla: float = 1.0
    ack_pattern: str = ""
    ack_timeout: float = 0.1
    write_timeout: float = 0.5

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> LineSettings:
        """From a node's ROS parameters (a launch config's blocks; unknown keys ignored, missing
        ones take the driver's defaults); a ValueError names a value of the wrong type."""
        defaults = cls()
        values: dict[str, Any] = {}
        for name, kind in (("port", str), ("baud", int), ("line_format", str), ("amps_per_tesla", float),
                           ("ack_pattern", str), ("ack_timeout", float), ("write_timeout", float)):
            v = params.get(name, getattr(defaults, name))
            ok = isinstance(v, str) if kind is str else (
                isinstance(v, int) if kind is int else isinstance(v, (int, float)) and math.isfinite(v))
            if isinstance(v, bool) or not ok:
                raise ValueError(f"parameter {name} = {v!r} is not a {kind.__name__}")
            values[name] = kind(v)
        return cls(**values)

    def line(self, bz: float, text: str | None = None) -> bytes:
        """The line for field ``bz`` [T] (``text``: the decoded template, else ``line_format``'s)."""
        return (text if text is not None else template(self.line_format)).format(
            bz=bz, current=bz * self.amps_per_tesla).encode()


class AmplifierPort:
    """The amplifier's port (opened exclusively): writes a line, then waits for the
    acknowledgement if one is configured."""

    def __init__(self, s: LineSettings) -> None:
        self.ack, self.ack_timeout, self.port = ack_matcher(s.ack_pattern), s.ack_timeout, s.port
        try:
            self.serial = serial.Serial(s.port, s.baud, timeout=0, write_timeout=s.write_timeout, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceFault(f"cannot open {s.port!r}: {exc}") from None

    def send(self, line: bytes, now_ns: Callable[[], int] = time.time_ns) -> int:
        """Write ``line``; the instant [ns] (of ``now_ns``) the write returned (DeviceFault on failure)."""
        try:
            if self.ack is not None:
                self.serial.reset_input_buffer()  # an acknowledgement counts only after its line
            self.serial.write(line)
            t = now_ns()
            if self.ack is not None:
                self._await_ack(line, self.ack)
            return t
        except (serial.SerialException, OSError, termios.error) as exc:  # SerialTimeoutException is one
            raise DeviceFault(f"writing {line!r}: {exc or type(exc).__name__}") from None

    def _await_ack(self, line: bytes, ack: re.Pattern[str]) -> None:
        deadline = time.monotonic() + self.ack_timeout
        pending = b""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise DeviceFault(f"no acknowledgement matching {ack.pattern!r} within "
                                  f"{self.ack_timeout:g} s of {line!r}")
            self.serial.timeout = remaining
            pending += self.serial.read_until(b"\n")
            *lines, pending = pending.split(b"\n")
            if any(ack.search(x.decode("utf-8", "replace").strip("\r")) for x in lines):
                return

    def close(self) -> None:
        try:
            self.serial.close()
        except (serial.SerialException, OSError):
            pass


def write_zero(s: LineSettings) -> bytes:
    """Open the port, write the field-0 line (and await its acknowledgement if one is
    configured), close; the line written.  DeviceFault (port, write or ack) or ValueError
    (no port, bad template) on failure."""
    if not s.port:
        raise ValueError("parameter port is not set")
    line = s.line(0.0)
    device = AmplifierPort(s)
    try:
        device.send(line)
    finally:
        device.close()
    return line

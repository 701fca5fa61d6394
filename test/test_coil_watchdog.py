"""The reference watchdog sketch (firmware/coil_watchdog/coil_watchdog.ino) agrees with the field
driver: its constants are the driver's defaults (read from the .ino text), and its parse and
timeout logic, compiled for this host with g++ and stand-ins for the Arduino functions, drives
and zeroes the output on the lines the driver writes (``core.amplifier``'s line format).

No Arduino toolchain here (arduino-cli, avr-gcc): the sketch is not compiled for a board.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from microdubins_ros.core.amplifier import KEEPALIVE_RATE, LINE_FORMAT, WATCHDOG_PERIODS, LineSettings

ROOT = Path(__file__).resolve().parent.parent
SKETCH = ROOT / "firmware" / "coil_watchdog" / "coil_watchdog.ino"
#: Stand-ins for the Arduino core, then the sketch, then a driver reading a script on stdin:
#: ``T ms`` sets millis(), ``L text`` sends text + "\n", ``R text`` sends text alone; after each
#: step loop() runs and one line ``pwm dir led acks`` shows the outputs.
HARNESS = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <cstdio>
#include <cstring>
#include <string>
#define HIGH 1
#define LOW 0
#define OUTPUT 1
#define LED_BUILTIN 13
static unsigned int now_ms = 0;   // 32 bits, as the AVR's unsigned long (it wraps after 49.7 days)
static int pins[64];
unsigned int millis() { return now_ms; }
void pinMode(unsigned char, unsigned char) {}
void digitalWrite(unsigned char pin, unsigned char v) { pins[pin] = v; }
void analogWrite(unsigned char pin, int v) { pins[pin] = v; }
struct FakeSerial {
  std::string in, out; size_t pos = 0;
  void begin(unsigned long) {}
  int available() { return (int)(in.size() - pos); }
  int read() { return pos < in.size() ? (unsigned char)in[pos++] : -1; }
  size_t print(const char *s) { out += s; return strlen(s); }
} Serial;
#define long int                   // the sketch's unsigned long: 32 bits, as on the AVR
#include "coil_watchdog.ino"
#undef long
static void show() {
  size_t acks = 0;
  for (size_t i = Serial.out.find("OK\r\n"); i != std::string::npos; i = Serial.out.find("OK\r\n", i + 1)) acks++;
  printf("%d %d %d %zu\n", pins[PWM_PIN], pins[DIR_PIN], pins[FAULT_LED], acks);
}
int main() {
  setup(); show();
  char buf[512];
  while (fgets(buf, sizeof buf, stdin)) {
    std::string s(buf);
    if (!s.empty() && s.back() == '\n') s.pop_back();
    if (s[0] == 'T') now_ms = strtoul(s.c_str() + 2, 0, 10);
    else if (s[0] == 'L') Serial.in += s.substr(2) + "\n";
    else if (s[0] == 'R') Serial.in += s.substr(2);
    loop(); show();
  }
}
"""


def constants(text: str) -> dict[str, str]:
    """``#define NAME VALUE`` and ``const ... NAME[] = "..."`` of the sketch."""
    out = {m[1]: m[2] for m in re.finditer(r"^#define\s+(\w+)\s+(\S+)", text, re.M)}
    out.update({m[1]: m[2] for m in re.finditer(r'^const char (\w+)\[\] = "([^"]*)";', text, re.M)})
    out.update({m[1]: m[2] for m in re.finditer(r"^const char (\w+) = '(\\?.)';", text, re.M)})
    return out


def test_the_sketch_uses_the_drivers_defaults():
    c = constants(SKETCH.read_text())
    assert float(c["KEEPALIVE_RATE_HZ"]) == KEEPALIVE_RATE
    timeout_ms = int(c["TIMEOUT_MS"].rstrip("UL"))
    assert timeout_ms == round(WATCHDOG_PERIODS / KEEPALIVE_RATE * 1000)   # 2 / keepalive_rate
    assert int(c["BAUD"]) == LineSettings().baud
    prefix = LINE_FORMAT.split("{", 1)[0]
    assert c["PREFIX"] == prefix == "BZ " and LINE_FORMAT.endswith("\n") and c["TERMINATOR"] == "\\n"
    assert re.fullmatch(r"BZ \{bz:\.6e\}\n", LINE_FORMAT)   # one number after the prefix: what the sketch parses
    assert c["SEND_ACK"] == "0" and LineSettings().ack_pattern == ""   # the driver expects no answer by default
    rig = (ROOT / "config" / "rig.yaml").read_text()
    assert re.search(r"^\s+max_field: (\S+)", rig, re.M)[1] == c["FULL_SCALE_T"]   # full scale = the rig's limit


@pytest.fixture(scope="module")
def watchdog(tmp_path_factory):
    """A function running a script through the sketch built for this host (SEND_ACK 0 or 1)."""
    gxx = shutil.which("g++")
    if gxx is None:
        pytest.skip("no g++ on this host: the sketch's logic is not run")
    folder = tmp_path_factory.mktemp("watchdog")
    (folder / "harness.cpp").write_text(HARNESS)
    built = {}
    for ack in (0, 1):
        exe = folder / f"watchdog{ack}"
        out = subprocess.run([gxx, "-std=c++17", "-Wall", "-Werror", f"-DSEND_ACK={ack}", "-I", str(SKETCH.parent),
                              "-o", str(exe), str(folder / "harness.cpp")], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        built[ack] = exe

    def run(script: list[str], ack: int = 0) -> list[tuple[int, int, int, int]]:
        out = subprocess.run([str(built[ack])], input="\n".join(script) + "\n", capture_output=True, text=True,
                             timeout=30)
        assert out.returncode == 0, out.stderr
        return [tuple(int(x) for x in row.split()) for row in out.stdout.splitlines()]
    return run


def send(bz: float) -> str:
    """The script step sending the driver's default line for ``bz`` (its newline added by the harness)."""
    return "L " + LineSettings().line(bz).decode().removesuffix("\n")


def test_the_sketch_follows_the_lines_and_zeroes_after_the_timeout(watchdog):
    timeout = round(WATCHDOG_PERIODS / KEEPALIVE_RATE * 1000)
    steps = ["T 1000", send(0.01),               # 0.01 / 0.02 full scale: duty 128, Bz > 0
             f"T {1000 + timeout // 2}", send(0.01),  # a keep-alive
             f"T {1000 + timeout // 2 + timeout}",     # exactly the timeout since it: still on
             f"T {1000 + timeout // 2 + timeout + 1}",  # past it: off
             send(-0.02),                         # full scale, Bz < 0
             "L BZ nonsense",                      # garbage: off at once
             send(-0.005) + "\r",                 # CRLF line ending
             send(0.03),                          # above full scale: off
             "L BZ 1.000000e-02 I 0.0200",         # another line_format: off
             "L BZ " + "1" * 60, send(0.004),      # a line too long: off; the next one counts again
             "R BZ 5.0000", "R 00e-03",            # a line in pieces: nothing until its end
             "L ",
             "T 4294967290", send(0.01),           # long after the last line: off; millis() near its wrap
             "T 100",                              # wrapped: 106 ms since
             f"T {timeout}"]                       # 206 ms since: off
    got = watchdog(steps)
    assert got == [
        (0, 0, 1, 0),                      # power-up: off
        (0, 0, 1, 0), (128, 0, 0, 0),
        (128, 0, 0, 0), (128, 0, 0, 0),
        (128, 0, 0, 0), (0, 0, 1, 0),
        (255, 1, 0, 0), (0, 0, 1, 0), (64, 1, 0, 0), (0, 0, 1, 0), (0, 0, 1, 0),
        (0, 0, 1, 0), (51, 0, 0, 0),
        (51, 0, 0, 0), (51, 0, 0, 0), (64, 0, 0, 0),
        (0, 0, 1, 0), (128, 0, 0, 0), (128, 0, 0, 0), (0, 0, 1, 0)], got


def test_the_sketch_acknowledges_valid_lines_when_built_to(watchdog):
    got = watchdog([send(0.01), send(0.01), "L BZ nonsense", send(0.0)], ack=1)
    assert [acks for *_, acks in got] == [0, 1, 2, 2, 3]
    assert got[-1][:3] == (0, 0, 0)   # field 0 from a line: driven (at 0), not a fault
    assert [acks for *_, acks in watchdog([send(0.01), send(0.0)])] == [0, 0, 0]   # SEND_ACK 0: silent

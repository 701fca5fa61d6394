"""Stops every process a test run left behind, however the run ended (even by SIGKILL).

conftest starts this program once per pytest process, in a session of its own, with a pipe on
stdin whose write end only pytest holds, and gives every child it starts the run's token in the
environment variable ``MICRODUBINS_TEST_RUN``.  When pytest exits for any reason the pipe closes;
the reaper then finds the processes whose environment carries the token (launchers, nodes,
their children — whatever their process group or session), sends SIGTERM, and SIGKILL to any
still alive after a grace period.  Linux (/proc) only; standard library only, so it starts fast.

Usage: ``python test/reaper.py TOKEN [GRACE_S]`` (stdin: the pipe).
"""
from __future__ import annotations

import os
import signal
import sys
import time

VARIABLE = "MICRODUBINS_TEST_RUN"


def carriers(token: str) -> list[int]:
    """Pids of the processes (other than this one) started with ``VARIABLE=token``."""
    want = f"{VARIABLE}={token}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if want in f.read().split(b"\0"):
                    found.append(int(entry))
        except OSError:          # gone, or a kernel thread
            continue
    return found


def signal_all(pids: list[int], sig: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, sig)
        except (ProcessLookupError, PermissionError):
            pass


def reap(token: str, grace: float = 5.0) -> list[int]:
    """SIGTERM every carrier of ``token``, SIGKILL those left after ``grace`` s; the pids hit."""
    hit: set[int] = set()
    deadline = time.monotonic() + grace
    while (pids := carriers(token)) and time.monotonic() < deadline:
        signal_all([p for p in pids if p not in hit], signal.SIGTERM)   # late children too
        hit.update(pids)
        time.sleep(0.1)
    for _ in range(20):          # a launcher may respawn a node while it dies
        pids = carriers(token)
        if not pids:
            break
        hit.update(pids)
        signal_all(pids, signal.SIGKILL)
        time.sleep(0.05)
    return sorted(hit)


def main(argv: list[str]) -> int:
    token = argv[0]
    grace = float(argv[1]) if len(argv) > 1 else 5.0
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is for pytest; this cleans up after it
    while sys.stdin.buffer.read(65536):            # until pytest's end of the pipe closes
        pass
    hit = reap(token, grace)
    if hit:
        print(f"test reaper: stopped {len(hit)} process(es) the test run left running: {hit}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Keyboard controls for ``replay`` and ``record`` when stdin is a terminal (as ros2 bag's).

:func:`terminal_keys` puts the terminal in cbreak mode (each key arrives at once, no echo;
Ctrl-C still sends SIGINT) while its block runs, hands what is typed to ``on_input`` in a
daemon thread, and restores the terminal on every exit path. Nothing happens unless stdin and stdout are
both terminals (interactive use: a script or test that pipes the output never has its terminal
changed, so a killed child cannot leave it without echo), or when stdin is the controlling
terminal of a background job (a mode change or a read would stop the process with
SIGTTOU/SIGTTIN).
"""
from __future__ import annotations

import os
import select
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def foreground(fd: int) -> bool:
    """False when ``fd`` is our controlling terminal and we run in the background (``&``)."""
    try:
        return os.tcgetpgrp(fd) == os.getpgrp()
    except OSError:          # not our controlling terminal: no job control applies
        return True


def _stdout_is_a_terminal() -> bool:
    try:
        return sys.stdout is not None and os.isatty(sys.stdout.fileno())
    except (OSError, ValueError):
        return False


@contextmanager
def terminal_keys(on_input: Callable[[bytes], bytes], banner: str,
                  enabled: bool = True) -> Iterator[bool]:
    """While the block runs, feed typed bytes to ``on_input(data) -> rest`` (``rest``, an
    incomplete key sequence, is prepended to the next read); print ``banner`` on stderr when
    the keys are on. Yields whether they are."""
    fd = -1
    if enabled and sys.stdin is not None:
        try:
            fd = sys.stdin.fileno()
        except (OSError, ValueError):
            fd = -1
    if fd < 0 or not os.isatty(fd) or not _stdout_is_a_terminal() or not foreground(fd):
        yield False
        return
    import termios
    old = termios.tcgetattr(fd)
    new = termios.tcgetattr(fd)
    new[3] &= ~(termios.ICANON | termios.ECHO)
    new[6][termios.VMIN], new[6][termios.VTIME] = 1, 0
    stop = threading.Event()

    def read() -> None:
        pending = b""
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            try:
                chunk = os.read(fd, 64)
            except OSError:
                return
            if not chunk:
                return
            pending = on_input(pending + chunk)

    termios.tcsetattr(fd, termios.TCSADRAIN, new)
    thread = threading.Thread(target=read, name="keyboard", daemon=True)
    try:
        thread.start()
        print(banner, file=sys.stderr)
        yield True
    finally:
        stop.set()
        thread.join(1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, old)

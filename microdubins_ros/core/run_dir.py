"""The launcher's run folder: ``<tmp>/microdubins-launch-*`` (the params file, the planner's goal
record), holding its owner's pid.  A launcher killed by SIGKILL cannot remove its folder; the
next launcher removes every folder whose owner is gone.  ROS-free.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

#: Run folders are ``<tmp>/RUN_DIR_PREFIX*``, each with "PID START" of its launcher in ``OWNER_FILE``.
RUN_DIR_PREFIX = "microdubins-launch-"
OWNER_FILE = "launcher.pid"


def new_run_dir() -> tempfile.TemporaryDirectory[str]:
    """A new run folder owned by this process, after removing the stale ones."""
    remove_stale_run_dirs()
    folder = tempfile.TemporaryDirectory(prefix=RUN_DIR_PREFIX)
    (Path(folder.name) / OWNER_FILE).write_text(owner_line() + "\n")
    return folder


def _owner_alive(text: str) -> bool:
    """True if the process ``text`` names ("PID START", START from /proc/PID/stat) still runs."""
    pid, _, start = text.strip().partition(" ")
    if not pid.isdigit():
        return False
    stat = _proc_stat(int(pid))
    if stat is not None:
        return stat[0] != "Z" and (not start or stat[19] == start)
    if Path("/proc/self/stat").exists():
        return False
    try:  # no /proc: a live pid is all we can tell
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _proc_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (state first), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def owner_line(pid: int | None = None) -> str:
    """"PID START" of a process (this one by default): what a run folder's ``OWNER_FILE`` holds."""
    pid = os.getpid() if pid is None else pid
    stat = _proc_stat(pid)
    return f"{pid} {stat[19] if stat else ''}".strip()


def remove_stale_run_dirs(tmp: str | os.PathLike[str] | None = None, older_than: float = 60.0) -> list[Path]:
    """Remove this user's run folders whose launcher is gone (SIGKILLed); the folders removed.

    A folder without ``OWNER_FILE`` (from an older version, or one just being made) is removed
    only once it is ``older_than`` seconds old.
    """
    removed = []
    for folder in Path(tmp if tmp is not None else tempfile.gettempdir()).glob(RUN_DIR_PREFIX + "*"):
        try:
            info = folder.lstat()
            if not folder.is_dir() or folder.is_symlink() or info.st_uid != os.getuid():
                continue
            owner = folder / OWNER_FILE
            if owner.is_file():
                if _owner_alive(owner.read_text()):
                    continue
            elif time.time() - info.st_mtime < older_than:
                continue
        except OSError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed

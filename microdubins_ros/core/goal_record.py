"""The planner's record of the goal it is executing, kept in a small JSON file.

A planner process that dies mid-plan (SIGKILL, crash) cannot report its goal; the next planner
process (a respawn) reads the record at start-up and reports that goal as ``aborted``, so a
client waiting for the verdict gets one.  Written on ``executing``, removed on every verdict.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

#: Verdicts: the states after which a goal is over.
TERMINAL_STATES = ("arrived", "failed", "cancelled", "aborted", "preempted")


class GoalRecord:
    """One JSON file holding the status fields of the goal being executed (or nothing)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def save(self, fields: dict[str, str]) -> None:
        """Record ``fields`` atomically (a reader never sees half a file)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(fields))
        os.replace(tmp, self.path)

    def clear(self) -> None:
        """Forget the record (the goal got its verdict)."""
        self.path.unlink(missing_ok=True)

    def take(self) -> dict[str, str] | None:
        """The record left by a previous process, removed; None if there is none (or it is unreadable)."""
        try:
            fields = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None
        finally:
            self.clear()
        return fields if isinstance(fields, dict) else None


def record_path(node_name: str, domain_id: str, run_dir: str | None = None, ros_home: str | None = None) -> Path:
    """Where the planner ``node_name`` keeps its record: the launcher's run folder, else $ROS_HOME."""
    base = Path(run_dir) if run_dir else Path(ros_home or Path.home() / ".ros") / "microdubins"
    return base / f"{node_name.strip('/').replace('/', '_') or 'planner'}_domain{domain_id or 0}.goal.json"

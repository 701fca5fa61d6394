"""Which robots' measured poses the planner may use: a pose with a non-finite value (the tracker
bridge's NaN for a lost track) makes that robot *unknown*, never the others; no arrival is judged
and no plan starts from an unknown robot, and a plan whose robots stay unknown past its end by
``pose_timeout`` fails naming them.  ROS-free (the planner node's pose intake uses it).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from .execution import PlannerState, PlanningError
from .units import NS_PER_S, BoolArray, FloatArray


def known_rows(states: FloatArray) -> BoolArray:
    """Robots (rows of ``states`` (N, 3)) whose pose is finite in every value."""
    known: BoolArray = np.all(np.isfinite(states), axis=1)
    return known


def not_backed(names: Sequence[str]) -> str:
    """"robot1's pose is" / "robot1's and robot2's poses are" ... not backed by a detection."""
    owners = " and ".join(f"{n}'s" for n in names)
    return f"{owners} {'pose is' if len(names) == 1 else 'poses are'} not backed by a detection (track lost)"


class PoseWatch:
    """Per robot: whether its latest pose is known, and the stamp of its last known one."""

    def __init__(self, n: int) -> None:
        self.known = np.zeros(n, dtype=bool)
        self.last_known_ns = np.full(n, -1, dtype=np.int64)
        self.latest_ns = -1

    def seen(self, t_ns: int, states: FloatArray) -> BoolArray:
        """Take a pose set: a robot with any non-finite value becomes all NaN (unknown); the
        known rows' stamp is remembered (a set older than the latest changes only its rows).
        The known mask."""
        known = known_rows(states)
        states[~known] = np.nan
        if t_ns >= self.latest_ns:
            self.known, self.latest_ns = known.copy(), int(t_ns)
        self.last_known_ns[known] = np.maximum(self.last_known_ns[known], int(t_ns))
        return known

    def unknown(self, robots: Sequence[int]) -> list[int]:
        """The ``robots`` whose latest pose is unknown."""
        return [int(r) for r in robots if not self.known[r]]

    def overdue(self, robots: Sequence[int], t_end_ns: int, now_ns: int, timeout: float,
                names: Sequence[str]) -> str | None:
        """Why a plan of ``robots`` ending at ``t_end_ns`` fails at ``now_ns``: some of them had no
        known pose since its end for ``timeout`` [s]; None while waiting or when none is missing."""
        if now_ns < t_end_ns + int(timeout * NS_PER_S):
            return None
        missing = [int(r) for r in robots if not self.known[r] or self.last_known_ns[r] < t_end_ns]
        if not missing:
            return None
        ages = [self.age(r, now_ns) for r in missing]
        return (f"{not_backed([names[r] for r in missing])}: {', '.join(ages)}; waited {timeout:g} s "
                "past the plan's end (pose_timeout)")

    def age(self, r: int, now_ns: int) -> str:
        """'last known pose 3.2 s ago' or 'no known pose yet' for robot ``r``."""
        seen = int(self.last_known_ns[r])
        return "no known pose yet" if seen < 0 else f"last known pose {(now_ns - seen) / NS_PER_S:.3g} s ago"


def wait_for_known(state: PlannerState, watch: PoseWatch, robots: Sequence[int], names: Sequence[str],
                   now: Callable[[], int], timeout: float, superseded: Callable[[], bool],
                   wall_cap: float = 60.0) -> bool:
    """Wait until the latest measured pose of every one of ``robots`` is known (True); False at
    once when ``superseded()`` (the newer request decides: a preemption, not a failure);
    PlanningError naming the unknown ones after ``timeout`` [s of ``now``] (at most ``wall_cap``
    [s wall])."""
    t0, wall0 = now(), time.monotonic()
    while True:
        with state.lock:
            measured = state.measured
        if measured is not None:
            missing = [int(r) for r in robots if not np.all(np.isfinite(measured[1][r]))]
            if not missing:
                return True
        else:
            missing = list(robots)
        waited = (now() - t0) / NS_PER_S
        if superseded():
            return False
        if waited > timeout or time.monotonic() - wall0 > wall_cap:
            ages = ", ".join(watch.age(r, now()) for r in missing)
            raise PlanningError(f"{not_backed([names[r] for r in missing])}: {ages}; no plan from an "
                                f"unknown pose (waited {max(waited, 0.0):.3g} s, pose_timeout {timeout:g} s)")
        time.sleep(0.01)

"""The planner's execution check: what a measured pose set means for the executing plan.

At or after the plan's end (``t_end``) the goal has arrived (final error within tolerance), is
replanned (closed loop, replans left) or has failed; while it runs, a deviation from the
prediction (the commands through the coil's lag with τ > 0) beyond ``replan_threshold`` asks for
a replan, except within ``replan_min_remaining`` of the end.  The planner node and the
closed-loop runner (``core.closed_loop``) both act on the ``Verdict`` this returns.  ROS-free.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .execution import ActivePlan, PlannerState, final_error, target_errors
from .lag_compensation import lagged_predict
from .units import NS_PER_S, FloatArray

#: How long past a plan's end the check waits for the applier's report of its field-off [ns sim]
#: (a report lost, or an applier whose stamps run early: then the end is read as planned).
OFF_REPORT_WAIT_NS = 5 * NS_PER_S


class CheckSettings(Protocol):
    """The parameter values the check reads (the node's ``PlannerParameters``)."""

    @property
    def goal_tolerance(self) -> float: ...  # [m]
    @property
    def closed_loop(self) -> bool: ...
    @property
    def replan_threshold(self) -> float: ...  # [m]
    @property
    def replan_min_remaining(self) -> float: ...  # [s]
    @property
    def max_replans(self) -> int: ...


@dataclass(frozen=True)
class Verdict:
    """``action`` "arrived", "failed" or "replan"; the fields to add to the plan's (final errors,
    arrival time) and the reason."""

    action: str
    reason: str = ""
    fields: dict[str, str] = field(default_factory=dict)


def check_execution(plan: ActivePlan, t: int, states: FloatArray, state: PlannerState, radius: FloatArray,
                    settings: CheckSettings) -> Verdict | None:
    """Arrival at the plan's end, or a deviation replan while it runs, from the states (N, 3)
    measured at ``t`` [ns]; None when nothing is to be done.  Where an applier reports what it
    applied (``state.echoes``), the end is read only once it reported the plan's field-off (and
    as much later as that came late; ``OFF_REPORT_WAIT`` s past the end without the report, as
    planned)."""
    end = plan.t_end_ns
    if state.echoes and plan.last_on_ns is not None:
        if plan.off_applied_ns is None and end <= t < end + OFF_REPORT_WAIT_NS:
            return None  # the off not reported yet: the robots may still move (``note_applied``)
        end += plan.off_delay_ns
    if t >= end:
        err = final_error(plan, states[:, :2])
        fields = {"final_error": f"{err:.9g}", "arrival_time": f"{(t - plan.t_start_ns) / NS_PER_S:.9f}"}
        if plan.request.kind == "fleet":
            fields["final_errors"] = ",".join(f"{e:.9g}" for e in target_errors(plan.request, states[:, :2]))
        if err <= settings.goal_tolerance:
            return Verdict("arrived", "", fields)
        if settings.closed_loop and plan.request.replans < settings.max_replans:
            return Verdict("replan", f"final error {err:.3g} m > tolerance", fields)
        return Verdict("failed", f"final error {err:.3g} m > tolerance {settings.goal_tolerance:g} m", fields)
    if not settings.closed_loop or t < plan.t_start_ns:
        return None
    if (plan.t_end_ns - t) / NS_PER_S < settings.replan_min_remaining or t >= plan.t_end_ns:
        return None
    idx = list(plan.request.robots)
    assert plan.qm is not None  # (``start_plan`` sets it)
    with state.lock:
        if plan.lag_states is None:
            pred = state.timeline.predict(plan.start_states[idx], radius[idx], plan.qm[idx], plan.t_start_ns, t)
        else:
            segs = state.timeline.segments(plan.t_start_ns, t)
    if plan.lag_states is not None:  # the commands through the coil's lag, from the state at t_start
        pred = lagged_predict(plan.lag_states[idx], radius[idx], plan.qm[idx], segs,
                              plan.lag_field, plan.coil_time_constant)[0]
    dev = float(np.hypot(*(pred[:, :2] - states[idx, :2]).T).max())
    if dev > settings.replan_threshold and plan.request.replans < settings.max_replans:
        return Verdict("replan", f"deviation {dev:.3g} m")
    return None

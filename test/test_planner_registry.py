"""The planner registry: dispatch by (kind, method), "auto" choice, and adding a planner."""
from __future__ import annotations

import time
import types

import numpy as np
import pytest

from microdubins_ros.core.execution import Request, plan_request
from microdubins_ros.core.planning import PLANNERS, Problem, methods, registry, solve
from microdubins_ros.core.planning.result import finished
from microdubins_ros.core.schedule import Schedule

pytestmark = pytest.mark.ros

PAIR = np.array([[0.0, 0.0, 0.0], [7.0, 0.0, np.pi / 3]])


def test_every_registered_planner_answers_its_kind_with_one_result_type():
    problems = {"goal": Problem("goal", np.zeros((1, 3)), 1.0, 1.0, 1.0, np.array([[4.0, 4.0]])),
                "rendezvous": Problem("rendezvous", PAIR, np.ones(2), np.ones(2)),
                "fleet": Problem("fleet", PAIR, np.ones(2), np.array([1.0, 1.4]), 1.0,
                                 PAIR[:, :2] + np.array([[1.0, 2.0], [-1.0, 1.0]]))}
    assert {kind for kind, _ in PLANNERS} == set(problems)
    for kind, method in PLANNERS:
        res = solve(problems[kind], method, p=3, starts=20, time_limit=1.0)
        assert res.success, (kind, method, res.message)
        assert (res.kind, res.method) == (kind, method)
        assert res.final_states.shape == ((1, 3) if kind == "goal" else (2, 3))
        assert res.T == pytest.approx(res.durations.sum()) and res.solve_time > 0
        d = res.to_dict()
        assert {"T", "durations", "signs", "switch_times", "success", "message", "residual", "lower_bound",
                "gap", "final_states", "solve_time", "method"} <= set(d)


def test_auto_takes_the_first_planner_that_applies():
    same = Problem("rendezvous", PAIR, np.ones(2), np.ones(2))
    mixed = Problem("rendezvous", PAIR, np.ones(2), np.array([1.0, 1.3]))
    assert solve(same, p=3).method == "exact"
    assert solve(mixed, p=3).method == "sqp"
    with pytest.raises(ValueError, match="does not apply.*different rates"):
        solve(mixed, "exact", p=3)
    with pytest.raises(ValueError, match="method must be one of auto, exact, sqp"):
        solve(same, "ipopt", p=3)
    assert methods("goal") == ["exact", "sqp", "arena"]


def test_a_new_planner_is_one_module_and_one_registry_line(monkeypatch):
    """What docs/planners.md promises: the node's plan_request() finds a planner added to PLANNERS."""
    def plan(problem, options):
        sched = Schedule.from_theta([np.pi])  # half a turn on the start circle
        return finished(problem, "half-turn", sched, np.array([np.pi]), 1, 1, "half a turn", 0.0,
                        time.perf_counter())
    module = types.SimpleNamespace(plan=plan, supports=lambda problem: None)
    # registered first, so that method "auto" (what the node asks for) picks it
    monkeypatch.setattr(registry, "PLANNERS", {("goal", "half-turn"): module, **registry.PLANNERS})
    res = plan_request(Request("goal", (0,), (2.0, 0.0), "g"), np.zeros((1, 3)), np.ones(1), np.ones(1), 1, 1.0)
    assert res.method == "half-turn" and res.final_states[0, :2] == pytest.approx([2.0, 0.0])

"""Planners behind one interface: ``solve(Problem(...), method)`` → ``PlanResult``; for one robot
to a point, ``plan_min_time`` (``point.py``).

``registry.PLANNERS`` maps (problem kind, method) to a planner module; see docs/planners.md
for how to add one.
"""
from .limits import Limits
from .point import plan_min_time, point_problem
from .problem import Options, Problem, check_p
from .registry import PLANNERS, methods, planner_for, solve
from .result import PlanResult

__all__ = ["Limits", "Options", "Problem", "PlanResult", "PLANNERS", "check_p", "methods", "plan_min_time",
           "planner_for", "point_problem", "solve"]

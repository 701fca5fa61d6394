"""Deprecated alias of ``microdubins_ros.core.planning.point``: import ``plan_min_time`` and
``point_problem`` from ``microdubins_ros.core.planning`` instead (kept for scripts that import
this module; it warns once on import)."""
from __future__ import annotations

import warnings

from .planning.point import PlanResult, plan_min_time, point_problem, smallest_p

warnings.warn("microdubins_ros.core.planner is deprecated: import plan_min_time and point_problem from "
              "microdubins_ros.core.planning", DeprecationWarning, stacklevel=2)

__all__ = ["PlanResult", "plan_min_time", "point_problem", "smallest_p"]

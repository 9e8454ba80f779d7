"""Coverage path planning on the scanned surface: ``plan(cloud, coverage, spray) -> ToolPath``."""

from paintopt.coverage.io import load_toolpath, save_toolpath, summarize, toolpath_from_json, toolpath_to_json
from paintopt.coverage.planner import plan, plan_for_problem, stroke_spacing

__all__ = [
    "plan",
    "plan_for_problem",
    "stroke_spacing",
    "toolpath_to_json",
    "toolpath_from_json",
    "save_toolpath",
    "load_toolpath",
    "summarize",
]

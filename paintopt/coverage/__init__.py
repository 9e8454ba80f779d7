"""Coverage path planning on the scanned surface: ``plan(cloud, coverage, spray) -> ToolPath``."""

from paintopt.coverage.io import load_toolpath, save_toolpath, summarize, toolpath_from_json, toolpath_to_json
from paintopt.coverage.planner import plan, plan_for_problem, stroke_spacing

__all__ = [
    "load_toolpath",
    "plan",
    "plan_for_problem",
    "save_toolpath",
    "stroke_spacing",
    "summarize",
    "toolpath_from_json",
    "toolpath_to_json",
]

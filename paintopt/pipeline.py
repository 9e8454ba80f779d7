"""The whole pipeline in one place: Problem -> Cloud -> ToolPath -> JointPath -> Trajectory.

``run(problem)`` computes every stage and returns a :class:`SolveResult` (no files written);
``write_outputs(result, out_dir)`` writes the output folder atomically. The CLI's ``solve`` is
these two calls plus progress and a summary. Each stage can be swapped from a notebook::

    problem = load_problem("problems/default.yaml")
    result = run(problem, solver="pinv")
    write_outputs(result, "out/pinv")
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from paintopt.exceptions import ValidationFailed
from paintopt.problem import Problem
from paintopt.types import Cloud, JointPath, Mesh, ToolPath, Trajectory

log = logging.getLogger(__name__)

#: Called as ``progress(stage, done, total)``; ``total`` is 0 for a stage without steps.
ProgressFn = Callable[[str, int, int], None]


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


@dataclass(frozen=True)
class SolveResult:
    """Everything one solve produced, in memory."""

    problem: Problem
    solver: str
    robot: Any
    cloud: Cloud
    tool_path: ToolPath
    joint_path: JointPath
    feasibility: Any
    trajectory: Trajectory
    validation: Any
    paint: Any
    scene_meshes: dict[str, Mesh]
    timings_s: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)


class _Clock:
    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    def time(self, name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
        return out

"""``paintopt path PROBLEM.yaml``: scan -> plan, writing toolpath.json and toolpath.png atomically."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from paintopt.coverage.io import save_toolpath, summarize
from paintopt.coverage.planner import plan_for_problem
from paintopt.problem import Problem

log = logging.getLogger(__name__)

OUTPUT_FILES = ("toolpath.json", "toolpath.png")


def run_path(problem: Problem, *, out: Path | None = None, plot: bool = True, force: bool = False) -> dict[str, Any]:
    """Scan the part, plan the coverage path, write ``toolpath.json`` (and ``toolpath.png``).

    The output folder is checked and locked before the scan; files are first written to a
    temporary folder beside ``out``, then moved into place, so a failure never leaves
    half-written output. Returns the path summary plus ``"out"`` and ``"files"``.

    Args:
        problem: the loaded problem.
        out: output folder (default ``problem.outputs.dir``).
        plot: also write ``toolpath.png``.
        force: write into a paintopt output even where it holds files of the same name that
            paintopt did not write.

    Raises:
        OutputDirError: before the scan, if the output folder may not be written.
    """
    from paintopt.export.folder import OutputDir
    from paintopt.scan import scan

    with OutputDir(out if out is not None else problem.outputs.dir, problem_file=problem.source, force=force,
                   merge=True, command="path") as target:
        cloud = scan(problem)
        tp = plan_for_problem(cloud, problem)
        with target.write() as tmp:
            files = [save_toolpath(tp, tmp / "toolpath.json")]
            if plot:
                from paintopt.viz.plot_toolpath import plot_toolpath

                files.append(plot_toolpath(tp, cloud, tmp / "toolpath.png", title=f"{problem.name}: coverage path"))
    out_path = target.path
    summary = summarize(tp)
    summary.update(out=str(out_path), files=[str(out_path / f.name) for f in files],
                   direction_deg=tp.info.direction_deg if tp.info else None)
    return summary

"""``paintopt path PROBLEM.yaml``: scan -> plan, writing toolpath.json and toolpath.png atomically."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from paintopt.coverage.io import save_toolpath, summarize
from paintopt.coverage.planner import plan
from paintopt.problem import Problem

log = logging.getLogger(__name__)

OUTPUT_FILES = ("toolpath.json", "toolpath.png")


def run_path(problem: Problem, *, out: Path | None = None, plot: bool = True) -> dict[str, Any]:
    """Scan the part, plan the coverage path, write ``toolpath.json`` (and ``toolpath.png``).

    Files are first written to a temporary folder beside ``out``, then renamed into place, so a
    failure never leaves half-written output. Returns the path summary plus ``"out"`` and
    ``"files"``.

    Args:
        problem: the loaded problem.
        out: output folder (default ``problem.outputs.dir``).
        plot: also write ``toolpath.png``.
    """
    from paintopt.scan import scan

    out = Path(out) if out is not None else Path(problem.outputs.dir)
    cloud = scan(problem)
    tp = plan(cloud, problem.coverage, problem.spray)
    from paintopt.export.folder import atomic_output_dir

    with atomic_output_dir(out, merge=True) as tmp:
        files = [save_toolpath(tp, tmp / "toolpath.json")]
        if plot:
            from paintopt.viz.plot_toolpath import plot_toolpath

            files.append(plot_toolpath(tp, cloud, tmp / "toolpath.png", title=f"{problem.name}: coverage path"))
    summary = summarize(tp)
    summary.update(out=str(out), files=[str(out / f.name) for f in files], direction_deg=tp.meta.get("direction_deg"))
    return summary

"""``paintopt path PROBLEM.yaml``: scan -> plan, writing toolpath.json and toolpath.png atomically."""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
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
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.path-", dir=out.parent))
    try:
        files = [save_toolpath(tp, tmp / "toolpath.json")]
        if plot:
            from paintopt.viz.plot_toolpath import plot_toolpath

            files.append(plot_toolpath(tp, cloud, tmp / "toolpath.png", title=f"{problem.name}: coverage path"))
        if not out.exists():
            os.replace(tmp, out)
        else:
            for f in files:
                os.replace(f, out / f.name)
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary = summarize(tp)
    summary.update(out=str(out), files=[str(out / f.name) for f in files], direction_deg=tp.meta.get("direction_deg"))
    return summary

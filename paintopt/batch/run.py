"""One task: load, solve and write its output folder exactly as ``paintopt solve`` does, and
return its row of the batch table. Every failure becomes a row, never an exception."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any

from paintopt._proc import peak_rss_mb

log = logging.getLogger(__name__)

#: Row statuses. ``ok``, ``partial`` and ``failed_validation`` are the solve's own statuses (an
#: output folder was written); the others mean no folder was written.
DONE_STATUSES = ("ok", "partial", "failed_validation")
STATUSES = DONE_STATUSES + ("error", "internal_error", "timeout", "lost")

#: The task's row in its own output folder: what a re-run checks before reusing the folder.
TASK_FILE = "task.json"

#: The figures of a row, taken from the task's report.json (None where the report has none).
FIGURES = ("coverage", "cov", "cycle_time_s", "paint_used_ml", "min_clearance_mm", "waypoints", "reached",
           "collisions")


def figures(report: dict[str, Any]) -> dict[str, Any]:
    """The row figures of a solve's report (see :data:`FIGURES`)."""
    paint = report.get("paint") or {}
    use = report.get("paint_use") or {}
    return {
        "coverage": paint.get("coverage"),
        "cov": paint.get("cov"),
        "cycle_time_s": use.get("cycle_time_s", report.get("duration_s")),
        "paint_used_ml": use.get("paint_used_ml"),
        "min_clearance_mm": report.get("min_clearance_mm"),
        "waypoints": report.get("waypoints"),
        "reached": report.get("reached"),
        "collisions": report.get("collisions"),
    }


def base_row(spec: dict[str, Any]) -> dict[str, Any]:
    """A row with the task's identity and no result yet."""
    return {"name": spec["name"], "status": None, "problem": spec["problem"], "overrides": spec.get("overrides", {}),
            "out": spec["out"], "digest": spec.get("digest", ""), "error": None, "note": None,
            **dict.fromkeys(FIGURES), "wall_s": None, "cpu_s": None, "peak_rss_mb": None, "out_bytes": None,
            "reused": False}


def run_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Solve one task (a :meth:`~paintopt.batch.tasks.Task.spec`) and write its folder.

    Returns:
        its row: ``status`` one of :data:`STATUSES`, the :data:`FIGURES`, ``wall_s`` and ``cpu_s``
        [s] of this task, ``peak_rss_mb`` (the worker process's high-water mark so far),
        ``out_bytes`` of its folder, ``error`` one line when it failed.
    """
    from paintopt.exceptions import PaintoptError
    from paintopt.export.folder import OutputDir
    from paintopt.problem import load_problem

    row = base_row(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        problem = load_problem(spec["problem"], spec.get("overrides") or None)
        with OutputDir(spec["out"], problem_file=problem.source, force=bool(spec.get("force")),
                       command="batch") as target:
            from paintopt import pipeline
            from paintopt.app.solve import write_outputs

            result = pipeline.run(problem)
            out = write_outputs(result, plots=spec.get("plots"), target=target)
        row.update(figures(result.report))
        row["status"] = result.report.get("status") or ("ok" if result.ok else "failed_validation")
        # what could not be done, in the table too (report.json has the whole account)
        partial = result.report.get("partial") or {}
        row["note"] = partial.get("reason") or ("; ".join(result.validation.failures) or None)
        row["out_bytes"] = sum(f.stat().st_size for f in Path(out).rglob("*") if f.is_file())
        row["wall_s"] = round(time.perf_counter() - t0, 4)
        row["cpu_s"] = round(time.process_time() - c0, 4)
        # the row goes into the folder last: a folder without it is never taken as this task's result
        with OutputDir(out, merge=True, command="batch") as again, again.write() as tmp:
            (tmp / TASK_FILE).write_text(json.dumps(row, indent=1, default=str) + "\n", encoding="utf-8")
            if spec.get("overrides"):  # the folder's problem.yaml is the problem this task solved
                (tmp / "problem.yaml").write_text(_overridden_yaml(spec["problem"], spec["overrides"]),
                                                  encoding="utf-8")
    except PaintoptError as exc:
        row["status"], row["error"] = "error", " ".join(str(exc).split())
    except MemoryError:
        row["status"], row["error"] = "error", "out of memory; reduce the problem's sizes"
    except Exception as exc:  # a bug: its row says so, the batch goes on
        log.debug("task %s: internal error", spec["name"], exc_info=True)
        row["status"], row["error"] = "internal_error", " ".join(f"{type(exc).__name__}: {exc}".split())
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    row["cpu_s"] = round(time.process_time() - c0, 4)
    peak = peak_rss_mb()
    row["peak_rss_mb"] = peak if math.isfinite(peak) else None
    return row


def _overridden_yaml(problem_file: str, overrides: dict[str, Any]) -> str:
    """The problem file's YAML with the sweep's values set (its comments are not kept)."""
    import yaml

    from paintopt.problem import read_yaml, set_dotted

    data = read_yaml(problem_file)
    for key, value in overrides.items():
        set_dotted(data, key, value, path=problem_file)
    sets = " ".join(f"--set {k}={v}" for k, v in overrides.items())
    return f"# {problem_file} with {sets}\n" + yaml.safe_dump(data, sort_keys=False)

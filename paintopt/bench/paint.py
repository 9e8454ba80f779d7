"""``paintopt bench --paint``: the film of every problem before and after the speed-profile optimisation.

Each problem runs once in its own worker process (:mod:`paintopt.bench.worker`): the whole
pipeline with ``optimize=True`` (:mod:`paintopt.paint.optimize`). "before" is the film of the
trajectory at the constant paint speed, "after" the film of the retimed trajectory the solve
returns (the same when no step improved it). Targets (checked in the README rendering,
:func:`paintopt.app.readme.render_paint`): cov <= :data:`COV_TARGET` on ``problems/`` and
<= :data:`COV_TARGET_REAL` on ``problems/real/``, coverage of the faceable surface >=
:data:`COVERAGE_TARGET`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SCHEMA = "paintopt.bench.paint/1"
COV_TARGET = 0.04
COV_TARGET_REAL = 0.06
COVERAGE_TARGET = 0.99


def paint_case(problem_file: str) -> dict[str, Any]:
    """Worker task: solve ``problem_file`` with the speed-profile optimisation; the film before and after."""
    from paintopt import pipeline
    from paintopt.bench.suite import failure_figures
    from paintopt.problem import load_problem

    out: dict[str, Any] = {"problem": Path(problem_file).stem, "problem_file": problem_file}
    try:
        problem = load_problem(problem_file)
        t0 = time.perf_counter()
        result = pipeline.run(problem, optimize=True)
        wall = time.perf_counter() - t0
    except Exception as exc:  # a refused case is a row, not a crash of the bench
        return {**out, **failure_figures(exc)}
    sp = result.speed_profile or {}
    before = sp.get("before")
    after = sp.get("after", before)  # unchanged / skipped: the constant-speed film is the result
    return {**out, "status": "ok", "error": None, "result_status": result.report.get("status"),
            "valid": bool(result.ok), "optimize_status": sp.get("status"), "optimize_reason": sp.get("reason"),
            "knots": sp.get("knots"), "knots_at_limit": sp.get("knots_at_limit"),
            "knots_at_slowest": sp.get("knots_at_slowest"), "speed_range_m_s": sp.get("speed_range_m_s"),
            "rounds": sp.get("rounds"), "before": before, "after": after,
            "optimize_s": result.timings_s.get("optimize"), "solve_s": wall,
            "total_with_paint_s": result.timings_s.get("total_with_paint"),
            "paint_s": result.timings_s.get("paint")}


def run_paint_bench(files: Sequence[Path], *, real: bool = False, timeout_s: float = 900.0,
                    progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """One :func:`paint_case` per file in a fresh worker each; ``real`` marks the rows as real parts."""
    from paintopt.bench.worker import run_in_subprocess

    rows = []
    for f in files:
        if progress:
            progress(f"paint: {f.name}")
        r = run_in_subprocess("paint", {"problem_file": str(f)}, timeout_s=timeout_s)
        r.setdefault("problem", f.stem)
        r["real"] = real
        rows.append(r)
    return rows


def paint_bench(problems: Path, real: Path | None, *, timeout_s: float = 900.0,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The ``paint.json`` mapping: ``problems`` (a folder or one file) and the real parts in ``real``."""
    from paintopt.bench.suite import machine_info, now_iso, problem_files
    from paintopt.exceptions import PaintoptError
    from paintopt.problem import load_problem

    cases = run_paint_bench(problem_files(problems), timeout_s=timeout_s, progress=progress)
    notes: list[str] = []
    if real is not None and Path(real).is_dir():
        runnable = []
        for f in problem_files(real):
            try:
                load_problem(f)
                runnable.append(f)
            except PaintoptError as exc:
                notes.append(f"{f.name} not run: {exc}")
        cases += run_paint_bench(runnable, real=True, timeout_s=timeout_s, progress=progress)
    failed = [c for c in cases if c.get("status") != "ok"]
    return {"schema": SCHEMA, "created": now_iso(), "machine": machine_info(), "status": "ok" if not failed else
            "failed", "error": "; ".join(f"{c.get('problem')}: {c.get('error')}" for c in failed) or None,
            "cases": cases, "notes": notes,
            "targets": {"cov": COV_TARGET, "cov_real": COV_TARGET_REAL, "coverage": COVERAGE_TARGET}}

"""Time to result: the wall time of whole ``paintopt`` commands in fresh processes.

What a user waits for is the command, not the planning stages: interpreter start, imports,
planning, paint, every output file. Each command runs in its own process and is timed from
outside (``time.perf_counter`` around ``subprocess.run``); its ``report.json`` splits what the
process measured itself (planning = ``timings_s.total``, paint, each output writer). The
reference in the same run is a process that only imports the libraries the pipeline needs
(``paintopt.pipeline.preload``): the ratio command / reference holds across machines where an
absolute time does not.
"""

from __future__ import annotations

import json
import logging
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: (label, extra ``paintopt solve`` flags)
VARIANTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("all default outputs", ()),
    ("--no-paint --no-playback --no-plots", ("--no-paint", "--no-playback", "--no-plots")),
)
_IMPORT_ONLY = "from paintopt.pipeline import preload; preload()"


def _run(args: Sequence[str], timeout_s: float) -> tuple[float, subprocess.CompletedProcess[str]]:
    t0 = time.perf_counter()
    res = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout_s)
    return time.perf_counter() - t0, res


def _spread(xs: Sequence[float]) -> dict[str, float | int]:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def command_wall_times(
    problem: Path | str,
    *,
    repeats: int = 3,
    warmup: int = 1,
    timeout_s: float = 600.0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Wall time of ``paintopt solve PROBLEM`` (each :data:`VARIANTS`), of ``paintopt --help`` and
    of the import-only reference, each in fresh processes.

    Args:
        problem: the problem YAML.
        repeats: timed runs of each command (>= 1); warmup: untimed runs first (the compiled IK
            functions are cached on disk by the first run).
        timeout_s: per command [s].

    Returns:
        JSON-ready mapping: ``variants`` (label, flags, ``wall_s`` spread, the process's own
        ``planning_s`` / ``paint_s`` / ``outputs_s`` medians, exit codes), ``help_wall_s``,
        ``import_wall_s`` and ``ratio_to_import`` per variant; ``status`` ``failed`` with the
        error when a command did not end with a result.
    """
    py = sys.executable
    say = progress or (lambda s: None)
    out: dict[str, Any] = {"problem_file": str(problem), "repeats": repeats, "warmup": warmup, "status": "ok"}
    try:
        with tempfile.TemporaryDirectory(prefix="paintopt-wall-") as tmp:
            rows: list[dict[str, Any]] = []
            for label, flags in VARIANTS:
                say(f"wall time: paintopt solve {Path(problem).name} {' '.join(flags)}".rstrip())
                walls, inner, codes = [], [], []
                for i in range(warmup + repeats):
                    folder = Path(tmp) / f"out-{len(rows)}-{i}"
                    wall, res = _run([py, "-m", "paintopt.cli", "solve", str(problem), "--out", str(folder), *flags],
                                     timeout_s)
                    if res.returncode not in (0, 3):  # ok or partial: a result was written
                        raise RuntimeError(f"paintopt solve {problem} {' '.join(flags)} exited {res.returncode}: "
                                           f"{res.stderr.strip().splitlines()[-1:] or ''}")
                    if i < warmup:
                        continue
                    walls.append(wall)
                    codes.append(res.returncode)
                    inner.append(json.loads((folder / "report.json").read_text())["timings_s"])
                outputs = [sum((t.get("outputs") or {}).values()) for t in inner]
                rows.append({
                    "label": label, "flags": list(flags), "wall_s": _spread(walls), "exit_codes": codes,
                    "planning_s": statistics.median(t["total"] for t in inner),
                    "paint_s": statistics.median(t.get("paint", 0.0) for t in inner),
                    # after the planning and the paint simulation: the speed profile (timings_s.optimize),
                    # tuning, the scan-truth metrics
                    "after_paint_s": statistics.median(
                        max(t.get("total_with_paint", t["total"]) - t["total"] - t.get("paint", 0.0), 0.0)
                        for t in inner),
                    "outputs_s": statistics.median(outputs),
                    "outputs_by_writer_s": {k: statistics.median((t.get("outputs") or {}).get(k, 0.0) for t in inner)
                                            for k in (inner[0].get("outputs") or {})},
                })
            say("wall time: paintopt --help, import-only reference")
            helps = [_run([py, "-m", "paintopt.cli", "--help"], timeout_s)[0] for _ in range(warmup + repeats)]
            imports = [_run([py, "-c", _IMPORT_ONLY], timeout_s)[0] for _ in range(warmup + repeats)]
    except (RuntimeError, subprocess.TimeoutExpired, OSError, KeyError, ValueError) as exc:
        log.warning("wall-time bench failed: %s", exc)
        return {**out, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    out["help_wall_s"] = _spread(helps[warmup:])
    out["import_wall_s"] = _spread(imports[warmup:])
    ref = out["import_wall_s"]["median"]
    for r in rows:
        r["ratio_to_import"] = r["wall_s"]["median"] / ref if ref > 0 else None
        # what the process did not time itself: interpreter start, imports, loading, the summary
        r["untimed_s"] = (r["wall_s"]["median"] - r["planning_s"] - r["paint_s"] - r.get("after_paint_s", 0.0)
                          - r["outputs_s"])
    out["variants"] = rows
    return out

"""Batch throughput: the problem suite as one batch, serial against the local pool and Ray.

Each way runs as a whole command in a fresh process, timed from outside: ``paintopt solve`` once
per problem one after another (what a user without ``batch`` does), then ``paintopt batch`` with
the ``serial``, ``local`` and ``ray`` engines. The per-task overhead is what the engine adds to
the solves themselves: ``(wall x workers - sum of the tasks' own wall_s) / tasks`` (process
start, imports, scheduling, and workers idle at the tail). The tasks' rows also give what a
cluster worker needs per task: CPU seconds, peak memory and bytes written.
"""

from __future__ import annotations

import json
import logging
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

ENGINES = ("serial", "local", "ray")


def _run(args: list[str], timeout_s: float) -> tuple[float, subprocess.CompletedProcess[str]]:
    t0 = time.perf_counter()
    res = subprocess.run(args, capture_output=True, text=True, timeout=timeout_s)
    return time.perf_counter() - t0, res


def batch_throughput(problems: Path | str, *, workers: int = 2, timeout_s: float = 1800.0,
                     progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Wall time of the suite in ``problems`` (its ``*.yaml``) solved each way (see the module).

    Returns:
        ``rows``: per way its ``wall_s``, ``tasks``, ``tasks_per_min``, ``task_wall_s`` (sum of the
        tasks' own times), ``overhead_per_task_s``, ``statuses``; ``per_task``: median CPU
        seconds, peak RSS [MB] and output bytes of a task; ``status`` ``ok`` or ``failed``.
    """
    say = progress or (lambda s: None)
    files = sorted(Path(problems).glob("*.yaml"))
    if not files:
        return {"status": "failed", "error": f"{problems}: no problem files"}
    py = [sys.executable, "-m", "paintopt.cli", "-q"]
    rows: list[dict[str, Any]] = []
    per_task: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="paintopt-bench-batch-") as tmp:
        say(f"batch: {len(files)} problems, `paintopt solve` one after another")
        wall = 0.0
        statuses: dict[str, int] = {}
        for f in files:
            dt, res = _run(py + ["solve", str(f), "--out", f"{tmp}/solo/{f.stem}"], timeout_s)
            wall += dt
            key = {0: "ok", 3: "partial"}.get(res.returncode, f"exit {res.returncode}")
            statuses[key] = statuses.get(key, 0) + 1
        rows.append({"way": "paintopt solve x N", "workers": 1, "wall_s": wall, "statuses": statuses})
        for engine in ENGINES:
            n = 1 if engine == "serial" else workers
            say(f"batch: --engine {engine} --workers {n}")
            out = Path(tmp) / engine
            dt, res = _run(py + ["batch", *map(str, files), "--engine", engine, "--workers", str(n),
                                 "--out", str(out), "--force"], timeout_s)
            try:
                data = json.loads((out / "batch.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                return {"status": "failed", "error": f"--engine {engine}: no batch.json ({res.stderr.strip()[-300:]})"}
            tasks = data["tasks"]
            row = {"way": f"paintopt batch --engine {engine}", "workers": n, "wall_s": dt,
                   "statuses": data["counts"], "task_wall_s": sum(t.get("wall_s") or 0.0 for t in tasks)}
            rows.append(row)
            if engine == "local":  # CPU time per task; memory: the high-water mark of a pool worker
                done = [t for t in tasks if t.get("cpu_s") is not None and t.get("out_bytes")]
                per_task = {k: statistics.median(t[k] for t in done) for k in ("cpu_s", "peak_rss_mb", "out_bytes",
                                                                                "wall_s")} if done else {}
                per_task["max_peak_rss_mb"] = max((t["peak_rss_mb"] for t in done), default=None)
                per_task["input_bytes"] = statistics.median(_input_bytes(f) for f in files)
    serial_sum = next(r["task_wall_s"] for r in rows if r["way"].endswith("serial"))
    for r in rows:
        r["tasks"] = len(files)
        r["tasks_per_min"] = 60.0 * len(files) / r["wall_s"]
        busy = r.get("task_wall_s", serial_sum)
        r["overhead_per_task_s"] = (r["wall_s"] * r["workers"] - busy) / len(files)
        r["speedup"] = rows[0]["wall_s"] / r["wall_s"]
    bad = [r for r in rows if set(r["statuses"]) - {"ok", "partial"}]
    return {"status": "failed" if bad else "ok", "problems": str(problems), "rows": rows, "per_task": per_task,
            **({"error": f"{bad[0]['way']}: {bad[0]['statuses']}"} if bad else {})}


def _input_bytes(problem: Path) -> int:
    """The problem file and the files it reads (scan, mesh), the bytes a task needs sent."""
    from paintopt.problem import load_problem

    p = load_problem(problem)
    files = [problem] + [Path(f) for f in (getattr(p.scene.part, "file", None), p.scan.file if p.scan.source == "file"
                                           else None) if f]
    return sum(f.stat().st_size for f in files if f.is_file())

"""A batch from tasks to tables: which tasks can be reused, running the rest on an engine with a
progress bar, and the files that sum the batch up (``batch.csv``, ``batch.json``, ``index.html``;
``sweep.png`` for a sweep)."""

from __future__ import annotations

import csv
import html
import io
import json
import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt.batch.engines import Engine
from paintopt.batch.run import DONE_STATUSES, FIGURES
from paintopt.batch.tasks import Task

if TYPE_CHECKING:
    from paintopt.export.folder import OutputDir

log = logging.getLogger(__name__)

SUMMARY_FILES = ("batch.csv", "batch.json", "index.html")
#: A sweep's trade-off: what the Pareto front minimises (+1) or maximises (-1).
PARETO_OBJECTIVES = {"cycle_time_s": 1, "cov": 1, "coverage": -1}


@dataclass(frozen=True)
class BatchResult:
    """What a batch did.

    Attributes:
        rows: one per task, in task order (see :func:`paintopt.batch.run.run_task`).
        out: the batch folder.
        wall_s: [s] the whole batch, reused tasks included.
        engine: the engine's description.
    """

    rows: tuple[dict[str, Any], ...]
    out: Path
    wall_s: float
    engine: str

    def count(self, *statuses: str) -> int:
        return sum(r["status"] in statuses for r in self.rows)


def reusable(task: Task) -> dict[str, Any] | None:
    """The row a task's folder holds if it is still the task's result (same content hash, a
    solve's status, the folder complete), else None."""
    from paintopt.batch.run import TASK_FILE
    from paintopt.export.folder import read_manifest

    if not task.digest:
        return None
    manifest = read_manifest(task.out)
    if not manifest or manifest.get("state") != "done" or TASK_FILE not in manifest["files"]:
        return None
    try:
        row = json.loads((task.out / TASK_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(row, dict) or row.get("digest") != task.digest or row.get("status") not in DONE_STATUSES:
        return None
    if not all((task.out / f).is_file() for f in manifest["files"]):
        return None
    return row


def pareto_front(rows: Sequence[Mapping[str, Any]], objectives: Mapping[str, int] = PARETO_OBJECTIVES) -> list[bool]:
    """For each row: no other row is at least as good on every objective and better on one.
    Rows without a finite value for every objective, or not solved, are never on the front."""
    keys = list(objectives)
    sign = np.array([objectives[k] for k in keys], float)
    vals = np.array([[_finite(r.get(k)) for k in keys] for r in rows], float).reshape(len(rows), len(keys))
    ok = np.all(np.isfinite(vals), axis=1) & np.array([r.get("status") in DONE_STATUSES for r in rows], bool)
    v = vals * sign
    front = np.zeros(len(rows), bool)
    idx = np.flatnonzero(ok)
    for i in idx:
        others = v[idx]
        dominated = np.any(np.all(others <= v[i], axis=1) & np.any(others < v[i], axis=1))
        front[i] = not dominated
    return front.tolist()


def _finite(x: Any) -> float:
    try:
        f = float(x)
    except (TypeError, ValueError):
        return math.nan
    return f if math.isfinite(f) else math.nan


class _Progress:
    """A progress bar of done / failed / running tasks (rich, on stderr; silent when not a terminal
    unless ``force``)."""

    def __init__(self, total: int, reused: int, enabled: bool) -> None:
        self.total, self.done, self.failed, self.running, self.reused = total, reused, 0, 0, reused
        self._bar: Any = None
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("batch"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=Console(stderr=True))
            self._task = self._bar.add_task("batch", total=total, completed=reused, info=self._info())

    def _info(self) -> str:
        return f"failed {self.failed} · running {self.running}" + (f" · reused {self.reused}" if self.reused else "")

    def __enter__(self) -> "_Progress":
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def start(self, spec: Mapping[str, Any]) -> None:
        self.running += 1
        self._update()

    def finish(self, row: Mapping[str, Any]) -> None:
        self.running -= 1
        self.done += 1
        self.failed += row["status"] not in DONE_STATUSES
        log.info("task %s: %s%s", row["name"], row["status"], f" ({row['error']})" if row.get("error") else "")
        self._update()

    def _update(self) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done, info=self._info())


def run_batch(
    tasks: Sequence[Task],
    engine: Engine,
    out: Path,
    *,
    force: bool = False,
    plots: bool | None = None,
    sweep_keys: Sequence[str] = (),
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> BatchResult:
    """Run the tasks not reusable from the last batch in ``out`` and write its summary files.

    Args:
        out: the batch folder (each task writes ``out/<name>``); a new folder, or one a batch wrote.
        force: run every task again (and replace task folders that hold files paintopt did not write).
        plots: draw each task's plots (None: as its problem says).
        sweep_keys: the swept keys (columns of the table; a Pareto front and ``sweep.png`` are added).
        progress: show the progress bar (on a terminal).

    Raises:
        OutputDirError: ``out`` may not be written (never a folder paintopt did not write).
    """
    import sys

    from paintopt.export.folder import OutputDir

    t0 = time.perf_counter()
    with OutputDir(out, merge=True, command="batch") as folder:
        rows: dict[str, dict[str, Any]] = {}
        for t in tasks:
            old = None if force else reusable(t)
            if old is not None:
                rows[t.name] = {**old, "name": t.name, "out": str(t.out), "reused": True}
        todo = [t.spec(force=force, plots=plots) for t in tasks if t.name not in rows]
        log.info("batch: %d task(s), %d reused from the last run, %d to run on %s", len(tasks), len(rows), len(todo),
                 engine.describe())
        # the folder is a paintopt output before any task writes into it
        _write_summary(folder, tasks, rows, sweep_keys, engine.describe(), time.perf_counter() - t0, final=False)
        with _Progress(len(tasks), len(rows), progress and sys.stderr.isatty()) as bar:
            def done(row: dict[str, Any]) -> None:
                rows[row["name"]] = row
                bar.finish(row)
                if on_row is not None:
                    on_row(row)

            try:
                engine.run(todo, bar.start, done)
            finally:  # interrupted: the finished tasks are still summed up
                wall = time.perf_counter() - t0
                _write_summary(folder, tasks, rows, sweep_keys, engine.describe(), wall, final=True)
    ordered = tuple(rows.get(t.name) or {"name": t.name, "status": "not_run"} for t in tasks)
    return BatchResult(ordered, folder.path, wall, engine.describe())


# ----------------------------------------------------------------------------- files

def _columns(sweep_keys: Sequence[str]) -> list[str]:
    return (["name", "status"] + list(sweep_keys) + (["pareto"] if sweep_keys else []) + list(FIGURES)
            + ["wall_s", "cpu_s", "peak_rss_mb", "out_bytes", "reused", "error", "note", "problem", "digest"])


def _table(tasks: Sequence[Task], rows: Mapping[str, dict[str, Any]], sweep_keys: Sequence[str]) -> list[dict]:
    table = []
    for t in tasks:
        r = dict(rows.get(t.name) or {"name": t.name, "status": "not_run", "problem": str(t.problem),
                                      "digest": t.digest})
        for k in sweep_keys:
            r[k] = t.overrides.get(k)
        table.append(r)
    if sweep_keys:
        for r, on in zip(table, pareto_front(table), strict=True):
            r["pareto"] = on
    return table


def _csv_text(table: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
    return buf.getvalue()


def _fmt(v: Any, k: str) -> str:
    if v is None:
        return ""
    if k in ("coverage", "cov") and isinstance(v, (int, float)):
        return f"{100 * v:.1f} %"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _index_html(table: Sequence[Mapping[str, Any]], columns: Sequence[str], title: str, extra: str) -> str:
    shown = [c for c in columns if c not in ("problem", "digest", "peak_rss_mb", "out_bytes", "cpu_s")]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in shown)
    body = []
    for r in table:
        cells = []
        for c in shown:
            text = html.escape(_fmt(r.get(c), c))
            if c == "name" and r.get("status") in DONE_STATUSES and r.get("out") \
                    and (Path(r["out"]) / "playback.html").is_file():
                link = f"{r['name']}/playback.html"
                text = f'<a href="{html.escape(link)}">{text}</a>'
            cells.append(f"<td>{text}</td>")
        cls = "ok" if r.get("status") == "ok" else "bad" if r.get("status") not in DONE_STATUSES else "warn"
        body.append(f'<tr class="{cls}">' + "".join(cells) + "</tr>")
    return (
        "<!doctype html><html><head><meta charset='utf-8'><title>" + html.escape(title) + "</title><style>"
        "body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}td,th{border:1px solid #ccc;"
        "padding:3px 8px;font-size:13px}tr.bad{background:#fdd}tr.warn{background:#ffd}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>{extra}<table><tr>{head}</tr>" + "".join(body) + "</table></body></html>\n"
    )


def _write_summary(folder: OutputDir, tasks: Sequence[Task], rows: Mapping[str, dict[str, Any]],
                   sweep_keys: Sequence[str], engine: str, wall_s: float, *, final: bool) -> None:
    table = _table(tasks, rows, sweep_keys)
    columns = _columns(sweep_keys)
    counts: dict[str, int] = {}
    for r in table:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    data = {"state": "done" if final and "not_run" not in counts else "running" if not final else "interrupted",
            "engine": engine, "wall_s": round(wall_s, 3), "counts": counts, "sweep_keys": list(sweep_keys),
            "columns": columns, "tasks": table}
    title = f"paintopt {'sweep' if sweep_keys else 'batch'}: {len(table)} tasks"
    extra = "<p>" + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + f" · {html.escape(engine)}</p>"
    with folder.write() as tmp:
        (tmp / "batch.json").write_text(json.dumps(data, indent=1, default=str) + "\n", encoding="utf-8")
        (tmp / "batch.csv").write_text(_csv_text(table, columns), encoding="utf-8")
        if sweep_keys and final:
            try:
                from paintopt.viz.plot_sweep import plot_sweep

                plot_sweep(table, sweep_keys, tmp / "sweep.png")
                extra += '<p><img src="sweep.png" style="max-width:100%"></p>'
            except Exception as exc:  # the table is the result; a plot that fails must not lose it
                log.warning("sweep.png not drawn: %s", exc)
        (tmp / "index.html").write_text(_index_html(table, columns, title, extra), encoding="utf-8")

"""The benchmark worker: one measurement in a fresh process, so its peak memory is its own.

The parent (:func:`run_in_subprocess`) starts ``python -m paintopt.bench.worker SPEC OUT``,
where SPEC is a JSON file naming a task and its arguments. Just before it exits, the child
reads its own ``VmHWM`` (the kernel's high-water mark of its resident set) from
``/proc/self/status``: the honest peak of that process, imports, warm-up and every repeat
included. (The ``ru_maxrss`` that ``os.wait4`` returns is kept as a cross-check only: Linux
carries the pre-``exec`` image of the forked parent into it, so it can be no lower than the
parent's size.) The child also records its RSS right after importing the stages, so the
share the measurement itself adds can be told apart.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from paintopt._proc import peak_rss_mb as peak_rss_mb
from paintopt._proc import rss_now_mb as rss_now_mb

log = logging.getLogger(__name__)

#: what `peak_rss_mb` means in every JSON file the bench writes
MEMORY_METHOD = (
    "peak resident set size of a fresh worker process per measurement (VmHWM from "
    "/proc/self/status at its end; includes Python, numpy/open3d/pinocchio/casadi imports and warm-up)"
)


def _tasks() -> dict[str, Any]:
    from paintopt.bench import paint, scaling, suite

    return {
        "probe": probe,
        "paint": paint.paint_case,
        "case": suite.bench_case,
        "compare": suite.compare_task,
        "scan_size": scaling.measure_scan_size,
        "waypoint_size": scaling.measure_waypoint_size,
    }


def probe(*, alloc_mb: float = 0.0, exit_code: int | None = None, sleep_s: float = 0.0) -> dict[str, Any]:
    """A check of the measurement itself: touch ``alloc_mb`` of memory, sleep, optionally die."""
    import numpy as np

    block = np.ones(int(alloc_mb * 1024 * 1024 / 8))  # written, so resident
    time.sleep(sleep_s)
    if exit_code is not None:
        os._exit(exit_code)
    return {"status": "ok", "error": None, "allocated_mb": block.nbytes / 1024**2, "rss_now_mb": rss_now_mb()}


def run_in_subprocess(task: str, kwargs: dict[str, Any], *, timeout_s: float) -> dict[str, Any]:
    """Run ``task(**kwargs)`` in a fresh worker process and return its JSON result.

    The result always has ``status`` (``ok`` | ``failed``), ``error`` (None or the message),
    ``peak_rss_mb`` (the child's VmHWM), ``wait4_maxrss_mb``, ``rss_after_import_mb`` and ``wall_s``.
    A crash, a non-zero exit or a timeout becomes ``status: failed`` with the reason, never an
    exception here.
    """
    with tempfile.TemporaryDirectory(prefix="paintopt-bench-") as tmp:
        spec, out = Path(tmp) / "spec.json", Path(tmp) / "out.json"
        err_path = Path(tmp) / "stderr.txt"
        spec.write_text(json.dumps({"task": task, "kwargs": kwargs}), encoding="utf-8")
        t0 = time.perf_counter()
        with open(err_path, "wb") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "paintopt.bench.worker", str(spec), str(out)],
                stdout=subprocess.DEVNULL, stderr=err, start_new_session=True,
            )
            status, usage, timed_out = _wait(proc, timeout_s)
        wall = time.perf_counter() - t0
        maxrss = usage.ru_maxrss / 1024.0 if usage is not None else float("nan")  # Linux: kB
        try:
            result = json.loads(out.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            tail = err_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-5:]
            if timed_out:
                why = f"timed out after {timeout_s:.0f} s"
            else:
                why = f"worker exited with code {status}" + (f": {' | '.join(tail)}" if tail else "")
            result = {"status": "failed", "error": why, "error_type": "WorkerError"}
    result.setdefault("peak_rss_mb", float("nan"))  # a dead child could not report it
    result["wait4_maxrss_mb"] = maxrss
    result["wall_s"] = wall
    result.setdefault("memory_method", MEMORY_METHOD)
    return result


def _wait(proc: subprocess.Popen, timeout_s: float) -> tuple[int | None, Any, bool]:
    """Reap ``proc`` ourselves with ``wait4`` (Popen.wait would discard the child's rusage);
    kill its process group after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    timed_out = False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid == proc.pid:
            code = os.waitstatus_to_exitcode(status)
            proc.returncode = code  # already reaped: keep Popen from waiting again
            return code, usage, timed_out
        if time.monotonic() > deadline and not timed_out:
            timed_out = True
            os.killpg(proc.pid, 9)
        time.sleep(0.05)


def main(argv: list[str]) -> int:
    spec_path, out_path = Path(argv[0]), Path(argv[1])
    spec = json.loads(spec_path.read_text(encoding="utf-8"))
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        fn = _tasks()[spec["task"]]
        result = fn(**spec["kwargs"])
    except Exception as exc:  # the parent reports it; a failing task must not lose the message
        result = {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "error_type": type(exc).__name__,
                  "traceback": traceback.format_exc(limit=6)}
    result["peak_rss_mb"] = peak_rss_mb()
    tmp = out_path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, default=_json_default), encoding="utf-8")
    os.replace(tmp, out_path)
    return 0


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))

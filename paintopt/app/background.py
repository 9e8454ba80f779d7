"""Drawing the plots and the playback page in background processes while the solve goes on.

``paintopt solve`` starts one worker process per drawing job (``plots``, ``playback``) before it
plans: the worker imports matplotlib or Meshcat (about 1 s each) on the other core meanwhile,
then waits. When the result is there, :meth:`BackgroundJob.submit` hands it over (pickled to a
temporary file) and the parent writes the stages' files while the worker draws into the same
temporary output folder; :meth:`BackgroundJob.wait` joins it before ``report.json`` and the
folder's rename. The worker runs the same functions as the parent would
(:func:`paintopt.app.solve.write_plots`, :func:`paintopt.app.solve.write_playback`), so the files
are the same. A worker that could not start or failed leaves the job to the parent, which then
draws it itself (raising what a failed drawing raises).

Run as ``python -m paintopt.app.background JOB`` by :class:`BackgroundJob` only.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.pipeline import SolveResult

log = logging.getLogger(__name__)

#: what each job imports while it waits for the result (the result's own classes included:
#: unpickling it needs them)
JOB_IMPORTS: dict[str, tuple[str, ...]] = {
    "plots": ("paintopt.pipeline", "paintopt.robot.model", "paintopt.paint.metrics", "paintopt.ik.feasibility",
              "matplotlib.pyplot", "mpl_toolkits.mplot3d", "paintopt.viz.plot_paint", "paintopt.viz.plot_toolpath",
              "paintopt.viz.plot_trajectory"),
    "playback": ("paintopt.pipeline", "paintopt.robot.model", "paintopt.paint.metrics", "paintopt.ik.feasibility",
                 "paintopt.viz.playback"),
}

#: longest wait for a worker [s] before it is stopped and the job drawn here (it takes ~1 s)
WAIT_S = 300.0


def _run_job(job: str, result: SolveResult, dest: Path) -> None:
    from paintopt.app.solve import write_playback, write_plots

    if job == "plots":
        write_plots(result, dest)
    else:
        write_playback(result, dest)


class BackgroundJob:
    """One drawing job in its own process (see the module docstring); a context manager that
    stops the worker if the solve ends before :meth:`wait`."""

    def __init__(self, job: str) -> None:
        if job not in JOB_IMPORTS:
            raise ValueError(f"unknown background job {job!r}; one of {sorted(JOB_IMPORTS)}")
        self.job = job
        self._payload: Path | None = None
        self._submitted: tuple[SolveResult, Path] | None = None
        #: after :meth:`wait`: whether the worker drew the job (else this process did)
        self.drawn_by_worker = False
        root = str(Path(__file__).resolve().parents[2])  # the worker imports this very paintopt
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        try:
            self._proc: subprocess.Popen[bytes] | None = subprocess.Popen(
                [sys.executable, "-m", "paintopt.app.background", job], stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        except OSError as exc:
            log.debug("background %s: could not start a worker (%s); drawn in this process", job, exc)
            self._proc = None

    def submit(self, result: SolveResult, dest: Path) -> None:
        """Hand ``result`` to the worker, which writes ``dest`` (the plots folder or the page)."""
        self._submitted = (result, dest)
        if self._proc is None or self._proc.stdin is None:
            return
        try:
            fd, name = tempfile.mkstemp(prefix="paintopt-result-", suffix=".pickle")
            self._payload = Path(name)
            with os.fdopen(fd, "wb") as f:
                pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.write((json.dumps([name, str(dest)]) + "\n").encode())
            self._proc.stdin.close()
            self._proc.stdin = None  # communicate() would flush it
        except (OSError, pickle.PicklingError, TypeError, AttributeError) as exc:
            log.debug("background %s: could not hand the result over (%s); drawn in this process", self.job, exc)
            self._stop()

    def wait(self) -> None:
        """Wait for the worker; if it failed (or never ran), draw the job in this process."""
        if self._submitted is None:
            raise RuntimeError("BackgroundJob.wait before submit")
        ok = False
        if self._proc is not None:
            try:
                _, err = self._proc.communicate(timeout=WAIT_S)
                ok = self._proc.returncode == 0
            except subprocess.TimeoutExpired:
                self._proc.kill()
                _, err = self._proc.communicate()
                ok = False
            if not ok:
                log.debug("background %s: worker exited %s: %s; drawn in this process", self.job,
                          self._proc.returncode, err.decode(errors="replace").strip()[-2000:])
            self._proc = None
        self._remove_payload()
        self.drawn_by_worker = ok
        if not ok:
            _run_job(self.job, *self._submitted)

    def _stop(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            for pipe in (self._proc.stdin, self._proc.stderr):
                if pipe is not None:
                    pipe.close()
            self._proc = None

    def _remove_payload(self) -> None:
        if self._payload is not None:
            self._payload.unlink(missing_ok=True)
            self._payload = None

    def __enter__(self) -> BackgroundJob:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop()
        self._remove_payload()


def _main(job: str) -> int:
    for name in JOB_IMPORTS[job]:
        importlib.import_module(name)
    line = sys.stdin.readline()
    if not line:  # the parent ended without a result
        return 0
    payload, dest = json.loads(line)
    with open(payload, "rb") as f:
        result = pickle.load(f)
    Path(payload).unlink(missing_ok=True)  # read: not left behind should the parent be killed
    _run_job(job, result, Path(dest))
    return 0


@contextlib.contextmanager
def start_jobs(jobs: Iterable[str]) -> Iterator[dict[str, BackgroundJob]]:
    """A worker for each of ``jobs`` (``plots``, ``playback``), stopped at the end if still running."""
    with contextlib.ExitStack() as stack:
        yield {job: stack.enter_context(BackgroundJob(job)) for job in jobs}


if __name__ == "__main__":  # pragma: no cover
    code = _main(sys.argv[1])
    # everything is written and closed: skip the teardown of matplotlib / Pinocchio (the parent waits for it)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)

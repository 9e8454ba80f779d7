"""Drawing the plots and the playback page in background processes while the solve goes on.

``paintopt solve`` starts one worker process per drawing job (``plots``, ``playback``) before it
plans: the worker imports matplotlib or Meshcat (about 1 s each) on the other core meanwhile,
then waits. When the result is there, :meth:`BackgroundJob.submit` hands it over (pickled to a
temporary file) and the parent writes the stages' files while the worker draws into the same
temporary output folder; :meth:`BackgroundJob.wait` joins it before ``report.json`` and the
folder's rename. The plots worker can start earlier: :meth:`BackgroundJob.early` hands it the
timed plan as soon as the trajectory is timed (``pipeline.run(on_timed=...)``), and it draws the
tool-path and trajectory plots into a folder of its own while the parent validates and
simulates the paint; the result then only adds the film plot (and whatever the plan no longer
matches), and the worker moves its files into the output folder. The worker runs the same functions as the parent would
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
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.pipeline import SolveResult, TimedPlan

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


def _run_job(job: str, result: SolveResult | TimedPlan, dest: Path, parts: Sequence[str] | None = None) -> None:
    from paintopt.app.solve import PLOT_PARTS, write_playback, write_plots

    if job == "plots":
        write_plots(result, dest, PLOT_PARTS if parts is None else parts)
    else:
        write_playback(result, dest)  # type: ignore[arg-type]  # the playback job gets the result only


#: the plots :meth:`BackgroundJob.early` draws from the timed plan
EARLY_PARTS = ("toolpath", "trajectory")


def _same_plan(plan: TimedPlan, result: SolveResult) -> bool:
    """Whether the result holds the very objects the early plots were drawn from."""
    return (plan.tool_path is result.tool_path and plan.trajectory is result.trajectory
            and plan.robot is result.robot and plan.problem is result.problem
            and plan.cloud.points is result.cloud.points)


class BackgroundJob:
    """One drawing job in its own process (see the module docstring); a context manager that
    stops the worker if the solve ends before :meth:`wait`."""

    def __init__(self, job: str) -> None:
        if job not in JOB_IMPORTS:
            raise ValueError(f"unknown background job {job!r}; one of {sorted(JOB_IMPORTS)}")
        self.job = job
        self._payloads: list[Path] = []
        self._submitted: tuple[SolveResult, Path] | None = None
        self._early: TimedPlan | None = None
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

    def early(self, plan: TimedPlan) -> None:
        """Hand the timed plan to the plots worker, which draws :data:`EARLY_PARTS` from it at once
        (into a folder of its own until :meth:`submit` names the destination)."""
        if self.job != "plots" or self._early is not None or self._submitted is not None:
            return
        if self._send(plan, {"parts": list(EARLY_PARTS)}):
            self._early = plan

    def submit(self, result: SolveResult, dest: Path) -> None:
        """Hand ``result`` to the worker, which writes ``dest`` (the plots folder or the page)."""
        self._submitted = (result, dest)
        parts = None
        if self._early is not None:
            from paintopt.app.solve import PLOT_PARTS

            # the early plots stand if the result kept what they were drawn from; else all again
            parts = [p for p in PLOT_PARTS if p not in EARLY_PARTS] if _same_plan(self._early, result) else None
        if self._send(result, {"dest": str(dest), "parts": parts}) and self._proc is not None:
            stdin, self._proc.stdin = self._proc.stdin, None  # communicate() would flush it
            if stdin is not None:
                with contextlib.suppress(OSError):
                    stdin.close()

    def _send(self, obj: object, message: dict[str, object]) -> bool:
        """Pickle ``obj`` to a temporary file and tell the worker; False (and the worker stopped) if not."""
        if self._proc is None or self._proc.stdin is None:
            return False
        try:
            fd, name = tempfile.mkstemp(prefix="paintopt-result-", suffix=".pickle")
            self._payloads.append(Path(name))
            with os.fdopen(fd, "wb") as f:
                pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.write((json.dumps({"payload": name, **message}) + "\n").encode())
            self._proc.stdin.flush()
        except (OSError, pickle.PicklingError, TypeError, AttributeError) as exc:
            log.debug("background %s: could not hand the result over (%s); drawn in this process", self.job, exc)
            self._stop()
            return False
        return True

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
                    with contextlib.suppress(OSError):  # a dead worker's stdin: what is buffered cannot go
                        pipe.close()
            self._proc = None

    def _remove_payload(self) -> None:
        for payload in self._payloads:
            payload.unlink(missing_ok=True)
        self._payloads = []

    def __enter__(self) -> BackgroundJob:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop()
        self._remove_payload()


def _main(job: str) -> int:
    for name in JOB_IMPORTS[job]:
        importlib.import_module(name)
    with tempfile.TemporaryDirectory(prefix="paintopt-early-") as early:
        # messages: {"payload", "parts"} (drawn into ``early``), then {"payload", "dest", "parts"}
        for line in sys.stdin:
            msg = json.loads(line)
            with open(msg["payload"], "rb") as f:
                obj = pickle.load(f)
            Path(msg["payload"]).unlink(missing_ok=True)  # read: not left behind should the parent be killed
            if msg.get("dest") is None:
                _run_job(job, obj, Path(early), msg.get("parts"))
                continue
            dest = Path(msg["dest"])  # the plots folder, or the page
            drawn = sorted(Path(early).iterdir())
            if drawn:
                dest.mkdir(parents=True, exist_ok=True)
            for f_early in drawn:
                shutil.move(str(f_early), str(dest / f_early.name))
            _run_job(job, obj, dest, msg.get("parts"))
            return 0
    return 0  # the parent ended without a result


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

"""Where the tasks run: here one after another (``serial``), a pool of worker processes on this
machine (``local``), or Ray (``ray``: a local instance started for the run, or a cluster).

Every engine takes the same task specs and returns the same rows (:func:`paintopt.batch.run.run_task`
does the work in all three); they differ in where it runs and how a task that hangs is stopped.
"""

from __future__ import annotations

import abc
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

from paintopt.batch.run import base_row
from paintopt.batch.tasks import BatchError

log = logging.getLogger(__name__)

#: Called when a task starts (its spec) and when it ends (its row).
OnStart = Callable[[dict[str, Any]], None]
OnDone = Callable[[dict[str, Any]], None]

ENGINES = ("local", "ray", "serial")


def _timed_out(spec: dict[str, Any], timeout_s: float, what: str) -> dict[str, Any]:
    row = base_row(spec)
    row.update(status="timeout", wall_s=timeout_s, error=f"stopped after the task timeout of {timeout_s:g} s ({what})")
    return row


class Engine(abc.ABC):
    """Runs task specs, calling ``on_start``/``on_done`` as they go; returns rows in task order.

    Args:
        workers: tasks at once (default: the CPUs this process may use).
        timeout_s: [s] a task still running after this long is stopped and its row says so
            (None: no limit).
    """

    name = "engine"

    def __init__(self, *, workers: int | None = None, timeout_s: float | None = None) -> None:
        self.workers = max(1, workers or len(os.sched_getaffinity(0)))
        self.timeout_s = timeout_s

    @abc.abstractmethod
    def run(self, specs: Sequence[dict[str, Any]], on_start: OnStart, on_done: OnDone) -> list[dict[str, Any]]:
        """Run every spec; a failing or hanging task gives its row, never stops the others."""

    def describe(self) -> str:
        return f"{self.name}, {self.workers} worker{'s' if self.workers != 1 else ''}"


class SerialEngine(Engine):
    """In this process, one task after another (the reference the others are compared with).
    The timeout is not enforced here: nothing can stop a task in its own process safely."""

    name = "serial"

    def __init__(self, *, workers: int | None = None, timeout_s: float | None = None) -> None:
        super().__init__(workers=1, timeout_s=timeout_s)

    def run(self, specs: Sequence[dict[str, Any]], on_start: OnStart, on_done: OnDone) -> list[dict[str, Any]]:
        from paintopt.batch.run import run_task

        rows = []
        for spec in specs:
            on_start(spec)
            rows.append(run_task(spec))
            on_done(rows[-1])
        return rows


class LocalEngine(Engine):
    """A pool of ``workers`` processes on this machine, one fresh process per task
    (``python -m paintopt.batch.worker``): a task that overruns the timeout is sent SIGTERM
    (its temporary folder is removed), then SIGKILL; a crash loses that task alone."""

    name = "local"

    def __init__(self, *, workers: int | None = None, timeout_s: float | None = None) -> None:
        super().__init__(workers=workers, timeout_s=timeout_s)
        self._procs: set[subprocess.Popen[bytes]] = set()
        self._lock = threading.Lock()

    def _one(self, spec: dict[str, Any], on_start: OnStart, scratch: Path) -> dict[str, Any]:
        spec_file = scratch / f"{spec['name']}.spec.json"
        row_file = scratch / f"{spec['name']}.row.json"
        spec_file.write_text(json.dumps(spec), encoding="utf-8")
        on_start(spec)
        env = dict(os.environ)
        # the worker imports the same paintopt as this process, wherever it is installed
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([pkg_root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        proc = subprocess.Popen([sys.executable, "-m", "paintopt.batch.worker", str(spec_file), str(row_file)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True)
        with self._lock:
            self._procs.add(proc)
        try:
            try:
                _, err = proc.communicate(timeout=self.timeout_s)
            except subprocess.TimeoutExpired:
                self._stop(proc)
                return _timed_out(spec, float(self.timeout_s or 0), "worker process stopped")
        finally:
            with self._lock:
                self._procs.discard(proc)
        if row_file.is_file():
            return dict(json.loads(row_file.read_text(encoding="utf-8")))
        row = base_row(spec)
        tail = " ".join(err.decode(errors="replace").strip().splitlines()[-1:])
        why = f"signal {signal.Signals(-proc.returncode).name}" if proc.returncode < 0 else f"exit {proc.returncode}"
        row.update(status="lost", error=f"worker process ended without a result ({why}){': ' + tail if tail else ''}")
        return row

    @staticmethod
    def _stop(proc: subprocess.Popen[bytes]) -> None:
        for sig, grace in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.wait(timeout=grace)
                return
            except subprocess.TimeoutExpired:
                continue

    def run(self, specs: Sequence[dict[str, Any]], on_start: OnStart, on_done: OnDone) -> list[dict[str, Any]]:
        rows: dict[str, dict[str, Any]] = {}
        with tempfile.TemporaryDirectory(prefix="paintopt-batch-") as scratch, \
                ThreadPoolExecutor(max_workers=self.workers) as pool:
            futures: dict[Future[dict[str, Any]], dict[str, Any]] = {
                pool.submit(self._one, spec, on_start, Path(scratch)): spec for spec in specs}
            try:
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        row = f.result()
                        rows[row["name"]] = row
                        on_done(row)
            except BaseException:  # Ctrl-C or SIGTERM: stop every worker, then unwind
                for f in futures:
                    f.cancel()
                with self._lock:
                    running = list(self._procs)
                for proc in running:
                    self._stop(proc)
                raise
        return [rows[s["name"]] for s in specs]


class RayEngine(Engine):
    """Tasks on Ray: a local instance started for the run (``address`` None), or the cluster at
    ``address`` (``auto``, ``ray://host:port``), where paintopt must be installed on the workers.
    At most ``workers`` tasks are in flight, so a task's timeout counts its run, not its wait in
    the queue; an overrunning task is cancelled (its worker process killed). Ray retries a task
    whose worker died (``max_retries``)."""

    name = "ray"

    def __init__(self, *, workers: int | None = None, timeout_s: float | None = None, address: str | None = None,
                 max_retries: int = 1) -> None:
        super().__init__(workers=workers, timeout_s=timeout_s)
        self.address = address
        self.max_retries = max_retries

    def describe(self) -> str:
        where = f"cluster {self.address}" if self.address else "local instance"
        return f"ray ({where}), {self.workers} in flight"

    def _init(self) -> bool:
        try:
            import ray
        except ImportError:
            raise BatchError("--engine ray needs the ray package (pip install ray)") from None
        if ray.is_initialized():
            return False
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
        if self.address:
            kwargs["address"] = self.address
        else:
            # workers of a local instance import the same paintopt as this process
            pkg_root = str(Path(__file__).resolve().parents[2])
            kwargs["num_cpus"] = self.workers
            kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(
                [pkg_root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}}
        try:
            ray.init(**kwargs)
        except ConnectionError as exc:
            raise BatchError(f"--address {self.address}: cannot connect to Ray: {exc}") from None
        return True

    def run(self, specs: Sequence[dict[str, Any]], on_start: OnStart, on_done: OnDone) -> list[dict[str, Any]]:
        import ray

        from paintopt.batch.run import run_task

        started = self._init()
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries)(run_task)
        rows: dict[str, dict[str, Any]] = {}
        queue = list(specs)
        flying: dict[Any, tuple[dict[str, Any], float]] = {}
        try:
            while queue or flying:
                while queue and len(flying) < self.workers:
                    spec = queue.pop(0)
                    on_start(spec)
                    flying[remote.remote(spec)] = (spec, time.monotonic())
                ready, _ = ray.wait(list(flying), num_returns=1, timeout=0.5)
                for ref in ready:
                    spec, _t0 = flying.pop(ref)
                    try:
                        row = dict(ray.get(ref))
                    except Exception as exc:  # the worker died more often than Ray retries
                        row = base_row(spec)
                        row.update(status="lost", error=" ".join(f"ray: {type(exc).__name__}: {exc}".split())[:500])
                    rows[row["name"]] = row
                    on_done(row)
                if self.timeout_s is not None:
                    now = time.monotonic()
                    for ref, (spec, t0) in list(flying.items()):
                        if now - t0 > self.timeout_s:
                            ray.cancel(ref, force=True)
                            del flying[ref]
                            row = _timed_out(spec, self.timeout_s, "ray task cancelled")
                            rows[row["name"]] = row
                            on_done(row)
        except BaseException:
            for ref in flying:
                ray.cancel(ref, force=True)
            raise
        finally:
            if started:
                ray.shutdown()
        return [rows[s["name"]] for s in specs]


def make_engine(name: str, *, workers: int | None = None, timeout_s: float | None = None,
                address: str | None = None) -> Engine:
    """The engine called ``name`` (one of :data:`ENGINES`)."""
    if address is not None and name != "ray":
        raise BatchError(f"--address is for --engine ray, not {name}")
    if name == "local":
        return LocalEngine(workers=workers, timeout_s=timeout_s)
    if name == "ray":
        return RayEngine(workers=workers, timeout_s=timeout_s, address=address)
    if name == "serial":
        return SerialEngine(timeout_s=timeout_s)
    raise BatchError(f"--engine {name}: unknown; choose one of {', '.join(ENGINES)}")

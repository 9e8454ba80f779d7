"""The benchmark suite: every problem x every IK solver through the whole pipeline.

Each (problem, solver) case runs in its own worker process (:mod:`paintopt.bench.worker`):
``warmup`` untimed runs (CasADi code loading, caches) then ``repeats`` timed runs of
:func:`paintopt.pipeline.run` (no files written). Per stage of ``SolveResult.timings_s`` the
median, min, max and quartiles over the repeats are kept; the quality figures come from the
last run. A case that raises is reported ``failed`` with its message (and the validator's
figures when the failure was a rejected trajectory), never a crash of the bench.

    bench = run_suite(problem_files(Path("problems")), BenchSettings(repeats=3))
    write_json(Path("out/bench/bench.json"), bench)
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt.pipeline import TIMED_STAGES

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.pipeline import SolveResult
    from paintopt.problem import Problem
    from paintopt.robot.model import Robot
    from paintopt.types import Cloud, JointPath, ToolPath

log = logging.getLogger(__name__)

#: the stage keys of ``SolveResult.timings_s`` tabulated, in pipeline order
STAGES = TIMED_STAGES

SCHEMA = "paintopt.bench/1"


@dataclass(frozen=True)
class BenchSettings:
    """How the suite runs.

    Attributes:
        solvers: IK solver names, each run on every problem.
        repeats: timed runs per case.
        warmup: untimed runs before them.
        paint: include the paint simulation.
        timeout_s: a case running longer is killed and reported failed [s].
    """

    solvers: tuple[str, ...] = ("casadi", "pinv")
    repeats: int = 3
    warmup: int = 1
    paint: bool = True
    timeout_s: float = 900.0


# ----------------------------------------------------------------------------- statistics


def spread(values: Sequence[float]) -> dict[str, float | int]:
    """``{"median", "min", "max", "q1", "q3", "n"}`` of the finite values (NaNs when none)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if len(v) == 0:
        nan = float("nan")
        return {"median": nan, "min": nan, "max": nan, "q1": nan, "q3": nan, "n": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "min": float(v.min()), "max": float(v.max()), "q1": float(q1),
            "q3": float(q3), "n": int(len(v))}


def stage_spread(samples: Sequence[dict[str, float]]) -> dict[str, dict[str, float | int]]:
    """Per stage key (STAGES first, then any other key the pipeline reported): its spread."""
    keys = list(STAGES) + sorted({k for s in samples for k in s} - set(STAGES))
    return {k: spread([s[k] for s in samples if k in s]) for k in keys if any(k in s for s in samples)}


# ----------------------------------------------------------------------------- quality


def stroke_flips(robot: Robot, joint_path: JointPath, tool_path: ToolPath) -> tuple[int, float]:
    """Configuration flips inside strokes, and the largest joint step there [rad].

    A flip is a change of the arm's configuration branch (shoulder, elbow, wrist; the
    definition of :func:`paintopt.ik.branches.configuration_branch`) between consecutive reached
    waypoints of the same stroke (:func:`paintopt.ik.branches.count_flips`).
    """
    from paintopt.ik.branches import count_flips

    q, reached, stroke = joint_path.q, joint_path.reached, tool_path.stroke
    _, _, flips, _ = count_flips(robot, q, reached, stroke)
    step = 0.0
    for s in np.unique(stroke[stroke >= 0]):
        idx = np.flatnonzero((stroke == s) & reached)
        if len(idx) >= 2:
            step = max(step, float(np.abs(np.diff(q[idx], axis=0)).max()))
    return flips, step


def _f(x: Any, scale: float = 1.0) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v * scale if math.isfinite(v) else None


def validation_figures(val: Any) -> dict[str, Any]:
    """The validator's figures (a ``types.Validation``)."""
    return {
        "validation_ok": bool(val.ok),
        "validation_failures": list(val.failures),
        "collisions": int(val.collisions),
        "joint_limit_violations": int(val.joint_limit_violations),
        "min_clearance_mm": _f(val.min_clearance, 1e3),
        "duration_s": _f(val.duration_s),
        "tcp_speed_within_tolerance": _f(val.speed_share),
        "traj_max_position_error_mm": _f(val.max_position_error, 1e3),
        "traj_max_axis_error_deg": _f(val.max_axis_error_deg),
    }


def quality_figures(result: SolveResult) -> dict[str, Any]:
    """The quality figures of one ``pipeline.SolveResult``: reach, errors, clearance, timing,
    speed share, paint film and perception accuracy."""
    from paintopt.types import STATUS_COLLISION, STATUS_LIMIT

    jp, tp, cloud = result.joint_path, result.tool_path, result.cloud
    reached = jp.reached
    ik_ms = 1e3 * np.asarray(jp.solve_time, float)
    q: dict[str, Any] = {
        "result_status": result.report.get("status", "ok"),  # ok | partial | failed_validation
        "waypoints": int(len(tp)),
        "reached": int(reached.sum()),
        "spray_waypoints": int(np.sum(tp.spray)),
        "ik_median_ms_per_waypoint": float(np.median(ik_ms)) if len(ik_ms) else None,
        # waypoint 0 is the multi-start pick; the mean includes it and every failure
        "ik_mean_ms_per_waypoint": float(np.mean(ik_ms)) if len(ik_ms) else None,
        "ik_max_position_error_mm": _f(np.max(jp.position_error[reached]), 1e3) if reached.any() else None,
        "ik_max_axis_error_deg": _f(np.max(jp.axis_error_deg[reached])) if reached.any() else None,
        "ik_collision_waypoints": int(np.sum(jp.status == STATUS_COLLISION)),
        "ik_limit_waypoints": int(np.sum(jp.status == STATUS_LIMIT)),
        "ik_min_clearance_mm": _f(np.nanmin(jp.min_clearance), 1e3) if np.isfinite(jp.min_clearance).any() else None,
        "flips_in_strokes": None,
        "max_joint_step_in_strokes_rad": None,
        "speed_tolerance": float(result.problem.limits.speed_tolerance),
    }
    q["flips_in_strokes"], q["max_joint_step_in_strokes_rad"] = stroke_flips(result.robot, jp, tp)
    if result.validation is not None:
        q.update(validation_figures(result.validation))
    q["duration_s"] = _f(result.trajectory.duration)
    q.update(scan_figures(cloud))
    if result.paint is not None:
        p = result.paint
        q.update({"paint_coverage": _f(p.coverage), "paint_footprint_coverage": _f(p.footprint_coverage),
                  "paint_cov": _f(p.cov), "paint_mean_um": _f(p.mean_thickness_um), "paint_overspray": _f(p.overspray)})
        from paintopt.pipeline import scanned_points

        # the faceable surface left unpainted where the scan saw nothing: no path could be laid there
        q["paint_unpainted_not_in_scan"] = _f(p.area[p.unpainted & ~scanned_points(result)].sum()
                                              / max(p.faceable_area, 1e-30))
    slowed = list(result.trajectory.slowed)
    q["slowed_strokes"] = len(slowed)
    q["slowest_stroke_speed_m_s"] = min((r["min_speed_m_s"] for r in slowed), default=None)
    q["spans_left_out"] = len(result.strokes_left_out)
    q["waypoints_left_out_by_timing"] = int(sum(r.get("waypoints", 0) for r in result.strokes_left_out
                                                if r.get("kind", "skipped") == "skipped"))
    q["skipped"] = int(result.report.get("skipped", 0))
    tilt = result.report.get("tilt") or {}
    q["tilted_waypoints"] = int(tilt.get("tilted", 0))
    q["max_tilt_deg"] = _f(tilt.get("max_tilt_deg", 0.0))
    faces = list(tp.info.faces) if tp.info is not None else []
    q["side_faces_planned"] = sum(1 for f in faces if f.get("kind") == "side" and f.get("status") == "planned")
    q["side_faces_unreachable"] = sum(1 for f in faces if f.get("kind") == "side" and f.get("status") == "unreachable")
    return q


def scan_figures(cloud: Cloud) -> dict[str, Any]:
    rep = cloud.report
    ne = rep.normal_error_deg or {}
    return {
        "cloud_points": int(len(cloud)),
        "raw_points": rep.extra.get("raw_points"),
        "scan_preprocess_s": _f(rep.extra.get("preprocess_time_s")),
        "normal_error_median_deg": _f(ne.get("median")),
        "normal_error_p95_deg": _f(ne.get("p95")),
        "visible_coverage": _f(rep.visible_coverage),
    }


def failure_figures(exc: BaseException) -> dict[str, Any]:
    """Whatever a failure carries: the validator's figures, or the partial JointPath's reach."""
    val = getattr(exc, "validation", None)
    if val is not None and hasattr(val, "failures"):
        return validation_figures(val)
    jp = getattr(exc, "result", None)
    if jp is not None and hasattr(jp, "status"):
        from paintopt.types import STATUS_COLLISION, STATUS_LIMIT

        ms = 1e3 * np.asarray(jp.solve_time, float)
        return {"waypoints": int(len(jp)), "reached": int(np.sum(jp.reached)),
                "ik_median_ms_per_waypoint": float(np.median(ms)) if len(ms) else None,
                "ik_mean_ms_per_waypoint": float(np.mean(ms)) if len(ms) else None,
                "ik_collision_waypoints": int(np.sum(jp.status == STATUS_COLLISION)),
                "ik_limit_waypoints": int(np.sum(jp.status == STATUS_LIMIT))}
    return {}


# ----------------------------------------------------------------------------- one case


def bench_case(
    problem_file: str,
    solver: str,
    *,
    repeats: int = 3,
    warmup: int = 1,
    paint: bool = True,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one (problem, solver) case in THIS process: ``warmup`` then ``repeats`` pipeline runs.

    Args:
        problem_file: the problem YAML.
        solver: IK solver name.
        repeats: timed runs (>= 1).
        warmup: untimed runs before them.
        paint: include the paint stage.
        overrides: nested ``{section: {key: value}}`` applied to the problem before running.

    Returns:
        JSON-ready mapping: ``status``, ``error``, ``timings_s`` (per-stage spread),
        ``samples_s`` (raw per-run timings), ``quality``, ``rss_after_import_mb``.
    """
    from paintopt.bench.worker import rss_now_mb
    from paintopt.pipeline import preload, run
    from paintopt.problem import load_problem

    out: dict[str, Any] = {"problem_file": str(problem_file), "solver": solver, "repeats": repeats,
                           "warmup": warmup, "status": "ok", "error": None, "quality": {}}
    marks: list[tuple[str, float]] = []

    def mark(stage: str, done: int, total: int) -> None:
        marks.append((stage, time.perf_counter()))

    problem = None
    try:
        problem = load_problem(problem_file)
        out["problem"] = problem.name
        if overrides:
            problem = override(problem, overrides)
        preload()  # every stage's libraries: the RSS taken next is their share, before any data
        out["rss_after_import_mb"] = rss_now_mb()
        samples: list[dict[str, float]] = []
        for i in range(warmup + max(1, repeats)):
            marks.clear()
            result = run(problem, solver=solver, paint=paint, progress=mark)
            if i >= warmup:
                samples.append(dict(result.timings_s))
        out["samples_s"] = samples
        out["timings_s"] = stage_spread(samples)
        out["quality"] = quality_figures(result)  # the loop runs at least once
    except Exception as exc:  # a failing problem is a result of the bench, reported with its cause
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}", error_type=type(exc).__name__)
        out["quality"] = failure_figures(exc)
        out["partial_timings_s"] = progress_intervals(marks, time.perf_counter())
        log.warning("bench %s / %s failed: %s", problem_file, solver, exc)
        if problem is not None and marks and marks[-1][0] != "scan":
            out["quality"].update(_scan_only(problem))
    return out


def _scan_only(problem: Problem) -> dict[str, Any]:
    """Perception figures from a scan alone (it does not depend on the later stage that failed)."""
    from paintopt.scan import scan

    try:
        return {**scan_figures(scan(problem)), "scan_figures_from": "scan-only run after the pipeline failed"}
    except Exception as exc:  # the scan passed inside the pipeline; say so if it does not now
        return {"scan_figures_from": f"scan-only run failed: {exc}"}


def progress_intervals(marks: Sequence[tuple[str, float]], t_end: float) -> dict[str, float]:
    """Seconds from each stage's first progress call to the next stage's (the last to ``t_end``).

    What a failed run still tells: how long each stage ran before the one that raised. The
    ``ik`` interval includes building the collision world (the pipeline reports ``ik`` first).
    """
    starts: list[tuple[str, float]] = []
    for stage, t in marks:
        if not starts or starts[-1][0] != stage:
            starts.append((stage, t))
    ends = [t for _, t in starts[1:]] + [t_end]
    out: dict[str, float] = {}
    for (stage, t0), t1 in zip(starts, ends, strict=False):  # no marks: t_end alone, nothing ran
        out[stage] = out.get(stage, 0.0) + (t1 - t0)
    return out


def override(problem: Any, updates: dict[str, Any]) -> Any:
    """A copy of a frozen pydantic model with nested ``updates`` (dicts recurse into sub-models)."""
    from pydantic import BaseModel

    changes: dict[str, Any] = {}
    for key, val in updates.items():
        cur = getattr(problem, key)
        if isinstance(val, dict) and isinstance(cur, BaseModel):
            changes[key] = override(cur, val)
        else:
            changes[key] = val
    # model_copy(update=...) skips validation: re-validate so a bad override fails loudly
    return type(problem).model_validate({**problem.model_dump(), **changes})


# ----------------------------------------------------------------------------- IK comparison


def compare_task(problems_dir: str, *, n_random: int = 10_000, seed: int = 0, out_dir: str | None = None,
                 with_problems: bool = True) -> dict[str, Any]:
    """The collision lane's compare-IK (:func:`paintopt.app.compare_ik.compare_ik`) in THIS process.

    Runs every solver configuration on every loadable problem's path and on the random-pose
    set of ``n_random`` targets (reference problem ``default`` if present); with ``out_dir``
    also writes its json/csv/md/png there. Returns ``report.to_dict()`` with the status.
    """
    from paintopt.app.compare_ik import compare_ik, load_problems, write_compare

    problems, notes = load_problems(problems_dir)
    if not problems:
        return {"status": "failed", "error": f"no loadable problem in {problems_dir}", "notes": notes}
    ref = next((q for q in problems if q.name == "default"), problems[0])
    report = compare_ik(problems if with_problems else [], n_random=n_random, seed=seed, random_problem=ref)
    if out_dir is not None:
        write_compare(report, out_dir)
    return {"status": "ok", "error": None, **report.to_dict(), "notes": [*notes, *report.notes]}


def run_compare(problems_dir: Path | str, *, n_random: int = 10_000, seed: int = 0, out_dir: Path | str | None = None,
                with_problems: bool = True, timeout_s: float = 3600.0) -> dict[str, Any]:
    """:func:`compare_task` in a worker process; the ``compare.json`` mapping."""
    from paintopt.bench.worker import run_in_subprocess

    res = run_in_subprocess("compare", {"problems_dir": str(problems_dir), "n_random": int(n_random), "seed": seed,
                                        "out_dir": None if out_dir is None else str(out_dir),
                                        "with_problems": with_problems}, timeout_s=timeout_s)
    return {"schema": "paintopt.compare/1", "created": now_iso(), "machine": machine_info(), **res}


# ----------------------------------------------------------------------------- the suite


def problem_files(where: Path | str) -> list[Path]:
    """The problem YAML files in a folder (sorted), or the one file given."""
    where = Path(where)
    if where.is_file():
        return [where]
    files = sorted(where.glob("*.yaml")) + sorted(where.glob("*.yml"))
    if not files:
        from paintopt.exceptions import PaintoptError

        raise PaintoptError(f"{where}: no problem files (*.yaml) found")
    return files


def machine_info() -> dict[str, Any]:
    """CPU model, cores, RAM and Python of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram_gb = round(float(line.split()[1]) / 1024**2, 1)
    except OSError:
        pass
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {"cpu": cpu, "cores": os.cpu_count(), "ram_gb": ram_gb, "python": platform.python_version(),
            "platform": platform.platform(), "load_avg_at_start": load}


def run_suite(
    problems: Iterable[Path],
    settings: BenchSettings,
    *,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every problem x solver, each in a worker process; the ``bench.json`` mapping."""
    from paintopt.bench.worker import MEMORY_METHOD, run_in_subprocess

    cases = []
    for path in problems:
        for solver in settings.solvers:
            if progress is not None:
                progress(f"{Path(path).stem} / {solver}")
            res = run_in_subprocess(
                "case",
                {"problem_file": str(path), "solver": solver, "repeats": settings.repeats,
                 "warmup": settings.warmup, "paint": settings.paint},
                timeout_s=settings.timeout_s,
            )
            res.setdefault("problem", Path(path).stem)
            res.setdefault("problem_file", str(path))
            res.setdefault("solver", solver)
            cases.append(res)
    return {"schema": SCHEMA, "created": now_iso(), "machine": machine_info(),
            "settings": {**asdict(settings), "solvers": list(settings.solvers)},
            "memory_method": MEMORY_METHOD, "cases": cases}


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def clean_json(o: Any) -> Any:
    """NaN/inf -> None and numpy scalars -> Python, so the file is strict JSON."""
    if isinstance(o, dict):
        return {str(k): clean_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean_json(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, Path):
        return str(o)
    return o


def write_json(path: Path | str, data: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(clean_json(data), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_json(path: Path | str) -> dict[str, Any] | None:
    """The mapping in ``path``, or None if the file does not exist."""
    path = Path(path)
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


# ----------------------------------------------------------------------------- display


def _ms(x: Any) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{1e3 * x:.0f}"


def _num(x: Any, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def suite_table(bench: dict[str, Any]) -> Any:
    """A rich Table: per case the median stage times [ms] (min-max of total) and quality."""
    from rich.table import Table

    t = Table(title=f"paintopt bench: median of {bench['settings']['repeats']} runs, ms", show_lines=False)
    for col in ("problem", "solver", *STAGES[:-1], "total (min-max)", "peak MB", "reached", "pos mm",
                "axis deg", "coll", "clear mm", "dur s", "speed", "cover", "cov"):
        t.add_column(col, justify="left" if col in ("problem", "solver") else "right")
    for c in bench["cases"]:
        q = c.get("quality") or {}
        if c["status"] != "ok":
            part = c.get("partial_timings_s") or {}
            t.add_row(f"{c.get('problem', '?')} [red]FAILED[/red]", c["solver"],
                      *[f"~{_ms(part[k])}" if k in part else "" for k in STAGES[:-1]], "",
                      _num(c.get("peak_rss_mb"), ".0f"),
                      f"{q['reached']}/{q['waypoints']}" if "reached" in q else "", *[""] * 8)
            continue
        ts = c["timings_s"]
        tot = ts.get("total", {})
        name = c["problem"] if q.get("validation_ok", True) else f"{c['problem']} [yellow]INVALID[/yellow]"
        t.add_row(
            name, c["solver"], *[_ms(ts.get(k, {}).get("median")) for k in STAGES[:-1]],
            f"{_ms(tot.get('median'))} ({_ms(tot.get('min'))}-{_ms(tot.get('max'))})",
            _num(c.get("peak_rss_mb"), ".0f"), f"{q.get('reached')}/{q.get('waypoints')}",
            _num(q.get("traj_max_position_error_mm"), ".3f"), _num(q.get("traj_max_axis_error_deg"), ".2f"),
            str(q.get("collisions", "-")), _num(q.get("min_clearance_mm"), ".1f"), _num(q.get("duration_s"), ".1f"),
            _num(q.get("tcp_speed_within_tolerance"), ".3f"), _num(q.get("paint_coverage"), ".4f"),
            _num(q.get("paint_cov"), ".3f"),
        )
    return t

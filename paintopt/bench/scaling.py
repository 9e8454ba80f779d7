"""Scaling runs: how each stage's time grows with the cloud size and with the waypoint count.

Two sweeps, each size in its own worker process (so each size's peak memory is its own):

* **cloud**: the simulated lidar's field of view is narrowed to ``SWEEP_FOV_DEG`` around the
  part (so that even the 10k-ray frame resolves it for the clustering and normals) and its
  angular resolution set so the raw frame holds ``rays`` rays (10k -> 1M);
  ``scan.voxel_size`` is None by default so every later step sees the growth too. Timed:
  ``raycast`` (the simulator), ``preprocess`` (valid .. cluster), ``normals``, ``scan`` as the
  pipeline counts it (the whole ``scan()`` call minus normals: simulator, preprocessing and
  truth metrics), and ``path`` (coverage planning on that cloud).
* **waypoints**: ``coverage.point_spacing`` is set so the tool path holds ``n`` waypoints
  (250 -> 16,000) on the problem's part; the scan is done once, untimed. Timed, as in
  :func:`paintopt.pipeline.run`: ``path``, ``collision_world``, ``ik``, ``timing``,
  ``validate``, ``paint``. ``ik.allow_skip`` is set, and a rejected trajectory does not stop
  the run, so growth is measured even where a stage's result is not usable; a stage that
  raises ends that size's run (noted in the row).

Per stage the log-log slope of time against size is fitted (all sizes, and the upper half
alone, where fixed costs no longer hide the growth); a stage whose slope exceeds
``SUPERLINEAR_SLOPE`` on either is named super-linear.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from paintopt.bench.suite import machine_info, now_iso, override, spread

log = logging.getLogger(__name__)

#: a log-log slope above this names a stage as growing worse than linearly
SUPERLINEAR_SLOPE = 1.15
#: field of view of the cloud sweep [deg]: the default scene's part with a margin
SWEEP_FOV_DEG = (30.0, 22.0)
CLOUD_SIZES = (10_000, 30_000, 100_000, 250_000, 500_000, 1_000_000)
CLOUD_SIZES_QUICK = (10_000, 30_000, 100_000)
WAYPOINT_SIZES = (250, 500, 1_000, 2_000, 4_000, 8_000, 16_000)
WAYPOINT_SIZES_QUICK = (250, 500, 1_000)
CLOUD_STAGES = ("raycast", "preprocess", "normals", "scan", "path")
WAYPOINT_STAGES = ("path", "collision_world", "ik", "timing", "validate", "paint")
#: ``solve`` in the waypoint sweep: scan-to-validated-trajectory stages that grow with waypoints
SOLVE_STAGES = ("path", "collision_world", "ik", "timing", "validate")


# ----------------------------------------------------------------------------- fitting


def fit_loglog(
    sizes: Sequence[float] | np.ndarray, times: Sequence[float] | np.ndarray
) -> dict[str, float | int | None]:
    """Least-squares line through (log size, log time): ``{"slope", "intercept", "r2", "n"}``.

    Non-finite or non-positive points are dropped; fewer than two points give None figures.
    """
    x = np.asarray(sizes, float)
    y = np.asarray(times, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = np.log(x[ok]), np.log(y[ok])
    if len(x) < 2 or np.ptp(x) == 0:
        return {"slope": None, "intercept": None, "r2": None, "n": int(len(x))}
    slope, icpt = np.polyfit(x, y, 1)
    resid = y - (slope * x + icpt)
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss if ss > 0 else 1.0
    return {"slope": float(slope), "intercept": float(icpt), "r2": r2, "n": int(len(x))}


def stage_fits(
    sizes: Sequence[float], stage_times: dict[str, Sequence[float]], *, threshold: float = SUPERLINEAR_SLOPE
) -> dict[str, dict[str, Any]]:
    """Per stage: the fit over all sizes, over the upper half, and the verdict.

    ``superlinear`` if either slope exceeds ``threshold``: fixed costs only ever flatten the
    full-range slope, so a steep full slope is real growth over that range, and the upper half
    (>= 3 points) shows growth that the small sizes' fixed costs hide.
    ``judged_slope`` is the larger of the two.
    """
    size_arr = np.asarray(sizes, float)
    order = np.argsort(size_arr)
    out: dict[str, dict[str, Any]] = {}
    for name, times in stage_times.items():
        t = np.asarray(times, float)[order]
        s = size_arr[order]
        full = fit_loglog(s, t)
        half = len(s) // 2
        upper = fit_loglog(s[half:], t[half:]) if len(s) - half >= 3 else {"slope": None, "n": len(s) - half}
        judged = max((x for x in (full["slope"], upper["slope"]) if x is not None), default=None)
        out[name] = {
            "slope": full["slope"], "r2": full["r2"], "n": full["n"], "slope_upper": upper["slope"],
            "judged_slope": judged, "superlinear": bool(judged is not None and judged > threshold),
        }
    return out


def superlinear_stages(fits: dict[str, dict[str, Any]]) -> list[str]:
    """Names of the stages a fit marked super-linear."""
    return [k for k, f in fits.items() if f.get("superlinear")]


# ----------------------------------------------------------------------------- one size (in a worker)


def resolution_for_rays(fov_deg: Sequence[float], rays: int) -> float:
    """Square angular resolution [deg] so a ``fov_deg`` frame holds about ``rays`` rays."""
    fh, fv = fov_deg
    # (fh / r + 1)(fv / r + 1) = rays, solved for r
    a, b, c = rays - 1.0, -(fh + fv), -fh * fv
    return float((-b + math.sqrt(b * b - 4 * a * c)) / (2 * a))


def measure_scan_size(
    problem_file: str,
    rays: int,
    *,
    voxel_size: float | None = None,
    fov_deg: tuple[float, float] | None = None,
    repeats: int = 1,
    warmup: int = 1,
    plan_path: bool = True,
) -> dict[str, Any]:
    """Scan (and plan on) one problem at ``rays`` lidar rays; per-step times over ``repeats``.

    Args:
        voxel_size: ``scan.voxel_size`` for the run [m] (None = no voxel filter).
        fov_deg: the sensor's field of view [deg]; None keeps the problem's.
    """
    import paintopt.scan.pipeline  # noqa: F401 - before the RSS baseline
    from paintopt.bench.worker import rss_now_mb
    from paintopt.coverage import plan_for_problem
    from paintopt.problem import load_problem
    from paintopt.scan import scan

    problem = load_problem(problem_file)
    fov = tuple(fov_deg) if fov_deg is not None else problem.scene.sensor.fov_deg
    res = resolution_for_rays(fov, rays)
    problem = override(problem, {"scene": {"sensor": {"resolution_deg": (res, res), "fov_deg": fov}},
                                 "scan": {"voxel_size": voxel_size}})
    rss0 = rss_now_mb()
    samples: list[dict[str, float]] = []
    cloud = None
    for i in range(warmup + max(1, repeats)):
        t0 = time.perf_counter()
        cloud = scan(problem)
        wall = time.perf_counter() - t0
        st = {s.name: s.time_s for s in cloud.report.stages}
        normals = sum(v for k, v in st.items() if k.startswith("normal"))
        row = {
            "raycast": st.get("raycast", float("nan")),
            "preprocess": sum(v for k, v in st.items() if k not in ("raycast", "load") and not k.startswith("normal")),
            "normals": normals,
            "scan": wall - normals,
            "raw_to_normals": float(cloud.report.extra.get("preprocess_time_s", float("nan"))),
        }
        if plan_path:
            t1 = time.perf_counter()
            tp = plan_for_problem(cloud, problem)
            row["path"] = time.perf_counter() - t1
            row["waypoints"] = len(tp)
        if i >= warmup:
            samples.append(row)
    assert cloud is not None  # the loop runs at least once
    keys = [k for k in samples[0] if k != "waypoints"]
    ne = cloud.report.normal_error_deg or {}
    return {
        "status": "ok", "error": None, "rays": int(cloud.report.extra.get("raw_points", rays)),
        "requested_rays": rays, "resolution_deg": res, "fov_deg": list(fov), "voxel_size": voxel_size,
        "cloud_points": len(cloud), "waypoints": samples[-1].get("waypoints"),
        "times_s": {k: spread([s[k] for s in samples]) for k in keys},
        "normal_error_deg": {k: float(v) for k, v in ne.items()}, "rss_after_import_mb": rss0,
    }


def _timed(row: dict[str, float], name: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``; its wall time goes to ``row[name]`` [s]."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    row[name] = time.perf_counter() - t0
    return out


def measure_waypoint_size(
    problem_file: str,
    point_spacing: float,
    *,
    solver: str = "casadi",
    repeats: int = 1,
    paint: bool = True,
) -> dict[str, Any]:
    """The path .. paint stages of one problem at one ``coverage.point_spacing`` [m]."""
    from paintopt.bench.worker import rss_now_mb
    from paintopt.collision import CollisionWorld
    from paintopt.coverage import plan_for_problem
    from paintopt.exceptions import TimingError
    from paintopt.ik import make_solver
    from paintopt.problem import load_problem
    from paintopt.robot import load_robot
    from paintopt.scan import scan
    from paintopt.timing import time_parameterize
    from paintopt.validate import validate

    problem = override(load_problem(problem_file),
                       {"coverage": {"point_spacing": point_spacing}, "ik": {"allow_skip": True}})
    robot = load_robot(problem.robot)
    cloud = scan(problem)
    rss0 = rss_now_mb()
    samples: list[dict[str, float]] = []
    notes: list[str] = []
    tool_path = None
    reached = 0
    checks: list[dict[str, Any]] = []  # per repeat that reached validation: ok, speed share, duration
    for _ in range(max(1, repeats)):
        row: dict[str, float] = {}
        tool_path = _timed(row, "path", plan_for_problem, cloud, problem)
        world = _timed(row, "collision_world", CollisionWorld.from_problem, robot, problem, cloud)
        ik = make_solver(solver, robot, problem.ik, world=world)
        ik.solve_pose(tool_path.poses[0], robot.q_home)  # load / build the solver outside the timing
        jp = _timed(row, "ik", ik.solve, tool_path, robot.q_home)
        reached = int(jp.reached.sum())
        try:
            traj = _timed(row, "timing", time_parameterize, jp, tool_path, robot, problem.limits, problem.spray)
        except TimingError as exc:
            # later stages need a trajectory. (Re-timing at the slower speed the error names was
            # tried: the duration, and with it validate and paint, then grows by 50x, which
            # measures the speed, not the waypoint count.)
            notes.append(f"timing: {exc}")
            samples.append(row)
            break
        val = _timed(row, "validate", validate, traj, robot, tool_path, problem.limits, problem.spray,
                     world=world, reached=jp.reached)
        checks.append({"ok": bool(val.ok), "speed_share": float(val.speed_share), "duration_s": float(traj.duration)})
        if not val.ok:
            notes.append("validation: " + "; ".join(val.failures)[:300])
        if paint:
            from paintopt.paint import paint_problem

            _timed(row, "paint", paint_problem, problem, traj, robot, cloud=cloud)
        row["solve"] = sum(row[k] for k in SOLVE_STAGES if k in row)
        samples.append(row)
    assert tool_path is not None  # the loop runs at least once
    keys = sorted({k for s in samples for k in s})
    return {
        "status": "ok", "error": None, "point_spacing": point_spacing, "solver": solver,
        "waypoints": len(tool_path), "reached": reached,
        "times_s": {k: spread([s.get(k, float("nan")) for s in samples]) for k in keys},
        "ms_per_waypoint": {k: 1e3 * spread([s[k] for s in samples if k in s])["median"] / len(tool_path)
                            for k in keys},
        "notes": notes, "rss_after_import_mb": rss0,
        # solved: timed and validated in every repeat (the paint speed held, by the validator's share)
        "validated": bool(checks) and len(checks) == max(1, repeats) and all(c["ok"] for c in checks),
        "speed_share": min((c["speed_share"] for c in checks), default=None),
        "duration_s": checks[-1]["duration_s"] if checks else None,
    }


# ----------------------------------------------------------------------------- sweeps (parent)


def calibrate_spacing(problem_file: str, targets: Sequence[int]) -> tuple[list[float], dict[str, float]]:
    """``coverage.point_spacing`` per target waypoint count, from two planning runs.

    The count is ``a + b / spacing`` (strokes and approach points fixed, points along strokes
    inversely proportional to the spacing); a and b are fitted from spacings 10 mm and 2.5 mm.
    """
    from paintopt.coverage import plan_for_problem
    from paintopt.problem import load_problem
    from paintopt.scan import scan

    problem = load_problem(problem_file)
    cloud = scan(problem)
    counts = {}
    for sp in (0.01, 0.0025):
        p = override(problem, {"coverage": {"point_spacing": sp}})
        counts[sp] = len(plan_for_problem(cloud, p))
    b = (counts[0.0025] - counts[0.01]) / (1 / 0.0025 - 1 / 0.01)
    a = counts[0.01] - b / 0.01
    spacings = [float(b / max(n - a, 1.0)) if b > 0 else 0.01 for n in targets]
    return spacings, {"a": float(a), "b": float(b)}


def run_scaling(
    problem_file: Path | str,
    *,
    cloud_sizes: Sequence[int] = CLOUD_SIZES,
    waypoint_sizes: Sequence[int] = WAYPOINT_SIZES,
    solver: str = "casadi",
    repeats: int = 1,
    voxel_size: float | None = None,
    fov_deg: tuple[float, float] | None = SWEEP_FOV_DEG,
    timeout_s: float = 1800.0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Both sweeps on one problem; the ``scaling.json`` mapping.

    Also measures the default-settings scans (the problem's own field of view and voxel size,
    resolution set for the ray count) of a 250k-ray frame (the perception time target) and,
    when the sweep reaches 1M rays, of the largest frame (the memory target).
    """
    from paintopt.bench.worker import MEMORY_METHOD, run_in_subprocess
    from paintopt.problem import load_problem

    problem_file = str(problem_file)
    say = progress or (lambda s: None)
    cloud_rows = []
    for n in cloud_sizes:
        say(f"cloud {n} rays")
        cloud_rows.append(run_in_subprocess(
            "scan_size", {"problem_file": problem_file, "rays": int(n), "voxel_size": voxel_size,
                          "fov_deg": fov_deg, "repeats": repeats}, timeout_s=timeout_s))
    say("scan 250k rays, default voxel size")
    own_voxel = load_problem(problem_file).scan.voxel_size
    scan_250k = run_in_subprocess(
        "scan_size", {"problem_file": problem_file, "rays": 250_000, "voxel_size": own_voxel,
                      "repeats": max(3, repeats), "plan_path": False}, timeout_s=timeout_s)
    big = max(cloud_sizes, default=0)
    scan_big = None
    if big >= 900_000:
        say(f"scan {big} rays, default field of view and voxel size (memory target)")
        scan_big = run_in_subprocess(
            "scan_size", {"problem_file": problem_file, "rays": int(big), "voxel_size": own_voxel,
                          "repeats": 1, "plan_path": False}, timeout_s=timeout_s)
    wp_rows = []
    calib: dict[str, float] = {}
    if waypoint_sizes:
        spacings, calib = calibrate_spacing(problem_file, waypoint_sizes)
        for n, sp in zip(waypoint_sizes, spacings, strict=True):
            say(f"waypoints ~{n} (spacing {1e3 * sp:.3f} mm)")
            row = run_in_subprocess(
                "waypoint_size", {"problem_file": problem_file, "point_spacing": sp, "solver": solver,
                                  "repeats": repeats}, timeout_s=timeout_s)
            row["target_waypoints"] = int(n)
            wp_rows.append(row)
    out = {
        "schema": "paintopt.scaling/1", "created": now_iso(), "machine": machine_info(),
        "problem_file": problem_file, "solver": solver, "repeats": repeats, "memory_method": MEMORY_METHOD,
        "superlinear_slope": SUPERLINEAR_SLOPE,
        "cloud": {"voxel_size": voxel_size, "fov_deg": None if fov_deg is None else list(fov_deg), "rows": cloud_rows},
        "scan_250k": scan_250k,
        "scan_1m_default": scan_big,
        "waypoints": {"calibration": calib, "rows": wp_rows},
    }
    out.update(analyse(out))
    return out


def _median_series(rows: list[dict[str, Any]], size_key: str, stages: Sequence[str]) -> tuple[list, dict]:
    ok = [r for r in rows if r.get("status") == "ok"]
    sizes = [r[size_key] for r in ok]
    series = {s: [r["times_s"].get(s, {}).get("median", float("nan")) for r in ok] for s in stages}
    return sizes, series


def analyse(scaling: dict[str, Any]) -> dict[str, Any]:
    """Fits and verdicts from the rows of a scaling mapping (recomputable from the file)."""
    out: dict[str, Any] = {}
    sizes, series = _median_series(scaling["cloud"]["rows"], "rays", CLOUD_STAGES)
    out["cloud_fits"] = stage_fits(sizes, series)
    sizes, series = _median_series(scaling["waypoints"]["rows"], "waypoints", (*WAYPOINT_STAGES, "solve"))
    out["waypoint_fits"] = stage_fits(sizes, series)
    # the solve target: linear growth with waypoints from 250 to 4,000, over the sizes that solved
    # (validated trajectory; rows from before the "validated" key count as solved when timed)
    ok_rows = [r for r in scaling["waypoints"]["rows"] if r.get("status") == "ok"]
    solved = [r.get("validated", True) for r in ok_rows]
    lin = [(n, t) for n, t, v in zip(sizes, series.get("solve", []), solved, strict=True) if 200 <= n <= 5000 and v]
    out["solve_fit_250_4000"] = fit_loglog([n for n, _ in lin], [t for _, t in lin])
    out["superlinear"] = {"cloud": superlinear_stages(out["cloud_fits"]),
                          "waypoints": superlinear_stages(out["waypoint_fits"])}
    mem = [(r["rays"], r.get("peak_rss_mb")) for r in scaling["cloud"]["rows"] if r.get("status") == "ok"]
    big = max(mem, default=None)
    if big:
        out["memory_largest_scan"] = {"rays": big[0], "peak_rss_mb": big[1],
                                      "voxel_size": scaling["cloud"].get("voxel_size")}
    else:
        out["memory_largest_scan"] = None
    d = scaling.get("scan_1m_default") or {}
    out["memory_1m_default"] = None
    if d.get("status") == "ok":
        out["memory_1m_default"] = {k: d.get(k) for k in ("rays", "peak_rss_mb", "voxel_size", "cloud_points")}
    return out


# ----------------------------------------------------------------------------- display


def scaling_tables(scaling: dict[str, Any]) -> list[Any]:
    """rich Tables: the cloud sweep, the waypoint sweep, and the fitted slopes."""
    from rich.table import Table

    tables = []
    t = Table(title="scaling: cloud size (median, ms)")
    for c in ("rays", "cloud pts", *CLOUD_STAGES, "raw->normals", "peak MB", "status"):
        t.add_column(c, justify="right")
    for r in scaling["cloud"]["rows"]:
        ts = r.get("times_s", {})
        status = "ok" if r.get("status") == "ok" else f"FAILED {r.get('error', '')[:60]}"
        t.add_row(str(r.get("rays", r.get("requested_rays", "?"))), str(r.get("cloud_points", "-")),
                  *[_ms(ts.get(s, {}).get("median")) for s in CLOUD_STAGES],
                  _ms(ts.get("raw_to_normals", {}).get("median")), _f(r.get("peak_rss_mb"), ".0f"), status)
    tables.append(t)
    t = Table(title="scaling: waypoints (median, ms)")
    for c in ("waypoints", "reached", *WAYPOINT_STAGES, "solve", "share", "peak MB", "status"):
        t.add_column(c, justify="right")
    for r in scaling["waypoints"]["rows"]:
        ts = r.get("times_s", {})
        status = "ok" if r.get("status") == "ok" else f"FAILED {r.get('error', '')[:60]}"
        if r.get("notes"):
            status += " (" + "; ".join(r["notes"])[:60] + ")"
        t.add_row(str(r.get("waypoints", r.get("target_waypoints"))), str(r.get("reached", "-")),
                  *[_ms(ts.get(s, {}).get("median")) for s in (*WAYPOINT_STAGES, "solve")],
                  _f(r.get("speed_share"), ".3f"), _f(r.get("peak_rss_mb"), ".0f"), status)
    tables.append(t)
    t = Table(title=f"log-log slopes (super-linear above {SUPERLINEAR_SLOPE})")
    for c in ("sweep", "stage", "slope (all)", "slope (upper half)", "r2", "verdict"):
        t.add_column(c)
    for sweep in ("cloud", "waypoint"):
        for name, f in scaling.get(f"{sweep}_fits", {}).items():
            verdict = "[red]SUPER-LINEAR[/red]" if f["superlinear"] else ("-" if f["judged_slope"] is None else "ok")
            t.add_row(sweep, name, _f(f["slope"], ".2f"), _f(f["slope_upper"], ".2f"), _f(f["r2"], ".3f"), verdict)
    tables.append(t)
    return tables


def _ms(x: Any) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{1e3 * x:.1f}"


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def write_plot(scaling: dict[str, Any], out_dir: Path | str) -> Path:
    from paintopt.viz.plot_bench import plot_scaling

    return plot_scaling(scaling, Path(out_dir) / "scaling.png", cloud_stages=CLOUD_STAGES,
                        waypoint_stages=(*WAYPOINT_STAGES, "solve"))

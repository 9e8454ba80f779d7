"""The README's performance section, generated from the bench figures.

``render(bench, scaling, compare)`` takes the three mappings written by ``paintopt bench``
(``bench.json``, ``scaling.json``, ``compare.json``; any may be None) and returns Markdown:
the machine, the suite's stage times and quality, the scaling slopes, the IK comparison, and
every target of the issues judged **met**, **NOT met** or *not measured*, with the figure it
was judged on. ``write_section(readme, text)`` puts it between the ``<!-- bench:start -->`` and
``<!-- bench:end -->`` markers and leaves the rest of the file untouched.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

from paintopt.pipeline import TIMED_STAGES

log = logging.getLogger(__name__)

#: the stage keys of ``SolveResult.timings_s`` tabulated, in pipeline order
STAGES = TIMED_STAGES

START, END = "<!-- bench:start -->", "<!-- bench:end -->"
MET, NOT_MET, UNMEASURED = "met", "NOT met", "not measured"


@dataclass(frozen=True)
class Verdict:
    """One target: what it asks, the figure found, and whether it holds."""

    area: str
    target: str
    value: str
    status: str  # MET | NOT_MET | UNMEASURED
    source: str = ""


# ----------------------------------------------------------------------------- lookups


def _cases(bench: dict | None, *, problem: str | None = None, solver: str | None = None) -> list[dict]:
    if not bench:
        return []
    return [c for c in bench.get("cases", [])
            if (problem is None or c.get("problem") == problem) and (solver is None or c.get("solver") == solver)]


def _result_status(q: dict[str, Any]) -> str:
    """The status cell of a case that ran to the end: ok, partial (paints too little) or failed validation."""
    if not q.get("validation_ok", True) or q.get("result_status") == "failed_validation":
        return "**failed validation**"
    return "partial" if q.get("result_status") == "partial" else "ok"


def _ok(x: Any) -> TypeGuard[float]:
    return x is not None and not (isinstance(x, float) and not math.isfinite(x))


def _at_least(m: float) -> Callable[[float], bool]:
    return lambda v: v >= m


def _at_most(m: float) -> Callable[[float], bool]:
    return lambda v: v <= m


def _case_value(c: dict, key: str) -> Any:
    if key.startswith("t:"):
        return (c.get("timings_s") or {}).get(key[2:], {}).get("median")
    return (c.get("quality") or {}).get(key)


def _judge(
    area: str, target: str, cases: list[dict], key: str, ok: Callable[[float], bool], fmt: Callable[[float], str],
    *, worst: Callable[[list[float]], float] = max, source: str = "bench.json", any_status: bool = False,
) -> Verdict:
    """Judge ``key`` over ``cases``: a failed case or a value breaking ``ok`` is NOT met.

    With ``any_status`` a failed case's figure counts when it has one (perception figures
    survive a later stage's failure).
    """
    if not cases:
        return Verdict(area, target, "-", UNMEASURED, source)
    usable = lambda c: c.get("status") == "ok" or (any_status and _ok(_case_value(c, key)))
    failed = [c for c in cases if not usable(c)]
    vals = [(c, _case_value(c, key)) for c in cases if usable(c)]
    vals = [(c, v) for c, v in vals if _ok(v)]
    parts = []
    if vals:
        w = worst([v for _, v in vals])
        label = "" if len(vals) == 1 else ("worst " if len(cases) > 1 else "")
        parts.append(f"{label}{fmt(w)}")
        bad = [f"{c['problem']}/{c['solver']}" for c, v in vals if not ok(v)]
        if bad:
            parts.append("fails on " + ", ".join(bad))
    if failed:
        parts.append("failed: " + ", ".join(f"{c.get('problem')}/{c.get('solver')}" for c in failed))
    if not vals and not failed:
        return Verdict(area, target, "-", UNMEASURED, source)
    status = MET if vals and not failed and all(ok(v) for _, v in vals) else NOT_MET
    return Verdict(area, target, "; ".join(parts), status, source)


def _single(area: str, target: str, value: Any, ok: Callable[[float], bool], fmt: Callable[[float], str],
            source: str, why_missing: str = "") -> Verdict:
    if not _ok(value):
        return Verdict(area, target, why_missing or "-", UNMEASURED, source)
    return Verdict(area, target, fmt(value), MET if ok(value) else NOT_MET, source)


def _compare_row(compare: dict | None, case: str, solver: str) -> dict | None:
    if not compare or compare.get("status") != "ok":
        return None
    return next((r for r in compare.get("rows", []) if r["case"] == case and r["solver"] == solver), None)


def _compare_path_cases(compare: dict | None) -> list[dict]:
    """compare-IK's casadi rows on the problems' paths, shaped as bench cases."""
    if not compare or compare.get("status") != "ok":
        return []
    out = []
    for r in compare.get("rows", []):
        if r.get("case") == "random" or r.get("solver") != "casadi":
            continue
        pos = r.get("max_position_error_m")
        out.append({"problem": r["case"], "solver": r["solver"], "status": "ok", "quality": {
            "ik_median_ms_per_waypoint": r.get("time_median_ms"), "collisions": r.get("collisions"),
            "joint_limit_violations": r.get("joint_limit_violations"),
            "configuration_flips": r.get("configuration_flips"),
            "flips_in_strokes": r.get("flips_in_strokes"),
            "ik_max_position_error_mm": None if pos is None else 1e3 * pos,
            "ik_max_axis_error_deg": r.get("max_axis_error_deg"), "success_rate": r.get("success_rate")}})
    return out


# ----------------------------------------------------------------------------- targets


def verdicts(bench: dict | None, scaling: dict | None, compare: dict | None, *, wall: dict | None = None
             ) -> list[Verdict]:
    """Every target of the issues, judged on the figures at hand."""
    out: list[Verdict] = []
    ms = lambda v: f"{1e3 * v:.0f} ms"
    deg = lambda v: f"{v:.2f} deg"
    pct = lambda v: f"{100 * v:.2f} %"
    sec = lambda v: f"{v:.2f} s"

    # time to result (issue 17): whole commands in fresh processes
    w: dict[str, Any] = wall or {}
    ok_wall = w.get("status") == "ok"
    rows: dict[str, dict[str, Any]] = {r["label"]: r for r in w.get("variants", [])} if ok_wall else {}
    src = "wall.json"
    why = w.get("error") or "not run (`paintopt bench --wall`)"

    def spread_of(r: dict[str, Any]) -> Callable[[float], str]:
        return lambda x: f"{sec(x)} median ({r['wall_s']['min']:.2f}-{r['wall_s']['max']:.2f})"

    def at_most(m: float) -> Callable[[float], bool]:
        return lambda x: x <= m

    for label, limit in (("all default outputs", 2.5), ("--no-paint --no-playback --no-plots", 1.5)):
        r = rows.get(label)
        out.append(_single("time to result", f"`paintopt solve default.yaml` ({label}) wall time <= {limit:g} s",
                           None if r is None else r["wall_s"]["median"], at_most(limit),
                           spread_of(r) if r is not None else sec, src, why))
    h = w.get("help_wall_s") if ok_wall else None
    out.append(_single("time to result", "`paintopt --help` <= 0.3 s", None if h is None else h["median"],
                       lambda x: x <= 0.3, sec, src, why))

    # perception (the scan does not depend on the solver: judge the casadi case, else any)
    sine = _cases(bench, problem="default", solver="casadi") or _cases(bench, problem="default")[:1]
    out.append(_judge("perception", "sine panel normal error median <= 2 deg", sine, "normal_error_median_deg",
                      lambda v: v <= 2.0, deg, any_status=True))
    out.append(_judge("perception", "sine panel normal error p95 <= 5 deg", sine, "normal_error_p95_deg",
                      lambda v: v <= 5.0, deg, any_status=True))
    s250 = (scaling or {}).get("scan_250k") or {}
    v = (s250.get("times_s") or {}).get("raw_to_normals", {}).get("median") if s250.get("status") == "ok" else None
    out.append(_single("perception", "raw scan of 250k rays -> normal-annotated cloud < 0.3 s", v,
                       lambda x: x < 0.3, lambda x: f"{1e3 * x:.0f} ms ({s250.get('rays')} rays, "
                       f"{s250.get('cloud_points')} points)", "scaling.json scan_250k",
                       s250.get("error") or ""))

    # IK on the random-pose set
    r = _compare_row(compare, "random", "casadi")
    n_random = (compare or {}).get("n_random")
    src = f"compare.json random set (n = {n_random})"
    out.append(_single("IK", "random-pose 10k set: casadi success >= 99.7 % at 1e-5 m",
                       None if r is None else r.get("success_rate"), lambda x: x >= 0.997 and (n_random or 0) >= 10_000,
                       lambda x: pct(x) + ("" if (n_random or 0) >= 10_000 else f" (only {n_random} poses)"), src,
                       (compare or {}).get("error") or ""))
    out.append(_single("IK", "random-pose 10k set: casadi mean <= 0.36 ms (failures included)",
                       None if r is None else r.get("time_mean_ms"), lambda x: x <= 0.36, lambda x: f"{x:.3f} ms", src))

    # issue 15: the single-pose API with the default settings, and the path IK, against the
    # closed form timed in the same run (compare-IK's branch rows)
    from paintopt.problem import IKSettings

    default_branches = IKSettings().branches
    label = "casadi+branches" if default_branches == "auto" else "casadi-numeric"
    r = _compare_row(compare, "random", label)
    how = f" (`{label}`: the default `ik.branches: {default_branches}`)"
    out.append(_single("IK", "single-pose API, default settings: random 10k set success >= 99.9 % at 1e-5 m / "
                       "1e-4 rad", None if r is None else r.get("success_rate"),
                       lambda x: x >= 0.999 and (n_random or 0) >= 10_000, lambda x: pct(x) + how, src))
    out.append(_single("IK", "single-pose API, default settings: mean <= 3x the closed form (same run)",
                       None if r is None else r.get("time_ratio_closed_form"), lambda x: x <= 3.0,
                       lambda x: f"{x:.2f}x ({r.get('time_mean_ms'):.3f} ms)" if r else f"{x:.2f}x", src))
    ratios = [(row["case"], row.get("time_ratio_closed_form")) for row in (compare or {}).get("rows", [])
              if row.get("solver") == "casadi+branches" and row.get("case") != "random"] \
        if (compare or {}).get("status") == "ok" else []
    ratios = [(c, v) for c, v in ratios if _ok(v)]
    worst = max(ratios, key=lambda cv: cv[1]) if ratios else None
    out.append(_single("IK", "path IK (branches, collision world) <= 2x the closed form per waypoint, every problem",
                       None if worst is None else worst[1], lambda x: x <= 2.0,
                       lambda x: f"worst {x:.1f}x ({worst[0]}), best {min(v for _, v in ratios):.1f}x"
                       if worst else f"{x:.1f}x", "compare.json problem paths"))

    # IK along the paint paths, collisions on: compare-IK's per-problem rows (IK alone, every
    # waypoint solved, allow_skip), else every problem's casadi pipeline run
    paths = _compare_path_cases(compare)
    src = "compare.json problem paths" if paths else "bench.json"
    paths = paths or _cases(bench, solver="casadi")
    out.append(_judge("IK", "paint paths: median <= 0.3 ms per waypoint", paths, "ik_median_ms_per_waypoint",
                      lambda v: v <= 0.3, lambda v: f"{v:.3f} ms", source=src))
    out.append(_judge("IK", "paint paths: zero collisions", paths, "collisions", lambda v: v == 0,
                      lambda v: f"{v:.0f} colliding", source=src))
    out.append(_judge("IK", "paint paths: zero limit violations", paths, "joint_limit_violations", lambda v: v == 0,
                      lambda v: f"{v:.0f} outside limits", source=src))
    out.append(_judge("IK", "paint paths: no configuration flips within a stroke", paths, "flips_in_strokes",
                      lambda v: v == 0, lambda v: f"{v:.0f} flips within strokes", source=src))
    out.append(_judge("IK", "paint paths: position error <= 0.1 mm", paths, "ik_max_position_error_mm",
                      lambda v: v <= 0.1, lambda v: f"{v:.4f} mm", source=src))
    out.append(_judge("IK", "paint paths: axis error <= 0.5 deg", paths, "ik_max_axis_error_deg",
                      lambda v: v <= 0.5, deg, source=src))
    if src.startswith("compare"):
        out.append(_judge("IK", "paint paths: every waypoint reached (success 100 %)", paths, "success_rate",
                          lambda v: v >= 1.0, pct, worst=min, source=src))

    # solve
    default = _cases(bench, problem="default", solver="casadi")
    out.append(_judge("solve", "default.yaml scan-to-validated-trajectory < 1.5 s (timings_s.total)", default,
                      "t:total", lambda v: v < 1.5, ms))
    fit = (scaling or {}).get("solve_fit_250_4000") or {}
    out.append(_single("solve", "linear growth with waypoints (250 -> 4,000): log-log slope <= 1.15",
                       # the sweep must reach 4,000 waypoints (250, 1,000, 4,000) to count
                       fit.get("slope"), lambda x: x <= 1.15 and (fit.get("n") or 0) >= 3,
                       lambda x: f"slope {x:.2f} over {fit.get('n')} solved sizes of 250-4,000",
                       "scaling.json"))

    # paint
    for prob, cov_min, cov_max in (("flat_panel", 0.995, 0.05), ("default", 0.99, 0.08), ("drum", 0.99, 0.08)):
        cs = _cases(bench, problem=prob, solver="casadi") or _cases(bench, problem=prob)[:1]
        label = {"default": "sine panel (default)", "flat_panel": "flat panel", "drum": "drum"}[prob]
        out.append(_judge("paint", f"{label} coverage >= {100 * cov_min:g} %", cs, "paint_coverage",
                          _at_least(cov_min), pct, worst=min))
        out.append(_judge("paint", f"{label} cov <= {100 * cov_max:g} %", cs, "paint_cov",
                          _at_most(cov_max), pct))
    out.append(_judge("paint", "paint simulation of the default problem < 1 s", default, "t:paint",
                      lambda v: v < 1.0, ms))

    # the real-part suite (issues 14 and 15)
    real = (bench or {}).get("real_cases") or []
    src = "bench.json real_cases"
    if real:
        done = [c for c in real if c.get("status") == "ok"]
        honest = [c for c in done if _result_status(c.get("quality") or {}) in ("ok", "partial")]
        value = f"{len(honest)} of {len(real)} ok or partial"
        bad = [c.get("problem") for c in real if c not in honest]
        out.append(Verdict("real parts", "every real part ends ok or partial, validated (none refused or failed)",
                           value + (f"; not: {', '.join(map(str, bad))}" if bad else ""),
                           MET if not bad else NOT_MET, src))
        cov = [(c, (c.get("quality") or {}).get("paint_coverage")) for c in honest]
        high = [c for c, v in cov if _ok(v) and v >= 0.95]
        best = max((v for _, v in cov if _ok(v)), default=None)
        need = min(5, len(real))
        out.append(Verdict("real parts", f">= {need} of {len(real)} paint >= 95 % of their faceable surface (issue 15)",
                           f"{len(high)} of {len(real)}" + (f" (best {pct(best)})" if best is not None else ""),
                           MET if len(high) >= need else NOT_MET, src))
    else:
        out.append(Verdict("real parts", "every real part ends ok or partial, validated", "-", UNMEASURED, src))

    # memory
    sweep = (scaling or {}).get("memory_largest_scan") or {}
    mem = (scaling or {}).get("memory_1m_default") or {}
    note = ""
    if sweep.get("peak_rss_mb") is not None:
        note = (f"; sweep without voxel filter: {sweep['peak_rss_mb']:.0f} MB at {sweep['rays']} rays"
                if sweep.get("voxel_size") is None else "")
    big = mem.get("rays") or 0
    out.append(_single("memory", "peak memory < 1.5 GB for a 1M-point scan",
                       mem.get("peak_rss_mb") if big >= 900_000 else None, lambda x: x < 1536,
                       lambda x: f"{x:.0f} MB ({big} rays, voxel {mem.get('voxel_size')} m, "
                                 f"whole worker process{note})",
                       "scaling.json scan_1m_default", "1M-ray scan not run"))
    return out


# ----------------------------------------------------------------------------- rendering


def _fmt(x: Any, spec: str) -> str:
    return "-" if not _ok(x) else format(x, spec)


def _machine_line(m: dict | None) -> str:
    if not m:
        return "unknown machine"
    load = m.get("load_avg_at_start")
    return (f"{m.get('cpu')}, {m.get('cores')} cores, {m.get('ram_gb')} GB RAM, Python {m.get('python')} "
            f"({m.get('platform')})" + (f"; load average at start {load}" if load else ""))


def _suite_md(bench: dict) -> list[str]:
    st = bench.get("settings", {})
    lines = [f"Median of {st.get('repeats')} runs after {st.get('warmup')} warm-up run(s) of `pipeline.run` "
             "(no files written), each case in a fresh process; times in ms, `total` with min-max; "
             "peak MB = the worker's peak resident set. A failed case shows `~` the time each stage ran "
             "before the failure (from the progress calls: `scan` includes normals, `ik` the collision world).", "",
             "| problem | solver | status | " + " | ".join(STAGES) + " | peak MB | reached | pos mm | axis deg | "
             "collisions | clearance mm | duration s | speed share | coverage | cov |",
             "|" + "---|" * (len(STAGES) + 13)]
    failures = []
    for c in bench.get("cases", []):
        q = c.get("quality") or {}
        reached = f"{q['reached']}/{q['waypoints']}" if "reached" in q else "-"
        if c.get("status") != "ok":
            part = c.get("partial_timings_s") or {}
            cells = [f"~{1e3 * part[k]:.0f}" if _ok(part.get(k)) else "" for k in STAGES]
            err = str(c.get("error", "")).replace("|", "/").replace("\n", " ")
            failures.append(f"- {c.get('problem')} / {c.get('solver')}: {err[:300]}")
            lines.append(f"| {c.get('problem')} | {c.get('solver')} | **failed** | " + " | ".join(cells)
                         + f" | {_fmt(c.get('peak_rss_mb'), '.0f')} | {reached} |" + " |" * 8)
            continue
        ts = c.get("timings_s", {})
        cells = [_fmt(1e3 * ts[k]["median"], ".0f") if _ok(ts.get(k, {}).get("median")) else "-" for k in STAGES]
        tot = ts.get("total", {})
        if _ok(tot.get("min")):
            cells[-1] += f" ({1e3 * tot['min']:.0f}-{1e3 * tot['max']:.0f})"
        lines.append(
            f"| {c['problem']} | {c['solver']} | {_result_status(q)} | "
            + " | ".join(cells)
            + f" | {_fmt(c.get('peak_rss_mb'), '.0f')} | {reached}"
            f" | {_fmt(q.get('ik_max_position_error_mm'), '.4f')} | {_fmt(q.get('ik_max_axis_error_deg'), '.2f')}"
            f" | {q.get('collisions', '-')} | {_fmt(q.get('min_clearance_mm'), '.1f')}"
            f" | {_fmt(q.get('duration_s'), '.1f')}"
            f" | {_fmt(q.get('tcp_speed_within_tolerance'), '.3f')} | {_fmt(q.get('paint_coverage'), '.4f')}"
            f" | {_fmt(q.get('paint_cov'), '.3f')} |"
        )
        if not q.get("validation_ok", True):
            failures.append(f"- {c['problem']} / {c['solver']} (validation): "
                            + "; ".join(q.get("validation_failures", []))[:300].replace("|", "/"))
    if failures:
        lines += ["", "Failed cases:", "", *failures]
    return lines


def _real_md(bench: dict) -> list[str]:
    cases = bench.get("real_cases") or []
    notes = bench.get("real_notes") or []
    if not cases:
        return ["Not run (`problems/real/` reads `../shared/data/`)." + (" " + " ".join(notes) if notes else "")]
    lines = ["`problems/real/`: public scans and meshes, default planner settings, one run each in a fresh "
             f"process ({cases[0].get('solver')}). coverage = share of the faceable surface painted (every point "
             "the spray could face); not in scan = share of it left unpainted where the scan saw nothing (no path "
             "can be laid there: the most coverage can reach is 1 minus it); footprint = share of the planned "
             "footprint; cov = std / mean of the film over the footprint; slowed = strokes the limits slowed "
             "below the paint speed, the flow turned down with them (slowest speed); left out = spans the timing "
             "could not hold even so (waypoints); skipped = waypoints the IK left out; tilt = waypoints placed with "
             "the gun tilted (largest tilt); side faces = faces rastered beside the top raster (`coverage.faces`), "
             "and those left out out of reach; solve s = `timings_s.total_with_paint`.", "",
             "| problem | status | coverage | not in scan | footprint | cov | reached | skipped | left out | "
             "slowed (slowest m/s) | tilt (max deg) | side faces (unreachable) | flips in strokes | collisions | "
             "axis deg | duration s | solve s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        q = c.get("quality") or {}
        if c.get("status") != "ok":
            err = str(c.get("error", "")).replace("|", "/").replace("\n", " ")
            lines.append(f"| {c.get('problem')} | **refused**: {err[:200]} |" + " |" * 15)
            continue
        tw = (c.get("timings_s") or {}).get("total_with_paint", {}).get("median")
        slowed = q.get("slowed_strokes")
        slow = "-" if slowed is None else (f"{slowed} ({_fmt(q.get('slowest_stroke_speed_m_s'), '.3f')})"
                                           if slowed else "0")
        lines.append(
            f"| {c['problem']} | {_result_status(q)} | {_fmt(q.get('paint_coverage'), '.3f')} | "
            f"{_fmt(q.get('paint_unpainted_not_in_scan'), '.3f')} | "
            f"{_fmt(q.get('paint_footprint_coverage'), '.3f')} | {_fmt(q.get('paint_cov'), '.3f')} | "
            f"{q.get('reached', '-')}/{q.get('waypoints', '-')} | "
            f"{q.get('skipped', '-')} | {q.get('spans_left_out', '-')} "
            f"({q.get('waypoints_left_out_by_timing', '-')}) | "
            f"{slow} | {q.get('tilted_waypoints', '-')} ({_fmt(q.get('max_tilt_deg'), '.0f')}) | "
            f"{q.get('side_faces_planned', '-')} ({q.get('side_faces_unreachable', '-')}) | "
            f"{q.get('flips_in_strokes', '-')} | {q.get('collisions', '-')} | "
            f"{_fmt(q.get('traj_max_axis_error_deg'), '.2f')} | {_fmt(q.get('duration_s'), '.1f')} | "
            f"{_fmt(tw, '.1f')} |"
        )
    if notes:
        lines += ["", *notes]
    return lines


def _scaling_md(scaling: dict) -> list[str]:
    lines = [f"Problem `{Path(scaling.get('problem_file', '')).name}`, solver {scaling.get('solver')}; "
             f"log-log slope of the median time against the size, over all sizes and over the upper half "
             f"(judged); above {scaling.get('superlinear_slope')} a stage is named super-linear.", "",
             "| sweep | sizes | stage | slope (all) | slope (upper half) | verdict |", "|---|---|---|---|---|---|"]
    for sweep, key, size in (("cloud", "cloud_fits", "rays"), ("waypoints", "waypoint_fits", "waypoints")):
        rows = [r for r in scaling.get(sweep if sweep == "cloud" else "waypoints", {}).get("rows", [])
                if r.get("status") == "ok"]
        sizes = sorted(r[size] for r in rows)
        span = f"{sizes[0]}-{sizes[-1]} {size}" if sizes else "-"
        for name, f in (scaling.get(key) or {}).items():
            verdict = ("**super-linear**" if f.get("superlinear")
                       else "-" if f.get("judged_slope") is None else "linear or better")
            lines.append(f"| {sweep} | {span} | {name} | {_fmt(f.get('slope'), '.2f')} | "
                         f"{_fmt(f.get('slope_upper'), '.2f')} | {verdict} |")
    sl = scaling.get("superlinear") or {}
    names = [f"{n} ({s})" for s in ("cloud", "waypoints") for n in sl.get(s, [])]
    lines += ["", "Super-linear stages: " + (", ".join(names) if names else "none") + "."]
    failed = [r for s in ("cloud", "waypoints") for r in scaling.get(s, {}).get("rows", []) if r.get("status") != "ok"]
    for r in failed:
        lines.append(f"Failed size {r.get('rays', r.get('target_waypoints'))}: {r.get('error')}")
    return lines


def _compare_md(compare: dict) -> list[str]:
    if compare.get("status") != "ok":
        return [f"compare-IK failed: {compare.get('error')}"]
    lines = [f"`paintopt.app.compare_ik`: random-pose set of {compare.get('n_random')} targets "
             f"(seed {compare.get('seed')}) and every problem's path; times per pose or waypoint.", "",
             "| case | solver | n | success | median ms | mean ms | p95 ms | max pos error m | max axis deg "
             "| limit viol. | collisions | flips in strokes / on transitions | x closed form |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in compare.get("rows", []):
        rate = r.get("success_rate")
        fin, ftr = r.get("flips_in_strokes"), r.get("flips_on_transitions")
        flips = None if fin is None else f"{fin} / {'-' if ftr is None else ftr}"
        lines.append(
            f"| {r['case']} | {r['solver']} | {r['n']} | {_fmt(None if rate is None else 100 * rate, '.2f')} % | "
            f"{_fmt(r.get('time_median_ms'), '.3f')} | {_fmt(r.get('time_mean_ms'), '.3f')} | "
            f"{_fmt(r.get('time_p95_ms'), '.3f')} | {_fmt(r.get('max_position_error_m'), '.1e')} | "
            f"{_fmt(r.get('max_axis_error_deg'), '.3f')} | {r.get('joint_limit_violations')} | {r.get('collisions')} | "
            f"{'-' if flips is None else flips} | {_fmt(r.get('time_ratio_closed_form'), '.2f')} |")
    return lines


def render_wall(wall: dict) -> str:
    """The time-to-result table (Markdown) from ``wall.json``."""
    if wall.get("status") != "ok":
        return f"Wall-time runs failed: {wall.get('error')}"
    imp, hlp = wall["import_wall_s"], wall["help_wall_s"]
    lines = [f"`paintopt solve {Path(wall.get('problem_file', '')).name}` in a fresh process, timed from outside: "
             f"median of {wall.get('repeats')} runs after {wall.get('warmup')} warm-up (min-max). planning = "
             "`timings_s.total` (scan to validated trajectory), paint = the paint simulation, profile = what runs "
             "after it (the film speed profile `timings_s.optimize`, the scan-truth metrics), outputs = every file "
             "written (report.json `timings_s.outputs`), untimed = the rest (interpreter start, imports, the "
             "summary). Reference in the same run: a process that only imports the libraries "
             f"(`preload()`): {imp['median']:.2f} s; `paintopt --help`: {hlp['median']:.2f} s.", "",
             "| command | wall s | planning s | paint s | profile s | outputs s | untimed s | wall / import-only |",
             "|---|---|---|---|---|---|---|---|"]
    for r in wall.get("variants", []):
        w = r["wall_s"]
        cmd = " ".join(["solve", Path(wall.get("problem_file", "")).name, *r["flags"]])
        lines.append(f"| `{cmd}` | **{w['median']:.2f}** "
                     f"({w['min']:.2f}-{w['max']:.2f}) | {r['planning_s']:.2f} | {r['paint_s']:.2f} | "
                     f"{r.get('after_paint_s', 0.0):.2f} | {r['outputs_s']:.2f} | {r['untimed_s']:.2f} | "
                     f"{_fmt(r.get('ratio_to_import'), '.1f')} |")
    by = (wall.get("variants") or [{}])[0].get("outputs_by_writer_s") or {}
    if by:
        lines += ["", "Output writers (all default outputs): "
                  + ", ".join(f"{k} {1e3 * v:.0f} ms" for k, v in sorted(by.items(), key=lambda kv: -kv[1])) + "."]
    return "\n".join(lines)


def render_batch(data: dict[str, Any]) -> str:
    """The batch-throughput table (Markdown) from ``batch.json`` of the bench."""
    if data.get("status") != "ok":
        return f"Batch throughput runs failed: {data.get('error')}"
    lines = [f"The problem suite ({data['rows'][0]['tasks']} problems, default outputs) as one batch, each way a whole "
             "command in a fresh process timed from outside. Overhead per task = (wall x workers - the tasks' own "
             "solve time) / tasks: process start, imports, scheduling and idle workers at the tail.", "",
             "| way | workers | wall s | tasks/min | speed-up vs solve x N | overhead per task s |",
             "|---|---|---|---|---|---|"]
    for r in data["rows"]:
        lines.append(f"| `{r['way']}` | {r['workers']} | {r['wall_s']:.1f} | {r['tasks_per_min']:.1f} | "
                     f"{r['speedup']:.2f}x | {r['overhead_per_task_s']:.2f} |")
    t = data.get("per_task") or {}
    if t:
        lines += ["", f"One task (median over the suite, local engine): {t['cpu_s']:.1f} CPU s, peak memory of a "
                  f"worker {t['peak_rss_mb']:.0f} MB (largest {t['max_peak_rss_mb']:.0f} MB), "
                  f"{t['input_bytes'] / 1e3:.0f} kB in (problem file, scan or mesh), "
                  f"{t['out_bytes'] / 1e6:.1f} MB out (the task's folder)."]
    return "\n".join(lines)


def _pct(x: Any) -> str:
    return _fmt(None if x is None else 100 * x, ".1f")


def render_paint(data: dict[str, Any]) -> str:
    """The paint table of ``paint.json`` (:mod:`paintopt.bench.paint`): every problem's film at the
    constant paint speed -> with the fitted speed profile, and the targets it is judged by."""
    tg = data.get("targets") or {}
    cov_t, cov_r, cover_t = tg.get("cov", 0.04), tg.get("cov_real", 0.06), tg.get("coverage", 0.99)
    lines = [f"Each problem solved once with `spray.optimize: speed_profile` (`paintopt bench --paint`), "
             f"before -> after the film-in-the-loop speed profile. cov = std / mean of the film over the planned "
             f"footprint; f = RMS deviation from the target over the faceable surface, area-weighted, edges "
             f"included, as a share of the target; coverage = share of the faceable surface with at least half "
             f"the target; paint = liquid paint used; TE = transfer efficiency; cycle = trajectory duration; "
             f"opt s = `timings_s.optimize`. Targets: cov <= {100 * cov_t:g} % (`problems/`), "
             f"<= {100 * cov_r:g} % (`problems/real/`), coverage >= {100 * cover_t:g} %.", "",
             "| problem | result | cov % | f % | coverage % | min-max um | paint ml | TE % | cycle s | profile | "
             "opt s | targets |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    misses = []
    for c in data.get("cases") or []:
        name = f"real/{c.get('problem')}" if c.get("real") else str(c.get("problem"))
        if c.get("status") != "ok":
            err = str(c.get("error", "")).replace("|", "/").replace("\n", " ")[:160]
            lines.append(f"| {name} | **refused**: {err} |" + " |" * 10)
            misses.append(f"{name}: refused")
            continue
        b, a = c.get("before") or {}, c.get("after") or {}

        def pair(key: str, f: Callable[[Any], str], b: dict = b, a: dict = a) -> str:
            return f"{f(b.get(key))} -> {f(a.get(key))}"

        film = f"{_fmt(b.get('min_um'), '.0f')}-{_fmt(b.get('max_um'), '.0f')} -> " \
               f"{_fmt(a.get('min_um'), '.0f')}-{_fmt(a.get('max_um'), '.0f')}"
        rng = c.get("speed_range_m_s")
        prof = str(c.get("optimize_status")) + (f" {rng[0]:.3f}-{rng[1]:.3f} m/s" if rng else "")
        limit = cov_r if c.get("real") else cov_t
        miss = []
        if not (_ok(a.get("cov")) and a["cov"] <= limit):
            miss.append(f"cov {_pct(a.get('cov'))} % > {100 * limit:g} %")
        if not (_ok(a.get("coverage")) and a["coverage"] >= cover_t):
            miss.append(f"coverage {_pct(a.get('coverage'))} % < {100 * cover_t:g} %")
        if miss:
            misses.append(f"{name}: " + ", ".join(miss))
        lines.append(
            f"| {name} | {c.get('result_status')} | {pair('cov', _pct)} | {pair('f', _pct)} | "
            f"{pair('coverage', _pct)} | {film} | {pair('paint_used_ml', lambda x: _fmt(x, '.1f'))} | "
            f"{pair('transfer_efficiency', _pct)} | {pair('cycle_time_s', lambda x: _fmt(x, '.1f'))} | {prof} | "
            f"{_fmt(c.get('optimize_s'), '.1f')} | {'met' if not miss else '**NOT met**'} |")
    lines += ["", f"Targets missed: {'; '.join(misses)}." if misses else "Every target met."]
    for note in data.get("notes") or []:
        lines.append(f"{note}")
    return "\n".join(lines)


def render(bench: dict | None, scaling: dict | None, compare: dict | None, *, wall: dict | None = None,
           batch: dict | None = None, paint: dict | None = None) -> str:
    """The Markdown performance section (without the markers)."""

    machine = next((d.get("machine") for d in (bench, wall, scaling, compare) if d and d.get("machine")), None)
    dates = sorted(str(d["created"]) for d in (bench, wall, scaling, compare) if d and d.get("created"))
    vs = verdicts(bench, scaling, compare, wall=wall)
    n_met = sum(v.status == MET for v in vs)
    n_not = sum(v.status == NOT_MET for v in vs)
    lines = ["## Performance", "",
             "Generated by `paintopt bench --readme` from `bench.json`, `scaling.json` and `compare.json`; "
             "do not edit by hand.", "",
             f"Machine: {_machine_line(machine)}.", f"Measured: {', '.join(dates) if dates else '-'}.", "",
             "### Time to result", "",
             render_wall(wall) if wall else "Not run (`paintopt bench --wall`).", "",
             "### Targets", "",
             f"{n_met} of {len(vs)} targets met, {n_not} not met, {len(vs) - n_met - n_not} not measured.", "",
             "| area | target | measured | verdict | from |", "|---|---|---|---|---|"]
    for v in vs:
        mark = {MET: "met", NOT_MET: "**NOT met**", UNMEASURED: "*not measured*"}[v.status]
        lines.append(f"| {v.area} | {v.target} | {v.value.replace('|', '/')} | {mark} | {v.source} |")
    lines += ["", "### Suite", ""]
    lines += _suite_md(bench) if bench else ["Not run (`paintopt bench`)."]
    lines += ["", "### Real parts", ""]
    lines += _real_md(bench) if bench else ["Not run (`paintopt bench`)."]
    lines += ["", "### Scaling", ""]
    if scaling:
        lines += _scaling_md(scaling)
        for key, what in (("memory_largest_scan", "largest scan of the sweep"),
                          ("memory_1m_default", "1M-ray scan with the problem's own settings")):
            mem = scaling.get(key)
            if mem:
                lines += ["", f"Peak memory of the {what} ({mem['rays']} rays, voxel {mem.get('voxel_size')} m): "
                          f"{_fmt(mem['peak_rss_mb'], '.0f')} MB (whole worker process, imports included)."]
    else:
        lines += ["Not run (`paintopt bench --scaling`)."]
    lines += ["", "### IK solvers", ""]
    lines += _compare_md(compare) if compare else ["Not run (`paintopt bench --compare`)."]
    lines += ["", "### Batch throughput", ""]
    lines += [render_batch(batch)] if batch else ["Not run (`paintopt bench --batch`)."]
    lines += ["", "### Paint", ""]
    lines += [render_paint(paint)] if paint else ["Not run (`paintopt bench --paint`)."]
    return "\n".join(lines).rstrip() + "\n"


def write_section(readme: Path | str, text: str) -> Path:
    """Replace what is between the bench markers in ``readme`` with ``text``.

    If the file has no markers, the section and its markers are appended at the end (the rest
    of the file is never changed).
    """
    readme = Path(readme)
    body = readme.read_text(encoding="utf-8") if readme.exists() else ""
    block = f"{START}\n{text.rstrip()}\n{END}"
    if START in body and END in body and body.index(START) < body.index(END):
        i, j = body.index(START), body.index(END) + len(END)
        body = body[:i] + block + body[j:]
    else:
        log.warning("%s: no %s ... %s markers; appending the section at the end", readme, START, END)
        body = body.rstrip("\n") + ("\n\n" if body else "") + block + "\n"
    readme.write_text(body, encoding="utf-8")
    return readme

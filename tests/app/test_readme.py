"""The generated README section: targets judged from the figures, and the marker-bounded write."""

from __future__ import annotations

from paintopt.app.readme import END, MET, NOT_MET, START, UNMEASURED, render, verdicts, write_section


def _case(problem, solver="casadi", status="ok", **quality):
    c = {"problem": problem, "solver": solver, "status": status, "quality": quality,
         "timings_s": {"total": {"median": quality.pop("total", 1.0), "min": 0.9, "max": 1.2},
                       "paint": {"median": quality.pop("paint", 0.5)}}}
    if status != "ok":
        c["error"] = "NoSolutionFound: 3 of 10 waypoints failed"
    return c


def _bench(*cases):
    return {"settings": {"repeats": 3, "warmup": 1}, "machine": {"cpu": "Test CPU", "cores": 2, "ram_gb": 8.0,
                                                                 "python": "3.11.7", "platform": "linux"},
            "created": "2026-01-01T00:00:00Z", "cases": list(cases)}


def _by_target(vs):
    return {v.target: v for v in vs}


def test_targets_met_and_not_met():
    good_ik = dict(ik_median_ms_per_waypoint=0.2, collisions=0, joint_limit_violations=0, flips_in_strokes=0,
                   ik_max_position_error_mm=0.01, ik_max_axis_error_deg=0.1)
    bench = _bench(
        _case("default", normal_error_median_deg=1.5, normal_error_p95_deg=6.0, paint_coverage=0.995,
              paint_cov=0.05, total=1.2, paint=0.4, **good_ik),
        _case("flat_panel", paint_coverage=0.99, paint_cov=0.03, **{**good_ik, "ik_median_ms_per_waypoint": 0.4}),
    )
    v = _by_target(verdicts(bench, None, None))
    assert v["sine panel normal error median <= 2 deg"].status == MET
    assert v["sine panel normal error p95 <= 5 deg"].status == NOT_MET
    assert v["default.yaml scan-to-validated-trajectory < 1.5 s (timings_s.total)"].status == MET
    # flat panel coverage 99.0 % is below its 99.5 % bar; its cov 3 % is within 5 %
    assert v["flat panel coverage >= 99.5 %"].status == NOT_MET
    assert v["flat panel cov <= 5 %"].status == MET
    # the along-path median is judged on the worst problem
    ik = v["paint paths: median <= 0.3 ms per waypoint"]
    assert ik.status == NOT_MET and "flat_panel/casadi" in ik.value and "0.400" in ik.value
    assert v["paint paths: zero collisions"].status == MET
    # nothing measured for these
    assert v["drum coverage >= 99 %"].status == UNMEASURED
    assert v["peak memory < 1.5 GB for a 1M-point scan"].status == UNMEASURED
    assert v["random-pose 10k set: casadi success >= 99.7 % at 1e-5 m"].status == UNMEASURED


def test_failed_case_is_not_met():
    bench = _bench(_case("default", ik_median_ms_per_waypoint=0.1), _case("drum", status="failed"))
    v = _by_target(verdicts(bench, None, None))
    assert v["paint paths: median <= 0.3 ms per waypoint"].status == NOT_MET
    assert "failed: drum/casadi" in v["paint paths: median <= 0.3 ms per waypoint"].value
    assert v["drum coverage >= 99 %"].status == NOT_MET


def test_compare_and_scaling_targets():
    compare = {"status": "ok", "n_random": 10000, "rows": [
        {"case": "random", "solver": "casadi", "success_rate": 0.998, "time_mean_ms": 0.5}]}
    scaling = {"scan_250k": {"status": "ok", "rays": 250000, "cloud_points": 20000,
                             "times_s": {"raw_to_normals": {"median": 0.25}}},
               "solve_fit_250_4000": {"slope": 1.3, "n": 5},
               "memory_largest_scan": {"rays": 1_000_000, "peak_rss_mb": 2100.0, "voxel_size": None},
               "memory_1m_default": {"rays": 999_808, "peak_rss_mb": 900.0, "voxel_size": 0.005}}
    v = _by_target(verdicts(None, scaling, compare))
    assert v["random-pose 10k set: casadi success >= 99.7 % at 1e-5 m"].status == MET
    assert v["random-pose 10k set: casadi mean <= 0.36 ms (failures included)"].status == NOT_MET
    assert v["raw scan of 250k rays -> normal-annotated cloud < 0.3 s"].status == MET
    assert v["linear growth with waypoints (250 -> 4,000): log-log slope <= 1.15"].status == NOT_MET
    mem = v["peak memory < 1.5 GB for a 1M-point scan"]
    assert mem.status == MET and "900 MB" in mem.value and "2100 MB" in mem.value
    # a 1000-pose set cannot meet the 10k-set target
    compare["n_random"] = 1000
    assert _by_target(verdicts(None, None, compare))[
        "random-pose 10k set: casadi success >= 99.7 % at 1e-5 m"].status == NOT_MET


def test_render_names_machine_and_counts():
    text = render(_bench(_case("default", normal_error_median_deg=1.0)), None, None)
    assert text.startswith("## Performance")
    assert "Test CPU, 2 cores, 8.0 GB RAM, Python 3.11.7" in text
    n = len(verdicts(None, None, None))
    assert f"3 of {n} targets met, 0 not met, {n - 3} not measured" in text  # median, total, paint
    assert "Not run (`paintopt bench --scaling`)" in text


def test_write_section_touches_only_the_markers(tmp_path):
    readme = tmp_path / "README.md"
    before, after = "# Title\n\nintro\n\n", "\n\n## Later\n\ntext\n"
    readme.write_text(before + f"{START}\nold\n{END}" + after)
    write_section(readme, "## Performance\n\nnew figures\n")
    assert readme.read_text() == before + f"{START}\n## Performance\n\nnew figures\n{END}" + after
    # no markers: appended, the rest untouched
    other = tmp_path / "OTHER.md"
    other.write_text("# Other\n")
    write_section(other, "x")
    assert other.read_text() == f"# Other\n\n{START}\nx\n{END}\n"


def test_perception_survives_a_later_failure():
    c = _case("default", status="failed", normal_error_median_deg=1.2, normal_error_p95_deg=4.0)
    v = _by_target(verdicts(_bench(c), None, None))
    assert v["sine panel normal error median <= 2 deg"].status == MET
    assert v["paint simulation of the default problem < 1 s"].status == NOT_MET  # the pipeline did fail


def test_path_targets_prefer_compare_rows():
    compare = {"status": "ok", "n_random": 0, "rows": [
        {"case": "default", "solver": "casadi", "success_rate": 1.0, "time_median_ms": 0.2, "collisions": 0,
         "joint_limit_violations": 0, "configuration_flips": 0, "flips_in_strokes": 0,
         "flips_on_transitions": 0, "max_position_error_m": 2e-6,
         "max_axis_error_deg": 0.01},
        {"case": "drum", "solver": "casadi", "success_rate": 0.9, "time_median_ms": 0.25, "collisions": 2,
         "joint_limit_violations": 0, "configuration_flips": 3, "flips_in_strokes": 1,
         "flips_on_transitions": 2, "max_position_error_m": 5e-6,
         "max_axis_error_deg": 0.3},
        {"case": "drum", "solver": "pinv-ref", "success_rate": 0.5, "time_median_ms": 9.0, "collisions": 9,
         "joint_limit_violations": 3, "configuration_flips": 7, "flips_in_strokes": 7,
         "flips_on_transitions": 0, "max_position_error_m": 1e-2,
         "max_axis_error_deg": 40.0}]}
    bench = _bench(_case("default", status="failed"))  # the pipeline failing does not hide the IK figures
    v = _by_target(verdicts(bench, None, compare))
    assert v["paint paths: median <= 0.3 ms per waypoint"].status == MET
    assert v["paint paths: zero limit violations"].status == MET  # pinv-ref's 3 do not count
    col = v["paint paths: zero collisions"]
    assert col.status == NOT_MET and "drum/casadi" in col.value and col.source.startswith("compare")
    assert v["paint paths: position error <= 0.1 mm"].value == "worst 0.0050 mm"
    assert v["paint paths: every waypoint reached (success 100 %)"].status == NOT_MET
    flips = v["paint paths: no configuration flips within a stroke"]
    assert flips.status == NOT_MET and "1 flips within strokes" in flips.value  # drum's 2 on transitions are allowed


def test_a_case_that_paints_too_little_shows_as_partial():
    from paintopt.app.readme import _result_status

    assert _result_status({"result_status": "partial", "validation_ok": True}) == "partial"
    assert _result_status({"result_status": "ok", "validation_ok": True}) == "ok"
    assert _result_status({"result_status": "failed_validation", "validation_ok": False}) == "**failed validation**"
    assert _result_status({}) == "ok"  # bench files written before the status was recorded


def test_real_parts_are_judged_and_tabled():
    """The real-part rows: a partial case counts as honest, a refused one does not; the coverage
    target counts the cases at >= 95 % of their faceable surface."""
    part = _case("real_teapot", result_status="partial", validation_ok=True, paint_coverage=0.6,
                 paint_unpainted_not_in_scan=0.15, paint_footprint_coverage=0.7, paint_cov=0.25, reached=90,
                 waypoints=100, skipped=10, spans_left_out=1,
                 waypoints_left_out_by_timing=8, slowed_strokes=2, slowest_stroke_speed_m_s=0.031, flips_in_strokes=0,
                 collisions=0, traj_max_axis_error_deg=0.1, duration_s=20.0, tilted_waypoints=3, max_tilt_deg=10.0,
                 side_faces_planned=2, side_faces_unreachable=1)
    full = _case("real_plate", result_status="ok", validation_ok=True, paint_coverage=0.97)
    refused = _case("real_beetle", status="failed")
    bench = {**_bench(), "real_cases": [part, full, refused]}
    v = {t.target: t for t in verdicts(bench, None, None) if t.area == "real parts"}
    honest = next(t for k, t in v.items() if k.startswith("every real part"))
    assert honest.status == NOT_MET and "2 of 3" in honest.value and "real_beetle" in honest.value
    cover = next(t for k, t in v.items() if "95 %" in k)
    assert cover.status == NOT_MET and cover.value.startswith("1 of 3") and "97.00 %" in cover.value
    text = render(bench, None, None)
    section = text.split("### Real parts", 1)[1].split("###", 1)[0]
    row = ("| real_teapot | partial | 0.600 | 0.150 | 0.700 | 0.250 | 90/100 | 10 | 1 (8) | 2 (0.031) | 3 (10) | "
           "2 (1) | 0 | 0 |")
    assert row in section
    assert "| real_beetle | **refused**" in section
    bench_ok = {**_bench(), "real_cases": [full]}
    v = {t.target: t for t in verdicts(bench_ok, None, None) if t.area == "real parts"}
    assert all(t.status == MET for t in v.values())
    assert any(t.area == "real parts" and t.status == UNMEASURED for t in verdicts(_bench(), None, None))


def test_a_real_part_whose_data_is_absent_is_noted_not_run(tmp_path):
    from pathlib import Path

    from paintopt.bench.run import BenchRequest, _real_suite

    real = tmp_path / "real"
    real.mkdir()
    (real / "gone.yaml").write_text("name: gone\nscene:\n  part: {kind: mesh, file: no_such_mesh.obj}\n")
    cases, notes = _real_suite(BenchRequest(problems=Path("problems"), out=tmp_path / "b", real=real), print)
    assert cases == [] and len(notes) == 1 and notes[0].startswith("gone.yaml not run: ") and "no_such_mesh" in notes[0]


def test_wall_times_lead_the_section_and_are_judged():
    wall = {"status": "ok", "problem_file": "problems/default.yaml", "repeats": 3, "warmup": 1,
            "import_wall_s": {"median": 2.0, "min": 1.9, "max": 2.1, "n": 3},
            "help_wall_s": {"median": 0.12, "min": 0.1, "max": 0.2, "n": 3},
            "variants": [
                {"label": "all default outputs", "flags": [], "wall_s": {"median": 6.0, "min": 5.5, "max": 7.0, "n": 3},
                 "planning_s": 0.9, "paint_s": 0.4, "after_paint_s": 0.6, "outputs_s": 2.5, "untimed_s": 1.6,
                 "ratio_to_import": 3.0,
                 "outputs_by_writer_s": {"plots": 2.0, "playback": 0.5}},
                {"label": "--no-paint --no-playback --no-plots", "flags": ["--no-paint", "--no-playback", "--no-plots"],
                 "wall_s": {"median": 1.4, "min": 1.3, "max": 1.6, "n": 3}, "planning_s": 0.9, "paint_s": 0.0,
                 "outputs_s": 0.1, "untimed_s": 0.4, "ratio_to_import": 0.7, "outputs_by_writer_s": {}}]}
    v = {t.target: t for t in verdicts(None, None, None, wall=wall) if t.area == "time to result"}
    assert [t.status for t in v.values()] == [NOT_MET, MET, MET]
    text = render(None, None, None, wall=wall)
    assert text.index("### Time to result") < text.index("### Targets")
    assert "| `solve default.yaml` | **6.00** (5.50-7.00) | 0.90 | 0.40 | 0.60 | 2.50 | 1.60 | 3.0 |" in text
    assert "plots 2000 ms, playback 500 ms" in text
    failed = {t.target: t for t in verdicts(None, None, None, wall={"status": "failed", "error": "boom"})
              if t.area == "time to result"}
    assert all(t.status == UNMEASURED and t.value == "boom" for t in failed.values())


def _paint_case(problem, before, after, real=False, status="ok"):
    row = lambda cov, cover: {"cov": cov, "f": cov + 0.01, "coverage": cover, "min_um": 40.0, "max_um": 60.0,  # noqa: E731
                              "paint_used_ml": 10.0, "transfer_efficiency": 0.8, "cycle_time_s": 20.0}
    c = {"problem": problem, "status": status, "real": real, "result_status": "ok", "optimize_status": "optimized",
         "speed_range_m_s": [0.18, 0.22], "optimize_s": 1.0, "before": row(*before), "after": row(*after)}
    if status != "ok":
        c["error"] = "TimingError: too fast"
    return c


def test_paint_table_judges_each_problem_after_the_profile():
    from paintopt.app.readme import render_paint

    data = {"targets": {"cov": 0.04, "cov_real": 0.06, "coverage": 0.99}, "cases": [
        _paint_case("flat_panel", (0.035, 1.0), (0.027, 1.0)),
        _paint_case("hood", (0.075, 1.0), (0.045, 1.0)),          # cov above 4 % after
        _paint_case("teapot", (0.07, 0.995), (0.055, 0.995), real=True),  # within the real parts' 6 %
        _paint_case("beetle", (0.5, 0.6), (0.4, 0.62), real=True),
        _paint_case("drum", (0.03, 1.0), (0.03, 1.0), status="failed"),
    ]}
    text = render_paint(data)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    assert rows["flat_panel"].endswith("| met |") and "3.5 -> 2.7" in rows["flat_panel"]
    assert "**NOT met**" in rows["hood"]
    assert rows["real/teapot"].endswith("| met |")
    assert "**NOT met**" in rows["real/beetle"] and "refused" in rows["drum"]
    assert "hood: cov 4.5 % > 4 %" in text and "real/beetle: cov 40.0 % > 6 %, coverage 62.0 % < 99 %" in text
    assert "### Paint" in render(None, None, None, paint=data)
    assert "Not run (`paintopt bench --paint`)" in render(None, None, None)


def test_closed_form_ratio_targets_read_the_default_branch_rows():
    """The single-pose targets judge the row of the default ``ik.branches`` (auto: casadi+branches),
    the path target the worst problem's ratio; the numeric row does not count."""
    from paintopt.problem import IKSettings

    assert IKSettings().branches == "auto"
    compare = {"status": "ok", "n_random": 10000, "rows": [
        {"case": "random", "solver": "casadi-numeric", "success_rate": 0.97, "time_ratio_closed_form": 28.0,
         "time_mean_ms": 0.8},
        {"case": "random", "solver": "casadi+branches", "success_rate": 0.9995, "time_ratio_closed_form": 2.3,
         "time_mean_ms": 0.07},
        {"case": "default", "solver": "casadi+branches", "time_ratio_closed_form": 1.8},
        {"case": "drum", "solver": "casadi+branches", "time_ratio_closed_form": 6.5},
        {"case": "drum", "solver": "casadi-numeric", "time_ratio_closed_form": 1.0}]}
    v = _by_target(verdicts(None, None, compare))
    single = v["single-pose API, default settings: random 10k set success >= 99.9 % at 1e-5 m / 1e-4 rad"]
    assert single.status == MET and "casadi+branches" in single.value
    assert v["single-pose API, default settings: mean <= 3x the closed form (same run)"].status == MET
    path = v["path IK (branches, collision world) <= 2x the closed form per waypoint, every problem"]
    assert path.status == NOT_MET and path.value.startswith("worst 6.5x (drum)") and "best 1.8x" in path.value
    compare["rows"][1]["success_rate"] = 0.998
    compare["rows"][2:4] = [{"case": "default", "solver": "casadi+branches", "time_ratio_closed_form": 1.9}]
    v = _by_target(verdicts(None, None, compare))
    assert v["single-pose API, default settings: random 10k set success >= 99.9 % at 1e-5 m / 1e-4 rad"
             ].status == NOT_MET
    assert v["path IK (branches, collision world) <= 2x the closed form per waypoint, every problem"].status == MET

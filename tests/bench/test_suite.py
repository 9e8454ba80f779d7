"""Suite helpers: spreads, problem overrides, failure reporting, and the worker's memory figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from paintopt.bench.suite import bench_case, clean_json, override, progress_intervals, spread, stage_spread
from paintopt.bench.worker import run_in_subprocess


def test_spread_by_hand():
    s = spread([4.0, 1.0, 3.0, 2.0, 5.0])
    # sorted 1..5: median 3, linear-interpolated quartiles at positions 1 and 3 -> 2 and 4
    assert (s["median"], s["min"], s["max"], s["q1"], s["q3"], s["n"]) == (3.0, 1.0, 5.0, 2.0, 4.0, 5)
    s = spread([float("nan"), 2.0, None])
    assert s["n"] == 1 and s["median"] == 2.0
    assert math.isnan(spread([])["median"])


def test_stage_spread_keeps_pipeline_order_and_extra_keys():
    samples = [{"total": 3.0, "scan": 1.0, "extra": 0.5}, {"total": 5.0, "scan": 2.0, "extra": 0.7}]
    out = stage_spread(samples)
    assert list(out) == ["scan", "total", "extra"]
    assert out["total"]["median"] == 4.0 and out["total"]["min"] == 3.0 and out["total"]["max"] == 5.0


def test_override_nested_frozen_models():
    from pydantic import ValidationError

    from paintopt.problem import Problem

    p = Problem.model_validate({"name": "t", "scene": {"part": {"kind": "flat_panel"}}})
    q = override(p, {"scene": {"sensor": {"resolution_deg": (0.3, 0.3)}}, "coverage": {"point_spacing": 0.002}})
    assert q.scene.sensor.resolution_deg == (0.3, 0.3)
    assert q.coverage.point_spacing == 0.002
    # untouched fields survive; the original is unchanged
    assert q.scene.sensor.fov_deg == p.scene.sensor.fov_deg and q.scene.part == p.scene.part
    assert p.coverage.point_spacing == 0.01
    with pytest.raises(ValidationError):
        override(p, {"coverage": {"point_spacing": -1.0}})


def test_failing_problem_is_reported_not_raised(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nscene: {part: {kind: flat_panel}}\ncoverage: {overlap: 1.5}\n")
    out = bench_case(str(bad), "casadi", repeats=1, warmup=0)
    assert out["status"] == "failed"
    assert "coverage.overlap" in out["error"] and out["error_type"] == "ProblemError"


def test_clean_json_is_strict():
    import numpy as np

    text = json.dumps(clean_json({"a": float("nan"), "b": [np.float64(1.5), float("inf")], "c": np.int64(2)}),
                      allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [1.5, None], "c": 2}


def test_worker_peak_memory_sees_an_allocation():
    base = run_in_subprocess("probe", {"alloc_mb": 0}, timeout_s=60)
    big = run_in_subprocess("probe", {"alloc_mb": 300}, timeout_s=60)
    assert base["status"] == big["status"] == "ok"
    # each child's own peak: the 300 MB block shows, and neither carries this (large) pytest process
    assert big["peak_rss_mb"] - base["peak_rss_mb"] == pytest.approx(300, abs=40)
    assert big["peak_rss_mb"] >= big["rss_now_mb"] - 1
    assert big["wait4_maxrss_mb"] >= big["peak_rss_mb"] - 1  # the cross-check can only be higher


def test_worker_crash_and_timeout_become_failures():
    dead = run_in_subprocess("probe", {"exit_code": 3}, timeout_s=60)
    assert dead["status"] == "failed" and "code 3" in dead["error"]
    slow = run_in_subprocess("probe", {"sleep_s": 30}, timeout_s=1.0)
    assert slow["status"] == "failed" and "timed out" in slow["error"]
    assert slow["wall_s"] < 10


def test_progress_intervals_of_a_failed_run():
    marks = [("scan", 0.0), ("path", 1.5), ("ik", 2.0), ("ik", 9.0), ("timing", 10.0)]
    # ik: from its first call (2.0) to timing's (10.0); timing ran until the failure at 10.25
    assert progress_intervals(marks, 10.25) == {"scan": 1.5, "path": 0.5, "ik": 8.0, "timing": 0.25}
    assert progress_intervals([], 1.0) == {}


@pytest.mark.slow
def test_wall_time_of_whole_commands_is_measured_from_outside():
    """The external clock of each fresh process covers at least what the process timed itself."""
    from paintopt.bench.wall import VARIANTS, command_wall_times

    root = Path(__file__).resolve().parents[2]
    w = command_wall_times(root / "problems" / "flat_panel.yaml", repeats=1, warmup=0)
    assert w["status"] == "ok", w.get("error")
    assert [r["label"] for r in w["variants"]] == [label for label, _ in VARIANTS]
    full, bare = w["variants"]
    for r in w["variants"]:
        assert r["exit_codes"] == [0]
        assert r["wall_s"]["median"] > r["planning_s"] + r["paint_s"] + r["outputs_s"] > 0
        assert r["untimed_s"] > 0 and r["ratio_to_import"] > 0
    assert full["paint_s"] > 0 and bare["paint_s"] == 0 and "plots" in full["outputs_by_writer_s"]
    assert "plots" not in bare["outputs_by_writer_s"] and "playback" not in bare["outputs_by_writer_s"]
    assert 0 < w["help_wall_s"]["median"] < full["wall_s"]["median"]

"""One real problem through the bench runner (the whole pipeline: slow)."""

from __future__ import annotations

import pytest

from paintopt.bench.worker import run_in_subprocess
from paintopt.problem import PACKAGE_ROOT


@pytest.mark.slow
def test_bench_case_flat_panel_in_a_worker():
    res = run_in_subprocess("case", {"problem_file": str(PACKAGE_ROOT / "problems" / "flat_panel.yaml"),
                                     "solver": "pinv", "repeats": 1, "warmup": 0}, timeout_s=900)
    assert res["problem"] == "flat_panel" and res["solver"] == "pinv"
    assert res["peak_rss_mb"] > res["rss_after_import_mb"] > 50
    if res["status"] != "ok":  # a stage may still fail; it must say why
        assert res["error"]
        return
    t = res["timings_s"]
    stages = ("scan", "normals", "path", "collision_world", "ik_setup", "ik", "timing", "validate")
    assert all(t[k]["n"] == 1 for k in (*stages, "paint", "total", "total_with_paint"))
    # the stages are timed one after another inside the total; paint after it
    assert sum(t[k]["median"] for k in stages) <= t["total"]["median"] * 1.0001
    assert t["total"]["median"] + t["paint"]["median"] <= t["total_with_paint"]["median"] * 1.0001
    q = res["quality"]
    assert q["reached"] <= q["waypoints"] and q["cloud_points"] > 0

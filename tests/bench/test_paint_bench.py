"""``paintopt bench --paint``: one problem through the paint-table worker (a whole solve: slow)."""

from __future__ import annotations

import pytest

from paintopt.bench.worker import run_in_subprocess
from paintopt.problem import PACKAGE_ROOT

KEYS = ("cov", "f", "coverage", "min_um", "max_um", "paint_used_ml", "transfer_efficiency", "cycle_time_s")


@pytest.mark.slow
def test_paint_case_box_before_and_after():
    res = run_in_subprocess("paint", {"problem_file": str(PACKAGE_ROOT / "problems" / "box.yaml")}, timeout_s=900)
    assert res["status"] == "ok", res.get("error")
    assert res["problem"] == "box" and res["valid"] is True
    b, a = res["before"], res["after"]
    assert all(k in b and k in a for k in KEYS)
    assert 0 < b["min_um"] <= b["max_um"] and 0 < a["min_um"] <= a["max_um"]
    assert 0 < a["transfer_efficiency"] <= 1 and a["paint_used_ml"] > 0
    if res["optimize_status"] == "optimized":  # kept only when it lowered f with the coverage kept
        assert a["f"] < b["f"] and a["coverage"] >= b["coverage"] - 1e-3
        lo, hi = res["speed_range_m_s"]
        assert 0 < lo <= hi
    else:
        assert a == b and res["optimize_reason"]
    assert res["optimize_s"] > 0

"""``paintopt batch --engine ray`` on a real local Ray instance (2 CPUs): the whole problem suite,
a bad problem and a task that overruns the timeout; every suite result equals a serial
``paintopt solve``. Ray's start-up (about 3-5 s here) is paid once, in this module."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from paintopt.batch.summary import pareto_front
from tests.batch.conftest import PROBLEMS, ROOT, same_result, solve_cli

pytestmark = pytest.mark.slow
ray = pytest.importorskip("ray", reason="ray is not installed (it is a dependency: pip install -e .)")

SUITE = sorted(PROBLEMS.glob("*.yaml"))


def test_ray_batch_of_the_suite(tmp_path, slow_and_bad):
    slow, bad = slow_and_bad
    out = tmp_path / "batch"
    res = subprocess.run(
        [sys.executable, "-m", "paintopt.cli", "batch", str(PROBLEMS), str(bad), str(slow), "--engine", "ray",
         "--workers", "2", "--timeout", "60", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=1200)
    assert res.returncode == 1, res.stderr  # two tasks failed
    data = json.loads((out / "batch.json").read_text())
    rows = {r["name"]: r for r in data["tasks"]}
    assert list(rows) == [p.stem for p in SUITE] + ["bad", "slow"]
    assert rows["bad"]["status"] == "error" and "scene.part.size" in rows["bad"]["error"]
    assert rows["slow"]["status"] == "timeout" and "ray task cancelled" in rows["slow"]["error"]
    assert not (out / "slow").exists()
    assert data["engine"].startswith("ray (local instance)")
    index = (out / "index.html").read_text()
    for p in SUITE:
        assert rows[p.stem]["status"] in ("ok", "partial"), rows[p.stem]
        assert f'href="{p.stem}/playback.html"' in index
        solo = tmp_path / "solo" / p.stem
        assert solve_cli(p, solo).returncode in (0, 3)
        same_result(out / p.stem, solo)


def test_ray_sweep_applies_each_value_and_marks_the_front(tmp_path):
    out = tmp_path / "sweep"
    res = subprocess.run(
        [sys.executable, "-m", "paintopt.cli", "sweep", str(PROBLEMS / "flat_panel.yaml"),
         "--set", "spray.paint_speed=0.15,0.25", "--set", "spray.optimize=off",  # the profile fits both to the film
         "--engine", "ray", "--workers", "2", "--no-plots", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=1200)
    assert res.returncode in (0, 3), res.stderr
    data = json.loads((out / "batch.json").read_text())
    assert data["sweep_keys"] == ["spray.paint_speed", "spray.optimize"]
    rows = data["tasks"]
    assert [r["name"] for r in rows] == ["flat_panel__paint_speed=0.15__optimize=off",
                                         "flat_panel__paint_speed=0.25__optimize=off"]
    for r, speed in zip(rows, (0.15, 0.25), strict=True):
        assert r["spray.paint_speed"] == speed and r["status"] in ("ok", "partial")
        # the task solved its own problem: the folder's problem.yaml holds the swept value
        solved = yaml.safe_load((out / r["name"] / "problem.yaml").read_text())
        assert solved["spray"]["paint_speed"] == speed
    # the same strokes at a higher speed take less time (independent of the front's code)
    assert rows[1]["cycle_time_s"] < rows[0]["cycle_time_s"]
    assert [r["pareto"] for r in rows] == pareto_front(rows)
    assert rows[1]["pareto"]  # the fastest is never dominated on cycle time
    assert (out / "sweep.png").stat().st_size > 10_000

"""``paintopt batch --engine ray`` on a real local Ray instance (2 CPUs): the whole problem suite,
a bad problem and a task that overruns the timeout; every suite result equals a serial
``paintopt solve``. Ray's start-up (about 3-5 s here) is paid once, in this module."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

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

"""The batch around its tasks: Pareto front, reuse, summary files, folder rules (no solves: the
tasks here are bad problems, which fail in milliseconds)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from paintopt.batch.engines import LocalEngine, SerialEngine, make_engine
from paintopt.batch.summary import pareto_front, run_batch
from paintopt.batch.tasks import BatchError, Task
from paintopt.exceptions import OutputDirError


def _brute_front(points: np.ndarray) -> list[bool]:
    """Independent check: i is on the front if no j is <= everywhere and < somewhere (minimise all)."""
    out = []
    for i in range(len(points)):
        dominated = False
        for j in range(len(points)):
            if j != i and all(points[j] <= points[i]) and any(points[j] < points[i]):
                dominated = True
        out.append(not dominated)
    return out


def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(3)
    pts = rng.integers(0, 6, size=(60, 3)).astype(float)  # ties on purpose
    rows = [{"status": "ok", "cycle_time_s": a, "cov": b, "coverage": -c} for a, b, c in pts]
    assert pareto_front(rows) == _brute_front(pts)


def test_pareto_front_skips_unsolved_and_missing():
    rows = [{"status": "ok", "cycle_time_s": 10.0, "cov": 0.1, "coverage": 1.0},
            {"status": "error", "cycle_time_s": 1.0, "cov": 0.0, "coverage": 1.0},
            {"status": "ok", "cycle_time_s": 5.0, "cov": None, "coverage": 1.0},
            {"status": "partial", "cycle_time_s": 12.0, "cov": 0.05, "coverage": 0.9}]
    assert pareto_front(rows) == [True, False, False, True]


def _bad_tasks(tmp_path, n=3):
    tasks = []
    for i in range(n):
        f = tmp_path / f"p{i}.yaml"
        f.write_text(f"name: p{i}\nscene: {{part: {{kind: nonsense{i}}}}}\n")
        tasks.append(Task(name=f"p{i}", problem=f, out=tmp_path / "batch" / f"p{i}"))
    return tasks


@pytest.mark.parametrize("engine", [SerialEngine(), LocalEngine(workers=2, timeout_s=120)], ids=["serial", "local"])
def test_every_failing_task_gets_its_row(tmp_path, engine):
    tasks = _bad_tasks(tmp_path)
    res = run_batch(tasks, engine, tmp_path / "batch", progress=False)
    assert [r["name"] for r in res.rows] == ["p0", "p1", "p2"]
    for i, r in enumerate(res.rows):
        assert r["status"] == "error"
        assert f"nonsense{i}" in r["error"] and str(tasks[i].problem) in r["error"]
    with open(tmp_path / "batch" / "batch.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["status"] for t in table] == ["error"] * 3
    data = json.loads((tmp_path / "batch" / "batch.json").read_text())
    assert data["state"] == "done" and data["counts"] == {"error": 3}
    assert "p1" in (tmp_path / "batch" / "index.html").read_text()
    assert not any((tmp_path / "batch" / t.name).exists() for t in tasks)  # no half-written task folder


def test_never_writes_into_a_foreign_folder(tmp_path):
    mine = tmp_path / "batch"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match="did not write"):
        run_batch(_bad_tasks(tmp_path), SerialEngine(), mine, progress=False)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_engine_choices():
    assert make_engine("local", workers=3).workers == 3
    with pytest.raises(BatchError, match="--address is for --engine ray"):
        make_engine("local", address="auto")
    with pytest.raises(BatchError, match="unknown"):
        make_engine("cluster")

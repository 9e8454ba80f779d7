"""``scene.part.pose: auto`` and ``paintopt place``: validation, one-line refusals, the command's
files, and (slow) the advisor's predicted share against a full solve of the pose it picks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from paintopt.exceptions import ProblemError
from paintopt.problem import AutoPose, Pose, load_problem

ROOT = Path(__file__).resolve().parents[2]
SCAN = ROOT / "problems" / "scans" / "sine_panel_frame.npy"


def _write(tmp_path: Path, part: dict, **extra) -> Path:
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump({"name": "t", "scene": {"part": part}, **extra}), encoding="utf-8")
    return p


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "paintopt.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_auto_pose_forms(tmp_path):
    p = load_problem(_write(tmp_path, {"kind": "flat_panel", "pose": "auto"}))
    assert isinstance(p.scene.part.pose, AutoPose) and p.scene.part.pose.rpy == (0.0, 0.0, 0.0)
    p = load_problem(_write(tmp_path, {"kind": "mesh", "file": str(ROOT / "problems/parts/bracket.stl"),
                                       "pose": {"auto": True, "rpy": [90, 0, 0]}}))
    assert p.scene.part.pose.rpy == (90.0, 0.0, 0.0)
    start = p.scene.part.pose.start(p.scene.table)
    assert isinstance(start, Pose) and start.xyz == (0.4, 0.0, 0.3)
    p = load_problem(_write(tmp_path, {"kind": "flat_panel", "pose": {"xyz": [0.4, 0.0, 0.3]}}))
    assert isinstance(p.scene.part.pose, Pose)


@pytest.mark.parametrize(("pose", "extra", "expected"), [
    ("automatic", {}, "scene.part.pose: must be a pose mapping {xyz, rpy} or 'auto', got 'automatic'"),
    ({"auto": False}, {}, "scene.part.pose.auto: must be true"),
    ({"auto": True, "rpy": [0, 0, float("nan")]}, {}, "scene.part.pose.rpy[2]: must be a finite number, got nan"),
    ({"auto": True, "xyz": [0, 0, 0]}, {}, "scene.part.pose.xyz: unknown key"),
    ("auto", {"scan": {"source": "file", "file": str(SCAN)}}, "scene.part.pose: auto needs scan.source: simulated"),
])
def test_bad_auto_pose_is_one_line(tmp_path, pose, extra, expected):
    path = _write(tmp_path, {"kind": "flat_panel", "pose": pose}, **extra)
    with pytest.raises(ProblemError) as exc:
        load_problem(path)
    assert expected in str(exc.value) and "\n" not in str(exc.value)


def test_a_command_that_needs_a_pose_refuses_auto_in_one_line(tmp_path):
    path = _write(tmp_path, {"kind": "flat_panel", "pose": "auto"})
    res = _cli("scan", str(path), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "scene.part.pose: auto" in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_place_command_writes_its_files_and_refuses_bad_input(tmp_path):
    path = _write(tmp_path, {"kind": "flat_panel", "size": [0.3, 0.2], "pose": {"xyz": [0.8, 0.3, 0.3]}})
    out = tmp_path / "out"
    res = _cli("place", str(path), "--out", str(out), "--top", "2", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "place.json").read_text())
    assert len(doc["best"]) == 2 and doc["best"][0]["reached_share"] >= doc["current"]["reached_share"]
    snippet = yaml.safe_load((out / "place.yaml").read_text())
    assert snippet["scene"]["part"]["pose"]["xyz"][:2] == [doc["best"][0]["x"], doc["best"][0]["y"]]
    assert (out / "place.png").stat().st_size > 10_000
    assert "best 1" in res.stdout
    bad = _cli("place", str(path), "--out", str(tmp_path / "o2"), "--top", "0", cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--top" in bad.stderr
    assert not (tmp_path / "o2").exists()


@pytest.mark.slow
def test_predicted_share_agrees_with_a_full_solve(tmp_path):
    """A panel in the table's far corner, mostly out of reach: the advisor's pick reaches far more,
    and its predicted coverage is within 10 points of what a full solve of that pose paints."""
    from paintopt import pipeline
    from paintopt.place import place, placed_problem
    from paintopt.problem import parse_problem

    data = {"name": "far", "scene": {
        "table": {"center": [0.4, 0.0], "size": [2.0, 1.6]},
        "part": {"kind": "flat_panel", "size": [0.8, 0.4], "thickness": 0.02, "pose": {"xyz": [0.85, 0.55, 0.3]}},
        # above the table, seeing all of it: the panel wherever it is placed
        "sensor": {"position": [0.6, -0.25, 1.9], "look_at": [0.6, 0.2, 0.3], "fov_deg": [110, 100]}}}
    problem = parse_problem(data, base_dir=tmp_path)
    res = place(problem, top=1)
    best, cur = res.best[0], res.current
    assert cur.predicted_coverage < 0.4 and best.predicted_coverage > 0.9
    solved = pipeline.run(placed_problem(problem, best))
    assert solved.paint is not None
    assert abs(solved.paint.coverage - best.predicted_coverage) <= 0.10, (best.to_dict(), solved.paint.coverage)


@pytest.mark.slow
def test_a_solve_with_pose_auto_reports_the_chosen_pose(tmp_path):
    p = tmp_path / "auto.yaml"
    p.write_text(yaml.safe_dump({"name": "auto", "scene": {
        "part": {"kind": "flat_panel", "size": [0.4, 0.3], "pose": "auto"},
        "sensor": {"position": [0.4, -0.7, 1.2], "look_at": [0.4, 0.0, 0.32], "fov_deg": [80, 60]}}}))
    out = tmp_path / "out"
    res = _cli("solve", str(p), "--out", str(out), "--no-playback", "--no-plots", cwd=tmp_path)
    assert res.returncode in (0, 3), res.stderr
    report = json.loads((out / "report.json").read_text())
    chosen = report["placement"]["chosen"]
    assert report["placement"]["pose"] == "auto" and "place" in report["timings_s"]
    # the part was scanned where the advisor put it (a 0.4 x 0.3 panel: its cloud's centre is the pose's x, y)
    kept = [c for c in report["scan"]["clusters"] if c["kept"]]
    assert len(kept) == 1 and abs(kept[0]["centroid"][0] - chosen["x"]) < 0.02
    assert abs(kept[0]["centroid"][1] - chosen["y"]) < 0.02
    assert abs(report["paint"]["coverage"] - chosen["predicted_coverage"]) <= 0.10


def test_pose_auto_tries_the_next_pose_when_one_fails_to_plan(tmp_path, monkeypatch):
    from paintopt import pipeline
    from paintopt.exceptions import CoverageError

    problem = load_problem(_write(tmp_path, {"kind": "flat_panel", "size": [0.3, 0.2], "pose": "auto"}))
    poses: list[tuple[float, ...]] = []

    def failing_run(placed, **kwargs):
        assert isinstance(placed.scene.part.pose, Pose)  # never recursing into auto
        poses.append(tuple(placed.scene.part.pose.xyz) + (placed.scene.part.pose.rpy[2],))
        raise CoverageError(f"refused pose {len(poses)}")

    monkeypatch.setattr(pipeline, "run", failing_run)
    with pytest.raises(CoverageError, match="refused pose 3"):
        pipeline.run_auto_pose(problem)
    assert len(poses) == pipeline.AUTO_POSE_TRIES and len(set(poses)) == len(poses)

    def bad_input(placed, **kwargs):
        poses.append(())
        raise ProblemError("<p>", "scene.part.pose", "off the table")

    poses.clear()
    monkeypatch.setattr(pipeline, "run", bad_input)
    with pytest.raises(ProblemError):
        pipeline.run_auto_pose(problem)
    assert len(poses) == 1  # bad input is not a pose to try another for

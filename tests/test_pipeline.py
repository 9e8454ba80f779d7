"""The problem suite end to end (regression), and `paintopt solve` on bad input.

Each problem in problems/ is solved once per session; the checks re-read the written files and
verify them with numeric Pinocchio, independently of the validator that already ran.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from paintopt import pipeline
from paintopt.app.solve import write_outputs
from paintopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
# every test here solves whole problems end to end
pytestmark = pytest.mark.slow
PROBLEMS = sorted((ROOT / "problems").glob("*.yaml"))
EXPECTED_FILES = (
    "problem.yaml", "cloud.ply", "toolpath.json", "trajectory.csv", "trajectory.json", "program.script",
    "report.json", "playback.html", "thickness.ply",
)
REPORT_KEYS = (
    "problem", "solver", "waypoints", "reached", "max_position_error_mm", "max_axis_error_deg",
    "joint_limit_violations", "collisions", "min_clearance_mm", "duration_s", "tcp_speed_within_tolerance",
)
TIMING_KEYS = ("scan", "normals", "path", "ik", "timing", "validate", "total")

_SOLVED: dict[str, Path] = {}


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    def get(problem_file: Path) -> Path:
        if problem_file.name not in _SOLVED:
            out = tmp_path_factory.mktemp(problem_file.stem) / "out"
            result = pipeline.run(load_problem(problem_file))
            write_outputs(result, out)
            _SOLVED[problem_file.name] = out
        return _SOLVED[problem_file.name]

    return get


def test_suite_has_every_part_kind():
    kinds = set()
    for f in PROBLEMS:
        part = yaml.safe_load(f.read_text())["scene"].get("part")
        kinds.add(part["kind"] if part else "unknown (real scan)")
    assert {"flat_panel", "sine_panel", "cylinder", "box", "hood", "mesh", "unknown (real scan)"} <= kinds
    assert (ROOT / "problems" / "default.yaml").exists()


@pytest.mark.parametrize("problem_file", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_problem_solves_cleanly(problem_file, solved):
    out = solved(problem_file)
    for name in EXPECTED_FILES:
        assert (out / name).is_file(), name
    report = json.loads((out / "report.json").read_text())
    for key in REPORT_KEYS:
        assert key in report, key
    for key in TIMING_KEYS:
        assert report["timings_s"][key] >= 0, key
    assert report["status"] == "ok", report["validation"]["failures"]
    # every spray-on waypoint reached; only unreachable spray-off via points may be left out
    assert report["spray_reached"] == report["spray_waypoints"]
    assert report["reached"] + report["skipped"] == report["waypoints"]
    assert report["joint_limit_violations"] == 0
    assert report["collisions"] == 0
    assert report["min_clearance_mm"] > 0
    assert report["max_position_error_mm"] <= 1.0
    assert report["tcp_speed_within_tolerance"] >= 0.95
    assert report["tcp_speed_within_5pct"] == report["tcp_speed_within_tolerance"]  # the old name, one release
    # no more paint lands than the gun sprayed (the part, or the surface through a scan, shadows)
    paint = report["paint"]
    assert 0.0 < paint["deposited_volume_um_m2"] <= paint["emitted_volume_um_m2"]
    assert paint["shadows"] is True
    assert paint["coverage"] >= load_problem(problem_file).coverage.min_coverage


@pytest.mark.parametrize("problem_file", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_written_trajectory_respects_limits_and_follows_the_path(problem_file, solved):
    """Re-read trajectory.csv / toolpath.json and check them with plain Pinocchio."""
    out = solved(problem_file)
    problem = load_problem(problem_file)
    model = pin.buildModelFromUrdf(str(problem.robot.urdf))
    data = model.createData()
    limits = yaml.safe_load(problem.robot.limits.read_text())["joints"]
    names = [model.names[i] for i in range(1, model.njoints)]

    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    t = rows[:, header.index("t")]
    q = rows[:, [header.index(f"q{i}") for i in range(1, 7)]]
    spray = rows[:, header.index("spray")] > 0.5
    assert np.all(np.diff(t) > 0)
    assert np.all(q >= model.lowerPositionLimit - 1e-9) and np.all(q <= model.upperPositionLimit + 1e-9)
    qd = np.diff(q, axis=0) / np.diff(t)[:, None]
    vmax = np.array([limits[n]["velocity"] for n in names]) * problem.limits.velocity_scale
    assert np.all(np.abs(qd) <= vmax * 1.02)

    # TCP while spraying lies on the tool path polyline (base pose applied by hand)
    tp = json.loads((out / "toolpath.json").read_text())
    targets = np.asarray(tp["waypoints"]["poses"])[:, :3, 3]
    base = problem.robot.base_pose.matrix()
    fid = model.getFrameId(problem.robot.tcp_frame)
    tcp = []
    for qi in q[spray][:: max(1, spray.sum() // 200)]:
        pin.framesForwardKinematics(model, data, qi)
        tcp.append(base[:3, :3] @ data.oMf[fid].translation + base[:3, 3])
    tcp = np.asarray(tcp)
    a, b = targets[:-1], targets[1:]
    ab = b - a
    s = np.clip(np.einsum("kij,ij->ki", tcp[:, None] - a[None], ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    dist = np.linalg.norm(tcp[:, None] - (a[None] + s[..., None] * ab[None]), axis=2).min(axis=1)
    assert dist.max() < 2e-3


# ----------------------------------------------------------------------------- bad input


def _solve_cli(tmp_path: Path, patch: dict) -> tuple[subprocess.CompletedProcess, Path]:
    data = yaml.safe_load((ROOT / "problems" / "box.yaml").read_text())

    def merge(d, p):
        for k, v in p.items():
            if isinstance(v, dict) and isinstance(d.get(k), dict):
                merge(d[k], v)
            else:
                d[k] = v

    merge(data, patch)
    problem = tmp_path / "bad.yaml"
    problem.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "paintopt.cli", "solve", str(problem), "--out", str(out), "--no-playback"],
        capture_output=True, text=True, cwd=ROOT,
    )
    return res, out


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"scene": {"part": {"pose": {"xyz": [0.42, 0.0, 0.45]}}}}, "scene.part.pose: the part is off the table"),
        ({"scene": {"part": {"pose": {"xyz": [1.2, 0.0, 0.3]}}}}, "scene.part.pose: the part is off the table"),
        ({"scene": {"sensor": {"look_at": [0.42, 3.0, 1.4]}}}, "sensor"),
        ({"spray": {"paint_speed": 3.0, "flow": "constant"}}, "spray.paint_speed 3 m/s is impossible"),
        ({"spray": {"paint_speed": 3.0, "min_flow": 0.5}}, "no stroke can be painted at spray.paint_speed 3 m/s"),
    ],
    ids=["floating", "off-the-edge", "sensor-sees-nothing", "impossible-speed", "impossible-even-at-min-flow"],
)
def test_solve_bad_input_exits_2_and_writes_nothing(tmp_path, patch, message):
    res, out = _solve_cli(tmp_path, patch)
    assert res.returncode == 2, res.stderr
    assert message in res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_solve_unreachable_part_exits_2(tmp_path):
    patch = {
        "scene": {
            "table": {"center": [0.9, 0.0], "size": [2.2, 0.8]},
            "part": {"pose": {"xyz": [1.5, 0.0, 0.3]}},
            "sensor": {"position": [1.5, -0.55, 1.05], "look_at": [1.5, 0.0, 0.36]},
        },
        "scan": {"crop_box": {"min": [1.25, -0.2, 0.28], "max": [1.75, 0.2, 0.5]}},
    }
    res, out = _solve_cli(tmp_path, patch)
    assert res.returncode == 2, res.stderr
    assert "unreachable" in res.stderr or "not reached" in res.stderr
    assert not out.exists()


def test_solve_that_paints_too_little_is_partial_with_exit_3(tmp_path):
    """mesh_part paints 99.4 % of its faceable surface (the flange shadows the inner corner): with
    coverage.min_coverage 1.0 the result is written, with status partial, the bare regions named."""
    data = yaml.safe_load((ROOT / "problems" / "mesh_part.yaml").read_text())
    data["scene"]["part"]["file"] = str(ROOT / "problems" / "parts" / "bracket.stl")
    data.setdefault("coverage", {})["min_coverage"] = 1.0
    problem = tmp_path / "p.yaml"
    problem.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "paintopt.cli", "solve", str(problem), "--out", str(out),
                          "--no-playback"], capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 3, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("paintopt solve: partial: 99.")
    assert "cm² at [" in lines[0]
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "partial"
    p = report["partial"]
    assert p["coverage"] == report["paint"]["coverage"] < 1.0
    assert p["regions"] and p["unpainted_area_m2"] == pytest.approx(report["paint"]["uncovered_area_m2"])


# ----------------------------------------------------------------------------- --tune


def _tcp_speed_while_spraying(result) -> float:
    """Median TCP speed [m/s] over spray-on samples, by plain Pinocchio FK and finite differences."""
    robot, tr = result.robot, result.trajectory
    data = robot.model.createData()
    fid = robot.model.getFrameId(robot.tcp_frame)
    pos = []
    for q in tr.q:
        pin.framesForwardKinematics(robot.model, data, q)
        pos.append(data.oMf[fid].translation.copy())
    v = np.linalg.norm(np.diff(np.array(pos), axis=0), axis=1) / tr.dt
    on = tr.spray[1:] & tr.spray[:-1]
    return float(np.median(v[on]))


@pytest.fixture(scope="module")
def box_problem():
    return load_problem(ROOT / "problems" / "box.yaml")


def test_tune_rescales_the_speed_to_the_target_film(box_problem):
    target = 60.0  # slower than the problem's speed: the box's strokes hold at most ~0.21 m/s
    problem = box_problem.model_copy(
        update={"spray": box_problem.spray.model_copy(update={"target_thickness_um": target})}
    )
    result = pipeline.run(problem, tune=True, optimize=False)  # the speed profile would move the speeds again
    t = result.report["tuning"]
    assert result.ok and t["status"] == "tuned"
    # film ~ 1 / speed: the speed grows by the film's ratio
    assert t["new_speed"] / t["old_speed"] == pytest.approx(t["old_mean_thickness_um"] / target, rel=0.03)
    assert result.report["paint"]["mean_thickness_um"] == pytest.approx(target, rel=0.015)
    assert result.problem.spray.paint_speed == pytest.approx(t["new_speed"])
    assert _tcp_speed_while_spraying(result) == pytest.approx(t["new_speed"], rel=0.03)
    assert "tune" in result.timings_s
    # outputs.playback (on by default): the tuned film carries its history for the page
    assert box_problem.outputs.playback and result.paint.history is not None


def test_tune_caps_the_speed_at_what_the_limits_hold(box_problem):
    # at full flow (tracking the speed, the flow would be turned down to thin the film instead)
    problem = box_problem.model_copy(
        update={"spray": box_problem.spray.model_copy(update={"target_thickness_um": 10.0, "flow": "constant"})}
    )
    result = pipeline.run(problem, tune=True, optimize=False, film_history=False)
    t = result.report["tuning"]
    assert result.ok and t["status"] == "limited"
    assert result.paint.history is None  # no playback page: no film history recorded
    old = box_problem.spray.paint_speed
    assert old < t["new_speed"] <= t["speed_limit"]
    assert result.report["paint"]["mean_thickness_um"] > 10.0
    assert _tcp_speed_while_spraying(result) == pytest.approx(t["new_speed"], rel=0.03)


def test_paint_use_by_hand():
    """Valve open 1 s at half flow: 0.5 s full-flow-equivalent, flow x time of liquid paint."""
    from types import SimpleNamespace

    from paintopt.pipeline import paint_use
    from paintopt.problem import SpraySettings
    from paintopt.types import Trajectory

    t = np.arange(201) * 0.01
    spray = (t >= 0.5 - 1e-9) & (t < 1.5 - 1e-9)
    q = np.zeros((len(t), 6))
    tr = Trajectory(t=t, q=q, qd=q, qdd=q, spray=spray, dt=0.01, waypoint_time=np.zeros(0),
                    flow=np.where(spray, 0.5, 0.0))
    u = paint_use(tr, SpraySettings(flow_ml_min=120.0, solids=0.4))
    assert u["cycle_time_s"] == pytest.approx(2.0) and u["valve_open_s"] == pytest.approx(1.0)
    assert u["full_flow_equivalent_s"] == pytest.approx(0.5)
    assert u["paint_used_ml"] == pytest.approx(120.0 / 60.0 * 0.5) and u["solids_used_ml"] == pytest.approx(0.4)
    paint = SimpleNamespace(deposited_volume=3.0, emitted_volume=4.0, transfer_efficiency=0.75)
    u = paint_use(dataclasses.replace(tr, flow=None), SpraySettings(), paint)
    assert u["full_flow_equivalent_s"] == pytest.approx(1.0) and u["transfer_efficiency"] == 0.75
    assert u["film_on_part_ml"] == 3.0 and u["film_sprayed_ml"] == 4.0
    # by default the flow is the film model's: solids used = the model's flux x full-flow time
    from paintopt.paint.models import make_model

    s = SpraySettings(solids=0.4)
    u = paint_use(tr, s)
    assert u["solids_used_ml"] == pytest.approx(make_model(s).total_flux() * 0.5) and u["flow_from"] == "film model"

"""The real-part suite (problems/real/): public scans and meshes nobody here made, read from
../shared/data/, solved with default planner settings. Whatever each ends with, it must be
honest: ``ok`` only with the faceable surface painted to ``coverage.min_coverage`` and no more
paint landed than sprayed; ``partial`` with the unpainted regions named; a refusal as one line
naming the file and the cause; a trajectory that validates (no collision); never a traceback;
within a bounded time."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
REAL = sorted((ROOT / "problems" / "real").glob("*.yaml"))
MAX_S = 90.0

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} is absent: the real-part suite reads the public "
                       "scans and meshes from ../shared/data, which a clone of the repository does not have"),
]


def test_the_suite_has_a_problem_per_shared_file():
    used = {f.name for p in REAL for f in SHARED.iterdir() if f.name in p.read_text()}
    assert used == {f.name for f in SHARED.iterdir() if f.suffix != ".md"}


@pytest.mark.parametrize("problem", REAL, ids=[p.stem for p in REAL])
def test_a_real_part_ends_with_an_honest_result(problem, tmp_path):
    out = tmp_path / "out"
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "paintopt.cli", "solve", str(problem), "--out", str(out),
                          "--no-playback"], capture_output=True, text=True, cwd=ROOT, timeout=MAX_S + 60)
    seconds = time.perf_counter() - t0
    assert "Traceback" not in res.stdout + res.stderr, res.stderr[-3000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert seconds < MAX_S, f"{seconds:.0f} s"
    if res.returncode == 2:  # refused with the reason: nothing written
        assert len(lines) == 1 and problem.name in lines[0], res.stderr
        assert not out.exists()
        return
    assert res.returncode in (0, 3), res.stderr  # 1 = failed validation: every real part's output validates
    report = json.loads((out / "report.json").read_text())
    paint = report["paint"]
    assert paint["deposited_volume_um_m2"] <= paint["emitted_volume_um_m2"]
    if res.returncode == 0:
        from paintopt.problem import load_problem

        assert report["status"] == "ok"
        assert paint["coverage"] >= load_problem(problem).coverage.min_coverage
    else:
        assert report["status"] == "partial" and report["partial"]["regions"]
        assert len(lines) == 1 and lines[0].startswith("paintopt solve: partial: ")
    assert report["validation"]["ok"] and report["collisions"] == 0


def test_spans_the_wrist_cannot_follow_are_left_out_and_named():
    """rocker_arm.yaml at full flow: parts of some strokes cannot be held at the paint speed.
    Those spans are left out (spray off, their waypoints skipped: the arm goes around them, it
    does not follow them), the rest of each stroke is painted, each span is named, and what they
    leave unpainted makes the result partial; with limits.slow_strokes: fail the same problem is
    refused with the fastest feasible speed. (By default the flow is turned down on them instead,
    ``spray.flow: track_speed``.)"""
    import numpy as np

    from paintopt import pipeline
    from paintopt.exceptions import TimingError
    from paintopt.problem import load_problem

    problem = load_problem(ROOT / "problems" / "real" / "rocker_arm.yaml")
    problem = problem.model_copy(update={"spray": problem.spray.model_copy(update={"flow": "constant"})})
    result = pipeline.run(problem, paint=True)
    spans = result.strokes_left_out
    assert spans and all("cannot be held at 0.2 m/s" in s["reason"] for s in spans)
    tp, tr = result.tool_path, result.trajectory
    wt = tr.waypoint_time
    for s in spans:
        span = np.arange(s["first"], s["last"] + 1)
        span = span[tp.stroke[span] == s["stroke"]]  # (a via planned in an earlier round may sit between)
        assert tp.stroke[s["first"]] == tp.stroke[s["last"]] == s["stroke"] and s["waypoints"] == len(span)
        # not followed: skipped and untimed, the spray off from the waypoint before to the one after
        assert (result.joint_path.status[span] == "skipped").all() and np.isnan(wt[span]).all()
        assert not tp.spray[span].any()
        before, after = np.nanmax(wt[:span[0]]), np.nanmin(wt[span[-1] + 1:])
        inside = (tr.t > before) & (tr.t < after)
        assert inside.any() and not tr.spray[inside].any()
    # the rest of a cut stroke is still painted
    cut = [s["stroke"] for s in spans if not s["whole_stroke"]]
    assert cut and tp.spray[np.isin(tp.stroke, cut)].any()
    assert result.ok and result.report["status"] == "partial"
    assert result.report["strokes_left_out"] and " left out: " in result.report["partial"]["reason"]
    strict = problem.model_copy(update={"limits": problem.limits.model_copy(update={"slow_strokes": "fail"})})
    with pytest.raises(TimingError, match="fastest feasible paint speed"):
        pipeline.run(strict, paint=False)


def test_waypoints_the_ik_left_out_make_the_result_partial_without_a_paint_simulation():
    """kinect_scene.yaml: part of the scene is out of the tool-down reach. The IK leaves those
    spray waypoints out and the spray goes off around them; with no paint simulation to measure
    the loss, the result must still say partial and count them (from what the IK was asked)."""
    import numpy as np

    from paintopt import pipeline
    from paintopt.problem import load_problem
    from paintopt.types import STATUS_SKIPPED

    result = pipeline.run(load_problem(ROOT / "problems" / "real" / "kinect_scene.yaml"), paint=False)
    skipped_spray = [p for p in result.feasibility.problems if p.spray and p.status == STATUS_SKIPPED]
    assert skipped_spray
    assert not result.tool_path.spray[[p.index for p in skipped_spray]].any()  # never sprayed across
    assert result.report["status"] == "partial"
    assert result.report["partial"]["spray_waypoints_left_out"] == len(skipped_spray)
    assert f"{len(skipped_spray)} of " in result.report["partial"]["reason"]
    assert np.all(result.joint_path.status[[p.index for p in skipped_spray]] == STATUS_SKIPPED)


def test_no_sprayed_sample_of_the_kinect_scene_crawls_below_the_lowest_flow():
    """kinect_scene.yaml: side-face strokes cut on the part (out of reach, or the nozzle under the
    table beyond). Their cut ends get a lead again where the arm reaches one; where not, the timing
    passes an end dry where the arm would crawl there, and the path's last lead, where the arm comes
    to rest (no retreat is in reach), is not sprayed; so no spray-on sample of the timed trajectory
    moves slower than spray.min_flow x the paint speed (the TCP speed from the forward kinematics of
    the sampled joints, not the timing's own figures), and what was passed dry is reported as left
    out, its waypoints not sprayed."""
    import numpy as np

    from paintopt import pipeline
    from paintopt.problem import load_problem

    problem = load_problem(ROOT / "problems" / "real" / "kinect_scene.yaml")
    result = pipeline.run(problem, paint=False)
    tr, tp = result.trajectory, result.tool_path
    p = result.robot.fk_batch(tr.q)[:, :3, 3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / tr.dt  # over [t_k, t_k+1)
    on = np.asarray(tr.spray, bool)[:-1] & np.asarray(tr.spray, bool)[1:]
    floor = problem.spray.min_flow * problem.spray.paint_speed
    assert on.any() and v[on].min() >= 0.98 * floor, (v[on].min(), floor)
    dry = [s for s in result.strokes_left_out if s["kind"] == "dry_end"]
    assert len(dry) <= len(tp.info.ends_without_lead)  # none now: its one end without a lead does not crawl
    for s in dry:
        span = np.arange(s["first"], s["last"] + 1)
        assert (tp.stroke[span] == s["stroke"]).all() and not tp.spray[span].any()
    assert " left out: " in result.report["partial"]["reason"]


def test_what_the_single_view_scan_did_not_see_is_named_as_such():
    """beetle.yaml: its rear and flanks along x are not in the one-view scan. The partial reason says
    how much of the unpainted surface the scan did not see (no path can be laid there); checked
    against an independent ray cast of the true scene from the sensor: the points called not in the
    scan are mostly hidden from it (facing away or occluded), the unpainted ones called seen mostly
    in its view."""
    import numpy as np

    from paintopt import pipeline
    from paintopt.problem import load_problem
    from paintopt.scan.lidar import RaycastScene
    from paintopt.scan.parts import scene_meshes

    problem = load_problem(ROOT / "problems" / "real" / "beetle.yaml")
    result = pipeline.run(problem, paint=True)
    paint, partial = result.paint, result.report["partial"]
    assert "not in the scan" in partial["reason"]
    assert 0.1 * partial["unpainted_area_m2"] < partial["not_in_scan_area_m2"] <= partial["unpainted_area_m2"]
    seen = pipeline.scanned_points(result)
    low = paint.faceable & (paint.thickness_um < paint.coverage_threshold * paint.target_thickness_um)
    o = np.asarray(problem.scene.sensor.position, float)
    v = paint.points - o
    dist = np.linalg.norm(v, axis=1)
    d = v / dist[:, None]
    hit, _ = RaycastScene(scene_meshes(problem)).cast(o, d)
    visible = ((paint.normals * -d).sum(axis=1) > 0) & (hit >= dist - 2e-3)
    assert (~visible[low & ~seen]).mean() > 0.75  # 0.81 at 2ebe60b
    assert visible[low & seen].mean() > 0.8


@pytest.mark.parametrize("name, part, named", [
    ("teapot_turned", "{kind: mesh, file: FILE/teapot.obj, scale: 0.05, pose: {xyz: [0.42, 0.05, 0.3], "
     "rpy: [90.0, 0.0, 90.0]}}", "strays"),
    ("rocker_upright", "{kind: mesh, file: FILE/rocker_arm.obj, scale: 0.3, pose: {xyz: [0.45, 0.0, 0.3]}}",
     "inside its clearance"),
])
def test_a_part_placed_as_nobody_tuned_for_still_validates(tmp_path, name, part, named):
    """Parts placed as no problem file here has them, under the default lidar, every setting default.
    The teapot turned 90 deg (spout toward the arm): its first lead-in swung the arm 0.37 rad over
    1.2 cm and left the stroke by 2.3 mm between two waypoints the IK matched. The rocker arm standing
    up: a spray-off move too short for a via, off a stroke end 0.7 mm beyond its clearance, swung the
    upper arm 0.8 mm inside it (and the vias the tightening crowded there made the spline miss one by
    1.5 mm; a sample then exceeded an acceleration limit by 0.04 %). Each failed validation. The
    timing now leaves such spans out and names them; the output validates (the validator's verdict,
    not the timing's figures) and the partial reason says why."""
    import numpy as np

    from paintopt import pipeline
    from paintopt.problem import load_problem

    f = tmp_path / f"{name}.yaml"
    f.write_text(f"name: {name}\nscene:\n  part: {part.replace('FILE', str(SHARED))}\n")
    result = pipeline.run(load_problem(f), paint=True)
    assert result.validation.ok, result.validation.failures
    spans = [s for s in result.strokes_left_out if named in s["reason"]]
    assert spans and all(not result.tool_path.spray[s["first"]: s["last"] + 1].any() for s in spans)
    assert np.isfinite(result.paint.coverage) and named in result.report["partial"]["reason"]

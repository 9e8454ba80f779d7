"""The scan stage end to end: truth metrics, the file path, every bad input's message, outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from paintopt.cli import main
from paintopt.exceptions import ProblemError, ScanError
from paintopt.problem import load_problem, parse_problem
from paintopt.scan import make_part, scan, scene_meshes
from paintopt.scan.io import load_cloud_normals
from paintopt.scan.lidar import simulate
from paintopt.scan.pipeline import write_outputs
from paintopt.scan.report import normal_errors_deg

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
# a coarser lidar than the shipped problems, to keep the tests fast
SENSOR = {
    "position": [0.5, -0.55, 1.05],
    "look_at": [0.5, 0.0, 0.33],
    "resolution_deg": [0.25, 0.25],
    "fov_deg": [50.0, 40.0],
}
CROP = {"min": [0.25, -0.2, 0.28], "max": [0.75, 0.2, 0.5]}


def _problem(part=None, *, sensor=None, scan=None, base_dir=None):
    scene = {"sensor": {**SENSOR, **(sensor or {})}}
    if part is not None:
        scene["part"] = part
    return parse_problem(
        {"name": "t", "scene": scene, "scan": {"crop_box": CROP, **(scan or {})}}, base_dir=base_dir or PROBLEMS
    )


SINE = {"kind": "sine_panel", "thickness": 0.03, "pose": {"xyz": [0.5, 0.0, 0.3]}}


@pytest.fixture(scope="module")
def sine_cloud():
    return scan(_problem(SINE))


def test_sine_panel_cloud_against_truth(sine_cloud):
    c = sine_cloud
    part = make_part(_problem(SINE).scene.part)
    # every point is on the part (no table left), within a few noise sigmas
    q, n_true = part.closest(c.points)
    d = np.linalg.norm(c.points - q, axis=1)
    assert np.percentile(d, 99) < 0.006
    # independent normal check: the analytic sine normal at each point's x
    x = c.points[:, 0] - 0.5
    top = n_true[:, 2] > 0.3
    nt = np.stack([-0.03 * 15 * np.cos(15 * x), np.zeros_like(x), np.ones_like(x)], 1)
    nt /= np.linalg.norm(nt, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", c.normals[top], nt[top]), -1, 1)))
    assert np.median(ang) < 3.0
    # toward the sensor
    assert np.all(np.einsum("ij,ij->i", c.normals, c.sensor_origin - c.points) > 0)
    r = c.report
    assert r.normal_error_deg["median"] < 3.0
    assert 0.9 < r.visible_coverage <= 1.0
    assert 0.0 < r.unseen_fraction < 0.6  # back and ends of the panel face away
    names = [s.n_points for s in r.stages]
    assert names == sorted(names, reverse=True)  # every step only removes points
    assert [s.name for s in r.stages] == [
        "raycast",
        "valid",
        "to_world",
        "crop",
        "voxel",
        "planes",
        "outliers",
        "cluster",
        "normals",
    ]
    assert c.curvature.shape == (len(c),) and c.curvature.min() >= 0


def test_report_normal_error_is_independent(sine_cloud):
    c = sine_cloud
    e, _ = normal_errors_deg(make_part(_problem(SINE).scene.part), c.points, c.normals)
    assert c.report.normal_error_deg["median"] == pytest.approx(float(np.median(e)))
    # flipping the normals must show up as ~180 deg
    e2, _ = normal_errors_deg(make_part(_problem(SINE).scene.part), c.points, -c.normals)
    assert np.median(e2) > 170


def test_steps_can_be_switched_off():
    pr = _problem(
        SINE,
        scan={
            "voxel_size": None,
            "outlier_removal": {"enabled": False},
            "plane_removal": {"enabled": False},
            "cluster": {"enabled": False},
        },
    )
    c = scan(pr)
    assert [s.name for s in c.report.stages] == ["raycast", "valid", "to_world", "crop", "normals"]
    assert len(c) == c.report.stages[3].n_points  # nothing else removed: the table stays
    assert (np.abs(c.points[:, 2] - 0.3) < 0.006).mean() > 0.1


def test_file_source_world_and_sensor_frames(tmp_path):
    pr = _problem(SINE, sensor={"noise_std": 0.0})
    frame = simulate(pr.scene.sensor, scene_meshes(pr), rng=np.random.default_rng(3))
    np.save(tmp_path / "f.npy", frame.points)
    a = scan(
        _problem(
            SINE,
            sensor={"noise_std": 0.0},
            scan={"source": "file", "file": "f.npy", "file_frame": "sensor"},
            base_dir=tmp_path,
        )
    )
    pw = frame.points.reshape(-1, 3) @ frame.pose[:3, :3].T + frame.pose[:3, 3]
    np.save(tmp_path / "w.npy", pw.reshape(frame.points.shape))
    b = scan(
        _problem(
            SINE,
            sensor={"noise_std": 0.0},
            scan={"source": "file", "file": "w.npy", "file_frame": "world"},
            base_dir=tmp_path,
        )
    )
    assert len(a) == len(b)
    np.testing.assert_allclose(a.points, b.points, atol=1e-9)
    assert a.report.stages[0].name == "load" and a.report.normal_error_deg is not None


def test_shipped_real_scan_problem_without_part():
    pr = load_problem(PROBLEMS / "real_scan.yaml")
    assert pr.scene.part is None and pr.scan.source == "file"
    c = scan(pr)
    assert len(c) > 1000
    assert c.report.normal_error_deg is None and c.report.visible_coverage is None
    raw = np.load(PROBLEMS / "scans" / "sine_panel_frame.npy")
    assert raw.ndim == 3 and np.isnan(raw).any()  # organized, with no-return cells
    # the cloud is the sine panel: compare with the default problem's true part
    part = make_part(load_problem(PROBLEMS / "default.yaml").scene.part)
    q, _ = part.closest(c.points)
    assert np.percentile(np.linalg.norm(q - c.points, axis=1), 95) < 0.005
    # with the true part handed in, the truth metrics come back
    c2 = scan(pr, part=part)
    assert c2.report.normal_error_deg["median"] < 3.0 and c2.report.visible_coverage > 0.9


# ----------------------------------------------------------------------------- bad input


def test_empty_cloud_file(tmp_path):
    np.save(tmp_path / "e.npy", np.zeros((0, 3)))
    with pytest.raises(ScanError, match="empty cloud"):
        scan(_problem(scan={"source": "file", "file": "e.npy"}, base_dir=tmp_path))


def test_all_nan_input(tmp_path):
    np.save(tmp_path / "n.npy", np.full((4, 6, 3), np.nan))
    with pytest.raises(ScanError, match=r"valid: all 24 input points are NaN or infinite \(no returns\)") as ei:
        scan(_problem(scan={"source": "file", "file": "n.npy"}, base_dir=tmp_path))
    assert ei.value.stage == "valid"


def test_nothing_in_crop_box():
    pr = _problem(SINE, scan={"crop_box": {"min": [2.0, 2.0, 2.0], "max": [3.0, 3.0, 3.0]}})
    with pytest.raises(
        ScanError, match=r"crop: no points inside the crop box min \[2.0, 2.0, 2.0\] max \[3.0, 3.0, 3.0\]"
    ):
        scan(pr)


def test_unreadable_and_unsupported_files(tmp_path):
    (tmp_path / "bad.ply").write_text("not a ply")
    with pytest.raises(ScanError, match="bad.ply: not a PLY file"):
        scan(_problem(scan={"source": "file", "file": "bad.ply"}, base_dir=tmp_path))
    (tmp_path / "scan.las").write_bytes(b"LASF")
    with pytest.raises(ScanError, match="unsupported point-cloud format '.las'"):
        scan(_problem(scan={"source": "file", "file": "scan.las"}, base_dir=tmp_path))


def test_missing_scan_file_is_a_problem_error(tmp_path):
    with pytest.raises(ProblemError, match=r"scan\.file: file not found"):
        _problem(scan={"source": "file", "file": "nope.pcd"}, base_dir=tmp_path)
    with pytest.raises(ProblemError, match=r"scene\.part: required when scan\.source is 'simulated'"):
        _problem(None)


def test_part_the_sensor_cannot_see():
    # looking up at the sky: no ray reaches the part
    pr = _problem(SINE, sensor={"look_at": [0.5, -0.55, 2.0], "position": [0.5, -0.55, 1.05]})
    with pytest.raises(ScanError, match="sees no point of the part"):
        scan(pr)
    # the part beyond the sensor's maximum range
    with pytest.raises(ScanError, match="sees no point of the part"):
        scan(_problem(SINE, sensor={"range": [0.1, 0.5]}))
    # the part hidden under a cover between it and the sensor
    pr = _problem(SINE, sensor={"position": [0.5, 0.0, 0.6], "look_at": [0.5, 0.0, 0.0], "fov_deg": [20.0, 20.0]})
    import paintopt.scan.pipeline as pl
    from paintopt.scan.parts import box_mesh

    meshes = {**scene_meshes(pr), "cover": box_mesh((0.5, 0.0, 0.5), (0.6, 0.6, 0.02))}
    with pytest.raises(ScanError, match="sees no point of the part"):
        pl.acquire(pr, rng=np.random.default_rng(0), scene=pl.RaycastScene(meshes))


# ----------------------------------------------------------------------------- outputs and CLI


def test_write_outputs_atomic(tmp_path, sine_cloud):
    out = tmp_path / "run"
    files = write_outputs(sine_cloud, out)
    assert sorted(f.name for f in files) == ["cloud.ply", "scan_report.json"]
    p, n = load_cloud_normals(out / "cloud.ply")
    np.testing.assert_allclose(p, sine_cloud.points, atol=1e-9)
    np.testing.assert_allclose(n, sine_cloud.normals, atol=1e-9)
    rep = json.loads((out / "scan_report.json").read_text())
    assert rep["n_points"] == len(sine_cloud) and rep["stages"][0]["name"] == "raycast"
    # an existing folder keeps its other files
    (out / "other.txt").write_text("keep")
    write_outputs(sine_cloud, out)
    assert (out / "other.txt").read_text() == "keep"
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".run.tmp")]


def test_write_outputs_leaves_nothing_on_error(tmp_path, sine_cloud, monkeypatch):
    import paintopt.scan.pipeline as pl

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(pl.scan_io, "save_cloud", boom)
    with pytest.raises(OSError):
        write_outputs(sine_cloud, tmp_path / "run")
    assert list(tmp_path.iterdir()) == []


def test_cli_scan(tmp_path, capsys):
    import yaml

    prob = tmp_path / "p.yaml"
    prob.write_text(
        yaml.safe_dump({"name": "cli", "scene": {"part": SINE, "sensor": SENSOR}, "scan": {"crop_box": CROP}})
    )
    assert main(["-q", "scan", str(prob), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "normal error [deg]" in out and "visible surface covered" in out and "cloud.ply" in out
    assert (tmp_path / "o" / "cloud.ply").is_file() and (tmp_path / "o" / "scan_report.json").is_file()
    bad = tmp_path / "b.yaml"
    bad.write_text(
        yaml.safe_dump(
            {
                "name": "b",
                "scene": {"part": SINE, "sensor": SENSOR},
                "scan": {"crop_box": {"min": [5, 5, 5], "max": [6, 6, 6]}},
            }
        )
    )
    assert main(["-q", "scan", str(bad), "--out", str(tmp_path / "o2")]) == 2
    assert "no points inside the crop box" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()

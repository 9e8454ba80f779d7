"""toolpath.json round trip, malformed input, and the ``paintopt path`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from paintopt.coverage import load_toolpath, plan, save_toolpath, summarize, toolpath_from_json, toolpath_to_json
from paintopt.exceptions import CoverageError
from paintopt.problem import CoverageSettings, SpraySettings


@pytest.fixture
def tp(cloud_of):
    cloud, _ = cloud_of("flat", spacing=0.006)
    return plan(cloud, CoverageSettings(), SpraySettings())


def test_round_trip(tp, tmp_path):
    path = save_toolpath(tp, tmp_path / "toolpath.json")
    d = json.loads(path.read_text())  # strict JSON: NaN written as null
    assert d["format"] == "paintopt.toolpath"
    assert "NaN" not in path.read_text()
    back = load_toolpath(path)
    for name in ("poses", "stroke", "spray", "arc_length", "lead"):
        assert np.array_equal(getattr(back, name), getattr(tp, name)), name
    for name in ("surface_point", "surface_normal"):
        assert np.array_equal(np.isnan(getattr(back, name)), np.isnan(getattr(tp, name)))
        assert np.allclose(getattr(back, name), getattr(tp, name), equal_nan=True)
    assert back.standoff == tp.standoff and back.info.n_strokes == tp.info.n_strokes
    assert [f.name for f in tmp_path.iterdir()] == ["toolpath.json"]  # no temp file left


def test_meta_keys_and_typed_info_round_trip(tp, tmp_path):
    # the file's meta keeps the keys it had as a dict (readers of toolpath.json rely on them)
    meta = json.loads(save_toolpath(tp, tmp_path / "toolpath.json").read_text())["meta"]
    assert list(meta) == [
        "raster_origin", "raster_normal", "raster_plane", "raster_e_u", "direction_deg", "direction",
        "direction_choice", "spacing", "line_offsets", "n_lines", "n_strokes", "footprint_area", "footprint_holes",
        "footprint_filled_holes", "closing_radius", "cloud_spacing", "projection", "clearance_cuts",
        "axis_smoothing_widened",
    ]
    assert meta["n_strokes"] == len(np.unique(tp.stroke[tp.stroke >= 0]))
    assert np.allclose(meta["raster_normal"], tp.info.raster_normal) and meta["direction_choice"]["mode"] in {
        "auto", "fixed"}
    back = load_toolpath(tmp_path / "toolpath.json")
    assert back.info == tp.info  # every typed field, nested records included


def test_meta_missing_key_is_named(tp, tmp_path):
    d = json.loads(save_toolpath(tp, tmp_path / "toolpath.json").read_text())
    del d["meta"]["raster_e_u"]
    (tmp_path / "toolpath.json").write_text(json.dumps(d))
    with pytest.raises(CoverageError, match="meta.raster_e_u"):
        load_toolpath(tmp_path / "toolpath.json")


def test_summary_counts(tp):
    s = summarize(tp)
    seg = np.linalg.norm(np.diff(tp.positions, axis=0), axis=1)
    assert s["strokes"] == tp.info.n_strokes and s["waypoints"] == len(tp)
    # independent: sum the motions whose both ends are in the same stroke
    same = (tp.stroke[1:] == tp.stroke[:-1]) & (tp.stroke[1:] >= 0)
    assert s["spray_length"] == pytest.approx(seg[same].sum())


@pytest.mark.parametrize(
    "mutate, msg",
    [
        (lambda d: d.update(format="x"), "not a paintopt.toolpath"),
        (lambda d: d.update(version=9), "version"),
        (lambda d: d["waypoints"].pop("spray"), "waypoints.spray"),
        (lambda d: d["waypoints"]["stroke"].pop(), "waypoints.stroke"),
        (lambda d: d["waypoints"].update(poses=[[1, 2]]), "waypoints.poses"),
    ],
)
def test_malformed(tp, mutate, msg):
    d = json.loads(json.dumps(toolpath_to_json(tp)))
    mutate(d)
    with pytest.raises(CoverageError, match=msg):
        toolpath_from_json(d)


def test_path_command_writes_outputs(cloud_of, tmp_path, monkeypatch, capsys):
    """``paintopt path``: scan (replaced by a synthetic cloud here) -> plan -> files, summary."""
    import paintopt.scan as scan_pkg
    from paintopt.cli import main

    cloud, _ = cloud_of("flat", spacing=0.006)
    monkeypatch.setattr(scan_pkg, "scan", lambda problem, rng=None: cloud)
    prob = tmp_path / "p.yaml"
    prob.write_text("name: t\nscene:\n  part: {kind: flat_panel, pose: {xyz: [0.55, 0.0, 0.3]}}\n")
    out = tmp_path / "out"
    assert main(["path", str(prob), "--out", str(out)]) == 0
    assert sorted(f.name for f in out.iterdir()) == [".paintopt-output.json", "toolpath.json", "toolpath.png"]
    assert "strokes" in capsys.readouterr().out
    # a second run into the existing folder replaces the files, keeps others, leaves no temp folder
    (out / "other.txt").write_text("keep")
    assert main(["path", str(prob), "--out", str(out)]) == 0
    assert sorted(f.name for f in out.iterdir()) == [".paintopt-output.json", "other.txt", "toolpath.json",
                                                    "toolpath.png"]
    assert (out / "other.txt").read_text() == "keep"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["out", "p.yaml"]
    assert load_toolpath(out / "toolpath.json").info.n_strokes >= 1


def test_path_command_bad_input_exit_code(tmp_path, capsys):
    from paintopt.cli import main

    prob = tmp_path / "p.yaml"
    prob.write_text("name: t\ncoverage: {overlap: 1.5}\nscene:\n  part: {kind: flat_panel}\n")
    assert main(["path", str(prob)]) == 2
    assert "coverage.overlap" in capsys.readouterr().err

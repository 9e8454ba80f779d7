"""Metrics on hand-made thickness fields, the PLY writer and the report section."""

from __future__ import annotations

import json

import numpy as np
import pytest

from paintopt.paint import compute_metrics, simulate, write_thickness_ply
from paintopt.problem import SpraySettings


def _field():
    g = np.arange(0.0, 0.1, 0.005)
    X, Y = np.meshgrid(g, g)
    pts = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    th = np.full(len(pts), 50.0)
    hole1 = (np.abs(pts[:, 0] - 0.02) < 0.006) & (np.abs(pts[:, 1] - 0.02) < 0.006)  # 3 x 3 points
    hole2 = (pts[:, 0] > 0.0849) & (pts[:, 1] > 0.0849)  # corner 3 x 3
    th[hole1], th[hole2] = 10.0, 20.0
    area = np.where(pts[:, 0] < 0.05, 2.0e-5, 3.0e-5)
    return pts, th, area, hole1, hole2


def test_metrics_vs_direct_computation():
    pts, th, area, hole1, hole2 = _field()
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    paintable = pts[:, 1] < 0.095  # leave the last row out
    r = compute_metrics(points=pts, normals=nrm, thickness_um=th, area=area, paintable=paintable,
                        target_thickness_um=50.0, emitted_volume=4.0 * (th * area).sum(), spray_time_s=1.0,
                        n_samples=1, model="test")
    w, x = area[paintable], th[paintable]
    mean = (w * x).sum() / w.sum()
    std = np.sqrt((w * (x - mean) ** 2).sum() / w.sum())
    assert r.mean_thickness_um == pytest.approx(mean)
    assert r.std_um == pytest.approx(std)
    assert r.cov == pytest.approx(std / mean)
    assert r.coverage == pytest.approx(w[x >= 25.0].sum() / w.sum())
    assert r.min_um == 10.0 and r.max_um == 50.0
    assert r.overspray == pytest.approx(0.75)
    assert len(r.uncovered) == 2
    big = r.uncovered[0]
    low2 = hole2 & paintable
    areas = sorted([area[hole1].sum(), area[low2].sum()], reverse=True)
    assert big.area == pytest.approx(areas[0]) and r.uncovered[1].area == pytest.approx(areas[1])
    c1 = [u for u in r.uncovered if u.count == hole1.sum()][0]
    np.testing.assert_allclose(c1.centroid, [0.02, 0.02, 0.0], atol=1e-12)
    json.dumps(r.to_report_dict())


def test_coverage_is_over_the_faceable_surface_not_only_the_footprint():
    """A path that painted its footprint fully but left half the faceable surface bare reports
    coverage 0.5 (and footprint coverage 1.0), with the bare half as the uncovered region."""
    g = np.arange(0.0, 0.2, 0.005)
    X, Y = np.meshgrid(g, g)
    pts = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    left = pts[:, 0] < 0.1
    th = np.where(left, 50.0, 0.0)
    area = np.full(len(pts), 2.5e-5)
    r = compute_metrics(points=pts, normals=nrm, thickness_um=th, area=area, paintable=left,
                        faceable=np.ones(len(pts), bool), target_thickness_um=50.0, emitted_volume=1.0,
                        spray_time_s=1.0, n_samples=1, model="test")
    assert r.footprint_coverage == pytest.approx(1.0)
    assert r.coverage == pytest.approx(area[left].sum() / area.sum())
    assert r.cov == pytest.approx(0.0)  # film statistics stay over the footprint
    assert len(r.uncovered) == 1 and r.uncovered_area == pytest.approx(area[~left].sum())
    np.testing.assert_allclose(r.uncovered[0].centroid[:2], [0.1475, 0.0975], atol=1e-9)
    rep = r.to_report_dict()
    assert rep["coverage"] == r.coverage and rep["footprint_coverage"] == 1.0


def test_thickness_ply_roundtrip(tmp_path, raster, grid):
    s = SpraySettings()
    T, t, spray = raster(0.1, 0.06, z0=0.0, standoff=0.15, spacing=0.05, speed=0.2, lead=0.03)
    pts, nrm = grid(0.1, 0.06, 0.01)
    r = simulate(T, t, spray, pts, nrm, s, standoff=0.15, point_area=1e-4)
    out = write_thickness_ply(tmp_path / "thickness.ply", r)
    raw = out.read_bytes()
    head, body = raw.split(b"end_header\n", 1)
    assert b"property float thickness_um" in head and f"element vertex {len(pts)}".encode() in head
    rec = np.frombuffer(
        body, dtype=np.dtype([("xyz", "<f4", 3), ("n", "<f4", 3), ("rgb", "u1", 3), ("th", "<f4"), ("p", "u1")])
    )
    np.testing.assert_allclose(rec["xyz"], pts, atol=1e-6)
    np.testing.assert_allclose(rec["th"], r.thickness_um, rtol=1e-6)
    np.testing.assert_array_equal(np.load(tmp_path / "thickness.npy"), r.thickness_um)
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(out))
    assert len(pc.points) == len(pts) and pc.has_colors()


def test_plot_writes_png(tmp_path, raster, grid):
    from paintopt.viz.plot_paint import plot_thickness

    T, t, spray = raster(0.1, 0.06, z0=0.0, standoff=0.15, spacing=0.05, speed=0.2, lead=0.0)
    pts, nrm = grid(0.14, 0.1, 0.005)
    r = simulate(T, t, spray, pts, nrm, SpraySettings(), standoff=0.15, point_area=2.5e-5)
    p = plot_thickness(r, tmp_path / "plots" / "thickness.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

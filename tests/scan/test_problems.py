"""The shipped problems: they load, their parts sit in the UR5's paintable zone, the sensor sees them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.problem import load_problem
from paintopt.scan import make_part, scene_meshes
from paintopt.scan.lidar import RaycastScene
from paintopt.scan.report import visible_samples

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
WITH_PART = ["default", "flat_panel", "flat_panel_holes", "drum", "box", "hood", "mesh_part"]


@pytest.mark.parametrize("name", WITH_PART)
def test_part_placement_and_visibility(name):
    pr = load_problem(PROBLEMS / f"{name}.yaml")
    part = make_part(pr.scene.part)
    lo, hi = part.bounds()
    table = pr.scene.table.height
    assert lo[2] == pytest.approx(table, abs=1e-6)  # resting on the table top
    assert 0.35 <= (lo[0] + hi[0]) / 2 <= 0.6 and abs((lo[1] + hi[1]) / 2) < 0.05
    assert 0.25 <= max(hi[0] - lo[0], hi[1] - lo[1]) <= 0.46
    assert hi[2] - table <= 0.15 + 1e-9  # top within a tool-down standoff + gun of the table
    # on the table, in the crop box
    cx, cy = pr.scene.table.center
    sx, sy = pr.scene.table.size
    assert cx - sx / 2 < lo[0] and hi[0] < cx + sx / 2 and cy - sy / 2 < lo[1] and hi[1] < cy + sy / 2
    cb = pr.scan.crop_box
    assert np.all(lo[:2] > np.array(cb.min[:2])) and np.all(hi < np.array(cb.max))
    # the sensor sees most of the part's top
    s, n, _, vis = visible_samples(part, pr.scene.sensor, RaycastScene(scene_meshes(pr)), spacing=0.01)
    up = (s[:, 2] > hi[2] - 0.01) & (n[:, 2] > 0.5)
    assert vis[up].mean() > 0.9


def test_mesh_part_file_is_a_closed_outward_mesh():
    pr = load_problem(PROBLEMS / "mesh_part.yaml")
    m = make_part(pr.scene.part).mesh()
    edges = np.sort(m.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every edge shared by two triangles
    v = m.vertices[m.triangles]
    volume = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
    # L bracket: 0.285 x 0.015 plate + 0.015 x 0.04 flange, 0.2 deep; positive = outward winding
    assert volume == pytest.approx((0.285 * 0.015 + 0.015 * 0.04) * 0.2, rel=1e-6)


def test_real_scan_problem_has_no_part():
    pr = load_problem(PROBLEMS / "real_scan.yaml")
    assert pr.scene.part is None and pr.scan.file.name == "sine_panel_frame.npy"

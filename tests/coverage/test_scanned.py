"""plan() on clouds from the scan lane's simulated lidar (noise, voxel grid, estimated normals),
checked against the true analytic surfaces of problems/flat_panel.yaml and problems/drum.yaml."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.coverage import plan
from paintopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]


def _truth(problem):
    part = problem.scene.part
    x0, y0, z0 = part.pose.xyz
    if part.kind == "flat_panel":
        hx, hy = part.size[0] / 2, part.size[1] / 2
        top = z0 + part.thickness

        def closest(p):
            q = p.copy()
            q[:, 2] = top
            return q, np.tile([0.0, 0.0, 1.0], (len(p), 1))

        def interior(p, margin):
            return (np.abs(p[:, 0] - x0) < hx - margin) & (np.abs(p[:, 1] - y0) < hy - margin)

    else:  # cylinder along x, resting on z0
        r, hl = part.radius, part.length / 2
        c = np.array([y0, z0 + r])

        def closest(p):
            d = p[:, 1:] - c
            n2 = d / np.linalg.norm(d, axis=1, keepdims=True)
            q = p.copy()
            q[:, 1:] = c + r * n2
            return q, np.c_[np.zeros(len(p)), n2]

        def interior(p, margin):
            return np.abs(p[:, 0] - x0) < hl - margin

    return closest, interior


@pytest.mark.parametrize("name", ["flat_panel", "drum"])
def test_scanned_part_standoff_and_axis(name, on_poses):
    scan_mod = pytest.importorskip("paintopt.scan.pipeline")
    problem = load_problem(ROOT / "problems" / f"{name}.yaml")
    cloud = scan_mod.scan(problem)
    cov = problem.coverage
    tp = plan(cloud, cov, problem.spray)
    closest, interior = _truth(problem)
    m = on_poses(tp)
    pos, axis = tp.positions[m], tp.axes[m]
    q, nq = closest(pos + cov.standoff * axis)
    # the scan's normals are bent within ~2 cm of an edge and near a drum's silhouette (where the
    # outermost strokes of a small drum sit): judge those separately, with a looser bound
    rn = np.asarray(tp.info.raster_normal)
    inner = interior(q, 0.02) & (nq @ rn > np.cos(np.radians(50.0)))
    err = np.abs(np.linalg.norm(pos - q, axis=1) - cov.standoff)
    ang = np.degrees(np.arccos(np.clip((-axis * nq).sum(axis=1), -1, 1)))
    assert inner.sum() > 50
    assert err.max() <= 3e-3 and np.percentile(err, 95) <= 1e-3, (err.max(), np.percentile(err, 95))
    assert np.percentile(ang[inner], 95) <= 3.0 and ang[inner].max() <= 6.0, (
        np.percentile(ang[inner], 95),
        ang[inner].max(),
    )
    # edges and silhouettes: a sanity bound only (known weakness, see the coverage report)
    assert ang.max() <= 15.0, ang.max()

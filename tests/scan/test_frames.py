"""Scans and meshes in any frame: scan.transform with axis conventions, meshes resting on the
table after rotation, every part cluster kept (and clutter reported)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.problem import Clustering, MeshPart, ScanTransform, parse_problem
from paintopt.scan import make_part, scan
from paintopt.scan import preprocess as pp

ROOT = Path(__file__).resolve().parents[2]


def test_optical_axes_by_hand():
    """A camera looking along world +x, level: its optical z is world x, its optical x (right)
    is world -y, its optical y (down) is world -z."""
    T = ScanTransform(xyz=(1.0, 2.0, 3.0), axes="optical").matrix()
    p = np.array([[0.1, 0.2, 0.5]])  # right 0.1, down 0.2, ahead 0.5
    w = p @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(w, [[1.5, 1.9, 2.8]], atol=1e-12)


def test_transform_is_rpy_then_axes_then_scale():
    t = ScanTransform(xyz=(0.2, -0.1, 0.9), rpy=(10.0, 34.75, 170.0), scale=0.001, axes="optical")
    axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: optical x, y, z in body
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [10.0, 34.75, 170.0], degrees=True).as_matrix()  # fixed axes: Rz Ry Rx
    p_mm = np.random.default_rng(0).normal(0, 300, (50, 3))
    want = (R @ axes @ (0.001 * p_mm).T).T + [0.2, -0.1, 0.9]
    T = t.matrix()
    np.testing.assert_allclose(p_mm @ T[:3, :3].T + T[:3, 3], want, atol=1e-12)


def test_scan_file_in_the_optical_frame_matches_the_cloud_moved_by_hand(tmp_path):
    """The same points, once given in the world and once in a camera's optical frame (in mm) with
    the transform that puts them back: the scan stage returns the same cloud."""
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.1, 0.1, (4000, 2))
    world = np.column_stack([xy[:, 0] + 0.45, xy[:, 1], 0.35 + 0.02 * np.sin(20 * xy[:, 0])])
    cam = ScanTransform(xyz=(1.0, 0.1, 0.8), rpy=(0.0, 35.0, 180.0), scale=0.001, axes="optical")
    T = cam.matrix()
    file_pts = np.linalg.solve(T[:3, :3], (world - T[:3, 3]).T).T  # world -> file, by inverting
    np.save(tmp_path / "w.npy", world)
    np.save(tmp_path / "c.npy", file_pts)
    off = {"voxel_size": None, "outlier_removal": {"enabled": False}, "plane_removal": {"enabled": False},
           "cluster": {"enabled": False}}
    a = scan(parse_problem({"name": "a", "scene": {}, "scan": {"source": "file", "file": "w.npy",
                                                                 "file_frame": "world", **off}}, base_dir=tmp_path))
    b = scan(
        parse_problem(
            {
                "name": "b",
                "scene": {},
                "scan": {"source": "file", "file": "c.npy", "transform": cam.model_dump(), **off},
            },
            base_dir=tmp_path,
        )
    )
    np.testing.assert_allclose(b.points, a.points, atol=1e-9)
    np.testing.assert_allclose(b.sensor_origin, [1.0, 0.1, 0.8])
    assert np.all(b.normals @ np.array([0.0, 0.0, 1.0]) > 0.5)  # oriented toward the camera (above)


def test_transform_and_file_frame_together_are_refused():
    from paintopt.exceptions import ProblemError

    with pytest.raises(ProblemError, match="scan.file_frame: give either file_frame or transform"):
        parse_problem({"name": "t", "scene": {}, "scan": {"source": "file", "file": "x.npy", "file_frame": "world",
                                                          "transform": {"axes": "optical"}}})


@pytest.mark.parametrize("rpy", [(90.0, 0.0, 0.0), (0.0, 90.0, 30.0), (35.0, -20.0, 75.0)])
def test_rotated_mesh_rests_on_the_table(rpy):
    spec = MeshPart(kind="mesh", file=ROOT / "problems" / "parts" / "bracket.stl", scale=1.0,
                    pose={"xyz": (0.45, -0.05, 0.3), "rpy": rpy})
    part = make_part(spec)
    v = part.mesh().vertices
    assert v[:, 2].min() == pytest.approx(0.3, abs=1e-9)
    lo, hi = v.min(axis=0), v.max(axis=0)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, [0.45, -0.05], atol=1e-9)


def _blob(center, n, rng, r=0.02):
    return np.asarray(center) + rng.normal(0, r / 3, (n, 3))


def test_every_part_cluster_is_kept_and_clutter_reported():
    rng = np.random.default_rng(0)
    pts = np.vstack([_blob([0, 0, 0], 1500, rng), _blob([0.3, 0, 0], 900, rng), _blob([0, 0.4, 0], 20, rng, 0.005)])
    mask, infos, noise = pp.part_clusters(pts, Clustering(eps=0.012, min_points=5))
    assert mask[:2400].all() and not mask[2400:].any()
    kept = [c for c in infos if c.kept]
    assert [c.points for c in kept] == [1500, 900]
    dropped = [c for c in infos if not c.kept]
    assert len(dropped) == 1 and dropped[0].points == 20
    np.testing.assert_allclose(dropped[0].centroid, [0, 0.4, 0], atol=0.01)
    only = pp.part_clusters(pts, Clustering(eps=0.012, min_points=5, keep="largest"))[0]
    assert only[:1500].all() and not only[1500:].any()


def test_outward_orientation_of_a_cloud_from_all_round():
    """Points all over a sphere with random normal signs (a merged multi-view cloud): ``outward``
    points every normal away from the centre, as the analytic normal does."""
    from paintopt.problem import NormalSettings
    from paintopt.scan.normals import estimate_normals

    rng = np.random.default_rng(3)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = np.array([0.45, 0.0, 0.45]) + (0.1 + rng.normal(0, 3e-4, (3000, 1))) * d
    settings = NormalSettings(orient="outward", radius=0.03)
    n, _ = estimate_normals(pts, settings, sensor_origin=np.array([0.45, 0.0, 0.45]))
    cos = np.sum(n * d, axis=1)
    assert np.mean(cos > 0.9) > 0.98
    # the sensor rule from the centre would point every normal inward
    n_in, _ = estimate_normals(pts, NormalSettings(radius=0.03), sensor_origin=np.array([0.45, 0.0, 0.45]))
    assert np.mean(np.sum(n_in * d, axis=1) < -0.9) > 0.98

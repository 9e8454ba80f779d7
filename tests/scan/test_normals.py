"""Normals: PCA against Open3D and analytic surfaces, orientation, curvature, robust edges."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.problem import NormalSettings
from paintopt.scan import normals as nm


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1)))


def test_sym3_eigvals_matches_numpy():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(500, 3, 3))
    C = A @ A.transpose(0, 2, 1)
    C[:5] = np.diag([1.0, 1.0, 1.0])  # repeated eigenvalues
    np.testing.assert_allclose(nm.sym3_eigvals(C), np.linalg.eigvalsh(C), atol=1e-9)


def test_pca_matches_open3d():
    import open3d as o3d

    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.1, 0.1, (2, 3000))
    p = np.stack([x, y, 0.3 * x**2 - 0.2 * y + 0.2 * x * y], 1) + rng.normal(0, 2e-4, (3000, 3))
    nbr = nm.neighbours(p, 0.02, 30)
    n, curv = nm.pca(p, nbr)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.02, max_nn=30))
    ref = np.asarray(pcd.normals)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", n, ref)), 1.0, atol=1e-6)
    pcd.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(radius=0.02, max_nn=30))
    ev = np.linalg.eigvalsh(np.asarray(pcd.covariances))
    np.testing.assert_allclose(curv, ev[:, 0] / ev.sum(axis=1), atol=1e-6)


def test_sphere_normals_oriented_to_sensor_and_curvature():
    rng = np.random.default_rng(2)
    R = 0.1
    d = rng.normal(size=(8000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d[:, 2] > 0.2]  # the cap a sensor above sees
    p = R * d
    noisy = p + rng.normal(0, 5e-4, p.shape)
    s = NormalSettings(radius=0.02, max_nn=30, robust_iterations=1, smoothing_iterations=1)
    n, curv = nm.estimate_normals(noisy, s, sensor_origin=np.array([0, 0, 1.0]))
    err = _angle_deg(n, d)
    assert np.median(err) < 2.0 and err.max() < 12.0  # outward (toward the sensor) and accurate
    # surface variation of a sphere patch of radius r: about r^2 / (8 R^2) ... well above a plane's
    flat = np.stack([rng.uniform(-0.1, 0.1, 5000), rng.uniform(-0.1, 0.1, 5000), np.zeros(5000)], 1)
    _, c_flat = nm.estimate_normals(flat, s, sensor_origin=np.array([0, 0, 1.0]))
    assert np.median(c_flat) < 1e-9 < np.median(curv)
    assert curv.max() <= 1 / 3 and curv.min() >= 0


def test_orientation_toward_sensor():
    n = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]])
    p = np.zeros((3, 3))
    out = nm.orient_toward(n, p, np.array([0.0, -1.0, 1.0]))
    np.testing.assert_allclose(out[:, 2], [1, 1, 0])
    np.testing.assert_allclose(out[2], [1, 0, 0])  # perpendicular: left as is


def _edge_cloud(rng, noise=5e-4):
    # a block's top (z = 0) and its front face (y = 0, z < 0) meeting at a 90 deg edge along x
    top = np.stack([rng.uniform(-0.1, 0.1, 6000), rng.uniform(0, 0.1, 6000), np.zeros(6000)], 1)
    side = np.stack([rng.uniform(-0.1, 0.1, 3000), np.zeros(3000), rng.uniform(-0.05, 0, 3000)], 1)
    p = np.vstack([top, side]) + rng.normal(0, noise, (9000, 3))
    truth = np.vstack([np.tile([0, 0, 1.0], (6000, 1)), np.tile([0, -1.0, 0], (3000, 1))])
    return p, truth


def test_robust_refit_fixes_normals_near_edges():
    rng = np.random.default_rng(3)
    p, truth = _edge_cloud(rng)
    o = np.array([0.0, -1.0, 1.0])
    plain = NormalSettings(radius=0.02, max_nn=30, robust_iterations=0, smoothing_iterations=0)
    robust = NormalSettings(radius=0.02, max_nn=30, robust_iterations=1, smoothing_iterations=0)
    e_plain = _angle_deg(nm.estimate_normals(p, plain, sensor_origin=o)[0], truth)
    e_rob = _angle_deg(nm.estimate_normals(p, robust, sensor_origin=o)[0], truth)
    d = np.maximum(np.abs(p[:, 1]), np.abs(p[:, 2]))  # distance to the edge
    band = (d > 0.002) & (d < 0.006)  # about half a neighbourhood radius from the edge
    assert np.median(e_rob[band]) < 0.85 * np.median(e_plain[band])
    far = d > 0.01  # at the price of a little more noise on open faces
    assert np.median(e_rob[far]) < 1.25 * np.median(e_plain[far])


def test_smoothing_lowers_noise_and_keeps_edges():
    rng = np.random.default_rng(4)
    p, truth = _edge_cloud(rng, noise=1.5e-3)
    o = np.array([0.0, -1.0, 1.0])
    base = dict(radius=0.02, max_nn=30, robust_iterations=1)
    e0 = _angle_deg(nm.estimate_normals(p, NormalSettings(**base, smoothing_iterations=0), sensor_origin=o)[0], truth)
    e2 = _angle_deg(nm.estimate_normals(p, NormalSettings(**base, smoothing_iterations=2), sensor_origin=o)[0], truth)
    far = np.maximum(np.abs(p[:, 1]), np.abs(p[:, 2])) > 0.02
    assert np.median(e2[far]) < 0.7 * np.median(e0[far])
    # edge-preserving: with an unlimited angle the edge would be rounded much more
    e_blur = _angle_deg(
        nm.estimate_normals(
            p, NormalSettings(**base, smoothing_iterations=2, smoothing_max_angle_deg=180), sensor_origin=o
        )[0],
        truth,
    )
    near = ~far
    assert np.percentile(e2[near], 90) < np.percentile(e_blur[near], 90)


def test_shared_knn_path_equals_own_search():
    from paintopt.scan.preprocess import KNN

    rng = np.random.default_rng(5)
    p, _ = _edge_cloud(rng)
    s = NormalSettings()
    o = np.array([0.0, -1.0, 1.0])
    a, ca = nm.estimate_normals(p, s, sensor_origin=o)
    b, cb = nm.estimate_normals(p, s, sensor_origin=o, knn=KNN.query(p, 40))
    np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(ca, cb, atol=1e-12)


@pytest.mark.parametrize("n_pts", [1, 2])
def test_degenerate_tiny_clouds_do_not_crash(n_pts):
    p = np.random.default_rng(6).normal(size=(n_pts, 3))
    n, c = nm.estimate_normals(p, NormalSettings(), sensor_origin=np.array([0, 0, 5.0]))
    assert n.shape == (n_pts, 3) and np.all(np.isfinite(n)) and np.all(np.isfinite(c))


def _brute_pca(p, i, radius, max_nn):
    """Normal and surface variation of point i from a full distance sort and numpy's eigh (float64)."""
    d = np.linalg.norm(p - p[i], axis=1)
    order = np.argsort(d, kind="stable")[:max_nn]
    nb = p[order[d[order] <= radius]]
    w, v = np.linalg.eigh(np.cov(nb.T, bias=True))
    return v[:, 0], w[0] / w.sum()


def test_blocked_pca_matches_brute_force_at_block_edges():
    rng = np.random.default_rng(7)
    p, _ = _edge_cloud(rng)
    s = NormalSettings(robust_iterations=0, smoothing_iterations=0)
    n, c = nm.estimate_normals(p, s, sensor_origin=np.array([0.0, -1.0, 1.0]), chunk=64)
    for i in (0, 63, 64, 65, 127, 128, 4095, 6000, len(p) - 1):  # first/last rows of blocks
        ref_n, ref_c = _brute_pca(p, i, s.radius, s.max_nn)
        assert abs(abs(n[i] @ ref_n) - 1.0) < 1e-6  # float32 offsets: ~1e-7 relative
        assert c[i] == pytest.approx(ref_c, abs=1e-6)


@pytest.mark.parametrize("shared_knn", [False, True])
def test_chunk_size_does_not_change_normals(shared_knn):
    from paintopt.scan.preprocess import KNN

    rng = np.random.default_rng(8)
    p, _ = _edge_cloud(rng)
    s = NormalSettings(robust_iterations=2, smoothing_iterations=2)
    o = np.array([0.0, -1.0, 1.0])
    knn = KNN.query(p, 30) if shared_knn else None
    ref_n, ref_c = nm.estimate_normals(p, s, sensor_origin=o, knn=knn, chunk=len(p))  # one block
    for chunk in (1000, 333, 7):
        n, c = nm.estimate_normals(p, s, sensor_origin=o, knn=knn, chunk=chunk)
        np.testing.assert_array_equal(n, ref_n)
        np.testing.assert_array_equal(c, ref_c)


def test_smoothing_blocks_read_the_previous_pass():
    # independent reference: each pass averages the in-cone neighbour normals of the PREVIOUS pass
    rng = np.random.default_rng(9)
    n0 = rng.normal(size=(50, 3)) + [0, 0, 4.0]
    n0 /= np.linalg.norm(n0, axis=1, keepdims=True)
    nbr = np.stack([rng.permutation(51)[:6] for _ in range(50)])  # 50 = empty slot
    cos_max = np.cos(np.radians(30.0))
    ref = n0.copy()
    for _ in range(3):
        prev = ref.copy()
        for i in range(50):
            nb = [prev[j] for j in nbr[i] if j < 50 and prev[j] @ prev[i] >= cos_max]
            s = np.sum(nb, axis=0) if nb else np.zeros(3)
            ref[i] = s / np.linalg.norm(s) if np.linalg.norm(s) > 1e-12 else prev[i]
    for chunk in (50, 8, 1):
        np.testing.assert_allclose(nm.smooth_normals(n0, nbr, 3, 30.0, chunk=chunk), ref, atol=1e-6)

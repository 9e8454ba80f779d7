"""Preprocessing steps on synthetic clouds with known answers (and Open3D as an independent check)."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.exceptions import ScanError
from paintopt.problem import Clustering, CropBox, OutlierRemoval, PlaneRemoval, Pose
from paintopt.scan import preprocess as pp


def _grid(x0, x1, y0, y1, z, step, rng, noise=0.0005):
    x, y = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.stack([x.ravel(), y.ravel(), z + rng.normal(0, noise, x.size)], 1)


def test_finite_drops_nan_and_flattens():
    a = np.ones((3, 4, 3))
    a[0, 0] = np.nan
    a[2, 3, 1] = np.inf
    assert pp.finite(a).shape == (10, 3)


def test_transform_round_trip_and_known_value():
    T = Pose(xyz=(1.0, 2.0, 3.0), rpy=(10.0, -20.0, 30.0)).matrix()
    p = np.random.default_rng(0).normal(size=(100, 3))
    np.testing.assert_allclose(pp.transform(pp.transform(p, T), np.linalg.inv(T)), p, atol=1e-12)
    Tz = Pose(xyz=(1.0, 0.0, 0.0), rpy=(0.0, 0.0, 90.0)).matrix()
    np.testing.assert_allclose(pp.transform(np.array([[1.0, 0.0, 0.0]]), Tz), [[1.0, 1.0, 0.0]], atol=1e-12)


def test_crop_box_bounds_inclusive():
    p = np.array([[0, 0, 0], [1, 1, 1], [1.0001, 0.5, 0.5], [0.5, 0.5, -0.1]], float)
    m = pp.crop(p, CropBox(min=(0, 0, 0), max=(1, 1, 1)))
    assert m.tolist() == [True, True, False, False]


def test_voxel_downsample_centroids():
    # two points in voxel (0,0,0), one in (1,0,0), three in (0,0,-1) for a 1 cm voxel
    p = np.array(
        [
            [0.001, 0.002, 0.003],
            [0.009, 0.008, 0.007],
            [0.015, 0.005, 0.005],
            [0.001, 0.001, -0.001],
            [0.003, 0.003, -0.003],
            [0.005, 0.005, -0.008],
        ]
    )
    out = pp.voxel_downsample(p, 0.01)
    expected = np.array([[0.005, 0.005, 0.005], [0.015, 0.005, 0.005], [0.003, 0.003, -0.004]])
    assert len(out) == 3
    for e in expected:
        assert np.min(np.linalg.norm(out - e, axis=1)) < 1e-12


def test_voxel_matches_brute_force_grouping():
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.05, 0.05, (3000, 3))
    groups: dict[tuple[int, int, int], list[np.ndarray]] = {}
    for q in p:
        groups.setdefault(tuple(int(v) for v in np.floor(q / 0.01)), []).append(q)
    ref = np.array(sorted(np.mean(g, axis=0).tolist() for g in groups.values()))
    ours = np.array(sorted(pp.voxel_downsample(p, 0.01).tolist()))
    np.testing.assert_allclose(ours, ref, atol=1e-12)


def test_statistical_outliers_match_open3d():
    import open3d as o3d

    rng = np.random.default_rng(4)
    plane = _grid(0, 0.3, 0, 0.3, 0.0, 0.004, rng)
    far = rng.uniform([0, 0, 0.05], [0.3, 0.3, 0.2], (40, 3))
    p = np.vstack([plane, far])
    s = OutlierRemoval(nb_neighbors=20, std_ratio=2.0)
    keep = pp.remove_statistical_outliers(p, s)
    _, idx = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).remove_statistical_outlier(20, 2.0)
    ref = np.zeros(len(p), bool)
    ref[np.asarray(idx)] = True
    assert np.array_equal(keep, ref)
    assert not keep[len(plane):].any()  # every far point goes
    # the shared-KNN path gives the same answer
    assert np.array_equal(pp.remove_statistical_outliers(p, s, knn=pp.KNN.query(p, 30)), keep)


@pytest.mark.parametrize("ransac_n", [3, 6])
def test_plane_removal_keeps_flat_panel_top(ransac_n):
    rng = np.random.default_rng(5)
    table = _grid(0.1, 0.9, -0.4, 0.4, 0.3, 0.006, rng)
    inside = (np.abs(table[:, 0] - 0.5) < 0.2) & (np.abs(table[:, 1]) < 0.15)
    table = table[~inside]  # hidden under the panel
    ground = _grid(-0.2, 1.2, -0.8, 0.8, 0.0, 0.015, rng)
    panel = _grid(0.3, 0.7, -0.15, 0.15, 0.32, 0.0025, rng)  # 2 cm thick panel: its top is the largest plane
    p = np.vstack([table, ground, panel])
    lab = np.repeat([0, 1, 2], [len(table), len(ground), len(panel)])
    assert len(panel) > max(len(table), len(ground))
    res = pp.remove_planes(
        p, PlaneRemoval(max_planes=2, min_inlier_ratio=0.1, ransac_n=ransac_n), table_height=0.3, seed=0
    )
    assert res.keep[lab == 2].mean() > 0.99  # the panel top is kept
    assert res.keep[lab == 0].mean() < 0.01 and res.keep[lab == 1].mean() < 0.01
    assert len(res.removed) == 2
    assert any("above the table top" in why for _, why in res.rejected)
    zs = sorted(-m[3] / m[2] for m in res.removed)
    assert zs == pytest.approx([0.0, 0.3], abs=1e-3)


def test_plane_removal_drops_points_below_the_table():
    rng = np.random.default_rng(6)
    table = _grid(0.1, 0.9, -0.4, 0.4, 0.3, 0.006, rng)
    front = np.stack([rng.uniform(0.1, 0.9, 2000), np.full(2000, -0.4), rng.uniform(0.0, 0.29, 2000)], 1)  # table side
    part = _grid(0.4, 0.6, -0.1, 0.1, 0.35, 0.004, rng)
    p = np.vstack([table, front, part])
    res = pp.remove_planes(p, PlaneRemoval(max_planes=1), table_height=0.3)
    assert not res.keep[len(table) : len(table) + 2000].any()
    assert res.keep[-len(part) :].all()


def test_plane_removal_small_plane_left_alone():
    rng = np.random.default_rng(7)
    blob = rng.normal([0.5, 0, 0.4], 0.02, (3000, 3))
    table = _grid(0.45, 0.55, -0.05, 0.05, 0.3, 0.01, rng)  # 100 points: < 10 %
    res = pp.remove_planes(np.vstack([blob, table]), PlaneRemoval(min_inlier_ratio=0.1), table_height=0.3)
    assert res.removed == () and res.keep.all()


def _two_blobs(rng):
    a = rng.normal([0, 0, 0], 0.01, (1500, 3))
    b = rng.normal([0.2, 0, 0], 0.01, (600, 3))
    noise = rng.uniform(-0.3, 0.5, (30, 3))
    return np.vstack([a, b, noise])


def test_dbscan_matches_open3d():
    import open3d as o3d

    p = _two_blobs(np.random.default_rng(8))
    ours = pp.dbscan(p, 0.01, 10)
    ref = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).cluster_dbscan(0.01, 10))
    # same partition up to label names
    assert np.array_equal(ours < 0, ref < 0)
    pairs = set(zip(ours[ours >= 0].tolist(), ref[ref >= 0].tolist(), strict=True))
    assert len(pairs) == len(set(ours[ours >= 0].tolist())) == len(set(ref[ref >= 0].tolist()))


def test_dbscan_knn_graph_agrees_with_exact():
    p = _two_blobs(np.random.default_rng(9))
    exact = pp.dbscan(p, 0.006, 10)
    approx = pp.dbscan_knn(pp.KNN.query(p, 30), 0.006, 10)
    assert np.mean((exact >= 0) == (approx >= 0)) > 0.995
    assert len(set(exact[exact >= 0])) == len(set(approx[approx >= 0]))


def test_largest_cluster_and_error():
    rng = np.random.default_rng(10)
    p = _two_blobs(rng)
    m, n = pp.largest_cluster(p, Clustering(eps=0.01, min_points=10))
    assert n == 2
    assert m[:1500].mean() > 0.95 and not m[1500:].any()
    sparse = rng.uniform(0, 10, (50, 3))
    with pytest.raises(
        ScanError, match=r"clustering: no DBSCAN cluster of >= 10 points within eps = 0.01 m among 50 points"
    ):
        pp.largest_cluster(sparse, Clustering(eps=0.01, min_points=10))


def test_knn_subset_remaps():
    p = np.random.default_rng(11).uniform(0, 1, (200, 3))
    knn = pp.KNN.query(p, 8)
    keep = np.ones(200, bool)
    keep[::3] = False
    sub = knn.subset(keep)
    ref = pp.KNN.query(p[keep], 8)
    # every listed neighbour of the subset is one of the true nearest neighbours of that subset
    m = int(keep.sum())
    for i in range(0, m, 17):
        ours = set(sub.idx[i][sub.idx[i] < m].tolist())
        assert ours.issubset(set(ref.idx[i].tolist()))


def _brute_knn(p, k):
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    order = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(d, order, axis=1), order


def test_knn_query_blocks_match_brute_force():
    p = np.random.default_rng(12).uniform(0, 1, (300, 3))
    ref_d, ref_i = _brute_knn(p, 9)
    for chunk in (300, 64, 7):
        knn = pp.KNN.query(p, 9, chunk=chunk)
        assert knn.idx.dtype == np.int32
        np.testing.assert_allclose(knn.dist, ref_d, atol=1e-12)
        np.testing.assert_array_equal(knn.idx, ref_i)
    small = pp.KNN.query(p[:4], 9, chunk=3)  # fewer points than k: empty slots hold N, inf
    assert np.all(small.idx[:, 4:] == 4) and np.all(np.isinf(small.dist[:, 4:]))


def test_knn_subset_blocks_equal_a_direct_remap():
    rng = np.random.default_rng(13)
    p = rng.uniform(0, 1, (250, 3))
    knn = pp.KNN.query(p, 8)
    keep = rng.uniform(size=250) > 0.4
    new_of = {int(o): j for j, o in enumerate(np.flatnonzero(keep))}
    m = len(new_of)
    ref_i = np.array([[new_of.get(int(o), m) for o in knn.idx[r]] for r in np.flatnonzero(keep)])
    ref_d = np.where(ref_i < m, knn.dist[keep], np.inf)
    for chunk in (250, 16, 5):
        sub = knn.subset(keep, chunk=chunk)
        np.testing.assert_array_equal(sub.idx, ref_i)
        np.testing.assert_array_equal(sub.dist, ref_d)


def test_outlier_blocks_match_brute_force_rule():
    rng = np.random.default_rng(14)
    p = np.vstack([_grid(0, 0.2, 0, 0.2, 0.0, 0.01, rng), rng.uniform(-0.3, 0.5, (30, 3))])
    s = OutlierRemoval(nb_neighbors=10, std_ratio=1.0)
    d, _ = _brute_knn(p, 11)
    mean_d = d[:, 1:].mean(axis=1)
    ref = mean_d <= mean_d.mean() + 1.0 * mean_d.std(ddof=1)
    knn = pp.KNN.query(p, 12)
    for chunk in (len(p), 50, 3):
        np.testing.assert_array_equal(pp.remove_statistical_outliers(p, s, knn=knn, chunk=chunk), ref)


def _dbscan_knn_reference(knn, eps, min_points):
    """Plain-Python DBSCAN on the kNN graph: clusters numbered by their lowest core point; a
    border point joins the cluster of its farthest core neighbour within eps."""
    n = len(knn.idx)
    nbrs = [[int(j) for j, d in zip(knn.idx[i], knn.dist[i], strict=True) if j < n and d <= eps] for i in range(n)]
    core = [len(v) >= min_points for v in nbrs]
    adj = [set() for _ in range(n)]
    for i in range(n):
        for j in nbrs[i]:
            if core[i] and core[j]:
                adj[i].add(j)
                adj[j].add(i)
    labels = [-1] * n
    c = 0
    for i in range(n):
        if core[i] and labels[i] < 0:
            stack, labels[i] = [i], c
            while stack:
                for j in adj[stack.pop()]:
                    if labels[j] < 0:
                        labels[j] = c
                        stack.append(j)
            c += 1
    for i in range(n):
        if not core[i]:
            cn = [j for j in nbrs[i] if core[j]]
            if cn:
                labels[i] = labels[cn[-1]]
    return np.array(labels)


def test_dbscan_knn_blocks_match_reference():
    rng = np.random.default_rng(15)
    p = np.vstack([_two_blobs(rng)[::4], rng.uniform(-0.05, 0.15, (60, 3))])
    knn = pp.KNN.query(p, 12)
    ref = _dbscan_knn_reference(knn, 0.008, 6)
    assert len(set(ref[ref >= 0])) >= 2 and (ref < 0).any()  # clusters, border and noise all occur
    for chunk in (len(p), 37, 4):
        np.testing.assert_array_equal(pp.dbscan_knn(knn, 0.008, 6, chunk=chunk), ref)

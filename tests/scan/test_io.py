"""Point-cloud files: every format round-trips; bad files raise ScanError naming the cause."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.exceptions import ScanError
from paintopt.scan.io import load_cloud, load_cloud_normals, save_cloud


@pytest.fixture
def pts():
    rng = np.random.default_rng(0)
    return rng.uniform(-1, 1, (500, 3))


@pytest.mark.parametrize("ext", [".ply", ".pcd", ".xyz", ".npy"])
def test_round_trip(tmp_path, pts, ext):
    f = save_cloud(tmp_path / f"c{ext}", pts)
    back = load_cloud(f)
    assert back.shape == pts.shape
    np.testing.assert_allclose(back, pts, atol=1e-6 if ext == ".xyz" else 1e-12)


def test_ply_normals_round_trip(tmp_path, pts):
    n = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    save_cloud(tmp_path / "c.ply", pts, n)
    p2, n2 = load_cloud_normals(tmp_path / "c.ply")
    np.testing.assert_allclose(p2, pts, atol=1e-12)
    np.testing.assert_allclose(n2, n, atol=1e-12)


def test_organized_npy_with_nan_is_kept(tmp_path):
    a = np.random.default_rng(1).normal(size=(4, 5, 3)).astype(np.float32)
    a[1, 2] = np.nan
    np.save(tmp_path / "o.npy", a)
    back = load_cloud(tmp_path / "o.npy")
    assert back.shape == (4, 5, 3)
    assert np.isnan(back[1, 2]).all() and np.isfinite(back[0]).all()


def test_pcd_with_nan_is_kept(tmp_path):
    # an ASCII PCD as a ROS driver writes it, NaN for no-return
    (tmp_path / "n.pcd").write_text(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n0.1 0.2 0.3\nnan nan nan\n1 2 3\n"
    )
    back = load_cloud(tmp_path / "n.pcd")
    assert back.shape == (3, 3)
    assert np.isnan(back[1]).all()
    np.testing.assert_allclose(back[[0, 2]], [[0.1, 0.2, 0.3], [1, 2, 3]], atol=1e-6)


def test_xyz_with_extra_columns_and_comments(tmp_path):
    (tmp_path / "c.xyz").write_text("# x y z intensity\n0 0 1 7\n1 2 3 9\n")
    np.testing.assert_allclose(load_cloud(tmp_path / "c.xyz"), [[0, 0, 1], [1, 2, 3]])


def test_unsupported_format(tmp_path):
    f = tmp_path / "scan.las"
    f.write_bytes(b"LASF")
    with pytest.raises(ScanError, match=r"scan\.las: unsupported point-cloud format '.las'"):
        load_cloud(f)


def test_missing_file(tmp_path):
    with pytest.raises(ScanError, match="point-cloud file not found"):
        load_cloud(tmp_path / "nope.ply")


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("empty.xyz", "", "holds no points"),
        ("short.xyz", "1 2\n3 4\n", "need at least 3 columns"),
        ("bad.xyz", "1 2 x\n", "cannot read point cloud"),
        ("bad.ply", "this is not a ply file\n", "not a PLY file"),
        ("bad.pcd", "garbage", "PCD header incomplete"),
        (
            "empty.ply",
            "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
            "property float y\nproperty float z\nend_header\n",
            "empty cloud",
        ),
    ],
)
def test_unreadable_or_empty_files(tmp_path, name, content, match):
    f = tmp_path / name
    f.write_text(content)
    with pytest.raises(ScanError, match=match) as ei:
        load_cloud(f)
    assert name in str(ei.value)


def test_npy_wrong_shape_and_dtype(tmp_path):
    np.save(tmp_path / "s.npy", np.zeros((10, 2)))
    with pytest.raises(ScanError, match=r"expected an \(N, 3\) or \(H, W, 3\) array of points, got shape \(10, 2\)"):
        load_cloud(tmp_path / "s.npy")
    np.save(tmp_path / "e.npy", np.zeros((0, 3)))
    with pytest.raises(ScanError, match="empty cloud"):
        load_cloud(tmp_path / "e.npy")
    (tmp_path / "c.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ScanError, match="cannot read point cloud"):
        load_cloud(tmp_path / "c.npy")

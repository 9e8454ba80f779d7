"""Point-cloud files: PCD, PLY, XYZ and NPY in; PLY (points + normals) and the others out.

NPY may hold an organized (H, W, 3) array or a flat (N, 3) one; NaN marks no-return cells and is
kept (the pipeline drops them and counts them).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from paintopt.exceptions import ScanError

log = logging.getLogger(__name__)

CLOUD_FORMATS = (".pcd", ".ply", ".xyz", ".npy")
#: Most points one cloud file may hold (a 1M-ray frame is a tenth of it).
MAX_POINTS = 10_000_000


def load_cloud(path: Path | str) -> np.ndarray:
    """Read a point cloud: (N, 3) or, for an organized NPY, (H, W, 3) float [m]. NaNs kept.

    Raises:
        ScanError: file missing, unsupported extension, unreadable, or holding no points.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in CLOUD_FORMATS:
        raise ScanError(
            f"{path}: unsupported point-cloud format {ext or '(no extension)'!r}; "
            f"use one of {', '.join(CLOUD_FORMATS)}",
            stage="load",
        )
    if not path.is_file():
        raise ScanError(f"{path}: point-cloud file not found", stage="load")
    try:
        if ext == ".npy":
            pts = _load_npy(path)
        elif ext == ".xyz":
            pts = _load_xyz(path)
        else:
            pts = _load_o3d(path)
    except ScanError:
        raise
    except Exception as exc:  # numpy/open3d raise many kinds on a corrupt file
        raise ScanError(f"{path}: cannot read point cloud: {exc}", stage="load") from None
    pts = np.asarray(pts)
    if not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
        raise ScanError(f"{path}: point cloud must hold real numbers, got dtype {pts.dtype}", stage="load")
    if pts.ndim not in (2, 3) or pts.shape[-1] != 3:
        raise ScanError(f"{path}: expected an (N, 3) or (H, W, 3) array of points, got shape {pts.shape}", stage="load")
    if pts.size == 0:
        raise ScanError(f"{path}: the file holds no points (empty cloud)", stage="load", n_points=0)
    if pts.size // 3 > MAX_POINTS:
        raise ScanError(f"{path}: {pts.size // 3:,} points (at most {MAX_POINTS:,})", stage="load")
    return pts.astype(float)


def _load_npy(path: Path) -> np.ndarray:
    # the header first: refuse a wrong dtype or an absurd size before reading the data
    arr = np.load(path, allow_pickle=False, mmap_mode="r")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ScanError(f"{path}: point cloud must hold real numbers, got dtype {arr.dtype}", stage="load")
    if arr.size // 3 > MAX_POINTS:
        raise ScanError(f"{path}: {arr.size // 3:,} points (at most {MAX_POINTS:,})", stage="load")
    return np.array(arr)


def _load_xyz(path: Path) -> np.ndarray:
    import warnings

    if path.stat().st_size > 40 * MAX_POINTS:
        raise ScanError(f"{path}: text file too large for {MAX_POINTS:,} points", stage="load")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty file warns; we raise our own error below
        data = np.loadtxt(path, comments="#", ndmin=2)
    if data.size == 0:
        raise ScanError(f"{path}: the file holds no points (empty cloud)", stage="load", n_points=0)
    if data.shape[1] < 3:
        raise ScanError(f"{path}: XYZ rows need at least 3 columns (x y z), got {data.shape[1]}", stage="load")
    return data[:, :3]


def _load_o3d(path: Path) -> np.ndarray:
    import open3d as o3d

    from paintopt._stdio import native_stderr_to_log

    with native_stderr_to_log("open3d"), o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pcd = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points)
    from paintopt.scan import integrity

    size = path.stat().st_size
    if len(pts) == 0 and size > 0 and _header_says_empty(path):
        raise ScanError(f"{path}: an empty cloud (its header says 0 points)", stage="load", n_points=0)
    # Open3D reads a file cut short without failing: compare with the header's own counts
    integrity.check_cloud(path, n_points=len(pts))
    if len(pts) == 0:
        raise ScanError(f"{path}: no readable points (file unreadable, corrupt or empty, {size} bytes)", stage="load",
                        n_points=0)
    return pts


def _header_says_empty(path: Path) -> bool:
    head = path.read_bytes()[:2048].decode("ascii", errors="replace").lower()
    return "element vertex 0" in head or "points 0" in head


def save_cloud(path: Path | str, points: np.ndarray, normals: np.ndarray | None = None) -> Path:
    """Write points (and normals, PLY/PCD only) to ``path``; the format follows the extension."""
    path = Path(path)
    ext = path.suffix.lower()
    pts = np.asarray(points, float)
    if ext == ".npy":
        np.save(path, pts)
    elif ext == ".xyz":
        np.savetxt(path, pts.reshape(-1, 3), fmt="%.6f")
    elif ext in (".ply", ".pcd"):
        import open3d as o3d

        flat = pts.reshape(-1, 3)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(flat))
        if normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, float).reshape(-1, 3))
        if not o3d.io.write_point_cloud(str(path), pcd, write_ascii=False):
            raise ScanError(f"{path}: cannot write point cloud", stage="save")
    else:
        raise ScanError(
            f"{path}: unsupported point-cloud format {ext!r}; use one of {', '.join(CLOUD_FORMATS)}", stage="save"
        )
    return path


def load_cloud_normals(path: Path | str) -> tuple[np.ndarray, np.ndarray | None]:
    """Points and normals (None if absent) of a PLY/PCD file, e.g. a ``cloud.ply`` we wrote."""
    import open3d as o3d

    from paintopt._stdio import native_stderr_to_log
    from paintopt.scan import integrity

    path = Path(path)
    if not path.is_file():
        raise ScanError(f"{path}: point-cloud file not found", stage="load")
    with native_stderr_to_log("open3d"), o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pcd = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pcd.points)
    if len(pts) == 0:
        raise ScanError(f"{path}: no readable points", stage="load", n_points=0)
    integrity.check_cloud(path, n_points=len(pts))
    return pts.copy(), (np.asarray(pcd.normals).copy() if pcd.has_normals() else None)

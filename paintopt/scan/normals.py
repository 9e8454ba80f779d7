"""PCA normals and curvature of a cloud, oriented toward the sensor, edge-aware and smoothed.

Normals come from PCA over hybrid neighbourhoods, the ``max_nn`` nearest points within
``radius`` (as Open3D's ``estimate_normals``; a test checks they agree); curvature is the
surface variation lambda0 / (lambda0 + lambda1 + lambda2) of each covariance (0 on a plane, 1/3
for isotropic scatter). Plain PCA tilts normals next to edges (the neighbourhood spans two faces),
so ``robust_iterations`` re-fit each plane with Tukey weights on the neighbours' plane distance.
Smoothing then replaces each normal by the mean of the neighbours' normals that lie within
``smoothing_max_angle_deg`` of it, ``smoothing_iterations`` times: less noise, edges kept.
Eigen-decompositions are closed form (3x3), so everything is vectorised, block by block of
``chunk`` points (every step but smoothing is per point; smoothing gathers from the previous
pass's normals), so the (rows, k, 3) neighbour arrays stay a few tens of MB at any cloud size.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from paintopt.problem import NormalSettings
from paintopt.scan.preprocess import CHUNK_ROWS, blocks

log = logging.getLogger(__name__)


def orient_toward(normals: np.ndarray, points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Flip normals so that each points toward ``origin`` (the sensor)."""
    flip = np.einsum("ij,ij->i", normals, np.asarray(origin, float) - points) < 0
    out = normals.copy()
    out[flip] *= -1
    return out


def neighbours(points: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """(N, max_nn) indices of each point's nearest neighbours within ``radius`` (itself included);
    missing slots hold N."""
    _, idx = cKDTree(points).query(points, k=min(max_nn, len(points)), distance_upper_bound=radius)
    return np.atleast_2d(idx.reshape(len(points), -1))


def sym3_eigvals(C: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues of symmetric 3x3 matrices (..., 3, 3), closed form (Smith 1961)."""
    q = np.trace(C, axis1=-2, axis2=-1) / 3.0
    off = C[..., 0, 1] ** 2 + C[..., 0, 2] ** 2 + C[..., 1, 2] ** 2
    d0, d1, d2 = C[..., 0, 0] - q, C[..., 1, 1] - q, C[..., 2, 2] - q
    p = np.sqrt(np.maximum((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0, 0.0))
    ps = np.where(p > 1e-300, p, 1.0)
    b00, b11, b22 = d0 / ps, d1 / ps, d2 / ps
    b01, b02, b12 = C[..., 0, 1] / ps, C[..., 0, 2] / ps, C[..., 1, 2] / ps
    det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    e2 = q + 2 * p * np.cos(phi)
    e0 = q + 2 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e1 = 3 * q - e0 - e2
    return np.stack([e0, e1, e2], axis=-1)


def _weighted_cov(P: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted covariance (N, 3, 3) and mean (N, 3) of neighbour sets P (N, k, 3) with weights w (N, k)."""
    # einsum / batched matmul: several times faster than .sum(axis=1) over the middle axis
    S = np.maximum(w.sum(axis=1).astype(np.float64), 1e-15)
    m = np.einsum("nk,nki->ni", w, P).astype(np.float64) / S[:, None]
    M = np.matmul((w[..., None] * P).transpose(0, 2, 1), P).astype(np.float64)
    C = M / S[:, None, None] - m[:, :, None] * m[:, None, :]
    return C, m


def _adjugate_times(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """adj(C) @ v for symmetric 3x3 C: one inverse-iteration step toward C's smallest eigenvector."""
    a, b, c = C[:, 0, 0], C[:, 1, 1], C[:, 2, 2]
    d, e, f = C[:, 0, 1], C[:, 0, 2], C[:, 1, 2]
    A00, A11, A22 = b * c - f * f, a * c - e * e, a * b - d * d
    A01, A02, A12 = e * f - d * c, d * f - e * b, d * e - a * f
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return np.stack([A00 * x + A01 * y + A02 * z, A01 * x + A11 * y + A12 * z, A02 * x + A12 * y + A22 * z], 1)


def local_offsets(
    points: np.ndarray, nbr: np.ndarray, *, rows: slice | None = None, padded: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour offsets from each point, (N, k, 3) float32 (0 in missing slots), and the
    (N, k) validity mask. Float32 halves the memory traffic; offsets are centimetres, so the
    precision loss is ~1e-9 m.

    Args:
        nbr: (N, k) neighbour indices into ``points`` (N = missing), or only the rows ``rows``.
        rows: the points whose offsets are wanted (default all; ``nbr`` then holds just them).
        padded: ``points`` with one extra row appended (any values), to skip re-stacking per block.
    """
    n = len(points)
    if padded is None:
        padded = np.vstack([points, points[:1]])
    centre = points if rows is None else points[rows]
    valid = nbr < n
    P = (padded[nbr] - centre[:, None, :]).astype(np.float32)
    P[~valid] = 0.0
    return P, valid


def robust_refine(
    points: np.ndarray, normals: np.ndarray, nbr: np.ndarray, iterations: int, *, offsets=None
) -> np.ndarray:
    """Re-fit each local plane with Tukey weights on the neighbours' distance to the current plane.

    Neighbours across an edge (on another face) lie far off the dominant face's plane and drop
    out, so normals next to edges stop tilting toward the other face. The residual scale is the
    per-point MAD; the Tukey cut is 3 MADs (about 2 sigma for Gaussian noise).
    """
    P, valid = offsets if offsets is not None else local_offsets(points, nbr)
    return _robust_refine(P, valid, normals, iterations)


def _robust_refine(P: np.ndarray, valid: np.ndarray, normals: np.ndarray, iterations: int) -> np.ndarray:
    base = valid.astype(np.float32)
    cnt = valid.sum(axis=1)
    rows = np.arange(len(P))
    n = normals.copy()
    m = np.einsum("nki->ni", P) / np.maximum(cnt, 1)[:, None]
    for _ in range(iterations):
        r = np.abs(np.einsum("nkj,nj->nk", P - m[:, None, :], n))
        mad = np.sort(np.where(valid, r, np.inf), axis=1)[rows, np.maximum(cnt - 1, 0) // 2]
        u = np.clip(r / (3.0 * np.maximum(mad, 1e-5))[:, None].astype(np.float32), 0.0, 1.0)
        C, m = _weighted_cov(P, base * (1.0 - u * u) ** 2)
        v = _adjugate_times(C, n)
        nv = np.linalg.norm(v, axis=1, keepdims=True)
        v = np.where(nv > 1e-30, v / np.maximum(nv, 1e-300), n)
        s = np.einsum("ij,ij->i", v, n)
        n = np.where((s < 0)[:, None], -v, v)
    return n


def smooth_normals(
    normals: np.ndarray, nbr: np.ndarray, iterations: int, max_angle_deg: float = 180.0, *, chunk: int = CHUNK_ROWS
) -> np.ndarray:
    """Average each normal with its neighbours' ``iterations`` times (orientation kept), using
    only neighbours whose normal is within ``max_angle_deg`` of its own (edge-preserving).
    Each pass reads the previous pass's normals, in blocks of ``chunk`` points."""
    n = normals
    cos_max = np.cos(np.radians(max_angle_deg))
    for _ in range(iterations):
        padded = np.vstack([n, np.zeros((1, 3))]).astype(np.float32)
        out = np.empty(n.shape)
        for sl in blocks(len(n), chunk):
            nb = padded[nbr[sl]]
            close = (np.einsum("nkj,nj->nk", nb, n[sl].astype(np.float32)) >= cos_max).astype(np.float32)
            s = np.einsum("nk,nkj->nj", close, nb).astype(np.float64)
            norm = np.linalg.norm(s, axis=1, keepdims=True)
            out[sl] = np.where(norm > 1e-12, s / np.maximum(norm, 1e-15), n[sl])
        n = out
    return n


def pca(points: np.ndarray, nbr: np.ndarray, *, offsets=None) -> tuple[np.ndarray, np.ndarray]:
    """Plain PCA over each neighbourhood: unit normals (N, 3) (unoriented) and curvature (N,).

    The normal is the eigenvector of the smallest covariance eigenvalue lambda0, taken as the
    largest column of adj(C - lambda0 I) (closed form; no batched eigh needed).
    """
    P, valid = offsets if offsets is not None else local_offsets(points, nbr)
    return _pca(P, valid)


def _pca(P: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    C, _ = _weighted_cov(P, valid.astype(np.float32))
    ev = sym3_eigvals(C)
    tot = ev.sum(axis=1)
    curvature = np.where(tot > 1e-18, np.maximum(ev[:, 0], 0.0) / np.maximum(tot, 1e-30), 0.0)
    M = C - ev[:, 0, None, None] * np.eye(3)
    a, b, c = M[:, 0, 0], M[:, 1, 1], M[:, 2, 2]
    d, e, f = M[:, 0, 1], M[:, 0, 2], M[:, 1, 2]
    cols = np.stack(
        [
            np.stack([b * c - f * f, e * f - d * c, d * f - e * b], 1),
            np.stack([e * f - d * c, a * c - e * e, d * e - a * f], 1),
            np.stack([d * f - e * b, d * e - a * f, a * b - d * d], 1),
        ],
        1,
    )  # (N, 3 columns, 3)
    ln = np.linalg.norm(cols, axis=2)
    k = np.argmax(ln, axis=1)
    r = np.arange(len(P))
    n = cols[r, k] / np.maximum(ln[r, k], 1e-300)[:, None]
    degenerate = ln[r, k] <= 1e-300  # fewer than 3 distinct neighbours: no plane
    n[degenerate] = (0.0, 0.0, 1.0)
    return n, np.clip(curvature, 0.0, 1.0 / 3.0)


def estimate_normals(
    points: np.ndarray, settings: NormalSettings, *, sensor_origin: np.ndarray, knn=None, chunk: int = CHUNK_ROWS
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (N, 3) oriented toward the sensor and curvature (N,) in [0, 1/3].

    Neighbourhoods are hybrid like Open3D's ``KDTreeSearchParamHybrid``: the ``max_nn`` nearest
    points within ``radius`` (one k-d tree query shared by PCA, the robust re-fit and smoothing).

    Args:
        points: (N, 3) world [m].
        settings: ``radius`` [m], ``max_nn``, ``robust_iterations``, ``smoothing_iterations``,
            ``smoothing_max_angle_deg``.
        sensor_origin: (3,) sensor position, world [m].
        knn: optional :class:`~paintopt.scan.preprocess.KNN` of these points with at least
            ``max_nn`` columns, to skip a second neighbour search.
        chunk: points per block (bounds memory only: the result does not depend on it).
    """
    n_pts = len(points)
    if knn is not None and knn.idx.shape[1] >= settings.max_nn:
        nbr = np.empty((n_pts, settings.max_nn), knn.idx.dtype)
        for sl in blocks(n_pts, chunk):
            nbr[sl] = np.where(
                knn.dist[sl, : settings.max_nn] <= settings.radius, knn.idx[sl, : settings.max_nn], n_pts
            )
    else:
        nbr = neighbours(points, settings.radius, settings.max_nn)
    padded = np.vstack([points, points[:1]])
    normals = np.empty((n_pts, 3))
    curvature = np.empty(n_pts)
    # PCA, orientation and the robust re-fit are per point: one block at a time, offsets shared
    for sl in blocks(n_pts, chunk):
        P, valid = local_offsets(points, nbr[sl], rows=sl, padded=padded)
        nc, curvature[sl] = _pca(P, valid)
        nc = orient_toward(nc, points[sl], sensor_origin)
        if settings.robust_iterations > 0:
            nc = _robust_refine(P, valid, nc, settings.robust_iterations)
        normals[sl] = nc
    del padded
    if settings.orient == "outward":
        # a cloud of several views (or of unknown origin): signs made consistent first, so the
        # smoothing below averages like with like
        normals = orient_outward(points, normals, k=min(settings.max_nn, 16))
    if settings.smoothing_iterations > 0:
        normals = smooth_normals(
            normals, nbr, settings.smoothing_iterations, settings.smoothing_max_angle_deg, chunk=chunk
        )
    if settings.orient == "outward":
        return orient_outward(points, normals, k=min(settings.max_nn, 16)), curvature
    return orient_toward(normals, points, sensor_origin), curvature


def orient_outward(points: np.ndarray, normals: np.ndarray, *, k: int = 16) -> np.ndarray:
    """Normals with consistent signs (Open3D's consistent tangent-plane orientation: a minimum
    spanning tree over the k-neighbour graph), then the one global sign that points them away
    from the cloud's centroid on balance (outward for a closed or convex-ish body), upward where
    that balance is unclear (a sheet: its centroid lies in it)."""
    import open3d as o3d

    from paintopt._stdio import native_stderr_to_log

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=float))
    d = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    try:
        if len(points) > k + 1:
            with native_stderr_to_log("open3d"):
                pcd.orient_normals_consistent_tangent_plane(k)
    except RuntimeError as exc:  # Qhull refuses degenerate input (e.g. points exactly on a sphere)
        log.warning("normals: consistent orientation failed (%s); each normal points away from the centroid",
                    str(exc).splitlines()[0][:80])
        n = np.asarray(normals, dtype=float)
        return np.where(np.sum(n * d, axis=1, keepdims=True) < 0, -n, n)
    out = np.asarray(pcd.normals, dtype=float).copy()
    balance = float(np.sum(out * d))
    if abs(balance) < 0.05 * float(np.sum(np.linalg.norm(d, axis=1))):
        balance = float(np.sum(out[:, 2]))  # a sheet: its centroid is in it; face up
    return out if balance >= 0 else -out

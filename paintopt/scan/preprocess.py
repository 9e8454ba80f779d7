"""Preprocessing steps on (N, 3) world-frame clouds; each is a small pure function.

Plane-removal rule (so a flat panel's top is never taken for the table): RANSAC finds the largest
near-horizontal plane (normal within ``MAX_PLANE_TILT_DEG`` of vertical) among the points not yet
explained; it is *removed* only if (1) it holds at least ``min_inlier_ratio`` of the cloud and
(2) its median height is at or below the table top + ``2 * distance_threshold`` (so the ground
and the table top qualify; a part's top, which rests at least one part thickness higher, does
not). A rejected plane is set aside and the search continues on the rest. After removal, points
lying more than ``distance_threshold`` below the highest removed plane are dropped too (the part
rests on that plane, so anything under it is table sides or floor).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from paintopt.exceptions import ScanError
from paintopt.problem import Clustering, CropBox, OutlierRemoval, PlaneRemoval

log = logging.getLogger(__name__)

MAX_PLANE_TILT_DEG = 10.0


def finite(points: np.ndarray) -> np.ndarray:
    """Flatten an (N,3) or organized (H,W,3) cloud and drop rows holding NaN or inf."""
    p = np.asarray(points, float).reshape(-1, 3)
    return p[np.isfinite(p).all(axis=1)]


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) points."""
    # column-wise: a BLAS matmul of an (N,3) by (3,3) spawns threads that cost more than the work
    R, t = T[:3, :3], T[:3, 3]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return np.stack([R[i, 0] * x + R[i, 1] * y + R[i, 2] * z + t[i] for i in range(3)], axis=1)


def crop(points: np.ndarray, box: CropBox) -> np.ndarray:
    """Boolean mask of points inside the axis-aligned world box (bounds included)."""
    lo, hi = np.asarray(box.min), np.asarray(box.max)
    return np.all((points >= lo) & (points <= hi), axis=1)


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel of edge ``voxel`` [m]: the centroid of its points."""
    # numpy grouping: the same result as Open3D's voxel_down_sample, independent of its grid origin
    if len(points) == 0:
        return points.reshape(0, 3)
    key = np.floor(points / voxel).astype(np.int64)
    key -= key.min(axis=0)
    dims = key.max(axis=0) + 1
    lin = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, inv, counts = np.unique(lin, return_inverse=True, return_counts=True)
    out = np.stack([np.bincount(inv, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return out / counts[:, None]


#: rows per block in the chunked neighbour steps: bounds their (rows, k) temporaries to a few MB
CHUNK_ROWS = 16384


def blocks(n: int, chunk: int = CHUNK_ROWS):
    """Consecutive row slices of at most ``chunk`` rows covering ``range(n)``."""
    chunk = max(1, int(chunk))
    for s in range(0, n, chunk):
        yield slice(s, min(n, s + chunk))


def index_dtype(n: int) -> type:
    """Smallest index dtype holding 0..n (int32 up to 2**31 - 1 points)."""
    return np.int32 if n < np.iinfo(np.int32).max else np.int64


@dataclass(frozen=True)
class KNN:
    """k nearest neighbours of every point (itself first), sorted by distance.

    ``idx`` (N, k) holds N in slots without a neighbour, ``dist`` (N, k) inf there. One query is
    shared by outlier removal, clustering and normal estimation (``subset`` follows the cloud as
    points are dropped; a dropped neighbour becomes an empty slot). ``idx`` is int32 below 2**31
    points: it is the largest array of the scan after ``dist``."""

    dist: np.ndarray
    idx: np.ndarray

    @classmethod
    def query(cls, points: np.ndarray, k: int, *, chunk: int = CHUNK_ROWS) -> "KNN":
        n = len(points)
        kk = max(1, min(k, n))
        tree = cKDTree(points)
        dist = np.empty((n, k))
        idx: np.ndarray = np.empty((n, k), index_dtype(n))
        dist[:, kk:], idx[:, kk:] = np.inf, n
        # queried in blocks written in place: the query's own (rows, k) float64/intp results stay small
        for sl in blocks(n, chunk):
            d, i = tree.query(points[sl], k=kk)
            dist[sl, :kk] = d.reshape(-1, kk)
            idx[sl, :kk] = i.reshape(-1, kk)
        return cls(dist=dist, idx=idx)

    def subset(self, keep: np.ndarray, *, chunk: int = CHUNK_ROWS) -> "KNN":
        rows = np.flatnonzero(keep)
        m = len(rows)
        if m == len(keep):  # nothing dropped (often so for the cluster step): no copy
            return self
        lut = np.full(len(keep) + 1, m, self.idx.dtype)
        lut[rows] = np.arange(m)
        idx = np.empty((m, self.idx.shape[1]), self.idx.dtype)
        dist = np.empty((m, self.idx.shape[1]))
        for sl in blocks(m, chunk):
            r = rows[sl]
            idx[sl] = lut[self.idx[r]]
            dist[sl] = np.where(idx[sl] < m, self.dist[r], np.inf)
        return KNN(dist=dist, idx=idx)


def remove_statistical_outliers(
    points: np.ndarray, settings: OutlierRemoval, *, knn: KNN | None = None, chunk: int = CHUNK_ROWS
) -> np.ndarray:
    """Mask of points kept: a point goes when its mean distance to its ``nb_neighbors`` nearest
    neighbours exceeds the cloud's mean of that figure by ``std_ratio`` standard deviations
    (the rule of Open3D's ``remove_statistical_outlier``)."""
    if len(points) <= settings.nb_neighbors:
        return np.ones(len(points), bool)
    if knn is None or knn.dist.shape[1] < settings.nb_neighbors + 1:
        knn = KNN.query(points, settings.nb_neighbors + 1)
    mean_d = np.empty(len(points))
    for sl in blocks(len(points), chunk):
        d = knn.dist[sl, 1 : settings.nb_neighbors + 1]
        mean_d[sl] = np.nanmean(np.where(np.isfinite(d), d, np.nan), axis=1)
    return mean_d <= mean_d.mean() + settings.std_ratio * mean_d.std(ddof=1)


def _vec3(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


@dataclass(frozen=True)
class PlaneResult:
    """Planes found by :func:`remove_planes`: ``removed`` and ``rejected`` models (a, b, c, d) with
    ax + by + cz + d = 0, unit (a, b, c) pointing up; ``keep`` mask of points left."""

    keep: np.ndarray
    removed: tuple[tuple[float, float, float, float], ...]
    rejected: tuple[tuple[tuple[float, float, float, float], str], ...]


def fit_plane(points: np.ndarray) -> np.ndarray:
    """Least-squares plane (a, b, c, d) through (N >= 3, 3) points, unit normal with c >= 0."""
    m = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - m, full_matrices=False)
    n = vt[-1]
    n = -n if n[2] < 0 else n
    return np.array([*n, -n @ m])


def _plane_dist(points: np.ndarray, model: np.ndarray) -> np.ndarray:
    return np.abs(points[:, 0] * model[0] + points[:, 1] * model[1] + points[:, 2] * model[2] + model[3])


def ransac_plane(
    points: np.ndarray,
    *,
    threshold: float,
    n_iter: int,
    rng: np.random.Generator,
    n_eval: int = 1500,
    max_tilt_deg: float = 90.0,
    ransac_n: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Largest plane by RANSAC: (a, b, c, d) and the inlier mask (distance <= ``threshold``).

    Candidates from random samples of ``ransac_n`` points (only those tilted at most
    ``max_tilt_deg`` from horizontal) are scored on a random subset of ``n_eval`` points, all at
    once; the winner is re-fitted by least squares on its inliers in the whole cloud.
    """
    n = len(points)
    sub = points if n <= n_eval else points[rng.choice(n, n_eval, replace=False)]
    tri = points[rng.integers(0, n, size=(n_iter, max(3, ransac_n)))]
    if ransac_n <= 3:
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    else:  # least-squares plane through each sample of ransac_n points
        cen = tri - tri.mean(axis=1, keepdims=True)
        _, sv, vt = np.linalg.svd(cen, full_matrices=False)
        nrm = vt[:, -1] * (sv[:, 1] > 1e-9)[:, None]  # degenerate (collinear) samples drop out
        tri = tri.mean(axis=1, keepdims=True).repeat(3, axis=1)
    ln = np.linalg.norm(nrm, axis=1)
    ok = (ln > 1e-12) & (np.abs(nrm[:, 2]) >= math.cos(math.radians(max_tilt_deg)) * ln)
    if not ok.any():
        return np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(n, bool)
    nrm, tri = nrm[ok] / ln[ok, None], tri[ok]
    d = -np.einsum("ij,ij->i", nrm, tri[:, 0])
    score = np.count_nonzero(
        np.abs(sub[:, :1] * nrm[:, 0] + sub[:, 1:2] * nrm[:, 1] + sub[:, 2:] * nrm[:, 2] + d) <= threshold, axis=0
    )
    best = int(np.argmax(score))
    model = np.array([*nrm[best], d[best]])
    inl = _plane_dist(points, model) <= threshold
    for _ in range(2):  # least-squares polish, then inliers again
        if inl.sum() < 3:
            break
        model = fit_plane(points[inl])
        inl = _plane_dist(points, model) <= threshold
    if model[2] < 0:
        model = -model
    return model, inl


def remove_planes(points: np.ndarray, settings: PlaneRemoval, *, table_height: float, seed: int = 0) -> PlaneResult:
    """RANSAC removal of the table and ground planes (rule in the module docstring).

    Args:
        points: (N, 3) world [m].
        table_height: world z of the table top [m] (the ground z when there is no table).
        seed: seeds the RANSAC so runs repeat.
    """
    rng = np.random.default_rng(seed)
    n = len(points)
    keep = np.ones(n, bool)
    free = np.ones(n, bool)  # not yet claimed by any plane (removed or rejected)
    removed: list[tuple[float, float, float, float]] = []
    rejected: list[tuple[tuple[float, float, float, float], str]] = []
    z_max = table_height + 2 * settings.distance_threshold
    cos_tilt = math.cos(math.radians(MAX_PLANE_TILT_DEG))
    for _ in range(settings.max_planes + 3):
        if len(removed) >= settings.max_planes:
            break
        idx_free = np.flatnonzero(free)
        if len(idx_free) < max(settings.ransac_n, settings.min_inlier_ratio * n):
            break
        model, inl_mask = ransac_plane(
            points[idx_free],
            threshold=settings.distance_threshold,
            n_iter=settings.iterations,
            rng=rng,
            max_tilt_deg=MAX_PLANE_TILT_DEG,
            ransac_n=settings.ransac_n,
        )
        inl = idx_free[inl_mask]
        if len(inl) < max(3, settings.min_inlier_ratio * n):
            break  # the largest remaining plane is too small: so are all the others
        z_med = float(np.median(points[inl, 2]))
        a, b, c, d = (float(v) for v in model)
        mt = (a, b, c, d)
        if model[2] < cos_tilt:
            rejected.append((mt, f"tilted {math.degrees(math.acos(min(1.0, model[2]))):.1f} deg from horizontal"))
        elif z_med > z_max:
            rejected.append((mt, f"at z = {z_med:.3f} m, above the table top {table_height:.3f} m"))
        else:
            removed.append(mt)
            # all points on it go, also those claimed earlier by a rejected plane crossing it
            keep &= _plane_dist(points, model) > settings.distance_threshold
        free[inl] = False
    if removed:
        top = max(removed, key=lambda m: -m[3] / m[2])  # highest plane (z at x = y = 0)
        dist = points[:, 0] * top[0] + points[:, 1] * top[1] + points[:, 2] * top[2] + top[3]
        keep &= dist >= -settings.distance_threshold
    for mt, why in rejected:
        log.debug("plane %s kept (%s)", np.round(mt, 3), why)
    return PlaneResult(keep=keep, removed=tuple(removed), rejected=tuple(rejected))


def dbscan(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN labels (N,), -1 for noise. A point is core with >= ``min_points`` points (itself
    included) within ``eps`` [m]; clusters are the connected core points plus their border points."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(points)
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    deg = np.bincount(pairs.ravel(), minlength=n) + 1
    core = deg >= min_points
    labels = np.full(n, -1, np.int64)
    cc = pairs[core[pairs[:, 0]] & core[pairs[:, 1]]]
    idx = np.flatnonzero(core)
    if len(idx) == 0:
        return labels
    remap = np.full(n, -1, np.int64)
    remap[idx] = np.arange(len(idx))
    g = coo_matrix((np.ones(len(cc)), (remap[cc[:, 0]], remap[cc[:, 1]])), shape=(len(idx), len(idx)))
    _, lab = connected_components(g, directed=False)
    labels[idx] = lab
    # border points join the cluster of a core neighbour
    for a, b in ((0, 1), (1, 0)):
        sel = core[pairs[:, a]] & ~core[pairs[:, b]]
        labels[pairs[sel, b]] = labels[pairs[sel, a]]
    return labels


def dbscan_knn(knn: KNN, eps: float, min_points: int, *, chunk: int = CHUNK_ROWS) -> np.ndarray:
    """DBSCAN labels on a k-nearest-neighbour graph: as :func:`dbscan` with the neighbours
    within ``eps`` limited to the k nearest (k >= min_points keeps core status exact).

    Built block by block straight into CSR (rows already in order, so no COO sort), over the
    core points only; a border point takes the cluster of its farthest core neighbour within
    ``eps`` (the last in its k-nearest row)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n, k = knn.idx.shape
    core = np.empty(n + 1, bool)  # slot n: the empty-neighbour sentinel, never core
    core[n] = False
    for sl in blocks(n, chunk):
        core[sl] = ((knn.dist[sl] <= eps) & (knn.idx[sl] < n)).sum(axis=1) >= min_points
    labels = np.full(n, -1, np.int64)
    idx = np.flatnonzero(core[:n])
    if len(idx) == 0:
        return labels
    remap = np.full(n + 1, -1, index_dtype(n))
    remap[idx] = np.arange(len(idx))
    counts = np.zeros(len(idx) + 1, np.int64)
    cols = []
    for sl in blocks(len(idx), chunk):
        r = idx[sl]
        nb = knn.idx[r]
        e = (knn.dist[r] <= eps) & core[nb]
        counts[sl.start + 1 : sl.stop + 1] = e.sum(axis=1)
        cols.append(remap[nb[e]])
    indices = np.concatenate(cols)
    g = csr_matrix((np.ones(len(indices)), indices, np.cumsum(counts)), shape=(len(idx), len(idx)))
    # weak components of the directed graph are the undirected ones, numbered alike (by lowest
    # node); scipy's weak path is ~1.8x faster than directed=False on this graph
    _, lab = connected_components(g, directed=True, connection="weak")
    labels[idx] = lab
    border = np.flatnonzero(~core[:n])
    for sl in blocks(len(border), chunk):
        r = border[sl]
        nb = knn.idx[r]
        e = (knn.dist[r] <= eps) & core[nb]
        has = e.any(axis=1)
        last = k - 1 - np.argmax(e[:, ::-1], axis=1)
        labels[r[has]] = labels[nb[has, last[has]]]
    return labels


@dataclass(frozen=True)
class ClusterInfo:
    """One DBSCAN cluster: its size, where it is, whether it was kept as part of the part."""

    points: int
    centroid: tuple[float, float, float]
    extent: tuple[float, float, float]
    kept: bool

    def to_dict(self) -> dict:
        return {"points": self.points, "centroid": [round(v, 4) for v in self.centroid],
                "extent": [round(v, 4) for v in self.extent], "kept": self.kept}


def part_clusters(
    points: np.ndarray, settings: Clustering, *, knn: KNN | None = None
) -> tuple[np.ndarray, list[ClusterInfo], int]:
    """Mask of the clusters that make the part, every cluster described, and the noise count.

    ``settings.keep``: ``all`` keeps every DBSCAN cluster holding at least ``settings.min_share``
    of the largest one's points (a part seen in pieces, several parts in one scan); smaller ones
    are clutter and are dropped, and said so. ``largest`` keeps only the largest.
    """
    labels = _cluster_labels(points, settings, knn)
    good = labels >= 0
    counts = np.bincount(labels[good])
    largest = int(np.argmax(counts))
    keep_ids = ({largest} if settings.keep == "largest"
                else {int(c) for c in np.flatnonzero(counts >= settings.min_share * counts[largest])})
    infos = []
    for c in np.argsort(-counts):
        sel = points[labels == c]
        infos.append(ClusterInfo(points=int(counts[c]), centroid=_vec3(sel.mean(axis=0)),
                                 extent=_vec3(np.ptp(sel, axis=0)), kept=int(c) in keep_ids))
    mask = np.isin(labels, sorted(keep_ids))
    return mask, infos, int((~good).sum())


def largest_cluster(points: np.ndarray, settings: Clustering, *, knn: KNN | None = None) -> tuple[np.ndarray, int]:
    """Mask of the largest DBSCAN cluster and the number of clusters found."""
    if len(points) == 0:
        return np.zeros(0, bool), 0
    labels = _cluster_labels(points, settings, knn)
    counts = np.bincount(labels[labels >= 0])
    return labels == int(np.argmax(counts)), int(len(counts))


def _cluster_labels(points: np.ndarray, settings: Clustering, knn: KNN | None) -> np.ndarray:
    """DBSCAN labels (-1 = noise); ScanError if there is no cluster at all."""
    if len(points) == 0:
        raise ScanError("clustering: no points", stage="cluster", n_points=0)
    if knn is not None and knn.idx.shape[1] >= settings.min_points:
        labels = dbscan_knn(knn, settings.eps, settings.min_points)
    else:
        labels = dbscan(points, settings.eps, settings.min_points)
    good = labels >= 0
    if not good.any():
        raise ScanError(
            f"clustering: no DBSCAN cluster of >= {settings.min_points} points within eps = {settings.eps} m "
            f"among {len(points)} points (cloud too sparse; raise scan.cluster.eps)",
            stage="cluster",
            n_points=len(points),
        )
    return labels

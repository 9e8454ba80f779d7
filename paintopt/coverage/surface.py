"""Lift raster-plane points onto the scanned surface: point and smoothed normal.

Each query fits a local model to the cloud points near a first guess (up to 64 nearest within
``normal_smoothing_radius``, Gaussian weights with sigma = radius / 2), in a local frame whose z
is the mean normal of the neighbours that face the raster plane; neighbours whose normal is more
than 30 deg off it (walls, hole sides: the other side of a crease) are dropped.

1. The normal field, linear in the tangent plane, ``n_xy(x, y) = n0 + J (x, y)``: a weighted fit
   of the neighbours' normals, re-fitted once without the outliers. First order, so unbiased
   where the neighbourhood is one-sided (edges) on a curved part, and averaged over the radius
   (this is the smoothing of the normal).
2. The height quadric with that normal field (``grad h = -n_xy``, curvature from ``J``), only its
   offset fitted to the heights: no sag bias on curved parts, little noise.
3. The slope again from the heights alone (height outliers dropped). The scan's own normals are
   bent within their estimation radius of an edge or rim; where the two slopes disagree by more
   than about 4.6 deg the height slope is used.

Projection (``coverage.projection``):

- ``raycast``: the line through the plane point along the raster normal is intersected with the
  local quadric (Newton), so a stroke keeps its straight line in the
  raster plane; where the surface is tilted more than ~72 deg to that line, the foot point below.
- ``nearest``: the foot point on the local quadric along its normal below the first guess (the
  nearest surface point to first order). Strokes may drift sideways a little on steep slopes.

A point given a height along the raster normal (a stroke on a steep flank, see
:mod:`paintopt.coverage.raster`) starts from that height instead of the first guess and takes
the foot point, whatever the projection: there the raster normal runs nearly along the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from paintopt.coverage.footprint import RasterFrame

_K_GUESS = 12
_COS_CREASE = np.cos(np.radians(30.0))
_NORMAL_INLIER = 0.05  # [rad-ish] normal residuals below this are always kept
_HEIGHT_INLIER = 0.002  # [m] height residuals below this are always kept
_SLOPE_SWITCH = 0.08  # [-] slope disagreement (~4.6 deg) above which the height slope is used


@dataclass(frozen=True)
class SurfaceModel:
    """A fixed model of the cloud's surface: KD-trees built once, queried many times.

    Attributes:
        points, normals: (N, 3) the cloud [m].
        frame: the raster frame.
        radius: fit radius [m] (``coverage.normal_smoothing_radius``).
        projection: ``"nearest"`` or ``"raycast"``.
        max_neighbors: neighbours per fit (the nearest ones within ``radius``).
    """

    points: np.ndarray
    normals: np.ndarray
    frame: RasterFrame
    radius: float
    projection: str
    tree3: cKDTree
    tree2: cKDTree
    max_neighbors: int
    guess_index: np.ndarray
    facing: np.ndarray

    @classmethod
    def build(
        cls, points: np.ndarray, normals: np.ndarray, frame: RasterFrame, *, radius: float, projection: str,
        max_neighbors: int = 64, tree3: cKDTree | None = None, guess_mask: np.ndarray | None = None,
    ) -> "SurfaceModel":
        """``tree3``: a KD-tree over ``points`` already built (else one is built);
        ``guess_mask``: (N,) the points first guesses are taken from (default all), e.g. without walls."""
        fast = {"balanced_tree": False, "compact_nodes": False}  # quicker to build, as quick to query
        gi = np.arange(len(points)) if guess_mask is None else np.flatnonzero(guess_mask)
        return cls(
            points=points, normals=normals, frame=frame, radius=radius, projection=projection,
            tree3=tree3 if tree3 is not None else cKDTree(points, **fast),
            tree2=cKDTree(frame.to_plane(points[gi]), **fast), guess_index=gi,
            facing=np.ones(len(points), bool) if guess_mask is None else np.asarray(guess_mask, bool),
            max_neighbors=int(min(max_neighbors, len(points))),
        )

    def guess(self, uv: np.ndarray) -> np.ndarray:
        """(M, 3) rough surface points under (M, 2) plane points.

        Height along the raster normal from a least-squares plane h(u, v) through the nearest
        points in the raster plane: exact to first order even where the surface is steep to the
        plane (a plain mean of the neighbours' heights jitters there by the slope x their spread).
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        k = min(_K_GUESS, len(self.guess_index))
        _, idx = self.tree2.query(uv, k=k)
        idx = self.guess_index[idx.reshape(len(uv), k)]
        nb = self.points[idx]
        h = (nb - self.frame.origin) @ self.frame.normal  # (m, k)
        duv = self.frame.to_plane(nb.reshape(-1, 3)).reshape(len(uv), k, 2) - uv[:, None, :]
        scale = np.maximum(np.abs(duv).max(axis=(1, 2)), 1e-9)[:, None, None]
        a = np.concatenate([np.ones((len(uv), k, 1)), duv / scale], axis=2)
        ata = np.einsum("mki,mkj->mij", a, a) + 1e-6 * np.eye(3)
        coef = np.linalg.solve(ata, np.einsum("mki,mk->mi", a, h)[..., None])[..., 0]
        return self.frame.to_world(uv, coef[:, 0])

    def rough(self, uv: np.ndarray, heights: np.ndarray | None = None) -> np.ndarray:
        """(M, 3) quick surface points: the plane points lifted to the guess's height (no fit),
        or to ``heights`` (M,) [m] along the raster normal where those are finite."""
        q = self.guess(uv)
        if heights is not None:
            given = np.isfinite(heights)
            if given.any():
                q[given] = self.frame.to_world(np.asarray(uv, float).reshape(-1, 2)[given], heights[given])
        return q

    def project(self, uv: np.ndarray, heights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Surface points (M, 3) [m] and unit smoothed normals (M, 3) under plane points (M, 2).

        ``heights``: (M,) [m] along the raster normal, NaN where not given. A point with a height
        (on a steep flank, where the plane point hardly pins the place on the surface) starts
        there and takes the nearest point of the local fit, whatever ``projection``.
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        if len(uv) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        q = self.rough(uv, heights)  # the raster-plane point lifted onto the rough surface
        ray = np.full(len(uv), self.projection == "raycast")
        if heights is not None:
            ray &= ~np.isfinite(heights)
        return self._fit(q, ray=ray)

    def _fit(self, q: np.ndarray, *, ray: np.ndarray | bool) -> tuple[np.ndarray, np.ndarray]:
        m, k = len(q), self.max_neighbors
        dist, idx = self.tree3.query(q, k=k, distance_upper_bound=self.radius)
        dist = dist.reshape(m, k)
        idx = idx.reshape(m, k)
        valid = np.isfinite(dist)
        # always keep at least the few nearest, even beyond the radius (sparse clouds)
        few = ~valid[:, : min(6, k)].all(axis=1)
        if few.any():
            d2, i2 = self.tree3.query(q[few], k=min(6, len(self.points)))
            d2 = d2.reshape(few.sum(), -1)
            i2 = i2.reshape(few.sum(), -1)
            dist[few] = np.inf
            idx[few] = len(self.points)
            dist[few, : i2.shape[1]] = d2
            idx[few, : i2.shape[1]] = i2
            valid = np.isfinite(dist)
        idx = np.where(valid, idx, 0)
        sigma = 0.5 * self.radius
        w = np.where(valid, np.exp(-0.5 * (np.where(valid, dist, 0.0) / sigma) ** 2), 0.0)
        nb = self.points[idx]  # (m, k, 3)
        nl = self.normals[idx]
        # local frame: z along the weighted mean of the neighbours' normals, first of those facing
        # the raster plane only (so walls and hole sides seen through the part do not tilt it)
        wf = w * self.facing[idx]
        wf = np.where(wf.sum(axis=1, keepdims=True) > 0, wf, w)
        nz = np.matmul(wf[:, None, :], nl)[:, 0]
        nz_norm = np.linalg.norm(nz, axis=1, keepdims=True)
        bad = nz_norm[:, 0] < 1e-9
        nz = np.where(bad[:, None], self.frame.normal, nz / np.maximum(nz_norm, 1e-12))
        # then every neighbour whose normal agrees with it (beyond a crease: dropped), re-averaged
        agree = np.matmul(nl, nz[..., None])[..., 0] > _COS_CREASE
        w = np.where(agree.sum(axis=1, keepdims=True) >= 6, w * agree, w)
        nz = np.matmul(w[:, None, :], nl)[:, 0]
        nz_norm = np.linalg.norm(nz, axis=1, keepdims=True)
        nz = np.where((nz_norm[:, 0] < 1e-9)[:, None], self.frame.normal, nz / np.maximum(nz_norm, 1e-12))
        ref = np.where(np.abs(nz[:, :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        ex = ref - (ref * nz).sum(axis=1, keepdims=True) * nz
        ex /= np.linalg.norm(ex, axis=1, keepdims=True)
        ey = np.cross(nz, ex)
        frame_t = np.stack([ex, ey, nz], axis=2)  # (m, 3, 3): world -> local by right-multiplying
        local = np.matmul(nb - q[:, None, :], frame_t)
        x, y, z = local[..., 0], local[..., 1], local[..., 2]
        # 1) the normal field, linear in the tangent plane: n_xy(x, y) = n0 + J (x, y), a weighted
        #    fit of the neighbours' normals (coordinates scaled by the radius for conditioning)
        s = self.radius
        xs, ys = x / s, y / s
        lin = np.stack([np.ones_like(xs), xs, ys], axis=-1)  # (m, k, 3)
        ncomp = np.matmul(nl, frame_t[:, :, :2])  # (m, k, 2) normals in the tangent plane

        def field(wt: np.ndarray) -> np.ndarray:
            lw_t = (lin * wt[..., None]).transpose(0, 2, 1)
            ltl = np.matmul(lw_t, lin)
            ltl = ltl + (1e-6 * np.trace(ltl, axis1=1, axis2=2))[:, None, None] * np.eye(3)
            return np.linalg.solve(ltl, np.matmul(lw_t, ncomp))  # (m, 3, 2)

        coef = field(w)
        # one robust re-weighting: normals bent by a nearby crease or edge (the scan's normal
        # estimate mixes both sides there) do not follow the linear field; drop them
        res = np.linalg.norm(np.matmul(lin, coef) - ncomp, axis=-1)
        med = np.sqrt(np.sum(w * res**2, axis=1) / np.maximum(w.sum(axis=1), 1e-12))
        keep = res <= np.maximum(2.5 * med, _NORMAL_INLIER)[:, None]
        w = np.where(keep.sum(axis=1, keepdims=True) >= 6, w * keep, w)
        coef = field(w)
        n0 = coef[:, 0, :]
        jac = np.transpose(coef[:, 1:, :], (0, 2, 1)) / s  # jac[:, c, j] = d n_c / d x_j  [1/m]
        jac = 0.5 * (jac + np.transpose(jac, (0, 2, 1)))  # a shape operator is symmetric
        # 2) the height quadric that has this normal field (grad h = -n_xy), only its offset c0
        #    fitted: h = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2
        c = np.stack(
            [np.zeros(m), -n0[:, 0], -n0[:, 1], -0.5 * jac[:, 0, 0], -jac[:, 0, 1], -0.5 * jac[:, 1, 1]], axis=1
        )
        shape = (
            c[:, 1, None] * x
            + c[:, 2, None] * y
            + c[:, 3, None] * x * x
            + c[:, 4, None] * x * y
            + c[:, 5, None] * y * y
        )
        c[:, 0] = (w * (z - shape)).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12)
        # 3) the slope again, from the heights alone (curvature kept, height outliers such as
        #    walls dropped). The scan's normals are bent within their own radius of an edge or
        #    rim; where the two slopes disagree by more than ~4.6 deg, trust the positions.
        curv = c[:, 3, None] * x * x + c[:, 4, None] * x * y + c[:, 5, None] * y * y
        r = z - curv
        resid = r - (c[:, 0, None] + c[:, 1, None] * x + c[:, 2, None] * y)
        rms = np.sqrt((w * resid**2).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12))
        wk = w * (np.abs(resid) <= np.maximum(3.0 * rms, _HEIGHT_INLIER)[:, None])
        a3_t = (lin * wk[..., None]).transpose(0, 2, 1)
        ata3 = np.matmul(a3_t, lin) + 1e-9 * np.eye(3)
        sol = np.linalg.solve(ata3, np.matmul(a3_t, r[..., None]))[..., 0]
        g_pos = sol[:, 1:3] / s
        use = np.linalg.norm(g_pos + n0, axis=1) > _SLOPE_SWITCH
        c[:, 0] = np.where(use, sol[:, 0], c[:, 0])
        c[:, 1] = np.where(use, g_pos[:, 0], c[:, 1])
        c[:, 2] = np.where(use, g_pos[:, 1], c[:, 2])
        n0 = -c[:, 1:3]
        px = py = np.zeros(m)
        ray = np.broadcast_to(np.asarray(ray, bool), (m,))
        if ray.any():
            # intersect q + lam * n_r with the quadric, in local coordinates (Newton); where the
            # surface is too steep to the ray or Newton leaves the fit's support, keep the foot point
            nr = self.frame.normal
            dx, dy, dz = nr @ ex.T, nr @ ey.T, nr @ nz.T
            lam = c[:, 0] / np.maximum(dz, 1e-6)
            for _ in range(5):
                rx, ry = lam * dx, lam * dy
                h = c[:, 0] + c[:, 1] * rx + c[:, 2] * ry + c[:, 3] * rx * rx + c[:, 4] * rx * ry + c[:, 5] * ry * ry
                hx = c[:, 1] + 2 * c[:, 3] * rx + c[:, 4] * ry
                hy = c[:, 2] + c[:, 4] * rx + 2 * c[:, 5] * ry
                df = dz - hx * dx - hy * dy
                lam = lam - (lam * dz - h) / np.where(np.abs(df) > 1e-3, df, 1e-3)
            rx, ry = lam * dx, lam * dy
            h = c[:, 0] + c[:, 1] * rx + c[:, 2] * ry + c[:, 3] * rx * rx + c[:, 4] * rx * ry + c[:, 5] * ry * ry
            ok = ray & (dz > 0.3) & (np.hypot(rx, ry) < 0.5 * self.radius) & (np.abs(lam * dz - h) < 1e-5)
            px, py = np.where(ok, rx, 0.0), np.where(ok, ry, 0.0)
        h = c[:, 0] + c[:, 1] * px + c[:, 2] * py + c[:, 3] * px * px + c[:, 4] * px * py + c[:, 5] * py * py
        point = q + px[:, None] * ex + py[:, None] * ey + h[:, None] * nz
        nxy = n0 + np.einsum("mcj,mj->mc", jac, np.stack([px, py], axis=1))
        normal = nxy[:, :1] * ex + nxy[:, 1:] * ey + nz
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        return point, normal

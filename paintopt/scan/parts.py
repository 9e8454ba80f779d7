"""Parts with known geometry: procedural surfaces (exact normals) and mesh files.

Every part is built in its local frame resting on z = 0 (bottom on the table) and centred in
x, y; ``spec.pose`` places that frame in the world. A procedural part is a union of surface
*patches* (rectangles, disks, cylinder walls, height fields); each patch returns, for any query
point, a point that lies exactly on the patch and is the patch's closest point whenever the true
closest point of the part lies inside that patch. The part's closest point is then the nearest
of the patch candidates, which is exact.

    part = make_part(problem.scene.part)
    mesh = part.mesh()                       # world frame, fine tessellation, closed where solid
    q, n = part.closest(points)              # exact closest surface points + outward normals
    p, n = part.sample_surface(0.005, rng=np.random.default_rng(0))
"""

from __future__ import annotations

import functools
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import Delaunay

from paintopt.exceptions import ProblemError, ScanError
from paintopt.problem import BoxPart, Cylinder, FlatPanel, Hood, MeshPart, PartSpec, SinePanel
from paintopt.scan.preprocess import CHUNK_ROWS, blocks
from paintopt.types import Mesh

log = logging.getLogger(__name__)

DEFAULT_RESOLUTION = 0.003  # [m] edge length of Part.mesh(); chord error < 1e-5 m on our curvatures


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-15)


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    # column-wise: avoids a threaded BLAS call for an (N,3) x (3,3) product
    R, t = T[:3, :3], T[:3, 3]
    return np.stack([R[i, 0] * p[:, 0] + R[i, 1] * p[:, 1] + R[i, 2] * p[:, 2] + t[i] for i in range(3)], axis=1)


def _rotate(T: np.ndarray, v: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    return np.stack([R[i, 0] * v[:, 0] + R[i, 1] * v[:, 1] + R[i, 2] * v[:, 2] for i in range(3)], axis=1)


def _grid_triangles(nu: int, nv: int) -> np.ndarray:
    """Triangles of an nu x nv vertex grid (index i*nv + j), CCW about u x v."""
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="ij")
    a = (i * nv + j).ravel()
    b, c, d = a + nv, a + nv + 1, a + 1
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _n_div(length: float, res: float) -> int:
    return max(2, int(math.ceil(length / res)) + 1)


def weld(vertices: np.ndarray, triangles: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tol`` [m] and drop triangles that became degenerate."""
    if len(vertices) == 0:
        return vertices, np.zeros((0, 3), np.int64)
    key = np.round(vertices / tol).astype(np.int64)
    # np.unique(key, axis=0) by a stable lexsort: same groups, same order, ~3x faster
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))
    ks = key[order]
    new = np.concatenate([[True], np.any(ks[1:] != ks[:-1], axis=1)])
    inv = np.empty(len(key), np.int64)
    inv[order] = np.cumsum(new) - 1
    v = vertices[order[new]]
    t = inv[triangles]
    ok = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    return v, t[ok]


# ----------------------------------------------------------------------------- patches


class _Patch(ABC):
    """One smooth piece of a part's surface, in the part's local frame."""

    bottom: bool = False  # rests on the table: never seen, never painted

    @abstractmethod
    def closest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) points on the patch and their outward unit normals."""

    @abstractmethod
    def mesh(self, res: float) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and CCW (seen from outside) triangles, edge length about ``res`` [m]."""


class _Rect(_Patch):
    """Planar rectangle ``c + a u + b v``, |a| <= hu, |b| <= hv, normal u x v, optional holes.

    ``holes`` are (K, 3) centres (local frame, any point on the hole axis) and (K,) radii; the
    holes must lie inside the rectangle and not overlap (checked by the problem schema).
    """

    def __init__(self, c, u, v, hu: float, hv: float, *, holes=None, radii=None, bottom: bool = False):
        self.c, self.u, self.v = np.asarray(c, float), _unit(np.asarray(u, float)), _unit(np.asarray(v, float))
        self.n = np.cross(self.u, self.v)
        self.hu, self.hv = float(hu), float(hv)
        self.bottom = bottom
        if holes is not None and len(holes):
            d = np.asarray(holes, float) - self.c
            self.hole_ab = np.stack([d @ self.u, d @ self.v], 1)
            self.hole_r = np.asarray(radii, float)
        else:
            self.hole_ab = np.zeros((0, 2))
            self.hole_r = np.zeros(0)

    def _point(self, ab: np.ndarray) -> np.ndarray:
        return self.c + ab[:, :1] * self.u + ab[:, 1:] * self.v

    def closest(self, p):
        d = p - self.c
        ab = np.stack([np.clip(d @ self.u, -self.hu, self.hu), np.clip(d @ self.v, -self.hv, self.hv)], 1)
        for (ca, cb), r in zip(self.hole_ab, self.hole_r, strict=True):
            off = ab - (ca, cb)
            rr = np.linalg.norm(off, axis=1)
            inside = rr < r
            if inside.any():
                dirs = np.where(rr[inside, None] > 1e-12, off[inside] / np.maximum(rr[inside, None], 1e-15), (1.0, 0.0))
                ab[inside] = (ca, cb) + r * dirs
        return self._point(ab), np.broadcast_to(self.n, p.shape).copy()

    def mesh(self, res):
        nu, nv = _n_div(2 * self.hu, res), _n_div(2 * self.hv, res)
        a, b = np.meshgrid(np.linspace(-self.hu, self.hu, nu), np.linspace(-self.hv, self.hv, nv), indexing="ij")
        ab = np.stack([a.ravel(), b.ravel()], 1)
        if not len(self.hole_r):
            return self._point(ab), _grid_triangles(nu, nv)
        # Delaunay of the grid minus the holes plus a ring of points on each hole's rim
        keep = np.ones(len(ab), bool)
        rings = []
        for (ca, cb), r in zip(self.hole_ab, self.hole_r, strict=True):
            keep &= np.linalg.norm(ab - (ca, cb), axis=1) > r + 0.5 * res
            m = max(24, int(math.ceil(2 * math.pi * r / (0.7 * res))))
            t = np.linspace(0, 2 * math.pi, m, endpoint=False)
            rings.append(np.stack([ca + r * np.cos(t), cb + r * np.sin(t)], 1))
        ab = np.concatenate([ab[keep], *rings])
        tri = Delaunay(ab).simplices
        cen = ab[tri].mean(axis=1)
        inside = np.zeros(len(tri), bool)
        for (ca, cb), r in zip(self.hole_ab, self.hole_r, strict=True):
            inside |= np.linalg.norm(cen - (ca, cb), axis=1) < r
        tri = tri[~inside]
        e1, e2 = ab[tri[:, 1]] - ab[tri[:, 0]], ab[tri[:, 2]] - ab[tri[:, 0]]
        flip = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        return self._point(ab), tri


class _Disk(_Patch):
    """Flat disk of radius ``r`` centred at ``c`` with outward normal ``n``."""

    def __init__(self, c, n, r: float):
        self.c, self.n, self.r = np.asarray(c, float), _unit(np.asarray(n, float)), float(r)
        helper = np.array([1.0, 0, 0]) if abs(self.n[0]) < 0.9 else np.array([0, 1.0, 0])
        self.u = _unit(np.cross(helper, self.n))
        self.v = np.cross(self.n, self.u)

    def closest(self, p):
        d = p - self.c
        d = d - np.outer(d @ self.n, self.n)
        rr = np.linalg.norm(d, axis=1, keepdims=True)
        d = np.where(rr > self.r, d * (self.r / np.maximum(rr, 1e-15)), d)
        return self.c + d, np.broadcast_to(self.n, p.shape).copy()

    def mesh(self, res):
        n_r = max(2, int(math.ceil(self.r / res)))
        m = max(24, int(math.ceil(2 * math.pi * self.r / res)))
        t = np.linspace(0, 2 * math.pi, m, endpoint=False)
        rad = np.linspace(0, self.r, n_r + 1)[1:]
        pts = [np.zeros((1, 2))] + [np.stack([r * np.cos(t), r * np.sin(t)], 1) for r in rad]
        ab = np.concatenate(pts)
        tri = [np.stack([np.zeros(m, int), 1 + np.arange(m), 1 + (np.arange(m) + 1) % m], 1)]
        for k in range(n_r - 1):
            i0, i1 = 1 + k * m, 1 + (k + 1) * m
            j = np.arange(m)
            jn = (j + 1) % m
            tri += [np.stack([i0 + j, i1 + j, i1 + jn], 1), np.stack([i0 + j, i1 + jn, i0 + jn], 1)]
        return self.c + ab[:, :1] * self.u + ab[:, 1:] * self.v, np.concatenate(tri)


class _CylWall(_Patch):
    """Cylinder wall: axis through ``c`` along ``w``, |s| <= hl; normal radially out (sign=+1) or in."""

    def __init__(self, c, w, r: float, hl: float, sign: float = 1.0):
        self.c, self.w = np.asarray(c, float), _unit(np.asarray(w, float))
        self.r, self.hl, self.sign = float(r), float(hl), sign
        helper = np.array([1.0, 0, 0]) if abs(self.w[0]) < 0.9 else np.array([0, 1.0, 0])
        self.u = _unit(np.cross(helper, self.w))
        self.v = np.cross(self.w, self.u)

    def closest(self, p):
        d = p - self.c
        s = d @ self.w
        rad = d - np.outer(s, self.w)
        rr = np.linalg.norm(rad, axis=1, keepdims=True)
        dirs = np.where(rr > 1e-12, rad / np.maximum(rr, 1e-15), self.u)
        q = self.c + np.outer(np.clip(s, -self.hl, self.hl), self.w) + self.r * dirs
        return q, self.sign * dirs

    def mesh(self, res):
        m = max(24, int(math.ceil(2 * math.pi * self.r / res)))
        ns = _n_div(2 * self.hl, res)
        t = np.linspace(0, 2 * math.pi, m + 1)  # seam duplicated, welded later
        s = np.linspace(-self.hl, self.hl, ns)
        T, S = np.meshgrid(t, s, indexing="ij")
        dirs = np.cos(T.ravel())[:, None] * self.u + np.sin(T.ravel())[:, None] * self.v
        pts = self.c + S.ravel()[:, None] * self.w + self.r * dirs
        tri = _grid_triangles(m + 1, ns)  # CCW about d(theta) x w = +radial
        if self.sign < 0:
            tri = tri[:, [0, 2, 1]]
        return pts, tri


class _HeightField(_Patch):
    """Top surface z = h(x, y) over |x| <= hx, |y| <= hy, normal up.

    ``hfun(x, y)`` returns (h, hx, hy, hxx, hxy, hyy). The closest point starts from the best
    point of a stencil around the query and is refined by projected Newton on the squared
    distance (Gauss-Newton where the Hessian is indefinite, active set at the domain bounds).
    """

    def __init__(self, hfun: Callable, hx: float, hy: float, value: Callable):
        self.h, self.value, self.ex, self.ey = hfun, value, float(hx), float(hy)

    def normal(self, x, y):
        _, hx, hy, *_ = self.h(x, y)
        return _unit(np.stack([-hx, -hy, np.ones_like(x)], 1))

    def _start(self, p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Best of a 7 x 7 stencil spanning +-d0 around the vertical projection, where d0 bounds
        the distance to the surface (the closest point can be no farther away horizontally)."""
        xy0 = np.clip(p[:, :2], lo, hi)
        d0 = np.abs(p[:, 2] - self.value(xy0[:, 0], xy0[:, 1])) + np.linalg.norm(p[:, :2] - xy0, axis=1)
        g = np.linspace(-1.0, 1.0, 7)
        gx, gy = np.meshgrid(g, g, indexing="ij")
        cx = np.clip(xy0[:, 0, None] + d0[:, None] * gx.ravel(), lo[0], hi[0])
        cy = np.clip(xy0[:, 1, None] + d0[:, None] * gy.ravel(), lo[1], hi[1])
        cz = self.value(cx, cy)
        dd = (cx - p[:, :1]) ** 2 + (cy - p[:, 1:2]) ** 2 + (cz - p[:, 2:]) ** 2
        k = np.argmin(dd, axis=1)
        r = np.arange(len(p))
        return np.stack([cx[r, k], cy[r, k]], 1)

    def closest(self, p):
        lo, hi = np.array([-self.ex, -self.ey]), np.array([self.ex, self.ey])
        xy = self._start(p, lo, hi)
        start = xy.copy()
        for _ in range(12):
            h, hx, hy, hxx, hxy, hyy = self.h(xy[:, 0], xy[:, 1])
            r = h - p[:, 2]
            g = np.stack([xy[:, 0] - p[:, 0] + r * hx, xy[:, 1] - p[:, 1] + r * hy], 1)
            H = np.empty((len(p), 2, 2))
            H[:, 0, 0] = 1 + hx * hx + r * hxx
            H[:, 1, 1] = 1 + hy * hy + r * hyy
            H[:, 0, 1] = H[:, 1, 0] = hx * hy + r * hxy
            det = H[:, 0, 0] * H[:, 1, 1] - H[:, 0, 1] ** 2
            bad = (det <= 1e-9) | (H[:, 0, 0] <= 0)
            # Gauss-Newton (always positive definite) where the full Hessian is not
            H[bad, 0, 0] = 1 + hx[bad] ** 2
            H[bad, 1, 1] = 1 + hy[bad] ** 2
            H[bad, 0, 1] = H[bad, 1, 0] = hx[bad] * hy[bad]
            # active set: coordinates at a bound whose gradient pushes outward stay there
            act = ((xy <= lo + 1e-12) & (g > 0)) | ((xy >= hi - 1e-12) & (g < 0))
            g = np.where(act, 0.0, g)
            H[act[:, 0], 0, 1] = H[act[:, 0], 1, 0] = 0.0
            H[act[:, 1], 0, 1] = H[act[:, 1], 1, 0] = 0.0
            H[act[:, 0], 0, 0] = 1.0
            H[act[:, 1], 1, 1] = 1.0
            det = H[:, 0, 0] * H[:, 1, 1] - H[:, 0, 1] * H[:, 1, 0]
            step = -np.stack(
                [H[:, 1, 1] * g[:, 0] - H[:, 0, 1] * g[:, 1], H[:, 0, 0] * g[:, 1] - H[:, 1, 0] * g[:, 0]], 1
            ) / det[:, None]
            sl = np.linalg.norm(step, axis=1, keepdims=True)
            step *= np.minimum(1.0, 0.01 / np.maximum(sl, 1e-15))  # trust region 1 cm
            xy = np.clip(xy + step, lo, hi)
            if float(sl.max(initial=0.0)) < 1e-12:
                break
        q = np.stack([xy[:, 0], xy[:, 1], self.value(xy[:, 0], xy[:, 1])], 1)
        # never worse than the start (guards the rare non-converged case)
        g0 = np.stack([start[:, 0], start[:, 1], self.value(start[:, 0], start[:, 1])], 1)
        worse = np.linalg.norm(q - p, axis=1) > np.linalg.norm(g0 - p, axis=1)
        q[worse] = g0[worse]
        return q, self.normal(q[:, 0], q[:, 1])

    def mesh(self, res):
        nx, ny = _n_div(2 * self.ex, res), _n_div(2 * self.ey, res)
        grid = np.meshgrid(np.linspace(-self.ex, self.ex, nx), np.linspace(-self.ey, self.ey, ny), indexing="ij")
        x, y = (a.ravel() for a in grid)
        return np.stack([x, y, self.value(x, y)], 1), _grid_triangles(nx, ny)


class _UnderCurve(_Patch):
    """Vertical side y = y0 of an extruded height field: 0 <= z <= f(x), |x| <= hx.

    ``side`` = +1 for the +y face (normal +y), -1 for the -y face.
    """

    def __init__(self, f: Callable, hx: float, y0: float, side: float):
        self.f, self.ex, self.y0, self.side = f, float(hx), float(y0), side

    def closest(self, p):
        x = np.clip(p[:, 0], -self.ex, self.ex)
        z = np.clip(p[:, 2], 0.0, self.f(x))
        q = np.stack([x, np.full_like(x, self.y0), z], 1)
        return q, np.broadcast_to((0.0, self.side, 0.0), p.shape).copy()

    def mesh(self, res):
        nx = _n_div(2 * self.ex, res)
        x = np.linspace(-self.ex, self.ex, nx)
        top = self.f(x)
        nz = _n_div(float(top.max()), res)
        s = np.linspace(0, 1, nz)
        X, S = np.meshgrid(x, s, indexing="ij")
        Z = S * self.f(X)
        pts = np.stack([X.ravel(), np.full(X.size, self.y0), Z.ravel()], 1)
        tri = _grid_triangles(nx, nz)  # CCW about x cross z = -y
        if self.side > 0:
            tri = tri[:, [0, 2, 1]]
        return pts, tri


# ----------------------------------------------------------------------------- parts


class Part(ABC):
    """A part with known geometry, placed in the world by ``pose`` (4x4 world <- local)."""

    kind: str = ""

    def __init__(self, pose: np.ndarray):
        self.pose = np.asarray(pose, float)
        self._inv = np.linalg.inv(self.pose)
        self._mesh_cache: dict[float, Mesh] = {}

    # -- local-frame geometry, one per subclass
    @abstractmethod
    def _local_mesh(self, res: float) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def _local_closest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def _local_sample(
        self, spacing: float, rng: np.random.Generator, include_bottom: bool
    ) -> tuple[np.ndarray, np.ndarray]: ...

    # -- world-frame API
    def mesh(self, resolution: float = DEFAULT_RESOLUTION) -> Mesh:
        """World-frame triangle mesh, closed where the part is solid.

        Args:
            resolution: target edge length [m].
        """
        key = float(resolution)
        if key not in self._mesh_cache:
            v, t = self._local_mesh(key)
            self._mesh_cache[key] = Mesh(vertices=_transform(self.pose, v), triangles=t.astype(np.int64))
        return self._mesh_cache[key]

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points and outward unit normals there, both (N, 3) world [m].

        Exact (analytic up to ~1e-9 m) for procedural parts; for mesh parts, on the mesh.
        """
        p = np.atleast_2d(np.asarray(points, float))
        q, n = np.empty_like(p), np.empty_like(p)
        # in blocks: the height-field search holds (rows, 49) stencils, GBs for a 1M-point cloud
        for sl in blocks(len(p), CHUNK_ROWS):
            qc, nc = self._local_closest(_transform(self._inv, p[sl]))
            q[sl], n[sl] = _transform(self.pose, qc), _rotate(self.pose, nc)
        return q, n

    def sample_surface(
        self, spacing: float, *, rng: np.random.Generator, include_bottom: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Random surface points, uniform by area, one per ``spacing**2`` [m^2]; world frame.

        Args:
            spacing: mean point spacing [m].
            rng: random generator (``np.random.default_rng(seed)``).
            include_bottom: also sample the face resting on the table (never visible).

        Returns:
            points (N, 3) [m] exactly on the surface, outward unit normals (N, 3).
        """
        if spacing <= 0:
            raise ValueError(f"spacing must be > 0, got {spacing}")
        p, n = self._local_sample(float(spacing), rng, include_bottom)
        return _transform(self.pose, p), _rotate(self.pose, n)

    def area(self, *, include_bottom: bool = False) -> float:
        """Surface area [m^2] from the fine mesh."""
        return float(self._area_local(include_bottom))

    @abstractmethod
    def _area_local(self, include_bottom: bool) -> float: ...

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounding box (min, max) [m]."""
        v = self.mesh().vertices
        return v.min(axis=0), v.max(axis=0)


def _sample_triangles(
    v: np.ndarray, t: np.ndarray, n_pts: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform-by-area points on a triangle set and the index of the triangle each came from."""
    tri = v[t]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(t), size=n_pts, p=area / area.sum())
    r1, r2 = rng.random(n_pts), rng.random(n_pts)
    s = np.sqrt(r1)
    a, b, c = tri[face, 0], tri[face, 1], tri[face, 2]
    pts = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
    return pts, face


class ProceduralPart(Part):
    """A part made of analytic patches: exact closest points and normals."""

    def __init__(self, pose: np.ndarray, patches: list[_Patch]):
        super().__init__(pose)
        self.patches = patches
        self._patch_mesh: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._patch_area: dict[float, np.ndarray] = {}  # the sampler and area() both ask for it

    def _meshes(self, res: float):
        if res not in self._patch_mesh:
            self._patch_mesh[res] = [pt.mesh(res) for pt in self.patches]
        return self._patch_mesh[res]

    def _local_mesh(self, res):
        vs, ts, off = [], [], 0
        for v, t in self._meshes(res):
            vs.append(v)
            ts.append(t + off)
            off += len(v)
        return weld(np.concatenate(vs), np.concatenate(ts))

    def _local_closest(self, p):
        best_q, best_n = self.patches[0].closest(p)
        best_d = np.einsum("ij,ij->i", best_q - p, best_q - p)
        for pt in self.patches[1:]:
            q, n = pt.closest(p)
            d = np.einsum("ij,ij->i", q - p, q - p)
            better = d < best_d
            best_q[better], best_n[better], best_d[better] = q[better], n[better], d[better]
        return best_q, best_n

    def _patch_areas(self, res: float = DEFAULT_RESOLUTION) -> np.ndarray:
        if res not in self._patch_area:
            out = []
            for v, t in self._meshes(res):
                tri = v[t]
                out.append(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
            self._patch_area[res] = np.array(out)
        return self._patch_area[res].copy()

    def _area_local(self, include_bottom):
        a = self._patch_areas()
        keep = np.array([include_bottom or not pt.bottom for pt in self.patches])
        return a[keep].sum()

    def _local_sample(self, spacing, rng, include_bottom):
        # sample the fine tessellation by area, then snap each point onto its own patch
        areas = self._patch_areas()
        pts, nrm = [], []
        for pt, (v, t), a in zip(self.patches, self._meshes(DEFAULT_RESOLUTION), areas, strict=True):
            if pt.bottom and not include_bottom:
                continue
            k = int(rng.poisson(a / spacing**2))
            if k == 0:
                continue
            s, _ = _sample_triangles(v, t, k, rng)
            q, n = pt.closest(s)
            pts.append(q)
            nrm.append(n)
        if not pts:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return np.concatenate(pts), np.concatenate(nrm)


def _solid_slab_patches(hx: float, hy: float, top: Callable | float, *, holes=None, radii=None) -> list[_Patch]:
    """Bottom and the four vertical sides of a slab over |x|<=hx, |y|<=hy whose top is ``top``.

    ``top`` is a constant height or f(x) (a surface extruded along y).
    """
    pat: list[_Patch] = []
    hz = (lambda x: np.full_like(np.asarray(x, float), float(top))) if not callable(top) else top
    # bottom, normal -z: u = x, v = -y
    pat.append(_Rect((0, 0, 0), (1, 0, 0), (0, -1, 0), hx, hy, holes=holes, radii=radii, bottom=True))
    # x = +-hx ends: top constant along y there
    for sx in (1.0, -1.0):
        h_end = float(hz(np.array([sx * hx]))[0])
        # normal +x for sx=+1: u = y, v = z; for -x: u = z, v = y
        u, v = ((0, 1, 0), (0, 0, 1)) if sx > 0 else ((0, 0, 1), (0, 1, 0))
        pat.append(_Rect((sx * hx, 0, h_end / 2), u, v, *((hy, h_end / 2) if sx > 0 else (h_end / 2, hy))))
    for sy in (1.0, -1.0):
        pat.append(_UnderCurve(hz, hx, sy * hy, sy))
    return pat


def _flat_panel(spec: FlatPanel) -> ProceduralPart:
    hx, hy, t = spec.size[0] / 2, spec.size[1] / 2, spec.thickness
    holes = np.array([(x, y, 0.0) for x, y, _ in spec.holes]) if spec.holes else None
    radii = np.array([r for *_, r in spec.holes]) if spec.holes else None
    pat: list[_Patch] = [_Rect((0, 0, t), (1, 0, 0), (0, 1, 0), hx, hy, holes=holes, radii=radii)]
    pat += _solid_slab_patches(hx, hy, t, holes=holes, radii=radii)
    for (x, y, r) in spec.holes:
        pat.append(_CylWall((x, y, t / 2), (0, 0, 1), r, t / 2, sign=-1.0))
    return ProceduralPart(spec.pose.matrix(), pat)


def sine_height(spec: SinePanel) -> Callable:
    """Top height f(x) = thickness + A + A sin(B x) [m] of a sine panel (lowest point = thickness)."""
    a, b, t = spec.amplitude, spec.frequency, spec.thickness

    def f(x):
        return t + a + a * np.sin(b * np.asarray(x, float))

    return f


def _sine_panel(spec: SinePanel) -> ProceduralPart:
    hx, hy = spec.size[0] / 2, spec.size[1] / 2
    a, b = spec.amplitude, spec.frequency
    f = sine_height(spec)

    def h(x, y):
        z = np.zeros_like(x)
        return f(x), a * b * np.cos(b * x), z, -a * b * b * np.sin(b * x), z, z

    pat: list[_Patch] = [_HeightField(h, hx, hy, value=lambda x, y: f(x))]
    pat += _solid_slab_patches(hx, hy, f)
    return ProceduralPart(spec.pose.matrix(), pat)


def hood_height(spec: Hood) -> Callable:
    """Dome h(x, y) = t + c (1 - u^2)(1 - v^2), u = 2x/sx, v = 2y/sy, with its derivatives."""
    sx, sy, c, t = spec.size[0], spec.size[1], spec.crown, spec.thickness

    def h(x, y):
        u, v = 2 * x / sx, 2 * y / sy
        fu, fv = 1 - u * u, 1 - v * v
        return (
            t + c * fu * fv,
            c * fv * (-2 * u) * (2 / sx),
            c * fu * (-2 * v) * (2 / sy),
            c * fv * (-2) * (2 / sx) ** 2,
            c * (4 * u * v) * (2 / sx) * (2 / sy),
            c * fu * (-2) * (2 / sy) ** 2,
        )

    return h


def _hood(spec: Hood) -> ProceduralPart:
    # A solid dome: rim walls of height ``thickness`` all round, flat bottom on the table.
    hx, hy, t = spec.size[0] / 2, spec.size[1] / 2, spec.thickness
    h = hood_height(spec)
    sx, sy, c = spec.size[0], spec.size[1], spec.crown
    pat: list[_Patch] = [
        _HeightField(h, hx, hy, value=lambda x, y: t + c * (1 - (2 * x / sx) ** 2) * (1 - (2 * y / sy) ** 2))
    ]
    pat += _solid_slab_patches(hx, hy, t)
    return ProceduralPart(spec.pose.matrix(), pat)


def _box(spec: BoxPart) -> ProceduralPart:
    hx, hy, hz = spec.size[0] / 2, spec.size[1] / 2, spec.size[2]
    pat: list[_Patch] = [_Rect((0, 0, hz), (1, 0, 0), (0, 1, 0), hx, hy)]
    pat += _solid_slab_patches(hx, hy, hz)
    return ProceduralPart(spec.pose.matrix(), pat)


def _cylinder(spec: Cylinder) -> ProceduralPart:
    r, hl = spec.radius, spec.length / 2
    w = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}[spec.axis]
    c = np.array([0, 0, hl]) if spec.axis == "z" else np.array([0, 0, r])
    pat: list[_Patch] = [_CylWall(c, w, r, hl), _Disk(c + hl * w, w, r), _Disk(c - hl * w, -w, r)]
    if spec.axis == "z":
        pat[2].bottom = True
    return ProceduralPart(spec.pose.matrix(), pat)


# ----------------------------------------------------------------------------- mesh files


#: Most triangles a mesh part may have.
MAX_TRIANGLES = 5_000_000
#: Smallest and largest extent [m] of a scaled mesh part.
MIN_MESH_SIZE, MAX_MESH_SIZE = 0.005, 10.0


def load_mesh_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an STL, PLY or OBJ file. Raises ScanError if unusable."""
    import open3d as o3d

    path = Path(path)
    if path.suffix.lower() not in {".stl", ".ply", ".obj"}:
        raise ScanError(f"{path}: unsupported mesh format {path.suffix!r} (use .stl, .ply or .obj)", stage="part")
    if not path.is_file():
        raise ScanError(f"{path}: mesh file not found", stage="part")
    from paintopt._stdio import native_stderr_to_log
    from paintopt.scan import integrity

    with native_stderr_to_log("open3d"), o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        m = o3d.io.read_triangle_mesh(str(path))
    v, t = np.asarray(m.vertices, float), np.asarray(m.triangles, np.int64)
    # Open3D reads a file cut short without failing (or reads nothing): check it against its own
    # counts first, which says what is wrong more precisely than "no triangles"
    ext = path.suffix.lower()
    if ext == ".ply":
        integrity.check_ply(path, n_vertices=len(v), n_faces=len(t), stage="part")
    elif ext == ".stl":
        integrity.check_stl(path, n_triangles=len(t))
    else:
        integrity.check_obj(path)
    if len(v) == 0 or len(t) == 0:
        raise ScanError(f"{path}: no triangles could be read from the mesh file", stage="part")
    if len(t) > MAX_TRIANGLES:
        raise ScanError(f"{path}: {len(t):,} triangles (at most {MAX_TRIANGLES:,}); decimate the mesh", stage="part")
    if not (np.isfinite(v).all() and (t >= 0).all() and (t < len(v)).all()):
        raise ScanError(f"{path}: the mesh holds non-finite vertices or bad face indices", stage="part")
    return v, t


class MeshFilePart(Part):
    """A part from a triangle-mesh file: scaled, rotated, optionally re-centred, then placed.

    Closest points and normals are on the mesh (face normals; outward if the file's triangles are
    counter-clockwise seen from outside, as STL requires).
    """

    kind = "mesh"

    def __init__(self, pose: np.ndarray, vertices: np.ndarray, triangles: np.ndarray, *, scale: float = 1.0,
                 recenter: bool = True, name: str = "mesh part"):
        super().__init__(pose)
        n_faces = len(triangles)
        v = np.asarray(vertices, float) * scale
        if recenter:
            # centred in x, y and resting on z = 0 once rotated: pose.xyz is then where the part's
            # footprint centre stands, whatever pose.rpy turns it to
            rot = np.asarray(pose, float)[:3, :3]
            vr = v @ rot.T
            lo, hi = vr.min(axis=0), vr.max(axis=0)
            shift = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
            v = v - shift @ rot
        self._v, self._t = weld(v, np.asarray(triangles, np.int64))
        tri = self._v[self._t]
        cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self._area = 0.5 * np.linalg.norm(cr, axis=1)
        ok = self._area > 1e-16
        if not ok.any():
            raise ScanError(f"{name}: all {n_faces:,} faces have zero area (at scale {scale:g}): nothing to paint",
                            stage="part")
        self._t, self._area, cr = self._t[ok], self._area[ok], cr[ok]
        self._fn = _unit(cr)
        zmin = self._v[:, 2].min()
        # faces lying flat on the table (facing down at the lowest level)
        self._bottom = (self._fn[:, 2] < -0.99) & (tri[ok][:, :, 2].max(axis=1) < zmin + 1e-4)
        self._scene = None

    def _raycast_scene(self):
        import open3d as o3d

        if self._scene is None:
            sc = o3d.t.geometry.RaycastingScene()
            sc.add_triangles(o3d.core.Tensor(self._v.astype(np.float32)), o3d.core.Tensor(self._t.astype(np.uint32)))
            self._scene = sc
        return self._scene

    def _local_mesh(self, res):
        return self._v, self._t

    def _local_closest(self, p):
        import open3d as o3d

        ans = self._raycast_scene().compute_closest_points(o3d.core.Tensor(p.astype(np.float32)))
        fid = ans["primitive_ids"].numpy().astype(np.int64)
        q = ans["points"].numpy().astype(float)
        return q, self._fn[fid].copy()

    def _area_local(self, include_bottom):
        return float(self._area[include_bottom | ~self._bottom].sum())

    def _local_sample(self, spacing, rng, include_bottom):
        keep = include_bottom | ~self._bottom
        t = self._t[keep]
        k = int(rng.poisson(self._area[keep].sum() / spacing**2))
        if k == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        pts, face = _sample_triangles(self._v, t, k, rng)
        return pts, self._fn[keep][face]


def make_part(spec: PartSpec) -> Part:
    """The :class:`Part` for a ``scene.part`` spec (procedural or mesh file).

    Procedural parts are cached by spec (specs are frozen), so the stages that each ask for the
    part share one instance and its tessellation; mesh-file parts are read afresh each time.
    """
    if spec.kind == "mesh":
        return _build_part(spec)
    return _cached_part(spec)


@functools.lru_cache(maxsize=32)
def _cached_part(spec: PartSpec) -> Part:
    return _build_part(spec)


def _build_part(spec: PartSpec) -> Part:
    builders: dict[str, Callable[[Any], Part]] = {
        "flat_panel": _flat_panel,
        "sine_panel": _sine_panel,
        "cylinder": _cylinder,
        "box": _box,
        "hood": _hood,
    }
    if spec.kind == "mesh":
        assert isinstance(spec, MeshPart)
        v, t = load_mesh_file(spec.file)
        size = float((v.max(axis=0) - v.min(axis=0)).max()) * spec.scale
        if not MIN_MESH_SIZE <= size <= MAX_MESH_SIZE:
            raise ScanError(f"scene.part.scale: {spec.file} is {size:.4g} m across at scale {spec.scale:g}; "
                            f"a part to paint is {MIN_MESH_SIZE:g}-{MAX_MESH_SIZE:g} m", stage="part")
        part: Part = MeshFilePart(
            spec.pose.matrix(), v, t, scale=spec.scale, recenter=spec.recenter, name=str(spec.file)
        )
    elif spec.kind in builders:
        part = builders[spec.kind](spec)
    else:  # pragma: no cover - the schema rejects unknown kinds
        raise ProblemError("<problem>", "scene.part.kind", f"unknown part kind {spec.kind!r}")
    part.kind = spec.kind
    return part


# ----------------------------------------------------------------------------- scene


def box_mesh(center, size, yaw: float = 0.0) -> Mesh:
    """Closed box mesh: ``center`` (3,) [m], ``size`` (3,) [m], ``yaw`` about z [rad]."""
    hx, hy, hz = np.asarray(size, float) / 2
    corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    v = corners @ R.T + np.asarray(center, float)
    # vertex index = 4*ix + 2*iy + iz; faces CCW from outside
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tri = np.array([t for a, b, c_, d in quads for t in ((a, b, c_), (a, c_, d))], np.int64)
    return Mesh(vertices=v, triangles=tri)


def scene_meshes(problem, *, resolution: float = DEFAULT_RESOLUTION, part: Part | None = None) -> dict[str, Mesh]:
    """World meshes of the scene: ``ground`` and ``table`` (boxes, if enabled) and ``part`` (if known).

    The ground is a box of ``ground.size`` x ``ground.size`` centred under the table, top at
    ``ground.z``; the table a box from ``ground.z`` up to its top at ``table.height``.

    Args:
        resolution: edge length of the part's mesh [m].
        part: an already built part to use instead of building ``scene.part`` again.
    """
    sc = problem.scene
    out: dict[str, Mesh] = {}
    cx, cy = sc.table.center
    if sc.ground.enabled:
        out["ground"] = box_mesh(
            (cx, cy, sc.ground.z - sc.ground.thickness / 2), (sc.ground.size, sc.ground.size, sc.ground.thickness)
        )
    if sc.table.enabled:
        h = sc.table.height - (sc.ground.z if sc.ground.enabled else 0.0)
        z0 = sc.table.height - h
        out["table"] = box_mesh((cx, cy, z0 + h / 2), (*sc.table.size, h), math.radians(sc.table.yaw))
    if part is None and sc.part is not None:
        part = make_part(sc.part)
    if part is not None:
        out["part"] = part.mesh(resolution)
    return out

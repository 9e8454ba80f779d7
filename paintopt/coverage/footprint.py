"""The part's footprint in the raster plane: a frame for the plane and an occupancy grid.

The raster plane is the plane the parallel strokes are laid out in before they are lifted onto the
3D surface. Its normal is (``coverage.raster_plane``):

- ``auto`` (default): ``mean_normal``, unless the cloud is a 3-D body (not a sheet: the
  smallest principal variance is at least :data:`SHEET_PLANARITY` of the middle one) whose mean
  normal leans more than :data:`MAX_VIEW_TILT_DEG` from world +z: then ``world_z``. The mean
  normal of a body seen from one side points at the sensor (a carton seen from across the table:
  79 deg), which would lay the strokes for the sensor's view instead of the part resting on the
  table; a tilted sheet keeps its own plane.
- ``mean_normal``: the mean of the cloud's outward normals, trimmed (normals more than
  60 deg from the running mean are left out, three times, so walls seen obliquely do not tilt
  it). Robust for any part seen from one side (a panel facing up gives world +z whatever the
  sensor's viewing angle; a drum lying down gives the direction the visible half faces).
- ``pca``: the least principal direction of the points, signed to agree with the normals (the
  plane is spanned by the two largest principal directions).
- ``world_z``: world +z, for parts known to face up.

In-plane axes: ``e_u`` is world x projected onto the plane (world y if x is nearly normal to it),
``e_v = normal x e_u`` (right-handed). Raster angles are measured from ``e_u`` toward ``e_v``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from paintopt.exceptions import CoverageError

log = logging.getLogger(__name__)

#: ``auto``: a cloud is a sheet if its smallest principal variance is below this share of the middle one
SHEET_PLANARITY = 0.05
#: ``auto``: a body's mean normal leaning more than this from +z [deg] is the sensor's view, not the part's
MAX_VIEW_TILT_DEG = 20.0


@dataclass(frozen=True)
class RasterFrame:
    """Orthonormal right-handed frame of the raster plane.

    Attributes:
        origin: (3,) a point of the plane (the cloud's centroid) [m].
        e_u, e_v: (3,) in-plane unit axes.
        normal: (3,) unit plane normal, pointing out of the part (toward the sensor side).
    """

    origin: np.ndarray
    e_u: np.ndarray
    e_v: np.ndarray
    normal: np.ndarray

    def to_plane(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 2) plane coordinates (u, v) [m]."""
        d = np.asarray(points, float) - self.origin
        return np.stack([d @ self.e_u, d @ self.e_v], axis=-1)

    def to_world(self, uv: np.ndarray, height: np.ndarray | float = 0.0) -> np.ndarray:
        """(N, 2) plane coordinates and height along the normal [m] -> (N, 3) world points."""
        uv = np.asarray(uv, float)
        h = np.broadcast_to(np.asarray(height, float), uv.shape[:-1])
        return self.origin + uv[..., :1] * self.e_u + uv[..., 1:2] * self.e_v + h[..., None] * self.normal

    def direction(self, angle: float) -> np.ndarray:
        """Unit 3D vector at ``angle`` [rad] in the plane, from e_u toward e_v."""
        return np.cos(angle) * self.e_u + np.sin(angle) * self.e_v


def resolve_raster_plane(points: np.ndarray, normals: np.ndarray, mode: str) -> str:
    """The mode ``auto`` stands for on this cloud (other modes as they are)."""
    if mode != "auto":
        return mode
    ev = np.linalg.eigvalsh(np.cov((points - points.mean(axis=0)).T))
    sheet = ev[0] < SHEET_PLANARITY * max(ev[1], 1e-18)
    try:
        n = raster_frame(points, normals, "mean_normal").normal
    except CoverageError:  # normals all round: no view to follow
        return "world_z"
    tilt = float(np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0))))
    chosen = "mean_normal" if sheet or tilt <= MAX_VIEW_TILT_DEG else "world_z"
    log.debug("raster plane auto: %s (mean normal %.1f deg from +z, planarity %.3f)", chosen, tilt,
              ev[0] / max(ev[1], 1e-18))
    return chosen


def raster_frame(points: np.ndarray, normals: np.ndarray, mode: str = "auto") -> RasterFrame:
    """The raster plane of a cloud (see the module docstring for ``mode``)."""
    mode = resolve_raster_plane(points, normals, mode)
    origin = points.mean(axis=0)
    mean_n = normals.mean(axis=0)
    if mode == "world_z":
        n = np.array([0.0, 0.0, 1.0])
    elif mode == "pca":
        _, vecs = np.linalg.eigh(np.cov((points - origin).T))
        n = vecs[:, 0]
        if n @ mean_n < 0:
            n = -n
    elif mode == "mean_normal":
        norm = np.linalg.norm(mean_n)
        if norm < 0.2:
            # normals cancel out (e.g. a part seen all round): the mean says nothing
            raise CoverageError(
                f"coverage.raster_plane: the cloud's normals point all round (|mean normal| = {norm:.2f}); "
                "use raster_plane: pca or world_z"
            )
        n = mean_n / norm
        # trimmed mean: side walls seen obliquely must not tilt the plane of the main face
        for _ in range(3):
            keep = normals @ n > 0.5
            if keep.sum() < 3:
                break
            m = normals[keep].mean(axis=0)
            n = m / np.linalg.norm(m)
    else:
        raise CoverageError(f"coverage.raster_plane: unknown mode {mode!r}")
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e_u = ref - (ref @ n) * n
    e_u /= np.linalg.norm(e_u)
    e_v = np.cross(n, e_u)
    return RasterFrame(origin=origin, e_u=e_u, e_v=e_v, normal=n)


def _disk(radius_cells: int) -> np.ndarray:
    r = max(int(radius_cells), 0)
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return x * x + y * y <= r * r + r  # a slightly fuller disk than the strict one for small r


@dataclass(frozen=True)
class Footprint:
    """Occupancy grid of the part in the raster plane.

    Cell (i, j) covers u in [u0 + i res, u0 + (i+1) res), v likewise.

    Attributes:
        grid: (nu, nv) bool, True where the part is.
        u0, v0: plane coordinates of the grid's lower corner [m].
        res: cell size [m].
        n_holes: holes kept open (larger than the minimum hole diameter).
        n_filled_holes: holes filled because they were smaller.
    """

    grid: np.ndarray
    u0: float
    v0: float
    res: float
    n_holes: int = 0
    n_filled_holes: int = 0

    @property
    def area(self) -> float:
        """Footprint area in the raster plane [m^2]."""
        return float(self.grid.sum()) * self.res**2

    def cell_centers(self) -> np.ndarray:
        """(K, 2) plane coordinates of the occupied cells' centres [m]."""
        i, j = np.nonzero(self.grid)
        return np.stack([self.u0 + (i + 0.5) * self.res, self.v0 + (j + 0.5) * self.res], axis=1)

    def contains(self, uv: np.ndarray) -> np.ndarray:
        """(...,) bool: is each (..., 2) plane point inside the footprint."""
        uv = np.asarray(uv, float)
        i = np.floor((uv[..., 0] - self.u0) / self.res).astype(np.int64)
        j = np.floor((uv[..., 1] - self.v0) / self.res).astype(np.int64)
        ok = (i >= 0) & (i < self.grid.shape[0]) & (j >= 0) & (j < self.grid.shape[1])
        out = np.zeros(uv.shape[:-1], bool)
        out[ok] = self.grid[i[ok], j[ok]]
        return out


def build_footprint(
    uv: np.ndarray,
    *,
    res: float,
    closing_radius: float,
    min_hole_diameter: float,
    min_component_share: float = 0.005,
) -> Footprint:
    """Occupancy grid of plane points, closed to fill scan gaps, small holes filled.

    Args:
        uv: (N, 2) plane coordinates of the cloud [m].
        res: cell size [m].
        closing_radius: radius of the closing disk [m]; gaps narrower than about twice this close.
        min_hole_diameter: enclosed holes whose equal-area diameter is smaller are filled [m]
            (sprayed over); larger ones stay open so strokes switch the spray off over them.
        min_component_share: separate specks below this share of the area are dropped (stray
            points the scan's clustering let through).
    """
    r_cells = int(np.ceil(closing_radius / res))
    pad = r_cells + 2
    lo = uv.min(axis=0) - pad * res
    nu, nv = (np.ceil((uv.max(axis=0) - lo) / res).astype(int) + pad + 1).tolist()
    if nu * nv > 25_000_000:
        raise CoverageError(
            f"coverage.grid_resolution: {res:g} m gives a {nu} x {nv} footprint grid; use a coarser resolution"
        )
    grid = np.zeros((nu, nv), bool)
    idx = np.floor((uv - lo) / res).astype(np.int64)
    grid[idx[:, 0], idx[:, 1]] = True
    if r_cells > 0:
        grid = ndimage.binary_closing(grid, structure=_disk(r_cells))
    labels, n_comp = ndimage.label(grid)
    if n_comp > 1:
        sizes = np.bincount(labels.ravel())[1:]
        keep = np.flatnonzero(sizes >= min_component_share * sizes.sum()) + 1
        if len(keep) < n_comp:
            log.debug("footprint: dropped %d specks of %d components", n_comp - len(keep), n_comp)
        grid = np.isin(labels, keep)
    filled = ndimage.binary_fill_holes(grid)
    holes, n_h = ndimage.label(filled & ~grid)
    n_small = 0
    if n_h:
        areas = np.bincount(holes.ravel())[1:] * res**2
        diam = 2.0 * np.sqrt(areas / np.pi)
        small = np.flatnonzero(diam < min_hole_diameter) + 1
        n_small = len(small)
        grid = grid | np.isin(holes, small)
    fp = Footprint(grid=grid, u0=float(lo[0]), v0=float(lo[1]), res=res, n_holes=n_h - n_small, n_filled_holes=n_small)
    log.debug("footprint: %d cells, %.4f m^2, %d holes kept, %d filled", grid.sum(), fp.area, fp.n_holes, n_small)
    return fp

"""FCL geometry: robot collision shapes from Pinocchio and the static obstacles of a scene.

Obstacles are boxes, convex pieces and (supported, unused by the scene) triangle meshes. FCL
``Plane``/``Halfspace`` distance queries crash python-fcl 0.7, so the ground is a box under
``ground.z``.

The scanned part is what the robot must not hit, and in general it is known only from the scan.
:func:`height_grid` rebuilds a conservative solid from the cloud: a 2.5-D height map over an xy
grid (highest point per cell), extruded down to the supporting surface (table top or ground).
Overhangs (e.g. under a lying cylinder) are filled, which only errs on the safe side.
:func:`convex_pieces` then covers it with a few convex hulls (one for a flat panel, a box or a
dome), each rising at most a tolerance above it: FCL gives signed distances (penetration depth)
for convex shapes in one GJK/EPA query, where its triangle-mesh distance is unsigned and visits
nearly every triangle when the query object hovers over a flat-ish surface.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import fcl
import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull

from paintopt.exceptions import RobotModelError
from paintopt.types import Mesh

log = logging.getLogger(__name__)

ObstacleRole = Literal["ground", "table", "part", "other"]


@dataclass(frozen=True)
class Obstacle:
    """A static FCL object of the environment.

    Attributes:
        name: unique name, used in pair names (``"<link>:<obstacle>"``).
        role: ``ground``, ``table``, ``part`` or ``other``; the pair exclusions and the nozzle's
            required distance depend on it.
        geometry: the FCL geometry, in its local frame.
        pose: (4, 4) world <- local placement.
        mesh: the same solid as a triangle mesh in world (for plots and tests), if built from one.
        pieces: the solid as convex pieces (:class:`ConvexPieces`); when set, the world
            queries the pieces near each robot element instead of ``geometry``.
    """

    name: str
    role: ObstacleRole
    geometry: fcl.CollisionGeometry
    pose: np.ndarray
    mesh: Mesh | None = None
    pieces: "ConvexPieces | None" = None

    def collision_object(self) -> fcl.CollisionObject:
        return fcl.CollisionObject(self.geometry, fcl_transform(self.pose))


def fcl_transform(pose: np.ndarray) -> fcl.Transform:
    """``fcl.Transform`` from a (4, 4) homogeneous matrix."""
    return fcl.Transform(np.ascontiguousarray(pose[:3, :3]), np.ascontiguousarray(pose[:3, 3]))


def bvh_from_mesh(vertices: np.ndarray, triangles: np.ndarray) -> fcl.BVHModel:
    """An FCL triangle-mesh model (unsigned distance: 0 once in contact)."""
    if len(triangles) == 0:
        raise ValueError("mesh has no triangles")
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(triangles))
    model.addSubModel(np.asarray(vertices, dtype=float), np.asarray(triangles, dtype=np.int64))
    model.endModel()
    return model


#: coal primitive shapes (exact bounding balls and extents; everything else is a mesh or unknown)
PRIMITIVE_SHAPES = ("Box", "Sphere", "Cylinder", "Cone", "Capsule")


def bounding_radius(shape: Any) -> float:
    """Radius [m] of a ball about the shape's origin that holds a coal collision shape: exact for
    the primitives (a cone as its bounding cylinder), meshes by their local AABB, inf if unknown."""
    kind = type(shape).__name__
    if kind == "Sphere":
        return float(shape.radius)
    if kind == "Capsule":
        return float(shape.radius) + float(shape.halfLength)
    if kind in ("Cylinder", "Cone"):
        return math.hypot(float(shape.radius), float(shape.halfLength))
    if kind == "Box":
        return float(np.linalg.norm(np.asarray(shape.halfSide, dtype=float)))
    try:  # meshes and other shapes: the bounding sphere of their local AABB
        g = shape.clone()
        g.computeLocalAABB()
        return float(np.linalg.norm(np.asarray(g.aabb_center, dtype=float))) + float(g.aabb_radius)
    except Exception:  # noqa: BLE001 - an unknown shape gets the global bound
        return math.inf


def fcl_from_coal(shape: Any, *, name: str = "") -> fcl.CollisionGeometry:
    """Convert a Pinocchio (coal) collision shape to the python-fcl equivalent.

    Supported: Box, Sphere, Cylinder, Capsule (length = 2 halfLength, along local z, as in both
    libraries) and triangle meshes (BVH models, e.g. from URDF ``<mesh>`` collision elements).
    """
    kind = type(shape).__name__
    if kind == "Box":
        return fcl.Box(*(2.0 * np.asarray(shape.halfSide, dtype=float)))
    if kind == "Sphere":
        return fcl.Sphere(float(shape.radius))
    if kind == "Cylinder":
        return fcl.Cylinder(float(shape.radius), 2.0 * float(shape.halfLength))
    if kind == "Capsule":
        return fcl.Capsule(float(shape.radius), 2.0 * float(shape.halfLength))
    if kind.startswith("BVHModel") or kind.startswith("Convex"):
        verts = np.array([shape.vertices(i) for i in range(shape.num_vertices)], dtype=float)
        if kind.startswith("Convex"):
            tris = np.array([list(shape.polygons(i)) for i in range(shape.num_polygons)], dtype=np.int64)
        else:
            tris = np.array([list(shape.tri_indices(i)) for i in range(shape.num_tris)], dtype=np.int64)
        return bvh_from_mesh(verts, tris.reshape(-1, 3))
    raise RobotModelError(f"collision geometry {name!r}: shape type {kind} is not supported by the FCL world")


def box_mesh(size: np.ndarray, pose: np.ndarray) -> Mesh:
    """Triangle mesh of a box of full extents ``size`` [m] placed at ``pose`` (centre)."""
    h = 0.5 * np.asarray(size, dtype=float)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * h
    verts = corners @ pose[:3, :3].T + pose[:3, 3]
    # vertex index = 4*ix + 2*iy + iz (ix, iy, iz in {0, 1}); faces counter-clockwise from outside
    tris = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # -x
            [4, 6, 7], [4, 7, 5],  # +x
            [0, 4, 5], [0, 5, 1],  # -y
            [2, 3, 7], [2, 7, 6],  # +y
            [0, 2, 6], [0, 6, 4],  # -z
            [1, 5, 7], [1, 7, 3],  # +z
        ]
    )
    return Mesh(vertices=verts, triangles=tris)


def box_obstacle(name: str, role: ObstacleRole, *, size: np.ndarray, pose: np.ndarray) -> Obstacle:
    """A box obstacle: ``size`` full extents [m], ``pose`` (4, 4) world <- box centre."""
    size = np.asarray(size, dtype=float)
    return Obstacle(name=name, role=role, geometry=fcl.Box(*size), pose=np.array(pose, dtype=float),
                    mesh=box_mesh(size, pose))


def ground_obstacle(
    *, z: float, thickness: float, size: float, center_xy: tuple[float, float] = (0.0, 0.0)
) -> Obstacle:
    """The ground as a ``size`` x ``size`` x ``thickness`` box whose top face is at ``z`` [m]."""
    pose = np.eye(4)
    pose[:3, 3] = (center_xy[0], center_xy[1], z - 0.5 * thickness)
    return box_obstacle("ground", "ground", size=np.array([size, size, thickness]), pose=pose)


def table_obstacle(*, center_xy: tuple[float, float], size_xy: tuple[float, float], top_z: float,
                   bottom_z: float, yaw: float = 0.0) -> Obstacle:
    """The table as a solid box from ``bottom_z`` up to its top ``top_z`` [m]; ``yaw`` [rad].

    Solid down to the floor: the robot must not reach under the table either.
    """
    if top_z <= bottom_z:
        raise ValueError(f"table top {top_z} m must be above its bottom {bottom_z} m")
    pose = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = (center_xy[0], center_xy[1], 0.5 * (top_z + bottom_z))
    return box_obstacle("table", "table", size=np.array([size_xy[0], size_xy[1], top_z - bottom_z]), pose=pose)


def mesh_obstacle(name: str, role: ObstacleRole, mesh: Mesh) -> Obstacle:
    """A triangle-mesh obstacle (vertices already in world, so its pose is the identity)."""
    return Obstacle(name=name, role=role, geometry=bvh_from_mesh(mesh.vertices, mesh.triangles),
                    pose=np.eye(4), mesh=mesh)


@dataclass(frozen=True)
class HeightGrid:
    """A 2.5-D height map of a part: occupied xy cells, each a flat-topped column.

    Attributes:
        origin: (2,) xy of the grid's corner (0, 0) [m].
        cell: cell size [m].
        occupied: (nx, ny) cells that hold the part.
        top: (nx, ny) column tops [m]: the highest point in the cell (-inf where unused).
        base: (nx, ny) column bottoms [m]: the supporting surface (+inf where unused).
    """

    origin: np.ndarray
    cell: float
    occupied: np.ndarray
    top: np.ndarray
    base: np.ndarray

    def mesh(self, cells: tuple[slice, slice] | None = None, *, bottom: bool = True) -> Mesh:
        """The boundary of the union of the occupied columns (optionally a window ``cells`` of
        them) as triangles, counter-clockwise seen from outside: tops, bottoms (``bottom``) and
        the parts of the walls no neighbouring column covers. The surface is closed, though
        faces meet along partial edges (vertices are not shared between faces)."""
        sx, sy = cells if cells is not None else (slice(None), slice(None))
        occ = np.zeros_like(self.occupied)
        occ[sx, sy] = self.occupied[sx, sy]
        return _columns_mesh(occ, self.top, self.base, self.origin, self.cell, bottom=bottom)


def height_grid(
    points: np.ndarray,
    *,
    cell: float,
    support_z: Callable[[np.ndarray], np.ndarray],
    close_gaps: int = 1,
) -> HeightGrid:
    """Conservative 2.5-D height map of a surface point cloud.

    Each xy cell of size ``cell`` [m] that holds points becomes a flat-topped column from the
    supporting surface up to its highest point (so a lying cylinder's underside is filled:
    conservative), and no higher. Gaps of up to ``close_gaps`` cells (occlusion shadows, sparse
    sampling, small holes) are closed morphologically and take the height of their highest
    neighbour.

    Args:
        points: (N, 3) surface points in world [m].
        cell: grid cell size [m].
        support_z: maps (K, 2) xy positions [m] to the height [m] of the surface the part rests
            on there (table top or ground).
        close_gaps: closing iterations (0 = none).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points must be a non-empty (N, 3) array, got shape {pts.shape}")
    if cell <= 0:
        raise ValueError(f"cell must be > 0, got {cell}")
    pad = close_gaps + 1
    origin = pts[:, :2].min(axis=0) - pad * cell
    idx = np.floor((pts[:, :2] - origin) / cell).astype(np.int64)
    nx, ny = idx.max(axis=0) + pad + 1
    height = np.full((nx, ny), -np.inf)
    np.maximum.at(height, (idx[:, 0], idx[:, 1]), pts[:, 2])
    occ = np.isfinite(height)
    if close_gaps > 0:
        closed = ndimage.binary_closing(occ, structure=np.ones((3, 3), bool), iterations=close_gaps)
        filled = closed & ~occ
        if filled.any():
            around = ndimage.maximum_filter(np.where(occ, height, -np.inf), size=2 * close_gaps + 1,
                                            mode="constant", cval=-np.inf)
            height[filled] = around[filled]
        occ = closed & np.isfinite(height)
    centers = origin + (np.argwhere(occ) + 0.5) * cell
    base = np.full((nx, ny), np.inf)
    base[occ] = np.minimum(np.asarray(support_z(centers), dtype=float), height[occ] - 1e-3)
    top = np.where(occ, height, -np.inf)
    return HeightGrid(origin=origin, cell=float(cell), occupied=occ, top=top, base=base)


def _quads(p0: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quads p0, p0 + u, p0 + u + v, p0 + v (normal u x v) as vertices and two triangles each."""
    k = len(p0)
    verts = np.stack([p0, p0 + u, p0 + u + v, p0 + v], axis=1).reshape(-1, 3)
    base = 4 * np.arange(k)[:, None]
    tris = np.concatenate([base + (0, 1, 2), base + (0, 2, 3)], axis=1).reshape(-1, 3)
    return verts, tris


def _columns_mesh(occ: np.ndarray, top: np.ndarray, base: np.ndarray, origin: np.ndarray, cell: float,
                  *, bottom: bool) -> Mesh:
    oi, oj = np.nonzero(occ)
    t, b = top[oi, oj], base[oi, oj]
    x0, y0 = origin[0] + oi * cell, origin[1] + oj * cell
    zeros = np.zeros(len(oi))
    ex, ey = np.array([cell, 0.0, 0.0]), np.array([0.0, cell, 0.0])
    p0s, us, vs = [np.column_stack([x0, y0, t])], [np.tile(ex, (len(oi), 1))], [np.tile(ey, (len(oi), 1))]
    if bottom:
        p0s.append(np.column_stack([x0, y0, b]))
        us.append(np.tile(ey, (len(oi), 1)))
        vs.append(np.tile(ex, (len(oi), 1)))
    occ_pad = np.pad(occ, 1, constant_values=False)
    top_pad = np.pad(top, 1, constant_values=-np.inf)
    base_pad = np.pad(base, 1, constant_values=np.inf)
    # (neighbour offset, wall origin offset in cells, direction along the wall, whether u is that
    # direction and v the height): u x v points outward
    walls = (
        ((-1, 0), (0, 0), ey, False),
        ((1, 0), (1, 0), ey, True),
        ((0, -1), (0, 0), ex, True),
        ((0, 1), (0, 1), ex, False),
    )
    for (di, dj), (ox, oy), along_dir, along_first in walls:
        n_occ = occ_pad[oi + 1 + di, oj + 1 + dj]
        nt = np.where(n_occ, top_pad[oi + 1 + di, oj + 1 + dj], np.inf)  # empty: covers nothing
        nb = np.where(n_occ, base_pad[oi + 1 + di, oj + 1 + dj], np.inf)
        # uncovered parts of [b, t]: below the neighbour's base and above its top
        for z0, z1 in ((b, np.minimum(t, nb)), (np.maximum(b, nt), t)):
            m = z1 > z0 + 1e-12
            if not m.any():
                continue
            p0 = np.column_stack([x0[m] + ox * cell, y0[m] + oy * cell, z0[m]])
            h = np.column_stack([zeros[m], zeros[m], (z1 - z0)[m]])
            along = np.tile(along_dir, (int(m.sum()), 1))
            u, v = (along, h) if along_first else (h, along)
            p0s.append(p0)
            us.append(u)
            vs.append(v)
    verts, tris = _quads(np.vstack(p0s), np.vstack(us), np.vstack(vs))
    return Mesh(vertices=verts, triangles=tris.astype(np.int64))


def heightmap_obstacle(name: str, role: ObstacleRole, grid: "HeightGrid", *, tolerance: float) -> Obstacle:
    """A height-map solid as an obstacle made of convex pieces (see :func:`convex_pieces`); its
    ``geometry`` is the hull of all of them (conservative; the world queries the pieces), since a
    BVH of the column mesh costs more to build than the pieces themselves."""
    pieces = convex_pieces(grid, tolerance=tolerance)
    v, t = convex_hull(np.vstack(pieces.hulls))
    return Obstacle(name=name, role=role, geometry=fcl_convex(v, t), pose=np.eye(4), mesh=pieces.mesh, pieces=pieces)


def heightmap_mesh(
    points: np.ndarray,
    *,
    cell: float,
    support_z: Callable[[np.ndarray], np.ndarray],
    close_gaps: int = 1,
) -> Mesh:
    """Closed, conservative solid from a surface point cloud (see :func:`height_grid`).

    Returns:
        The boundary of the columns, faces counter-clockwise seen from outside.
    """
    return height_grid(points, cell=cell, support_z=support_z, close_gaps=close_gaps).mesh()


@dataclass(frozen=True)
class ConvexPieces:
    """A solid approximated from outside by convex pieces, for fast signed-distance queries.

    FCL's triangle-mesh distance visits every triangle about as near as the best one (from a
    nozzle 15 cm above a panel: all of them, ~2 us each), and it is unsigned. A convex piece is
    one GJK/EPA query (~6 us) with penetration depth.

    Attributes:
        geometries: one ``fcl.Convex`` per piece, in world coordinates (identity pose).
        lower, upper: (K, 3) axis-aligned bounds of each piece [m].
        mesh: the solid the pieces cover, as one mesh (for plots, export and tests).
        hulls: each piece's hull vertices, (V_k, 3) [m] (python-fcl does not give them back).
        overfill: how far [m] the pieces reach beyond that solid, at most (see
            :func:`convex_pieces`).
    """

    geometries: tuple[fcl.Convex, ...]
    lower: np.ndarray
    upper: np.ndarray
    mesh: Mesh
    hulls: tuple[np.ndarray, ...] = ()
    overfill: float = 0.0


def convex_hull(points: np.ndarray | ConvexHull) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of (N, 3) points (or a ready hull): (V, 3) hull vertices and (F, 3) outward
    triangles."""
    hull = points if isinstance(points, ConvexHull) else ConvexHull(np.asarray(points, dtype=float))
    verts = hull.points[hull.vertices]
    remap = -np.ones(len(hull.points), dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    tris = remap[hull.simplices]
    normal = np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])
    inward = np.einsum("ij,ij->i", normal, verts[tris[:, 0]] - verts.mean(axis=0)) < 0.0
    tris[inward] = tris[inward][:, ::-1]
    return verts, tris


def fcl_convex(vertices: np.ndarray, triangles: np.ndarray) -> fcl.Convex:
    faces = np.hstack([np.full((len(triangles), 1), 3), triangles]).ravel().astype(np.int64)
    return fcl.Convex(np.ascontiguousarray(vertices, dtype=float), len(triangles), faces)


# where the pieces' overfill is sampled in each cell, in cells: corners (just inside), edge
# midpoints and centre; a hull's top is piecewise linear between cell corners, so its rise above a
# flat column top peaks on the cell's outline
_SUB = np.array([1e-6, 0.5, 1.0 - 1e-6])


def _window_vertices(grid: HeightGrid, win: tuple[slice, slice]) -> np.ndarray:
    """The corners of the window's columns that can be hull vertices: per grid corner, the
    highest top and the lowest base of the occupied cells around it."""
    occ = grid.occupied[win]
    oi, oj = np.nonzero(occ)
    t, b = grid.top[win][oi, oj], grid.base[win][oi, oj]
    top = np.full((occ.shape[0] + 1, occ.shape[1] + 1), -np.inf)
    bot = np.full_like(top, np.inf)
    for di in (0, 1):
        for dj in (0, 1):
            np.maximum.at(top, (oi + di, oj + dj), t)
            np.minimum.at(bot, (oi + di, oj + dj), b)
    ci, cj = np.nonzero(np.isfinite(top))
    xy = grid.origin + np.stack([ci + win[0].start, cj + win[1].start], axis=1) * grid.cell
    return np.vstack([np.column_stack([xy, top[ci, cj]]), np.column_stack([xy, bot[ci, cj]])])


def _hull_overfill(hull: ConvexHull, grid: HeightGrid, win: tuple[slice, slice], outside: np.ndarray,
                   ref_top: np.ndarray, *, centres_only: bool = False) -> float:
    """How far [m] the hull reaches beyond the height-map solid in the window: above an occupied
    column's top, or horizontally beyond the outline into empty cells (``outside``: distance [m]
    of each sample of the half-cell lattice to the nearest occupied cell). ``centres_only``: a
    quick lower bound from the cell centres."""
    i0, i1, j0, j1 = win[0].start, win[0].stop, win[1].start, win[1].stop
    ii, jj = (a.ravel() for a in np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij"))
    si, sj = (a.ravel() for a in np.meshgrid(np.arange(3), np.arange(3), indexing="ij"))
    if centres_only:
        si, sj = np.array([1]), np.array([1])
    ns = len(si)
    ci, cj = np.repeat(ii, ns), np.repeat(jj, ns)
    ki, kj = np.tile(si, len(ii)), np.tile(sj, len(ii))
    xy = grid.origin + np.stack([ci + _SUB[ki], cj + _SUB[kj]], axis=1) * grid.cell
    occ = grid.occupied[ci, cj]
    eq = hull.equations  # n . p + d <= 0 inside, n outward unit
    nz = eq[:, 2]
    side = np.abs(nz) < 1e-9
    inside = np.ones(len(xy), dtype=bool)
    if side.any():
        inside &= np.all(xy @ eq[side, :2].T + eq[side, 3] < -1e-9, axis=1)
    up, down = nz > 1e-9, nz < -1e-9
    top = np.min(-(xy @ eq[up, :2].T + eq[up, 3]) / nz[up], axis=1)
    bottom = np.max(-(xy @ eq[down, :2].T + eq[down, 3]) / nz[down], axis=1) if down.any() else -np.inf
    inside &= top > bottom + 1e-9
    if not inside.any():
        return 0.0
    rise = np.where(occ, top - ref_top[ci, cj], outside[2 * ci + ki, 2 * cj + kj])
    return float(np.max(rise[inside]))


def _trim(occ: np.ndarray, win: tuple[slice, slice]) -> tuple[slice, slice] | None:
    sub = occ[win]
    if not sub.any():
        return None
    xs, ys = np.nonzero(sub.any(axis=1))[0], np.nonzero(sub.any(axis=0))[0]
    return (
        slice(win[0].start + xs[0], win[0].start + xs[-1] + 1),
        slice(win[1].start + ys[0], win[1].start + ys[-1] + 1),
    )


def convex_pieces(grid: HeightGrid, *, tolerance: float, max_pieces: int = 4096) -> ConvexPieces:
    """Cover a height-map solid with convex hulls of xy windows, split until each is tight.

    Starting from the whole grid, a window's convex hull is kept if it reaches at most
    ``tolerance`` [m] beyond the solid: above a column's top (the highest of its 3 x 3
    neighbourhood, at most ``tolerance`` above its own), or sideways past the outline (flat
    panels, boxes, lying cylinders and domes are one piece); otherwise the window is halved along
    its longer side. A single cell is its own column, exact. The pieces contain the solid.
    Past ``max_pieces`` (a safeguard) windows are kept as they are; the overfill reached is
    logged and kept in :attr:`ConvexPieces.overfill`.
    """
    occ = grid.occupied
    n0 = occ.shape
    # half-cell lattice: point (a, b) is at origin + (a, b) cell / 2; on an occupied cell's square: 0
    lattice = np.zeros((2 * n0[0] + 1, 2 * n0[1] + 1), dtype=bool)
    oi, oj = np.nonzero(occ)
    for da in range(3):
        for db in range(3):
            lattice[2 * oi + da, 2 * oj + db] = True
    outside = ndimage.distance_transform_edt(~lattice) * (0.5 * grid.cell)
    # a cell's top is its highest point, so scan noise makes neighbouring tops differ by a few mm
    # where the surface is smooth: measured against the top alone, hulls would split down to
    # single cells; up to half the tolerance of that difference is forgiven
    ref_top = np.minimum(ndimage.maximum_filter(grid.top, size=3, mode="nearest"), grid.top + tolerance)
    stack = [_trim(occ, (slice(0, n0[0]), slice(0, n0[1])))]
    geoms: list[Any] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    hulls: list[np.ndarray] = []
    worst = 0.0
    while stack:
        win = stack.pop()
        if win is None:
            continue
        nx, ny = win[0].stop - win[0].start, win[1].stop - win[1].start
        verts = _window_vertices(grid, win)
        single = nx == 1 and ny == 1
        capped = len(geoms) + len(stack) >= max_pieces
        hull = ConvexHull(verts)
        over = 0.0
        if not single:
            over = _hull_overfill(hull, grid, win, outside, ref_top, centres_only=True)
            if over <= tolerance:
                over = _hull_overfill(hull, grid, win, outside, ref_top)
        if over > tolerance and not single and not capped:
            if nx >= ny:
                mid = win[0].start + nx // 2
                halves = ((slice(win[0].start, mid), win[1]), (slice(mid, win[0].stop), win[1]))
            else:
                mid = win[1].start + ny // 2
                halves = ((win[0], slice(win[1].start, mid)), (win[0], slice(mid, win[1].stop)))
            stack.extend(_trim(occ, h) for h in halves)
            continue
        worst = max(worst, over)
        v, t = convex_hull(hull)
        geoms.append(fcl_convex(v, t))
        hulls.append(v)
        lo.append(v.min(axis=0))
        hi.append(v.max(axis=0))
    if worst > tolerance:
        log.warning("convex pieces: capped at %d pieces, up to %.1f mm beyond the solid (tolerance %.1f mm)",
                    len(geoms), 1e3 * worst, 1e3 * tolerance)
    return ConvexPieces(tuple(geoms), np.array(lo), np.array(hi), grid.mesh(), hulls=tuple(hulls), overfill=worst)

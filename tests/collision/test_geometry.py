"""Obstacle geometry: boxes, the height-map solid rebuilt from points, its convex pieces."""

from __future__ import annotations

import fcl
import numpy as np
import pytest

from paintopt.collision.geometry import (
    box_mesh,
    convex_pieces,
    fcl_from_coal,
    ground_obstacle,
    height_grid,
    heightmap_mesh,
    table_obstacle,
)

REQ = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)


def _volume(v: np.ndarray, t: np.ndarray) -> float:
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _edges_shared_twice(t: np.ndarray) -> bool:
    e = np.sort(np.vstack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def test_box_mesh_is_closed_and_outward() -> None:
    pose = np.eye(4)
    pose[:3, 3] = (1.0, -2.0, 0.5)
    m = box_mesh(np.array([0.2, 0.3, 0.4]), pose)
    assert _edges_shared_twice(m.triangles)
    assert _volume(m.vertices, m.triangles) == pytest.approx(0.2 * 0.3 * 0.4)


def test_ground_and_table_boxes() -> None:
    g = ground_obstacle(z=0.0, thickness=2.0, size=6.0, center_xy=(0.4, 0.0))
    assert isinstance(g.geometry, fcl.Box)
    assert g.mesh.vertices[:, 2].max() == pytest.approx(0.0) and g.mesh.vertices[:, 2].min() == pytest.approx(-2.0)
    t = table_obstacle(center_xy=(0.4, 0.0), size_xy=(1.1, 0.8), top_z=0.3, bottom_z=0.0, yaw=np.pi / 2)
    lo, hi = t.mesh.vertices.min(0), t.mesh.vertices.max(0)
    np.testing.assert_allclose(lo, [0.4 - 0.4, -0.55, 0.0], atol=1e-12)  # yawed 90 deg: x, y swap
    np.testing.assert_allclose(hi, [0.4 + 0.4, 0.55, 0.3], atol=1e-12)
    # FCL agrees with the box: a sphere 0.1 above the table top
    s = fcl.CollisionObject(fcl.Sphere(0.05), fcl.Transform(np.eye(3), np.array([0.5, 0.1, 0.45])))
    assert fcl.distance(s, t.collision_object(), REQ, fcl.DistanceResult()) == pytest.approx(0.1, abs=1e-4)


def test_fcl_from_coal_dimensions() -> None:
    import coal

    assert np.allclose(fcl_from_coal(coal.Box(0.1, 0.2, 0.3)).side, [0.1, 0.2, 0.3])
    c = fcl_from_coal(coal.Cylinder(0.05, 0.4))
    assert (c.radius, c.lz) == pytest.approx((0.05, 0.4))
    c = fcl_from_coal(coal.Capsule(0.05, 0.4))
    assert (c.radius, c.lz) == pytest.approx((0.05, 0.4))
    assert fcl_from_coal(coal.Sphere(0.07)).radius == pytest.approx(0.07)


def _table_support(xy: np.ndarray) -> np.ndarray:
    return np.full(len(xy), 0.3)


def _slab_points(rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """Top of a 0.2 x 0.1 slab at z = 0.35 standing on a table top at z = 0.3."""
    xy = rng.uniform([0.4, -0.05], [0.6, 0.05], size=(n, 2))
    return np.column_stack([xy, np.full(n, 0.35)])


def _area_vector(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    return 0.5 * np.cross(b - a, c - a).sum(axis=0)


def test_heightmap_mesh_closed_volume_and_conservative() -> None:
    rng = np.random.default_rng(0)
    pts = _slab_points(rng)
    pts[:100, 2] = 0.37  # a few higher points: columns of two heights, walls between them
    cell = 0.01
    grid = height_grid(pts, cell=cell, support_z=_table_support)
    m = grid.mesh()
    # closed: the outward area vectors cancel; the divergence theorem gives the columns' volume
    np.testing.assert_allclose(_area_vector(m.vertices, m.triangles), 0.0, atol=1e-12)
    occ = grid.occupied
    assert _volume(m.vertices, m.triangles) == pytest.approx(cell**2 * np.sum(grid.top[occ] - grid.base[occ]))
    m = heightmap_mesh(_slab_points(rng), cell=cell, support_z=_table_support)
    vol = _volume(m.vertices, m.triangles)
    # cells cover the slab's footprint, rounded out to whole cells: at most one cell per side
    assert 0.2 * 0.1 * 0.05 - 1e-12 <= vol <= (0.2 + 2 * cell) * (0.1 + 2 * cell) * 0.05
    assert m.vertices[:, 2].max() == pytest.approx(0.35) and m.vertices[:, 2].min() == pytest.approx(0.3)


def test_heightmap_closes_small_gaps() -> None:
    rng = np.random.default_rng(1)
    pts = _slab_points(rng)
    pts = pts[np.linalg.norm(pts[:, :2] - (0.505, 0.005), axis=1) > 0.008]  # an occlusion shadow
    for close, expect in ((1, True), (0, False)):
        grid = height_grid(pts, cell=0.01, support_z=_table_support, close_gaps=close)
        i, j = np.floor(((0.505, 0.005) - grid.origin) / grid.cell).astype(int)
        assert bool(grid.occupied[i, j]) is expect
        if expect:
            assert grid.top[i, j] == pytest.approx(0.35)


def _sine_points(rng: np.random.Generator, n: int = 20000) -> np.ndarray:
    xy = rng.uniform([0.3, -0.15], [0.7, 0.15], size=(n, 2))
    return np.column_stack([xy, 0.36 + 0.03 * np.sin(15.0 * (xy[:, 0] - 0.5))])


def _sphere_at(p: np.ndarray, r: float = 1e-3) -> fcl.CollisionObject:
    return fcl.CollisionObject(fcl.Sphere(r), fcl.Transform(np.eye(3), np.asarray(p, float)))


def _union_distance(pieces, p: np.ndarray) -> float:
    o = _sphere_at(p)
    return min(fcl.distance(o, fcl.CollisionObject(g, fcl.Transform()), REQ, fcl.DistanceResult())
               for g in pieces.geometries) + 1e-3


def test_convex_pieces_flat_slab_is_one_piece() -> None:
    grid = height_grid(_slab_points(np.random.default_rng(2)), cell=0.01, support_z=_table_support)
    pieces = convex_pieces(grid, tolerance=0.005)
    assert len(pieces.geometries) == 1


def test_convex_pieces_contain_the_surface_and_are_tight() -> None:
    rng = np.random.default_rng(3)
    pts = _sine_points(rng)
    cell, tol = 0.01, 0.005
    grid = height_grid(pts, cell=cell, support_z=_table_support)
    pieces = convex_pieces(grid, tolerance=tol)
    assert 3 <= len(pieces.geometries) <= 100
    # analytic surface points (independent of the samples): inside (or on) the pieces ...
    x = np.linspace(0.31, 0.69, 15)
    y = np.linspace(-0.14, 0.14, 5)
    X, Y = np.meshgrid(x, y)
    surf = np.column_stack([X.ravel(), Y.ravel(), 0.36 + 0.03 * np.sin(15.0 * (X.ravel() - 0.5))])
    below = [_union_distance(pieces, p - (0, 0, 0.002)) for p in surf]
    assert max(below) <= 1e-4
    # ... and points above the surface by the height map's resolution (slope A B = 0.45 times a
    # cell) plus the hull tolerance are outside
    lift = 0.45 * cell + tol + 0.002
    above = [_union_distance(pieces, p + (0, 0, lift)) for p in surf]
    assert min(above) > 0.0


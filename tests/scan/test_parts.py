"""Parts: exact closest points / normals against independent formulas and brute force."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from scipy.spatial import cKDTree

from paintopt.exceptions import ScanError
from paintopt.problem import BoxPart, Cylinder, FlatPanel, Hood, MeshPart, Pose, SinePanel
from paintopt.scan.parts import box_mesh, make_part

POSE = Pose(xyz=(0.5, 0.05, 0.3), rpy=(0.0, 0.0, 25.0))


def _to_local(pose: Pose, p: np.ndarray) -> np.ndarray:
    T = pose.matrix()
    return (p - T[:3, 3]) @ T[:3, :3]


def _rot(pose: Pose, v: np.ndarray) -> np.ndarray:
    return v @ pose.matrix()[:3, :3].T


def _near_top(rng, n, sx, sy, zlo, zhi):
    return np.stack([rng.uniform(-sx / 2, sx / 2, n), rng.uniform(-sy / 2, sy / 2, n), rng.uniform(zlo, zhi, n)], 1)


def test_sine_panel_closest_matches_brute_force():
    spec = SinePanel(kind="sine_panel", pose=POSE, size=(0.4, 0.3), amplitude=0.03, frequency=15.0, thickness=0.05)
    part = make_part(spec)
    A, B, t = 0.03, 15.0, 0.05
    # brute force: the top surface sampled every 0.2 mm in x (it is constant along y)
    xs = np.arange(-0.2, 0.2 + 1e-9, 0.0002)
    zs = t + A + A * np.sin(B * xs)
    rng = np.random.default_rng(1)
    q_loc = _near_top(rng, 300, 0.36, 0.26, 0.09, 0.16)  # above the top, inside the footprint
    p = POSE.matrix()[:3, :3] @ q_loc.T
    p = p.T + POSE.matrix()[:3, 3]
    q, n = part.closest(p)
    d_brute = np.min(np.hypot(xs[None, :] - q_loc[:, :1], zs[None, :] - q_loc[:, 2:]), axis=1)
    d = np.linalg.norm(q - p, axis=1)
    assert np.all(d <= d_brute + 1e-9)  # never worse than brute force
    assert np.all(d >= d_brute - 2e-5)  # and brute force (0.2 mm grid) is within its resolution
    ql = _to_local(POSE, q)
    np.testing.assert_allclose(ql[:, 2], t + A + A * np.sin(B * ql[:, 0]), atol=1e-12)
    n_true = np.stack([-A * B * np.cos(B * ql[:, 0]), np.zeros(len(ql)), np.ones(len(ql))], 1)
    n_true /= np.linalg.norm(n_true, axis=1, keepdims=True)
    np.testing.assert_allclose(n, _rot(POSE, n_true), atol=1e-9)
    # the offset p - q is along the normal (first-order optimality) away from the panel's ends
    off = (p - q) / d[:, None]
    inner = np.abs(ql[:, 0]) < 0.2 - 1e-9
    assert inner.sum() > 250
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", off, n))[inner], 1.0, atol=1e-6)


def test_hood_closest_matches_brute_force():
    spec = Hood(kind="hood", size=(0.5, 0.4), crown=0.08, thickness=0.01)
    part = make_part(spec)
    g = np.arange(-1, 1 + 1e-9, 0.0025)
    U, V = np.meshgrid(g * 0.25, g * 0.2, indexing="ij")
    Z = 0.01 + 0.08 * (1 - (U / 0.25) ** 2) * (1 - (V / 0.2) ** 2)
    tree = cKDTree(np.stack([U.ravel(), V.ravel(), Z.ravel()], 1))
    rng = np.random.default_rng(2)
    p = _near_top(rng, 300, 0.4, 0.3, 0.1, 0.15)
    q, n = part.closest(p)
    d = np.linalg.norm(q - p, axis=1)
    d_brute, _ = tree.query(p)
    assert np.all(d <= d_brute + 1e-9)
    assert np.all(d >= d_brute - 2e-4)
    # analytic normal of the dome, written out here
    u, v = q[:, 0], q[:, 1]
    hx = 0.08 * (1 - (v / 0.2) ** 2) * (-2 * u / 0.25**2)
    hy = 0.08 * (1 - (u / 0.25) ** 2) * (-2 * v / 0.2**2)
    nt = np.stack([-hx, -hy, np.ones_like(u)], 1)
    np.testing.assert_allclose(n, nt / np.linalg.norm(nt, axis=1, keepdims=True), atol=1e-9)


def test_box_closest_outside_matches_distance_formula():
    spec = BoxPart(kind="box", pose=POSE, size=(0.3, 0.2, 0.15))
    part = make_part(spec)
    rng = np.random.default_rng(3)
    loc = rng.uniform([-0.3, -0.2, -0.1], [0.3, 0.2, 0.3], (400, 3))
    h = np.array([0.15, 0.1, 0.075])
    c = loc - [0, 0, 0.075]
    outside = np.any(np.abs(c) > h, axis=1)
    loc, c = loc[outside], c[outside]
    d_true = np.linalg.norm(np.maximum(np.abs(c) - h, 0), axis=1)
    p = loc @ POSE.matrix()[:3, :3].T + POSE.matrix()[:3, 3]
    q, n = part.closest(p)
    np.testing.assert_allclose(np.linalg.norm(q - p, axis=1), d_true, atol=1e-12)
    # inside a face region the normal is that face's axis
    face = (np.abs(c) > h).sum(axis=1) == 1
    ax = np.argmax(np.abs(c) - h, axis=1)
    nt = np.zeros_like(c)
    nt[np.arange(len(c)), ax] = np.sign(c[np.arange(len(c)), ax])
    np.testing.assert_allclose(n[face], _rot(POSE, nt[face]), atol=1e-12)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_cylinder_wall_closest_and_resting_on_table(axis):
    spec = Cylinder(kind="cylinder", radius=0.12, length=0.4, axis=axis)
    part = make_part(spec)
    lo, hi = part.bounds()
    assert lo[2] == pytest.approx(0.0, abs=1e-12)  # rests on z = 0
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-3)  # centred in x, y
    w = {"x": 0, "y": 1, "z": 2}[axis]
    c = np.array([0.0, 0.0, 0.12 if axis != "z" else 0.2])
    rng = np.random.default_rng(4)
    # points 1-5 cm outside the wall, away from the caps
    s = rng.uniform(-0.15, 0.15, 200)
    ang = rng.uniform(0, 2 * math.pi, 200)
    r = 0.12 + rng.uniform(0.01, 0.05, 200)
    e1, e2 = [k for k in range(3) if k != w]
    p = np.tile(c, (200, 1))
    p[:, w] += s
    p[:, e1] += r * np.cos(ang)
    p[:, e2] += r * np.sin(ang)
    q, n = part.closest(p)
    np.testing.assert_allclose(np.linalg.norm(q - p, axis=1), r - 0.12, atol=1e-12)
    radial = np.zeros_like(p)
    radial[:, e1], radial[:, e2] = np.cos(ang), np.sin(ang)
    np.testing.assert_allclose(n, radial, atol=1e-12)


def test_flat_panel_holes_closest_cases():
    spec = FlatPanel(kind="flat_panel", size=(0.4, 0.3), thickness=0.02, holes=((0.05, 0.0, 0.04),))
    part = make_part(spec)
    q, n = part.closest(np.array([[-0.1, 0.05, 0.05], [0.05, 0.0, 0.01], [0.05 + 0.03, 0.0, 0.01], [0.05, 0.0, 0.05]]))
    # 1: above plain top
    np.testing.assert_allclose(q[0], [-0.1, 0.05, 0.02], atol=1e-12)
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-12)
    # 3: inside the hole, 1 cm from its wall: the wall, normal toward the hole axis (-x)
    np.testing.assert_allclose(q[2], [0.09, 0.0, 0.01], atol=1e-12)
    np.testing.assert_allclose(n[2], [-1, 0, 0], atol=1e-12)
    # 2: on the hole axis, mid-depth: 4 cm to the wall anywhere on the rim circle
    assert np.linalg.norm(q[1] - [0.05, 0.0, 0.01]) == pytest.approx(0.04, abs=1e-12)
    # 4: above the hole centre: closest is on the rim edge (distance sqrt(0.04^2 + 0.03^2))
    assert np.linalg.norm(q[3] - [0.05, 0.0, 0.05]) == pytest.approx(0.05, abs=1e-12)
    # the mesh has the hole: area = top + bottom + sides + wall
    area_true = 2 * (0.12 - math.pi * 0.04**2) + 2 * (0.4 + 0.3) * 0.02 + 2 * math.pi * 0.04 * 0.02
    assert part.mesh().face_areas.sum() == pytest.approx(area_true, rel=2e-3)
    # and no ray straight down through the hole hits the part
    assert not _hits_down(part, np.array([[0.05, 0.0], [0.07, 0.01]]))
    assert _hits_down(part, np.array([[-0.1, 0.0]]))


def _hits_down(part, xy):
    import open3d as o3d

    m = part.mesh()
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(m.vertices.astype(np.float32)), o3d.core.Tensor(m.triangles.astype(np.uint32)))
    rays = np.concatenate([np.c_[xy, np.full(len(xy), 1.0)], np.tile([0, 0, -1.0], (len(xy), 1))], 1)
    return bool(np.isfinite(sc.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()).any())


SPECS = [
    SinePanel(kind="sine_panel", pose=POSE),
    FlatPanel(kind="flat_panel", pose=POSE, holes=((0.05, 0.02, 0.04), (-0.1, 0.0, 0.03))),
    Cylinder(kind="cylinder", pose=POSE),
    Cylinder(kind="cylinder", axis="z"),
    BoxPart(kind="box", pose=POSE),
    Hood(kind="hood", pose=POSE),
]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.kind)
def test_mesh_faces_outward_and_on_surface(spec):
    part = make_part(spec)
    m = part.mesh()
    cen = m.vertices[m.triangles].mean(axis=1)
    q, n = part.closest(cen)
    assert np.abs(q - cen).max() < 1e-4  # chord error of the tessellation
    dot = np.einsum("ij,ij->i", m.face_normals, n)
    # every face agrees with the analytic outward normal (edges where faces meet excepted)
    assert np.sum(m.face_areas[dot < 0.9]) < 1e-3 * m.face_areas.sum()
    assert m.face_areas[dot < 0].sum() == 0.0


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.kind)
def test_sample_surface_uniform_and_exact(spec):
    part = make_part(spec)
    p, n = part.sample_surface(0.004, rng=np.random.default_rng(0))
    q, nq = part.closest(p)
    np.testing.assert_allclose(q, p, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # count ~ Poisson(area / spacing^2): within 5 sigma of the mesh area (bottom excluded)
    lam = part.area() / 0.004**2
    assert abs(len(p) - lam) < 5 * math.sqrt(lam)
    # no sample on the face resting on the table (it lies at the part's lowest z, facing down)
    T = spec.pose.matrix()
    zl = (p - T[:3, 3]) @ T[:3, :3][:, 2]
    nl = n @ T[:3, :3][:, 2]
    # (a lying drum touches the table along a line only: allow that measure-zero set)
    assert np.mean((zl < 1e-6) & (nl < -0.99)) < 1e-3


def test_sample_surface_uniform_by_area_on_sine_top():
    # the density along x must follow the arc-length element sqrt(1 + f'(x)^2)
    spec = SinePanel(kind="sine_panel", amplitude=0.03, frequency=15.0)
    part = make_part(spec)
    p, n = part.sample_surface(0.002, rng=np.random.default_rng(5))
    top = n[:, 2] > 0.3
    x = p[top, 0]
    edges = np.linspace(-0.2, 0.2, 21)
    counts, _ = np.histogram(x, edges)
    xs = np.linspace(-0.2, 0.2, 20001)
    w = np.sqrt(1 + (0.45 * np.cos(15 * xs)) ** 2)
    expected = np.array([w[(xs >= a) & (xs < b)].sum() for a, b in pairwise(edges)])
    expected = expected / expected.sum() * counts.sum()
    chi2 = np.sum((counts - expected) ** 2 / expected)
    assert chi2 < 60  # 19 dof: p ~ 1e-5


def _write_ascii_stl(path, v, t):
    lines = ["solid test"]
    for a, b, c in t:
        nn = np.cross(v[b] - v[a], v[c] - v[a])
        nn /= np.linalg.norm(nn)
        lines += [f"facet normal {nn[0]} {nn[1]} {nn[2]}", "outer loop"]
        lines += [f"vertex {v[k][0]} {v[k][1]} {v[k][2]}" for k in (a, b, c)]
        lines += ["endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid test"]) + "\n")


@pytest.mark.parametrize("ext", [".stl", ".ply", ".obj"])
def test_mesh_part_scale_recenter_pose_and_closest(tmp_path, ext):
    import open3d as o3d

    # a unit cube with one corner at the origin, scaled to 0.2 m
    b = box_mesh((0.5, 0.5, 0.5), (1.0, 1.0, 1.0))
    f = tmp_path / f"cube{ext}"
    if ext == ".stl":
        _write_ascii_stl(f, b.vertices, b.triangles)
    else:
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(b.vertices), o3d.utility.Vector3iVector(b.triangles))
        assert o3d.io.write_triangle_mesh(str(f), m)
    spec = MeshPart(kind="mesh", file=f, scale=0.2, pose=Pose(xyz=(0.5, 0.0, 0.3)))
    part = make_part(spec)
    lo, hi = part.bounds()
    np.testing.assert_allclose(lo, [0.4, -0.1, 0.3], atol=1e-6)
    np.testing.assert_allclose(hi, [0.6, 0.1, 0.5], atol=1e-6)
    q, n = part.closest(np.array([[0.5, 0.0, 0.7], [0.75, 0.02, 0.4]]))
    np.testing.assert_allclose(q, [[0.5, 0.0, 0.5], [0.6, 0.02, 0.4]], atol=1e-6)
    np.testing.assert_allclose(n, [[0, 0, 1], [1, 0, 0]], atol=1e-6)
    assert part.area() == pytest.approx(5 * 0.04, rel=1e-9)  # bottom excluded
    assert part.area(include_bottom=True) == pytest.approx(6 * 0.04, rel=1e-9)


def test_mesh_part_bad_files(tmp_path):
    bad = tmp_path / "part.step"
    bad.write_text("nope")
    with pytest.raises(ScanError, match="unsupported mesh format '.step'"):
        make_part(MeshPart(kind="mesh", file=bad))
    empty = tmp_path / "empty.stl"
    empty.write_text("solid x\nendsolid x\n")
    with pytest.raises(ScanError, match="no triangles could be read"):
        make_part(MeshPart(kind="mesh", file=empty))


def test_flat_panel_rejects_hole_outside():
    with pytest.raises(ValueError, match="must lie inside the panel"):
        FlatPanel(kind="flat_panel", size=(0.4, 0.3), holes=((0.19, 0.0, 0.05),))
    with pytest.raises(ValueError, match="overlap"):
        FlatPanel(kind="flat_panel", holes=((0.0, 0.0, 0.05), (0.06, 0.0, 0.05)))


def test_weld_matches_numpy_unique_rows():
    """weld against np.unique(axis=0) on vertices with exact and near (< tol) duplicates."""
    from paintopt.scan.parts import weld

    rng = np.random.default_rng(4)
    base = rng.uniform(-1, 1, (300, 3))
    v = np.vstack([base, base[:100], base[50:150] + 1e-12])
    t = rng.integers(0, len(v), (600, 3))
    wv, wt = weld(v, t)
    key = np.round(v / 1e-9).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    ref_t = inv.reshape(-1)[t]
    ok = (ref_t[:, 0] != ref_t[:, 1]) & (ref_t[:, 1] != ref_t[:, 2]) & (ref_t[:, 0] != ref_t[:, 2])
    assert len(wv) <= 301  # a 1e-12 shift may cross a rounding boundary of the 1e-9 grid
    assert np.array_equal(wv, v[first]) and np.array_equal(wt, ref_t[ok])


def test_closest_in_blocks_equals_one_block(monkeypatch):
    # Part.closest runs in blocks to bound memory; block edges must not change any row
    import paintopt.scan.parts as parts_mod

    spec = SinePanel(kind="sine_panel", pose=POSE, size=(0.4, 0.3), amplitude=0.03, frequency=15.0, thickness=0.05)
    part = make_part(spec)
    rng = np.random.default_rng(21)
    p = POSE.matrix()[:3, 3] + rng.uniform(-0.25, 0.25, (3000, 3))
    monkeypatch.setattr(parts_mod, "CHUNK_ROWS", 10**9)
    q1, n1 = part.closest(p)
    monkeypatch.setattr(parts_mod, "CHUNK_ROWS", 257)
    q2, n2 = part.closest(p)
    # the height-field Newton loop stops when every row in its block has converged: <= 1e-12 apart
    np.testing.assert_allclose(q2, q1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(n2, n1, rtol=0, atol=1e-12)
    q3, n3 = part.closest(p[1234:1235])
    np.testing.assert_allclose(q3[0], q1[1234], rtol=0, atol=1e-12)

"""The part's collision solid against the part itself: an analytic sphere, and the true meshes
of real parts from ../shared/data (skipped where that folder is absent). The solid may fill what
lies under the surface (the 2.5-D hull a height map can know); beyond that hull it must stay
within ``ik.collision.part_cell``, and within half of it on 95 % of its surface."""

from __future__ import annotations

from pathlib import Path

import fcl
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data"
REQ = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)


def _union_distance(pieces, p: np.ndarray) -> float:
    o = fcl.CollisionObject(fcl.Sphere(1e-3), fcl.Transform(np.eye(3), np.asarray(p, float)))
    return min(fcl.distance(o, fcl.CollisionObject(g, fcl.Transform()), REQ, fcl.DistanceResult())
               for g in pieces.geometries) + 1e-3


def _dilated_height(height: np.ndarray, step: float, reach: float) -> np.ndarray:
    """Highest z within ``reach`` [m] of the solid under the height map ``height`` (grid ``step``
    [m]): a grey dilation by a half ball, so ``z <= result`` iff (x, y, z) is within ``reach``."""
    from scipy import ndimage

    r = int(np.ceil(reach / step))
    ax = np.arange(-r, r + 1) * step
    dx, dy = np.meshgrid(ax, ax, indexing="ij")
    rr = dx**2 + dy**2
    ball = np.where(rr <= reach**2, np.sqrt(np.maximum(reach**2 - rr, 0.0)), -1e9)
    return ndimage.grey_dilation(height, structure=ball, mode="constant", cval=-1e9)


def piece_surface_samples(pieces, rng: np.random.Generator, density: float = 1e5) -> np.ndarray:
    """Points on every convex piece's surface, ``density`` per m^2 (at least 50 a piece)."""
    from scipy.spatial import ConvexHull

    out = []
    for v in pieces.hulls:
        tri = v[ConvexHull(v).simplices]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        k = np.repeat(np.arange(len(tri)), rng.multinomial(max(50, int(area.sum() * density)), area / area.sum()))
        r1, r2 = np.sqrt(rng.random(len(k))), rng.random(len(k))
        out.append(
            tri[k, 0] * (1 - r1)[:, None] + tri[k, 1] * (r1 * (1 - r2))[:, None] + tri[k, 2] * (r1 * r2)[:, None]
        )
    return np.vstack(out)


def reach_beyond(samples: np.ndarray, height, lo: np.ndarray, step: float, reaches: tuple[float, ...]) -> list[float]:
    """Share of ``samples`` within each reach of the solid under ``height(x, y)`` (sampled on a
    grid of ``step`` from ``lo``)."""
    n = np.ceil((samples[:, :2].max(axis=0) + 0.05 - lo) / step).astype(int)
    xs, ys = lo[0] + step * np.arange(n[0]), lo[1] + step * np.arange(n[1])
    h = height(*np.meshgrid(xs, ys, indexing="ij"))
    ix = np.clip(np.round((samples[:, 0] - lo[0]) / step).astype(int), 0, n[0] - 1)
    iy = np.clip(np.round((samples[:, 1] - lo[1]) / step).astype(int), 0, n[1] - 1)
    return [float(np.mean(samples[:, 2] <= _dilated_height(h, step, r)[ix, iy] + 0.5 * step)) for r in reaches]


def test_part_solid_of_a_sphere_stays_within_part_cell_of_it() -> None:
    """The solid paintopt builds from a sphere's surface points against the sphere itself: within
    ``part_cell`` everywhere and within half of it on 95 % of its surface (overhang fill aside:
    the sphere's 2.5-D hull is what the height map can know from above)."""
    from paintopt.collision.world import part_obstacle
    from paintopt.problem import load_problem

    rng = np.random.default_rng(5)
    problem = load_problem(ROOT / "problems" / "default.yaml")
    top = problem.scene.table.height
    c, r = np.array([0.5, 0.0, top + 0.12]), 0.1
    d = rng.normal(size=(60000, 3))
    pts = c + r * d / np.linalg.norm(d, axis=1, keepdims=True)
    part_cell = problem.ik.collision.part_cell
    pieces = part_obstacle(problem, pts).pieces
    assert pieces.overfill <= 0.5 * part_cell + 1e-9
    samples = piece_surface_samples(pieces, rng)
    samples = samples[samples[:, 2] > top + 1e-3]  # the table under it is solid anyway

    def hull_height(x, y):
        rho2 = (x - c[0]) ** 2 + (y - c[1]) ** 2
        return np.where(rho2 <= r * r, c[2] + np.sqrt(np.maximum(r * r - rho2, 0.0)), -1e9)

    within = reach_beyond(samples, hull_height, c[:2] - 0.2, 1e-3, (0.5 * part_cell, part_cell))
    assert within[0] >= 0.95 and within[1] == 1.0, within
    # and it contains the sphere: points 1 mm inside the surface are inside a piece
    inner = c + (r - 1e-3) * d[:200] / np.linalg.norm(d[:200], axis=1, keepdims=True)
    inner = inner[inner[:, 2] > top + 2e-3]
    assert max(_union_distance(pieces, p) for p in inner) <= 1e-6



REAL_MESHES = ("teapot", "beetle", "rocker_arm", "noether_wavy")


@pytest.mark.slow
@pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} is absent: the real meshes are read from ../shared/data, "
                    "which a clone of the repository does not have")
@pytest.mark.parametrize("name", REAL_MESHES)
def test_part_solid_from_the_scan_stays_within_part_cell_of_the_true_mesh(name: str) -> None:
    """The solid a solve builds (from the simulated scan of the real mesh) against the mesh's own
    2.5-D hull, found by casting rays down onto the mesh with Open3D."""
    import open3d as o3d

    from paintopt.collision.world import part_obstacle
    from paintopt.problem import load_problem
    from paintopt.scan import make_part, scan

    problem = load_problem(ROOT / "problems" / "real" / f"{name}.yaml")
    part_cell = problem.ik.collision.part_cell
    cloud = scan(problem, truth=False)
    pieces = part_obstacle(problem, cloud.points).pieces
    mesh = make_part(problem.scene.part).mesh(0.002)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                        o3d.core.Tensor(mesh.triangles.astype(np.uint32)))

    def hull_height(x, y):
        n = x.size
        rays = np.column_stack([x.ravel(), y.ravel(), np.full(n, 10.0), np.zeros((n, 2)), -np.ones(n)])
        t = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        return np.where(np.isfinite(t), 10.0 - t, -1e9).reshape(x.shape)

    rng = np.random.default_rng(0)
    samples = piece_surface_samples(pieces, rng)
    samples = samples[samples[:, 2] > problem.scene.table.height + 1e-3]
    lo = mesh.vertices[:, :2].min(axis=0) - 0.05
    # the scan's range noise moves the cloud off the true surface: allowed on top, at 4 sigma
    noise = 4.0 * problem.scene.sensor.noise_std
    within = reach_beyond(samples, hull_height, lo, 1e-3, (0.5 * part_cell, part_cell + noise))
    assert within[0] >= 0.95 and within[1] == 1.0, within

"""SurfaceModel.project on a steep flank: lifting by height against the analytic cylinder."""

from __future__ import annotations

import numpy as np

from paintopt.coverage.footprint import raster_frame
from paintopt.coverage.surface import SurfaceModel


def test_project_by_height_lands_where_the_height_says_on_a_steep_flank(cloud_of, truth):
    """problems/drum.yaml's drum seen from overhead; plane points at 80 deg down its flank,
    their offset across the axis wrong by +-1 mm (~6 deg of arc there): started from the right
    height, the lift lands within 0.5 deg of 80 deg on the true surface, evenly along the line;
    by the raster ray alone (nearly along the surface there) it wanders by degrees."""
    r, zc = 0.07, 0.37
    cloud, _ = cloud_of("drum7", spacing=0.003, noise=0.001, normal_noise=0.02, sensor=(0.42, 0.0, 1.05))
    frame = raster_frame(cloud.points, cloud.normals, "world_z")
    surf = SurfaceModel.build(cloud.points, cloud.normals, frame, radius=0.03, projection="raycast")
    th = np.radians(80.0)
    x = np.linspace(0.32, 0.52, 11)
    for side in (-1.0, 1.0):
        for dy in (-0.001, 0.001):
            world = np.c_[x, np.full_like(x, side * r * np.sin(th) + dy), np.full_like(x, zc + r * np.cos(th))]
            uv = frame.to_plane(world)
            h = (world - frame.origin) @ frame.normal
            p, n = surf.project(uv, h)
            q, nq = truth["drum7"](p)
            assert np.linalg.norm(p - q, axis=1).max() < 1e-3
            ang = np.degrees(np.arctan2(side * (p[:, 1] - 0.0), p[:, 2] - zc))
            assert np.abs(ang - 80.0).max() < 0.5, ang
            assert np.degrees(np.arccos(np.clip((n * nq).sum(axis=1), -1, 1))).max() < 3.0
            # without the height: the foot point under the plane point's rough first guess
            p0, _ = surf.project(uv)
            ang0 = np.degrees(np.arctan2(side * p0[:, 1], p0[:, 2] - zc))
            assert np.abs(ang0 - 80.0).max() > 2.0 and np.ptp(ang0) > 10 * np.ptp(ang), (ang0, ang)

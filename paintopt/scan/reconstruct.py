"""A surface mesh from a scanned cloud, for what needs a surface where only points are known.

The paint simulation uses it as the occluder of a real scan: without a surface, a spray sample
would paint every point in its cone, the parts hidden behind others included, and more paint
would land than was sprayed.
"""

from __future__ import annotations

import logging

import numpy as np

from paintopt.types import Mesh

log = logging.getLogger(__name__)


def ball_pivoting_mesh(points: np.ndarray, normals: np.ndarray, *, spacing: float) -> Mesh:
    """Open3D's ball-pivoting surface through the points (balls of 1.5, 3 and 6 x ``spacing`` [m]).

    It interpolates the points (every vertex is a scanned point), so it never reaches past the
    scan; gaps wider than the largest ball stay open.
    """
    import open3d as o3d

    from paintopt._stdio import native_stderr_to_log

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=float)))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=float))
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3.0 * spacing, 6.0 * spacing])
    with native_stderr_to_log("open3d"), o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pcd, radii)
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    log.debug("ball pivoting: %d points -> %d triangles (spacing %.1f mm)", len(points), len(tri), 1e3 * spacing)
    return Mesh(vertices=np.asarray(mesh.vertices, dtype=float).copy(), triangles=tri.copy())

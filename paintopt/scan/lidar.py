"""A simulated fixed 3D lidar: Open3D ray casting against the scene's meshes.

The sensor frame is x forward (toward ``look_at``), y left, z up (as ROS drivers publish). A scan
is an organized H x W grid: rows from the top elevation down, columns from the left azimuth to
the right; no-return cells are NaN, like a real organized driver cloud.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from paintopt.problem import Sensor
from paintopt.types import Mesh

log = logging.getLogger(__name__)


def sensor_pose(sensor: Sensor) -> np.ndarray:
    """4x4 world <- sensor: x toward ``look_at``, y left (horizontal), z up-ish."""
    p = np.asarray(sensor.position, float)
    x = np.asarray(sensor.look_at, float) - p
    x /= np.linalg.norm(x)
    up = np.array([0.0, 0.0, 1.0])
    if abs(x @ up) > 0.999:  # looking straight down/up: take world x as the "up" hint
        up = np.array([1.0, 0.0, 0.0]) if x[2] < 0 else np.array([-1.0, 0.0, 0.0])
    y = np.cross(up, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
    return T


def ray_grid(sensor: Sensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit ray directions (H, W, 3) in the sensor frame, and the azimuths (W,), elevations (H,) [rad]."""
    fh, fv = (math.radians(v) for v in sensor.fov_deg)
    rh, rv = (math.radians(v) for v in sensor.resolution_deg)
    w = max(1, int(round(fh / rh)) + 1)
    h = max(1, int(round(fv / rv)) + 1)
    az = (fh / 2) - np.arange(w) * rh  # left (+y) to right
    el = (fv / 2) - np.arange(h) * rv  # top to bottom
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)
    return d, az, el


@dataclass(frozen=True)
class LidarScan:
    """One organized lidar frame.

    Attributes:
        points: (H, W, 3) in the SENSOR frame [m], NaN where there is no return.
        ranges: (H, W) measured range [m] (noise included), NaN where no return.
        labels: (H, W) index into ``names`` of the object each ray hit, -1 for no return.
        names: the scene object names, in label order.
        pose: 4x4 world <- sensor.
        n_rays: H * W.
    """

    points: np.ndarray
    ranges: np.ndarray
    labels: np.ndarray
    names: tuple[str, ...]
    pose: np.ndarray
    n_rays: int


class RaycastScene:
    """Open3D ray-casting scene over named world meshes (built once, cast many times)."""

    def __init__(self, meshes: dict[str, Mesh]):
        import open3d as o3d

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.names: tuple[str, ...] = tuple(meshes)
        self._ids: dict[int, int] = {}
        for k, m in enumerate(meshes.values()):
            gid = self.scene.add_triangles(
                o3d.core.Tensor(np.ascontiguousarray(m.vertices, np.float32)),
                o3d.core.Tensor(np.ascontiguousarray(m.triangles, np.uint32)),
            )
            self._ids[int(gid)] = k

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the first hit (inf if none) and the hit object's index (-1 if none).

        Args:
            origins: (..., 3) [m];  directions: (..., 3) unit vectors.
        """
        o = np.broadcast_to(origins, directions.shape)
        rays = np.concatenate([o, directions], axis=-1).astype(np.float32)
        ans = self.scene.cast_rays(self._o3d.core.Tensor(np.ascontiguousarray(rays)))
        t = ans["t_hit"].numpy().astype(float)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        lut = np.full(max(self._ids, default=0) + 1, -1, np.int64)
        for g, k in self._ids.items():
            lut[g] = k
        hit = np.isfinite(t)
        label = np.full(t.shape, -1, np.int64)
        label[hit] = lut[np.clip(gid[hit], 0, len(lut) - 1)]
        return t, label


def simulate(
    sensor: Sensor, meshes: dict[str, Mesh], *, rng: np.random.Generator, scene: RaycastScene | None = None
) -> LidarScan:
    """Cast the sensor's ray grid into the scene; Gaussian range noise ``sensor.noise_std`` [m].

    Returns an organized frame in the sensor frame. Returns beyond ``sensor.range`` are dropped
    (NaN) after noise is added, as a real sensor gates its measured range.
    """
    T = sensor_pose(sensor)
    d_s, _, _ = ray_grid(sensor)
    d_w = d_s @ T[:3, :3].T
    sc = scene if scene is not None else RaycastScene(meshes)
    t, label = sc.cast(T[:3, 3], d_w)
    r = t + rng.normal(0.0, sensor.noise_std, size=t.shape) if sensor.noise_std > 0 else t.copy()
    ok = np.isfinite(t) & (r >= sensor.range[0]) & (r <= sensor.range[1])
    r = np.where(ok, r, np.nan)
    label = np.where(ok, label, -1)
    pts = d_s * r[..., None]
    log.debug("lidar: %d x %d rays, %d returns", *t.shape, int(ok.sum()))
    return LidarScan(points=pts, ranges=r, labels=label, names=sc.names, pose=T, n_rays=int(t.size))

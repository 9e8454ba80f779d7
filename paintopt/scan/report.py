"""Scan quality against the true part: normal error, surface error, visible coverage.

Visibility of the true surface is decided independently of the scanned cloud: the part's
surface (bottom excluded) is sampled uniformly by area, and a sample is *visible* when it faces
the sensor, lies inside the field of view and range, and the ray from the sensor reaches it
unoccluded (ray cast against the scene meshes). ``unseen_fraction`` is the area share that is not
visible. A visible sample is *covered* when a final cloud point lies within ``cover_radius`` of
it: 1.5 x the larger of the voxel size and the lidar's point spacing at that distance
(r * angular resolution), so grazing areas scanned too sparsely count as uncovered.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from paintopt.exceptions import ScanError
from paintopt.problem import Sensor
from paintopt.scan.lidar import RaycastScene, sensor_pose
from paintopt.scan.parts import Part
from paintopt.types import ScanReport

VISIBILITY_SEED = 12345  # fixed: the metric must not change between runs of one problem


def _stats(x: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def normal_errors_deg(part: Part, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle [deg] between each estimated normal and the true normal at the closest surface
    point (orientation counts: a flipped normal is 180 deg), and distance to the surface [m]."""
    q, n_true = part.closest(points)
    cosang = np.clip(np.einsum("ij,ij->i", normals, n_true), -1.0, 1.0)
    return np.degrees(np.arccos(cosang)), np.linalg.norm(points - q, axis=1)


def visible_samples(
    part: Part, sensor: Sensor, scene: RaycastScene, *, spacing: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Surface samples (N, 3), their outward normals (N, 3), distance to the sensor (N,), and
    the visible mask (N,)."""
    rng = np.random.default_rng(VISIBILITY_SEED)
    s, n = part.sample_surface(spacing, rng=rng)
    T = sensor_pose(sensor)
    o = T[:3, 3]
    v = s - o
    dist = np.linalg.norm(v, axis=1)
    d = v / dist[:, None]
    facing = np.einsum("ij,ij->i", n, -d) > 1e-6
    ds = d @ T[:3, :3]  # sensor frame
    az, el = np.arctan2(ds[:, 1], ds[:, 0]), np.arcsin(np.clip(ds[:, 2], -1, 1))
    fh, fv = (math.radians(x) / 2 for x in sensor.fov_deg)
    in_fov = (np.abs(az) <= fh) & (np.abs(el) <= fv) & (ds[:, 0] > 0)
    in_range = (dist >= sensor.range[0]) & (dist <= sensor.range[1])
    t, _ = scene.cast(o, d)
    unoccluded = t >= dist - 1e-3  # tessellation error of the part mesh is < 1e-5 m
    return s, n, dist, facing & in_fov & in_range & unoccluded


def cover_radius(dist: np.ndarray, resolution_deg: float, voxel_size: float | None) -> np.ndarray:
    """(N,) how near [m] a cloud point must lie to a surface point ``dist`` [m] from the sensor for
    the scan to have seen it: 1.5 x the larger of the voxel size and the lidar's point spacing there."""
    return 1.5 * np.maximum(voxel_size or 0.0, np.asarray(dist, float) * math.radians(resolution_deg))


def in_scan(points: np.ndarray, cloud_points: np.ndarray, *, sensor_origin: np.ndarray, resolution_deg: float,
            voxel_size: float | None) -> np.ndarray:
    """(N,) bool: a cloud point lies within :func:`cover_radius` of each surface point (what the
    scan report's ``visible_coverage`` counts as covered)."""
    points = np.asarray(points, float)
    if not len(points) or not len(cloud_points):
        return np.zeros(len(points), bool)
    dist = np.linalg.norm(points - np.asarray(sensor_origin, float), axis=1)
    nn, _ = cKDTree(np.asarray(cloud_points, float)).query(points)
    return nn <= cover_radius(dist, resolution_deg, voxel_size)


def truth_metrics(
    part: Part,
    points: np.ndarray,
    normals: np.ndarray,
    *,
    sensor: Sensor,
    scene: RaycastScene,
    voxel_size: float | None,
    spacing: float = 0.004,
) -> dict:
    """Normal error, surface error and visible coverage of a final cloud against the true part.

    Raises:
        ScanError: no part of the surface is visible from the sensor.
    """
    q, n_true = part.closest(points)
    err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", normals, n_true), -1.0, 1.0)))
    dist_surf = np.linalg.norm(points - q, axis=1)
    # points whose nearest true surface faces away from the sensor cannot come from it: noise
    # pushed them past an edge. They stay in the statistics; their share is reported.
    away = np.einsum("ij,ij->i", n_true, np.asarray(sensor.position, float) - points) < 0
    s, _, dist, vis = visible_samples(part, sensor, scene, spacing=spacing)
    if not vis.any():
        raise ScanError(
            f"the sensor at {list(sensor.position)} looking at {list(sensor.look_at)} cannot see the part "
            "(outside the field of view, out of range, facing away or occluded)",
            stage="report",
        )
    nn, _ = cKDTree(points).query(s[vis])
    covered = nn <= cover_radius(dist[vis], max(sensor.resolution_deg), voxel_size)
    return {
        "normal_error_deg": _stats(err),
        "surface_error_m": _stats(dist_surf),
        "visible_coverage": float(covered.mean()),
        "unseen_fraction": float(1.0 - vis.mean()),
        "visibility_samples": int(len(s)),
        "edge_ambiguous_fraction": float(away.mean()),
    }


def format_report(report: ScanReport) -> str:
    """A short plain-text table of the stages and the truth metrics."""
    lines = [f"{'stage':<12}{'points':>10}{'time [ms]':>12}"]
    for st in report.stages:
        lines.append(f"{st.name:<12}{st.n_points:>10d}{1e3 * st.time_s:>12.1f}")
    extra = report.extra
    if "preprocess_time_s" in extra:
        lines.append(f"{'(after raw)':<12}{'':>10}{1e3 * extra['preprocess_time_s']:>12.1f}")
    if "clusters" in extra:
        kept = [c for c in extra["clusters"] if c["kept"]]
        lines.append(f"clusters: {extra['n_clusters']} found, {extra.get('clusters_kept', len(kept))} kept as the part"
                     f" ({extra.get('cluster_noise_points', 0)} noise points dropped)")
        for c in extra["clusters"][:8]:
            what = "kept" if c["kept"] else "dropped (clutter)"
            lines.append(f"  {c['points']:>7d} points at {c['centroid']}, extent {c['extent']} m: {what}")
    if report.normal_error_deg is not None:
        ne = report.normal_error_deg
        lines.append(f"normal error [deg]: median {ne['median']:.2f}  p95 {ne['p95']:.2f}  max {ne['max']:.1f}")
    if report.visible_coverage is not None:
        lines.append(
            f"visible surface covered: {100 * report.visible_coverage:.1f} %   "
            f"unseen (occluded / facing away): {100 * (report.unseen_fraction or 0.0):.1f} %"
        )
    if report.normal_error_deg is None:
        lines.append("true part unknown: no truth metrics")
    return "\n".join(lines)

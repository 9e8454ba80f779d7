"""The scan stage: raw lidar frame (simulated or from a file) -> normal-annotated part cloud.

Steps, each timed and counted in the ScanReport, each optional from the problem:
``raycast``|``load`` -> ``valid`` (drop NaN) -> ``to_world`` -> ``crop`` -> ``voxel`` ->
``planes`` -> ``outliers`` -> ``cluster`` -> ``normals``. Planes go before outliers: RANSAC is
robust to outliers itself, and the neighbour search of outlier removal then runs on the few
points left instead of the whole table.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from paintopt.exceptions import ScanError
from paintopt.problem import Problem
from paintopt.scan import io as scan_io
from paintopt.scan import preprocess as pp
from paintopt.scan.lidar import LidarScan, RaycastScene, sensor_pose, simulate
from paintopt.scan.normals import estimate_normals
from paintopt.scan.parts import Part, make_part, scene_meshes
from paintopt.scan.report import format_report, truth_metrics
from paintopt.types import Cloud, ScanReport, StageStat

log = logging.getLogger(__name__)


class _Stages:
    """Collects (name, points, seconds) while the pipeline runs."""

    def __init__(self) -> None:
        self.items: list[StageStat] = []
        self.cpu: dict[str, float] = {}  # process CPU time per stage [s] (wall time is shared)
        self.restart()

    def restart(self) -> None:
        self._t, self._c = time.perf_counter(), time.process_time()

    def mark(self, name: str, n: int) -> None:
        now, cpu = time.perf_counter(), time.process_time()
        self.items.append(StageStat(name=name, n_points=int(n), time_s=now - self._t))
        self.cpu[name] = cpu - self._c
        self._t, self._c = now, cpu


def _empty(stage: str, why: str, n_before: int) -> ScanError:
    return ScanError(f"{stage}: {why} (had {n_before} points before this step)", stage=stage, n_points=0)


@dataclass(frozen=True)
class RawScan:
    """A raw frame: points (H, W, 3) or (N, 3), the frame they are in, and the sensor pose."""

    points: np.ndarray
    frame: str  # "sensor" | "world"
    pose: np.ndarray  # world <- sensor
    lidar: LidarScan | None = None


def acquire(problem: Problem, *, rng: np.random.Generator, scene: RaycastScene | None = None) -> RawScan:
    """Simulate the lidar (``scan.source: simulated``) or read ``scan.file``."""
    s = problem.scan
    if s.source == "file":
        assert s.file is not None  # the schema requires scan.file with source: file
        pts = scan_io.load_cloud(s.file)
        if s.transform is not None:
            # the transform's origin is the camera: normals are oriented toward it
            T = s.transform.matrix()
            pose = np.eye(4)
            pose[:3, 3] = T[:3, 3]
            flat = pts.reshape(-1, 3)
            world = (flat @ T[:3, :3].T + T[:3, 3]).reshape(pts.shape)
            return RawScan(points=world, frame="world", pose=pose)
        return RawScan(points=pts, frame=s.file_frame or "sensor", pose=sensor_pose(problem.scene.sensor))
    if scene is None:
        scene = RaycastScene(scene_meshes(problem))
    frame = simulate(problem.scene.sensor, {}, rng=rng, scene=scene)
    if "part" in frame.names and not (frame.labels == frame.names.index("part")).any():
        sn = problem.scene.sensor
        raise ScanError(
            f"the sensor at {list(sn.position)} looking at {list(sn.look_at)} sees no point of the part "
            "(outside its field of view or range, or occluded)",
            stage="raycast",
            n_points=0,
        )
    return RawScan(points=frame.points, frame="sensor", pose=frame.pose, lidar=frame)


def preprocess(
    points: np.ndarray, problem: Problem, *, frame: str, pose: np.ndarray, stages: _Stages
) -> tuple[np.ndarray, dict, pp.KNN | None]:
    """All steps from raw points to the part's cloud (no normals).

    Returns the points, report extras, and their neighbour table (None if not computed)."""
    s = problem.scan
    extra: dict = {}
    n_raw = int(np.prod(points.shape[:-1]))
    p = pp.finite(points)
    stages.mark("valid", len(p))
    if len(p) == 0:
        raise ScanError(
            f"valid: all {n_raw} input points are NaN or infinite (no returns)"
            if n_raw
            else "valid: empty cloud (0 points)",
            stage="valid",
            n_points=0,
        )
    if frame == "sensor":
        p = pp.transform(p, pose)
        stages.mark("to_world", len(p))
    if s.crop_box is not None:
        n0 = len(p)
        p = p[pp.crop(p, s.crop_box)]
        stages.mark("crop", len(p))
        if len(p) == 0:
            raise _empty(
                "crop", f"no points inside the crop box min {list(s.crop_box.min)} max {list(s.crop_box.max)}", n0
            )
    if s.voxel_size is not None:
        p = pp.voxel_downsample(p, s.voxel_size)
        stages.mark("voxel", len(p))
    if s.plane_removal.enabled:
        n0 = len(p)
        sc = problem.scene
        table_z = sc.table.height if sc.table.enabled else sc.ground.z
        res = pp.remove_planes(p, s.plane_removal, table_height=table_z, seed=s.seed)
        p = p[res.keep]
        stages.mark("planes", len(p))
        extra["planes_removed"] = [[round(float(x), 6) for x in m] for m in res.removed]
        extra["planes_kept"] = [{"model": [round(float(x), 6) for x in m], "why": why} for m, why in res.rejected]
        if len(p) == 0:
            raise _empty("planes", "plane removal left no points: the cloud holds only table/ground", n0)
    # one neighbour search serves outlier removal, clustering and the normals
    k = max(s.outlier_removal.nb_neighbors + 1, s.cluster.min_points, problem.normals.max_nn)
    knn = pp.KNN.query(p, k)
    if s.outlier_removal.enabled:
        n0 = len(p)
        keep = pp.remove_statistical_outliers(p, s.outlier_removal, knn=knn)
        p, knn = p[keep], knn.subset(keep)
        stages.mark("outliers", len(p))
        if len(p) == 0:
            raise _empty("outliers", "statistical outlier removal left no points", n0)
    if s.cluster.enabled:
        mask, clusters, noise = pp.part_clusters(p, s.cluster, knn=knn)
        p, knn = p[mask], knn.subset(mask)
        stages.mark("cluster", len(p))
        extra["n_clusters"] = len(clusters)
        extra["clusters_kept"] = sum(c.kept for c in clusters)
        extra["clusters"] = [c.to_dict() for c in clusters[:20]]
        extra["cluster_noise_points"] = noise
        dropped = [c for c in clusters if not c.kept]
        if dropped:
            log.warning("scan: kept %d of %d clusters (%d points); dropped %d as clutter (%d points; largest %d at %s)",
                        len(clusters) - len(dropped), len(clusters), len(p), len(dropped),
                        sum(c.points for c in dropped), dropped[0].points, [round(v, 3) for v in dropped[0].centroid])
    if len(p) < 3:
        raise ScanError(
            f"only {len(p)} points left after preprocessing: too few to estimate normals",
            stage="normals",
            n_points=len(p),
        )
    return p, extra, knn


def scan(
    problem: Problem, *, rng: np.random.Generator | None = None, part: Part | None = None, truth: bool = True
) -> Cloud:
    """Run perception for a problem: the part's cloud in world with normals, curvature, report.

    Args:
        problem: the problem (``scene``, ``scan``, ``normals`` sections are used).
        rng: noise generator; default ``np.random.default_rng(problem.scan.seed)``.
        part: the true part, if already built (default from ``scene.part``; None if unknown).
        truth: add the truth metrics against the known part to the report (else call
            :func:`add_truth_metrics` later: they are not needed to plan, only to judge the scan).

    Raises:
        ScanError: empty or all-NaN cloud, nothing in the crop box, part not visible, ...
    """
    rng = rng if rng is not None else np.random.default_rng(problem.scan.seed)
    if part is None and problem.scene.part is not None:
        part = make_part(problem.scene.part)
    stages = _Stages()
    # the ray-casting scene: for the simulated lidar, and for visibility when the part is known
    need_scene = part is not None or problem.scan.source == "simulated"
    rc_scene = RaycastScene(scene_meshes(problem, part=part)) if need_scene else None
    stages.restart()
    raw = acquire(problem, rng=rng, scene=rc_scene)
    n_raw = int(np.prod(raw.points.shape[:-1]))
    stages.mark("raycast" if raw.lidar is not None else "load", n_raw)
    t0 = time.perf_counter()
    pts, extra, knn = preprocess(raw.points, problem, frame=raw.frame, pose=raw.pose, stages=stages)
    origin = raw.pose[:3, 3].copy()
    normals, curvature = estimate_normals(pts, problem.normals, sensor_origin=origin, knn=knn)
    stages.mark("normals", len(pts))
    extra["preprocess_time_s"] = time.perf_counter() - t0
    extra["preprocess_cpu_s"] = sum(v for k, v in stages.cpu.items() if k not in ("raycast", "load"))
    extra["stage_cpu_s"] = dict(stages.cpu)
    extra["raw_points"] = n_raw
    if raw.lidar is not None:
        extra["raw_shape"] = list(raw.lidar.points.shape[:2])
        extra["returns"] = int(np.isfinite(raw.lidar.ranges).sum())
    report = ScanReport(stages=tuple(stages.items), extra=extra)
    log.info("scan: %d points, %.0f ms after raw", len(pts), 1e3 * extra["preprocess_time_s"])
    cloud = Cloud(points=pts, normals=normals, curvature=curvature, sensor_origin=origin, report=report)
    if truth:
        cloud = add_truth_metrics(cloud, problem, part=part, scene=rc_scene)
    return cloud


def add_truth_metrics(
    cloud: Cloud, problem: Problem, *, part: Part | None = None, scene: RaycastScene | None = None
) -> Cloud:
    """The cloud with the truth metrics against the known part in its report (normal and
    surface error, visible coverage; see :func:`paintopt.scan.report.truth_metrics`).

    Args:
        part: the true part (default from ``scene.part``); without one the cloud is returned as is.
        scene: the ray-casting scene of the problem (default built from its meshes).
    """
    if part is None and problem.scene.part is not None:
        part = make_part(problem.scene.part)
    if part is None:
        return cloud
    if scene is None:
        scene = RaycastScene(scene_meshes(problem, part=part))
    m = truth_metrics(
        part, cloud.points, cloud.normals, sensor=problem.scene.sensor, scene=scene, voxel_size=problem.scan.voxel_size
    )
    rep = cloud.report
    report = ScanReport(
        stages=rep.stages,
        visible_coverage=m["visible_coverage"],
        unseen_fraction=m["unseen_fraction"],
        normal_error_deg=m["normal_error_deg"],
        extra={**rep.extra, **{k: m[k] for k in ("surface_error_m", "visibility_samples", "edge_ambiguous_fraction")}},
    )
    return Cloud(points=cloud.points, normals=cloud.normals, curvature=cloud.curvature,
                 sensor_origin=cloud.sensor_origin, report=report)


def write_cloud_files(cloud: Cloud, folder: Path) -> list[Path]:
    """Write ``cloud.ply`` (points + normals) and ``scan_report.json`` into ``folder``."""
    folder = Path(folder)
    scan_io.save_cloud(folder / "cloud.ply", cloud.points, cloud.normals)
    rep = cloud.report.to_dict()
    rep["n_points"] = len(cloud)
    rep["sensor_origin"] = [float(v) for v in cloud.sensor_origin]
    rep["curvature"] = {"median": float(np.median(cloud.curvature)), "max": float(np.max(cloud.curvature))}
    (folder / "scan_report.json").write_text(json.dumps(rep, indent=2, default=_json_default) + "\n", encoding="utf-8")
    return [folder / "cloud.ply", folder / "scan_report.json"]


def write_outputs(cloud: Cloud, out_dir: Path, *, problem_file: Path | None = None, force: bool = False) -> list[Path]:
    """:func:`write_cloud_files` into ``out_dir`` atomically, keeping its other files.

    Raises:
        OutputDirError: ``out_dir`` holds files paintopt did not write, or is a protected folder.
    """
    from paintopt.export.folder import atomic_output_dir

    out_dir = Path(out_dir)
    with atomic_output_dir(out_dir, merge=True, force=force, problem_file=problem_file, command="scan") as tmp:
        names = [f.name for f in write_cloud_files(cloud, tmp)]
    return [out_dir / n for n in names]


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def run_scan(problem: Problem, *, out: Path | None = None, force: bool = False) -> tuple[Cloud, list[Path], str]:
    """The ``paintopt scan`` command: check the output folder, scan, write outputs, return
    (cloud, files, summary text).

    Raises:
        OutputDirError: before scanning, if the output folder may not be written.
    """
    from paintopt.export.folder import OutputDir

    with OutputDir(out if out is not None else problem.outputs.dir, problem_file=problem.source, force=force,
                   merge=True, command="scan") as target:
        cloud = scan(problem)
        with target.write() as tmp:
            names = [f.name for f in write_cloud_files(cloud, tmp)]
    return cloud, [target.path / n for n in names], format_report(cloud.report)

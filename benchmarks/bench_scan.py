"""Benchmark perception: time from a raw 250k-ray lidar frame to the normal-annotated cloud, and
normal error / coverage against the true part.

Targets (problems/default.yaml, sine panel, 2 mm range noise): normal error median <= 2 deg and
p95 <= 5 deg; raw 250k-ray frame -> cloud with normals < 0.3 s. The ray cast itself is EXCLUDED
from that figure and reported on its own line; "after raw" covers valid, to_world, crop, voxel,
planes, outliers, cluster and normals. Both wall and process-CPU time are printed: other jobs share
this 2-core machine, so the wall time of one run is noisy; the median over repeats is the figure.

Run: ``.venv/bin/python benchmarks/bench_scan.py [--repeats 7] [--all] [--sweep] [--memory]``
  --all     one run of every shipped problem (metrics table)
  --sweep   normal-estimation settings on the default problem (how the defaults were chosen)
  --memory  peak RSS and stage times of a 250k / 1M-ray scan (the bench's cloud-sweep field of
            view, no voxel filter; and 1M rays with the problem's voxel filter), each in a fresh
            worker process (target: < 1.5 GB for 1M rays without the voxel filter)
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from paintopt.problem import PACKAGE_ROOT, NormalSettings, load_problem
from paintopt.scan.lidar import RaycastScene, simulate
from paintopt.scan.normals import estimate_normals
from paintopt.scan.parts import make_part, scene_meshes
from paintopt.scan.pipeline import _Stages, preprocess, scan
from paintopt.scan.report import normal_errors_deg

PROBLEMS = PACKAGE_ROOT / "problems"
RES_250K = 0.104  # [deg] 60 x 45 deg at this step: 578 x 434 = 250 852 rays


def _with_resolution(problem, res: float):
    sensor = problem.scene.sensor.model_copy(update={"resolution_deg": (res, res)})
    return problem.model_copy(update={"scene": problem.scene.model_copy(update={"sensor": sensor})})


def timing(repeats: int) -> None:
    problem = _with_resolution(load_problem(PROBLEMS / "default.yaml"), RES_250K)
    part = make_part(problem.scene.part)
    rc = RaycastScene(scene_meshes(problem))
    walls, cpus, rays, errs, stage_cpu = [], [], [], [], []
    for k in range(repeats):
        rng = np.random.default_rng(k)
        t = time.perf_counter()
        frame = simulate(problem.scene.sensor, {}, rng=rng, scene=rc)
        rays.append(time.perf_counter() - t)
        st = _Stages()
        t, c = time.perf_counter(), time.process_time()
        pts, _, knn = preprocess(frame.points, problem, frame="sensor", pose=frame.pose, stages=st)
        n, _ = estimate_normals(pts, problem.normals, sensor_origin=frame.pose[:3, 3], knn=knn)
        st.mark("normals", len(pts))
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
        stage_cpu.append(st.cpu)
        e, _ = normal_errors_deg(part, pts, n)
        errs.append((np.median(e), np.percentile(e, 95), e.max(), len(pts)))
    h, w = frame.points.shape[:2]
    print(
        f"default.yaml, sine panel, noise {1e3 * problem.scene.sensor.noise_std:.1f} mm, "
        f"{h} x {w} = {h * w} rays, {repeats} runs"
    )
    print(f"  ray cast (excluded below) : median {1e3 * np.median(rays):7.1f} ms wall")
    print(f"  raw frame -> cloud+normals: median {1e3 * np.median(walls):7.1f} ms wall (min {1e3 * min(walls):.1f}),"
          f" median {1e3 * np.median(cpus):7.1f} ms CPU   [target < 300 ms]")
    names = list(stage_cpu[0])
    print(
        "  per stage, median CPU [ms]: "
        + ", ".join(f"{k} {1e3 * np.median([s[k] for s in stage_cpu]):.1f}" for k in names)
    )
    e = np.array(errs)
    print(f"  final cloud: {int(np.median(e[:, 3]))} points")
    print(f"  normal error [deg]: median {np.median(e[:, 0]):.2f} [<= 2]   p95 {np.median(e[:, 1]):.2f} [<= 5]"
          f"   max {np.median(e[:, 2]):.1f}   (medians over runs; worst run p95 {e[:, 1].max():.2f})")


def truth_split(repeats: int) -> None:
    """``scan()`` as ``pipeline.run`` times it (no truth metrics) and the truth metrics alone."""
    from paintopt.scan import add_truth_metrics

    problem = load_problem(PROBLEMS / "default.yaml")
    plain, truth = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        cloud = scan(problem, truth=False)
        plain.append(time.perf_counter() - t)
        t = time.perf_counter()
        add_truth_metrics(cloud, problem)
        truth.append(time.perf_counter() - t)
    print(f"default.yaml as solved: scan() without truth metrics median {1e3 * np.median(plain):.1f} ms wall"
          f" (timings_s.scan + normals); truth metrics alone {1e3 * np.median(truth):.1f} ms (timings_s.scan_truth)")


def all_problems() -> None:
    print(
        f"\n{'problem':<18}{'points':>8}{'after raw [ms]':>16}{'CPU [ms]':>10}{'median':>8}"
        f"{'p95':>7}{'max':>7}{'covered':>9}{'unseen':>8}"
    )
    for name in ["default", "flat_panel", "flat_panel_holes", "drum", "box", "hood", "mesh_part", "real_scan"]:
        c = scan(load_problem(PROBLEMS / f"{name}.yaml"))
        r, x = c.report, c.report.extra
        ne = r.normal_error_deg or {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
        cov = f"{100 * r.visible_coverage:.1f}%" if r.visible_coverage is not None else "-"
        uns = f"{100 * r.unseen_fraction:.1f}%" if r.unseen_fraction is not None else "-"
        print(f"{name:<18}{len(c):>8}{1e3 * x['preprocess_time_s']:>16.1f}{1e3 * x['preprocess_cpu_s']:>10.1f}"
              f"{ne['median']:>8.2f}{ne['p95']:>7.2f}{ne['max']:>7.1f}{cov:>9}{uns:>8}")
    print("(normal error in deg; covered = share of the sensor-visible true surface the cloud covers)")


def sweep() -> None:
    problem = load_problem(PROBLEMS / "default.yaml")
    part = make_part(problem.scene.part)
    frame = simulate(problem.scene.sensor, scene_meshes(problem), rng=np.random.default_rng(0))
    print("\nnormal settings sweep on default.yaml (one frame; CPU of the normals step only)")
    print(
        f"{'voxel':>6}{'max_nn':>7}{'robust':>7}{'smooth':>7}{'angle':>6}{'points':>8}"
        f"{'median':>8}{'p95':>7}{'CPU ms':>8}"
    )
    for vox in (0.004, 0.005):
        pr = problem.model_copy(update={"scan": problem.scan.model_copy(update={"voxel_size": vox})})
        pts, _, knn = preprocess(frame.points, pr, frame="sensor", pose=frame.pose, stages=_Stages())
        for nn, rob, sm, ang in itertools.product((20, 24, 30), (0, 1), (0, 2, 3), (15.0, 180.0)):
            if sm == 0 and ang != 15.0:
                continue
            s = NormalSettings(
                radius=0.02, max_nn=nn, robust_iterations=rob, smoothing_iterations=sm, smoothing_max_angle_deg=ang
            )
            c = time.process_time()
            n, _ = estimate_normals(pts, s, sensor_origin=frame.pose[:3, 3], knn=knn)
            c = time.process_time() - c
            e, _ = normal_errors_deg(part, pts, n)
            print(
                f"{vox:>6}{nn:>7}{rob:>7}{sm:>7}{ang:>6.0f}{len(pts):>8}"
                f"{np.median(e):>8.2f}{np.percentile(e, 95):>7.2f}{1e3 * c:>8.0f}"
            )


def memory(sizes=(250_000, 1_000_000)) -> None:
    from paintopt.bench.scaling import SWEEP_FOV_DEG
    from paintopt.bench.worker import run_in_subprocess

    problem_file = str(PROBLEMS / "default.yaml")
    own_voxel = load_problem(problem_file).scan.voxel_size
    cases = [(n, None, SWEEP_FOV_DEG) for n in sizes] + [(max(sizes), own_voxel, None)]
    print("\nscan memory (default.yaml, fresh worker per case; times of one run after one warm-up)")
    print(f"{'rays':>9}{'voxel':>7}{'points':>9}{'preprocess ms':>15}{'normals ms':>12}{'scan ms':>10}{'peak MB':>9}")
    for n, vox, fov in cases:
        r = run_in_subprocess("scan_size", {"problem_file": problem_file, "rays": n, "voxel_size": vox,
                                            "fov_deg": fov, "repeats": 1, "plan_path": False}, timeout_s=1800)
        if r["status"] != "ok":
            print(f"{n:>9}{str(vox):>7}  failed: {r['error']}")
            continue
        t = {k: 1e3 * v["median"] for k, v in r["times_s"].items()}
        print(f"{r['rays']:>9}{str(vox):>7}{r['cloud_points']:>9}{t['preprocess']:>15.0f}{t['normals']:>12.0f}"
              f"{t['scan']:>10.0f}{r['peak_rss_mb']:>9.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--all", action="store_true", help="metrics of every shipped problem")
    ap.add_argument("--sweep", action="store_true", help="normal-estimation settings sweep")
    ap.add_argument("--memory", action="store_true", help="peak memory of 250k / 1M-ray scans (fresh workers)")
    ap.add_argument("--memory-only", action="store_true", help="only the --memory table")
    a = ap.parse_args()
    if a.memory_only:
        memory()
        return
    timing(a.repeats)
    truth_split(a.repeats)
    if a.all:
        all_problems()
    if a.sweep:
        sweep()
    if a.memory:
        memory()


if __name__ == "__main__":
    main()

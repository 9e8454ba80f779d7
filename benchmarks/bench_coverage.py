"""Time ``paintopt.coverage.plan`` on synthetic clouds of 10k / 30k / 100k points (flat panel,
sine panel, drum; exact surfaces with 1 mm noise). Prints the best of several runs per case.
Then the growth with the waypoint count on problems/default.yaml's scan (250 to 16,000
waypoints via ``coverage.point_spacing``, as ``paintopt bench``'s sweep sets it) with its
log-log slope, and where problems/drum.yaml's strokes lie around the drum.

    .venv/bin/python benchmarks/bench_coverage.py [--skip-clouds]
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from paintopt.coverage import plan
from paintopt.problem import CoverageSettings, Cylinder, FlatPanel, Pose, SinePanel, SpraySettings
from paintopt.scan.parts import make_part
from paintopt.types import Cloud, ScanReport

SENSOR = np.array([0.55, -0.6, 1.1])


def cloud_for(part, n_points: int, rng: np.random.Generator) -> Cloud:
    p, n = part.sample_surface(0.004, rng=rng)
    facing = ((SENSOR - p) * n).sum(axis=1) > 0
    area_per_point = 0.004**2 * facing.sum() / n_points
    p, n = part.sample_surface(float(np.sqrt(area_per_point)), rng=rng)
    facing = ((SENSOR - p) * n).sum(axis=1) > 0
    p, n = p[facing], n[facing]
    p = p + 0.001 * rng.standard_normal(len(p))[:, None] * n
    return Cloud(points=p, normals=n, curvature=np.zeros(len(p)), sensor_origin=SENSOR, report=ScanReport(stages=()))


def main() -> None:
    rng = np.random.default_rng(0)
    parts = {
        "flat": make_part(FlatPanel(kind="flat_panel", pose=Pose(xyz=(0.55, 0.0, 0.3)))),
        "sine": make_part(SinePanel(kind="sine_panel", pose=Pose(xyz=(0.55, 0.0, 0.3)))),
        "drum": make_part(
            Cylinder(kind="cylinder", radius=0.12, length=0.4, axis="x", pose=Pose(xyz=(0.55, 0.0, 0.3)))
        ),
    }
    print(
        f"{'part':6s} {'points':>8s} {'projection':>10s} {'strokes':>8s} {'waypoints':>10s} "
        f"{'best [ms]':>10s} {'median [ms]':>12s}"
    )
    for name, part in parts.items():
        for n_points in (10_000, 30_000, 100_000):
            cloud = cloud_for(part, n_points, rng)
            for projection in ("nearest", "raycast"):
                cov = CoverageSettings(projection=projection)
                times = []
                for _ in range(5):
                    t0 = time.perf_counter()
                    tp = plan(cloud, cov, SpraySettings())
                    times.append(time.perf_counter() - t0)
                print(
                    f"{name:6s} {len(cloud):8d} {projection:>10s} {tp.info.n_strokes:8d} {len(tp):10d} "
                    f"{1e3 * min(times):10.1f} {1e3 * float(np.median(times)):12.1f}"
                )


PROBLEMS = Path(__file__).resolve().parents[1] / "problems"


def waypoint_scaling(targets: tuple[int, ...] = (250, 1000, 4000, 16000), repeats: int = 3) -> None:
    """plan() time against the waypoint count on the default problem's scanned cloud."""
    from paintopt.bench.scaling import calibrate_spacing
    from paintopt.problem import load_problem
    from paintopt.scan import scan

    problem_file = str(PROBLEMS / "default.yaml")
    spacings, _ = calibrate_spacing(problem_file, targets)
    problem = load_problem(problem_file)
    cloud = scan(problem)
    counts, times = [], []
    print(f"\n{'point_spacing [mm]':>18s} {'waypoints':>10s} {'best [ms]':>10s} {'us / waypoint':>14s}")
    for sp in spacings:
        cov = problem.coverage.model_copy(update={"point_spacing": sp})
        best = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            tp = plan(cloud, cov, problem.spray)
            best = min(best, time.perf_counter() - t0)
        counts.append(len(tp))
        times.append(best)
        print(f"{1e3 * sp:18.3f} {len(tp):10d} {1e3 * best:10.1f} {1e6 * best / len(tp):14.1f}")
    slope = np.polyfit(np.log(counts), np.log(times), 1)[0]
    top = np.log(times[-1] / times[-2]) / np.log(counts[-1] / counts[-2])
    print(f"log-log slope {slope:.2f} over {counts[0]}-{counts[-1]} waypoints ({top:.2f} over the last step)")


def drum_strokes() -> None:
    """Angle of each drum stroke around the axis and the arc to its neighbour (vs the spacing)."""
    from paintopt.coverage import stroke_spacing
    from paintopt.problem import load_problem
    from paintopt.scan import scan

    problem = load_problem(PROBLEMS / "drum.yaml")
    part = problem.scene.part
    r = part.radius
    c = np.array(part.pose.xyz) + np.array([0.0, 0.0, r])
    tp = plan(scan(problem), problem.coverage, problem.spray)
    on = tp.spray & ~tp.lead
    phi = np.sort([
        np.degrees(np.arctan2(*(tp.surface_point[on & (tp.stroke == k)] - c)[:, [1, 2]].T).mean())
        for k in np.unique(tp.stroke[on])
    ])
    arc = r * np.radians(np.diff(phi))
    spacing = stroke_spacing(problem.spray.width, problem.coverage.overlap)
    print(f"\ndrum: strokes at {np.round(phi, 1).tolist()} deg from the top; arc to the next "
          f"{np.round(1e3 * arc, 1).tolist()} mm (spacing {1e3 * spacing:.1f} mm)")


if __name__ == "__main__":
    if "--skip-clouds" not in sys.argv:
        main()
    waypoint_scaling()
    drum_strokes()

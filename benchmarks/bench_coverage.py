"""Time ``paintopt.coverage.plan`` on synthetic clouds of 10k / 30k / 100k points (flat panel,
sine panel, drum; exact surfaces with 1 mm noise). Prints the best of several runs per case.

    .venv/bin/python benchmarks/bench_coverage.py
"""

from __future__ import annotations

import time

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
        "drum": make_part(Cylinder(kind="cylinder", radius=0.12, length=0.4, axis="x", pose=Pose(xyz=(0.55, 0.0, 0.3)))),
    }
    print(f"{'part':6s} {'points':>8s} {'projection':>10s} {'strokes':>8s} {'waypoints':>10s} {'best [ms]':>10s} {'median [ms]':>12s}")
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
                    f"{name:6s} {len(cloud):8d} {projection:>10s} {tp.meta['n_strokes']:8d} {len(tp):10d} "
                    f"{1e3 * min(times):10.1f} {1e3 * float(np.median(times)):12.1f}"
                )


if __name__ == "__main__":
    main()

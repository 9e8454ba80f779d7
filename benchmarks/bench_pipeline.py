"""Benchmark: the whole solve (scan -> validated trajectory -> paint) per stage.

    .venv/bin/python benchmarks/bench_pipeline.py [problems/default.yaml ...] [--repeat 2]

Prints ``timings_s`` of ``pipeline.run`` per stage for each problem: the first call in the
process (caches cold; imports are done by ``pipeline.preload`` before the clock starts) and
the best of the repeats, with the waypoint count and the validation status. ``total`` is scan to
validated trajectory; ``scan_truth`` (the scan's truth metrics against the known part) and
``paint`` are timed outside it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("scan", "normals", "path", "collision_world", "ik", "timing", "validate", "total", "scan_truth", "paint")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "problems", nargs="*", default=[str(ROOT / "problems/default.yaml"), str(ROOT / "problems/flat_panel.yaml")]
    )
    ap.add_argument("--repeat", type=int, default=2, help="calls per problem (the first is reported separately)")
    ap.add_argument("--no-paint", action="store_true")
    a = ap.parse_args()
    from paintopt import pipeline
    from paintopt.problem import load_problem

    pipeline.preload()
    print(f"{'problem':<14} {'call':<5} {'wp':>4} " + " ".join(f"{s[:8]:>8}" for s in STAGES) + "  status")
    for path in a.problems:
        problem = load_problem(path)
        best: dict[str, float] = {}
        for k in range(max(a.repeat, 1)):
            r = pipeline.run(problem, paint=not a.no_paint)
            t = r.timings_s
            if k == 0:
                first, status, wp = dict(t), r.report["status"], r.report["waypoints"]
            best = {s: min(best.get(s, float("inf")), t.get(s, 0.0)) for s in STAGES}
        for label, t in (("first", first), ("best", best)):
            print(f"{Path(path).stem[:14]:<14} {label:<5} {wp:>4} " + " ".join(f"{t.get(s, 0.0):>8.3f}" for s in STAGES)
                  + f"  {status}")


if __name__ == "__main__":
    main()

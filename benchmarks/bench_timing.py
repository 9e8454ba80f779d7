"""Benchmark: time_parameterize and validate on synthetic raster paths (damped-LS IK here).

    .venv/bin/python benchmarks/bench_timing.py [--strokes 2 6 12]

Prints waypoints, trajectory duration, samples, wall time of timing and of validation.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _helpers():
    spec = importlib.util.spec_from_file_location("timing_helpers", ROOT / "tests/timing/conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--strokes", type=int, nargs="+", default=[2, 6, 12])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    from paintopt.problem import LimitSettings, SpraySettings
    from paintopt.timing import time_parameterize
    from paintopt.validate import validate

    h = _helpers()
    robot = h.load_ur5()
    print(f"{'strokes':>7} {'waypoints':>9} {'duration_s':>10} {'samples':>7} {'timing_ms':>9} {'validate_ms':>11}")
    for n in a.strokes:
        tp, jp = h.raster(robot, n_strokes=n, pitch=0.3 / max(n - 1, 1) if n > 1 else 0.06)
        best_t = best_v = float("inf")
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            tr = time_parameterize(jp, tp, robot, LimitSettings(), SpraySettings())
            t1 = time.perf_counter()
            v = validate(tr, robot, tp, LimitSettings(), SpraySettings())
            t2 = time.perf_counter()
            best_t, best_v = min(best_t, t1 - t0), min(best_v, t2 - t1)
        assert v.ok, v.failures
        print(f"{n:>7} {len(tp):>9} {tr.duration:>10.2f} {len(tr.t):>7} {1000 * best_t:>9.1f} {1000 * best_v:>11.1f}")


if __name__ == "__main__":
    main()

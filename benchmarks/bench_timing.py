"""Benchmark: time_parameterize and validate on synthetic raster paths (damped-LS IK here).

    .venv/bin/python benchmarks/bench_timing.py [--strokes 2 6 12] [--spacings 10 2 0.5 0.25]

Prints waypoints, trajectory duration, samples, wall time of timing and of validation; then the
same 2-stroke raster at finer and finer waypoint spacing [mm], with 2e-5 rad of IK-like noise on
the joints: the timing and validation times, the duration and the validator's paint-speed share
should not change with the waypoint count.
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
    ap.add_argument("--spacings", type=float, nargs="*", default=[10.0, 2.0, 0.5, 0.25], help="[mm]")
    a = ap.parse_args()
    from paintopt.problem import LimitSettings, SpraySettings
    from paintopt.timing import time_parameterize
    from paintopt.validate import validate

    h = _helpers()
    robot = h.load_ur5()

    def timed(jp, tp):
        """Time and validate ``a.repeat`` times: (trajectory, validation, best timing s, best validate s)."""
        best_t = best_v = float("inf")
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            tr = time_parameterize(jp, tp, robot, LimitSettings(), SpraySettings())
            t1 = time.perf_counter()
            v = validate(tr, robot, tp, LimitSettings(), SpraySettings())
            t2 = time.perf_counter()
            best_t, best_v = min(best_t, t1 - t0), min(best_v, t2 - t1)
        assert v.ok, v.failures
        return tr, v, best_t, best_v

    print(f"{'strokes':>7} {'waypoints':>9} {'duration_s':>10} {'samples':>7} {'timing_ms':>9} {'validate_ms':>11}")
    for n in a.strokes:
        tp, jp = h.raster(robot, n_strokes=n, pitch=0.3 / max(n - 1, 1) if n > 1 else 0.06)
        tr, v, best_t, best_v = timed(jp, tp)
        print(f"{n:>7} {len(tp):>9} {tr.duration:>10.2f} {len(tr.t):>7} {1000 * best_t:>9.1f} {1000 * best_v:>11.1f}")
    if a.spacings:
        import dataclasses

        import numpy as np

        print(
            f"\n{'spacing_mm':>10} {'waypoints':>9} {'duration_s':>10} {'timing_ms':>9} "
            f"{'validate_ms':>11} {'share':>6} {'pos_mm':>7}"
        )
        for sp in a.spacings:
            tp, jp = h.raster(robot, n_strokes=2, spacing=sp * 1e-3)
            rng = np.random.default_rng(0)
            jp = dataclasses.replace(jp, q=jp.q + rng.normal(scale=2e-5, size=jp.q.shape))
            tr, v, best_t, best_v = timed(jp, tp)
            print(f"{sp:>10g} {len(tp):>9} {tr.duration:>10.2f} {1000 * best_t:>9.1f} {1000 * best_v:>11.1f}"
                  f" {v.speed_share:>6.3f} {1e3 * v.max_position_error:>7.3f}")


if __name__ == "__main__":
    main()

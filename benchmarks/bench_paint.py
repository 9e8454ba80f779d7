"""Paint-simulation figures: film quality of raster paths over the flat panel, sine panel and drum.

Prints measured figures (not a test). Paths:
- ``own``: straight strokes built here (spacing = width (1 - overlap), constant speed, gun on the
  surface normal at the standoff): flat panel strokes along x; sine panel and drum strokes along
  their straight generators, spaced by arc length.
- ``planner``: ``paintopt.coverage.plan`` on the part's upward-facing surface samples, driven at
  constant TCP speed (no IK / timing; the full pipeline's figures need the lead's wiring).
- ``problems``: every ``problems/*.yaml``: scan -> plan -> paint on the true part (the cloud for a
  real scan) at the paint speed, with the paintable share of the part's area (no IK / timing:
  ``paintopt solve`` gives the pipeline's figures).

Run: ``.venv/bin/python benchmarks/bench_paint.py [--overlap 0.39] [--spacing 0.004] [--plots DIR] [--only-problems]``
"""

from __future__ import annotations

import argparse
import math
import time
from functools import partial

import numpy as np

from paintopt.paint import simulate, simulate_toolpath, uniform_overlap
from paintopt.paint.tuning import tune_speed
from paintopt.problem import CoverageSettings, Cylinder, FlatPanel, SinePanel, SpraySettings
from paintopt.scan.parts import make_part, sine_height

H = 0.15


def frames(pos: np.ndarray, axis: np.ndarray, travel: np.ndarray) -> np.ndarray:
    z = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    x = travel - (travel * z).sum(1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.tile(np.eye(4), (len(pos), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, np.cross(z, x), z, pos
    return T


def timed(strokes: list[tuple[np.ndarray, np.ndarray, np.ndarray]], speed: float):
    """Concatenate strokes (surface-normal gun positions, axes, travel) sprayed at constant speed; spray off between."""
    P, Z, X, S = [], [], [], []
    for pos, axis, trav in strokes:
        P.append(pos), Z.append(axis), X.append(trav)
        s = np.ones(len(pos), bool)
        s[-1] = False
        S.append(s)
    P, Z, X, S = map(np.concatenate, (P, Z, X, S))
    T = frames(P, Z, X)
    t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1) / speed)])
    return T, t, S


def n_strokes(extent: float, d: float) -> np.ndarray:
    n = int(math.ceil(extent / d - 1e-9)) + 1
    return (np.arange(n) - (n - 1) / 2) * d


def flat_path(spec: FlatPanel, d: float, speed: float, lead: float):
    hx, hy = spec.size[0] / 2, spec.size[1] / 2
    z = spec.thickness + H
    strokes = []
    for i, y in enumerate(n_strokes(2 * hy, d)):
        xs = np.arange(-hx - lead, hx + lead + 1e-12, 0.002)[:: 1 if i % 2 == 0 else -1]
        pos = np.c_[xs, np.full_like(xs, y), np.full_like(xs, z)]
        strokes.append(
            (pos, np.tile([0, 0, -1.0], (len(xs), 1)), np.tile([1.0 if i % 2 == 0 else -1.0, 0, 0], (len(xs), 1)))
        )
    return timed(strokes, speed)


def sine_path(spec: SinePanel, d: float, speed: float, lead: float):
    hx, hy = spec.size[0] / 2, spec.size[1] / 2
    f = sine_height(spec)
    a, b = spec.amplitude, spec.frequency
    # stroke lines at equal arc length along x
    xx = np.linspace(-hx - 0.05, hx + 0.05, 20001)
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(xx), np.diff(f(xx))))])
    mid = np.interp(0.0, xx, arc)
    span = np.interp(hx, xx, arc) - np.interp(-hx, xx, arc)
    strokes = []
    for i, s in enumerate(n_strokes(span, d)):
        x = np.interp(mid + s, arc, xx)
        n = np.array([-a * b * math.cos(b * x), 0.0, 1.0])
        n /= np.linalg.norm(n)
        ys = np.arange(-hy - lead, hy + lead + 1e-12, 0.002)[:: 1 if i % 2 == 0 else -1]
        pos = np.c_[np.full_like(ys, x), ys, np.full_like(ys, f(x))] + H * n
        trav = np.tile([0.0, 1.0 if i % 2 == 0 else -1.0, 0.0], (len(ys), 1))
        strokes.append((pos, np.tile(-n, (len(ys), 1)), trav))
    return timed(strokes, speed)


def drum_path(spec: Cylinder, d: float, speed: float, lead: float, phi_max: float = math.pi / 2):
    r, hl = spec.radius, spec.length / 2
    strokes = []
    for i, phi in enumerate(n_strokes(2 * phi_max * r, d) / r):
        n = np.array([0.0, math.sin(phi), math.cos(phi)])
        xs = np.arange(-hl - lead, hl + lead + 1e-12, 0.002)[:: 1 if i % 2 == 0 else -1]
        # axis of the drum at height r (the part rests on z = 0)
        pos = np.c_[xs, np.full_like(xs, (r + H) * n[1]), np.full_like(xs, r + (r + H) * n[2])]
        strokes.append((pos, np.tile(-n, (len(xs), 1)), np.tile([1.0 if i % 2 == 0 else -1.0, 0, 0], (len(xs), 1))))
    return timed(strokes, speed)


def line(name: str, r, dt: float) -> None:
    print(
        f"  {name:<28} coverage {r.coverage * 100:6.2f} %  mean {r.mean_thickness_um:5.1f} um  "
        f"cov {r.cov * 100:5.2f} %  min {r.min_um:5.1f}  max {r.max_um:5.1f}  overspray {r.overspray * 100:4.1f} %  "
        f"uncovered regions {len(r.uncovered):2d}  [{len(r.points)} pts, {r.n_samples} steps, {dt * 1e3:.0f} ms]"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--overlap", type=float, default=None, help="default: the uniform overlap of beta1")
    ap.add_argument("--spacing", type=float, default=0.004, help="surface sample spacing [m]")
    ap.add_argument("--plots", default=None, help="folder for thickness PNGs")
    ap.add_argument("--no-planner", action="store_true")
    ap.add_argument("--only-problems", action="store_true", help="only the problems/*.yaml table")
    args = ap.parse_args()
    if args.only_problems:
        problems_table()
        return
    spray = SpraySettings()
    rng = np.random.default_rng(0)

    print("uniform overlap of parallel double-beta strokes (1-D film cov at the optimum; at overlap 0.3):")
    for b1 in (1.5, 2.0, 2.5, 3.0):
        ov, cov = uniform_overlap(b1)
        _, cov3 = uniform_overlap(b1, lo=0.3, hi=0.3)
        print(f"  beta1 {b1:3.1f}: overlap {ov:.3f} -> cov {cov * 100:5.2f} %   (overlap 0.30 -> {cov3 * 100:5.2f} %)")
    overlap = args.overlap if args.overlap is not None else round(uniform_overlap(spray.beta1)[0], 3)
    d = spray.width * (1 - overlap)
    print(f"\nown raster paths, overlap {overlap}, spacing {d * 1e3:.1f} mm, {spray.paint_speed} m/s, "
          f"standoff {H} m, surface samples every {args.spacing * 1e3:.1f} mm:")
    cases = {
        "flat panel 0.4 x 0.3": (FlatPanel(kind="flat_panel"), flat_path),
        "sine panel A 0.03 B 15": (SinePanel(kind="sine_panel"), sine_path),
        "drum r 0.12 l 0.4 (top half)": (Cylinder(kind="cylinder"), drum_path),
    }
    results = {}
    for name, (spec, builder) in cases.items():
        part = make_part(spec)
        pts, nrm = part.sample_surface(args.spacing, rng=rng)
        area = part.area() / len(pts)
        T, t, s = builder(spec, d, spray.paint_speed, 0.03)
        t0 = time.perf_counter()
        r = simulate(T, t, s, pts, nrm, spray, standoff=H, point_area=area)
        line(name, r, time.perf_counter() - t0)
        mesh = part.mesh()
        t0 = time.perf_counter()
        rs = simulate(T, t, s, pts, nrm, spray, standoff=H, point_area=area, mesh=mesh)
        line("  + shadows (part mesh)", rs, time.perf_counter() - t0)
        results[name] = (spec, builder, pts, nrm, area, r)
        if args.plots:
            from paintopt.viz.plot_paint import plot_thickness

            plot_thickness(r, f"{args.plots}/paint_{spec.kind}.png", title=f"{name}: cov {r.cov * 100:.1f} %")

    print("\nspeed tuning to the target on the own paths:")
    for name, (spec, builder, pts, nrm, area, r) in results.items():
        def sim(st, spec=spec, builder=builder, pts=pts, nrm=nrm, area=area):
            T, t, s = builder(spec, d, st.paint_speed, 0.03)
            return simulate(T, t, s, pts, nrm, st, standoff=H, point_area=area)

        tu = tune_speed(spray, sim, result=r)
        print(f"  {name:<28} speed {tu.old_speed:.3f} -> {tu.new_speed:.3f} m/s, mean {tu.old_mean_um:.1f} -> "
              f"{tu.new_mean_um:.1f} um (target {tu.target_um:g}), {tu.iterations} re-run(s)")

    print("\nsimulation time, default problem part (sine panel), own path:")
    spec = SinePanel(kind="sine_panel", thickness=0.03)
    part = make_part(spec)
    T, t, s = sine_path(spec, d, spray.paint_speed, 0.03)
    for sp in (0.005, 0.004, 0.0025):
        pts, nrm = part.sample_surface(sp, rng=rng)
        run = partial(simulate, T, t, s, pts, nrm, spray, standoff=H, point_area=part.area() / len(pts))
        best = min(_time(run) for _ in range(3))
        cpu = min(_time(run, clock=time.process_time) for _ in range(3))
        print(
            f"  {len(pts):6d} surface points ({sp * 1e3:.1f} mm), {len(t)} poses: "
            f"wall {best * 1e3:.0f} ms, cpu {cpu * 1e3:.0f} ms"
        )

    if args.no_planner:
        return
    print(f"\npaintopt.coverage.plan paths at constant speed (no IK/timing), overlap {overlap}:")
    from paintopt.coverage.planner import plan
    from paintopt.types import Cloud, ScanReport

    for name, (_spec, _, pts, nrm, area, _) in results.items():
        up = nrm[:, 2] > 0.05
        cloud = Cloud(
            points=pts[up],
            normals=nrm[up],
            curvature=np.zeros(up.sum()),
            sensor_origin=np.array([0, 0, 1.0]),
            report=ScanReport(stages=()),
        )
        for direction in ("auto", 90.0):
            cov_set = CoverageSettings(overlap=overlap, standoff=H, direction=direction)
            label = f"{name} [dir {direction}]"
            try:
                tp = plan(cloud, cov_set, spray)
            except Exception as exc:  # report and go on: the planner is another lane's work in progress
                print(f"  {label:<28} plan failed: {type(exc).__name__}: {exc}")
                continue
            t0 = time.perf_counter()
            r = simulate_toolpath(tp, pts, nrm, spray, point_area=area)
            line(label, r, time.perf_counter() - t0)
    problems_table()


def problems_table() -> None:
    """Scan -> plan -> paint (constant speed) for every problem file; figures as report.json's."""
    from pathlib import Path

    from paintopt.coverage import plan
    from paintopt.paint import simulate_toolpath
    from paintopt.paint.stage import paint_surface
    from paintopt.problem import load_problem
    from paintopt.scan import scan

    print("\nproblems/*.yaml: scan -> plan -> paint at the paint speed (no IK / timing):")
    for f in sorted((Path(__file__).resolve().parents[1] / "problems").glob("*.yaml")):
        pr = load_problem(f)
        cloud = scan(pr)
        t0 = time.perf_counter()
        tp = plan(cloud, pr.coverage, pr.spray)
        t_plan = time.perf_counter() - t0
        surf = paint_surface(pr, cloud)
        r = simulate_toolpath(tp, surf.points, surf.normals, pr.spray, mesh=surf.mesh, point_area=surf.area,
                              standoff=pr.coverage.standoff)
        print(
            f"  {f.stem:<18} strokes {tp.info.n_strokes:2d}  coverage {r.coverage * 100:6.2f} %  "
            f"cov {r.cov * 100:5.2f} %  "
            f"mean {r.mean_thickness_um:5.1f} um  paintable {r.paintable_area:.4f} m^2 = "
            f"{100 * r.paintable_area / surf.area.sum():4.1f} % of the {surf.source}'s  [plan {t_plan * 1e3:.0f} ms]"
        )


def _time(fn, clock=time.perf_counter) -> float:
    t0 = clock()
    fn()
    return clock() - t0


if __name__ == "__main__":
    main()

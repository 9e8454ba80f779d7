"""Playback-page figures: time to write ``playback.html`` and its size, by trajectory length.

Inputs: the default problem's scene, its simulated scan (the real cloud) and a sine-panel film
thickness with a made-up build-up over time (the page's film over time); the arm motion is made
up (a smooth sweep between two configurations, spraying in the middle third) because only its
length matters here. Optionally screenshots the page in headless
chromium and reports that time too.

Run: ``.venv/bin/python benchmarks/bench_playback.py [--durations 10 60 300] [--shot]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from paintopt.paint.history import HISTORY_LEVELS, FilmHistory
from paintopt.problem import PACKAGE_ROOT, load_problem
from paintopt.robot.model import load_robot
from paintopt.scan import make_part, scan, scene_meshes
from paintopt.types import Trajectory
from paintopt.viz.meshcat_scene import FilmThickness
from paintopt.viz.playback import playback_html

Q0 = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
Q1 = np.radians([60.0, -50.0, 40.0, -80.0, -90.0, 30.0])


def sweep(duration: float, dt: float = 0.008) -> Trajectory:
    t = np.arange(int(round(duration / dt)) + 1) * dt
    s = 0.5 - 0.5 * np.cos(2 * np.pi * t / duration * 3)  # three sweeps back and forth
    q = Q0 + s[:, None] * (Q1 - Q0)
    spray = (t > duration / 3) & (t < 2 * duration / 3)
    z = np.zeros_like(q)
    return Trajectory(t, q, z, z, spray, dt, np.array([0.0, duration]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[10.0, 60.0, 300.0], help="trajectory lengths [s]")
    ap.add_argument("--shot", action="store_true", help="also time a headless-chromium screenshot")
    a = ap.parse_args()

    problem = load_problem(PACKAGE_ROOT / "problems" / "default.yaml")
    robot = load_robot(problem.robot)
    t0 = time.perf_counter()
    cloud = scan(problem, rng=np.random.default_rng(0))
    meshes = scene_meshes(problem)
    part = make_part(problem.scene.part)
    pts, _ = part.sample_surface(0.004, rng=np.random.default_rng(1))
    film = FilmThickness(pts, 50.0 + 20.0 * np.sin(20.0 * pts[:, 0]), target=50.0)
    print(f"inputs: {len(cloud)} cloud points, part mesh {len(meshes['part'].triangles)} triangles "
          f"({time.perf_counter() - t0:.1f} s to scan and mesh)")
    print(
        f"{'duration [s]':>12} {'frames':>7} {'fps':>5} {'write [s]':>9} {'size [MB]':>9}"
        + ("  shot [s]" if a.shot else "")
    )
    with tempfile.TemporaryDirectory() as tmp:
        for d in a.durations:
            tr = sweep(d)
            path = Path(tmp) / f"p{d:g}.html"
            # film over time: painted across the sprayed middle third, left to right
            x = (pts[:, 0] - pts[:, 0].min()) / max(np.ptp(pts[:, 0]), 1e-9)
            t_p = d / 3 + x * d / 3
            hist = FilmHistory(levels=HISTORY_LEVELS, painted=t_p, painted_um=0.5,
                               times=t_p[:, None] + np.linspace(0.05, 0.2, len(HISTORY_LEVELS)))
            t1 = time.perf_counter()
            page, _, anim = playback_html(robot, meshes, cloud, None, tr, thickness=replace(film, history=hist),
                                          title=problem.name)
            path.write_text(page, encoding="utf-8")
            t_write = time.perf_counter() - t1
            line = f"{d:12.0f} {anim.n_frames:7d} {anim.fps:5.1f} {t_write:9.2f} {path.stat().st_size / 1e6:9.2f}"
            if a.shot:
                from paintopt.viz.browser import screenshot

                t2 = time.perf_counter()
                screenshot(path, Path(tmp) / "shot.png", t=d / 2)
                line += f"  {time.perf_counter() - t2:8.2f}"
            print(line)


if __name__ == "__main__":
    main()

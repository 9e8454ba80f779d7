"""Benchmark the FCL collision world: microseconds per ``constraint`` / ``distances`` call.

The default problem's world (ground box, table box, the part rebuilt from a scanned cloud, or
from samples of the true part with ``--no-scan``), the default UR5 with self-collision on.
Configurations: q_home plus N(0, 0.3 rad) perturbations (a painting pose neighbourhood) and
uniform within the limits. Times are CPU time per call, the fastest of 5 batches (robust to a
busy machine). Also reports the cost split: FK + placement of the robot objects,
FCL queries of primitive pairs, the part's convex pieces (pieces queried per pair), gradients;
and the IK's pair screening on a random walk of small steps (cost per call, FCL work left).

Run: ``.venv/bin/python benchmarks/bench_collision.py [--n 500] [--no-scan]``
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np

from paintopt.collision.world import CollisionWorld
from paintopt.problem import PACKAGE_ROOT, load_problem
from paintopt.robot.model import load_robot


def _per_call_us(fn, qs, batches: int = 5) -> float:
    """Mean CPU time per call [us] (``time.process_time``: not inflated when other processes
    share the cores) of the fastest of ``batches`` batches."""
    size = max(len(qs) // batches, 1)
    best = float("inf")
    for b in range(0, len(qs), size):
        chunk = qs[b:b + size]
        t0 = time.process_time()
        for q in chunk:
            fn(q)
        best = min(best, (time.process_time() - t0) / len(chunk))
    return 1e6 * best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="configurations per set")
    ap.add_argument("--no-scan", action="store_true", help="part from samples of the true part")
    a = ap.parse_args()
    problem = load_problem(PACKAGE_ROOT / "problems" / "default.yaml")
    robot = load_robot(problem.robot)
    cloud = None
    if not a.no_scan:
        from paintopt.scan import scan

        cloud = scan(problem)
    t0 = time.perf_counter()
    world = CollisionWorld.from_problem(robot, problem, cloud)
    build = time.perf_counter() - t0
    part = next(o for o in world.obstacles if o.name == "part")
    n_self = sum(1 for p in world.pair_names if p.split(":")[1] in world.element_names)
    print(f"world: {world.n_pairs} pairs ({n_self} self), part {'from the scan' if cloud else 'sampled'}: "
          f"{len(part.pieces.geometries)} convex pieces; built in {1e3 * build:.0f} ms")
    rng = np.random.default_rng(0)
    sets = {
        "near q_home": [robot.q_home + rng.normal(0.0, 0.3, robot.nq) for _ in range(a.n)],
        "uniform": list(rng.uniform(robot.lower, robot.upper, size=(a.n, robot.nq))),
    }
    for name, qs in sets.items():
        for q in qs[:20]:  # warm up
            world.constraint(q)
        us_c = _per_call_us(world.constraint, qs)
        us_d = _per_call_us(world.distances, qs)
        us_place = _per_call_us(lambda q: world._place(q, jacobians=True), qs)
        pieced = np.array([p.pieced for p in world._pairs])
        prim, part = np.flatnonzero(~pieced), np.flatnonzero(pieced)
        us_prim = _per_call_us(partial(world.distances, pairs=prim), qs) - _per_call_us(
            lambda q: world._place(q, jacobians=False), qs)
        us_part = _per_call_us(partial(world.distances, pairs=part), qs) - _per_call_us(
            lambda q: world._place(q, jacobians=False), qs)
        print(f"{name:12s}: constraint {us_c:7.0f} us, distances {us_d:7.0f} us | placement {us_place:4.0f} us, "
              f"{prim.size} primitive pairs {us_prim:5.0f} us ({us_prim / max(prim.size, 1):.1f} us/pair), "
              f"{int(pieced.sum())} part pairs {us_part:5.0f} us, gradient ~{us_c - us_d:4.0f} us")
    bench_screen(robot, world, rng, a.n)


def bench_screen(robot, world, rng, n: int) -> None:
    """The IK's pair screening (paintopt.ik.screen) on a path-like walk: cost of a call that
    queries nothing, and how many pairs FCL still has to answer per step."""
    from paintopt.ik.screen import PairScreen

    walk = [robot.q_home.copy()]
    drift = rng.normal(0.0, 0.003, robot.nq)  # a steady sweep, ~1 cm tool steps
    for _ in range(n - 1):
        walk.append(np.clip(walk[-1] + drift + rng.normal(0.0, 0.001, robot.nq), robot.lower, robot.upper))
    for jit in (True, False):
        screen = PairScreen(robot, world, jit=jit)
        screen.gaps(walk[0])
        q0, p0 = screen.n_queries, screen.n_pair_queries
        for q in walk:
            screen.gaps(q)
        n_q, n_pq = screen.n_queries - q0, screen.n_pair_queries - p0
        screen.reset()
        screen.gaps(walk[0])
        q0 = screen.n_queries
        us = _per_call_us(screen.gaps, [walk[0] + 1e-9] * n)
        idle = "" if screen.n_queries == q0 else " (FCL queried: q_home is near contact)"
        print(
            f"screen ({'compiled' if screen._fast is not None else 'numpy'}): "
            f"{us:5.1f} us per call without a query{idle}; "
            f"walk of {n} steps: {n_q / n:.2f} FCL calls and "
            f"{n_pq / n:.1f} pair distances per step (of {world.n_pairs})"
        )


if __name__ == "__main__":
    main()

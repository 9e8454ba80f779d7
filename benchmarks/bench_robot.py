"""Measure the robot model's kinematics calls and the workspace sampling (prints timings).

    .venv/bin/python benchmarks/bench_robot.py
"""

from __future__ import annotations

import time

import numpy as np

from paintopt.problem import RobotSpec
from paintopt.robot.model import load_robot
from paintopt.robot.workspace import check_reach, sample_workspace


def _per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> None:
    t0 = time.perf_counter()
    robot = load_robot(RobotSpec())
    print(f"load_robot (URDF + collision + visual models): {1e3 * (time.perf_counter() - t0):.1f} ms")
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, robot.nq)
    data = robot.create_data()
    n = 20000
    print(f"fk(q) tcp:             {1e6 * _per_call(lambda: robot.fk(q, data=data), n):.2f} us/call")
    print(f"fk_base(q, 'tool0'):   {1e6 * _per_call(lambda: robot.fk_base(q, 'tool0', data=data), n):.2f} us/call")
    print(f"jacobian(q) tcp:       {1e6 * _per_call(lambda: robot.jacobian(q, data=data), n):.2f} us/call")
    qs = rng.uniform(robot.lower, robot.upper, (n, robot.nq))
    t0 = time.perf_counter()
    robot.fk_batch(qs, data=data)
    print(f"fk_batch, {n} configurations: {1e3 * (time.perf_counter() - t0):.1f} ms")
    t0 = time.perf_counter()
    ws = sample_workspace(robot, samples=20000, rng=rng)
    print(f"sample_workspace(samples=20000): {1e3 * (time.perf_counter() - t0):.0f} ms, {int(ws.down.sum())} tool-down")
    pts = np.array([[0.5, 0.0, 0.45], [0.3, 0.2, 0.35], [0.7, -0.15, 0.5]])
    t0 = time.perf_counter()
    chk = check_reach(robot, pts, ws)
    print(
        f"check_reach, 3 reachable points: {1e3 * (time.perf_counter() - t0) / 3:.1f} ms/point "
        f"({chk.reachable.tolist()})"
    )
    t0 = time.perf_counter()
    check_reach(robot, np.array([[1.5, 0.0, 0.3]]), ws)
    print(f"check_reach, 1 unreachable point: {1e3 * (time.perf_counter() - t0):.1f} ms")


if __name__ == "__main__":
    main()

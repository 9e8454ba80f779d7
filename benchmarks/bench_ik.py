"""Benchmark the CasADi IK: random reachable poses, and a synthetic paint raster.

1. Random-pose protocol (as TRAC-IK's paper, Beeson & Ames 2015): N configurations uniform
   within the joint limits and collision-free (ground and table of the default scene, margins
   included) -> their tcp poses -> each solved as a full 6-D pose from ONE nominal seed
   (``q_home``), 1e-5 m position and 1e-5 rad rotation tolerance; random restarts on failure,
   counted in the time. No collision constraints in the solve (as the published rows). The
   regularisation weights (previous, nominal) are 0 here: a pure pose solve.
   Reference rows for the UR5 (TRAC-IK paper): TRAC-IK 99.64 % at 0.36 ms, KDL 32 % at 3.5 ms.
2. Paint path: a boustrophedon raster at z = table + 0.15 m over a panel on the table, tool
   down, 300 waypoints, solved with ``CasadiIK.solve`` with the collision world (ground, table,
   panel; self-collision on), default problem settings. Reports time per waypoint, stage counts,
   collisions, configuration flips inside strokes, position and axis errors.

3. ``--problems box,hood,...``: each problem's own path (scan -> plan -> IK in its collision
   world): time per waypoint, FCL queries and pair distances per waypoint, flips in strokes and
   on transitions.

Run: ``.venv/bin/python benchmarks/bench_ik.py [--n 10000] [--no-jit] [--problems box,drum]``
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from paintopt.collision.geometry import box_obstacle, ground_obstacle, table_obstacle
from paintopt.collision.world import CollisionWorld
from paintopt.ik.base import FLIP_STEP, pose_errors
from paintopt.ik.branches import count_flips
from paintopt.ik.casadi_solver import CasadiIK
from paintopt.ik.random_poses import random_pose_set
from paintopt.problem import CollisionSettings, IKSettings, RobotSpec, Scene
from paintopt.robot.model import load_robot
from paintopt.types import STATUS_COLLISION, ToolPath


def scene_world(robot, *, with_panel: bool, settings: CollisionSettings, standoff: float = 0.15):
    sc = Scene()
    center = tuple(sc.table.center)
    obstacles = [
        ground_obstacle(z=sc.ground.z, thickness=sc.ground.thickness, size=sc.ground.size, center_xy=center),
        table_obstacle(center_xy=center, size_xy=tuple(sc.table.size), top_z=sc.table.height,
                       bottom_z=sc.ground.z, yaw=np.radians(sc.table.yaw)),
    ]
    if with_panel:
        pose = np.eye(4)
        pose[:3, 3] = [0.5, 0.0, sc.table.height + 0.01]
        obstacles.append(box_obstacle("panel", "part", size=np.array([0.4, 0.3, 0.02]), pose=pose))
    return CollisionWorld(robot, obstacles, settings=settings, standoff=standoff), sc


def bench_random(robot, n: int, seed: int, jit: bool) -> None:
    cs = CollisionSettings()
    world, _ = scene_world(robot, with_panel=False, settings=cs)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    targets = random_pose_set(robot, n, rng, world)
    print(f"random poses: {n} collision-free configurations ({targets.rejected} colliding draws rejected) "
          f"in {time.perf_counter() - t0:.1f} s")
    settings = IKSettings(
        position_tolerance=1e-5, axis_tolerance_deg=float(np.degrees(1e-5)), spray_axis_rotation="fixed",
        collision={"enabled": False}, weights={"previous": 0.0, "nominal": 0.0}, seed=seed,
    )
    ik = CasadiIK(robot, settings=settings, jit=jit, restarts=200)
    ik.solve_pose(targets.poses[0], robot.q_home, axis_only=False)  # build / load outside the timing
    times = np.empty(n)
    cpu = np.empty(n)
    ok = np.zeros(n, bool)
    pos_err = np.empty(n)
    rot_err = np.empty(n)
    calls_before = ik.stats["restarts"]
    for i, t in enumerate(targets.poses):
        t1, c1 = time.perf_counter(), time.process_time()
        r = ik.solve_pose(t, robot.q_home, axis_only=False)
        times[i], cpu[i] = time.perf_counter() - t1, time.process_time() - c1
        pos_err[i], _, rot_err[i] = pose_errors(robot.fk(r.q), t)  # numeric Pinocchio check
        ok[i] = r.success and pos_err[i] <= 1e-5 and np.radians(rot_err[i]) <= 1e-5
    restarts = ik.stats["restarts"] - calls_before
    ms = 1e3 * times
    print(f"CasadiIK fast path ({'compiled C' if ik.compiled else 'CasADi VM'}, {settings.gn_steps} LM steps/call), "
          f"6-D, seed q_home:")
    print(f"  success {100 * ok.mean():.2f} %  ({(~ok).sum()} failures)   restarts used: {restarts} "
          f"({restarts / n:.2f} per pose);  stages {ik.stats}")
    print(f"  wall time [ms] (failures included): mean {ms.mean():.3f}  median {np.median(ms):.3f}  "
          f"p95 {np.percentile(ms, 95):.3f}  max {ms.max():.3f}")
    print(f"  CPU time [ms] (this process; robust to other load): mean {1e3 * cpu.mean():.3f}  "
          f"median {1e3 * np.median(cpu):.3f}  p95 {1e3 * np.percentile(cpu, 95):.3f}")
    print(f"  position error (successes): max {1e3 * pos_err[ok].max():.2e} mm;  "
          f"rotation error max {np.radians(rot_err[ok]).max():.2e} rad")
    print(
        f"  reference (UR5, TRAC-IK paper): TRAC-IK 99.64 % / 0.36 ms, KDL 32 % / 3.5 ms;  "
        f"targets >= 99.7 %, mean <= 0.36 ms (wall): {'MET' if ok.mean() >= 0.997 and ms.mean() <= 0.36 else 'NOT met'}"
        f" (CPU: {'MET' if ok.mean() >= 0.997 and 1e3 * cpu.mean() <= 0.36 else 'NOT met'})"
    )


def raster_path(z: float, *, n_strokes: int = 6, per_stroke: int = 50, x=(0.35, 0.65), y=(-0.1, 0.1)) -> ToolPath:
    poses, stroke = [], []
    for s, yy in enumerate(np.linspace(*y, n_strokes)):
        xs = np.linspace(*x, per_stroke)
        forward = s % 2 == 0
        xs = xs if forward else xs[::-1]
        # tcp +x along travel, +z down (spray at the panel)
        rot = np.diag([1.0, -1.0, -1.0]) if forward else np.diag([-1.0, 1.0, -1.0])
        for xx in xs:
            t = np.eye(4)
            t[:3, :3] = rot
            t[:3, 3] = [xx, yy, z]
            poses.append(t)
            stroke.append(s)
    poses = np.array(poses)
    m = len(poses)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])
    return ToolPath(poses=poses, stroke=np.array(stroke), spray=np.ones(m, bool), arc_length=arc,
                    surface_point=np.full((m, 3), np.nan), surface_normal=np.full((m, 3), np.nan), standoff=0.15)


class _CpuTimed(CasadiIK):
    """CasadiIK that also records the CPU time of every waypoint (solve + independent check)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.cpu: dict[bytes, float] = {}

    def solve_pose(self, target, q_seed, *, axis_only=None):
        c0 = time.process_time()
        r = super().solve_pose(target, q_seed, axis_only=axis_only)
        key = np.asarray(target).tobytes()
        self.cpu[key] = self.cpu.get(key, 0.0) + time.process_time() - c0
        return r

    def check(self, q, target, *, axis_only=None):
        c0 = time.process_time()
        out = super().check(q, target, axis_only=axis_only)
        key = np.asarray(target).tobytes()
        self.cpu[key] = self.cpu.get(key, 0.0) + time.process_time() - c0
        return out


def bench_path(robot, jit: bool, mode: str) -> None:
    settings = IKSettings(mode=mode)
    world, sc = scene_world(robot, with_panel=True, settings=settings.collision)
    path = raster_path(sc.table.height + 0.15)
    ik = _CpuTimed(robot, settings=settings, world=world, jit=jit)
    ik.solve_pose(path.poses[0], robot.q_home)  # build / load the fast path outside the timing
    print(f"paint raster ({mode} mode): {len(path)} waypoints, {len(np.unique(path.stroke))} strokes, "
          f"z = {sc.table.height + 0.15:.2f} m, collision world: {world.n_pairs} pairs")
    runs = ("first run (builds the stroke NLPs)", "second run (NLPs cached)") if mode == "stroke" else ("run",)
    for run in runs:
        ik.stats = {k: 0 for k in ik.stats}
        ik.cpu = {}
        q0, p0 = ik.screen.n_queries, ik.screen.n_pair_queries
        t0, c0 = time.perf_counter(), time.process_time()
        jp = ik.solve(path)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        _report_path(robot, path, jp, ik, world, settings, wall, cpu, run,
                     ik.screen.n_queries - q0, ik.screen.n_pair_queries - p0)


def _report_path(robot, path, jp, ik, world, settings, wall, cpu, run, n_q, n_pq) -> None:
    ms = 1e3 * jp.solve_time[1:]  # waypoint 0 is the multi-start pick
    cpu_ms = 1e3 * np.array([ik.cpu.get(t.tobytes(), np.nan) for t in path.poses[1:]])
    # branch changes (compare-ik's definition) and joint jumps within strokes
    flips = count_flips(robot, jp.q, jp.reached, path.stroke)[2]
    for s in np.unique(path.stroke):
        idx = np.flatnonzero(path.stroke == s)
        steps = np.abs(np.diff(jp.q[idx], axis=0)).max(axis=1)
        flips += int(np.sum(steps > FLIP_STEP))
    n_coll = int(np.sum(jp.status == STATUS_COLLISION))
    print(f"  {run}: total wall {wall:.2f} s, CPU {cpu:.2f} s")
    print(f"    per waypoint [ms] (solve + independent check; waypoint 0 excluded): wall median {np.median(ms):.3f} "
          f"mean {ms.mean():.3f} p95 {np.percentile(ms, 95):.3f};  CPU median {np.nanmedian(cpu_ms):.3f} "
          f"mean {np.nanmean(cpu_ms):.3f} p95 {np.nanpercentile(cpu_ms, 95):.3f};  first waypoint "
          f"({settings.n_starts} starts) {1e3 * jp.solve_time[0]:.1f} ms wall")
    print(f"    stages: {ik.stats};  FCL: {n_q} queries, {n_pq} pair distances "
          f"(of {len(path) * world.n_pairs} without screening)")
    print(
        f"    status: { {str(s): int(np.sum(jp.status == s)) for s in np.unique(jp.status)} };  collisions {n_coll};  "
        f"min clearance (distance - required; a lower bound above 5 mm) {1e3 * np.nanmin(jp.min_clearance):.1f} mm;  "
        f"flips {flips}"
    )
    print(f"    position error max {1e3 * np.max(jp.position_error):.4f} mm;  axis error max "
          f"{np.max(jp.axis_error_deg):.4f} deg")
    for label, med in (("wall", np.median(ms)), ("CPU", np.nanmedian(cpu_ms))):
        met = (med <= 0.3 and n_coll == 0 and flips == 0 and np.max(jp.position_error) <= 1e-4
               and np.max(jp.axis_error_deg) <= 0.5)
        print(f"    targets (median <= 0.3 ms [{label}], 0 collisions, 0 flips, <= 0.1 mm, <= 0.5 deg): "
              f"{'MET' if met else 'NOT met'}")


def bench_problems(names: list[str], jit: bool) -> None:
    """Each problem's own path (scan -> plan -> IK, collisions on): time per waypoint, FCL work."""
    from paintopt.coverage import plan
    from paintopt.problem import PACKAGE_ROOT, load_problem
    from paintopt.scan import scan

    print("problem paths (scan -> plan -> casadi IK, collision world from the cloud):")
    for name in names:
        problem = load_problem(PACKAGE_ROOT / "problems" / f"{name}.yaml")
        robot = load_robot(problem.robot)
        cloud = scan(problem)
        path = plan(cloud, problem.coverage, problem.spray)
        world = CollisionWorld.from_problem(robot, problem, cloud)
        settings = problem.ik.model_copy(update={"allow_skip": True})
        ik = CasadiIK(robot, settings=settings, world=world, jit=jit)
        q0, p0 = ik.screen.n_queries, ik.screen.n_pair_queries
        jp = ik.solve(path)
        ms = 1e3 * jp.solve_time
        flips, _, inside, between = count_flips(robot, jp.q, jp.reached, path.stroke)
        n = len(path)
        print(f"  {name:17s} {n:4d} waypoints: median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms; "
              f"FCL {(ik.screen.n_queries - q0) / n:.2f} queries and {(ik.screen.n_pair_queries - p0) / n:.1f} "
              f"pair distances per waypoint (of {world.n_pairs}); ok {int(np.sum(jp.status == 'ok'))}/{n}; "
              f"collisions {int(np.sum(jp.status == STATUS_COLLISION))}; flips {inside} in strokes, {between} on "
              f"transitions; stages {ik.stats}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="random poses")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-jit", action="store_true", help="CasADi VM instead of compiled C")
    ap.add_argument("--skip-random", action="store_true")
    ap.add_argument("--skip-path", action="store_true")
    ap.add_argument("--problems", default="", help="comma list of problems/ names to time on their own paths")
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    robot = load_robot(RobotSpec())
    if not a.skip_random:
        bench_random(robot, a.n, a.seed, not a.no_jit)
    if not a.skip_path:
        for mode in ("waypoint", "stroke"):
            bench_path(robot, not a.no_jit, mode)
    if a.problems:
        bench_problems([x for x in a.problems.split(",") if x], not a.no_jit)


if __name__ == "__main__":
    main()

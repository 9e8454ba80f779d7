"""The whole pipeline in one place: Problem -> Cloud -> ToolPath -> JointPath -> Trajectory.

``run(problem)`` computes every stage and returns a :class:`SolveResult` (no files written);
``write_outputs(result, out_dir)`` writes the stages' files atomically (the plots and the
playback page are added by :func:`paintopt.app.solve.write_outputs`, which the CLI's ``solve``
calls). Each stage can be swapped from a notebook::

    problem = load_problem("problems/default.yaml")
    result = run(problem, solver="pinv")
    write_outputs(result, "out/pinv")
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt._arrays import true_runs
from paintopt.exceptions import ProblemError
from paintopt.problem import Problem, SpraySettings
from paintopt.types import STATUS_SKIPPED, Cloud, JointPath, Mesh, ToolPath, Trajectory, Validation

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.export.folder import OutputDir
    from paintopt.ik.feasibility import FeasibilityReport
    from paintopt.paint.metrics import PaintResult
    from paintopt.paint.stage import PaintSurface
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)

#: the main stage keys of ``SolveResult.timings_s``, in pipeline order, ``total`` last (the
#: columns of the benchmark tables)
TIMED_STAGES = ("scan", "normals", "path", "collision_world", "ik_setup", "ik", "timing", "validate", "paint", "total")

#: Called as ``progress(stage, done, total)``; ``total`` is 0 for a stage without steps.
ProgressFn = Callable[[str, int, int], None]


@dataclass(frozen=True)
class TimedPlan:
    """What :func:`run` has once the trajectory is timed: the final tool path and trajectory (the
    same objects as in the :class:`SolveResult`), before validation and the paint simulation."""

    problem: Problem
    robot: Robot
    cloud: Cloud
    tool_path: ToolPath
    trajectory: Trajectory


def _no_progress(stage: str, done: int, total: int) -> None:
    return None


@dataclass(frozen=True)
class SolveResult:
    """Everything one solve produced, in memory."""

    problem: Problem
    solver: str
    robot: Robot
    cloud: Cloud
    tool_path: ToolPath
    joint_path: JointPath
    feasibility: FeasibilityReport
    trajectory: Trajectory
    validation: Validation
    #: the simulated film; None with ``run(paint=False)``
    paint: PaintResult | None
    scene_meshes: dict[str, Mesh]
    timings_s: dict[str, float]
    report: dict[str, Any] = field(default_factory=dict)
    #: what ``run(tune=True)`` changed (see :func:`tune_paint_speed`); None without tuning
    tuning: dict[str, Any] | None = None
    #: what the film-in-the-loop speed profile changed (``spray.optimize: speed_profile``,
    #: :func:`paintopt.paint.optimize.optimize_speed_profile`); None when it did not run
    speed_profile: dict[str, Any] | None = None
    #: what the film-in-the-loop stroke spacing changed (``spray.optimize: spacing_and_speed``,
    #: :func:`paintopt.paint.spacing.optimize_spacing`); None when it did not run
    spacing: dict[str, Any] | None = None
    #: (M,) the paint speed per tool-path waypoint as a share of ``spray.paint_speed`` the
    #: trajectory was timed with; None = the paint speed everywhere
    speed_scale: np.ndarray | None = None
    #: spans of strokes sprayed off: where the limits cannot follow them at the paint speed
    #: (``limits.slow_strokes: leave_out``; skipped, ``"kind": "skipped"``), and stroke ends without
    #: a lead where the arm would crawl (``meta.ends_without_lead``; followed dry, ``"kind":
    #: "dry_end"``), each ``{"stroke", "first", "last", "waypoints", "whole_stroke", "reason", "kind"}``
    strokes_left_out: tuple[dict[str, Any], ...] = ()

    @property
    def ok(self) -> bool:
        return bool(self.validation.ok)


class _Clock:
    def __init__(self) -> None:
        self.timings: dict[str, float] = {}

    def time(self, name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0
        return out


def check_scene(problem: Problem, *, tolerance: float = 0.01) -> None:
    """Refuse a known part that does not rest on the table: floating, sunk in, or off its edge.

    Args:
        tolerance: [m] allowed gap between the part's lowest point and the table top.

    Raises:
        ProblemError: naming ``scene.part.pose`` and by how much the part is off.
    """
    table = problem.scene.table
    if problem.scene.part is None or not table.enabled:
        return
    from paintopt.scan import make_part

    lo, hi = make_part(problem.scene.part).bounds()
    where = problem.source or "<problem>"
    if abs(lo[2] - table.height) > tolerance:
        raise ProblemError(
            where, "scene.part.pose",
            f"the part is off the table: its lowest point is at z = {lo[2]:.3f} m, the table top at "
            f"{table.height:.3f} m (more than {tolerance * 1e3:.0f} mm apart)",
        )
    yaw = np.radians(table.yaw)
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])  # world -> table xy
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    local = (corners - np.asarray(table.center)) @ rot.T
    half = np.asarray(table.size) / 2
    if np.any(np.abs(local) > half + tolerance):
        raise ProblemError(
            where, "scene.part.pose",
            f"the part is off the table: its footprint x [{lo[0]:.3f}, {hi[0]:.3f}] y [{lo[1]:.3f}, {hi[1]:.3f}] m "
            f"reaches past the table's edge (centre {list(table.center)}, size {list(table.size)})",
        )


def check_tool_path(problem: Problem, tool_path: ToolPath, *, clearance: float = 0.0) -> None:
    """Refuse a tool path with the TCP under the surface the part rests on (table top where the
    TCP is over the table, else the ground): a pose no arm can take without going through it.

    Raises:
        CoverageError: naming the first such waypoint, its stroke and xyz.
    """
    from paintopt.collision.world import support_height
    from paintopt.exceptions import CoverageError

    sc = problem.scene
    if not (sc.table.enabled or sc.ground.enabled) or not len(tool_path):
        return
    p = tool_path.poses[:, :3, 3]
    support = support_height(problem, floor_z=-np.inf)(p[:, :2])
    bad = np.flatnonzero(p[:, 2] < support + clearance)
    if bad.size:
        i = int(bad[0])
        k = int(tool_path.stroke[i])
        where = f"stroke {k}" if k >= 0 else "a spray-off via point"
        under = "table top" if sc.table.enabled and support[i] == sc.table.height else "ground"
        raise CoverageError(
            f"coverage: {bad.size} waypoints put the TCP under the {under}; first: "
            f"waypoint {i} ({where}) at {np.round(p[i], 3).tolist()}, {1e3 * (support[i] - p[i, 2]):.0f} mm below "
            "it (a surface close to the table faces sideways or down: lower coverage.max_surface_tilt)"
        )


def check_start(problem: Problem, robot: Robot, world: CollisionWorld) -> None:
    """Refuse a robot whose start configuration (``robot.q_home``, where every motion begins and
    every IK is seeded) already touches the table, the ground or the part: a base placed inside
    the table, an upside-down base, a home pose through the part. Minutes of IK would end the same.

    Raises:
        ProblemError: naming ``robot.base_pose`` and the touching pairs.
    """
    if not problem.ik.collision.enabled:
        return
    d = world.distances(robot.q_home)
    bad = np.flatnonzero(d.distance <= 0.0)
    if not bad.size:
        return
    worst = bad[np.argsort(d.distance[bad])][:3]
    pairs = ", ".join(f"{d.pairs[i]} {1e3 * d.distance[i]:.0f} mm" for i in worst)
    pairs += " and more" if bad.size > 3 else ""
    if all(d.pairs[i].endswith(":part") for i in bad):
        raise ProblemError(problem.source or "<problem>", "scene.part.pose",
                           f"the part reaches into the arm at robot.q_home ({pairs}): move the part away from "
                           "the arm's home pose (or change robot.q_home)")
    raise ProblemError(problem.source or "<problem>", "robot.base_pose",
                       f"the arm at robot.q_home is in contact ({pairs}): place the base on the table top, "
                       "upright (or change robot.q_home)")


def preload() -> None:
    """Import the libraries the stages load lazily (Open3D ~1.5 s, parts of SciPy), so that
    ``timings_s`` measure compute, not imports."""
    import importlib

    from paintopt._lazy import import_open3d
    from paintopt.ik.registry import BUILTIN_SOLVERS

    import_open3d()  # without open3d.visualization (Dash, Plotly): the stages never draw with Open3D
    solvers = tuple(target.split(":")[0] for target in BUILTIN_SOLVERS.values())
    # paintopt.timing imports toppra without its matplotlib import
    for name in ("scipy.sparse.csgraph", "scipy.spatial", "scipy.special", "scipy.optimize", "casadi", "fcl",
                 "paintopt.collision", "paintopt.timing", "paintopt.validate", "paintopt.paint", *solvers):
        importlib.import_module(name)


def run(
    problem: Problem,
    *,
    solver: str | None = None,
    paint: bool = True,
    tune: bool = False,
    optimize: bool | None = None,
    progress: ProgressFn | None = None,
    rng: np.random.Generator | None = None,
    film_history: bool | None = None,
    on_timed: Callable[[TimedPlan], None] | None = None,
) -> SolveResult:
    """Scan -> normals -> path -> IK -> feasibility -> timing -> validation -> paint.

    Args:
        problem: a loaded problem.
        solver: IK solver name (``casadi`` | ``pinv``); default ``problem.ik.solver``.
        paint: run the paint simulation.
        tune: after the paint simulation, re-time the same joint path at the paint speed that
            gives ``spray.target_thickness_um`` (film ~ 1 / speed, verified by re-simulating),
            re-validate, and return that trajectory; the problem in the result carries the tuned
            speed and ``result.tuning`` says what changed. Needs ``paint``.
        optimize: after the paint simulation (and tuning), re-time the strokes with a
            paint-speed profile fitted to the simulated film (:mod:`paintopt.paint.optimize`),
            kept when it lowers the film's RMS deviation from the target with the validation
            passing; ``result.speed_profile`` says what changed. Default ``spray.optimize``.
        progress: ``progress(stage, done, total)`` callback for a progress display.
        rng: random generator for the simulated scan; default ``default_rng(problem.scan.seed)``.
        film_history: the paint simulation also records when the film built up (``result.paint.history``,
            what the playback page shows over time; ~20 % more paint time); default
            ``problem.outputs.playback`` (pass False when the page will not be written).
        on_timed: called with the :class:`TimedPlan` as soon as the trajectory is timed (before
            validation and paint; with the speed profile, once it has re-timed the strokes), e.g.
            to start drawing its plots; not with ``tune`` (the trajectory changes) nor for
            ``scene.part.pose: auto`` (several poses are tried).

    Raises:
        ScanError, CoverageError, NoSolutionFound, TimingError: a stage could not finish.

    A trajectory that fails the independent validation is returned with ``result.ok`` False
    and ``report["status"] == "failed_validation"``: written, never as a success.
    """
    from paintopt.collision import CollisionWorld
    from paintopt.ik import make_solver
    from paintopt.robot import load_robot
    from paintopt.scan import add_truth_metrics, scan, scene_meshes
    from paintopt.validate import trajectory_report, validate

    say = progress or _no_progress
    solver_name = solver or problem.ik.solver
    history = problem.outputs.playback if film_history is None else bool(film_history)
    clock = _Clock()
    preload()
    t_total = time.perf_counter()

    from paintopt.place import auto_pose_requested

    if auto_pose_requested(problem):  # scene.part.pose: auto: the placement advisor picks it before the scan
        return run_auto_pose(problem, solver=solver, paint=paint, tune=tune, optimize=optimize, progress=progress,
                             rng=rng, film_history=film_history)  # without on_timed: the first pose may not be kept
    check_scene(problem)
    robot = load_robot(problem.robot)
    say("scan", 0, 0)
    # truth metrics (the cloud against the known part) judge the scan, they do not plan: timed apart
    cloud = clock.time("scan", lambda: scan(problem, rng=rng, truth=False))
    normals_s = sum(s.time_s for s in cloud.report.stages if s.name.startswith("normal"))
    clock.timings["scan"] -= normals_s
    clock.timings["normals"] = normals_s

    # the collision world before the path: a raster per face checks its reach against it
    world = clock.time("collision_world", lambda: CollisionWorld.from_problem(robot, problem, cloud))
    solvers: list[Any] = []  # made once, after the first path is checked; the spacing stage re-plans with it

    def ik_solver() -> Any:
        if not solvers:
            check_start(problem, robot, world)
            # building the solver (pair-screen and fast-path functions, loading their compiled code) is timed apart
            solvers.append(clock.time("ik_setup", lambda: make_solver(solver_name, robot, problem.ik, world=world)))
        return solvers[0]

    planned = plan_and_time(problem, robot, cloud, world, ik_solver, clock=clock, progress=say)
    tool_path, joint_path, trajectory = planned.tool_path, planned.joint_path, planned.trajectory
    feasibility, tilt, transitions = planned.feasibility, planned.tilt, planned.transitions
    left_out, motion_log = planned.left_out, planned.motion_log
    optimizing = (problem.spray.optimize != "off" if optimize is None else bool(optimize)) and paint
    spacing_on = optimizing and problem.spray.optimize == "spacing_and_speed"
    if on_timed is not None and not tune and not optimizing:
        on_timed(TimedPlan(problem=problem, robot=robot, cloud=cloud, tool_path=tool_path, trajectory=trajectory))
    say("validate", 0, 0)
    validation = clock.time(
        "validate",
        lambda: validate(
            trajectory, robot, tool_path, problem.limits, problem.spray, world=world, reached=joint_path.reached
        ),
    )
    # "total" is scan to validated trajectory; scan truth metrics and paint are timed on their own
    clock.timings["total"] = time.perf_counter() - t_total
    cloud = clock.time("scan_truth", lambda: add_truth_metrics(cloud, problem))
    paint_result = None
    if paint:
        from paintopt.paint import paint_problem, paint_surface

        say("paint", 0, 0)
        def simulate_paint():
            surface = paint_surface(problem, cloud)
            return surface, paint_problem(problem, trajectory, robot, cloud=cloud, surface=surface, history=history)

        surface, paint_result = clock.time("paint", simulate_paint)
    tuning = None
    if tune and paint_result is not None:
        say("tune", 0, 0)
        simulated = paint_result
        tuned = clock.time(
            "tune", lambda: tune_paint_speed(problem, robot, tool_path, joint_path, world, cloud, simulated,
                                             surface=surface, history=history)
        )
        tuning = tuned.summary
        if tuned.trajectory is not None:
            problem, trajectory, validation = tuned.problem, tuned.trajectory, tuned.validation
            paint_result = tuned.paint
    spacing = None
    if spacing_on and paint_result is not None:
        say("spacing", 0, 0)
        first_paint = paint_result
        spaced = clock.time("spacing", lambda: _optimize_spacing(
            problem, robot, cloud, world, ik_solver, surface, tool_path, trajectory, first_paint, history))
        spacing = spaced.summary
        if spaced.replanned is not None:
            kept = spaced.replanned.planned
            tool_path, joint_path, trajectory = kept.tool_path, kept.joint_path, kept.trajectory
            feasibility, tilt, transitions = kept.feasibility, kept.tilt, kept.transitions
            left_out, motion_log = kept.left_out, kept.motion_log
            validation, paint_result = spaced.replanned.validation, spaced.replanned.paint
    speed_profile, speed_scale = None, None
    if optimizing and paint_result is not None:
        from paintopt.exceptions import PaintoptError
        from paintopt.paint.optimize import optimize_speed_profile

        say("optimize", 0, 0)
        start, start_paint = trajectory, paint_result
        try:
            opt = clock.time("optimize", lambda: optimize_speed_profile(
                problem, robot, tool_path, joint_path, world, surface, start, start_paint, history=history))
        except PaintoptError as exc:  # an optional improvement: the constant-speed solve stands
            log.warning("speed profile: not applied: %s", exc)
            speed_profile = {"status": "failed", "reason": str(exc)}
        else:
            speed_profile = opt.summary
            if opt.trajectory is not None and opt.validation is not None and opt.paint is not None:
                trajectory, validation, paint_result, speed_scale = opt.trajectory, opt.validation, opt.paint, \
                    opt.speed_scale
    if on_timed is not None and not tune and optimizing:
        # the speed profile re-times the strokes: the plots start from the trajectory it kept
        on_timed(TimedPlan(problem=problem, robot=robot, cloud=cloud, tool_path=tool_path, trajectory=trajectory))
    clock.timings["total_with_paint"] = time.perf_counter() - t_total
    meshes = scene_meshes(problem)

    result = SolveResult(
        strokes_left_out=tuple(left_out),
        problem=problem,
        solver=solver_name,
        robot=robot,
        cloud=cloud,
        tool_path=tool_path,
        joint_path=joint_path,
        feasibility=feasibility,
        trajectory=trajectory,
        validation=validation,
        paint=paint_result,
        scene_meshes=meshes,
        timings_s=dict(clock.timings),
        tuning=tuning,
        speed_profile=speed_profile,
        speed_scale=speed_scale,
        spacing=spacing,
    )
    full = build_report(result, trajectory_report(trajectory, validation))
    full["transitions"] = {**transitions.as_dict(), "later_rounds": list(motion_log)}
    full["tilt"] = tilt.as_dict()
    result = SolveResult(**{**result.__dict__, "report": full})
    if not validation.ok:
        log.error("trajectory failed validation: %s", "; ".join(validation.failures))
    return result


@dataclass(frozen=True)
class PlannedPath:
    """What :func:`plan_and_time` made: the path through the IK and the timing, before validation.

    Attributes:
        tool_path, joint_path, trajectory: as timed (left-out spans' spray off, their waypoints skipped).
        feasibility: the IK's feasibility report;  tilt, transitions: the tilt and transition stages' reports.
        left_out: one record per span the timing left out;  motion_log: later rounds of motion planning.
    """

    tool_path: ToolPath
    joint_path: JointPath
    trajectory: Trajectory
    feasibility: FeasibilityReport
    tilt: Any
    transitions: Any
    left_out: tuple[dict[str, Any], ...]
    motion_log: tuple[dict[str, Any], ...]


def plan_and_time(
    problem: Problem,
    robot: Robot,
    cloud: Cloud,
    world: CollisionWorld,
    ik: Callable[[], Any],
    *,
    clock: _Clock | None = None,
    progress: ProgressFn | None = None,
    line_shifts: Sequence[float] | None = None,
) -> PlannedPath:
    """Path -> IK -> tilt -> transitions -> feasibility -> timing, as :func:`run` does them.

    Args:
        world: the collision world (the path's per-face reach, the transitions when collisions are checked).
        ik: returns the IK solver (:func:`paintopt.ik.make_solver`), called once the path is checked.
        clock: times each stage (the solve's ``timings_s``); None: not timed.
        line_shifts: the top raster's line shifts [m] (:func:`paintopt.coverage.planner.plan`; the
            film-in-the-loop spacing re-plans with them).

    Raises:
        CoverageError, NoSolutionFound, TimingError: a stage could not finish.
    """
    from paintopt.coverage import plan_for_problem
    from paintopt.ik.feasibility import check_feasibility
    from paintopt.ik.tilt import tilt_failed_waypoints
    from paintopt.ik.transitions import plan_transitions, spray_off_around_skipped

    say = progress or _no_progress
    clock = clock if clock is not None else _Clock()
    say("path", 0, 0)
    tool_path = clock.time("path", lambda: plan_for_problem(cloud, problem, robot=robot, world=world,
                                                           line_shifts=line_shifts))
    check_tool_path(problem, tool_path)

    say("ik", 0, len(tool_path))
    solver = ik()
    joint_path = clock.time("ik", lambda: solver.solve(tool_path, robot.q_home))
    say("ik", len(tool_path), len(tool_path))
    tool_path, joint_path, tilt = clock.time(
        "tilt", lambda: tilt_failed_waypoints(solver, tool_path, joint_path, max_tilt_deg=problem.ik.max_tilt_deg,
                                              standoff_band=problem.ik.standoff_band)
    )
    say("transitions", 0, 0)
    motion_world = world if problem.ik.collision.enabled else None
    tool_path, joint_path, transitions = clock.time(
        "transitions", lambda: plan_transitions(tool_path, joint_path, robot, motion_world)
    )
    feasibility = check_feasibility(tool_path, joint_path, allow_skip=problem.ik.allow_skip)
    tool_path, _ = spray_off_around_skipped(tool_path, joint_path)

    say("timing", 0, 0)
    motion_log: list[dict[str, Any]] = []
    tool_path, joint_path, trajectory, left_out = clock.time(
        "timing", lambda: time_leaving_out_slow_strokes(problem, robot, tool_path, joint_path, motion_world,
                                                        motion_log=motion_log)
    )
    return PlannedPath(tool_path=tool_path, joint_path=joint_path, trajectory=trajectory, feasibility=feasibility,
                       tilt=tilt, transitions=transitions, left_out=tuple(left_out), motion_log=tuple(motion_log))


def _optimize_spacing(problem: Problem, robot: Robot, cloud: Cloud, world: CollisionWorld, ik: Callable[[], Any],
                      surface: PaintSurface, tool_path: ToolPath, trajectory: Trajectory, paint_result: PaintResult,
                      history: bool) -> Any:
    """:func:`paintopt.paint.spacing.optimize_spacing` with the solve's own stages as its re-plan;
    a stage error leaves the solve as it was (an optional improvement)."""
    from paintopt.exceptions import PaintoptError
    from paintopt.paint import paint_problem
    from paintopt.paint.spacing import Replanned, SpacingResult, optimize_spacing
    from paintopt.validate import validate

    def replan(shifts: np.ndarray) -> Replanned:
        planned = plan_and_time(problem, robot, cloud, world, ik, line_shifts=[float(v) for v in shifts])
        val = validate(planned.trajectory, robot, planned.tool_path, problem.limits, problem.spray, world=world,
                       reached=planned.joint_path.reached)
        res = paint_problem(problem, planned.trajectory, robot, surface=surface, history=history)
        return Replanned(tool_path=planned.tool_path, trajectory=planned.trajectory, validation=val, paint=res,
                         planned=planned)

    try:
        return optimize_spacing(problem, robot, surface, tool_path, trajectory, paint_result, replan)
    except PaintoptError as exc:
        log.warning("spacing: not applied: %s", exc)
        return SpacingResult("failed", {"status": "failed", "reason": str(exc)})


#: ``scene.part.pose: auto``: the advisor's best poses solved in turn until one plans
AUTO_POSE_TRIES = 3


def run_auto_pose(problem: Problem, **kwargs: Any) -> SolveResult:
    """:func:`run` for ``scene.part.pose: auto``: the placement advisor's best poses in turn (at most
    :data:`AUTO_POSE_TRIES`), until one plans through and validates (a stage may still refuse a pose
    the closed form accepts, e.g. no collision-free spray-off route); if none validates, the first
    that planned through is returned (failed validation). ``report.json`` ``placement`` says which
    was chosen, what it predicted and what the ones tried before it ended with."""
    from paintopt.exceptions import PaintoptError
    from paintopt.place import placement_entry, resolve_auto_pose

    t0 = time.perf_counter()
    candidates, found = resolve_auto_pose(problem, top=AUTO_POSE_TRIES)
    place_s = time.perf_counter() - t0
    tried: list[dict[str, Any]] = []
    invalid: tuple[SolveResult, Any, dict[str, Any]] | None = None  # the first that failed validation
    for k, (placed, best) in enumerate(candidates):
        try:
            result = run(placed, **kwargs)
        except PaintoptError as exc:
            if isinstance(exc, ProblemError):
                raise
            if k + 1 == len(candidates) and invalid is None:
                log.error("scene.part.pose: auto: none of the advisor's %d best poses plans through; the last one's "
                          "error follows (paintopt place lists them; give one as scene.part.pose)", len(candidates))
                raise
            log.warning("placement %d of %d failed to plan (%s)", k + 1, len(candidates), exc)
            tried.append({**best.to_dict(), "error": str(exc)})
            continue
        if result.ok:
            log.info("scene.part.pose: auto: placed at (%.3f, %.3f) m, yaw %.1f deg (pose %d of the advisor's best; "
                     "predicted coverage %.1f %%, painted %s)", best.x, best.y, best.yaw, k + 1,
                     100 * best.predicted_coverage,
                     "-" if result.paint is None else f"{100 * result.paint.coverage:.1f} %")
            return _with_placement(result, {**placement_entry(found, best), "tried_before": tried}, place_s)
        log.warning("placement %d of %d failed validation", k + 1, len(candidates))
        entry = {**best.to_dict(), "error": "failed validation: " + "; ".join(result.validation.failures)}
        tried.append(entry)
        invalid = invalid or (result, best, entry)
    # none valid: the first that planned through, as a failed validation
    assert invalid is not None  # the loop returns or raises otherwise
    others = [t for t in tried if t is not invalid[2]]
    return _with_placement(invalid[0], {**placement_entry(found, invalid[1]), "tried_before": others}, place_s)


def _with_placement(result: SolveResult, placement: dict[str, Any], place_s: float) -> SolveResult:
    timings = {**result.timings_s, "place": place_s}
    timings["total"] += place_s
    report = {**result.report, "placement": placement, "timings_s": {k: round(v, 6) for k, v in timings.items()}}
    return SolveResult(**{**result.__dict__, "report": report, "timings_s": timings})


#: rounds of leaving slow strokes out before the timing stage gives up
MAX_LEAVE_OUT_ROUNDS = 8
#: rounds of tightening timed spray-off moves that bow into the clearance
MAX_TIGHTEN_ROUNDS = 3
#: rounds of passing stroke ends without a lead dry where the arm crawls
MAX_DRY_ROUNDS = 2
#: rounds of leaving out stroke spans whose timed motion dips into the clearance or strays off the stroke
MAX_DIP_ROUNDS = 3


def time_leaving_out_slow_strokes(
    problem: Problem, robot: Robot, tool_path: ToolPath, joint_path: JointPath, world: CollisionWorld | None = None,
    motion_log: list[dict[str, Any]] | None = None,
) -> tuple[ToolPath, JointPath, Trajectory, list[dict[str, Any]]]:
    """TOPP-RA; where the strokes cannot hold the paint speed (at the lowest flow, with
    ``spray.flow: track_speed``) and ``limits.slow_strokes`` is ``leave_out``, the spans of
    strokes around the binding waypoints are left out: their waypoints are skipped (the arm does
    not follow what it does not paint), the stroke goes on after the gap, the moves around the gap
    are checked and re-planned (:func:`paintopt.ik.transitions.plan_transitions`) and the path is
    timed again. A piece of a stroke shorter than :data:`MIN_PIECE` waypoints is left out with
    the span next to it.

    Returns:
        the tool path and joint path as timed (spray flags of left-out spans off, their
        waypoints skipped), the trajectory, and one record per left-out span (its stroke, first
        and last waypoint, waypoint count, whether it was the whole stroke, and why).

    ``motion_log``, when given, receives one record per later round of motion planning: the
    transitions re-planned after a leave-out round, and the timed spray-off moves tightened.

    Raises:
        TimingError: ``slow_strokes: fail``, a limit that is not on the strokes (the spray-off
            motion around them), or no stroke left to paint.
    """
    from paintopt.exceptions import TimingError
    from paintopt.ik.transitions import (
        off_path_strokes,
        plan_transitions,
        spray_off_around_skipped,
        stroke_dips,
        tighten_spray_off_moves,
    )
    from paintopt.timing import time_parameterize
    from paintopt.validate.checks import densify

    rounds = 0  # of leaving spans out; the spans themselves are read off the final path
    tightened = 0
    dip_rounds = 0

    def leave_out(waypoints: list[int], reason: str) -> tuple[ToolPath, JointPath]:
        """The spans of strokes around ``waypoints`` left out (spray off, skipped, the moves around
        them re-planned); TimingError if no sprayed waypoint is left."""
        status = np.asarray(joint_path.status).astype("U16")  # wide enough for every status
        cut = _slow_spans(tool_path, status, waypoints)
        spray = np.asarray(tool_path.spray, dtype=bool).copy()
        reasons = list(joint_path.reasons or [""] * len(joint_path))
        spray[cut] = False
        status[cut] = STATUS_SKIPPED
        for w in np.flatnonzero(cut).tolist():
            reasons[w] = f"{_LEFT_OUT}{int(tool_path.stroke[w])}: {reason}"
        if not spray.any():
            raise TimingError(f"every stroke left out: {reason}")
        log.warning("timing: %d waypoints of strokes %s left out (spray off, not followed): %s", int(cut.sum()),
                    sorted({int(tool_path.stroke[w]) for w in np.flatnonzero(cut)}), reason)
        tp, jp, rep = plan_transitions(replace(tool_path, spray=spray),
                                       replace(joint_path, status=status, reasons=tuple(reasons)), robot, world)
        if motion_log is not None:
            motion_log.append({"after": "leaving out spans", "checked": rep.checked,
                               "replanned": len(rep.replanned), "vias": sum(r["vias"] for r in rep.replanned)})
        tp, _ = spray_off_around_skipped(tp, jp)
        return tp, jp

    dried: list[dict[str, Any]] = []  # stroke ends without a lead passed dry
    dry_rounds = 0
    for _ in range(MAX_LEAVE_OUT_ROUNDS + MAX_TIGHTEN_ROUNDS + MAX_DRY_ROUNDS + MAX_DIP_ROUNDS):
        try:
            trajectory = time_parameterize(joint_path, tool_path, robot, problem.limits, problem.spray)
            if tightened < MAX_TIGHTEN_ROUNDS:
                tool_path, joint_path, n = tighten_spray_off_moves(tool_path, joint_path, trajectory, robot, world)
                if n:
                    tightened += 1
                    if motion_log is not None:
                        motion_log.append({"after": "timing", "tightened_moves": n})
                    continue
            if dip_rounds < MAX_DIP_ROUNDS:
                # the IK's blind spot: between the waypoints it accepted, the arm too near or off the stroke
                dense = densify(trajectory, robot)
                dips, why = stroke_dips(tool_path, joint_path, trajectory, robot, world, dense=dense)
                if not dips:
                    dips, why = off_path_strokes(tool_path, joint_path, trajectory, robot, dense=dense,
                                                 max_position_error=problem.limits.max_position_error,
                                                 max_axis_error_deg=problem.limits.max_axis_error_deg)
                if dips:
                    dip_rounds += 1
                    tool_path, joint_path = leave_out(dips, why)
                    continue
            crawl = crawling_ends(problem, robot, tool_path, trajectory, dried)
            if crawl and dry_rounds < MAX_DRY_ROUNDS:
                # an end without a lead where the arm would crawl while spraying: passed dry, timed again
                dry_rounds += 1
                dried.extend(crawl)
                log.warning("timing: %d stroke ends without a lead passed with the spray off (the arm slows to %.3g "
                            "m/s there, below %.3g m/s): strokes %s", len(crawl),
                            min(c["min_speed_m_s"] for c in crawl), crawl[0]["floor_m_s"],
                            sorted({int(c["stroke"]) for c in crawl}))
                tool_path = pass_dry(tool_path, crawl)
                continue
            return tool_path, joint_path, trajectory, _left_out_spans(tool_path, joint_path) + \
                _dry_spans(tool_path, dried)
        except TimingError as exc:
            if problem.limits.slow_strokes != "leave_out" or not exc.slow_waypoints:
                raise
            reason = f"cannot be held at {problem.spray.paint_speed:g} m/s: {str(exc).split(': ', 1)[-1]}"
            if not _slow_spans(tool_path, np.asarray(joint_path.status), exc.slow_waypoints).any():
                raise
            rounds += 1
            try:
                tool_path, joint_path = leave_out(exc.slow_waypoints, reason)
            except TimingError as none_left:
                raise TimingError(f"no stroke can be painted at spray.paint_speed {problem.spray.paint_speed:g} m/s "
                                  f"(all left out in {rounds} rounds): {exc}", result=exc.result) from none_left
    raise TimingError(f"timing: still infeasible after {rounds} rounds of leaving out spans of strokes")


_LEFT_OUT = "left out of stroke "


def _left_out_spans(tool_path: ToolPath, joint_path: JointPath) -> list[dict[str, Any]]:
    """One record per run of waypoints the timing left out (their reason says so), in the final
    path's indices: stroke, first, last, waypoints, whether it is the whole stroke, and why."""
    reasons = list(joint_path.reasons or [""] * len(joint_path))
    mark = np.array([r.startswith(_LEFT_OUT) for r in reasons], dtype=bool)
    stroke = np.asarray(tool_path.stroke)
    out = []
    for k in sorted({int(stroke[w]) for w in np.flatnonzero(mark)}):
        mine = stroke == k
        whole = bool(np.all(mark[mine] | (np.asarray(joint_path.status)[mine] == STATUS_SKIPPED)))
        # runs over the stroke's own waypoints (vias inserted between them do not split a span)
        idx = np.flatnonzero(mine)
        for a, b in true_runs(mark[idx]):
            first, last = int(idx[a]), int(idx[b - 1])
            out.append({"stroke": k, "first": first, "last": last, "waypoints": int(b - a), "whole_stroke": whole,
                        "reason": reasons[first].split(": ", 1)[-1], "kind": "skipped"})
    return out


#: a sprayed sample at a stroke end without a lead slower than this share of the lowest speed the
#: flow follows (spray.min_flow x the paint speed; the paint speed at constant flow) crawls
CRAWL_MARGIN = 0.98


def _end_span(tool_path: ToolPath, end: dict[str, Any]) -> np.ndarray:
    """The stroke's own waypoints of an end without a lead (``info.ends_without_lead``)."""
    idx = np.flatnonzero(np.asarray(tool_path.stroke) == int(end["stroke"]))
    n = min(int(end["samples"]), len(idx))
    return idx[:n] if end["end"] == "start" else idx[len(idx) - n:]


def crawling_ends(problem: Problem, robot: Robot, tool_path: ToolPath, trajectory: Trajectory,
                  done: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ends without a lead (``tool_path.info.ends_without_lead``, not in ``done``) over whose
    motions (from the wet waypoint next to them on) a sprayed sample of ``trajectory`` moves slower
    than :data:`CRAWL_MARGIN` x the lowest speed the flow follows (``spray.min_flow`` x the paint
    speed with ``spray.flow: track_speed``, the paint speed at constant flow), measured at
    ``limits.speed_reference`` from the forward kinematics of the samples; each with its slowest
    speed [m/s] there (``min_speed_m_s``)."""
    info = tool_path.info
    if info is None or not info.ends_without_lead:
        return []
    spray = problem.spray
    floor = spray.paint_speed * (spray.min_flow if spray.flow == "track_speed" else 1.0)
    T = robot.fk_batch(trajectory.q)
    offset = float(tool_path.standoff) if problem.limits.speed_reference == "surface" else 0.0
    ref = T[:, :3, 3] + offset * T[:, :3, 2]
    v = np.linalg.norm(np.diff(ref, axis=0), axis=1) / trajectory.dt  # over [t_k, t_k+1)
    on = np.asarray(trajectory.spray, bool)[:-1]
    t = np.asarray(trajectory.t)[:-1]
    wt = np.asarray(trajectory.waypoint_time)
    stroke = np.asarray(tool_path.stroke)
    seen = {(int(d["stroke"]), d["end"]) for d in done}
    out = []
    for e in info.ends_without_lead:
        if (int(e["stroke"]), e["end"]) in seen:
            continue
        span = _end_span(tool_path, e)
        idx = np.flatnonzero(stroke == int(e["stroke"]))
        if not len(span) or len(span) >= len(idx):
            continue
        # the motions over the end's waypoints and the one joining them to the rest of the stroke
        pos = int(np.searchsorted(idx, span[0]))
        span = idx[max(pos - 1, 0): pos + len(span)] if e["end"] == "end" else idx[: len(span) + 1]
        times = wt[span][np.isfinite(wt[span])]
        if len(times) < 2:
            continue
        sel = on & (t >= times.min() - 1e-9) & (t < times.max() - 1e-9)
        if sel.any() and float(v[sel].min()) < CRAWL_MARGIN * floor:
            out.append({**e, "min_speed_m_s": round(float(v[sel].min()), 5), "floor_m_s": round(floor, 5)})
    return out


def pass_dry(tool_path: ToolPath, ends: list[dict[str, Any]]) -> ToolPath:
    """``tool_path`` with the spray off over the motions into the waypoints of each end in ``ends``
    (at a start, into the first wet waypoint too): the arm follows them, speeding up or braking,
    without painting."""
    spray = np.asarray(tool_path.spray, bool).copy()
    stroke = np.asarray(tool_path.stroke)
    for e in ends:
        span = _end_span(tool_path, e)
        if not len(span):
            continue
        if e["end"] == "start":
            idx = np.flatnonzero(stroke == int(e["stroke"]))
            spray[idx[1: len(span) + 1]] = False
        else:
            spray[span] = False
    return replace(tool_path, spray=spray)


def _dry_spans(tool_path: ToolPath, ends: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per end passed dry, as :func:`_left_out_spans` writes them (final indices)."""
    out = []
    stroke = np.asarray(tool_path.stroke)
    spray = np.asarray(tool_path.spray, bool)
    for e in ends:
        span = _end_span(tool_path, e)
        if not len(span):
            continue
        k = int(e["stroke"])
        out.append({"stroke": k, "first": int(span[0]), "last": int(span[-1]), "waypoints": int(len(span)),
                    "whole_stroke": not bool(spray[stroke == k].any()),
                    "reason": f"no lead at its {e['end']} (cut on the part, none the arm reaches past the cut): "
                              f"the arm slows to {e['min_speed_m_s']:.3g} m/s there, below the "
                              f"{e['floor_m_s']:.3g} m/s the flow follows down to; passed with the spray off",
                    "kind": "dry_end"})
    return out


#: waypoints on either side of a waypoint the timing cannot hold that are left out with it
CUT_MARGIN = 2
#: a piece of a stroke with fewer usable waypoints than this is left out too
MIN_PIECE = 4


def _slow_spans(tool_path: ToolPath, status: np.ndarray, slow: list[int]) -> np.ndarray:
    """(M,) waypoints to leave out: every usable stroke waypoint within :data:`CUT_MARGIN`
    usable waypoints of its stroke from a slow one, and the pieces of those strokes then too
    short to paint (fewer than :data:`MIN_PIECE` usable waypoints)."""
    cut = np.zeros(len(tool_path), dtype=bool)
    stroke = np.asarray(tool_path.stroke)
    slow_set = {int(w) for w in slow if stroke[w] >= 0}
    for k in sorted({int(stroke[w]) for w in slow_set}):
        mine = np.flatnonzero((stroke == k) & (status != STATUS_SKIPPED))
        hit = np.isin(mine, list(slow_set))
        near = np.zeros(len(mine), dtype=bool)
        for j in np.flatnonzero(hit):
            near[max(j - CUT_MARGIN, 0): j + CUT_MARGIN + 1] = True
        for a, b in true_runs(~near):
            if b - a < MIN_PIECE:
                near[a:b] = True
        cut[mine[near]] = True
    return cut


def build_report(result: SolveResult, timing_part: dict[str, Any]) -> dict[str, Any]:
    """The ``report.json`` mapping."""
    jp, tp = result.joint_path, result.tool_path
    reached = jp.reached
    spray_on = tp.spray.astype(bool)
    partial = partial_reason(result)
    rep: dict[str, Any] = {
        "status": "failed_validation" if not result.validation.ok else "partial" if partial else "ok",
        "problem": result.problem.name,
        "problem_file": str(result.problem.source) if result.problem.source else None,
        "solver": result.solver,
        "waypoints": int(len(tp)),
        "spray_waypoints": int(spray_on.sum()),
        "strokes": int(tp.stroke.max() + 1) if len(tp) and tp.stroke.max() >= 0 else 0,
        "reached": int(reached.sum()),
        "spray_reached": int((reached & spray_on).sum()),
        "skipped": int((jp.status == STATUS_SKIPPED).sum()),
        "ik_max_position_error_mm": float(np.nanmax(jp.position_error[reached]) * 1e3) if reached.any() else None,
        "ik_max_axis_error_deg": float(np.nanmax(jp.axis_error_deg[reached])) if reached.any() else None,
        "ik_median_time_ms": float(np.median(jp.solve_time) * 1e3) if len(jp) else None,
        **timing_part,
        "scan": result.cloud.report.to_dict(),
        "feasibility": result.feasibility.to_dict(),
        "validation": result.validation.to_dict(),
        "timings_s": {k: round(v, 6) for k, v in result.timings_s.items()},
    }
    if partial:
        rep["partial"] = partial
    if result.strokes_left_out:
        rep["strokes_left_out"] = list(result.strokes_left_out)
    if result.trajectory.slowed:
        rep["slowed_strokes"] = list(result.trajectory.slowed)
    if result.paint is not None:
        rep["paint"] = result.paint.to_report_dict()
    rep["paint_use"] = paint_use(result.trajectory, result.problem.spray, result.paint)
    if result.tuning is not None:
        rep["tuning"] = result.tuning
    if result.spacing is not None:
        rep["spacing"] = result.spacing
    if result.speed_profile is not None:
        rep["speed_profile"] = result.speed_profile
    return rep


def paint_use(trajectory: Trajectory, spray: SpraySettings, paint: PaintResult | None = None) -> dict[str, Any]:
    """Paint used and cycle time from the timed trajectory: the valve-open time, the
    full-flow-equivalent spray time (the flow integrated over it), liquid paint and solids used at
    ``spray.flow_ml_min`` and ``spray.solids``, and with a paint simulation the film volume on the
    part and the transfer efficiency (deposited / emitted by the spray model)."""
    t = np.asarray(trajectory.t, dtype=float)
    dt = np.diff(t)
    on = np.asarray(trajectory.spray, dtype=bool)[:-1]
    flow = trajectory.flow_fraction[:-1]
    full = float(np.sum(flow * dt))
    flow_ml_min = spray.flow_ml_min
    if flow_ml_min is None:  # the film model's own flux: 1 um m^2 = 1 ml of film
        from paintopt.paint.models import make_model

        flow_ml_min = make_model(spray).total_flux() * 60.0 / spray.solids
    used = flow_ml_min / 60.0 * full
    out: dict[str, Any] = {
        "cycle_time_s": float(trajectory.duration), "valve_open_s": float(np.sum(dt[on])),
        "full_flow_equivalent_s": full, "paint_used_ml": used, "solids_used_ml": used * spray.solids,
        "flow_ml_min": float(flow_ml_min), "flow_from": "spray.flow_ml_min" if spray.flow_ml_min else "film model",
        "solids": float(spray.solids),
    }
    if paint is not None:
        # 1 um m^2 of film = 1 cm^3 = 1 ml
        out.update(film_on_part_ml=float(paint.deposited_volume), film_sprayed_ml=float(paint.emitted_volume),
                   transfer_efficiency=paint.transfer_efficiency)
    return out


def partial_reason(result: SolveResult) -> dict[str, Any] | None:
    """Why the result paints less than it should, or None: the faceable surface painted below
    ``coverage.min_coverage`` (with the largest unpainted regions), or, without a paint
    simulation, spray waypoints left out by the IK (``ik.allow_skip``)."""
    tp = result.tool_path
    # the feasibility report saw the spray flags before the spray was switched off around skips
    left_out = len(result.feasibility.spray_problems)
    minimum = result.problem.coverage.min_coverage
    paint = result.paint
    spans = result.strokes_left_out
    strokes = sorted({s["stroke"] for s in spans})
    slow = ""
    if spans:
        whole = sorted({s["stroke"] for s in spans if s.get("whole_stroke", True)})
        parts = [f"{'stroke' if len(whole) == 1 else 'strokes'} {', '.join(map(str, whole))} left out"] if whole else []
        cut = [s for s in spans if not s.get("whole_stroke", True)]
        if cut:
            parts.append(f"{sum(s['waypoints'] for s in cut)} waypoints in {len(cut)} spans of "
                         f"{'stroke' if len({s['stroke'] for s in cut}) == 1 else 'strokes'} "
                         f"{', '.join(map(str, sorted({s['stroke'] for s in cut})))} left out")
        slow = f"; {' and '.join(parts)}: {spans[0]['reason']}"
    if paint is not None:
        if paint.coverage >= minimum:
            return None
        seen = scanned_points(result)
        regions = [r.to_dict() for r in paint.uncovered[:5]]
        for r, reg in zip(regions, paint.uncovered[:5], strict=False):
            a = paint.area[reg.members]
            r["not_in_scan_share"] = round(float(a[~seen[reg.members]].sum() / max(a.sum(), 1e-30)), 4)
        where = "; ".join(
            f"{1e4 * r['area_m2']:.0f} cm² at {[round(v, 3) for v in r['centroid']]}"
            + (" (not in the scan)" if r["not_in_scan_share"] > 0.5 else "") for r in regions[:3]
        )
        unseen = float(paint.area[paint.unpainted & ~seen].sum())
        why = (f"{100 * paint.coverage:.1f} % of the faceable surface painted (below coverage.min_coverage "
               f"{100 * minimum:.0f} %): {1e4 * paint.uncovered_area:.0f} cm² unpainted")
        if unseen >= 0.5e-4:
            why += f", {1e4 * unseen:.0f} cm² of it not in the scan (no path is laid where the scan saw nothing)"
        why += f"; largest: {where}"
        if left_out:
            why += f"; {left_out} spray waypoints were left out by the IK"
        why += slow
        return {"reason": why, "coverage": paint.coverage, "min_coverage": minimum,
                "unpainted_area_m2": paint.uncovered_area, "not_in_scan_area_m2": unseen, "regions": regions,
                "spray_waypoints_left_out": left_out,
                "strokes_left_out": strokes}
    if left_out or strokes:
        why = (f"{left_out} of {int(tp.spray.sum())} spray waypoints were left out by the IK" if left_out
               else f"parts of {len(strokes)} strokes were left out")
        return {"reason": why + " (no paint simulation to say how much surface that costs)" + slow,
                "spray_waypoints_left_out": left_out, "strokes_left_out": strokes}
    return None


def scanned_points(result: SolveResult) -> np.ndarray:
    """(N,) which of the paint simulation's surface points the scan saw (a final cloud point near,
    as the scan report's ``visible_coverage`` counts it); on a surface rebuilt from the cloud itself,
    all but what the rebuild bridged."""
    from paintopt.scan.report import in_scan

    paint, problem = result.paint, result.problem
    assert paint is not None
    scan = problem.scan
    return in_scan(paint.points, result.cloud.points, sensor_origin=result.cloud.sensor_origin,
                   resolution_deg=max(problem.scene.sensor.resolution_deg), voxel_size=scan.voxel_size)


@dataclass(frozen=True)
class SpeedTuned:
    """Outcome of :func:`tune_paint_speed`: the re-timed, re-validated solve, or only the reason.

    ``summary`` is the ``report.json`` ``tuning`` mapping; its ``status`` is ``tuned``,
    ``unchanged`` (already on target), ``limited`` (the target needs a speed above what the limits
    hold: the fastest they hold is used, ``speed_limit``) or ``infeasible`` (nothing faster is
    possible). ``trajectory`` (and ``validation``, ``paint``) is None when the speed is unchanged.
    """

    summary: dict[str, Any]
    problem: Problem
    trajectory: Trajectory | None = None
    validation: Validation | None = None
    paint: PaintResult | None = None


def tune_paint_speed(
    problem: Problem,
    robot: Robot,
    tool_path: ToolPath,
    joint_path: JointPath,
    world: CollisionWorld,
    cloud: Cloud,
    paint_result: PaintResult,
    *,
    surface: PaintSurface | None = None,
    tolerance: float = 0.01,
    history: bool = False,
) -> SpeedTuned:
    """Re-time ``joint_path`` at the paint speed whose film mean meets ``spray.target_thickness_um``.

    The path and the IK do not depend on the speed, so only timing, paint simulation and
    validation are repeated. A speed the limits cannot hold (TimingError) caps the tuning at the
    fastest speed the timing stage reports feasible. ``surface``: the paint surface
    ``paint_result`` was simulated on (:func:`paintopt.paint.paint_surface`; sampled when None).
    ``history``: the re-simulations record the film history (any of them may be the result; for
    the playback page).
    """
    from paintopt.exceptions import TimingError
    from paintopt.paint import paint_problem, paint_surface
    from paintopt.paint.tuning import tune_speed
    from paintopt.timing import time_parameterize
    from paintopt.validate import validate

    surface = surface if surface is not None else paint_surface(problem, cloud)
    timed: dict[float, Trajectory] = {}

    def simulate_at(spray):
        tr = time_parameterize(joint_path, tool_path, robot, problem.limits, spray)
        timed[spray.paint_speed] = tr
        return paint_problem(problem.model_copy(update={"spray": spray}), tr, robot, cloud=cloud, surface=surface,
                             history=history)

    base = {"target_thickness_um": problem.spray.target_thickness_um, "old_speed": problem.spray.paint_speed,
            "old_mean_thickness_um": paint_result.mean_thickness_um}
    limit = None
    try:
        t = tune_speed(problem.spray, simulate_at, result=paint_result, tolerance=tolerance)
    except TimingError as exc:
        # too fast for the limits: the fastest speed they hold, when the timing stage names it
        limit = exc.result if isinstance(exc.result, float) else None
        if limit is None or limit <= problem.spray.paint_speed:
            log.warning("tune: the target film needs a paint speed the limits cannot hold: %s", exc)
            return SpeedTuned({**base, "status": "infeasible", "reason": str(exc)}, problem)
        try:
            t = tune_speed(problem.spray, simulate_at, result=paint_result, tolerance=tolerance,
                           speed_bounds=(1e-3, 0.995 * limit))
        except TimingError as exc2:
            log.warning("tune: %s", exc2)
            return SpeedTuned({**base, "status": "infeasible", "reason": str(exc2)}, problem)
    status = "tuned" if t.iterations else "unchanged"
    if limit is not None and abs(t.error) > tolerance:
        status = "limited"
        log.warning("tune: the limits hold at most %.4g m/s; film %.1f um instead of %.1f um",
                    limit, t.new_mean_um, t.target_um)
    summary = {**t.to_dict(), "status": status, "speed_change": t.new_speed / t.old_speed - 1.0,
               "speed_limit": limit}
    if not t.iterations:
        return SpeedTuned(summary, problem)
    tuned = problem.model_copy(update={"spray": t.settings})
    trajectory = timed[t.new_speed]
    validation = validate(
        trajectory, robot, tool_path, tuned.limits, tuned.spray, world=world, reached=joint_path.reached
    )
    log.info("tune: paint speed %.4f -> %.4f m/s, mean film %.2f -> %.2f um (target %.1f um)",
             t.old_speed, t.new_speed, t.old_mean_um, t.new_mean_um, t.target_um)
    return SpeedTuned(summary, tuned, trajectory, validation, t.result)


#: writes more files into the output folder being written: ``writer(folder)`` (the temporary
#: folder that becomes the output folder); see :func:`write_outputs`
OutputWriter = Callable[[Path], object]


def write_outputs(
    result: SolveResult,
    out_dir: Path | str | None = None,
    *,
    target: OutputDir | None = None,
    force: bool = False,
    writers: Sequence[tuple[str, OutputWriter]] = (),
    before: Sequence[tuple[str, OutputWriter]] = (),
) -> Path:
    """Write the output folder atomically; returns its path.

    Files: problem.yaml, cloud.ply, part.ply (known part), toolpath.json, trajectory.csv,
    trajectory.json, program.script, ros2/ (``outputs.ros2``), thickness.ply, report.json and the
    manifest ``.paintopt-output.json``, plus what ``writers`` write. The plots and the playback page
    are drawn by the application layer through ``writers``: :func:`paintopt.app.solve.write_outputs`
    writes the whole folder ``paintopt solve`` writes.

    Args:
        out_dir: the folder (default ``outputs.dir``); ignored when ``target`` is given.
        target: an entered :class:`~paintopt.export.folder.OutputDir` (checked and locked
            before the solve, as the command line does); default one made here.
        force: replace a paintopt output that holds files paintopt did not write.
        writers: ``(name, writer)`` pairs called in order after the stage files, before
            report.json; each one's time is reported as ``timings_s.outputs.<name>``.
        before: ``(name, writer)`` pairs called before the stage files: a writer handing its work
            to another process; a callable it returns is called after ``writers``, before
            report.json (timed as ``<name>_wait``), to wait for that work.

    Raises:
        OutputDirError: the folder may not be written (never a folder paintopt did not write).
    """
    import contextlib
    import functools
    import shutil

    from paintopt.coverage import save_toolpath
    from paintopt.export import write_report
    from paintopt.export.folder import OutputDir
    from paintopt.export.outputs import write_trajectory_files
    from paintopt.scan.pipeline import write_cloud_files

    problem = result.problem
    clock = _Clock()  # each writer's time goes into report.json timings_s.outputs
    with contextlib.ExitStack() as stack:
        if target is None:
            out = Path(out_dir) if out_dir is not None else problem.outputs.dir
            target = stack.enter_context(OutputDir(out, problem_file=problem.source, force=force, command="solve"))
        tmp = stack.enter_context(target.write())
        if problem.source is not None:
            shutil.copyfile(problem.source, tmp / "problem.yaml")
        waits = [(f"{name}_wait", clock.time(name, functools.partial(writer, tmp))) for name, writer in before]
        clock.time("cloud", lambda: write_cloud_files(result.cloud, tmp))
        if "part" in result.scene_meshes:
            clock.time("part", lambda: _write_mesh_ply(tmp / "part.ply", result.scene_meshes["part"]))
        clock.time("toolpath", lambda: save_toolpath(result.tool_path, tmp / "toolpath.json"))
        clock.time("trajectory", lambda: write_trajectory_files(
            tmp, result.trajectory, robot=result.robot, tool_path=result.tool_path, spray=problem.spray,
            outputs=problem.outputs))
        if result.paint is not None:
            from paintopt.paint import write_paint_outputs

            paint = result.paint
            clock.time("paint", lambda: write_paint_outputs(paint, tmp))
        for name, writer in writers:
            clock.time(name, functools.partial(writer, tmp))
        for name, wait in waits:
            if callable(wait):
                clock.time(name, wait)
        report = dict(result.report)
        if problem.outputs.ros2:
            from paintopt.export.ros2 import report_entry
            from paintopt.export.trajectory_io import valve_command

            report["ros2"] = report_entry(tmp, result.trajectory, valve_command(result.trajectory, problem.spray))
        report["timings_s"] = {**report.get("timings_s", {}),
                               "outputs": {k: round(v, 6) for k, v in clock.timings.items()}}
        write_report(tmp / "report.json", report)
    return target.path


def _write_mesh_ply(path: Path, mesh: Mesh) -> None:
    import open3d as o3d

    # int32 triangles: Open3D copies those in one go (int64 ones element by element, ~30x slower)
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.ascontiguousarray(mesh.vertices, dtype=float)),
                                  o3d.utility.Vector3iVector(np.ascontiguousarray(mesh.triangles, dtype=np.int32)))
    o3d.io.write_triangle_mesh(str(path), m)

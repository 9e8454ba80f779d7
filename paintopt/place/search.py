"""Search the part's placement on the table (x, y, yaw), or the robot base's (x, y), for the most
faceable surface reached with margin (closed-form reach of sampled surface points, no solve).

The part's surface is sampled once in its resting orientation (``pose.rpy`` roll and pitch; for a
scan, the cleaned cloud in the world); a candidate turns it about the vertical by the yaw and
moves it to (x, y) at the same height (a mesh part with ``recenter`` is re-centred on its turned
bounding box, exactly as ``scene.part.pose`` places it). A point is on the *raster surface* if its
normal is within ``coverage.max_surface_tilt`` of world +z (the raster normal of a part resting
on the table; facing down only with ``coverage.allow_upward``); the paint simulation's *faceable*
surface is wider (normals within 85 deg of the mean spray axis, here +z), so

- ``reached_share`` = reached area / raster-surface area (what the planner lays strokes over), and
- ``predicted_coverage`` = reached area / faceable area: what the solve's ``paint.coverage`` can be
  at most if every reached point is painted.

Both denominators are the same for every (x, y, yaw), so the search ranks by reached area.
Search: a coarse grid over the table (the part's footprint on the table, clear of the robot's
base, within the arm's reach), then a pattern search (x, y, yaw steps halved) from the best few,
on a subsample of the points; the top poses are scored again on all of them. Deterministic for
a seed.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt.exceptions import PaintoptError
from paintopt.place.reach import N_BRANCHES, ReachModel, ReachSettings, reach, reach_model

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Problem
    from paintopt.robot.model import Robot
    from paintopt.types import Cloud

log = logging.getLogger(__name__)

#: the paint simulation's faceable cone (paintopt.paint.deposit max_normal_angle_deg) [deg]
FACEABLE_DEG = 85.0
#: the robot's base keeps this clear of the part's footprint (base housing radius 0.075 m + room) [m]
BASE_CLEARANCE = 0.15
#: shares this close to the best (what a 2 cm move may change) are a tie, decided by the move margin
TIE = 0.02
#: moves probed for the margin [m]
MARGIN_STEPS = (0.02, 0.04, 0.08)
#: finalists whose margin is probed (8 directions x the steps each)
MARGIN_PROBED = 4
#: the arm's reach from the shoulder axis used to bound the grid (UR5: 0.85 m + the tool) [m]
GRID_REACH = 1.0


@dataclass(frozen=True)
class SearchSettings:
    """Sizes of the search.

    Attributes:
        points: surface samples scored at the final poses (the search uses ``coarse_points``).
        coarse_points: subsample scored on the grid and in the refinement.
        grid_step: grid spacing on the table [m];  yaw_step: grid yaw spacing [deg].
        refine_rounds: pattern-search rounds (steps halved each round).
        starts: best grid poses refined.
        seed: sampling seed.
    """

    points: int = 600
    coarse_points: int = 120
    grid_step: float = 0.08
    yaw_step: float = 45.0
    refine_rounds: int = 3
    starts: int = 3
    seed: int = 0


@dataclass(frozen=True)
class PlaceSurface:
    """Surface samples of the part in its resting orientation, centred on (0, 0) in x, y.

    Attributes:
        points, normals: (N, 3) at yaw ``yaw0`` [m];  area: (N,) [m^2].
        raster: (N,) on the raster surface;  faceable: (N,) faceable by the paint simulation.
        hull: (M, 3) the part's outline in x, y (its mesh's, or the cloud's, convex-hull points):
            its turned bounding box is the footprint, and re-centres a mesh part [m].
        recenter: a turn re-centres the part on its turned bounding box (a mesh part with
            ``recenter``); else it turns rigidly about the frame origin.
        x0, y0, yaw0: the problem's own placement [m, deg];  z: its height (a cloud: the table
            top; its points keep their world heights) [m].
        source: ``part`` or ``cloud``.
    """

    points: np.ndarray
    normals: np.ndarray
    area: np.ndarray
    raster: np.ndarray
    faceable: np.ndarray
    hull: np.ndarray
    recenter: bool
    x0: float
    y0: float
    yaw0: float
    z: float
    source: str

    def placed(self, x: float, y: float, yaw: float, idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World points and normals with the part at (x, y) [m], yaw [deg]."""
        p = self.points if idx is None else self.points[idx]
        n = self.normals if idx is None else self.normals[idx]
        rot = _rz(yaw - self.yaw0)
        shift = np.zeros(3)
        if self.recenter:
            h = self.hull @ rot.T
            shift[:2] = 0.5 * (h[:, :2].min(axis=0) + h[:, :2].max(axis=0))
        return p @ rot.T - shift + np.array([x, y, 0.0]), n @ rot.T

    def footprint(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(4, 2) corners of the part's turned bounding rectangle on the table [m]."""
        rot = _rz(yaw - self.yaw0)
        h = self.hull @ rot.T
        if self.recenter:
            h[:, :2] -= 0.5 * (h[:, :2].min(axis=0) + h[:, :2].max(axis=0))
        lo, hi = h[:, :2].min(axis=0), h[:, :2].max(axis=0)
        c = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        return c + np.array([x, y])


def _outline(points: np.ndarray) -> np.ndarray:
    """The points on the convex hull of ``points`` in x, y: the turned bounding box of the few
    equals that of all [m]."""
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points, float)
    try:
        return p[ConvexHull(p[:, :2]).vertices]
    except (QhullError, ValueError):  # degenerate (a line): every point
        return p


def _rz(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _masks(problem: Problem, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cov = problem.coverage
    nz = normals[:, 2]
    raster = nz >= math.cos(math.radians(cov.max_surface_tilt))
    if cov.allow_upward:  # the gun may spray from below as well: either side of the raster normal
        raster |= -nz >= math.cos(math.radians(cov.max_surface_tilt))
    faceable = nz > math.cos(math.radians(FACEABLE_DEG))
    return raster, faceable | raster


def part_surface(problem: Problem, n_points: int, *, seed: int = 0) -> PlaceSurface:
    """Area-uniform samples of the known part (``scene.part``) for the search.

    Raises:
        PaintoptError: the problem has no known part.
    """
    from paintopt.problem import MeshPart, Pose
    from paintopt.scan.parts import make_part

    spec = problem.scene.part
    if spec is None:
        raise PaintoptError("place: the problem has no scene.part; give a cloud (a scan) to place instead")
    pose = spec.pose
    if not isinstance(pose, Pose):  # pose: auto: rest as its rpy says, placed at the table centre
        pose = pose.start(problem.scene.table)
    rpy = pose.rpy
    local = spec.model_copy(update={"pose": Pose(xyz=(0.0, 0.0, pose.xyz[2]), rpy=rpy)})
    part = make_part(local)
    area = part.area()
    spacing = math.sqrt(area / max(n_points, 1))
    rng = np.random.default_rng(seed)
    pts, nrm = part.sample_surface(spacing, rng=rng)
    if len(pts) == 0:
        raise PaintoptError(f"place: no surface samples of the part at spacing {spacing:.4g} m")
    recenter = isinstance(spec, MeshPart) and spec.recenter
    raster, faceable = _masks(problem, nrm)
    return PlaceSurface(pts, nrm, np.full(len(pts), area / len(pts)), raster, faceable, _outline(part.mesh().vertices),
                        recenter,
                        float(pose.xyz[0]), float(pose.xyz[1]), float(rpy[2]), float(pose.xyz[2]), "part")


def cloud_surface(problem: Problem, cloud: Cloud, n_points: int, *, seed: int = 0) -> PlaceSurface:
    """Samples of a scanned cloud (world frame) for the search: the cloud is the part, at yaw 0
    about the centre of its bounding box (x0, y0), moved rigidly."""
    from paintopt.paint.deposit import estimate_point_area

    if len(cloud) < 10:
        raise PaintoptError(f"place: the cloud has {len(cloud)} points; too few to place")
    pts, nrm = np.asarray(cloud.points, float), np.asarray(cloud.normals, float)
    area = estimate_point_area(pts)
    rng = np.random.default_rng(seed)
    if len(pts) > n_points:  # by area, so dense patches of the scan do not weigh more
        idx = np.sort(rng.choice(len(pts), size=n_points, replace=False, p=area / area.sum()))
        total = float(area.sum())
        pts, nrm, area = pts[idx], nrm[idx], np.full(n_points, total / n_points)
    c = 0.5 * (pts[:, :2].min(axis=0) + pts[:, :2].max(axis=0))
    local = pts - np.array([c[0], c[1], 0.0])
    raster, faceable = _masks(problem, nrm)
    # z: the table top the cloud stands on (its points keep their world heights)
    return PlaceSurface(local, nrm, area, raster, faceable, _outline(local), False, float(c[0]), float(c[1]), 0.0,
                        float(problem.scene.table.height), "cloud")


@dataclass(frozen=True)
class Candidate:
    """One scored placement.

    Attributes:
        x, y: part position (footprint centre) [m];  yaw: [deg]; for ``--base`` the base's (x, y).
        reached_share: reached area / raster-surface area (best single branch).
        predicted_coverage: reached area / faceable area.
        branch: the branch scored (index as :mod:`paintopt.place.reach`): the one reaching the most
            area (``ik.branches: auto``, the solve plans over every branch), else ``robot.q_home``'s,
            where the planner starts and stays.
        margin_m: how far the part (or base) can move in any of 8 directions before the share
            drops by more than 2 points (0.02-0.08 m probed; NaN where not probed) [m].
        slack_deg: median over the reached points of the smallest joint distance from its limits [deg].
        points: scored surface samples.
        reached: (points,) which were reached (on ``branch``), aligned with ``idx``.
        idx: which surface samples were scored (None: all).
    """

    x: float
    y: float
    yaw: float
    reached_share: float
    predicted_coverage: float
    branch: int
    slack_deg: float
    points: int
    reached: np.ndarray = field(repr=False)
    margin_m: float = float("nan")
    idx: np.ndarray | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {"x": round(self.x, 4), "y": round(self.y, 4), "yaw_deg": round(self.yaw, 2),
                "reached_share": round(self.reached_share, 4),
                "predicted_coverage": round(self.predicted_coverage, 4),
                "branch": {"shoulder": -1 if self.branch >= 2 else 1, "wrist": -1 if self.branch % 2 else 1},
                "joint_slack_deg": round(self.slack_deg, 2), "points": self.points,
                "margin_m": None if not math.isfinite(self.margin_m) else round(self.margin_m, 3)}


class Evaluator:
    """Scores placements of ``surface`` (part moves) or base positions (``base=True``: the base
    moves, the part stays at its own pose)."""

    def __init__(self, surface: PlaceSurface, model: ReachModel, settings: ReachSettings, *,
                 base: bool = False, branch: int = 1, best_branch: bool = False) -> None:
        self.branch = branch
        self.best_branch = best_branch  # each candidate on the branch reaching the most, ties to ``branch``
        self.surface = surface
        self.model = model
        self.settings = settings
        self.base = base
        self.calls = 0

    def pose_points(self, x: float, y: float, yaw: float, idx: np.ndarray | None) -> tuple[
            np.ndarray, np.ndarray, ReachModel]:
        s = self.surface
        if not self.base:
            p, n = s.placed(x, y, yaw, idx)
            return p, n, self.model
        p, n = s.placed(s.x0, s.y0, s.yaw0, idx)
        b = self.model.base.copy()
        b[:2, 3] = (x, y)
        return p, n, self.model.with_base(b)

    def score(self, x: float, y: float, yaw: float, idx: np.ndarray | None = None) -> Candidate:
        s = self.surface
        sel = np.arange(len(s.points)) if idx is None else idx
        on = s.raster[sel]
        pts, nrm, model = self.pose_points(x, y, yaw, sel[on])
        # the part's box (all its samples, placed) is an obstacle the arm's joints keep out of
        allp, _ = (s.placed(x, y, yaw) if not self.base else s.placed(s.x0, s.y0, s.yaw0))
        box = (allp.min(axis=0), allp.max(axis=0))
        ok = np.zeros((len(sel), N_BRANCHES), bool)
        slack = np.full((len(sel), N_BRANCHES), np.nan)
        if on.any():
            r = reach(model, pts, nrm, self.settings, obstacle=box)
            ok[on], slack[on] = r.ok, r.slack
            self.calls += int(on.sum())
        area = s.area[sel]
        reached_area = (area[:, None] * ok).sum(axis=0)
        b = self.branch
        if self.best_branch and reached_area.max() > reached_area[b] * (1 + 1e-9):
            b = int(np.argmax(reached_area))
        raster_area = float(area[s.raster[sel]].sum())
        face_area = float(area[s.faceable[sel]].sum())
        sl = slack[ok[:, b], b]
        return Candidate(
            x=float(x), y=float(y), yaw=float(yaw),
            reached_share=float(reached_area[b] / raster_area) if raster_area > 0 else 0.0,
            predicted_coverage=float(reached_area[b] / face_area) if face_area > 0 else 0.0,
            branch=b, slack_deg=float(np.degrees(np.median(sl))) if sl.size else float("nan"),
            points=int(len(sel)), reached=ok[:, b].copy(), idx=None if idx is None else sel,
        )


def home_branch(model: ReachModel, robot: Robot) -> int:
    """The branch index of ``robot.q_home`` (the planner's seed; see :mod:`paintopt.place.reach`)."""
    from paintopt.place.reach import branch_of

    return branch_of(np.asarray(robot.q_home, float))


def _same(a: Candidate, b: Candidate) -> bool:
    return bool(abs(a.x - b.x) < 1e-6 and abs(a.y - b.y) < 1e-6 and abs((a.yaw - b.yaw + 180.0) % 360.0 - 180.0) < 1e-6)


def _move_margin(score: Any, c: Candidate, sub: np.ndarray, base: bool) -> float:
    """How far [m] ``c`` can move in any of 8 directions keeping its share on ``sub`` within 2 points."""
    ref = score(c.x, c.y, c.yaw, sub)
    if ref is None:
        return 0.0
    last = 0.0
    for d in MARGIN_STEPS:
        for a in np.arange(8) * math.pi / 4:
            m = score(c.x + d * math.cos(a), c.y + d * math.sin(a), c.yaw, sub)
            if m is None or m.reached_share < ref.reached_share - 0.02:
                return last
        last = d
    return last


def _table_frame(problem: Problem) -> tuple[np.ndarray, np.ndarray, float]:
    t = problem.scene.table
    return np.asarray(t.center, float), np.asarray(t.size, float) / 2, math.radians(t.yaw)


def _on_table(problem: Problem, xy: np.ndarray, margin: float = 0.0) -> bool:
    c, half, yaw = _table_frame(problem)
    if not problem.scene.table.enabled:
        return True
    rot = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
    local = (np.atleast_2d(xy) - c) @ rot.T
    return bool(np.all(np.abs(local) <= half - margin + 1e-9))


def _rect_distance(corners: np.ndarray, p: np.ndarray) -> float:
    """Distance [m] from point p (2,) to the convex quadrilateral ``corners`` (4, 2) (0 inside)."""
    inside = True
    best = math.inf
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        ab, ap = b - a, p - a
        if ab[0] * ap[1] - ab[1] * ap[0] < 0:
            inside = False
        t = float(np.clip(ap @ ab / max(ab @ ab, 1e-18), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(ap - t * ab)))
    # the corners run counter-clockwise (see PlaceSurface.footprint)
    return 0.0 if inside else best


def feasible(problem: Problem, surface: PlaceSurface, model: ReachModel, x: float, y: float, yaw: float,
             *, base: bool = False) -> bool:
    """A placement the table holds: the part's footprint on the table, the base clear of it."""
    if base:
        corners = surface.footprint(surface.x0, surface.y0, surface.yaw0)
        base_xy = np.array([x, y])
        return _on_table(problem, base_xy, 0.08) and _rect_distance(corners, base_xy) >= BASE_CLEARANCE
    corners = surface.footprint(x, y, yaw)
    return _on_table(problem, corners) and _rect_distance(corners, model.base[:2, 3]) >= BASE_CLEARANCE


@dataclass(frozen=True)
class PlaceResult:
    """What the advisor found.

    Attributes:
        best: the top poses, best first (scored on every sample).
        current: the problem's own pose scored the same way.
        mode: ``part`` or ``base``.
        evaluated: poses scored;  ik_calls: spray poses solved in closed form.
        time_s: wall time of the search [s].
        surface: the samples (for the picture).
        model: the reach model (its base: the problem's).
        reach_radius: the tool-down reach at the table top (1 cm up), from the base's axis [m]
            (:func:`~paintopt.place.reach.tool_down_reach`).
    """

    best: tuple[Candidate, ...]
    current: Candidate
    mode: str
    evaluated: int
    ik_calls: int
    time_s: float
    surface: PlaceSurface
    model: ReachModel
    settings: ReachSettings
    reach_radius: float

    def to_dict(self) -> dict[str, Any]:
        z = self.surface.z if self.mode == "part" else float(self.model.base[2, 3])

        def pose(c: Candidate) -> dict[str, Any]:
            return {"xyz": [round(c.x, 4), round(c.y, 4), round(z, 4)], **c.to_dict()}

        return {"mode": self.mode, "source": self.surface.source,
                "best": [pose(c) for c in self.best], "current": pose(self.current),
                "evaluated": self.evaluated, "ik_calls": self.ik_calls, "time_s": round(self.time_s, 3),
                "margins": {"standoff_m": self.settings.standoff,
                            "joint_limit_deg": round(math.degrees(self.settings.limit_margin), 3),
                            "wrist_singularity_deg": round(math.degrees(self.settings.singularity_margin), 3),
                            "table_clearance_m": self.settings.clearance},
                "surface_points": int(len(self.surface.points)),
                "raster_area_m2": float(self.surface.area[self.surface.raster].sum()),
                "faceable_area_m2": float(self.surface.area[self.surface.faceable].sum())}


def reach_settings(problem: Problem) -> ReachSettings:
    return ReachSettings(standoff=problem.coverage.standoff)


def place(
    problem: Problem, robot: Robot | None = None, *, cloud: Cloud | None = None, base: bool = False,
    top: int = 3, settings: SearchSettings | None = None, reach_settings_: ReachSettings | None = None,
) -> PlaceResult:
    """Search the placement (see the module docstring).

    Args:
        robot: the loaded arm (default loaded from ``problem.robot``).
        cloud: place this scanned cloud instead of the known part (a real scan).
        base: search the robot base's (x, y) on the table instead, the part at its own pose.
        top: how many poses to return.

    Raises:
        PaintoptError: nothing to place, not a UR5, or no placement fits on the table.
    """
    from paintopt.robot import load_robot

    t0 = time.perf_counter()
    settings = settings or SearchSettings()
    rs = reach_settings_ or reach_settings(problem)
    robot = robot if robot is not None else load_robot(problem.robot)
    table = problem.scene.table
    model = reach_model(robot, table_z=table.height if table.enabled else (
        problem.scene.ground.z if problem.scene.ground.enabled else -math.inf))
    if cloud is not None:
        surface = cloud_surface(problem, cloud, settings.points, seed=settings.seed)
    else:
        surface = part_surface(problem, settings.points, seed=settings.seed)
    if not surface.raster.any():
        raise PaintoptError("place: no surface of the part faces up within coverage.max_surface_tilt")
    # with ik.branches: auto the solve plans over every branch; otherwise it stays on q_home's
    ev = Evaluator(surface, model, rs, base=base, branch=home_branch(model, robot),
                   best_branch=problem.ik.branches == "auto")
    rng = np.random.default_rng(settings.seed)
    n = len(surface.points)
    sub = np.sort(rng.choice(n, size=min(settings.coarse_points, n), replace=False))

    centre, half, tyaw = _table_frame(problem)
    shoulder = model.base[:2, 3]
    lo, hi = shoulder - GRID_REACH, shoulder + GRID_REACH
    if table.enabled:  # the table's axis-aligned box
        ext = np.abs(np.array([[math.cos(tyaw), -math.sin(tyaw)], [math.sin(tyaw), math.cos(tyaw)]])) @ half
        lo, hi = np.maximum(lo, centre - ext), np.minimum(hi, centre + ext)
    xs = np.arange(lo[0], hi[0] + 1e-9, settings.grid_step)
    ys = np.arange(lo[1], hi[1] + 1e-9, settings.grid_step)
    yaws = [surface.yaw0] if base else list(surface.yaw0 + np.arange(0.0, 360.0 - 1e-9, settings.yaw_step))
    cache: dict[tuple[float, float, float, bool], Candidate] = {}

    def score(x: float, y: float, yaw: float, idx: np.ndarray | None) -> Candidate | None:
        yaw = float((yaw + 180.0) % 360.0 - 180.0)
        key = (round(x, 5), round(y, 5), round(yaw, 4), idx is None)
        if key not in cache:
            if not feasible(problem, surface, model, x, y, yaw, base=base):
                return None
            cache[key] = ev.score(x, y, yaw, idx)
        return cache[key]

    grid: list[Candidate] = []
    for x in xs:
        for y in ys:
            if not base and np.hypot(x - shoulder[0], y - shoulder[1]) > GRID_REACH:
                continue
            for yaw in yaws:
                c = score(float(x), float(y), float(yaw), sub)
                if c is not None:
                    grid.append(c)
    cur_x, cur_y = (surface.x0, surface.y0) if not base else tuple(model.base[:2, 3])
    current = ev.score(cur_x, cur_y, surface.yaw0)
    if not grid:
        raise PaintoptError("place: no placement on the grid keeps the part on the table and clear of the robot's "
                            "base (scene.table.size, robot.base_pose)")
    grid.sort(key=lambda c: (-c.reached_share, -c.slack_deg if math.isfinite(c.slack_deg) else 0.0))
    refined: list[Candidate] = []
    for start in grid[: settings.starts]:
        best = start
        step, dyaw = settings.grid_step / 2, (0.0 if base else settings.yaw_step / 2)
        for _ in range(settings.refine_rounds):
            improved = True
            while improved:
                improved = False
                for dx, dy, da in ((step, 0, 0), (-step, 0, 0), (0, step, 0), (0, -step, 0), (0, 0, dyaw),
                                   (0, 0, -dyaw)):
                    if da == 0 and dx == 0 and dy == 0:
                        continue
                    c = score(best.x + dx, best.y + dy, best.yaw + da, sub)
                    if c is not None and c.reached_share > best.reached_share + 1e-9:
                        best, improved = c, True
            step, dyaw = step / 2, dyaw / 2
        refined.append(best)
    # the finalists on every sample: the refined ends and the best of the grid
    finalists: list[Candidate] = []
    seen: set[tuple[float, float, float]] = set()
    # the problem's own pose competes too: on a tie it stays where it is unless a move gains margin
    own = [current] if feasible(problem, surface, model, cur_x, cur_y, surface.yaw0, base=base) else []
    for c in [*own, *refined, *grid[: max(top, settings.starts) * 2]]:
        k = (round(c.x, 3), round(c.y, 3), round(c.yaw, 1))
        if k in seen:
            continue
        seen.add(k)
        full = score(c.x, c.y, c.yaw, None)
        if full is not None:
            finalists.append(full)
    # ties (within TIE of the best) go to the pose that stands the largest move
    finalists.sort(key=lambda c: -c.reached_share)
    top_share = finalists[0].reached_share
    ranked = []
    for rank, c in enumerate(finalists):
        if c.reached_share >= top_share - TIE and rank < MARGIN_PROBED:
            c = replace(c, margin_m=_move_margin(score, c, sub, base))
        ranked.append(c)
    ranked.sort(key=lambda c: (-(c.reached_share >= top_share - TIE), -(c.margin_m if math.isfinite(c.margin_m)
                                                                        else -1.0), -c.reached_share))
    if own:  # the problem's own pose scored the same way (its margin probed when it made the tie)
        current = next((c for c in ranked if _same(c, current)), current)
    finalists = ranked
    dt = time.perf_counter() - t0
    log.info("place: %d poses scored (%d closed-form spray poses) in %.2f s; best %.1f %% reached at "
             "(%.3f, %.3f) yaw %.1f deg (the problem's pose: %.1f %%)", len(cache) + 1, ev.calls, dt,
             100 * finalists[0].reached_share, finalists[0].x, finalists[0].y, finalists[0].yaw,
             100 * current.reached_share)
    from paintopt.place.reach import tool_down_reach

    circle = tool_down_reach(model, rs, surface.z + 0.01 if surface.source == "part" else model.table_z + 0.01,
                             finalists[0].branch)
    return PlaceResult(tuple(finalists[:top]), current, "base" if base else "part", len(cache) + 1, ev.calls, dt,
                       surface, model, rs, circle)

"""A raster per face: the flanks a top-down raster leaves out, painted from the side.

One raster laid over a body from above covers the surface whose normal is within
``coverage.max_surface_tilt`` of the raster normal; the steeper flanks (a car body's sides, a
teapot's belly, a carton's walls) get at most the rim of its spray. With ``coverage.faces: auto``
(:func:`plan_faces`) the points the top raster leaves out are segmented into *faces* by normal
direction (:func:`segment_faces`): grouped into ``coverage.face_sectors`` directions around the
top raster normal (the sectors turned to fit the normals best, so a box's walls fall one to a
sector), and each group split into the pieces that hang together (connected over neighbours
closer than :data:`LINK_FACTOR` x the cloud's spacing; two objects facing the same way are two
faces). Each face gets a raster of its own, laid in the plane normal to its mean normal
(:func:`paintopt.coverage.planner.plan` with that frame and the face as the footprint's region;
the surface fits see the whole cloud), and the strokes of all faces are joined into one path:
the top raster first, then the faces around it, each entered at its end nearest to where the
previous one left off, with the usual lift, crossing and descent between them
(:func:`paintopt.coverage.order.assemble`); the spray-off moves are checked and re-planned in
joint space by the solve like every other.

A face the arm cannot reach is reported, not pretended: with a UR5 (recognised by its kinematics)
each face's spray waypoints are put through the closed-form IK with margin
(:mod:`paintopt.place.reach`) and a face of which less than :data:`FACE_MIN_REACH` is reached is
left out (``ToolPath.info.faces``, ``meta.faces`` in toolpath.json: ``status: unreachable``, its
reached share); on another arm the IK
decides waypoint by waypoint (unreachable ones are skipped, as on any stroke). A face too small
for a raster (narrower than the spray, fewer than the planner's minimum points) is listed with
the planner's reason.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from paintopt._arrays import true_runs
from paintopt.coverage.footprint import RasterFrame, raster_frame, resolve_raster_plane
from paintopt.coverage.modify import lead_offsets
from paintopt.coverage.order import assemble, keep_roll
from paintopt.coverage.planner import FLOOR_CLEARANCE, MIN_POINTS, UPWARD_TOLERANCE_DEG, _check_cloud, plan
from paintopt.exceptions import CoverageError, PaintoptError
from paintopt.types import Cloud, PathInfo, Stroke3D, ToolPath

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Problem

log = logging.getLogger(__name__)

#: neighbours closer than this many median point spacings belong to the same face
LINK_FACTOR = 2.5
#: a face whose spray waypoints the closed-form IK reaches (with margin) less than this share of is left out
FACE_MIN_REACH = 0.2
#: a reached run of a side-face stroke with fewer spray samples on the part is dropped (a fragment)
MIN_RUN = 3
#: [m] the arm's joint origins (from the elbow on) and the tcp keep this far above the table on a side
#: face: a gun held sideways brings the wrist links (radius ~4.5 cm) down to the tcp's height
TABLE_CLEARANCE = 0.07
#: ``faces: auto`` rasters a side face only if at least this share of its points lies beyond the top
#: raster's reach (farther than half the spray width from its strokes); a face with less than this
#: share faceable from above (normal within :data:`FACEABLE_DEG` of the top normal) is a *wall*
MIN_NEW_SHARE = 0.25
#: ``faces: auto`` rasters a wall only if the arm reaches at least this share of it: a wall painted in
#: part (its foot out of reach) leaves the rest unpainted in plain view of the spray
WALL_MIN_REACH = 0.7
#: ``faces: auto`` pitches a wall's low strokes down (as ``all`` does) only on a part seen mostly from
#: the side, its top face holding less than this share of the face points (a carton a camera saw from the
#: front: its walls are the part). Seen from above, a wall is the part's rim: pitched, its thin foot and the
#: spray axis it tilts cost the suite's box and sine panel 1-7 points of coverage and 40-70 % more cycle time
SIDE_VIEW_TOP_SHARE = 0.5
#: [deg] a surface steeper than this from the top normal is not counted as faceable from above
#: (paintopt.paint.metrics: within 85 deg of the reversed mean spray axis)
FACEABLE_DEG = 85.0
#: [deg] a side-face stroke whose tcp would be lower than the arm's floor (the table + TABLE_CLEARANCE
#: + PITCH_MARGIN) is painted with the gun pitched down by up to this: the film thins with the
#: incidence (cos^2 ~ 0.75 at 30 deg on a vertical wall)
MAX_PITCH_DEG = 30.0
#: [m] pitched down, the lowest tcp of a stroke ends this far above the arm's floor
PITCH_MARGIN = 0.01
#: sector rotations tried when fitting the sectors to the normals [deg]
_SECTOR_STEP_DEG = 1.0


@dataclass(frozen=True)
class Face:
    """One face of the segmentation.

    Attributes:
        kind: ``"top"`` (within ``max_surface_tilt`` of the top raster normal) or ``"side"``.
        mask: (N,) bool over the cloud's points: the face's points.
        normal: (3,) unit mean normal of its points (its raster normal).
        azimuth_deg: direction of ``normal`` about the top normal, from the top frame's ``e_u``
            toward ``e_v`` [deg] (NaN for the top).
    """

    kind: str
    mask: np.ndarray
    normal: np.ndarray
    azimuth_deg: float

    @property
    def n_points(self) -> int:
        return int(self.mask.sum())


def frame_for(points: np.ndarray, normal: np.ndarray) -> RasterFrame:
    """The raster frame of one face: its centroid, its normal, ``e_u`` world x projected onto the
    plane (world y where x is nearly normal to it), as :func:`~paintopt.coverage.footprint.raster_frame`."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e_u = ref - (ref @ n) * n
    e_u /= np.linalg.norm(e_u)
    return RasterFrame(origin=np.asarray(points, float).mean(axis=0), e_u=e_u, e_v=np.cross(n, e_u), normal=n)


def _components(points: np.ndarray, link: float) -> np.ndarray:
    """(n,) connected-component label of each point (neighbours closer than ``link`` [m])."""
    n = len(points)
    pairs = cKDTree(points).query_pairs(link, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else \
        coo_matrix((n, n))
    return connected_components(graph, directed=False)[1]


def _sector_offset(azimuth: np.ndarray, weight: np.ndarray, sectors: int) -> float:
    """The rotation [rad] of ``sectors`` equal sectors that puts the weighted azimuths closest to their
    sector's centre (a box's walls: each at the middle of one)."""
    width = 2.0 * math.pi / sectors
    offsets = np.radians(np.arange(0.0, math.degrees(width), _SECTOR_STEP_DEG))
    best, best_cost = 0.0, math.inf
    for off in offsets:
        d = np.mod(azimuth - off + width / 2, width) - width / 2  # from the nearest centre
        cost = float((weight * (1.0 - np.cos(d))).sum())
        if cost < best_cost - 1e-12:
            best, best_cost = float(off), cost
    return best


def segment_faces(
    points: np.ndarray,
    normals: np.ndarray,
    top_normal: np.ndarray,
    *,
    max_surface_tilt_deg: float = 70.0,
    sectors: int = 8,
    link: float | None = None,
    min_points: int = MIN_POINTS,
    allow_upward: bool = False,
) -> list[Face]:
    """Split a cloud into the top face and side faces by normal direction (module docstring).

    Args:
        points, normals: (N, 3) the cloud [m] and its outward unit normals.
        top_normal: (3,) the top raster's normal.
        max_surface_tilt_deg: points within this of ``top_normal`` are the top face [deg].
        sectors: directions around ``top_normal`` the other points are grouped into.
        link: [m] neighbours closer than this hang together; default :data:`LINK_FACTOR` x the
            median nearest-neighbour distance.
        min_points: side pieces with fewer points are dropped (specks, not faces).
        allow_upward: keep points facing down (more than 5 deg below horizontal) in side faces.

    Returns:
        the top face (if it has any point) first, then the side faces by azimuth.
    """
    pts = np.asarray(points, float)
    nrm = np.asarray(normals, float)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    frame = frame_for(pts, top_normal)
    cos_top = nrm @ frame.normal
    top = cos_top >= math.cos(math.radians(max_surface_tilt_deg))
    faces: list[Face] = []
    if top.any():
        m = nrm[top].mean(axis=0)
        faces.append(Face("top", top, m / max(np.linalg.norm(m), 1e-12), float("nan")))
    side = ~top
    if not allow_upward:
        side &= nrm[:, 2] >= -math.sin(math.radians(UPWARD_TOLERANCE_DEG))
    idx = np.flatnonzero(side)
    if len(idx) < min_points:
        return faces
    if link is None:
        d, _ = cKDTree(pts).query(pts, k=2)
        link = LINK_FACTOR * float(np.median(d[:, 1]))
    az = np.arctan2(nrm[idx] @ frame.e_v, nrm[idx] @ frame.e_u)
    horiz = np.sqrt(np.maximum(1.0 - cos_top[idx] ** 2, 0.0))  # how much each normal says about its azimuth
    width = 2.0 * math.pi / sectors
    off = _sector_offset(az, horiz, sectors)
    sector = np.floor(np.mod(az - off + width / 2, 2.0 * math.pi) / width).astype(int) % sectors
    sides: list[Face] = []
    for s in range(sectors):
        members = idx[sector == s]
        if len(members) < min_points:
            continue
        labels = _components(pts[members], link)
        for c in np.unique(labels):
            sel = members[labels == c]
            if len(sel) < min_points:
                continue
            mask = np.zeros(len(pts), bool)
            mask[sel] = True
            m = nrm[sel].mean(axis=0)
            m /= max(np.linalg.norm(m), 1e-12)
            a = math.degrees(math.atan2(float(m @ frame.e_v), float(m @ frame.e_u)))
            sides.append(Face("side", mask, m, a))
    sides.sort(key=lambda f: (f.azimuth_deg, -f.n_points))
    return faces + sides


def strokes_of(tool_path: ToolPath, first_line: int = 0) -> tuple[list[Stroke3D], int]:
    """The strokes of an assembled path, in order, and the next free line number: its own stroke
    records (``ToolPath.strokes``) where it has them, lines renumbered from ``first_line`` in order;
    otherwise rebuilt from the waypoints (:func:`rebuilt_strokes`)."""
    if tool_path.strokes is None:
        return rebuilt_strokes(tool_path, first_line)
    out: list[Stroke3D] = []
    line = first_line
    for i, st in enumerate(tool_path.strokes):
        if i and st.line != tool_path.strokes[i - 1].line:
            line += 1
        out.append(replace(st, line=line))
    return out, line + 1


def rebuilt_strokes(tool_path: ToolPath, first_line: int = 0) -> tuple[list[Stroke3D], int]:
    """The strokes of an assembled path without stroke records (read from a file), rebuilt from its
    waypoints, and the next free line number. Strokes joined without spray-off waypoints between
    them share a line (crossed at the standoff), the others get lines of their own, so
    :func:`~paintopt.coverage.order.assemble` rebuilds the same moves; the leads' lengths and the
    on-part step are read off the waypoints."""
    k = tool_path.stroke
    lead = tool_path.lead if tool_path.lead is not None else np.zeros(len(k), bool)
    out: list[Stroke3D] = []
    line = first_line
    prev_end: int | None = None
    for s in np.unique(k[k >= 0]):
        idx = np.flatnonzero(k == s)
        if prev_end is not None and idx[0] - prev_end > 1:
            line += 1
        st = Stroke3D(surface_point=tool_path.surface_point[idx], surface_normal=tool_path.surface_normal[idx],
                      rotation=tool_path.poses[idx, :3, :3], lead=lead[idx], line=line)
        k0, k1 = st.lead_counts
        n = len(idx)
        if k0 + k1 < n:
            p = st.surface_point
            step = float(np.linalg.norm(np.diff(p[k0:n - k1], axis=0), axis=1).mean()) if n - k0 - k1 > 1 else 0.0
            lengths = (float(np.linalg.norm(p[0] - p[k0])) if k0 else 0.0,
                       float(np.linalg.norm(p[-1] - p[n - 1 - k1])) if k1 else 0.0)
            st = replace(st, step=step, lead_length=lengths)
        out.append(st)
        prev_end = int(idx[-1])
    return out, line + 1


def _reversed(strokes: list[Stroke3D], flip_roll: bool) -> list[Stroke3D]:
    """The same strokes run backwards (last first, each from its end); with ``flip_roll`` the tool x
    turned to stay with the travel (otherwise it runs against it, as ``keep_roll`` allows)."""
    out = []
    for st in reversed(strokes):
        rot = st.rotation[::-1].copy()
        if flip_roll:
            rot[:, :, :2] *= -1.0
        out.append(replace(st, surface_point=st.surface_point[::-1], surface_normal=st.surface_normal[::-1],
                           rotation=rot, lead=st.lead[::-1], offset=None if st.offset is None else st.offset[::-1],
                           inside=None if st.inside is None else st.inside[::-1],
                           heading=None if st.heading is None else -st.heading,
                           lead_length=(st.lead_length[1], st.lead_length[0]), unled=(st.unled[1], st.unled[0])))
    return out


def _reach_model(problem: Problem, robot: Any = None) -> tuple[Any, Any]:
    """The closed-form UR5 model of the problem's arm (:func:`paintopt.place.reach.reach_model`) and
    the arm (``robot``, or loaded); ``(None, None)`` where the robot is not a UR5 the closed form models."""
    from paintopt.place.reach import reach_model
    from paintopt.robot import load_robot

    sc = problem.scene
    robot = robot if robot is not None else load_robot(problem.robot)
    try:
        return reach_model(robot, table_z=sc.table.height if sc.table.enabled else -math.inf), robot
    except PaintoptError as exc:
        log.debug("faces: no closed-form reach check (%s)", exc)
        return None, None


def reached(model: Any, poses: np.ndarray, world: Any = None) -> np.ndarray:
    """(M,) bool: the closed-form IK reaches each tcp pose with margin (joint limits, wrist
    singularity, elbow up, the arm's joints and the tcp :data:`TABLE_CLEARANCE` above the table;
    :func:`paintopt.place.reach.check_solutions`) on a branch whose configuration is clear of
    ``world`` (a :class:`~paintopt.collision.world.CollisionWorld`, with its margins), if given."""
    from paintopt.place.reach import ReachSettings, check_solutions, solve_all

    if not len(poses):
        return np.zeros(0, bool)
    r = check_solutions(model, solve_all(model, poses), ReachSettings(clearance=TABLE_CLEARANCE))
    ok = np.asarray(r.ok.any(axis=1))
    if world is not None:
        for i in np.flatnonzero(ok):
            ok[i] = any(world.is_clear(r.q[i, b]) for b in np.flatnonzero(r.ok[i]))
    return ok


def _keep_reached(strokes: list[Stroke3D], ok: list[np.ndarray],
                  reach: Callable[[Stroke3D], np.ndarray] | None = None) -> tuple[list[Stroke3D], list[dict[str, Any]]]:
    """Each stroke cut to its runs of reached samples (with at least :data:`MIN_RUN` on the part); the
    runs after the first lift off before them.

    A stroke with leads (``lead_length``, the ``lead_in_out`` modifier's) that is cut on the part
    (here, or by the planner's floor and clearance cuts) has no lead at the cut, and its sprayed part
    would be where the arm speeds up or brakes: with ``reach`` (the cut's own check, (n,) reached
    per sample of a stroke, and the planner's floor and clearance rules) the lead is laid again at
    the cut end as ``lead_in_out`` lays it (straight on along the travel, the edge's frame, its
    length in about the stroke's step) where the arm reaches all of it. Where it does not, the end
    stays as cut, its on-part samples within the lead's length marked :attr:`Stroke3D.unled`: the
    timing passes them with the spray off where the arm crawls there
    (:func:`paintopt.pipeline.time_leaving_out_slow_strokes`).

    Returns:
        the pieces, and one note per end left without a lead (line, end, samples).
    """
    out: list[Stroke3D] = []
    notes: list[dict[str, Any]] = []
    for st, m in zip(strokes, ok, strict=True):
        first = True
        for a, b in true_runs(m):
            if (~st.lead[a:b]).sum() < MIN_RUN:
                continue
            piece = replace(st.sliced(slice(a, b)), lift_before=st.lift_before or not first)
            if reach is not None:
                # cut here, or by the planner's floor and clearance cuts before
                for at_start in (True, False):
                    piece, note = _lead_at_cut(piece, at_start, reach)
                    if note is not None:
                        notes.append({"line": int(st.line), **note})
            out.append(piece)
            first = False
    return out, notes


def _mean_step(st: Stroke3D) -> float:
    """[m] mean spacing of a stroke's on-part samples (0 with fewer than two)."""
    p = st.surface_point[~st.lead]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).mean()) if len(p) > 1 else 0.0


def _lead_at_cut(st: Stroke3D, at_start: bool, reach: Callable[[Stroke3D], np.ndarray],
                 ) -> tuple[Stroke3D, dict[str, Any] | None]:
    """``st`` with its lead at one cut end laid again, or that end marked unled (:func:`_keep_reached`);
    a note where it is left without a lead, None where the lead is laid (or the end needs none)."""
    length = st.lead_length[0 if at_start else 1]
    k0, k1 = st.lead_counts
    if length <= 0.0 or (k0 if at_start else k1) or k0 + k1 >= len(st):
        return st, None  # no leads asked for, or the cut left part of the lead
    step = st.step if st.step > 0 else _mean_step(st)
    k = max(1, round(length / step)) if step > 0 else 1
    e = 0 if at_start else len(st) - 1
    x = st.rotation[e][:, 0]
    # on along the travel: keep_roll may have left a stroke's tool x against it
    p = st.surface_point
    travel = p[e + 1] - p[e] if at_start else p[e] - p[e - 1]
    if float(x @ travel) < 0.0:
        x = -x
    d = lead_offsets(length, k, at_start)
    lead = Stroke3D(surface_point=st.surface_point[e] + (-d if at_start else d)[:, None] * x,
                    surface_normal=np.repeat(st.surface_normal[e:e + 1], k, 0),
                    rotation=np.repeat(st.rotation[e:e + 1], k, 0), lead=np.ones(k, bool), line=st.line,
                    offset=None if st.offset is None else np.repeat(st.offset[e:e + 1], k, 0))
    if reach(lead).all():
        parts = [lead, st] if at_start else [st, lead]
        inside = None if st.inside is None else np.concatenate(
            [np.zeros(k, bool), st.inside] if at_start else [st.inside, np.zeros(k, bool)])
        offset = None if st.offset is None else np.concatenate([q.offset for q in parts if q.offset is not None])
        unled = (0, st.unled[1]) if at_start else (st.unled[0], 0)
        return replace(st, surface_point=np.concatenate([q.surface_point for q in parts]),
                       surface_normal=np.concatenate([q.surface_normal for q in parts]),
                       rotation=np.concatenate([q.rotation for q in parts]),
                       lead=np.concatenate([q.lead for q in parts]), inside=inside, offset=offset, unled=unled), None
    # no lead out there: the arm may have to speed up (brake) over the stroke's own first (last) samples
    k = min(k, len(st) - k0 - k1 - 1)
    st = replace(st, unled=(k, st.unled[1]) if at_start else (st.unled[0], k))
    return st, {"end": "start" if at_start else "end", "samples": int(k), "length_m": round(k * step, 4)}


def _pitched_down(strokes: list[Stroke3D], standoff: float, z_min: float) -> list[Stroke3D]:
    """Each side-face stroke whose tcp would come lower than ``z_min`` [m], its gun pitched down about
    the horizontal axis across its spray axis by the one angle (at most :data:`MAX_PITCH_DEG`) that
    lifts its lowest spray waypoint to ``z_min``: the spray spot on the surface and the standoff stay,
    the tcp rises by ``standoff`` x the change of the axis' sine (a low wall painted from above)."""
    up = np.array([0.0, 0.0, 1.0])
    out: list[Stroke3D] = []
    for st in strokes:
        z = st.rotation[:, :, 2]
        on = ~st.lead
        lift = z_min - (st.surface_point[on, 2] - standoff * z[on, 2])  # how much higher each tcp must be
        k = np.cross(up, z)  # pitching about it turns the axis down
        norm = np.linalg.norm(k, axis=1)
        if not on.any() or lift.max() <= 0.0 or norm.min() < 0.1:
            out.append(st)
            continue
        elev = np.arcsin(np.clip(z[on, 2], -1.0, 1.0))
        want = elev - np.arcsin(np.clip(np.sin(elev) - lift / standoff, -1.0, 1.0))
        beta = min(float(want.max()), math.radians(MAX_PITCH_DEG))
        k /= norm[:, None]
        # Rodrigues, one angle for the whole stroke (its wrist keeps still), applied to every frame
        kx = np.zeros((len(k), 3, 3))
        kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
        rot = np.eye(3) + math.sin(beta) * kx + (1.0 - math.cos(beta)) * (kx @ kx)
        frames = rot @ st.rotation
        out.append(replace(st, rotation=frames, offset=-frames[:, :, 2]))
    return out


def _without(tool_path: ToolPath, drop: np.ndarray) -> ToolPath:
    """The path without the waypoints ``drop`` marks (spray-off via points), spray flags and arc re-derived."""
    keep = ~drop
    stroke = tool_path.stroke[keep]
    spray = np.zeros(len(stroke), bool)
    spray[1:] = (stroke[1:] >= 0) & (stroke[1:] == stroke[:-1])
    pos = tool_path.poses[keep, :3, 3]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    return ToolPath(poses=tool_path.poses[keep], stroke=stroke, spray=spray, arc_length=arc,
                    surface_point=tool_path.surface_point[keep], surface_normal=tool_path.surface_normal[keep],
                    standoff=tool_path.standoff, lead=None if tool_path.lead is None else tool_path.lead[keep],
                    info=tool_path.info)


def plan_faces(cloud: Cloud, problem: Problem, *, floor_z: float | None = None,
               tcp_clearance: float | None = None, robot: Any = None, world: Any = None,
               line_shifts: Sequence[float] | None = None) -> ToolPath:
    """The top raster and a raster per side face, joined into one path (module docstring).

    ``floor_z`` and ``tcp_clearance`` as for :func:`~paintopt.coverage.planner.plan`; ``robot`` and
    ``world`` the solve's arm and collision world (loaded and built here when a face needs them);
    ``line_shifts`` move the top raster's lines (:func:`~paintopt.coverage.planner.plan`). Where no side
    face gets a stroke, the top raster's path is returned as it is. ``info`` is the top raster's,
    with ``faces`` (one entry per face: kind, normal, azimuth, points, status, strokes, reached
    share or why it was not planned) and ``n_strokes`` of the joined path.

    Raises:
        CoverageError: neither the top raster nor any side face could be laid (the top's reason).
    """
    cov, spray = problem.coverage, problem.spray
    pts, nrm, usable = _check_cloud(cloud)
    top_error: CoverageError | None = None
    top_tp: ToolPath | None = None
    try:
        top_tp = plan(cloud, cov, spray, floor_z=floor_z, tcp_clearance=tcp_clearance, line_shifts=line_shifts)
        assert top_tp.info is not None
        top_normal = np.asarray(top_tp.info.raster_normal, float)
    except CoverageError as exc:
        top_error = exc
        top_normal = raster_frame(pts, nrm, resolve_raster_plane(pts, nrm, cov.raster_plane)).normal
    faces = segment_faces(pts, nrm, top_normal, max_surface_tilt_deg=cov.max_surface_tilt, sectors=cov.face_sectors,
                          allow_upward=cov.allow_upward)
    top_reach = None
    if top_tp is not None:
        on = (top_tp.stroke >= 0) & np.isfinite(top_tp.surface_point).all(axis=1)
        if top_tp.lead is not None:
            on &= ~top_tp.lead
        top_reach = cKDTree(top_tp.surface_point[on]) if on.any() else None
    entries: list[dict[str, Any]] = []
    model: Any = False  # loaded with the first side face to be planned
    trees: list[cKDTree] = []

    def cloud_tree() -> cKDTree:
        if not trees:
            trees.append(cKDTree(pts))
        return trees[0]

    # a fixed `direction` is the top raster's (world-projected angle); a side face picks its own
    side_cov = cov.model_copy(update={"direction": "auto"})
    top_points = sum(f.n_points for f in faces if f.kind == "top")
    pitch_walls = cov.faces == "all" or top_points < SIDE_VIEW_TOP_SHARE * max(sum(f.n_points for f in faces), 1)
    planned: list[tuple[Face, list[Stroke3D]]] = []
    first_info: PathInfo | None = None  # the layout facts of the first side face planned
    for f in faces:
        entry: dict[str, Any] = {"kind": f.kind, "normal": np.round(f.normal, 4).tolist(),
                                 "azimuth_deg": None if f.kind == "top" else round(f.azimuth_deg, 1),
                                 "points": f.n_points}
        entries.append(entry)
        if f.kind == "top":
            entry.update({"status": "planned" if top_tp is not None else "not planned",
                          "strokes": int(top_tp.stroke.max() + 1) if top_tp is not None else 0})
            if top_error is not None:
                entry["reason"] = str(top_error)
            continue
        faceable = float((nrm[f.mask] @ top_normal > math.cos(math.radians(FACEABLE_DEG))).mean())
        beyond = 1.0 if top_reach is None else float((top_reach.query(pts[f.mask])[0] > spray.width / 2).mean())
        entry.update({"faceable_share": round(faceable, 3), "beyond_top_share": round(beyond, 3)})
        wall = faceable < MIN_NEW_SHARE
        if problem.coverage.faces == "auto" and beyond < MIN_NEW_SHARE:
            entry.update({"status": "not needed", "strokes": 0, "reason": "mostly under the top raster"})
            continue
        min_reach = WALL_MIN_REACH if wall and problem.coverage.faces == "auto" else FACE_MIN_REACH
        region = np.zeros(len(usable), bool)
        region[np.flatnonzero(usable)[f.mask]] = True
        if model is False:
            model, robot = _reach_model(problem, robot)
        try:
            # a face whose low strokes may be pitched is laid down to where the pitch lifts its tcp to the floor
            pitched = floor_z if model is not None and floor_z is not None and (pitch_walls or not wall) else None
            face_floor = floor_z if pitched is None else pitched - cov.standoff * math.sin(math.radians(MAX_PITCH_DEG))
            tp = plan(cloud, side_cov, spray, floor_z=face_floor, tcp_clearance=tcp_clearance,
                      frame=frame_for(pts[f.mask], f.normal), region=region)
        except CoverageError as exc:
            entry.update({"status": "not planned", "strokes": 0, "reason": str(exc)})
            log.info("faces: side face at %.0f deg (%d points) not planned: %s", f.azimuth_deg, f.n_points, exc)
            continue
        if model is None:
            entry.update({"status": "planned", "strokes": int(tp.stroke.max() + 1), "reached_share": None})
            planned.append((f, strokes_of(tp)[0]))
            first_info = first_info or tp.info
            continue
        face_strokes, _ = strokes_of(tp)
        # pitched down where too low for the arm; a wall only as SIDE_VIEW_TOP_SHARE says
        if pitched is not None:
            face_strokes = _pitched_down(face_strokes, tp.standoff, pitched + TABLE_CLEARANCE + PITCH_MARGIN)

        def share_of(ok: list[np.ndarray], strokes: list[Stroke3D] = face_strokes) -> float:
            on = np.concatenate([m[~st.lead] for st, m in zip(strokes, ok, strict=True)])
            return float(on.mean()) if len(on) else 0.0

        # the closed form alone first (cheap, an upper bound); the collision world only if that passes
        ok = [reached(model, _poses(st, tp.standoff)) for st in face_strokes]
        share = share_of(ok)
        check_world = None
        if share >= min_reach and problem.ik.collision.enabled:
            if world is None:
                from paintopt.collision import CollisionWorld

                world = CollisionWorld.from_problem(robot, problem, cloud)
            check_world = world
            ok = [reached(model, _poses(st, tp.standoff), world) for st in face_strokes]
            share = share_of(ok)
        entry["reached_share"] = round(share, 3)
        kept: list[Stroke3D] = []
        if share >= min_reach:
            def reach(st: Stroke3D, m: Any = model, standoff: float = tp.standoff, w: Any = check_world) -> np.ndarray:
                ok = reached(m, _poses(st, standoff), w)
                tcp = st.tcp_positions(standoff)
                if floor_z is not None:  # the planner's floor and clearance rules too
                    ok &= tcp[:, 2] >= floor_z + FLOOR_CLEARANCE
                if tcp_clearance is not None:
                    ok &= cloud_tree().query(tcp)[0] >= tcp_clearance
                return ok

            # the leads a cut took off laid again where the arm reaches them (the same check as the cut)
            kept, notes = _keep_reached(face_strokes, ok, reach)
            if notes:
                entry["ends_without_lead"] = len(notes)
        if not kept:
            entry.update({"status": "unreachable", "strokes": 0})
            if share >= FACE_MIN_REACH:
                entry["reason"] = (f"a wall steeper than faceable from above, reached {100 * share:.0f} % "
                                   f"(< {100 * WALL_MIN_REACH:.0f} %): it would be left painted in part")
            log.info("faces: side face at %.0f deg (%d points) left out: the arm reaches %.0f %% of its spray "
                     "waypoints", f.azimuth_deg, f.n_points, 100 * share)
            continue
        entry.update({"status": "planned", "strokes": len(kept)})
        planned.append((f, kept))
        first_info = first_info or tp.info
    if not planned:
        if top_tp is None:
            assert top_error is not None
            raise top_error
        assert top_tp.info is not None
        return replace(top_tp, info=replace(top_tp.info, faces=tuple(entries)))
    strokes: list[Stroke3D] = []
    if top_tp is not None:
        strokes, _ = strokes_of(top_tp)
    for _, part in planned:
        # each face's lines after the ones before: a lift between faces, none added inside one
        base = 1 + max((st.line for st in strokes), default=-1)
        part = [replace(st, line=st.line + base) for st in part]
        if strokes:
            # enter the face at the end nearest to where the path is
            here = strokes[-1].tcp_positions(cov.standoff)[-1]
            start = part[0].tcp_positions(cov.standoff)[0]
            end = part[-1].tcp_positions(cov.standoff)[-1]
            if np.linalg.norm(end - here) < np.linalg.norm(start - here):
                part = _reversed(part, flip_roll=not cov.keep_roll)
        strokes.extend(part)
    if cov.keep_roll:
        strokes = keep_roll(strokes)
    # the layout facts of the top raster (without one, of the first face's), the faces added
    base_info = top_tp.info if top_tp is not None else first_info
    # each stroke's ends left without a lead, by its index in the joined path (the timing's to check)
    ends: tuple[dict[str, Any], ...] = tuple(
        {"stroke": k, "line": int(st.line), "end": end, "samples": int(n),
         "length_m": round(float(n * (st.step if st.step > 0 else _mean_step(st))), 4)}
        for k, st in enumerate(strokes) for end, n in (("start", st.unled[0]), ("end", st.unled[1])) if n)
    if ends:
        log.info("faces: %d stroke ends cut on the part have no lead the arm reaches (the timing passes them dry "
                 "where the arm would crawl there)", len(ends))
    info = None if base_info is None else replace(
        base_info, raster_plane=base_info.raster_plane if top_tp is not None else "faces", n_strokes=len(strokes),
        faces=tuple(entries), ends_without_lead=ends)
    out = assemble(strokes, standoff=cov.standoff, approach_distance=cov.approach_distance, info=info)
    if model:
        # spray-off via points the arm cannot reach are left out here (the IK would spend seconds on
        # each before leaving it out); the moves around them are checked and re-planned in joint space
        free = out.stroke < 0
        drop = np.zeros(len(out), bool)
        drop[free] = ~reached(model, out.poses[free], world)
        if drop.any():
            log.info("faces: %d of %d spray-off via points out of reach left out", drop.sum(), free.sum())
            out = _without(out, drop)
    log.info("coverage: %d faces planned (%d side), %d strokes, %d waypoints",
             len(planned) + (top_tp is not None), len(planned), len(strokes), len(out))
    return out


def _poses(st: Stroke3D, standoff: float) -> np.ndarray:
    """(n, 4, 4) tcp poses of a stroke: ``standoff`` out from its surface points, its rotations."""
    t = np.repeat(np.eye(4)[None], len(st.surface_point), axis=0)
    t[:, :3, :3] = st.rotation
    t[:, :3, 3] = st.tcp_positions(standoff)
    return t

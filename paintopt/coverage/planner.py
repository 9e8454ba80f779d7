"""``plan(cloud, coverage, spray) -> ToolPath``: raster coverage of a scanned surface.

Steps: raster plane and footprint grid (:mod:`.footprint`) -> parallel segments over the
footprint at the surface spacing ``spray.width * (1 - coverage.overlap)`` (:mod:`.raster`) ->
each segment lifted onto the surface, run forward, resampled uniformly by 3D arc length, its
trace fitted and the normals made perpendicular to it (here) -> ``coverage.modifiers`` in order
(:mod:`.modify`; by default snake order, lead-in/out on the extrapolated tangent, the spray axis
fitted smoothly over the whole stroke) -> the floor and clearance cuts -> the modifiers that run
after them (``keep_roll``) -> transitions, approach and retreat (:mod:`.order`) after each.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from paintopt._arrays import true_runs
from paintopt.coverage.footprint import Footprint, RasterFrame, build_footprint, raster_frame, resolve_raster_plane
from paintopt.coverage.modify import LeadInOut, PathInProgress, build_modifiers
from paintopt.coverage.order import tool_frames
from paintopt.coverage.raster import (
    Layout,
    Segment,
    axes,
    extents,
    layout,
    min_width_angle,
    principal_angle,
    wrap_half_turn,
)
from paintopt.coverage.smooth import edge_weights, smooth_points, trace_tangents
from paintopt.coverage.surface import SurfaceModel
from paintopt.exceptions import CoverageError
from paintopt.problem import CoverageSettings, Problem, SpraySettings
from paintopt.types import (
    ClearanceCut,
    Cloud,
    DirectionChoice,
    PathInfo,
    Stroke3D,
    ToolPath,
    WidenedStroke,
    as_vec3,
)

log = logging.getLogger(__name__)

MIN_POINTS = 50
#: a surface whose normal points down by more than this [deg] is left out unless coverage.allow_upward
UPWARD_TOLERANCE_DEG = 5.0
#: the nozzle stays this far above the floor_z given to :func:`plan` [m]
FLOOR_CLEARANCE = 0.02
_POINT_SMOOTHING = 1.0  # smoothing length of the surface points along a stroke, in steps
_POINT_SMOOTHING_MIN = 0.01  # [m] and at least this: a fine spacing must not pass scan noise on


def stroke_spacing(width: float, overlap: float) -> float:
    """Distance between neighbouring strokes on the surface [m]: ``width * (1 - overlap)``."""
    if not 0.0 <= overlap < 1.0:
        raise CoverageError(f"coverage.overlap: must be in [0, 1), got {overlap!r}")
    return width * (1.0 - overlap)


def _check_cloud(cloud: Cloud) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cloud's usable points and unit normals, and the (N,) mask of which they are."""
    pts = np.asarray(cloud.points, float)
    nrm = np.asarray(cloud.normals, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or nrm.shape != pts.shape:
        raise CoverageError(f"cloud: points {pts.shape} and normals {nrm.shape} must both be (N, 3)")
    if len(pts) < MIN_POINTS:
        raise CoverageError(f"cloud too small: {len(pts)} points, need at least {MIN_POINTS} to lay a path")
    ok = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
    length = np.linalg.norm(nrm, axis=1)
    ok &= length > 1e-9
    if ok.sum() < MIN_POINTS:
        raise CoverageError(f"cloud too small: {ok.sum()} points with finite points and normals")
    if not ok.all():
        log.warning("coverage: ignoring %d points with non-finite coordinates or normals", (~ok).sum())
    return pts[ok], nrm[ok] / length[ok, None], ok


def _median_spacing(points: np.ndarray, tree: cKDTree, rng: np.random.Generator) -> float:
    sub = points if len(points) <= 1000 else points[rng.choice(len(points), 1000, replace=False)]
    d, _ = tree.query(sub, k=2)
    return float(np.median(d[:, 1]))


def _choose_layout(fp, uv, nrm, frame, coverage: CoverageSettings, **kw) -> tuple[Layout, DirectionChoice]:
    if coverage.direction != "auto":
        ang = wrap_half_turn(math.radians(float(coverage.direction)))
        lay = layout(fp, ang, uv, nrm, frame, **kw)
        return lay, DirectionChoice(mode="fixed")
    major = principal_angle(fp)
    narrow = min_width_angle(fp)
    angles = [major, wrap_half_turn(major + math.pi / 2)]
    if min(abs(wrap_half_turn(narrow - a)) for a in angles) > math.radians(0.5):
        angles += [narrow, wrap_half_turn(narrow + math.pi / 2)]
    cands = [layout(fp, a, uv, nrm, frame, **kw) for a in angles]
    # fewest strokes, then fewest lines; ties go to the earlier candidate (the principal axis:
    # the hull's narrow side only wins when it saves a stroke, e.g. on a skewed or L shape); none is
    # not fewest (a part smaller than the spacing: lines along its diagonal can miss it)
    best = min(range(len(cands)),
               key=lambda i: (not cands[i].segments, len(cands[i].segments), len(cands[i].offsets), i))
    info = DirectionChoice(
        mode="auto",
        candidates_deg=tuple(math.degrees(c.angle) for c in cands),
        candidate_strokes=tuple(len(c.segments) for c in cands),
    )
    return cands[best], info


def _bridge(values: np.ndarray, s: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Replace rows of ``values`` at samples off the footprint between two on-footprint samples
    (a hole sprayed over) by linear interpolation in ``s``: the path crosses the hole on the
    surface's span, not down onto whatever the scan saw through it."""
    inn = np.flatnonzero(inside)
    if len(inn) < 2 or inside[inn[0] : inn[-1] + 1].all():
        return values
    gap = np.zeros(len(s), bool)
    gap[inn[0] : inn[-1] + 1] = ~inside[inn[0] : inn[-1] + 1]
    out = values.copy()
    order = np.argsort(s[inn])
    for c in range(values.shape[1]):
        out[gap, c] = np.interp(s[gap], s[inn][order], values[inn, c][order])
    return out


def _lift_segments(
    segments: list[Segment], lay: Layout, surf: SurfaceModel, fp: Footprint, coverage: CoverageSettings
) -> list[Stroke3D]:
    """Each 2D segment -> a Stroke3D run from s0 to s1: on the surface, uniform in 3D arc length,
    its trace fitted and the normals made perpendicular to it; no leads, the axis not smoothed
    (the modifiers' work)."""
    a, b = axes(lay.angle)
    ps = coverage.point_spacing
    step = ps / 2.0  # chords this short measure arc length to ~1e-4 on any radius > 10 ps
    # pass 1: dense samples of every segment, lifted roughly in one batch, to measure 3D arc length
    dense_s, counts = [], []
    for seg in segments:
        n = max(2, int(math.ceil(seg.length / step)) + 1)
        dense_s.append(np.linspace(seg.s0, seg.s1, n))
        counts.append(n)
    ts = np.concatenate([np.full(c, seg.t) for c, seg in zip(counts, segments, strict=True)])
    hs = np.concatenate([np.full(c, seg.h) for c, seg in zip(counts, segments, strict=True)])
    ss = np.concatenate(dense_s)
    uv_dense = ss[:, None] * a + ts[:, None] * b
    p_dense = surf.rough(uv_dense, hs)
    in_dense = fp.contains(uv_dense)
    def resample(s_list: list[np.ndarray], pts: np.ndarray, inside: np.ndarray) -> tuple[list, list]:
        out_s, out_counts = [], []
        start = 0
        for s in s_list:
            n = len(s)
            p = _bridge(pts[start : start + n], s, inside[start : start + n])
            start += n
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            m = max(2, int(math.ceil(arc[-1] / ps - 1e-9)) + 1)
            out_s.append(np.interp(np.linspace(0.0, arc[-1], m), arc, s))
            out_counts.append(m)
        return out_s, out_counts

    def lift(s_list: list[np.ndarray], counts: list[int]) -> tuple[np.ndarray, ...]:
        t_all = np.concatenate([np.full(c, seg.t) for c, seg in zip(counts, segments, strict=True)])
        h_all = np.concatenate([np.full(c, seg.h) for c, seg in zip(counts, segments, strict=True)])
        s_all = np.concatenate(s_list)
        uv_all = s_all[:, None] * a + t_all[:, None] * b
        return s_all, uv_all, *surf.project(uv_all, h_all), fp.contains(uv_all)

    # pass 2: resample each at uniform arc length, project; pass 3: once more by the projected
    # points' arc (the rough lift's arc comes out long where its guess is noisy: steep, sparse)
    new_s, new_counts = resample(dense_s, p_dense, in_dense)
    ss, uv_final, points, normals, in_final = lift(new_s, new_counts)
    new_s, new_counts = resample(new_s, points, in_final)
    ss, uv_final, points, normals, in_final = lift(new_s, new_counts)

    out: list[Stroke3D] = []
    start = 0
    dir3 = a[0] * surf.frame.e_u + a[1] * surf.frame.e_v
    for seg, m in zip(segments, new_counts, strict=True):
        sl = slice(start, start + m)
        start += m
        p = _bridge(points[sl], ss[sl], in_final[sl])
        nrm = _bridge(normals[sl], ss[sl], in_final[sl])
        # the mean step of the on-part samples (the leads are cut into as near that as fits)
        step = max(float(np.linalg.norm(np.diff(p, axis=0), axis=1).mean()), 1e-9) if m > 1 else coverage.point_spacing
        # the trace, robustly: the fit right at an edge is pulled toward the wall by millimetres
        p = smooth_points(
            p,
            edge_weights(in_final[sl], step, 0.0),
            step=step,
            smoothing=max(_POINT_SMOOTHING * step, _POINT_SMOOTHING_MIN),
        )
        # the normal made perpendicular to the trace: its tilt along the stroke from the
        # positions (accurate to the edge), only its tilt across from the (edge-bent) normals
        if m > 2:
            tan = trace_tangents(p, step=step, smoothing=coverage.axis_smoothing)
            nrm = nrm - (nrm * tan).sum(axis=1, keepdims=True) * tan
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        travel = np.gradient(p, axis=0) if m > 1 else np.zeros_like(p)
        # a degenerate step (repeated point) travels along the raster direction instead
        heading = dir3.copy()
        still = np.linalg.norm(travel, axis=1) < 1e-9
        travel[still] = heading
        out.append(Stroke3D(surface_point=p, surface_normal=nrm, rotation=tool_frames(nrm, travel),
                            lead=np.zeros(m, bool), line=seg.line, inside=in_final[sl].copy(), step=step,
                            heading=heading))
    return out


def _keep_above(strokes: list[Stroke3D], z_min: float, standoff: float) -> list[Stroke3D]:
    """Each stroke cut to its longest run of samples whose TCP (``standoff`` back along the spray
    axis) is at least ``z_min`` [m] high: the ends of strokes that curve down a body's side
    toward the table."""
    out = []
    for st in strokes:
        tcp_z = st.surface_point[:, 2] - standoff * st.rotation[:, 2, 2]
        ok = tcp_z >= z_min
        if ok.all():
            out.append(st)
            continue
        if not ok.any():
            log.info("coverage: stroke on line %d dropped: its nozzle would be under z = %.3f m", st.line, z_min)
            continue
        a, b = max(true_runs(ok), key=lambda r: r[1] - r[0])
        sl = slice(a, b)
        if b - a < 2:
            continue
        log.info("coverage: stroke on line %d cut to samples %d-%d of %d (nozzle under z = %.3f m beyond)",
                 st.line, sl.start, sl.stop, len(ok), z_min)
        out.append(st.sliced(sl))
    return out


def _keep_clear(strokes: list[Stroke3D], tree: cKDTree, points: np.ndarray, clearance: float,
                standoff: float) -> tuple[list[Stroke3D], list[ClearanceCut]]:
    """Each stroke cut where its TCP would come closer than ``clearance`` [m] to a scanned point
    (a concave corner or a neighbouring wall in front of the nozzle): the runs that stay clear
    become strokes of their own, lifted off between them. Returns the strokes and one record per
    cut (line, samples left out, xyz of the closest approach)."""
    out: list[Stroke3D] = []
    cuts: list[ClearanceCut] = []
    for st in strokes:
        tcp = st.surface_point + standoff * st.surface_normal
        d, j = tree.query(tcp)
        ok = d >= clearance
        if ok.all():
            out.append(st)
            continue
        worst = int(np.argmin(d))
        cuts.append(ClearanceCut(line=int(st.line), samples=int((~ok & ~st.lead).sum()),
                                 leads=int((~ok & st.lead).sum()), tcp=as_vec3(np.round(tcp[worst], 4)),
                                 nearest_point=as_vec3(np.round(points[j[worst]], 4)), distance=float(d[worst])))
        first = True
        for a, b in true_runs(ok):
            if b - a < 2 or st.lead[a:b].all():
                continue
            sl = slice(a, b)
            out.append(replace(st.sliced(sl), lift_before=st.lift_before or not first))
            first = False
    if cuts:
        log.info("coverage: %d strokes cut where the nozzle would come within %.0f mm of the surface "
                 "(%d spray samples, %d lead samples left out)", len(cuts), 1e3 * clearance,
                 sum(c.samples for c in cuts), sum(c.leads for c in cuts))
    return out, cuts


def plan(
    cloud: Cloud,
    coverage: CoverageSettings,
    spray: SpraySettings,
    *,
    rng: np.random.Generator | None = None,
    floor_z: float | None = None,
    tcp_clearance: float | None = None,
    frame: RasterFrame | None = None,
    region: np.ndarray | None = None,
    line_shifts: Sequence[float] | None = None,
) -> ToolPath:
    """Raster coverage path over the scanned surface.

    Args:
        cloud: the part's surface (world frame, outward unit normals).
        coverage: stroke layout settings (``problem.coverage``).
        spray: spray pattern settings; ``spray.width`` [m] sets the stroke spacing.
        rng: only for subsampling when estimating the cloud's point spacing (default seed 0).
        floor_z: [m] the top of what the part rests on (table or ground): surface points whose
            nozzle position (``standoff`` out along the normal) would be below it are left out of
            the footprint (the side of a body close to the table).
        tcp_clearance: [m] the TCP keeps at least this distance from every scanned point; strokes
            are cut where it would not (``info.clearance_cuts`` says where). See
            :func:`plan_for_problem` for the value a solve uses.
        frame: the raster plane to lay the strokes in, instead of ``coverage.raster_plane``'s
            (one face of a part, :mod:`paintopt.coverage.faces`).
        region: (N,) bool over the cloud's points: only these may make the footprint (the
            surface fits still use every point).
        line_shifts: (L,) arc-length shift of each raster line across the strokes [m], one per
            line of the layout chosen without them (:func:`~paintopt.coverage.raster.line_offsets`;
            the film-in-the-loop spacing, :mod:`paintopt.paint.spacing`); None: equal steps.

    Returns:
        ToolPath: approach, strokes (with lead-in/out), transitions, retreat. ``info`` holds the
        raster frame, chosen direction, spacing and footprint facts.

    Raises:
        CoverageError: cloud too small or malformed, empty footprint, a part smaller than the
            spray pattern, no stroke left after filtering.
    """
    t_start = time.perf_counter()
    rng = rng if rng is not None else np.random.default_rng(0)
    pts, nrm, usable = _check_cloud(cloud)
    spacing = stroke_spacing(spray.width, coverage.overlap)
    if frame is None:
        plane_mode = resolve_raster_plane(pts, nrm, coverage.raster_plane)
        frame = raster_frame(pts, nrm, plane_mode)
    else:
        plane_mode = "given"
    facing = nrm @ frame.normal >= math.cos(math.radians(coverage.max_surface_tilt))
    if region is not None:
        region = np.asarray(region, bool)
        if region.shape != usable.shape:
            raise CoverageError(f"region: {region.shape} values for a cloud of {len(usable)} points")
        facing &= region[usable]
    if not coverage.allow_upward:
        # a surface facing down would have the gun spray upward, under the part: only if asked
        facing &= nrm[:, 2] >= -math.sin(math.radians(UPWARD_TOLERANCE_DEG))
    if floor_z is not None:
        facing &= pts[:, 2] + coverage.standoff * nrm[:, 2] >= floor_z + FLOOR_CLEARANCE
    if facing.sum() < MIN_POINTS:
        raise CoverageError(
            f"cloud too small: {facing.sum()} of {len(pts)} points face the raster plane ({plane_mode}, normal "
            f"{np.round(frame.normal, 2).tolist()}) "
            f"within coverage.max_surface_tilt ({coverage.max_surface_tilt:g} deg)"
            f"{'' if floor_z is None else ' with the nozzle above the table'}: the scan sees sides, not a surface "
            "to paint from there"
        )
    if not facing.all():
        log.debug("coverage: %d wall points (tilt > %g deg) left out of the footprint", (~facing).sum(),
                  coverage.max_surface_tilt)
    # the footprint from the points facing the raster plane; the surface fits use every point
    # (so fits at the footprint's edge still see both sides; their crease test drops real walls)
    uv = frame.to_plane(pts[facing])
    res = coverage.grid_resolution
    tree3 = cKDTree(pts, balanced_tree=False, compact_nodes=False)
    d_nn = _median_spacing(pts, tree3, rng)
    closing = coverage.closing_radius if coverage.closing_radius is not None else max(2.5 * d_nn, res)
    min_hole = coverage.min_hole_diameter if coverage.min_hole_diameter is not None else 0.5 * spray.width
    fp = build_footprint(uv, res=res, closing_radius=closing, min_hole_diameter=min_hole)
    if not fp.grid.any():
        raise CoverageError("footprint empty: no cloud point falls in the raster plane grid")
    major = principal_angle(fp)
    (s_lo, s_hi), (t_lo, t_hi) = extents(fp, major)
    if max(s_hi - s_lo, t_hi - t_lo) < spray.width:
        if region is not None:  # a face of a larger part: the strokes beside it spray over it
            raise CoverageError(
                f"spray width larger than the face: spray.width {spray.width:g} m, face footprint "
                f"{s_hi - s_lo:.3f} x {t_hi - t_lo:.3f} m; left to the strokes beside it"
            )
        # a whole part that small: one line over it (with its leads) paints it
        log.info("coverage: the part's footprint (%.3f x %.3f m) is narrower than the spray (%g m)",
                 s_hi - s_lo, t_hi - t_lo, spray.width)
    modifiers = build_modifiers(coverage)
    # gaps the leads of the pieces either side would overlap over are sprayed over; no leads, no such gap
    merge_gap = 0.0
    if any(isinstance(m, LeadInOut) for m in modifiers):
        merge_gap = coverage.lead_in + (coverage.lead_in if coverage.lead_out is None else coverage.lead_out)
    lay, dir_info = _choose_layout(
        fp, uv, nrm[facing], frame, coverage, spacing=spacing, merge_gap=merge_gap,
        min_length=coverage.min_stroke_length, heights=(pts[facing] - frame.origin) @ frame.normal,
    )
    if line_shifts is not None:
        # the direction as chosen at equal steps; then its lines moved
        lay = layout(fp, lay.angle, uv, nrm[facing], frame, spacing=spacing, merge_gap=merge_gap,
                     min_length=coverage.min_stroke_length, heights=(pts[facing] - frame.origin) @ frame.normal,
                     shifts=np.asarray(line_shifts, dtype=float))
    if not lay.segments:
        raise CoverageError(
            f"no stroke longer than coverage.min_stroke_length ({coverage.min_stroke_length:g} m) fits the footprint"
        )
    surf = SurfaceModel.build(
        pts, nrm, frame, radius=coverage.normal_smoothing_radius, projection=coverage.projection, tree3=tree3,
        guess_mask=facing,
    )
    # every stroke run forward, the lines in turn, the pieces of a line along it: the order and
    # everything after the lift are the modifiers' (coverage.modifiers)
    raster = sorted(lay.segments, key=lambda sg: (sg.line, sg.s0))
    strokes = _lift_segments(raster, lay, surf, fp, coverage)
    a2, _ = axes(lay.angle)
    info = PathInfo(
        raster_origin=as_vec3(frame.origin),
        raster_normal=as_vec3(frame.normal),
        raster_plane=plane_mode,
        raster_e_u=as_vec3(frame.e_u),
        direction_deg=math.degrees(lay.angle),
        direction=as_vec3(a2[0] * frame.e_u + a2[1] * frame.e_v),
        direction_choice=dir_info,
        spacing=float(spacing),
        line_offsets=tuple(float(v) for v in lay.offsets),
        n_lines=int(len({s.line for s in lay.segments})),
        n_strokes=len(strokes),
        footprint_area=float(fp.area),
        footprint_holes=int(fp.n_holes),
        footprint_filled_holes=int(fp.n_filled_holes),
        closing_radius=float(closing),
        cloud_spacing=float(d_nn),
        projection=coverage.projection,
    )
    path = PathInProgress(strokes, standoff=coverage.standoff, approach_distance=coverage.approach_distance,
                          info=info)
    for mod in (m for m in modifiers if not m.after_cuts):
        path.apply(mod)
    strokes = path.strokes
    n_before = len(strokes)
    if floor_z is not None:
        strokes = _keep_above(strokes, floor_z + FLOOR_CLEARANCE, coverage.standoff)
        if not strokes:
            raise CoverageError(f"every stroke would put the nozzle under the table top (z = {floor_z:g} m)")
    cuts: list[ClearanceCut] = []
    if tcp_clearance is not None:
        strokes, cuts = _keep_clear(strokes, tree3, pts, tcp_clearance, coverage.standoff)
        if not strokes:
            raise CoverageError(
                f"every stroke would bring the nozzle within {1e3 * tcp_clearance:.0f} mm of the surface "
                f"(first at {list(cuts[0].tcp)}, {1e3 * cuts[0].distance:.0f} mm from the point "
                f"{list(cuts[0].nearest_point)}): the part has no surface open to the nozzle at coverage.standoff"
            )
    if len(strokes) != n_before or any(a is not b for a, b in zip(strokes, path.strokes, strict=True)):
        path.strokes = strokes
    widened = tuple(WidenedStroke(i, st.line, *st.widened) for i, st in enumerate(strokes) if st.widened is not None)
    path.set_info(replace(path.info or info, n_strokes=len(strokes), clearance_cuts=tuple(cuts),
                          axis_smoothing_widened=widened))
    for mod in (m for m in modifiers if m.after_cuts):
        path.apply(mod)
    tp = path.tool_path
    log.info(
        "coverage: %d strokes on %d lines at %.1f deg, %d waypoints, spacing %.3f m (%.1f ms)",
        len(path.strokes), info.n_lines, info.direction_deg, len(tp), spacing, 1e3 * (time.perf_counter() - t_start),
    )
    return tp


def plan_for_problem(cloud: Cloud, problem: Problem, *, robot: Any = None, world: Any = None,
                     line_shifts: Sequence[float] | None = None) -> ToolPath:
    """:func:`plan` with what the rest of a solve needs of the path: nozzles above the table or
    ground, and (with collisions checked) TCPs clear of the part by the nozzle's required
    distance (``coverage.standoff - ik.collision.nozzle_margin``) plus ``ik.collision.part_cell``,
    how far the collision solid may reach beyond the scanned surface.

    With ``coverage.faces`` other than ``single`` the surface is segmented into faces by normal
    direction and each gets its own raster (:func:`paintopt.coverage.faces.plan_faces`; ``robot`` and
    ``world``, the solve's arm and collision world, spare it loading and building its own).
    ``line_shifts``: the top raster's line shifts [m] (see :func:`plan`; side faces keep theirs)."""
    sc = problem.scene
    floor = sc.table.height if sc.table.enabled else (sc.ground.z if sc.ground.enabled else None)
    col = problem.ik.collision
    clearance = None
    if col.enabled:
        clearance = max(problem.coverage.standoff - col.nozzle_margin, 0.0) + col.part_cell
    if problem.coverage.faces != "single":
        from paintopt.coverage.faces import plan_faces

        return plan_faces(cloud, problem, floor_z=floor, tcp_clearance=clearance, robot=robot, world=world,
                          line_shifts=line_shifts)
    return plan(cloud, problem.coverage, problem.spray, floor_z=floor, tcp_clearance=clearance,
                line_shifts=line_shifts)

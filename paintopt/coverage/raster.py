"""Parallel strokes over the footprint, in the raster plane.

A raster direction ``angle`` gives stroke coordinates ``s`` (along the strokes, direction
``a = cos(angle) e_u + sin(angle) e_v``) and ``t`` (across, ``b = normal x a``). Stroke lines are
placed at constant ``t``; their spacing is measured ON THE SURFACE: the across-stroke arc length
``A(t) = integral of sqrt(1 + (dh/dt)^2) dt`` is estimated from the cloud normals (binned by ``t``,
slope capped at 4:1), and lines sit at equal steps of ``A`` centred on the part, so a drum seen
from above gets strokes closer together (in the plane) on its sloping sides. This assumes the
across-stroke slope does not change much along a stroke (true for a drum with strokes along its
axis, a sine panel with strokes along its crests' normal plane, any developable part).
The arc is measured between the outermost footprint cell centres and ``n = ceil(A / spacing)``
lines are centred on it, so the outermost lines are at most ``spacing / 2`` (+ half a cell) inside
the part's edge: with any overlap the spray (half-width ``width / 2``) reaches past the edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from paintopt.coverage.footprint import Footprint, RasterFrame

_MIN_COS = 0.25  # steeper than this (76 deg) counts as 76 deg when measuring spacing


@dataclass(frozen=True)
class Segment:
    """One stroke in the raster plane: line ``line`` at offset ``t``, from ``s0`` to ``s1`` (s0 < s1) [m]."""

    line: int
    t: float
    s0: float
    s1: float

    @property
    def length(self) -> float:
        return self.s1 - self.s0


@dataclass(frozen=True)
class Layout:
    """A raster: direction [rad], line offsets (L,) [m] and the segments over the footprint."""

    angle: float
    offsets: np.ndarray
    segments: tuple[Segment, ...]


def axes(angle: float) -> tuple[np.ndarray, np.ndarray]:
    """2D unit vectors (a along, b across) of the raster at ``angle`` [rad] in (u, v)."""
    a = np.array([math.cos(angle), math.sin(angle)])
    return a, np.array([-a[1], a[0]])


def principal_angle(fp: Footprint) -> float:
    """Angle [rad] of the footprint's major principal axis in (u, v), in (-pi/2, pi/2]."""
    c = fp.cell_centers()
    if len(c) < 3:
        return 0.0
    _, vecs = np.linalg.eigh(np.cov((c - c.mean(axis=0)).T))
    major = vecs[:, 1]
    ang = math.atan2(major[1], major[0])
    return wrap_half_turn(ang)


def min_width_angle(fp: Footprint) -> float:
    """Angle [rad] of the convex-hull edge across which the footprint is narrowest (rotating
    calipers): strokes along it need the fewest lines. Exact for a rectangle, holes or not."""
    from scipy.spatial import ConvexHull, QhullError

    c = fp.cell_centers()
    try:
        hull = c[ConvexHull(c).vertices]
    except (QhullError, ValueError):
        return principal_angle(fp)
    edges = np.roll(hull, -1, axis=0) - hull
    ang = np.arctan2(edges[:, 1], edges[:, 0])
    normals = np.stack([-np.sin(ang), np.cos(ang)], axis=1)
    proj = hull @ normals.T  # (V, E)
    width = proj.max(axis=0) - proj.min(axis=0)
    return wrap_half_turn(float(ang[int(np.argmin(width))]))


def wrap_half_turn(angle: float) -> float:
    """Stroke lines have no sign: map an angle [rad] to (-pi/2, pi/2]."""
    a = (angle + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if math.isclose(a, -math.pi / 2) else a


def extents(fp: Footprint, angle: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(s_min, s_max), (t_min, t_max) of the footprint's cells (cell edges included) [m]."""
    a, b = axes(angle)
    c = fp.cell_centers()
    s, t = c @ a, c @ b
    h = 0.5 * fp.res * (abs(a[0]) + abs(a[1]))  # half a cell's extent along a rotated axis
    g = 0.5 * fp.res * (abs(b[0]) + abs(b[1]))
    return (float(s.min() - h), float(s.max() + h)), (float(t.min() - g), float(t.max() + g))


def line_offsets(
    fp: Footprint, angle: float, uv: np.ndarray, normals: np.ndarray, frame: RasterFrame, spacing: float
) -> np.ndarray:
    """Offsets t (L,) [m] of the stroke lines, ``spacing`` apart measured on the surface.

    Args:
        uv: (N, 2) plane coordinates of the cloud; normals: (N, 3) its unit normals.
        spacing: across-stroke distance on the surface [m].
    """
    _, b2 = axes(angle)
    # between the outermost cell centres: a cell overhangs the true edge by up to half a cell,
    # so this is the part's width to within res / 2 on either side
    t_cells = fp.cell_centers() @ b2
    t_lo, t_hi = float(t_cells.min()), float(t_cells.max())
    b3 = b2[0] * frame.e_u + b2[1] * frame.e_v
    t_pts = uv @ b2
    nc = np.maximum(np.abs(normals @ frame.normal), _MIN_COS)
    nb = normals @ b3
    slope = np.minimum(np.abs(nb) / nc, math.sqrt(1 / _MIN_COS**2 - 1))
    factor = np.sqrt(1.0 + slope**2)
    if t_hi - t_lo < 1e-9:
        return np.array([t_lo])
    n_bins = max(1, int(math.ceil((t_hi - t_lo) / fp.res)))
    edges = np.linspace(t_lo, t_hi, n_bins + 1)
    which = np.clip(np.searchsorted(edges, t_pts, side="right") - 1, 0, n_bins - 1)
    count = np.bincount(which, minlength=n_bins)
    total = np.bincount(which, weights=factor, minlength=n_bins)
    per_bin = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    if np.isnan(per_bin).all():
        per_bin[:] = 1.0
    else:
        # bins without points (holes, gaps): the nearest bins' factor
        ok = np.flatnonzero(~np.isnan(per_bin))
        per_bin = np.interp(np.arange(n_bins), ok, per_bin[ok])
    arc = np.concatenate([[0.0], np.cumsum(per_bin * np.diff(edges))])
    total_arc = arc[-1]
    n = max(1, int(math.ceil(total_arc / spacing - 1e-9)))
    targets = 0.5 * (total_arc - (n - 1) * spacing) + spacing * np.arange(n)
    return np.interp(targets, arc, edges)


def segments_on_lines(
    fp: Footprint,
    angle: float,
    offsets: np.ndarray,
    *,
    merge_gap: float,
    min_length: float,
) -> tuple[Segment, ...]:
    """Where each stroke line runs over the footprint, split at holes.

    Args:
        merge_gap: gaps along a line up to this long are sprayed over [m] (the lead-out of one
            piece and the lead-in of the next would overlap there anyway).
        min_length: pieces shorter than this are dropped [m].
    """
    a, b = axes(angle)
    (s_lo, s_hi), _ = extents(fp, angle)
    step = 0.5 * fp.res
    s = np.arange(s_lo - step, s_hi + 2 * step, step)
    uv = s[None, :, None] * a + offsets[:, None, None] * b  # (L, S, 2)
    inside = fp.contains(uv)
    padded = np.pad(inside, ((0, 0), (1, 1)))
    d = np.diff(padded.astype(np.int8), axis=1)
    out: list[Segment] = []
    for k in range(len(offsets)):
        starts = np.flatnonzero(d[k] == 1)
        ends = np.flatnonzero(d[k] == -1) - 1
        # the edge lies between the last sample inside and the first outside
        s0 = s[starts] - 0.5 * step
        s1 = s[ends] + 0.5 * step
        if len(s0) == 0:
            continue
        keep0, keep1 = [s0[0]], [s1[0]]
        for lo, hi in zip(s0[1:], s1[1:]):
            if lo - keep1[-1] <= merge_gap:
                keep1[-1] = hi
            else:
                keep0.append(lo)
                keep1.append(hi)
        for lo, hi in zip(keep0, keep1):
            if hi - lo >= max(min_length, 1e-9):
                out.append(Segment(line=k, t=float(offsets[k]), s0=float(lo), s1=float(hi)))
    return tuple(out)


def layout(
    fp: Footprint,
    angle: float,
    uv: np.ndarray,
    normals: np.ndarray,
    frame: RasterFrame,
    *,
    spacing: float,
    merge_gap: float,
    min_length: float,
) -> Layout:
    """The raster at ``angle`` [rad]: line offsets and their segments over the footprint."""
    offsets = line_offsets(fp, angle, uv, normals, frame, spacing)
    segs = segments_on_lines(fp, angle, offsets, merge_gap=merge_gap, min_length=min_length)
    return Layout(angle=angle, offsets=offsets, segments=segs)

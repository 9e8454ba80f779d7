"""The spray axis along one stroke, smooth enough to be painted at constant speed.

The gun moves at constant TCP speed ``v`` while spraying (lead-in and lead-out included), so an
axis that turns by ``theta(s)`` along the path [rad, s in m] asks the wrist for an angular
acceleration ``v^2 theta''(s)``: a kink of a few degrees between two 1 cm waypoints is already
far beyond a UR5's joint accelerations. The scanned normals are noisy and, within a few cm of
an edge (part rim, hole, crease), bent toward the other side. So the axis of a stroke is not the
per-point normal but a penalised fit over the whole stroke (leads included):

    minimise  sum_i w_i |z_i - n_i|^2  +  lam sum_i |z_{i-1} - 2 z_i + z_{i+1}|^2

(a Whittaker smoother of order 2; ``lam = (axis_smoothing / step)^4``, so detail shorter than
about ``2 pi axis_smoothing`` is smoothed away and linear trends pass unchanged). Lead points
carry no data (``w = 0``): the axis carries the turn it has at the part's edge straight on
along each lead (the natural end of the smoother), so the turn rate never jumps while spraying;
on a flat part the leads keep the edge's orientation. Within ``edge_zone`` of an on-part end
(and of a gap sprayed over) the weights ramp down to nearly zero: the interior's trend is
extrapolated there. A few Cauchy re-weightings drop the remaining outliers. Last, a
forward-backward pass caps the turn between neighbours at ``max_axis_turn_rate``.

Before that fit the planner makes each normal perpendicular to the stroke's smoothed surface
trace (:func:`trace_tangents`): the trace is accurate up to the edge, so the normal's tilt along
the stroke, where the edge bending mostly is, comes from the positions.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solveh_banded

AXIS_ORDER = 2  # order of the differences penalised in the axis fit
_EPS_WEIGHT = 1e-3  # weight of a sample right at an edge (relative to an interior one)
_CAUCHY_DEG = 3.0  # [deg] residual at which a sample's weight is halved
_REWEIGHTS = 3
_END_STIFF = 100.0  # mu / lam for still_ends: the turn rate at that end is (nearly) zero
_POINT_INLIER = 5e-4  # [m] surface points off the smoothed trace by this have their weight halved


def edge_weights(inside: np.ndarray, step: float, edge_zone: float) -> np.ndarray:
    """(n,) data weights in [_EPS_WEIGHT, 1] for the on-part samples of one stroke.

    Args:
        inside: (n,) True where the sample lies on the footprint (False: a gap sprayed over,
            its normal interpolated, not measured).
        step: sample spacing [m];  edge_zone: [m] the ramp's length from an end or a gap.
    """
    n = len(inside)
    i = np.arange(n, dtype=float)
    d = np.minimum(i, n - 1 - i) * step
    out = np.flatnonzero(~np.asarray(inside, bool))
    if len(out):
        d = np.minimum(d, np.abs(i[:, None] - out[None, :]).min(axis=1) * step)
    if edge_zone <= 0:
        w = np.ones(n)
    else:
        w = np.clip(d / edge_zone, 0.0, 1.0) ** 2
    w[~np.asarray(inside, bool)] = 0.0
    return np.maximum(w, _EPS_WEIGHT)


def _penalty_bands(n: int, lam: float, mu: tuple[float, float], order: int = 2) -> np.ndarray:
    """Upper banded form (order + 1, n) of ``lam D^T D`` (D: the ``order``-th differences) plus
    ``mu[0]``, ``mu[1]`` times the squared first difference at the start, end.

    Built band by band in O(n order^2): ``(D^T D)[i, i+u] = sum_j c_j c_{j+u}`` over the rows
    of D that touch both columns (``c``: the difference's binomial coefficients)."""
    ab = np.zeros((order + 1, n))
    if n > order:
        c = np.diff(np.eye(order + 1), order, axis=0)[0]  # e.g. [1, -2, 1]
        rows = n - order  # row r of D has c at columns r .. r + order
        for u in range(order + 1):  # upper band u sits in row order - u, shifted right by u
            band = np.zeros(n - u)
            for j in range(order + 1 - u):
                band[j : j + rows] += c[j] * c[j + u]
            ab[order - u, u:] = lam * band
    for (i, j), w in zip(((0, 1), (n - 2, n - 1)), mu, strict=True):
        if n >= 2 and w:
            ab[order, i] += w
            ab[order, j] += w
            ab[order - 1, j] -= w  # the (i, i+1) entry of the first upper band
    return ab


def whittaker(
    values: np.ndarray, weight: np.ndarray, *, lam: float, mu: tuple[float, float] = (0.0, 0.0), order: int = 2
) -> np.ndarray:
    """Rows of ``values`` (n, d) smoothed: the minimiser of the functional in the module doc
    (with ``order``-th differences in the penalty)."""
    ab = _penalty_bands(len(values), lam, mu, order)
    ab[-1] += weight
    return solveh_banded(ab, weight[:, None] * values)


def rate_limit(z: np.ndarray, max_step: np.ndarray | float) -> np.ndarray:
    """Unit vectors (n, 3) with the angle between neighbours i, i+1 capped at ``max_step[i]``
    [rad] ((n-1,) or a scalar): a forward then a backward pass, each turning a vector toward its
    predecessor as far as needed."""
    z = z.copy()
    limit = np.broadcast_to(np.asarray(max_step, float), (max(len(z) - 1, 0),))
    if len(z) < 2:
        return z

    def toward(a: np.ndarray, b: np.ndarray, cap: float) -> np.ndarray:
        ang = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
        if ang <= cap:
            return b
        # slerp from a toward b by the cap
        perp = b - (a @ b) * a
        perp /= max(np.linalg.norm(perp), 1e-15)
        return math.cos(cap) * a + math.sin(cap) * perp

    def first_over(zz: np.ndarray, lim: np.ndarray) -> int:
        # the first neighbour pair turning more than its cap (-1: none): the passes below only
        # change samples from there on, so a stroke within the rate costs one vector test
        ang = np.arccos(np.clip((zz[1:] * zz[:-1]).sum(axis=1), -1.0, 1.0))
        over = np.flatnonzero(ang > lim)
        return int(over[0]) if len(over) else -1

    i0 = first_over(z, limit)
    if i0 < 0:
        return z
    for i in range(i0 + 1, len(z)):
        z[i] = toward(z[i - 1], z[i], limit[i - 1])
    i1 = first_over(z[::-1], limit[::-1])  # from the end: pair p is pair n - 2 - p
    if i1 < 0:
        return z
    for i in range(len(z) - 2 - i1, -1, -1):
        z[i] = toward(z[i + 1], z[i], limit[i])
    return z


def smooth_axis(
    normals: np.ndarray,
    weight: np.ndarray,
    *,
    step: float,
    smoothing: float,
    max_turn_rate: float,
    still_ends: tuple[bool, bool] = (False, False),
    steps: np.ndarray | None = None,
) -> np.ndarray:
    """Smoothed unit normals (n, 3) of one stroke, leads included.

    Args:
        normals: (n, 3) unit normal estimates (rows with ``weight == 0`` are ignored).
        weight: (n,) data weights: 0 on lead points, :func:`edge_weights` on the part.
        step: sample spacing along the stroke [m].
        smoothing: [m] the smoothing length (``coverage.axis_smoothing``).
        max_turn_rate: [rad/m] largest turn of the axis per metre of travel.
        still_ends: (start, end): no turn at that end (the far end of a lead).
        steps: (n-1,) the actual distances between neighbours [m] for the rate limit
            (default ``step`` each).
    """
    n = len(normals)
    if n < 2 or not (weight > 0).any():
        return normals
    lam = (smoothing / step) ** (2 * AXIS_ORDER)
    mu = (_END_STIFF * lam * still_ends[0], _END_STIFF * lam * still_ends[1])
    nrm = np.where(weight[:, None] > 0, normals, 0.0)
    w = weight.astype(float).copy()
    z = nrm
    for it in range(_REWEIGHTS + 1):
        z = whittaker(nrm, w, lam=lam, mu=mu, order=AXIS_ORDER)
        z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
        if it == _REWEIGHTS:
            break
        res = np.degrees(np.arccos(np.clip((z * nrm).sum(axis=1), -1.0, 1.0)))
        w = weight / (1.0 + (res / _CAUCHY_DEG) ** 2)
    return rate_limit(z, max_turn_rate * (step if steps is None else np.asarray(steps, float)))


def smooth_points(
    points: np.ndarray, weight: np.ndarray, *, step: float, smoothing: float, inlier: float = _POINT_INLIER
) -> np.ndarray:
    """Surface points (n, 3) of one stroke's part, robustly smoothed along it.

    The fits right at an edge are pulled toward the wall or the table beyond it (by millimetres):
    those samples get a low ``weight`` and, like any other point off the stroke's smooth trace
    by more than ``inlier`` [m], are re-weighted down (Cauchy), so the trace is extrapolated from
    its neighbours there. ``smoothing`` [m] is short: real curvature passes unchanged.
    """
    if len(points) < 3:
        return points
    lam = (smoothing / step) ** 4
    w = weight.astype(float).copy()
    out = points
    for it in range(_REWEIGHTS + 1):
        out = whittaker(points, w, lam=lam)
        if it == _REWEIGHTS:
            break
        res = np.linalg.norm(out - points, axis=1)
        w = weight / (1.0 + (res / inlier) ** 2)
    return out


def nozzle_speed_ratio(spots: np.ndarray, axis: np.ndarray, standoff: float) -> np.ndarray:
    """(n-1,) TCP speed / spray-spot speed between neighbours of a stroke whose nozzle stands
    ``standoff`` [m] back from each spot along the spray ``axis`` (n, 3) (tcp = spot - standoff
    axis). 1 on a flat part; ``1 + standoff / R`` over a convex radius R, ``1 - standoff / R`` over
    a concave one, 0 where the nozzle path folds (R = standoff)."""
    spots = np.asarray(spots, float)
    d_spot = np.linalg.norm(np.diff(spots, axis=0), axis=1)
    d_tcp = np.linalg.norm(np.diff(spots - standoff * np.asarray(axis, float), axis=0), axis=1)
    return d_tcp / np.maximum(d_spot, 1e-12)


def trace_tangents(points: np.ndarray, *, step: float, smoothing: float) -> np.ndarray:
    """(n, 3) unit tangents of a stroke's surface trace, smoothed like the axis (``smoothing`` [m]).

    The trace's points are accurate to a fraction of a millimetre up to the part's edge, where
    the scanned normals are bent by tens of degrees: a normal made perpendicular to this tangent
    has its pitch (its tilt along the stroke) from the trace, not from the bent normals.
    """
    t = np.gradient(points, axis=0) if len(points) > 1 else np.zeros_like(points)
    if len(points) > AXIS_ORDER + 1:
        lam = (smoothing / step) ** (2 * AXIS_ORDER)
        t = whittaker(t, np.ones(len(t)), lam=lam, order=AXIS_ORDER)
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)

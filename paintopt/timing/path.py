"""The geometric path: one C1 piecewise-cubic joint spline through the IK waypoints.

The path parameter ``s`` [m] is the cumulative chord length of the waypoints in a mixed metric,
``ds = sqrt(|dp|^2 + (rho * |dq|)^2)`` with ``dp`` the TCP displacement [m], ``dq`` the joint
step [rad] and ``rho = JOINT_METRIC`` [m/rad]. On painting strokes this is TCP arc length to
within a few percent; the joint term keeps the parameter increasing where the TCP only turns.
The TCP-speed constraint never assumes ``|dp/ds| = 1``: it uses the exact ``|J_v q'(s)|``.

The spline is made of segments: every spray-on run (maximal run of waypoint intervals sprayed
while moving) is one not-a-knot cubic spline, and every spray-off stretch between runs is a
cubic spline *clamped* to the tangents of the runs it joins, so ``q'(s)`` is continuous at every
spray on/off switch and the TCP can cross it at the paint speed without a joint-velocity jump.
The ends of the whole path use natural end conditions (the trajectory starts and ends at rest).

Dense waypoints are *thinned* to about ``THIN_DS`` apart before the spline is built (every
waypoint next to a longer step, at a spray / hold switch or at a path end is kept). Interpolating
them all would turn the IK's waypoint-level noise (~1e-5 rad) into curvature that grows with the
inverse square of the spacing (q'' ~ noise / ds^2), and the joint acceleration limits would then
cap the paint speed. The spline, and with it the timing grid, then depends on the path's length
and shape, not on the waypoint count; the left-out waypoints are passed within the
interpolation error (the validator checks the TCP against every target).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from scipy.interpolate import CubicSpline, PPoly

from paintopt._arrays import span_count, true_runs
from paintopt.exceptions import TimingError

log = logging.getLogger(__name__)

JOINT_METRIC = 0.1  # rho [m/rad]: weight of joint motion in the path parameter
_MIN_STEP = 1e-7  # [m] waypoints closer than this in the mixed metric are merged
# [m] spacing dense waypoints are thinned to (steps below THIN_DS / 2 are dense; 4 mm lets 4x more noise into q'')
THIN_DS = 0.008


def spray_runs(interval_spray: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in ``interval_spray`` (M-1,) as waypoint index pairs ``(a, b)``.

    Interval k joins waypoints k and k+1, so a run of intervals ``a .. b-1`` spans waypoints
    ``a .. b``.
    """
    return true_runs(interval_spray)


@dataclass(frozen=True)
class JointSpline:
    """The path q(s): a C1 piecewise cubic in joint space, in toppra's path interface.

    Attributes:
        ss: (W,) path parameter at each (kept) waypoint [m], strictly increasing from 0.
        q: (W, n) waypoint configurations [rad].
        interval_spray: (W-1,) spray on while moving along interval k.
        interval_hold: (W-1,) the paint speed must be held along interval k (spray on and not a
            lead-in/out interval).
        keep: (W,) index of each kept waypoint in the caller's waypoint list.
        poly: the scipy PPoly holding every segment (breakpoints at the kept waypoints).
        s_all: (M,) path parameter of every waypoint given, kept or not [m] (a left-out
            waypoint's own chord-length position, for its time).
    """

    ss: np.ndarray
    q: np.ndarray
    interval_spray: np.ndarray
    interval_hold: np.ndarray
    keep: np.ndarray
    poly: PPoly
    s_all: np.ndarray | None = None

    # toppra's AbstractGeometricPath interface (duck-typed)
    def __call__(self, s: float | np.ndarray, order: int = 0) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), self.ss[0], self.ss[-1])
        return self.poly(s, nu=order)

    @property
    def dof(self) -> int:
        return int(self.q.shape[1])

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self.ss[0], self.ss[-1]])

    @property
    def waypoints(self) -> tuple[np.ndarray, np.ndarray]:
        return self.ss, self.q

    def spray_at(self, s: np.ndarray) -> np.ndarray:
        """Spray state at path positions ``s``: on inside a sprayed interval (left-closed)."""
        k = np.clip(np.searchsorted(self.ss, s, side="right") - 1, 0, len(self.ss) - 2)
        on = self.interval_spray[k]
        return on & (np.asarray(s) < self.ss[-1])

    @property
    def runs(self) -> list[tuple[int, int]]:
        return spray_runs(self.interval_spray)


def build_joint_spline(
    q: np.ndarray, tcp: np.ndarray, spray: np.ndarray, hold: np.ndarray | None = None
) -> JointSpline:
    """Build the path through waypoints.

    Args:
        q: (M, n) joint waypoints [rad] (finite).
        tcp: (M, 3) TCP positions at those configurations [m] (FK of ``q``).
        spray: (M,) ToolPath.spray: True where the gun sprays while moving INTO waypoint k
            (``spray[0]`` is ignored).
        hold: (M,) True where the paint speed must be held on the motion into waypoint k;
            default ``spray``.
    """
    q = np.asarray(q, dtype=float)
    tcp = np.asarray(tcp, dtype=float)
    spray = np.asarray(spray, dtype=bool)
    hold = spray.copy() if hold is None else (np.asarray(hold, dtype=bool) & spray)
    if q.ndim != 2 or len(q) < 2:
        raise TimingError(f"the joint path needs at least 2 waypoints, got {len(q)}")
    step = np.sqrt(
        np.sum(np.diff(tcp, axis=0) ** 2, axis=1) + JOINT_METRIC**2 * np.sum(np.diff(q, axis=0) ** 2, axis=1)
    )
    s_all = np.concatenate([[0.0], np.cumsum(step)])
    # merge coincident waypoints (a zero-length interval would make the spline singular)
    idx = np.flatnonzero(np.concatenate([[True], step > _MIN_STEP]))
    if len(idx) < 2:
        raise TimingError("the joint path does not move: every waypoint is at the same configuration")
    idx = idx[_thin(s_all[idx], span_count(spray, idx) > 0, span_count(hold, idx) == np.diff(idx))]
    qk = q[idx]
    # a merged interval inherits spray if any of the intervals it stands for was sprayed
    interval_spray = span_count(spray, idx) > 0
    interval_hold = span_count(hold, idx) == np.diff(idx)
    ss = s_all[idx]

    runs = spray_runs(interval_spray)
    # segment boundaries: run ends, plus the path ends
    pieces: list[tuple[int, int, bool]] = []  # (a, b, is_run)
    cursor = 0
    for a, b in runs:
        if a > cursor:
            pieces.append((cursor, a, False))
        pieces.append((a, b, True))
        cursor = b
    if cursor < len(ss) - 1:
        pieces.append((cursor, len(ss) - 1, False))

    tangents: dict[int, np.ndarray] = {}
    splines: dict[tuple[int, int], CubicSpline] = {}
    for a, b, is_run in pieces:
        if is_run:
            bc = "not-a-knot" if b - a >= 3 else "natural"
            sp = CubicSpline(ss[a : b + 1], qk[a : b + 1], bc_type=bc)
            splines[(a, b)] = sp
            tangents[a] = sp(ss[a], 1)
            tangents[b] = sp(ss[b], 1)
    for a, b, is_run in pieces:
        if is_run:
            continue
        left = (1, tangents[a]) if a in tangents else (2, np.zeros(q.shape[1]))
        right = (1, tangents[b]) if b in tangents else (2, np.zeros(q.shape[1]))
        splines[(a, b)] = CubicSpline(ss[a : b + 1], qk[a : b + 1], bc_type=(left, right))

    ordered = [splines[(a, b)] for a, b, _ in pieces]
    coeffs = np.concatenate([sp.c for sp in ordered], axis=1)
    poly = PPoly(coeffs, ss, extrapolate=True)
    log.debug(
        "joint spline: %d waypoints (%d merged), %d spray runs, length %.3f",
        len(ss),
        len(q) - len(ss),
        len(runs),
        ss[-1],
    )
    return JointSpline(ss=ss, q=qk, interval_spray=interval_spray, interval_hold=interval_hold, keep=idx, poly=poly,
                       s_all=s_all)


def _thin(s: np.ndarray, spray: np.ndarray, hold: np.ndarray) -> np.ndarray:
    """Positions (into ``s``, (W,) increasing) of the waypoints to keep: about ``THIN_DS`` apart
    where they are denser than ``THIN_DS / 2``; every waypoint next to a longer step, where the
    (W-1,) interval flags ``spray`` / ``hold`` change, and the two ends are kept."""
    W = len(s)
    ds = np.diff(s)
    must = np.zeros(W, dtype=bool)
    must[[0, -1]] = True
    sparse = ds >= 0.5 * THIN_DS
    must[:-1] |= sparse
    must[1:] |= sparse
    flags = spray.astype(np.int8) * 2 + hold.astype(np.int8)
    must[1:-1] |= flags[1:] != flags[:-1]
    anchors = np.flatnonzero(must)
    keep = [anchors]
    for u, v in pairwise(anchors):
        if v - u < 2:
            continue
        # a dense stretch: the waypoints nearest to evenly spaced targets
        n = max(1, int(round((s[v] - s[u]) / THIN_DS)))
        if n >= v - u:
            keep.append(np.arange(u + 1, v))
            continue
        target = s[u] + (s[v] - s[u]) * np.arange(1, n) / n
        j = np.clip(np.searchsorted(s, target), u + 1, v)
        j = np.where((j > u + 1) & (target - s[j - 1] < s[j] - target), j - 1, j)
        keep.append(j[(j > u) & (j < v)])
    return np.unique(np.concatenate(keep))

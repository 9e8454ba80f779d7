"""Time parameterization: TOPP-RA over the whole joint path with a paint-speed band on strokes.

The paint speed is measured at the TCP (``limits.speed_reference: tcp``, the default) or at the
spray spot (``surface``: the point ``standoff`` ahead of the nozzle on the spray axis).

Rule at spray on/off switches (matched velocity, no stop): the path is C1 across every switch
(see ``path.py``), so the TCP may cross it at speed. The paint speed ``spray.paint_speed`` is
held (within -1 %, never above) on every spray-on motion between two on-part waypoints; on the
sprayed lead-in / lead-out motions (``ToolPath.lead``, aimed past the part's edge) the TCP may
be slower, so the arm accelerates from the descent into the stroke there, off the part, and
brakes in the lead-out. Time-optimality makes it as fast as the limits allow, never above the
paint speed. When ``ToolPath.lead`` is unknown, ``limits.ramp_length`` [m] frees that length at
each end of every spray-on run instead (0: the whole run is held, so acceleration must happen in
the spray-off motion before it). ``limits.speed_mode: cap`` drops the lower bound: the strokes
run as close to the paint speed as the limits allow, never above (the validator's speed share
then says how close). Spray-off motion is time-optimal under the joint velocity and
acceleration limits. The trajectory starts and ends at rest.

TOPP-RA enforces the limits at gridpoints only; the result is then checked between gridpoints
and re-solved with slightly shrunk limits until it holds everywhere.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import toppra.algorithm as ta

from paintopt._arrays import span_count
from paintopt.exceptions import TimingError
from paintopt.problem import LimitSettings, SpraySettings
from paintopt.timing.constraints import JointLimits, TcpSpeedBand, max_constant_speed, tcp_rate
from paintopt.timing.path import JointSpline, build_joint_spline
from paintopt.types import STATUS_SKIPPED, JointPath, ToolPath, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)

# toppra logs every infeasible solve as a warning; we raise TimingError instead
logging.getLogger("toppra").setLevel(logging.ERROR)

SERVO_DT = 0.008  # [s] UR controller servoj period (125 Hz)
_BAND = 0.01  # relative half-width of the speed band TOPP-RA is given on strokes
_GRID_DS = 0.004  # [m] max gridpoint spacing along s
# [rad] max joint change between gridpoints (0.02 costs 30 % more solve time for 0.06 % shorter default.yaml)
_GRID_DQ = 0.04
_MAX_REFINE = 8  # re-solves (grid refinements, then shrunk limits)
_MAX_SPLIT = 4  # of which grid refinements
# TOPP-RA holds the limits at gridpoints only and exceeds them between, acceleration by ~1 %,
# velocity by ~0.01 %: starting that much below saves the re-solve that would shrink them anyway
_FIRST_VEL_FACTOR = 0.999
_FIRST_ACC_FACTOR = 0.99
#: re-solves when a sample of the timed trajectory still exceeds a limit
_SAMPLE_RETRIES = 2
_SPLIT_ABOVE = 1.02  # refine the grid only for larger excesses; below, shrinking the limit costs less than a re-solve
_CHECK_FRACTIONS = np.array([0.0, 0.25, 0.5, 0.75, 0.999])
# toppra.constants SMALL, TINY, MAX_TRIES (its forward pass's round-off safeguards)
_TOPPRA_SMALL, _TOPPRA_TINY, _TOPPRA_MAX_TRIES = 1e-5, 1e-8, 10


@dataclass(frozen=True)
class SProfile:
    """Path speed ``sd(s)`` at gridpoints with constant ``sdd`` between them (exact in time).

    Attributes:
        s: (N+1,) gridpoints [m];  sd: (N+1,) path speed [m/s];  u: (N,) path acceleration
        [m/s^2];  t: (N+1,) time at each gridpoint [s].
    """

    s: np.ndarray
    sd: np.ndarray
    u: np.ndarray
    t: np.ndarray

    @classmethod
    def from_sd(cls, s: np.ndarray, sd: np.ndarray) -> "SProfile":
        sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
        ds = np.diff(s)
        x = sd**2
        u = (x[1:] - x[:-1]) / (2.0 * ds)
        dt = 2.0 * ds / np.maximum(sd[:-1] + sd[1:], 1e-12)
        return cls(s=s, sd=sd, u=u, t=np.concatenate([[0.0], np.cumsum(dt)]))

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """Time [s] at which the path reaches ``s`` (exact for constant sdd between gridpoints)."""
        s = np.clip(np.asarray(s, dtype=float), self.s[0], self.s[-1])
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.u) - 1)
        ds = s - self.s[i]
        sd = np.sqrt(np.maximum(self.sd[i] ** 2 + 2.0 * self.u[i] * ds, 0.0))
        return self.t[i] + 2.0 * ds / np.maximum(self.sd[i] + sd, 1e-12)

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, sd, sdd) at times ``t`` [s]; before 0 / after the end the path is at rest."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        tau = np.clip(t - self.t[i], 0.0, None)
        u = self.u[i]
        sd = np.maximum(self.sd[i] + u * tau, 0.0)
        s = np.minimum(self.s[i] + self.sd[i] * tau + 0.5 * u * tau**2, self.s[i + 1])
        done = t >= self.t[-1]
        s = np.where(done, self.s[-1], np.where(t <= 0, self.s[0], s))
        sd = np.where(done | (t < 0), 0.0, sd)
        sdd = np.where(done | (t < 0), 0.0, u)
        return s, sd, sdd


@dataclass(frozen=True)
class TimedPath:
    """``spline(t) -> (q, qd, qdd)``: the exact timed path, for dense resampling."""

    path: JointSpline
    profile: SProfile

    @property
    def duration(self) -> float:
        return self.profile.duration

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = self.profile.at(np.atleast_1d(t))
        q1 = self.path(s, 1)
        return self.path(s), q1 * sd[:, None], self.path(s, 2) * (sd**2)[:, None] + q1 * sdd[:, None]

    def spray(self, t: np.ndarray) -> np.ndarray:
        s, _, _ = self.profile.at(np.atleast_1d(t))
        return self.path.spray_at(s)


def _gridpoints(path: JointSpline) -> np.ndarray:
    """Gridpoints at most ``_GRID_DS`` of path and ``_GRID_DQ`` of any joint apart, placed by the
    path's length and joint motion alone (not by the waypoint count): between the points that
    must be gridpoints (spray / hold switches, path ends) they are spread evenly in the measure
    ``max(ds / _GRID_DS, |dq|_inf / _GRID_DQ)``, accumulated over the spline's breakpoints.
    Plus a point just before every segment junction, where q'' jumps (so both sides are
    constrained)."""
    last = len(path.ss) - 1
    switch = np.flatnonzero((np.diff(path.interval_spray.astype(np.int8)) != 0)
                            | (np.diff(path.interval_hold.astype(np.int8)) != 0)) + 1
    fixed = np.unique(path.ss[np.concatenate([[0, last], switch])])
    # the measure on a fine base: the breakpoints (kept waypoints), their midpoints, the fixed points
    x = path.poly.x
    base = np.unique(np.concatenate([x, 0.5 * (x[:-1] + x[1:]), fixed]))
    step = np.maximum(np.diff(base) / _GRID_DS, np.max(np.abs(np.diff(path(base), axis=0)), axis=1) / _GRID_DQ)
    m = np.concatenate([[0.0], np.cumsum(step)])
    mf = np.interp(fixed, base, m)
    n = np.maximum(np.ceil(np.diff(mf) - 1e-9), 1).astype(np.int64)  # grid intervals per fixed span
    i = np.repeat(np.arange(len(n)), n)
    j = np.arange(len(i)) - np.repeat(np.cumsum(n) - n, n)
    grid = np.interp(mf[i] + (mf[i + 1] - mf[i]) * (j / n[i]), m, base)
    grid = np.unique(np.concatenate([grid, fixed]))
    junctions = np.array(sorted({k for run in path.runs for k in run} - {0, last}), dtype=np.int64)
    sj = path.ss[junctions]
    pos = np.searchsorted(grid, sj)  # grid[pos] == sj
    extra = sj - 1e-3 * (sj - grid[np.maximum(pos - 1, 0)]) if len(sj) else np.zeros(0)
    return np.unique(np.concatenate([grid, extra]))


def _speed_band(path: JointSpline, grid: np.ndarray, ramp_length: float) -> tuple[np.ndarray, np.ndarray]:
    """(on_run, pinned) gridpoint masks: inside a spray-on run; held at the paint speed.

    Pinned: on a hold interval (spray on, not lead-in/out) and at least ``ramp_length`` from
    the ends of its run. Gridpoints on interval ends belong to both neighbours.
    """
    eps = 1e-12
    last = len(path.ss) - 2
    k_right = np.clip(np.searchsorted(path.ss, grid + eps, side="right") - 1, 0, last)
    k_left = np.searchsorted(path.ss, grid - eps, side="left") - 1  # the interval ending at a knot
    hold = path.interval_hold[k_right] | ((k_left >= 0) & path.interval_hold[np.clip(k_left, 0, last)])
    on = np.zeros(len(grid), dtype=bool)
    far = np.zeros(len(grid), dtype=bool)
    for a, b in path.runs:
        sa, sb = path.ss[a], path.ss[b]
        inside = (grid >= sa - eps) & (grid <= sb + eps)
        on |= inside
        far |= inside & (grid >= sa + ramp_length - eps) & (grid <= sb - ramp_length + eps)
    return on, on & far & hold


def _parameterize(solver, sd_start: float = 0.0, sd_end: float = 0.0) -> np.ndarray | None:
    """TOPP-RA's two passes (``toppra.algorithm.TOPPRA.compute_parameterization``) on its own
    Seidel solver wrapper, without toppra's per-stage Python overhead (array allocation, NaN
    checks and logging per step; ~3x faster). Same LPs in the same order, same safeguards.

    Returns sd at the gridpoints, or None when the path is not controllable.
    """
    n = solver.get_no_stages()
    nv = solver.get_no_vars()
    deltas = [float(d) for d in solver.get_deltas()]
    solve = solver.solve_stagewise_optim
    nan = math.nan
    g_up = np.zeros(nv)
    g_up[0], g_up[1] = 1e-9, -1.0
    g_lo = -g_up
    # backward pass: controllable sets [lo, hi] of x = sd^2
    lo = [0.0] * (n + 1)
    hi = [0.0] * (n + 1)
    lo[n] = hi[n] = sd_end**2
    solver.setup_solver()
    for i in range(n - 1, -1, -1):
        x_hi = solve(i, None, g_up, nan, nan, lo[i + 1], hi[i + 1])[1]
        x_lo = solve(i, None, g_lo, nan, nan, lo[i + 1], hi[i + 1])[1]
        if x_hi != x_hi or x_lo != x_lo:  # NaN: not controllable
            solver.close_solver()
            return None
        lo[i], hi[i] = max(x_lo, 0.0), x_hi
    solver.close_solver()
    x = [0.0] * (n + 1)
    x[0] = sd_start**2
    if x[0] + _TOPPRA_SMALL < lo[0] or hi[0] + _TOPPRA_SMALL < x[0]:
        return None
    # forward pass: the largest controllable x at every stage
    g = np.zeros(nv)
    g[1] = -1.0
    solver.setup_solver()
    i, tries = 0, 0
    while i < n:
        g[0] = -2.0 * deltas[i]
        u = solve(i, None, g, x[i], x[i], lo[i + 1], hi[i + 1])[0]
        if u != u:  # slightly infeasible by round-off: toppra's remedy, retry a little slower
            if tries < _TOPPRA_MAX_TRIES:
                x[i] = max(x[i] - _TOPPRA_TINY, 0.999 * x[i])
                tries += 1
                continue
            solver.close_solver()
            return None
        tries = 0
        xn = x[i] + 2.0 * deltas[i] * u
        xn = max(xn - _TOPPRA_TINY, 0.9999 * xn)
        x[i + 1] = min(hi[i + 1], max(lo[i + 1], xn))
        i += 1
    solver.close_solver()
    return np.sqrt(np.asarray(x))


class _Problem:
    """Everything fixed across the TOPP-RA solves of one path."""

    def __init__(
        self, path: JointSpline, robot, joint_limits: JointLimits, ramp_length: float, offset: float, *,
        hold: bool = True, min_ratio: float = 1.0,
    ) -> None:
        self.path = path
        self.hold = hold
        # stroke speed wanted, as a share of the paint speed: 1 at constant flow; spray.min_flow when
        # the flow tracks the speed (below it the film would grow)
        self.min_ratio = min_ratio
        self.band_lo = (1.0 - _BAND) if min_ratio >= 1.0 else min_ratio
        self.limits = joint_limits
        self.robot, self.offset = robot, offset
        self.what = "spray-spot speed" if offset else "TCP speed"
        self.ramp_length = ramp_length
        # wanted paint speed as a share of spray.paint_speed along the path: (s_knots, scale) for
        # linear interpolation in s, or None (1 everywhere)
        self.profile: tuple[np.ndarray, np.ndarray] | None = None
        self._set_grid(_gridpoints(path))

    def scale_at(self, s: np.ndarray) -> np.ndarray:
        """Wanted paint speed as a share of ``spray.paint_speed`` at path positions ``s`` [m]."""
        if self.profile is None:
            return np.ones(len(s))
        return np.interp(s, self.profile[0], self.profile[1])

    def _set_grid(self, grid: np.ndarray) -> None:
        self.grid = grid
        self.q = self.path(grid)
        self.q1 = self.path(grid, 1)
        self.q2 = self.path(grid, 2)
        self.w = tcp_rate(self.robot, self.q, self.q1, offset=self.offset)

    def split(self, intervals: np.ndarray) -> None:
        """Halve the given grid intervals (where the limits were exceeded between gridpoints)."""
        mid = 0.5 * (self.grid[:-1] + self.grid[1:])[intervals]
        q, q1, q2 = self.path(mid), self.path(mid, 1), self.path(mid, 2)
        w = tcp_rate(self.robot, q, q1, offset=self.offset)
        order = np.argsort(np.concatenate([self.grid, mid]), kind="stable")
        self.grid = np.concatenate([self.grid, mid])[order]
        self.q, self.q1, self.q2 = (
            np.concatenate([a, b])[order] for a, b in ((self.q, q), (self.q1, q1), (self.q2, q2))
        )
        self.w = np.concatenate([self.w, w])[order]

    def solve(self, speed: float, vel_factor: float, acc_factor: float) -> np.ndarray | None:
        """sd at the gridpoints, or None when TOPP-RA finds the problem infeasible."""
        on, pinned = _speed_band(self.path, self.grid, self.ramp_length)
        # with a speed profile along the strokes the band follows it
        want: float | np.ndarray = speed if self.profile is None else speed * self.scale_at(self.grid)
        v_lo = np.where(pinned & self.hold, want * self.band_lo, 0.0)
        v_hi = np.where(on, want, np.inf)
        constraints = self.limits.toppra_constraints(vel_factor=vel_factor, acc_factor=acc_factor)
        constraints.append(TcpSpeedBand(self.grid, self.w, v_lo, v_hi))
        algo = ta.TOPPRA(constraints, self.path, gridpoints=self.grid, solver_wrapper="seidel")
        sd = _parameterize(algo.solver_wrapper)
        if sd is None or not np.all(np.isfinite(sd)):
            return None
        return sd

    def excess(self, profile: SProfile) -> tuple[float, float, np.ndarray]:
        """Largest |qd| / v_lim and |qdd| / a_lim between gridpoints (exact path, const sdd),
        and the grid intervals where either exceeds 1. Checked at fixed fractions of every grid
        interval and at the spline's breakpoints (the waypoints), where q'' has its kinks."""
        nf = len(_CHECK_FRACTIONS)
        s0, ds = self.grid[:-1], np.diff(self.grid)
        n = len(ds)
        xb = self.path.poly.x
        xb = xb[(xb > self.grid[0]) & (xb < self.grid[-1])]
        ib = np.clip(np.searchsorted(self.grid, xb, side="right") - 1, 0, n - 1)
        s = np.concatenate([(s0[:, None] + ds[:, None] * _CHECK_FRACTIONS[None, :]).ravel(), xb])
        iv = np.concatenate([np.repeat(np.arange(n), nf), ib])  # grid interval of each check point
        u = profile.u[iv]
        x = np.maximum(profile.sd[:-1][iv] ** 2 + 2.0 * u * (s - s0[iv]), 0.0)
        q1, q2 = self.path(s, 1), self.path(s, 2)
        rv_pt = (np.abs(q1 * np.sqrt(x)[:, None]) / self.limits.velocity).max(axis=1)
        ra_pt = (np.abs(q2 * x[:, None] + q1 * u[:, None]) / self.limits.acceleration).max(axis=1)
        rv = np.zeros(n)
        ra = np.zeros(n)
        np.maximum.at(rv, iv, rv_pt)
        np.maximum.at(ra, iv, ra_pt)
        return float(rv.max()), float(ra.max()), (rv > 1.0) | (ra > 1.0)

    def _stroke_speeds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pinned gridpoint: the fastest constant speed the limits allow, the binding joint and
        kind (0 velocity, 1 acceleration), and the spline waypoint the gridpoint lies after;
        w'(s) by central differences inside the path (one-sided at its ends)."""
        on, pinned = _speed_band(self.path, self.grid, self.ramp_length)
        if not pinned.any():
            empty = np.zeros(0)
            return empty, empty.astype(int), empty.astype(int), empty.astype(int)
        s = self.grid[pinned]
        h = 1e-6 * max(float(self.path.ss[-1]), 1e-3)
        sp = np.minimum(s + h, self.path.ss[-1])
        sm = np.maximum(s - h, self.path.ss[0])
        wp = tcp_rate(self.robot, self.path(sp), self.path(sp, 1), offset=self.offset)
        wm = tcp_rate(self.robot, self.path(sm), self.path(sm, 1), offset=self.offset)
        dw = (wp - wm) / (sp - sm)
        v, joint, kind = max_constant_speed(
            self.q1[pinned], self.q2[pinned], self.w[pinned], dw, self.limits.velocity, self.limits.acceleration,
        )
        where = np.searchsorted(self.path.ss, s, side="right") - 1
        return v, joint, kind, where

    def waypoint_of(self, interval: np.ndarray) -> np.ndarray:
        """The timed joint path's waypoint (index into its usable ones) each spline interval starts at."""
        keep = np.asarray(self.path.keep, dtype=int)
        return keep[np.clip(interval, 0, len(keep) - 1)]

    def slow_waypoints(self, speed: float) -> np.ndarray:
        """Indices (into the timed joint path's waypoints) near which the strokes cannot hold ``speed``."""
        v, _, _, where = self._stroke_speeds()
        want: float | np.ndarray = speed
        if self.profile is not None:
            _, pinned = _speed_band(self.path, self.grid, self.ramp_length)
            want = speed * self.scale_at(self.grid[pinned])
        return self.waypoint_of(np.unique(where[v < want]))

    def unheld_waypoints(self, speed: float) -> tuple[np.ndarray, str, float]:
        """Indices (as :meth:`slow_waypoints`) where no timing can keep the strokes at
        ``min_ratio x speed`` (x the speed profile there) or faster, the stroke ends included, a
        note on why, and the profile's share of ``speed`` where the fastest timing falls lowest
        (1 without a profile): TOPP-RA without the lower bound gives the fastest feasible speed at
        every gridpoint (its profile is the pointwise largest), so the held gridpoints where even it
        falls below are the ones that bind."""
        hold, self.hold = self.hold, False
        try:
            solved = _solve_refined(self, speed)
        finally:
            self.hold = hold
        if solved is None:
            return np.zeros(0, dtype=int), "", 1.0
        _, pinned = _speed_band(self.path, self.grid, self.ramp_length)
        v = self.w * solved[0].sd
        want = speed * self.scale_at(self.grid)
        bad = pinned & (v < self.band_lo * want * (1.0 - 1e-3))
        if not bad.any():
            return np.zeros(0, dtype=int), "", 1.0
        v_c, joint, kind, _ = self._stroke_speeds()
        i = int(np.argmin(np.where(bad[pinned], v_c, np.inf)))
        low = int(np.argmin(np.where(bad, v / want, np.inf)))  # the gridpoint furthest below what it is asked
        note = (f"the fastest timing drops to {float(v[low]):.3g} m/s there; at constant speed the limits "
                f"allow {float(v_c[i]):.3g} m/s ({_limit_name(joint[i], kind[i])})")
        return (self.waypoint_of(np.unique(np.searchsorted(self.path.ss, self.grid[bad], side="right") - 1)), note,
                float(want[low] / speed))

    def speed_limit(self) -> tuple[float, str, str, float]:
        """Fastest constant stroke speed the joint limits allow (analytic, strokes only), where it
        binds and a zig-zag note, and the speed profile's share of the paint speed there (1 without
        a profile). With a profile the binding gridpoint is the one whose limit is lowest as a
        share of the speed the profile asks there (limit / scale: the paint speed it allows)."""
        v, joint, kind, where_wp = self._stroke_speeds()
        if not len(v):
            return math.inf, "", "", 1.0
        scale = np.ones(len(v))
        if self.profile is not None:
            _, pinned = _speed_band(self.path, self.grid, self.ramp_length)
            scale = self.scale_at(self.grid[pinned])
        k = int(np.argmin(v / scale))
        wp = int(where_wp[k])
        where = f"{_limit_name(joint[k], kind[k])} near waypoint {int(self.path.keep[wp])}"
        return float(v[k]), where, self._zigzag(int(joint[k]), wp), float(scale[k])

    def _zigzag(self, joint: int, wp: int, half: int = 6) -> str:
        """A note when the joint path reverses direction again and again near waypoint ``wp``."""
        a, b = max(wp - half, 0), min(wp + half, len(self.path.q) - 1)
        dq = np.diff(self.path.q[a : b + 1, joint])
        dq = dq[np.abs(dq) > 1e-4]
        flips = int(np.sum(np.sign(dq[1:]) != np.sign(dq[:-1]))) if len(dq) > 1 else 0
        if flips < 3:
            return ""
        return (
            f"; the joint path zig-zags near waypoint {int(self.path.keep[wp])} "
            f"(joint {joint + 1} reverses {flips} times in {b - a} waypoints):"
            f" the IK solutions are not smooth along the stroke (e.g. a free roll about the spray axis);"
            f" ik.mode: stroke smooths them"
        )


def _limit_name(joint: int, kind: int) -> str:
    """``"joint 3 acceleration"``: a binding limit from :func:`max_constant_speed`'s joint and kind."""
    return f"joint {int(joint) + 1} {'velocity' if kind == 0 else 'acceleration'}"


def _solve_refined(prob: _Problem, speed: float, start: tuple[float, float] = (_FIRST_VEL_FACTOR, _FIRST_ACC_FACTOR)
                   ) -> tuple[SProfile, float, float] | None:
    """TOPP-RA, re-solved with shrunk limits until they hold between gridpoints too, from the limit
    factors ``start`` (velocity, acceleration).

    Returns (profile, velocity factor, acceleration factor), or None if infeasible.
    """
    vf, af = start
    for it in range(_MAX_REFINE + 1):
        sd = prob.solve(speed, vf, af)
        if sd is None:
            return None
        profile = SProfile.from_sd(prob.grid, sd)
        rv, ra, bad = prob.excess(profile)
        log.debug("TOPP-RA pass %d: %d gridpoints, duration %.3f s, max |qd|/lim %.5f, max |qdd|/lim %.5f",
                  it, len(prob.grid), profile.duration, rv, ra)
        if rv <= 1.0 and ra <= 1.0:
            return profile, vf, af
        # limits hold at gridpoints only: first refine the grid where they were exceeded by more
        # than a little, then shrink the violated limit for the rest
        if it < _MAX_SPLIT and bad.mean() < 0.3 and max(rv, ra) > _SPLIT_ABOVE:
            prob.split(bad)
            continue
        if rv > 1.0:
            vf *= 0.999 / rv
        if ra > 1.0:
            af *= 0.999 / ra
    raise TimingError(
        f"TOPP-RA result still exceeds the joint limits between gridpoints after {_MAX_REFINE} "
        f"re-solves (max |qd|/limit {rv:.4f}, |qdd|/limit {ra:.4f})"
    )


def _max_feasible_speed(prob: _Problem, speed: float) -> float:
    """Bisection on the paint speed for which the whole (refined) problem is feasible."""
    v_stroke, _, _, scale = prob.speed_limit()
    hi = min(speed, v_stroke / scale / prob.min_ratio * 1.001)
    lo = 0.0
    if _solve_refined(prob, hi) is not None:
        return hi
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if _solve_refined(prob, mid) is not None:
            lo = mid
        else:
            hi = mid
        if hi - lo < 5e-3 * hi:
            break
    return lo


def _asked(prob: _Problem, speed: float, scale: float) -> str:
    """``spray.paint_speed 0.2 m/s``, with a speed profile ``... x 0.62 by the speed profile there:
    0.124 m/s``: the paint speed asked where the timing fails."""
    text = f"spray.paint_speed {speed:.4g} m/s"
    if prob.profile is not None:
        text += f" x {scale:.3g} by the speed profile there: {speed * scale:.4g} m/s"
    return text


def _fastest(prob: _Problem, v_max: float, scale: float) -> str:
    """The fastest feasible paint speed, with a profile also as the speed it means there."""
    if prob.profile is None:
        return f"{v_max:.4g} m/s"
    return f"{v_max:.4g} m/s (the profile scaled to it: {v_max * scale:.4g} m/s there)"


def _infeasible(prob: _Problem, speed: float, limits: LimitSettings) -> TimingError:
    v_stroke, where, note, scale = prob.speed_limit()
    v_max = _max_feasible_speed(prob, speed)
    asked = speed * scale  # what the strokes are asked to hold where the limits bind
    scales = f"limits.velocity_scale={limits.velocity_scale:g}, limits.acceleration_scale={limits.acceleration_scale:g}"
    if prob.min_ratio < 1.0:
        scales += (f"; even with the flow turned down to spray.min_flow {prob.min_ratio:g}, "
                   f"i.e. {prob.min_ratio * asked:.4g} m/s")
    if v_stroke < prob.min_ratio * asked:
        msg = (
            f"{_asked(prob, speed, scale)} is impossible under the joint limits ({scales}): "
            f"the strokes allow at most {v_stroke:.4g} m/s at constant {prob.what} ({where} binds); "
            f"fastest feasible paint speed for the whole path: {_fastest(prob, v_max, scale)}{note}"
        )
    else:
        msg = (
            f"{_asked(prob, speed, scale)} cannot be reached and held at the stroke ends under "
            f"the joint limits ({scales}): the spray-off motion next to a stroke is too short or too "
            f"sharp to accelerate into / brake out of it; fastest feasible paint speed: "
            f"{_fastest(prob, v_max, scale)} (or lengthen coverage.lead_in)"
        )
    return TimingError(msg, result=v_max)


def time_parameterize(
    joint_path: JointPath,
    tool_path: ToolPath,
    robot: Robot,
    limits: LimitSettings,
    spray: SpraySettings,
    *,
    dt: float = SERVO_DT,
    ramp_length: float | None = None,
    speed_scale: np.ndarray | None = None,
) -> Trajectory:
    """Time a joint path: paint speed on spray-on runs, time-optimal elsewhere, within limits.

    Args:
        joint_path: one configuration per tool-path waypoint; waypoints with non-finite q or
            status ``skipped`` are left out (their ``waypoint_time`` is NaN); every other
            status is timed as given (the validator then judges the errors).
        tool_path: the targets (its ``spray`` flags choose the constant-speed runs).
        robot: a :class:`paintopt.robot.model.Robot` (fk, jacobian, limits).
        limits: scaling of the robot's velocity / acceleration limits.
        spray: ``paint_speed`` [m/s] is held on every on-part spray-on motion, measured at the
            spray spot (``limits.speed_reference: surface``: the point ``tool_path.standoff``
            ahead of the nozzle along the spray axis, whose speed over the part sets the film
            thickness) or at the TCP (``tcp``). They differ on curved parts: over a concave
            valley with a radius near the standoff the TCP almost stops while the gun turns.
        dt: sample period [s] (0.008 = servoj at 125 Hz).
        ramp_length: [m] length at each end of a spray-on run where the TCP may be slower than
            the paint speed (e.g. coverage.lead_in when lead-ins are sprayed); default
            ``limits.ramp_length`` (0 = none).
        speed_scale: (M,) a speed profile: the paint speed wanted at each tool-path waypoint as
            a share of ``spray.paint_speed`` (linear in path length between waypoints; the band,
            the flow tracking and the slowed-stroke report follow it); None = 1 everywhere
            (:mod:`paintopt.paint.optimize` makes one from the simulated film).

    Raises:
        TimingError: with ``limits.speed_mode: hold``, the paint speed is impossible under the
            limits (``result`` = the fastest feasible paint speed [m/s]); or the path is
            degenerate.
    """
    if dt <= 0:
        raise TimingError(f"dt must be > 0, got {dt}")
    idx, path, prob, offset, track = _timing_problem(joint_path, tool_path, robot, limits, spray, ramp_length,
                                                     speed_scale)
    speed = float(spray.paint_speed)
    solved = _solve_refined(prob, speed)
    if solved is None:
        err = _infeasible(prob, speed, limits)
        slow = [int(i) for i in idx[prob.slow_waypoints(speed * prob.min_ratio)]]
        note, scale = "", 1.0
        if not slow and prob.hold:  # not on the strokes at constant speed: where the ends bind
            unheld, note, scale = prob.unheld_waypoints(speed)
            slow = [int(i) for i in idx[unheld]]
        if slow:
            w = slow[0]
            strokes = sorted({int(tool_path.stroke[i]) for i in slow if tool_path.stroke[i] >= 0})
            xyz = np.round(tool_path.poses[w, :3, 3], 3).tolist()
            floor = speed * scale * prob.min_ratio  # with a profile: what it asks where it fails
            if note:  # the localised cause replaces the generic stroke-ends message and its remedy
                head = (f"{_asked(prob, speed, scale)}: the strokes cannot be kept at {floor:.4g} m/s or faster "
                        f"under the joint limits ({note}); fastest feasible paint speed: "
                        f"{_fastest(prob, err.result, scale)}")
            else:
                head = str(err)
            err = TimingError(f"{head} (too fast near waypoints on strokes {', '.join(map(str, strokes)) or 'none'}; "
                              f"first: waypoint {w}, tcp at {xyz})", result=err.result, slow_waypoints=slow)
        raise err
    profile, vf, af = solved
    if not prob.hold and not track:
        v_stroke, where, note, scale = prob.speed_limit()
        if v_stroke < speed * scale:
            log.warning("limits.speed_mode cap: the strokes drop to %.4g m/s of %.4g m/s (%s binds)%s",
                        v_stroke, speed * scale, where, note)
    for attempt in range(_SAMPLE_RETRIES + 1):
        timed = TimedPath(path, profile)
        k = int(math.ceil(profile.duration / dt - 1e-9)) + 1
        t = np.arange(k) * dt
        qs, qd, qdd = timed(t)
        # the limits hold at the check points of each grid interval; a sample between them can
        # still be over by a hair (seen: 1.0004 x): shrink that limit and solve again
        rv = float((np.abs(qd) / prob.limits.velocity).max())
        ra = float((np.abs(qdd) / prob.limits.acceleration).max())
        if (rv <= 1.0 and ra <= 1.0) or attempt == _SAMPLE_RETRIES:
            break
        again = _solve_refined(prob, speed, start=(vf * min(1.0, 0.999 / rv), af * min(1.0, 0.999 / ra)))
        if again is None:
            break
        profile, vf, af = again
    slowed = _slowed_strokes(prob, profile, speed, idx, tool_path)
    spray_s = timed.spray(t)
    # the flow follows the speed wanted there (the profile's, with one)
    want = speed if prob.profile is None else speed * prob.scale_at(timed.profile.at(t)[0])
    flow = _tracking_flow(robot, qs, spray_s, dt, want, offset, float(spray.min_flow)) if track else None
    if slowed:
        log.info("timing: %d strokes slowed below %.3g m/s%s: %s", len(slowed), speed,
                 ", the flow turned down with them" if track else "",
                 "; ".join(f"stroke {r['stroke']} to {r['min_speed_m_s']:.3g} m/s ({r['cause']})" for r in slowed[:4]))

    # waypoint times: every usable waypoint (kept, thinned out or merged) at its own s
    wt = np.full(len(tool_path), np.nan)
    assert path.s_all is not None  # build_joint_spline always sets it
    wt[idx] = profile.time_at(path.s_all)
    log.info(
        "timed %d waypoints: %.2f s, %d samples at %.0f Hz, %d spray runs at %.3f m/s (limit factors v %.4f, a %.4f)",
        len(idx), profile.duration, k, 1.0 / dt, len(path.runs), speed, vf, af,
    )
    return Trajectory(t=t, q=qs, qd=qd, qdd=qdd, spray=spray_s, dt=float(dt), waypoint_time=wt, spline=timed,
                      flow=flow, slowed=tuple(slowed))


def _timing_problem(
    joint_path: JointPath, tool_path: ToolPath, robot: Robot, limits: LimitSettings, spray: SpraySettings,
    ramp_length: float | None, speed_scale: np.ndarray | None,
) -> tuple[np.ndarray, JointSpline, _Problem, float, bool]:
    """The joint spline over the usable waypoints and the TOPP-RA problem on it:
    ``(usable waypoint indices, spline, problem, reference offset [m], flow tracks speed)``."""
    if len(joint_path) != len(tool_path):
        raise TimingError(f"joint path has {len(joint_path)} waypoints but the tool path {len(tool_path)}")
    q_all = np.asarray(joint_path.q, dtype=float)
    if q_all.shape[1] != robot.nq:
        raise TimingError(f"joint path has {q_all.shape[1]} joints, the robot {robot.nq}")
    usable = np.all(np.isfinite(q_all), axis=1) & (np.asarray(joint_path.status) != STATUS_SKIPPED)
    idx = np.flatnonzero(usable)
    if len(idx) < 2:
        raise TimingError(f"only {len(idx)} usable waypoints in the joint path (need 2)")
    spray_all = np.asarray(tool_path.spray, dtype=bool)
    # a left-out waypoint's interval is sprayed if any interval it stands for was
    spray_u = np.concatenate([[spray_all[idx[0]]], span_count(spray_all, idx) > 0])
    # hold the paint speed on spray-on motions between two on-part (non-lead) waypoints
    lead = np.zeros(len(tool_path), dtype=bool) if tool_path.lead is None else np.asarray(tool_path.lead, dtype=bool)
    hold_all = spray_all & ~lead & ~np.concatenate([[False], lead[:-1]])
    hold_u = np.concatenate([[hold_all[idx[0]]], span_count(hold_all, idx) == np.diff(idx)])
    q = q_all[idx]
    tcp = robot.fk_batch(q)[:, :3, 3]
    path = build_joint_spline(q, tcp, spray_u, hold_u)

    jl = JointLimits.from_robot(robot, limits)
    ramp = float(limits.ramp_length if ramp_length is None else ramp_length)
    # paint speed at the spray spot (standoff ahead along the spray axis) or at the TCP
    offset = float(tool_path.standoff) if limits.speed_reference == "surface" else 0.0
    track = spray.flow == "track_speed"
    prob = _Problem(path, robot, jl, ramp, offset, hold=limits.speed_mode == "hold",
                    min_ratio=float(spray.min_flow) if track else 1.0)
    if speed_scale is not None:
        scale = np.asarray(speed_scale, dtype=float)
        if scale.shape != (len(tool_path),) or not np.all(np.isfinite(scale[idx]) & (scale[idx] > 0)):
            raise TimingError(f"speed_scale: expected {len(tool_path)} positive shares of the paint speed, "
                              f"got shape {scale.shape}")
        assert path.s_all is not None  # build_joint_spline always sets it
        prob.profile = (np.asarray(path.s_all, dtype=float), scale[idx])
    return idx, path, prob, offset, track


def stroke_speed_limits(
    joint_path: JointPath, tool_path: ToolPath, robot: Robot, limits: LimitSettings, spray: SpraySettings,
    *, ramp_length: float | None = None,
) -> np.ndarray:
    """(M,) fastest constant paint speed [m/s] the joint limits allow at each tool-path waypoint
    (the slowest over the gridpoints of the held stroke motion it starts or ends; inf elsewhere),
    measured at ``limits.speed_reference`` (:func:`~paintopt.timing.constraints.max_constant_speed`)."""
    idx, path, prob, _, _ = _timing_problem(joint_path, tool_path, robot, limits, spray, ramp_length, None)
    v, _, _, where = prob._stroke_speeds()
    out = np.full(len(tool_path), np.inf)
    if not len(v):
        return out
    k = np.asarray(prob.path.keep, dtype=int)
    # each gridpoint lies in spline interval ``where``: it binds both of that interval's waypoints
    usable_out = np.full(len(idx), np.inf)
    for end in (0, 1):
        w = k[np.clip(where + end, 0, len(k) - 1)]
        np.minimum.at(usable_out, w, v)
    out[idx] = usable_out
    return out


def _tracking_flow(robot: Robot, q: np.ndarray, spray: np.ndarray, dt: float, speed: float | np.ndarray,
                   offset: float, min_flow: float) -> np.ndarray:
    """(K,) flow fraction per sample, sample-and-hold on ``[t_k, t_k+1)``: the mean speed of the
    paint-speed reference point (TCP, or ``offset`` [m] ahead on the spray axis) over the interval
    divided by ``speed`` [m/s] (one value, or (K,) per sample), clipped to ``[min_flow, 1]``; 0 where
    the spray is off. Film per area ~ flow / speed, so it stays at its paint-speed value wherever the
    clip does not bind."""
    T = robot.fk_batch(q)
    p = T[:, :3, 3] + offset * T[:, :3, 2]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    v = np.concatenate([v, v[-1:]]) if len(v) else np.zeros(len(q))
    return np.where(np.asarray(spray, dtype=bool), np.clip(v / speed, min_flow, 1.0), 0.0)


def _slowed_strokes(prob: _Problem, profile: SProfile, speed: float, idx: np.ndarray,
                    tool_path: ToolPath) -> list[dict]:
    """One record per stroke whose held (on-part) motion runs below the paint speed band:
    the slowest speed, the flow that keeps the film there, the share of its held gridpoints that
    are slow and the cause: the binding joint limit at constant speed, or the spray-off motion
    next to the stroke (too short to reach the paint speed before it)."""
    _, pinned = _speed_band(prob.path, prob.grid, prob.ramp_length)
    if not pinned.any():
        return []
    v = prob.w[pinned] * profile.sd[pinned]
    want = speed * prob.scale_at(prob.grid[pinned])  # the profile's speed there (paint speed without one)
    slow = v < want * (1.0 - _BAND) * 0.999  # not TOPP-RA's round-off at the band's edge
    if not slow.any():
        return []
    v_c, joint, kind, where = prob._stroke_speeds()
    wp = idx[prob.waypoint_of(where)]
    stroke = np.asarray(tool_path.stroke)[wp]
    out = []
    for k in np.unique(stroke[slow]):
        mine = stroke == k
        i = np.flatnonzero(mine)[np.argmin(np.where(slow[mine], v[mine], np.inf))]
        if v_c[i] < want[i] * (1.0 - _BAND):
            cause = f"{_limit_name(joint[i], kind[i])} near waypoint {int(wp[i])}"
        else:
            cause = f"speeding up into / braking out of the stroke near waypoint {int(wp[i])}"
        out.append({
            "stroke": int(k), "waypoint": int(wp[i]), "min_speed_m_s": round(float(v[i]), 5),
            "min_flow": round(float(min(max(v[i] / want[i], prob.min_ratio), 1.0)), 4),
            "slowed_share": round(float(slow[mine].mean()), 4), "cause": cause,
        })
    return out

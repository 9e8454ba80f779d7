"""Time parameterization: TOPP-RA over the whole joint path with a paint-speed band on strokes.

The paint speed is measured at the spray spot (``limits.speed_reference: surface``, default: the
point ``standoff`` ahead of the nozzle on the spray axis) or at the TCP (``tcp``).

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

import numpy as np
import toppra.algorithm as ta

from paintopt.exceptions import TimingError
from paintopt.problem import LimitSettings, SpraySettings
from paintopt.timing.constraints import JointLimits, TcpSpeedBand, max_constant_speed, tcp_rate
from paintopt.timing.path import JointSpline, build_joint_spline
from paintopt.types import STATUS_SKIPPED, JointPath, ToolPath, Trajectory

log = logging.getLogger(__name__)

# toppra logs every infeasible solve as a warning; we raise TimingError instead
logging.getLogger("toppra").setLevel(logging.ERROR)

SERVO_DT = 0.008  # [s] UR controller servoj period (125 Hz)
_BAND = 0.01  # relative half-width of the speed band TOPP-RA is given on strokes
_GRID_DS = 0.004  # [m] max gridpoint spacing along s
_GRID_DQ = 0.02  # [rad] max joint change between gridpoints (finer costs solve time, gains < 0.1 % duration)
_MAX_REFINE = 8  # re-solves (grid refinements, then shrunk limits)
_MAX_SPLIT = 4  # of which grid refinements
# TOPP-RA holds the limits at gridpoints only and exceeds them between, acceleration by ~1 %,
# velocity by ~0.01 %: starting that much below saves the re-solve that would shrink them anyway
_FIRST_VEL_FACTOR = 0.999
_FIRST_ACC_FACTOR = 0.99
_SPLIT_ABOVE = 1.02  # refine the grid only for larger excesses; below, shrinking the limit costs less than a re-solve
_CHECK_FRACTIONS = np.array([0.0, 0.25, 0.5, 0.75, 0.999])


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
    """Gridpoints: every waypoint, subdivided by ``_GRID_DS`` / ``_GRID_DQ``, plus a point just
    before every segment junction, where q'' jumps (so both sides are constrained)."""
    ds = np.diff(path.ss)
    dq = np.max(np.abs(np.diff(path.q, axis=0)), axis=1)
    n = np.maximum.reduce([np.full(len(ds), 2), np.ceil(ds / _GRID_DS), np.ceil(dq / _GRID_DQ)]).astype(int)
    parts = [np.linspace(a, b, k, endpoint=False) for a, b, k in zip(path.ss[:-1], path.ss[1:], n)]
    junctions = sorted({k for run in path.runs for k in run} - {0, len(path.ss) - 1})
    extra = [path.ss[k] - 1e-3 * (path.ss[k] - path.ss[k - 1]) / n[k - 1] for k in junctions]
    return np.unique(np.concatenate(parts + [path.ss[-1:], np.asarray(extra, dtype=float)]))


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


class _Problem:
    """Everything fixed across the TOPP-RA solves of one path."""

    def __init__(
        self, path: JointSpline, robot, joint_limits: JointLimits, ramp_length: float, offset: float, *, hold: bool = True
    ) -> None:
        self.path = path
        self.hold = hold
        self.limits = joint_limits
        self.robot, self.offset = robot, offset
        self.what = "spray-spot speed" if offset else "TCP speed"
        self.ramp_length = ramp_length
        self._set_grid(_gridpoints(path))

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
        self.q, self.q1, self.q2 = (np.concatenate([a, b])[order] for a, b in ((self.q, q), (self.q1, q1), (self.q2, q2)))
        self.w = np.concatenate([self.w, w])[order]

    def solve(self, speed: float, vel_factor: float, acc_factor: float) -> np.ndarray | None:
        """sd at the gridpoints, or None when TOPP-RA finds the problem infeasible."""
        on, pinned = _speed_band(self.path, self.grid, self.ramp_length)
        v_lo = np.where(pinned & self.hold, speed * (1.0 - _BAND), 0.0)
        v_hi = np.where(on, speed, np.inf)
        constraints = self.limits.toppra_constraints(vel_factor=vel_factor, acc_factor=acc_factor)
        constraints.append(TcpSpeedBand(self.grid, self.w, v_lo, v_hi))
        algo = ta.TOPPRA(constraints, self.path, gridpoints=self.grid, solver_wrapper="seidel")
        _, sd, _ = algo.compute_parameterization(0.0, 0.0)
        if sd is None or not np.all(np.isfinite(sd)):
            return None
        return np.asarray(sd, dtype=float)

    def excess(self, profile: SProfile) -> tuple[float, float, np.ndarray]:
        """Largest |qd| / v_lim and |qdd| / a_lim between gridpoints (exact path, const sdd),
        and the grid intervals where either exceeds 1."""
        nf = len(_CHECK_FRACTIONS)
        s0, ds = self.grid[:-1], np.diff(self.grid)
        s = (s0[:, None] + ds[:, None] * _CHECK_FRACTIONS[None, :]).ravel()
        u = np.repeat(profile.u, nf)
        x0 = np.repeat(profile.sd[:-1] ** 2, nf)
        x = np.maximum(x0 + 2.0 * u * (s - np.repeat(s0, nf)), 0.0)
        q1, q2 = self.path(s, 1), self.path(s, 2)
        rv = (np.abs(q1 * np.sqrt(x)[:, None]) / self.limits.velocity).max(axis=1).reshape(-1, nf).max(axis=1)
        ra = (np.abs(q2 * x[:, None] + q1 * u[:, None]) / self.limits.acceleration).max(axis=1).reshape(-1, nf).max(axis=1)
        return float(rv.max()), float(ra.max()), (rv > 1.0) | (ra > 1.0)

    def speed_limit(self) -> tuple[float, str, str]:
        """Fastest constant stroke speed the joint limits allow (analytic, strokes only)."""
        on, pinned = _speed_band(self.path, self.grid, self.ramp_length)
        if not pinned.any():
            return math.inf, "", ""
        # w'(s) by central differences inside the path (one-sided at its ends)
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
        k = int(np.argmin(v))
        s_at = self.grid[pinned][k]
        wp = int(np.searchsorted(self.path.ss, s_at, side="right") - 1)
        what = "velocity" if kind[k] == 0 else "acceleration"
        where = f"joint {int(joint[k]) + 1} {what} near waypoint {int(self.path.keep[wp])}"
        return float(v[k]), where, self._zigzag(int(joint[k]), wp)

    def _zigzag(self, joint: int, wp: int, half: int = 6) -> str:
        """A note when the joint path reverses direction again and again near waypoint ``wp``."""
        a, b = max(wp - half, 0), min(wp + half, len(self.path.q) - 1)
        dq = np.diff(self.path.q[a : b + 1, joint])
        dq = dq[np.abs(dq) > 1e-4]
        flips = int(np.sum(np.sign(dq[1:]) != np.sign(dq[:-1]))) if len(dq) > 1 else 0
        if flips < 3:
            return ""
        return (
            f"; the joint path zig-zags near waypoint {int(self.path.keep[wp])} (joint {joint + 1} reverses {flips} times in {b - a} waypoints):"
            f" the IK solutions are not smooth along the stroke (e.g. a free roll about the spray axis);"
            f" ik.mode: stroke smooths them"
        )


def _solve_refined(prob: _Problem, speed: float) -> tuple[SProfile, float, float] | None:
    """TOPP-RA, re-solved with shrunk limits until they hold between gridpoints too.

    Returns (profile, velocity factor, acceleration factor), or None if infeasible.
    """
    vf, af = _FIRST_VEL_FACTOR, _FIRST_ACC_FACTOR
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
    hi = min(speed, prob.speed_limit()[0] * 1.001)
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


def _infeasible(prob: _Problem, speed: float, limits: LimitSettings) -> TimingError:
    v_stroke, where, note = prob.speed_limit()
    v_max = _max_feasible_speed(prob, speed)
    scales = f"limits.velocity_scale={limits.velocity_scale:g}, limits.acceleration_scale={limits.acceleration_scale:g}"
    if v_stroke < speed:
        msg = (
            f"spray.paint_speed {speed:.4g} m/s is impossible under the joint limits ({scales}): "
            f"the strokes allow at most {v_stroke:.4g} m/s at constant {prob.what} ({where} binds); "
            f"fastest feasible paint speed for the whole path: {v_max:.4g} m/s{note}"
        )
    else:
        msg = (
            f"spray.paint_speed {speed:.4g} m/s cannot be reached and held at the stroke ends under "
            f"the joint limits ({scales}): the spray-off motion next to a stroke is too short or too "
            f"sharp to accelerate into / brake out of it; fastest feasible paint speed: {v_max:.4g} m/s "
            f"(or lengthen coverage.lead_in)"
        )
    return TimingError(msg, result=v_max)


def time_parameterize(
    joint_path: JointPath,
    tool_path: ToolPath,
    robot,
    limits: LimitSettings,
    spray: SpraySettings,
    *,
    dt: float = SERVO_DT,
    ramp_length: float | None = None,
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

    Raises:
        TimingError: with ``limits.speed_mode: hold``, the paint speed is impossible under the
            limits (``result`` = the fastest feasible paint speed [m/s]); or the path is
            degenerate.
    """
    if len(joint_path) != len(tool_path):
        raise TimingError(f"joint path has {len(joint_path)} waypoints but the tool path {len(tool_path)}")
    if dt <= 0:
        raise TimingError(f"dt must be > 0, got {dt}")
    q_all = np.asarray(joint_path.q, dtype=float)
    if q_all.shape[1] != robot.nq:
        raise TimingError(f"joint path has {q_all.shape[1]} joints, the robot {robot.nq}")
    usable = np.all(np.isfinite(q_all), axis=1) & (np.asarray(joint_path.status) != STATUS_SKIPPED)
    idx = np.flatnonzero(usable)
    if len(idx) < 2:
        raise TimingError(f"only {len(idx)} usable waypoints in the joint path (need 2)")
    spray_all = np.asarray(tool_path.spray, dtype=bool)
    # a left-out waypoint's interval is sprayed if any interval it stands for was
    spray_u = np.array([spray_all[idx[0]]] + [spray_all[i + 1 : j + 1].any() for i, j in zip(idx[:-1], idx[1:])])
    # hold the paint speed on spray-on motions between two on-part (non-lead) waypoints
    lead = np.zeros(len(tool_path), dtype=bool) if tool_path.lead is None else np.asarray(tool_path.lead, dtype=bool)
    hold_all = spray_all & ~lead & ~np.concatenate([[False], lead[:-1]])
    hold_u = np.array([hold_all[idx[0]]] + [hold_all[i + 1 : j + 1].all() for i, j in zip(idx[:-1], idx[1:])])
    q = q_all[idx]
    tcp = robot.fk_batch(q)[:, :3, 3]
    path = build_joint_spline(q, tcp, spray_u, hold_u)

    jl = JointLimits.from_robot(robot, limits)
    ramp = float(limits.ramp_length if ramp_length is None else ramp_length)
    # paint speed at the spray spot (standoff ahead along the spray axis) or at the TCP
    offset = float(tool_path.standoff) if limits.speed_reference == "surface" else 0.0
    prob = _Problem(path, robot, jl, ramp, offset, hold=limits.speed_mode == "hold")
    speed = float(spray.paint_speed)
    solved = _solve_refined(prob, speed)
    if solved is None:
        raise _infeasible(prob, speed, limits)
    profile, vf, af = solved
    if not prob.hold:
        v_stroke, where, note = prob.speed_limit()
        if v_stroke < speed:
            log.warning("limits.speed_mode cap: the strokes drop to %.4g m/s of %.4g m/s (%s binds)%s",
                        v_stroke, speed, where, note)

    timed = TimedPath(path, profile)
    k = int(math.ceil(profile.duration / dt - 1e-9)) + 1
    t = np.arange(k) * dt
    qs, qd, qdd = timed(t)
    spray_s = timed.spray(t)

    # waypoint times: kept waypoints at their s, merged ones at the one they merged into
    t_at_ss = np.interp(path.ss, prob.grid, profile.t)
    pos = np.cumsum(np.isin(np.arange(len(idx)), path.keep)) - 1
    wt = np.full(len(tool_path), np.nan)
    wt[idx] = t_at_ss[pos]
    log.info(
        "timed %d waypoints: %.2f s, %d samples at %.0f Hz, %d spray runs at %.3f m/s (limit factors v %.4f, a %.4f)",
        len(idx), profile.duration, k, 1.0 / dt, len(path.runs), speed, vf, af,
    )
    return Trajectory(t=t, q=qs, qd=qd, qdd=qdd, spray=spray_s, dt=float(dt), waypoint_time=wt, spline=timed)

"""Independent trajectory validator.

Written apart from ``paintopt.timing`` (it never imports it): it sees only the Trajectory
record, the robot, the tool path and the settings, and recomputes everything itself — joint
rates by finite differences of the samples a controller will execute, TCP poses by forward
kinematics, clearances through the collision world.

Dense sampling: the samples are subdivided uniformly in time until neighbouring dense samples
are <= 1 mm of TCP travel and <= 0.5 deg per joint apart, through ``trajectory.spline`` when it
is there, else a cubic Hermite interpolation of (q, qd).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from paintopt.problem import LimitSettings, SpraySettings
from paintopt.types import ToolPath, Trajectory, Validation, ValidationCheck

log = logging.getLogger(__name__)

DENSE_TCP_STEP = 1e-3  # [m]
DENSE_JOINT_STEP = math.radians(0.5)  # [rad]
REACH = 1.3  # [m] bound on any robot point's distance from any joint axis (UR5 + gun)
_REL_TOL = 1e-6  # relative tolerance on joint velocity / acceleration limits
_POS_TOL = 1e-9  # [rad] on position limits
_T_TOL = 1e-9  # [s] on the time grid
_MAX_SUB = 64


@dataclass(frozen=True)
class Dense:
    """The trajectory resampled densely: t (D,), q (D, n), qd, qdd, TCP poses (D, 4, 4)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tcp: np.ndarray
    factor: int


def _interpolator(traj: Trajectory):
    if traj.spline is not None:
        return traj.spline
    herm = CubicHermiteSpline(traj.t, traj.q, traj.qd, axis=0)
    dherm = herm.derivative()

    def f(t):
        t = np.clip(t, traj.t[0], traj.t[-1])
        qdd = np.stack([np.interp(t, traj.t, traj.qdd[:, j]) for j in range(traj.q.shape[1])], axis=1)
        return herm(t), dherm(t), qdd

    return f


def densify(traj: Trajectory, robot) -> Dense:
    """Resample so that dense neighbours are <= 1 mm TCP and <= 0.5 deg per joint apart."""
    p = robot.fk_batch(traj.q)[:, :3, 3]
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1) if len(p) > 1 else np.zeros(1)
    dq = np.max(np.abs(np.diff(traj.q, axis=0)), axis=1) if len(p) > 1 else np.zeros(1)
    # 1.25: the path between samples is longer than the chord
    need = max(1.0, 1.25 * dp.max() / DENSE_TCP_STEP, 1.25 * dq.max() / DENSE_JOINT_STEP)
    factor = int(min(_MAX_SUB, math.ceil(need)))
    n = (len(traj.t) - 1) * factor + 1
    t = traj.t[0] + np.arange(n) * (traj.dt / factor) if len(traj.t) > 1 else traj.t.copy()
    t = np.minimum(t, traj.t[-1])
    q, qd, qdd = _interpolator(traj)(t)
    return Dense(t=t, q=np.asarray(q), qd=np.asarray(qd), qdd=np.asarray(qdd), tcp=robot.fk_batch(q), factor=factor)


def spray_intervals(traj: Trajectory, tool_path: ToolPath, *, on_part: bool = False) -> np.ndarray:
    """(R, 2) time intervals in which the tool path asks for spray (from waypoint times).

    ``on_part``: only motions between two waypoints that are not lead-in/out (``tool_path.lead``).
    """
    wt = np.asarray(traj.waypoint_time, dtype=float)
    on = np.asarray(tool_path.spray, dtype=bool)
    if on_part and tool_path.lead is not None:
        lead = np.asarray(tool_path.lead, dtype=bool)
        on = on & ~lead & ~np.concatenate([[False], lead[:-1]])
    out = []
    last = None  # index of the previous waypoint with a time
    for k in range(len(wt)):
        if not np.isfinite(wt[k]):
            continue
        if last is not None and on[last + 1 : k + 1].any() and wt[k] > wt[last]:
            out.append((wt[last], wt[k]))
        last = k
    if not out:
        return np.zeros((0, 2))
    iv = np.array(out)
    # merge touching intervals
    merged = [iv[0]]
    for a, b in iv[1:]:
        if a <= merged[-1][1] + 1e-12:
            merged[-1] = np.array([merged[-1][0], max(merged[-1][1], b)])
        else:
            merged.append(np.array([a, b]))
    return np.array(merged)


def _inside(t: np.ndarray, iv: np.ndarray) -> np.ndarray:
    if len(iv) == 0:
        return np.zeros(len(t), dtype=bool)
    k = np.searchsorted(iv[:, 0], t, side="right") - 1
    ok = k >= 0
    kk = np.clip(k, 0, len(iv) - 1)
    return ok & (t < iv[kk, 1])


def speed_share(
    trajectory: Trajectory,
    robot,
    tool_path: ToolPath,
    *,
    paint_speed: float,
    tolerance: float = 0.05,
    reference: str = "surface",
    dense: Dense | None = None,
) -> float:
    """Share of the spray-on TCP path length painted within ``+-tolerance`` of ``paint_speed``.

    Spray-on = the time intervals between waypoints the tool path sprays into (from
    ``trajectory.waypoint_time``), without the lead-in / lead-out motions (off the part) when
    ``tool_path.lead`` is known. Speed by finite differences of FK on a dense resampling, of
    the spray spot (``reference="surface"``: ``tool_path.standoff`` ahead of the TCP along its
    +z) or of the TCP (``"tcp"``). Returns NaN when nothing is sprayed.

    Args:
        paint_speed: [m/s];  tolerance: relative, e.g. 0.05.
        reference: ``"surface"`` or ``"tcp"`` (``limits.speed_reference``).
    """
    d = densify(trajectory, robot) if dense is None else dense
    if len(d.t) < 2:
        return math.nan
    if reference not in ("surface", "tcp"):
        raise ValueError(f"reference must be 'surface' or 'tcp', got {reference!r}")
    p = d.tcp[:, :3, 3]
    if reference == "surface":
        p = p + float(tool_path.standoff) * d.tcp[:, :3, 2]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    h = np.diff(d.t)
    speed = step / np.maximum(h, 1e-15)
    mid = 0.5 * (d.t[1:] + d.t[:-1])
    on = _inside(mid, spray_intervals(trajectory, tool_path, on_part=True))
    total = step[on].sum()
    if total <= 0:
        return math.nan
    good = on & (np.abs(speed - paint_speed) <= tolerance * paint_speed)
    return float(step[good].sum() / total)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from points p (K,3) to segments a-b (K,3) and the closest-point fraction."""
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-30)
    f = np.clip(np.sum((p - a) * ab, axis=1) / L2, 0.0, 1.0)
    return np.linalg.norm(p - (a + f[:, None] * ab), axis=1), f


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-15)
    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-15)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.sum(u * v, axis=1)))


def _fmt_idx(mask: np.ndarray, t: np.ndarray) -> str:
    i = np.flatnonzero(mask)
    return f"{len(i)} samples, first at t={t[i[0]]:.3f} s" if len(i) else ""


def validate(
    trajectory: Trajectory,
    robot,
    tool_path: ToolPath,
    limits: LimitSettings,
    spray: SpraySettings,
    *,
    world=None,
    reached: np.ndarray | None = None,
) -> Validation:
    """Check a trajectory independently of the code that made it.

    Args:
        trajectory: the timed trajectory (samples; ``spline`` used for dense resampling if set).
        robot: the Robot (fk_batch, limits).
        tool_path: the targets.
        limits: joint-limit scaling, speed tolerance and the error bounds.
        spray: paint_speed [m/s].
        world: a ``CollisionWorld`` (``distances(q)``); None skips the collision check.
        reached: (M,) waypoints the IK reached (JointPath.reached); others are not held to the
            target. Default: every waypoint with a finite waypoint time.
    """
    tr = trajectory
    checks: list[ValidationCheck] = []

    def add(name, passed, value, limit, unit, detail="", skipped=False):
        checks.append(ValidationCheck(name, bool(passed), float(value), float(limit), unit, detail, skipped))

    arrays = {"t": tr.t, "q": tr.q, "qd": tr.qd, "qdd": tr.qdd}
    bad = [k for k, v in arrays.items() if not np.all(np.isfinite(v))]
    n = robot.nq
    shape_ok = tr.q.ndim == 2 and tr.q.shape[1] == n and tr.qd.shape == tr.q.shape and tr.qdd.shape == tr.q.shape \
        and tr.t.shape == (len(tr.q),) and np.shape(tr.spray) == (len(tr.q),) and len(tr.t) >= 1
    if bad or not shape_ok:
        detail = f"non-finite values in {', '.join(bad)}" if bad else "inconsistent array shapes"
        add("finite", False, math.nan, math.nan, "", detail)
        return _result(checks, tr, 0, -1, -1, math.nan, math.nan, math.nan, math.nan)
    add("finite", True, 0.0, 0.0, "")

    # --- time grid: uniform dt from 0, no gaps
    dts = np.diff(tr.t)
    gap = float(np.max(np.abs(dts - tr.dt))) if len(dts) else 0.0
    start = abs(float(tr.t[0]))
    ok = gap <= _T_TOL + 1e-9 * tr.dt and start <= _T_TOL and tr.dt > 0
    detail = ""
    if not ok:
        k = int(np.argmax(np.abs(dts - tr.dt))) if len(dts) else 0
        detail = f"t[0]={tr.t[0]:.6g} s" if start > _T_TOL else f"step {dts[k]:.6g} s instead of {tr.dt:g} s at t={tr.t[k]:.3f} s"
    add("time_grid", ok, gap, _T_TOL, "s", detail)

    if tr.spline is not None:
        qs, _, _ = tr.spline(tr.t)
        dev = float(np.max(np.abs(np.asarray(qs) - tr.q)))
        add("samples_match_spline", dev <= 1e-6, dev, 1e-6, "rad",
            "" if dev <= 1e-6 else f"samples differ from the trajectory's spline by {dev:.3g} rad")

    d = densify(tr, robot)
    vlim = np.asarray(robot.velocity_limit, dtype=float) * limits.velocity_scale
    alim = np.asarray(robot.acceleration_limit, dtype=float) * limits.acceleration_scale
    lower, upper = np.asarray(robot.lower), np.asarray(robot.upper)

    # --- joint limits. Velocity / acceleration: what a 125 Hz servo executes (finite differences
    # of the samples), the stated qd / qdd, and the dense resampling.
    viol = np.zeros(len(tr.t), dtype=bool)
    sample_of_dense = np.minimum(np.arange(len(d.t)) // d.factor, len(tr.t) - 1)

    pos_excess = np.maximum(d.q - upper, lower - d.q).max(axis=1)
    m = pos_excess > _POS_TOL
    viol[sample_of_dense[m]] = True
    add("joint_position", not m.any(), float(max(pos_excess.max(), 0.0)), _POS_TOL, "rad", _fmt_idx(m, d.t))

    fd_v = np.abs(np.diff(tr.q, axis=0)) / tr.dt if len(tr.t) > 1 else np.zeros((0, n))
    fd_a = np.abs(np.diff(tr.q, 2, axis=0)) / tr.dt**2 if len(tr.t) > 2 else np.zeros((0, n))
    rv_fd = (fd_v / vlim).max(axis=1) if len(fd_v) else np.zeros(0)
    ra_fd = (fd_a / alim).max(axis=1) if len(fd_a) else np.zeros(0)
    rv_s = (np.abs(tr.qd) / vlim).max(axis=1)
    ra_s = (np.abs(tr.qdd) / alim).max(axis=1)
    rv_d = (np.abs(d.qd) / vlim).max(axis=1)
    ra_d = (np.abs(d.qdd) / alim).max(axis=1)
    for name, r_fd, r_s, r_d, off in (("joint_velocity", rv_fd, rv_s, rv_d, 0), ("joint_acceleration", ra_fd, ra_s, ra_d, 1)):
        lim = 1.0 + _REL_TOL
        worst = max(r_fd.max(initial=0.0), r_s.max(initial=0.0), r_d.max(initial=0.0))
        m_fd, m_s, m_d = r_fd > lim, r_s > lim, r_d > lim
        viol[np.flatnonzero(m_fd) + off] = True
        viol[m_s] = True
        viol[sample_of_dense[m_d]] = True
        parts = []
        if m_fd.any():
            parts.append(f"finite differences of the samples: {_fmt_idx(m_fd, tr.t[off:])}")
        if m_s.any():
            parts.append(f"stated {('qd' if off == 0 else 'qdd')}: {_fmt_idx(m_s, tr.t)}")
        if m_d.any():
            parts.append(f"dense resampling: {_fmt_idx(m_d, d.t)}")
        add(name, not parts, worst, 1.0, "x limit", "; ".join(parts))
    n_joint_viol = int(viol.sum())

    # --- collisions
    n_coll, min_clear = -1, math.nan
    if world is None:
        add("collision", True, math.nan, math.nan, "m", "no collision world given", skipped=True)
    else:
        n_coll, min_clear, detail = _collisions(world, d, tr)
        add("collision", n_coll == 0, min_clear, 0.0, "m", detail)

    # --- TCP path error
    pos_err, axis_err, detail_p, detail_a = _path_errors(robot, tr, d, tool_path, reached)
    add("position_error", pos_err <= limits.max_position_error, pos_err, limits.max_position_error, "m", detail_p)
    add("axis_error", axis_err <= limits.max_axis_error_deg, axis_err, limits.max_axis_error_deg, "deg", detail_a)

    # --- spray flags and paint speed
    iv = spray_intervals(tr, tool_path)
    want = _inside(tr.t, iv)
    wrong = want != np.asarray(tr.spray, dtype=bool)
    if len(iv) and wrong.any():
        edges = iv.ravel()
        near = np.min(np.abs(tr.t[:, None] - edges[None, :]), axis=1) <= tr.dt + 1e-9
        wrong &= ~near
    add("spray_flags", not wrong.any(), float(wrong.sum()), 0.0, "samples",
        "" if not wrong.any() else f"spray flag differs from the tool path away from a switch: {_fmt_idx(wrong, tr.t)}")

    share = speed_share(tr, robot, tool_path, paint_speed=spray.paint_speed, tolerance=limits.speed_tolerance,
                        reference=limits.speed_reference, dense=d)
    if math.isnan(share):
        add("tcp_speed", True, math.nan, limits.min_speed_share, "share", "nothing is sprayed", skipped=True)
    else:
        add("tcp_speed", share >= limits.min_speed_share, share, limits.min_speed_share, "share",
            "" if share >= limits.min_speed_share else
            f"only {100 * share:.1f} % of the spray-on length is within +-{100 * limits.speed_tolerance:g} % of {spray.paint_speed:g} m/s")
    return _result(checks, tr, len(d.t), n_joint_viol, n_coll, min_clear, share, pos_err, axis_err)


def _result(checks, tr, n_dense, n_joint, n_coll, min_clear, share, pos_err, axis_err) -> Validation:
    failures = tuple(f"{c.name}: {c.detail or 'failed'} (worst {c.value:.6g} {c.unit}, limit {c.limit:.6g})"
                     for c in checks if not c.passed)
    return Validation(
        checks=tuple(checks), failures=failures, duration_s=float(tr.t[-1]) if len(tr.t) else 0.0,
        n_samples=int(n_dense), joint_limit_violations=int(n_joint), collisions=int(n_coll),
        min_clearance=float(min_clear), speed_share=float(share), max_position_error=float(pos_err),
        max_axis_error_deg=float(axis_err),
    )


def _collisions(world, d: Dense, tr: Trajectory) -> tuple[int, float, str]:
    """Clearances along the dense samples by conservative advancement.

    Between two dense samples a and b every robot point moves at most ``REACH * m(a, b)``, with
    ``m`` the joint-space path length (sum of |dq| over the dense steps), so the span is clear
    if ``slack_a + slack_b > REACH * m(a, b)`` (slack = distance - required, worst pair).
    Otherwise it is halved, down to single dense steps: every dense sample in or near contact is
    evaluated. Starts from anchors every 8 trajectory samples.
    """
    D = len(d.t)
    slack = np.full(D, np.nan)
    dist = np.full(D, np.nan)
    worst_pair: dict[str, float] = {}

    def eval_at(i: int) -> None:
        if not np.isnan(slack[i]):
            return
        pd = world.distances(d.q[i])
        if not len(pd.distance):
            slack[i] = dist[i] = np.inf
            return
        gap = np.asarray(pd.distance) - np.asarray(pd.required)
        k = int(np.argmin(gap))
        slack[i] = gap[k]
        dist[i] = float(np.min(pd.distance))
        if gap[k] < 0:
            worst_pair[pd.pairs[k]] = min(worst_pair.get(pd.pairs[k], np.inf), float(gap[k]))

    cum = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(d.q, axis=0)).sum(axis=1))])
    anchors = np.unique(np.concatenate([np.arange(0, D, 8 * d.factor), [D - 1]]))
    for i in anchors:
        eval_at(int(i))
    stack = [(int(a), int(b)) for a, b in zip(anchors[:-1], anchors[1:])]
    while stack:
        a, b = stack.pop()
        if b - a <= 1 or slack[a] + slack[b] > REACH * (cum[b] - cum[a]):
            continue
        m = (a + b) // 2
        eval_at(m)
        stack += [(a, m), (m, b)]
    m = np.isfinite(slack) & (slack < 0)
    min_clear = float(np.nanmin(dist)) if np.isfinite(dist).any() else math.nan
    detail = ""
    if m.any():
        pairs = ", ".join(f"{k} ({1000 * -v:.1f} mm short)" for k, v in sorted(worst_pair.items(), key=lambda kv: kv[1]))
        detail = f"{_fmt_idx(m, d.t)} below the required clearance: {pairs}"
    log.debug("collision check: %d of %d dense samples evaluated", int(np.isfinite(slack).sum()), D)
    return int(m.sum()), min_clear, detail


def _path_errors(robot, tr: Trajectory, d: Dense, tp: ToolPath, reached) -> tuple[float, float, str, str]:
    wt = np.asarray(tr.waypoint_time, dtype=float)
    ok = np.isfinite(wt) if reached is None else (np.asarray(reached, dtype=bool) & np.isfinite(wt))
    target_p = tp.positions
    target_z = tp.axes
    detail_p = detail_a = ""
    # at waypoint times
    pos_wp = axis_wp = 0.0
    if ok.any():
        q_wp, _, _ = _interpolator(tr)(wt[ok])
        poses = robot.fk_batch(q_wp)
        e = np.linalg.norm(poses[:, :3, 3] - target_p[ok], axis=1)
        pos_wp = float(e.max())
        k = int(np.argmax(e))
        detail_wp = f"waypoint {int(np.flatnonzero(ok)[k])}: {1000 * pos_wp:.3f} mm at t={wt[ok][k]:.3f} s"
    else:
        detail_wp = ""
    # during spray: dense samples inside a sprayed interval between two held waypoints
    pos_sp = axis_sp = 0.0
    detail_sp = detail_ax = ""
    idx = np.flatnonzero(np.isfinite(wt))
    sp = np.asarray(tp.spray, dtype=bool)
    segs = [(i, j) for i, j in zip(idx[:-1], idx[1:]) if sp[i + 1 : j + 1].all() and ok[i] and ok[j] and wt[j] > wt[i]]
    if segs:
        seg_a = np.array([s[0] for s in segs])
        seg_b = np.array([s[1] for s in segs])
        t0, t1 = wt[seg_a], wt[seg_b]
        k = np.searchsorted(t0, d.t, side="right") - 1
        kk = np.clip(k, 0, len(segs) - 1)
        inside = (k >= 0) & (d.t <= t1[kk])
        if inside.any():
            ki = kk[inside]
            p = d.tcp[inside, :3, 3]
            z = d.tcp[inside, :3, 2]
            best = np.full(len(ki), np.inf)
            best_axis = np.zeros((len(ki), 3))
            for off in (-1, 0, 1):  # the neighbour segments too: corners of the polyline
                kj = np.clip(ki + off, 0, len(segs) - 1)
                dist, f = _seg_dist(p, target_p[seg_a[kj]], target_p[seg_b[kj]])
                ax = (1 - f)[:, None] * target_z[seg_a[kj]] + f[:, None] * target_z[seg_b[kj]]
                better = dist < best
                best = np.where(better, dist, best)
                best_axis = np.where(better[:, None], ax, best_axis)
            pos_sp = float(best.max())
            ang = _angle_deg(z, best_axis)
            axis_sp = float(ang.max())
            ts = d.t[inside]
            detail_sp = f"during spray: {1000 * pos_sp:.3f} mm at t={ts[int(np.argmax(best))]:.3f} s"
            detail_ax = f"during spray: {axis_sp:.3f} deg at t={ts[int(np.argmax(ang))]:.3f} s"
    # axis at sprayed waypoints too
    spray_wp = ok & (sp | np.concatenate([sp[1:], [False]]))
    if spray_wp.any():
        q_wp, _, _ = _interpolator(tr)(wt[spray_wp])
        poses = robot.fk_batch(q_wp)
        ang = _angle_deg(poses[:, :3, 2], target_z[spray_wp])
        axis_wp = float(ang.max())
    pos_err = max(pos_wp, pos_sp)
    axis_err = max(axis_wp, axis_sp)
    detail_p = detail_wp if pos_wp >= pos_sp else detail_sp
    detail_a = detail_ax if axis_sp >= axis_wp else f"at a sprayed waypoint: {axis_wp:.3f} deg"
    return pos_err, axis_err, detail_p, detail_a



"""Independent trajectory validator.

Written apart from ``paintopt.timing`` (it never imports it): it sees only the Trajectory
record, the robot, the tool path and the settings, and recomputes everything itself — joint
rates by finite differences of the samples a controller will execute, TCP poses by forward
kinematics (its own, vectorised over the samples: ``kinematics.py``), clearances through the
collision world.

Dense sampling: each sample interval is subdivided uniformly in time until neighbouring dense
samples are <= 1 mm of TCP travel and <= 0.5 deg per joint apart, through ``trajectory.spline``
when it is there, else a cubic Hermite interpolation of (q, qd).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from paintopt._arrays import span_count
from paintopt.collision.geometry import bounding_radius
from paintopt.problem import LimitSettings, SpraySettings
from paintopt.robot.joints import joint_kinds
from paintopt.types import ToolPath, Trajectory, Validation, ValidationCheck
from paintopt.validate.kinematics import BatchKinematics

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)

DENSE_TCP_STEP = 1e-3  # [m]
DENSE_JOINT_STEP = math.radians(0.5)  # [rad]
REACH = 1.3  # [m] bound on any robot point's distance from any joint axis (UR5 + gun)
_REL_TOL = 1e-6  # relative tolerance on joint velocity / acceleration limits
_POS_TOL = 1e-9  # [rad] on position limits
_T_TOL = 1e-9  # [s] on the time grid
_MAX_SUB = 64
# FCL's GJK distance between curved shapes (cylinders) is not exact far from contact: measured
# 3.6 mm too long at 225 mm. A skip may only use the slack beyond that error.
FCL_REL_TOL = 0.03
FCL_ABS_TOL = 2e-4  # [m]


@dataclass(frozen=True)
class Dense:
    """The trajectory resampled densely: t (D,), q (D, n), qd, qdd, TCP poses (D, 4, 4).

    ``sample`` (D,): the trajectory sample interval each dense sample lies in (it starts there);
    ``factor``: the largest subdivision of one sample interval.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tcp: np.ndarray
    factor: int
    sample: np.ndarray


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


def _tcp_poses(robot: Robot, q: np.ndarray, kin: BatchKinematics | None = None) -> np.ndarray:
    kin = BatchKinematics(robot.model) if kin is None else kin
    return kin.frame(q, robot.frame_id(robot.tcp_frame))


def densify(traj: Trajectory, robot: Robot, *, kin: BatchKinematics | None = None) -> Dense:
    """Resample so that dense neighbours are <= 1 mm TCP and <= 0.5 deg per joint apart.

    Each sample interval is subdivided uniformly in time by its own factor (from its TCP chord
    and largest joint step), so slow stretches are not sampled as densely as the fastest one.
    """
    kin = BatchKinematics(robot.model) if kin is None else kin
    if len(traj.t) < 2:
        q, qd, qdd = _interpolator(traj)(traj.t.copy())
        q = np.asarray(q)
        return Dense(t=traj.t.copy(), q=q, qd=np.asarray(qd), qdd=np.asarray(qdd), tcp=_tcp_poses(robot, q, kin),
                     factor=1, sample=np.zeros(len(traj.t), dtype=np.int64))
    p = _tcp_poses(robot, traj.q, kin)[:, :3, 3]
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dq = np.max(np.abs(np.diff(traj.q, axis=0)), axis=1)
    # 1.25: the path between samples is longer than the chord
    need = np.maximum.reduce([np.ones(len(dp)), 1.25 * dp / DENSE_TCP_STEP, 1.25 * dq / DENSE_JOINT_STEP])
    sub = np.minimum(_MAX_SUB, np.ceil(need)).astype(np.int64)
    interval = np.repeat(np.arange(len(sub)), sub)
    j = np.arange(len(interval)) - np.repeat(np.cumsum(sub) - sub, sub)
    t0, t1 = traj.t[:-1], traj.t[1:]
    t = np.concatenate([t0[interval] + (t1 - t0)[interval] * (j / sub[interval]), traj.t[-1:]])
    sample = np.concatenate([interval, [len(traj.t) - 1]])
    q, qd, qdd = _interpolator(traj)(t)
    q = np.asarray(q)
    return Dense(t=t, q=q, qd=np.asarray(qd), qdd=np.asarray(qdd), tcp=_tcp_poses(robot, q, kin),
                 factor=int(sub.max()), sample=sample)


def spray_intervals(traj: Trajectory, tool_path: ToolPath, *, on_part: bool = False) -> np.ndarray:
    """(R, 2) time intervals in which the tool path asks for spray (from waypoint times).

    ``on_part``: only motions between two waypoints that are not lead-in/out (``tool_path.lead``).
    """
    wt = np.asarray(traj.waypoint_time, dtype=float)
    on = np.asarray(tool_path.spray, dtype=bool)
    if on_part and tool_path.lead is not None:
        lead = np.asarray(tool_path.lead, dtype=bool)
        on = on & ~lead & ~np.concatenate([[False], lead[:-1]])
    idx = np.flatnonzero(np.isfinite(wt))  # waypoints with a time; consecutive ones are motions
    if len(idx) < 2:
        return np.zeros((0, 2))
    a, b = idx[:-1], idx[1:]
    sprayed = (span_count(on, idx) > 0) & (wt[b] > wt[a])
    if not sprayed.any():
        return np.zeros((0, 2))
    t0, t1 = wt[a][sprayed], wt[b][sprayed]
    # merge touching intervals: a new one starts where it begins after every earlier end
    end_so_far = np.maximum.accumulate(t1)
    start = np.concatenate([[True], t0[1:] > end_so_far[:-1] + 1e-12])
    group = np.cumsum(start) - 1
    ends = np.full(int(group[-1]) + 1, -np.inf)
    np.maximum.at(ends, group, t1)
    return np.stack([t0[start], ends], axis=1)


def _inside(t: np.ndarray, iv: np.ndarray) -> np.ndarray:
    if len(iv) == 0:
        return np.zeros(len(t), dtype=bool)
    k = np.searchsorted(iv[:, 0], t, side="right") - 1
    ok = k >= 0
    kk = np.clip(k, 0, len(iv) - 1)
    return ok & (t < iv[kk, 1])


def speed_share(
    trajectory: Trajectory,
    robot: Robot,
    tool_path: ToolPath,
    *,
    paint_speed: float,
    tolerance: float = 0.05,
    reference: str = "surface",
    dense: Dense | None = None,
    speed_scale: np.ndarray | None = None,
) -> float:
    """Share of the spray-on TCP path length painted within ``+-tolerance`` of ``paint_speed``
    (with ``trajectory.flow``: the speed divided by the flow, which sets the film the same way).
    With ``speed_scale`` ((M,) per tool-path waypoint, a speed profile as timed by
    :func:`paintopt.timing.time_parameterize`) the speed wanted is ``paint_speed x speed_scale``,
    linear in time between the waypoints' times.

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
    if trajectory.flow is not None:
        # film ~ flow / speed: the speed per unit flow is what must match the paint speed
        k = np.clip(np.searchsorted(trajectory.t, mid, side="right") - 1, 0, len(trajectory.t) - 1)
        f = np.asarray(trajectory.flow, dtype=float)[k]
        speed = np.where(f > 0, speed / np.maximum(f, 1e-12), speed)
    on = _inside(mid, spray_intervals(trajectory, tool_path, on_part=True))
    total = step[on].sum()
    if total <= 0:
        return math.nan
    want: float | np.ndarray = paint_speed
    if speed_scale is not None:
        wt = np.asarray(trajectory.waypoint_time, dtype=float)
        sc = np.asarray(speed_scale, dtype=float)
        ok = np.isfinite(wt) & np.isfinite(sc)
        order = np.argsort(wt[ok], kind="stable")
        want = paint_speed * np.interp(mid, wt[ok][order], sc[ok][order])
    good = on & (np.abs(speed - want) <= tolerance * want)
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
    robot: Robot,
    tool_path: ToolPath,
    limits: LimitSettings,
    spray: SpraySettings,
    *,
    world: CollisionWorld | None = None,
    reached: np.ndarray | None = None,
    speed_scale: np.ndarray | None = None,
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
        speed_scale: (M,) the speed profile the trajectory was timed with (share of
            ``spray.paint_speed`` per waypoint); the speed check holds it to that profile.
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
        detail = (
            f"t[0]={tr.t[0]:.6g} s"
            if start > _T_TOL
            else f"step {dts[k]:.6g} s instead of {tr.dt:g} s at t={tr.t[k]:.3f} s"
        )
    add("time_grid", ok, gap, _T_TOL, "s", detail)

    if tr.spline is not None:
        qs, _, _ = tr.spline(tr.t)
        dev = float(np.max(np.abs(np.asarray(qs) - tr.q)))
        add("samples_match_spline", dev <= 1e-6, dev, 1e-6, "rad",
            "" if dev <= 1e-6 else f"samples differ from the trajectory's spline by {dev:.3g} rad")

    kin = BatchKinematics(robot.model)
    d = densify(tr, robot, kin=kin)
    vlim = np.asarray(robot.velocity_limit, dtype=float) * limits.velocity_scale
    alim = np.asarray(robot.acceleration_limit, dtype=float) * limits.acceleration_scale
    lower, upper = np.asarray(robot.lower), np.asarray(robot.upper)

    # --- joint limits. Velocity / acceleration: what a 125 Hz servo executes (finite differences
    # of the samples), the stated qd / qdd, and the dense resampling.
    viol = np.zeros(len(tr.t), dtype=bool)
    sample_of_dense = d.sample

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
    for name, r_fd, r_s, r_d, off in (
        ("joint_velocity", rv_fd, rv_s, rv_d, 0),
        ("joint_acceleration", ra_fd, ra_s, ra_d, 1),
    ):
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
        n_coll, min_clear, detail = _collisions(world, d, robot, kin=kin)
        add("collision", n_coll == 0, min_clear, 0.0, "m", detail)

    # --- TCP path error
    pos_err, axis_err, detail_p, detail_a = _path_errors(robot, tr, d, tool_path, reached, kin=kin)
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

    if tr.flow is not None:
        f = np.asarray(tr.flow, dtype=float)
        on_s = np.asarray(tr.spray, dtype=bool)
        bad_f = ~np.isfinite(f) | (f < 0) | (f > 1 + 1e-9) | (on_s & (f < spray.min_flow - 1e-9)) | (~on_s & (f != 0))
        why = "" if not bad_f.any() else (
            f"flow outside [spray.min_flow {spray.min_flow:g}, 1] while spraying or not 0 while off: "
            f"{_fmt_idx(bad_f, tr.t)}")
        add("flow", not bad_f.any(), float(bad_f.sum()), 0.0, "samples", why)
    share = speed_share(tr, robot, tool_path, paint_speed=spray.paint_speed, tolerance=limits.speed_tolerance,
                        reference=limits.speed_reference, dense=d, speed_scale=speed_scale)
    if math.isnan(share):
        add("tcp_speed", True, math.nan, limits.min_speed_share, "share", "nothing is sprayed", skipped=True)
    else:
        why = "" if share >= limits.min_speed_share else (
            f"only {100 * share:.1f} % of the spray-on length is within +-{100 * limits.speed_tolerance:g} % of "
            f"{spray.paint_speed:g} m/s" + (" x the speed profile" if speed_scale is not None else "")
            + (" (speed / flow)" if tr.flow is not None else ""))
        add("tcp_speed", share >= limits.min_speed_share, share, limits.min_speed_share, "share", why)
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


def pair_rates(robot: Robot, pair_names: Sequence[str]) -> np.ndarray:
    """(P, nq) bounds ``w[p, j]`` [m/rad] with ``|d g_p / dt| <= sum_j w[p, j] |qd_j|``.

    ``g_p`` is the distance of pair ``"<element>:<obstacle or element>"``. Its rate is bounded by
    the speed of the moving points relative to the other body: joint j (revolute) moves a point
    at ``|qd_j|`` times its distance from j's axis, which is at most the chain length from joint
    j to the element's joint plus the element's bounding radius (fixed by the geometry, for every
    configuration). A self pair moves relative to the deepest common link, so only the joints
    below it count. Pairs or joints this cannot bound get ``REACH``.
    """
    model = robot.model
    geoms = {g.name: g for g in robot.collision_model.geometryObjects}
    nq = robot.nq
    revolute = [k.revolute for k in joint_kinds(model)]
    link = [float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(model.njoints)]

    def chain(k: int) -> list[int]:  # joints from k up to the root, k first
        out = []
        while k > 0:
            out.append(k)
            k = int(model.parents[k])
        return out

    def radii(g, stop: set[int]) -> np.ndarray:
        """Per-q-index distance bound of g's points from each joint axis on g's chain, below ``stop``."""
        w = np.zeros(nq)
        r = float(np.linalg.norm(g.placement.translation)) + bounding_radius(g.geometry)
        for j in chain(int(g.parentJoint)):
            if j in stop:
                break
            iq = int(model.joints[j].idx_q)
            w[iq] = r if revolute[j] else REACH
            r += link[j]  # from joint j's origin up to its parent's
        return w if np.isfinite(w).all() else np.where(w > 0, REACH, 0.0)

    out = np.full((len(pair_names), nq), REACH)
    for p, name in enumerate(pair_names):
        a, _, b = name.partition(":")
        ga, gb = geoms.get(a), geoms.get(b)
        if ga is None:
            continue
        if gb is None:  # a static obstacle
            out[p] = radii(ga, set())
        else:
            common = set(chain(int(ga.parentJoint))) & set(chain(int(gb.parentJoint)))
            out[p] = radii(ga, common) + radii(gb, common)
    return out


def _rotation_step(R: np.ndarray) -> np.ndarray:
    """(D-1,) ``sigma_max(R[k+1] - R[k])`` of a (3, 3, D) rotation stack: ``|dR|_F / sqrt(2)``."""
    dR = np.diff(R, axis=2)
    return np.sqrt(0.5 * np.einsum("ijd,ijd->d", dR, dR))


def _point_step(p: np.ndarray) -> np.ndarray:
    """(D-1,) ``|p[k+1] - p[k]|`` of a (3, D) stack."""
    d = np.diff(p, axis=1)
    return np.sqrt(np.einsum("id,id->d", d, d))


def _relative(Ra: np.ndarray, pa: np.ndarray, Rb: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of frame a in frame b, ``(Rb^T Ra, Rb^T (pa - pb))``, for (3, 3, D) / (3, D) stacks."""
    d = pa - pb
    R = np.stack([np.stack([Rb[0, i] * Ra[0, k] + Rb[1, i] * Ra[1, k] + Rb[2, i] * Ra[2, k] for k in range(3)])
                  for i in range(3)])
    p = np.stack([Rb[0, i] * d[0] + Rb[1, i] * d[1] + Rb[2, i] * d[2] for i in range(3)])
    return R, p


def _at(R: np.ndarray, p: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(3, D) the point ``c`` (3,) of a frame stack (R (3, 3, D), p (3, D))."""
    return p + R[:, 0] * c[0] + R[:, 1] * c[1] + R[:, 2] * c[2]


def pair_travel(
    robot: Robot, pair_names: Sequence[str], q: np.ndarray, *, kin: BatchKinematics | None = None
) -> np.ndarray:
    """(P, D) cumulative bound on the decrease of each pair's distance from ``q[0]`` to ``q[k]``.

    A point ``x = p + R l`` of an element (``|l| <= r``, its bounding radius about its origin)
    moves between two configurations by at most ``|dp| + r * sigma_max(dR)``, with
    ``sigma_max(R1 - R0) = |R1 - R0|_F / sqrt(2)`` for rotations (forward kinematics of every
    sample; an element's rotation step is its joint's). Distance is 1-Lipschitz in the motion of
    either body's points, so per step a robot-obstacle pair's distance drops by at most its
    element's move; a self pair's by at most the smaller of the sum of both moves and the move
    of the first element in the second's joint frame. Summing the steps bounds the drop from any
    sample to any later one. Pairs whose element is unknown or unbounded use the joint-rate
    bound of :func:`pair_rates` instead.
    """
    kin = BatchKinematics(robot.model) if kin is None else kin
    geoms = list(robot.collision_model.geometryObjects)
    index = {g.name: e for e, g in enumerate(geoms)}
    radius = np.array([bounding_radius(g.geometry) for g in geoms])
    joint = [int(g.parentJoint) for g in geoms]
    origin = [np.asarray(g.placement.translation, dtype=float) for g in geoms]
    Rs, ps = kin.soa(q)
    rot_step: dict[int, np.ndarray] = {}
    move: dict[int, np.ndarray] = {}
    rel: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    rel_move: dict[tuple[int, int], np.ndarray] = {}

    def world_move(e: int) -> np.ndarray:
        if e not in move:
            j = joint[e]
            if j not in rot_step:
                rot_step[j] = _rotation_step(Rs[j])
            move[e] = _point_step(_at(Rs[j], ps[j], origin[e])) + radius[e] * rot_step[j]
        return move[e]

    def relative_move(ea: int, eb: int) -> np.ndarray:
        ja, jb = joint[ea], joint[eb]
        if (ea, jb) not in rel_move:
            if (ja, jb) not in rel:
                Rr, pr = _relative(Rs[ja], ps[ja], Rs[jb], ps[jb])
                rel[(ja, jb)] = (Rr, pr, _rotation_step(Rr))
            Rr, pr, dr = rel[(ja, jb)]
            rel_move[(ea, jb)] = _point_step(_at(Rr, pr, origin[ea])) + radius[ea] * dr
        return rel_move[(ea, jb)]

    steps = np.empty((len(pair_names), max(len(q) - 1, 0)))
    fallback = []
    for p, name in enumerate(pair_names):
        a, _, b = name.partition(":")
        ea, eb = index.get(a), index.get(b)
        if ea is None or not np.isfinite(radius[ea]) or (eb is not None and not np.isfinite(radius[eb])):
            fallback.append(p)
        elif eb is None:
            steps[p] = world_move(ea)
        else:
            steps[p] = np.minimum(world_move(ea) + world_move(eb), relative_move(ea, eb))
    if fallback:
        w = 1.05 * pair_rates(robot, [pair_names[p] for p in fallback])
        steps[fallback] = (np.abs(np.diff(q, axis=0)) @ w.T).T
    return np.concatenate([np.zeros((len(pair_names), 1)), np.cumsum(steps, axis=1)], axis=1)


def collision_sweep(world: CollisionWorld, q: np.ndarray, robot: Robot, *, kin: BatchKinematics | None = None
                    ) -> tuple[np.ndarray, float, dict[str, float], int]:
    """Clearances along the configurations ``q`` (D, nq) in order, by conservative advancement,
    pair by pair: ``(hit (D,) below a pair's required distance, smallest distance [m], the worst
    gap [m] of each short pair, FCL calls)``.

    Between samples i < k pair p's slack (distance - required) drops by at most
    ``travel[p, k] - travel[p, i]`` (:func:`pair_travel`: how far the pair's robot points can
    have moved, from forward kinematics of every sample), so after an evaluation with slack
    s > 0 the pair is next evaluated at the first sample where that bound reaches s (less FCL's
    own distance error, ``FCL_REL_TOL`` / ``FCL_ABS_TOL``); a pair at or below its required
    distance (or NaN) is evaluated at the next sample. Every sample with a negative slack is
    therefore evaluated: the hit mask is exact. Pairs due soon are evaluated along with the due
    ones (one forward kinematics per call).
    """
    D = len(q)
    names = tuple(world.pair_names)
    P = len(names)
    hit = np.zeros(D, dtype=bool)
    worst_pair: dict[str, float] = {}
    if P == 0 or D == 0:
        return hit, math.inf, worst_pair, 0
    required = np.asarray(world.required, dtype=float)
    cum = np.ascontiguousarray(pair_travel(robot, names, q, kin=kin))  # (P, D)
    # all rows in one sorted array (row p shifted by p * span) for one searchsorted per call
    span = float(cum[:, -1].max()) + 1.0
    flat = (cum + span * np.arange(P)[:, None]).ravel()
    due = np.zeros(P, dtype=np.int64)
    last = np.full(P, -1, dtype=np.int64)
    min_dist = math.inf
    n_calls = 0
    while True:
        i = int(due.min())
        if i >= D:
            break
        idx = np.flatnonzero(due <= i + 0.5 * (due - last))
        pd = world.distances(q[i], pairs=idx)
        n_calls += 1
        dist = np.asarray(pd.distance, dtype=float)
        gap = dist - required[idx]
        if len(dist):
            min_dist = min(min_dist, float(dist.min()))
        neg = gap < 0
        if neg.any():
            hit[i] = True
            for k in np.flatnonzero(neg).tolist():
                worst_pair[names[idx[k]]] = min(worst_pair.get(names[idx[k]], np.inf), float(gap[k]))
        usable = gap - (FCL_REL_TOL * np.abs(dist) + FCL_ABS_TOL)
        clear = usable > 0  # NaN: not clear
        target = cum[idx, i] + np.where(clear, np.minimum(usable, span), 0.0) + span * idx
        nxt = np.searchsorted(flat, target, side="left") - D * idx
        due[idx] = np.where(clear, np.maximum(nxt, i + 1), i + 1)
        last[idx] = i
    return hit, min_dist, worst_pair, n_calls


def _collisions(
    world: CollisionWorld, d: Dense, robot: Robot, *, kin: BatchKinematics | None = None
) -> tuple[int, float, str]:
    """Clearances along the dense samples (:func:`collision_sweep`): colliding samples, smallest
    distance and the detail naming the short pairs."""
    hit, min_dist, worst_pair, n_calls = collision_sweep(world, d.q, robot, kin=kin)
    detail = ""
    if hit.any():
        pairs = ", ".join(
            f"{k} ({1000 * -v:.1f} mm short)" for k, v in sorted(worst_pair.items(), key=lambda kv: kv[1])
        )
        detail = f"{_fmt_idx(hit, d.t)} below the required clearance: {pairs}"
    log.debug("collision check: %d calls for %d dense samples x %d pairs", n_calls, len(d.t), len(world.pair_names))
    return int(hit.sum()), min_dist, detail


def sprayed_deviation(tr: Trajectory, d: Dense, tp: ToolPath, ok: np.ndarray) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """How far the dense samples of sprayed motions between two held (``ok``) waypoints stray from
    the target polyline: ``(inside (D,) the samples judged, seg_a, seg_b (S,) each sprayed motion's
    waypoints, seg (n,) the motion of each judged sample, distance (n,) [m], axis angle (n,) [deg])``
    (a sample is judged against its motion and the two beside it: corners of the polyline); None
    where no sample lies in a sprayed motion."""
    wt = np.asarray(tr.waypoint_time, dtype=float)
    idx = np.flatnonzero(np.isfinite(wt))
    if len(idx) < 2:
        return None
    sp = np.asarray(tp.spray, dtype=bool)
    ia, ib = idx[:-1], idx[1:]
    keep = (span_count(sp, idx) == ib - ia) & ok[ia] & ok[ib] & (wt[ib] > wt[ia])
    seg_a, seg_b = ia[keep], ib[keep]
    if not len(seg_a):
        return None
    target_p, target_z = tp.positions, tp.axes
    t0, t1 = wt[seg_a], wt[seg_b]
    k_seg = np.searchsorted(t0, d.t, side="right") - 1
    kk = np.clip(k_seg, 0, len(seg_a) - 1)
    inside = (k_seg >= 0) & (d.t <= t1[kk])
    if not inside.any():
        return None
    ki = kk[inside]
    p = d.tcp[inside, :3, 3]
    z = d.tcp[inside, :3, 2]
    best = np.full(len(ki), np.inf)
    best_axis = np.zeros((len(ki), 3))
    for off in (-1, 0, 1):  # the neighbour segments too: corners of the polyline
        kj = np.clip(ki + off, 0, len(seg_a) - 1)
        dist, f = _seg_dist(p, target_p[seg_a[kj]], target_p[seg_b[kj]])
        ax = (1 - f)[:, None] * target_z[seg_a[kj]] + f[:, None] * target_z[seg_b[kj]]
        better = dist < best
        best = np.where(better, dist, best)
        best_axis = np.where(better[:, None], ax, best_axis)
    return inside, seg_a, seg_b, ki, best, _angle_deg(z, best_axis)


def _path_errors(robot: Robot, tr: Trajectory, d: Dense, tp: ToolPath, reached, *, kin: BatchKinematics | None = None
                 ) -> tuple[float, float, str, str]:
    wt = np.asarray(tr.waypoint_time, dtype=float)
    ok = np.isfinite(wt) if reached is None else (np.asarray(reached, dtype=bool) & np.isfinite(wt))
    target_p = tp.positions
    target_z = tp.axes
    detail_p = detail_a = ""
    # at waypoint times
    pos_wp = axis_wp = 0.0
    if ok.any():
        q_wp, _, _ = _interpolator(tr)(wt[ok])
        poses = _tcp_poses(robot, q_wp, kin)
        e = np.linalg.norm(poses[:, :3, 3] - target_p[ok], axis=1)
        pos_wp = float(e.max())
        k = int(np.argmax(e))
        detail_wp = f"waypoint {int(np.flatnonzero(ok)[k])}: {1000 * pos_wp:.3f} mm at t={wt[ok][k]:.3f} s"
    else:
        detail_wp = ""
    # during spray: dense samples inside a sprayed interval between two held waypoints
    pos_sp = axis_sp = 0.0
    detail_sp = detail_ax = ""
    sp = np.asarray(tp.spray, dtype=bool)
    dev = sprayed_deviation(tr, d, tp, ok)
    if dev is not None:
        inside, _, _, _, best, ang = dev
        pos_sp = float(best.max())
        axis_sp = float(ang.max())
        ts = d.t[inside]
        detail_sp = f"during spray: {1000 * pos_sp:.3f} mm at t={ts[int(np.argmax(best))]:.3f} s"
        detail_ax = f"during spray: {axis_sp:.3f} deg at t={ts[int(np.argmax(ang))]:.3f} s"
    # axis at sprayed waypoints too
    spray_wp = ok & (sp | np.concatenate([sp[1:], [False]]))
    if spray_wp.any():
        q_wp, _, _ = _interpolator(tr)(wt[spray_wp])
        poses = _tcp_poses(robot, q_wp, kin)
        ang = _angle_deg(poses[:, :3, 2], target_z[spray_wp])
        axis_wp = float(ang.max())
    pos_err = max(pos_wp, pos_sp)
    axis_err = max(axis_wp, axis_sp)
    detail_p = detail_wp if pos_wp >= pos_sp else detail_sp
    detail_a = detail_ax if axis_sp >= axis_wp else f"at a sprayed waypoint: {axis_wp:.3f} deg"
    return pos_err, axis_err, detail_p, detail_a



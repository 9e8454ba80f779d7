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
import pinocchio as pin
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
_SEARCH_STEPS = np.linspace(0.0, 3.0, 25)  # refined clearance steps tried, in static steps past the static one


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
        n_coll, min_clear, detail = _collisions(world, d, tr, robot)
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


def _shape_radius(geometry) -> float:
    """Radius of a ball about the geometry's origin that holds it [m]; inf if unknown."""
    kind = type(geometry).__name__
    if kind == "Sphere":
        return float(geometry.radius)
    if kind == "Cylinder":
        return math.hypot(float(geometry.radius), float(geometry.halfLength))
    if kind == "Capsule":
        return float(geometry.radius) + float(geometry.halfLength)
    if kind == "Box":
        return float(np.linalg.norm(np.asarray(geometry.halfSide, dtype=float)))
    try:  # meshes and other shapes: the bounding sphere of their local AABB
        g = geometry.clone()
        g.computeLocalAABB()
        return float(np.linalg.norm(np.asarray(g.aabb_center, dtype=float))) + float(g.aabb_radius)
    except Exception:  # noqa: BLE001 - an unknown shape gets the global bound
        return math.inf


def pair_rates(robot, pair_names) -> np.ndarray:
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
    revolute = [model.joints[j].shortname().startswith("JointModelR") and model.joints[j].nq == 1
                for j in range(model.njoints)]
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
        r = float(np.linalg.norm(g.placement.translation)) + _shape_radius(g.geometry)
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


class _AxisRadii:
    """Distances of the robot's collision elements from the joint axes at one configuration.

    ``at(q)`` -> (E, nq): ``dist(origin of element e, axis of joint j) + radius of e``, a bound
    on how far any point of e is from that axis at ``q`` [m]; 0 for joints not above e; inf for
    joints whose axis is not a coordinate axis (those keep the static bound).
    """

    def __init__(self, robot) -> None:
        self.model = robot.model
        self.data = self.model.createData()
        self.geoms = list(robot.collision_model.geometryObjects)
        self.index = {g.name: e for e, g in enumerate(self.geoms)}
        model, nq = self.model, robot.nq
        self.radius = np.array([_shape_radius(g.geometry) for g in self.geoms])
        self.parent = np.array([int(g.parentJoint) for g in self.geoms])
        self.offset = np.array([np.asarray(g.placement.translation, dtype=float) for g in self.geoms])
        unit = {"X": 0, "Y": 1, "Z": 2}
        self.joints, self.iq, self.axis = [], [], []
        for j in range(1, model.njoints):
            name = model.joints[j].shortname()
            if model.joints[j].nq == 1 and name.startswith("JointModelR") and name[-1] in unit and "Unaligned" not in name:
                self.joints.append(j)
                self.iq.append(int(model.joints[j].idx_q))
                self.axis.append(unit[name[-1]])
        self.above = np.zeros((len(self.geoms), nq), dtype=bool)  # joint moves element
        for e, k in enumerate(self.parent.tolist()):
            while k > 0:
                self.above[e, int(model.joints[k].idx_q)] = True
                k = int(model.parents[k])
        self.nq = nq

    def at(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        oMi = self.data.oMi
        rot = np.array([oMi[k].rotation for k in range(self.model.njoints)])
        pos = np.array([oMi[k].translation for k in range(self.model.njoints)])
        centre = np.einsum("eij,ej->ei", rot[self.parent], self.offset) + pos[self.parent]
        out = np.full((len(self.geoms), self.nq), np.inf)
        if self.joints:
            o = pos[self.joints]  # (J, 3) origins, unit axes (J, 3)
            a = rot[self.joints, :, self.axis]
            rel = centre[:, None, :] - o[None]
            along = np.einsum("ejk,jk->ej", rel, a)
            out[:, self.iq] = np.sqrt(np.maximum(np.einsum("ejk,ejk->ej", rel, rel) - along**2, 0.0)) + self.radius[:, None]
        return np.where(self.above, out, 0.0)


def _refined_due(cum_q: np.ndarray, i: int, lo: np.ndarray, slack: np.ndarray, w: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """A dense index k >= lo before which the configuration-dependent bound on the slack decrease
    since sample i stays below ``slack``, for several pairs at once (``lo``: the static one).

    Point speeds about joint j are ``|qd_j| rho_j`` with ``rho_j`` (the distance from j's axis)
    growing by at most ``sum_{k > j} w_k |dq_k|`` (only deeper joints move the element relative
    to j's axis), and never above the static ``w_j``: the decrease up to k is at most
    ``sum_j dQ_j min(w_j, rho_j + sum_{k > j} w_k dQ_k)`` with dQ the accumulated |dq| since i.
    Joint order along the chain is the q order (Pinocchio's depth-first numbering). The bound
    is tried at ``_SEARCH_K`` candidates up to 4x the static step; the result is one past the
    last candidate below ``slack`` (a lower bound on the first index where it is reached).
    """
    D = len(cum_q)
    k = lo[:, None] + np.floor((lo - i)[:, None] * _SEARCH_STEPS[None, :]).astype(np.int64)
    k = np.minimum(k, D - 1)
    dq = cum_q[k] - cum_q[i]  # (n, K, nq)
    prod = w[:, None, :] * dq
    tail = np.cumsum(prod[:, :, ::-1], axis=2)[:, :, ::-1] - prod
    drop = np.sum(dq * np.minimum(w[:, None, :], rho[:, None, :] + tail), axis=2)
    below = drop < slack[:, None]  # monotone in k: True then False
    last = np.where(below, k, lo[:, None] - 1).max(axis=1)
    out = np.maximum(lo, last + 1)
    return np.where(below[:, -1] & (k[:, -1] >= D - 1), D, out)


def _collisions(world, d: Dense, tr: Trajectory, robot) -> tuple[int, float, str]:
    """Clearances along the dense samples by conservative advancement, pair by pair.

    Between dense samples i < k pair p's slack (distance - required) drops by at most
    ``sum_j w[p, j] * sum |dq_j|`` over the dense steps (``pair_rates``), so after an evaluation
    with slack s > 0 the pair is next evaluated at the first sample where that bound reaches s
    (pushed further, for robot-obstacle pairs, by the configuration-dependent bound of
    ``_refined_due``); a pair at or below its required distance (or NaN) is evaluated at the next
    sample. Every dense sample with a negative slack is therefore evaluated: the count of
    colliding samples is exact. Pairs due soon are evaluated along with the due ones (one
    forward kinematics per call).
    """
    D = len(d.t)
    names = tuple(world.pair_names)
    P = len(names)
    if P == 0 or D == 0:
        return 0, math.inf, ""
    required = np.asarray(world.required, dtype=float)
    # 1.05: dense chords are slightly shorter than the joint path between them
    w = 1.05 * pair_rates(robot, names)
    step = np.abs(np.diff(d.q, axis=0))
    cum = np.ascontiguousarray(np.vstack([np.zeros((1, P)), np.cumsum(step @ w.T, axis=0)]).T)  # (P, D)
    # all rows in one sorted array (row p shifted by p * span) for one searchsorted per call
    span = float(cum[:, -1].max()) + 1.0
    flat = (cum + span * np.arange(P)[:, None]).ravel()
    cum_q = np.vstack([np.zeros((1, step.shape[1])), np.cumsum(step, axis=0)])  # (D, nq)
    radii = _AxisRadii(robot)
    # robot element of each robot-obstacle pair (-1: self pair or unknown), for the refined bound
    elem = np.array([radii.index.get(n.partition(":")[0], -1) if n.partition(":")[2] not in radii.index else -1
                     for n in names])
    due = np.zeros(P, dtype=np.int64)
    last = np.full(P, -1, dtype=np.int64)
    hit = np.zeros(D, dtype=bool)
    worst_pair: dict[str, float] = {}
    min_dist = math.inf
    n_calls = 0
    while True:
        i = int(due.min())
        if i >= D:
            break
        idx = np.flatnonzero(due <= i + 0.5 * (due - last))
        pd = world.distances(d.q[i], pairs=idx)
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
        clear = gap > 0  # NaN: not clear
        target = cum[idx, i] + np.where(clear, np.minimum(gap, span), 0.0) + span * idx
        nxt = np.searchsorted(flat, target, side="left") - D * idx
        nxt = np.where(clear, np.maximum(nxt, i + 1), i + 1)
        ref = (gap > 0) & (nxt < D) & (elem[idx] >= 0)
        if ref.any():  # the configuration-dependent bound, often 2x further for the nozzle
            sel = idx[ref]
            rho = 1.05 * radii.at(d.q[i])[elem[sel]]
            nxt[ref] = _refined_due(cum_q, i, nxt[ref], gap[ref], w[sel], rho)
        due[idx] = nxt
        last[idx] = i
    detail = ""
    if hit.any():
        pairs = ", ".join(f"{k} ({1000 * -v:.1f} mm short)" for k, v in sorted(worst_pair.items(), key=lambda kv: kv[1]))
        detail = f"{_fmt_idx(hit, d.t)} below the required clearance: {pairs}"
    log.debug("collision check: %d calls for %d dense samples x %d pairs", n_calls, D, P)
    return int(hit.sum()), min_dist, detail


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



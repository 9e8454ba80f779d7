"""Closed-form reachability of spray poses for a UR5, with margin.

A spray pose for a surface point ``p`` with outward normal ``n`` puts the tcp at ``p + standoff n``
with its +z (the spray axis) along ``-n``; the roll about the spray axis is free (sampled). A pose
counts as *reached with margin* on a configuration branch when one of the analytic IK solutions
(``ur_analytic_ik``, all 8 per pose, ~0.05 ms) on that branch

- lies within the joint limits by at least ``limit_margin`` (revolute joints shifted by whole
  turns to the most central representative),
- keeps the wrist ``singularity_margin`` away from the wrist singularity (``sin q5 = 0``),
- has the elbow up (the planner's start rule, :func:`paintopt.ik.base.elbow_up`: the elbow above
  the shoulder-wrist line in the arm plane),
- keeps the elbow, the wrist joints, the flange and the tcp ``clearance`` above the table top,
  and the upper arm, forearm and wrist joints out of the part's box (``obstacle``, grown by
  ``link_radius``) where one is given: no gross collision.

Branches: ``shoulder`` (the wrist centre in front of / behind the shoulder-lift axis) and
``wrist`` (the sign of ``sin q5``), as :func:`paintopt.ik.branches.configuration_branch` names
them; with the elbow up that leaves four, indexed ``2 * (shoulder < 0) + (wrist < 0)``. The
planner keeps one branch along a stroke, so a score takes the best single branch.

Self-contained on purpose (its own DH forward kinematics for the joint origins, checked against
the Pinocchio model when built): ``paintopt.ik`` may later share one wrapper of the library.
Units: [m], [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from paintopt.exceptions import PaintoptError
from paintopt.robot.validation import UR5_DH_A, UR5_DH_ALPHA, UR5_DH_D

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot

#: number of elbow-up branches (shoulder x wrist)
N_BRANCHES = 4


def _ur5():
    try:
        import ur_analytic_ik
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise PaintoptError(f"place: the ur-analytic-ik package is needed ({exc})") from None
    return ur_analytic_ik.ur5


@dataclass(frozen=True)
class ReachSettings:
    """What "reached with margin" asks.

    Attributes:
        standoff: nozzle-surface distance along the normal [m].
        limit_margin: smallest distance of every joint from its limits [rad].
        singularity_margin: smallest |q5| distance from 0 and pi (wrist singularity) [rad].
        clearance: joint origins from the elbow on (and the tcp) at least this above the table [m].
        link_radius: the arm's links (sampled along the upper arm and forearm, and at the wrist
            joints) keep out of the part's bounding box grown by this [m] (elbow housing 0.075 m
            plus the collision margin).
        rolls: spray-pose rolls about the spray axis tried (evenly over a half turn; 1 when the
            tcp offset lies on the flange axis, where the roll is only wrist 3).
    """

    standoff: float = 0.15
    limit_margin: float = math.radians(5.0)
    singularity_margin: float = math.radians(5.0)
    clearance: float = 0.05
    rolls: int = 4
    link_radius: float = 0.085


@dataclass(frozen=True)
class ReachModel:
    """The arm as the closed form sees it.

    Attributes:
        base: (4, 4) world <- base [m].
        tcp: (4, 4) tool0 <- tcp (from the Pinocchio model).
        lower, upper: (6,) joint limits [rad].
        revolute: (6,) which joints may be shifted by whole turns.
        table_z: world height the arm must stay above [m] (-inf without a table).
    """

    base: np.ndarray
    tcp: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    revolute: np.ndarray
    table_z: float

    @property
    def roll_free(self) -> bool:
        """True if turning the tcp about its z axis only turns wrist 3 (offset on the flange axis)."""
        r, t = self.tcp[:3, :3], self.tcp[:3, 3]
        return bool(abs(r[2, 2] - 1.0) < 1e-9 and np.hypot(t[0], t[1]) < 1e-9)

    def with_base(self, base: np.ndarray) -> ReachModel:
        return ReachModel(np.asarray(base, float), self.tcp, self.lower, self.upper, self.revolute, self.table_z)


def reach_model(robot: Robot, *, table_z: float = -math.inf) -> ReachModel:
    """The closed-form model of ``robot``, checked against its Pinocchio FK at tool0.

    Raises:
        PaintoptError: the robot is not a UR5 with the DH parameters the closed form has.
    """
    from paintopt.ik.analytic import URClosedForm
    from paintopt.robot.joints import revolute_mask

    if robot.nq != 6:
        raise PaintoptError(f"place: the closed-form reach needs a 6-joint UR5, the robot has {robot.nq} joints")
    # the one recogniser of UR arms (by their kinematics): its base and tcp offset are the planner's too
    cf = URClosedForm.detect(robot)
    if cf is None or cf.model_name != "ur5":
        raise PaintoptError(f"place: the closed-form reach models a UR5; {robot.urdf_path} differs at tool0 "
                            "(another arm or other DH parameters)")
    return ReachModel(np.asarray(cf.base_world, float), cf.tcp_offset, cf.lower, cf.upper, revolute_mask(robot.model),
                      float(table_z))


def spray_poses(points: np.ndarray, normals: np.ndarray, standoff: float, rolls: int = 1) -> np.ndarray:
    """(N, R, 4, 4) world tcp poses: at ``p + standoff n``, +z along ``-n``, ``R`` rolls about it
    evenly over a half turn (the fan pattern is symmetric)."""
    p = np.asarray(points, float).reshape(-1, 3)
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    z = -n
    # a horizontal x axis where the normal allows (world y fallback for a vertical one)
    ref = np.where(np.abs(z[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    x0 = np.cross(ref, z)
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    out = np.zeros((len(p), max(rolls, 1), 4, 4))
    for k, a in enumerate(np.arange(max(rolls, 1)) * math.pi / max(rolls, 1)):
        x = math.cos(a) * x0 + math.sin(a) * y0
        out[:, k, :3, 0] = x
        out[:, k, :3, 1] = np.cross(z, x)
        out[:, k, :3, 2] = z
        out[:, k, :3, 3] = p + standoff * n
        out[:, k, 3, 3] = 1.0
    return out


def _dh_frames(q: np.ndarray) -> np.ndarray:
    """(..., 7, 4, 4) DH frames F0 (= base) .. F6 (= tool0) in the base frame for q (..., 6)."""
    shape = q.shape[:-1]
    out = np.zeros((*shape, 7, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for i in range(6):
        c, s = np.cos(q[..., i]), np.sin(q[..., i])
        ca, sa = math.cos(UR5_DH_ALPHA[i]), math.sin(UR5_DH_ALPHA[i])
        t = np.zeros((*shape, 4, 4))
        t[..., 0, 0], t[..., 0, 1], t[..., 0, 2], t[..., 0, 3] = c, -s * ca, s * sa, UR5_DH_A[i] * c
        t[..., 1, 0], t[..., 1, 1], t[..., 1, 2], t[..., 1, 3] = s, c * ca, -c * sa, UR5_DH_A[i] * s
        t[..., 2, 1], t[..., 2, 2], t[..., 2, 3] = sa, ca, UR5_DH_D[i]
        t[..., 3, 3] = 1.0
        out[..., i + 1, :, :] = out[..., i, :, :] @ t
    return out


def branch_of(q: np.ndarray) -> int:
    """Branch index (shoulder, wrist; see the module docstring) of configurations q (6,) [rad]."""
    f = _dh_frames(np.asarray(q, float)[None])[0]
    s_, lift = f[1, :3, 3], f[1, :3, 2]
    j5 = f[4, :3, 3] + UR5_DH_D[4] * f[4, :3, 2]
    shoulder = 1 if float(np.cross(lift, [0.0, 0.0, 1.0]) @ (j5 - s_)) >= 0.0 else -1
    wrist = 1 if math.sin(float(q[4])) >= 0.0 else -1
    return 2 * (shoulder < 0) + (wrist < 0)


@dataclass(frozen=True)
class Reach:
    """Closed-form reach of N target poses.

    Attributes:
        ok: (N, 4) reached with margin on each elbow-up branch.
        q: (N, 4, 6) the accepted configuration per branch [rad] (NaN where not ok).
        slack: (N, 4) smallest joint distance from its limits [rad] (NaN where not ok).
        any_solution: (N,) the pose has an IK solution at all (limits and margins aside).
    """

    ok: np.ndarray
    q: np.ndarray
    slack: np.ndarray
    any_solution: np.ndarray


def solve_all(model: ReachModel, tcp_world: np.ndarray) -> np.ndarray:
    """(N, 8, 6) every analytic IK solution of tool0 for tcp poses (N, 4, 4) in world, NaN-padded [rad]."""
    ik = _ur5().inverse_kinematics
    to_base = np.linalg.inv(model.base)
    tcp_inv = np.linalg.inv(model.tcp)
    targets = np.einsum("ij,njk,kl->nil", to_base, np.asarray(tcp_world, float).reshape(-1, 4, 4), tcp_inv)
    out = np.full((len(targets), 8, 6), np.nan)
    for k, t in enumerate(targets):
        sols = ik(np.ascontiguousarray(t))
        if sols:
            a = np.asarray(sols, float)[:8]
            out[k, : len(a)] = a
    return out


def check_solutions(
    model: ReachModel, q: np.ndarray, settings: ReachSettings, obstacle: tuple[np.ndarray, np.ndarray] | None = None
) -> Reach:
    """Which of the (N, 8, 6) solutions are reached with margin, best one per elbow-up branch."""
    q = np.array(q, float)
    finite = np.all(np.isfinite(q), axis=-1)
    q = np.where(finite[..., None], q, 0.0)
    lo, hi = model.lower + settings.limit_margin, model.upper - settings.limit_margin
    # each revolute joint shifted by whole turns toward the middle of its range
    mid = 0.5 * (model.lower + model.upper)
    k = np.where(model.revolute, np.round((mid - q) / (2 * math.pi)), 0.0)
    q = q + 2 * math.pi * k
    within = np.all((q >= lo) & (q <= hi), axis=-1)
    slack = np.min(np.minimum(q - model.lower, model.upper - q), axis=-1)
    wrist_ok = np.abs(np.sin(q[..., 4])) >= math.sin(settings.singularity_margin)

    f = _dh_frames(q)
    z0 = np.array([0.0, 0.0, 1.0])
    s_, e_ = f[..., 1, :3, 3], f[..., 2, :3, 3]
    w_ = f[..., 3, :3, 3] + UR5_DH_D[3] * f[..., 3, :3, 2]  # wrist_1 joint origin
    j5 = f[..., 4, :3, 3] + UR5_DH_D[4] * f[..., 4, :3, 2]  # wrist_2 joint origin
    j6 = f[..., 6, :3, 3]  # wrist_3 joint origin = tool0
    lift = f[..., 1, :3, 2]

    def flat(v: np.ndarray) -> np.ndarray:  # into the arm plane (drop offsets along the lift axis)
        return v - np.sum(v * lift, axis=-1, keepdims=True) * lift

    u, a = flat(w_ - s_), flat(e_ - s_)
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    d = a - np.sum(a * u, axis=-1, keepdims=True) * u
    elbow_up = d @ z0 > 0.0
    forward = np.cross(lift, z0)
    shoulder = np.where(np.sum(forward * (j5 - s_), axis=-1) >= 0.0, 1, -1)
    wrist = np.where(np.sin(q[..., 4]) >= 0.0, 1, -1)

    # the arm's points in the world: elbow, wrist joints, flange and tcp above the table top
    pts = np.stack([e_, w_, j5, j6, (f[..., 6, :, :] @ model.tcp)[..., :3, 3]], axis=-2)
    world = pts @ model.base[:3, :3].T + model.base[:3, 3]
    high = np.all(world[..., 2] >= model.table_z + settings.clearance, axis=-1)
    clear = np.ones_like(high)
    if obstacle is not None:
        # the links (upper arm, forearm: points along them) and the wrist joints out of the part's
        # box grown by the links' radius (elbow housing 7.5 cm) and the collision margin
        t = np.linspace(0.0, 1.0, 5)[1:-1, None]
        arm = np.concatenate([s_[..., None, :] + t * (e_ - s_)[..., None, :],
                              e_[..., None, :] + t * (w_ - e_)[..., None, :], pts[..., :4, :]], axis=-2)
        arm_w = arm @ model.base[:3, :3].T + model.base[:3, 3]
        grow = settings.link_radius
        blo = np.asarray(obstacle[0], float) - grow
        bhi = np.asarray(obstacle[1], float) + grow
        inside = np.all((arm_w > blo) & (arm_w < bhi), axis=-1)
        clear = ~np.any(inside, axis=-1)
    good = finite & within & wrist_ok & elbow_up & high & clear

    n = q.shape[0]
    branch = 2 * (shoulder < 0) + (wrist < 0)
    ok = np.zeros((n, N_BRANCHES), bool)
    best_q = np.full((n, N_BRANCHES, 6), np.nan)
    best_slack = np.full((n, N_BRANCHES), np.nan)
    for b in range(N_BRANCHES):
        cand = good & (branch == b)
        score = np.where(cand, slack, -np.inf)
        j = np.argmax(score, axis=1)
        rows = np.arange(n)
        hit = cand[rows, j]
        ok[:, b] = hit
        best_q[hit, b] = q[rows[hit], j[hit]]
        best_slack[hit, b] = slack[rows[hit], j[hit]]
    return Reach(ok, best_q, best_slack, np.any(finite, axis=1))


def reach(
    model: ReachModel, points: np.ndarray, normals: np.ndarray, settings: ReachSettings,
    obstacle: tuple[np.ndarray, np.ndarray] | None = None,
) -> Reach:
    """Reach of the spray poses of N surface points: a point is reached on a branch if any of the
    sampled rolls is (see the module docstring). ``q`` is the accepted solution of the first such roll."""
    rolls = 1 if model.roll_free else max(settings.rolls, 1)
    poses = spray_poses(points, normals, settings.standoff, rolls)
    n = poses.shape[0]
    r = check_solutions(model, solve_all(model, poses.reshape(-1, 4, 4)), settings, obstacle)
    ok = r.ok.reshape(n, rolls, N_BRANCHES)
    first = np.argmax(ok, axis=1)  # (n, branches)
    rows = np.arange(n)[:, None]
    cols = np.arange(N_BRANCHES)[None, :]
    q = r.q.reshape(n, rolls, N_BRANCHES, 6)[rows, first, cols]
    slack = r.slack.reshape(n, rolls, N_BRANCHES)[rows, first, cols]
    return Reach(np.asarray(ok.any(axis=1)), q, slack, np.asarray(r.any_solution.reshape(n, rolls).any(axis=1)))


def tool_down_reach(model: ReachModel, settings: ReachSettings, z: float, branch: int) -> float:
    """Largest horizontal distance [m] from the base's axis at which a surface point at world height
    ``z`` facing up is reached with margin on ``branch`` (8 directions, 1 cm steps): the reach circle."""
    b = model.base[:2, 3]
    rs = np.arange(0.05, 1.2, 0.01)
    best = 0.0
    for a in np.arange(8) * math.pi / 4:
        pts = np.column_stack([b[0] + rs * math.cos(a), b[1] + rs * math.sin(a), np.full(len(rs), z)])
        ok = reach(model, pts, np.tile([0.0, 0.0, 1.0], (len(rs), 1)), settings).ok[:, branch]
        if ok.any():
            best = max(best, float(rs[np.flatnonzero(ok).max()]))
    return best

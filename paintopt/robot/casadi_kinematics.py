"""CasADi symbolic forward kinematics and Jacobians built from a Pinocchio model.

PyPI ``pin`` ships without ``pinocchio.casadi``, so the kinematic chain is rebuilt here from the
model's joint placements and joint axes: for every joint ``i`` with parent ``p``,

    oMi = oMp * jointPlacements[i] * M_joint(q_i)

and a frame's pose is ``oMi[parentJoint] * frame.placement``. The Jacobian is assembled
analytically (geometric, LOCAL_WORLD_ALIGNED, rows ``[linear; angular]``): a revolute joint with
world axis ``a`` through ``o`` contributes ``[a x (p - o); a]``, a prismatic one ``[a; 0]``.
This matches ``pin.getFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` exactly.

Only 1-DoF revolute (bounded, nq = 1) and prismatic joints are supported, about any axis;
anything else (free-flyer, spherical, continuous joints with nq = 2, mimic, ...) raises
:class:`~paintopt.exceptions.RobotModelError`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from paintopt.exceptions import RobotModelError
from paintopt.robot.joints import joint_kinds

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class _Joint:
    """One supported joint: kind ``"R"`` or ``"P"``, unit axis in its own frame, q index."""

    kind: str
    axis: np.ndarray
    idx_q: int
    parent: int
    placement: pin.SE3


def _axis_rotation(axis: np.ndarray, angle: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """Rotation about a unit ``axis`` by ``angle`` [rad] (Rodrigues), simplified for x/y/z."""
    c, s = ca.cos(angle), ca.sin(angle)
    x, y, z = (float(v) for v in axis)
    if (x, y, z) == (1.0, 0.0, 0.0):
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if (x, y, z) == (0.0, 1.0, 0.0):
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if (x, y, z) == (0.0, 0.0, 1.0):
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    t = 1 - c
    return ca.vertcat(
        ca.horzcat(c + x * x * t, x * y * t - z * s, x * z * t + y * s),
        ca.horzcat(y * x * t + z * s, c + y * y * t, y * z * t - x * s),
        ca.horzcat(z * x * t - y * s, z * y * t + x * s, c + z * z * t),
    )


def _parse_joints(model: pin.Model) -> dict[int, _Joint]:
    """Every joint by its index (1 .. njoints - 1; 0, the universe, has none)."""
    joints: dict[int, _Joint] = {}
    for i, k in enumerate(joint_kinds(model)):
        if i == 0:
            continue
        if k.kind is None or k.axis is None:
            raise RobotModelError(
                f"joint {model.names[i]!r} has type {k.type_name}, which CasadiKinematics does not support "
                "(only 1-DoF revolute with limits and prismatic joints, any axis)"
            )
        jm = model.joints[i]
        joints[i] = _Joint(k.kind, k.axis, int(jm.idx_q), int(model.parents[i]), pin.SE3(model.jointPlacements[i]))
    return joints


class CasadiKinematics:
    """Symbolic kinematics of a serial (or tree) arm of revolute/prismatic joints.

    The model is fixed; the functions are built lazily per frame and cached. They are SX
    functions, so calling one with SX arguments inlines it into a larger expression graph (what
    the IK solvers do), and calling it with numbers evaluates it.

    Args:
        model: a Pinocchio model (e.g. ``Robot.model``, base pose baked in: poses are in world).
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.nq = int(model.nq)
        self._joints = _parse_joints(model)
        self._fk_cache: dict[str, ca.Function] = {}
        self._jac_cache: dict[str, ca.Function] = {}

    # ------------------------------------------------------------------ symbolic building blocks

    def frame_index(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = ", ".join(f.name for f in self.model.frames)
            raise RobotModelError(f"frame {frame!r} is not in the model (frames: {names})")
        return int(self.model.getFrameId(frame))

    def joint_placements(self, q: ca.SX | ca.MX) -> list[tuple[ca.SX, ca.SX]]:
        """World placements ``(p (3,), R (3,3))`` of every joint frame (index 0 = universe)."""
        out: list[tuple[ca.SX, ca.SX]] = [(ca.DM.zeros(3), ca.DM.eye(3))]
        for j in self._joints.values():
            p_par, r_par = out[j.parent]
            # parent * placement: constant part folded to numbers
            r0 = r_par @ ca.DM(j.placement.rotation)
            p0 = p_par + r_par @ ca.DM(j.placement.translation)
            qi = q[j.idx_q]
            if j.kind == "R":
                out.append((p0, r0 @ _axis_rotation(j.axis, qi)))
            else:
                out.append((p0 + r0 @ ca.DM(j.axis) * qi, r0))
        return out

    def frame_pose(self, q: ca.SX | ca.MX, frame: str) -> tuple[ca.SX, ca.SX]:
        """Symbolic world pose ``(p (3,), R (3,3))`` of ``frame`` at ``q``."""
        fid = self.frame_index(frame)
        f = self.model.frames[fid]
        placements = self.joint_placements(q)
        p_j, r_j = placements[int(f.parentJoint)]
        return p_j + r_j @ ca.DM(f.placement.translation), r_j @ ca.DM(f.placement.rotation)

    def frame_jacobian(self, q: ca.SX | ca.MX, frame: str) -> ca.SX:
        """Symbolic 6 x nq geometric Jacobian of ``frame``, LOCAL_WORLD_ALIGNED, ``[lin; ang]``."""
        fid = self.frame_index(frame)
        f = self.model.frames[fid]
        placements = self.joint_placements(q)
        p_j, r_j = placements[int(f.parentJoint)]
        p_f = p_j + r_j @ ca.DM(f.placement.translation)
        cols = [ca.DM.zeros(6, 1) for _ in range(self.nq)]
        k = int(f.parentJoint)
        while k > 0:
            jt = self._joints[k]
            o_k, r_k = placements[k]
            a = r_k @ ca.DM(jt.axis)
            if jt.kind == "R":
                cols[jt.idx_q] = ca.vertcat(ca.cross(a, p_f - o_k), a)
            else:
                cols[jt.idx_q] = ca.vertcat(a, ca.DM.zeros(3))
            k = jt.parent
        return ca.horzcat(*cols)

    # ------------------------------------------------------------------ functions

    def fk(self, frame: str) -> ca.Function:
        """``Function(q (nq,)) -> (p (3,), R (3,3))``: world pose of ``frame`` [m]."""
        if frame not in self._fk_cache:
            q = ca.SX.sym("q", self.nq)
            p, r = self.frame_pose(q, frame)
            self._fk_cache[frame] = ca.Function(f"fk_{frame}", [q], [p, r], ["q"], ["p", "R"])
        return self._fk_cache[frame]

    def jacobian(self, frame: str) -> ca.Function:
        """``Function(q (nq,)) -> J (6, nq)``: LOCAL_WORLD_ALIGNED ``[linear; angular]``."""
        if frame not in self._jac_cache:
            q = ca.SX.sym("q", self.nq)
            self._jac_cache[frame] = ca.Function(
                f"jac_{frame}", [q], [self.frame_jacobian(q, frame)], ["q"], ["J"]
            )
        return self._jac_cache[frame]

    def fingerprint(self) -> str:
        """A text that changes whenever the kinematics do (used to key compiled-code caches)."""
        parts = []
        for j in self._joints.values():
            parts.append(
                f"{j.kind}{j.idx_q}:{j.parent}:{np.round(j.axis, 12).tolist()}:"
                f"{np.round(j.placement.homogeneous, 12).tolist()}"
            )
        for f in self.model.frames:
            parts.append(f"{f.name}:{int(f.parentJoint)}:{np.round(f.placement.homogeneous, 12).tolist()}")
        return "|".join(parts)

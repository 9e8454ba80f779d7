"""What kind of joint each Pinocchio joint model is: the one place that reads joint-model names.

paintopt's kinematics (the symbolic CasADi chain, the batched validator FK, the IK's angle
wrapping, the validator's clearance-rate bounds) handle 1-DoF revolute and prismatic joints; a
joint is one of those when Pinocchio models it with ``nq = nv = 1`` as ``JointModelR{X,Y,Z}`` /
``JointModelP{X,Y,Z}`` (about / along a coordinate axis of the joint frame) or
``JointModelRevoluteUnaligned`` / ``JointModelPrismaticUnaligned`` (any axis). A URDF
``continuous`` joint is ``JointModelRUB*`` (unbounded revolute, ``nq = 2``: cos and sin), which is
none of these, like a free-flyer, a spherical or a mimic joint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
_UNALIGNED = {"JointModelRevoluteUnaligned": "R", "JointModelPrismaticUnaligned": "P"}


@dataclass(frozen=True)
class JointKind:
    """One joint model.

    Attributes:
        kind: ``"R"`` (revolute, 1 DoF, bounded), ``"P"`` (prismatic) or None (any other joint).
        axis: (3,) unit axis in the joint's own frame (None unless ``kind``).
        aligned: the axis is a coordinate axis of the joint frame (RX .. PZ).
        type_name: Pinocchio's ``shortname()`` of the joint model.
    """

    kind: Literal["R", "P"] | None
    axis: np.ndarray | None
    aligned: bool
    type_name: str

    @property
    def revolute(self) -> bool:
        return self.kind == "R"


def joint_kind(joint: Any) -> JointKind:
    """The :class:`JointKind` of a Pinocchio joint model (``model.joints[i]``)."""
    name = str(joint.shortname())
    if joint.nq != 1 or joint.nv != 1:
        return JointKind(None, None, False, name)
    tail = name.removeprefix("JointModel")
    if len(tail) == 2 and tail[0] in "RP" and tail[1] in _AXES:
        return JointKind("R" if tail[0] == "R" else "P", np.array(_AXES[tail[1]]), True, name)
    if name in _UNALIGNED:
        axis = np.asarray(joint.extract().axis, dtype=float)
        n = float(np.linalg.norm(axis))
        if n < 1e-12:  # no direction: not a joint the kinematics can move
            return JointKind(None, None, False, name)
        return JointKind("R" if _UNALIGNED[name] == "R" else "P", axis / n, False, name)
    return JointKind(None, None, False, name)


def joint_kinds(model: Any) -> list[JointKind]:
    """:func:`joint_kind` of every joint, by joint index; 0, the universe, is kind None (Pinocchio
    keeps a placeholder model there that reads like a revolute one)."""
    universe = JointKind(None, None, False, str(model.joints[0].shortname()))
    return [universe, *(joint_kind(model.joints[j]) for j in range(1, model.njoints))]


def revolute_mask(model: Any) -> np.ndarray:
    """(nq,) True at the configuration index of each 1-DoF revolute joint (2 pi periodic)."""
    mask = np.zeros(model.nq, dtype=bool)
    for j, k in enumerate(joint_kinds(model)):
        if k.revolute:
            mask[model.joints[j].idx_q] = True
    return mask

"""Configuration branches of a 6-axis arm and the flips between them along a joint path.

A configuration flip is a change of the arm's configuration branch between consecutive reached
waypoints: shoulder (wrist centre in front of / behind the shoulder-lift axis in the arm plane),
elbow (the way the elbow bends about the shoulder-lift axis: the sign of
``((W - S) x (E - S)) . a_2`` with S, E, W the origins of joints 2, 3, 4 and ``a_2`` the joint-2
axis; for a UR arm the sign of ``sin(elbow)``, the two elbow solutions of its analytic IK) or
wrist (sign of ``sin(wrist_2)``). The elbow branch is measured in the arm's own plane, not
against the vertical as :func:`~paintopt.ik.base.elbow_up` (the start preference) does: with the
arm folded, the shoulder-wrist line passes the vertical and "above the line" changes sign while
the joints move by a few milliradians, which is no reconfiguration.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, overload

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot


def configuration_branch(robot: Robot, q: np.ndarray, *, data: Any = None) -> tuple[int, int, int]:
    """``(shoulder, elbow, wrist)`` branch signs (+1 / -1) of ``q`` (see the module docstring)."""
    model = robot.model
    data = data if data is not None else model.createData()
    pin.computeJointJacobians(model, data, np.asarray(q, dtype=float))  # also the FK
    lift = pin.getJointJacobian(model, data, 2, pin.LOCAL_WORLD_ALIGNED)[3:, model.joints[2].idx_v]
    s_, e_, w_ = (data.oMi[min(i, model.njoints - 1)].translation for i in (2, 3, 4))
    elbow = 1 if float(np.cross(w_ - s_, e_ - s_) @ lift) >= 0.0 else -1
    up = pin.getJointJacobian(model, data, 1, pin.LOCAL_WORLD_ALIGNED)[3:, model.joints[1].idx_v]
    forward = np.cross(lift, up)  # in the arm plane, horizontal
    wc = data.oMi[min(5, model.njoints - 1)].translation - data.oMi[2].translation
    shoulder = 1 if float(forward @ wc) >= 0.0 else -1
    wrist = 1 if math.sin(float(q[min(4, q.size - 1)])) >= 0.0 else -1
    return shoulder, elbow, wrist


def flip_steps(robot: Robot, q: np.ndarray, reached: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i, j)`` of consecutive reached waypoints whose configuration branch differs."""
    idx = np.flatnonzero(reached)
    if idx.size < 2:
        return idx[:0], idx[:0]
    data = robot.model.createData()
    branches = np.array([configuration_branch(robot, q[i], data=data) for i in idx])
    at = np.flatnonzero(np.any(branches[1:] != branches[:-1], axis=1))
    return idx[at], idx[at + 1]


@overload
def count_flips(robot: Robot, q: np.ndarray, reached: np.ndarray, stroke: None = None) -> tuple[int, float]: ...
@overload
def count_flips(
    robot: Robot, q: np.ndarray, reached: np.ndarray, stroke: np.ndarray
) -> tuple[int, float, int, int]: ...
def count_flips(
    robot: Robot, q: np.ndarray, reached: np.ndarray, stroke: np.ndarray | None = None
) -> tuple[int, float] | tuple[int, float, int, int]:
    """Configuration flips and the largest joint step [rad] between consecutive reached waypoints.

    With ``stroke`` (the ToolPath's stroke index per waypoint, -1 off strokes), also the flips
    within strokes (both waypoints on the same stroke) and on transitions (the others):
    ``(flips, step, in_strokes, on_transitions)``.
    """
    i, j = flip_steps(robot, q, reached)
    idx = np.flatnonzero(reached)
    step = float(np.max(np.abs(np.diff(q[idx], axis=0)))) if idx.size >= 2 else 0.0
    if stroke is None:
        return int(i.size), step
    stroke = np.asarray(stroke)
    inside = int(np.sum((stroke[i] == stroke[j]) & (stroke[i] >= 0)))
    return int(i.size), step, inside, int(i.size) - inside

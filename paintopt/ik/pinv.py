"""The reference IK: Newton-Raphson with the Moore-Penrose pseudo-inverse of the Jacobian.

    q <- clip(q + gain * pinv(J(q)) e(q), lower, upper)

until the task error is within tolerance or ``ik.max_iterations`` is spent. The task is

* position only (``ik.pinv_orientation: false``): ``e = p_target - p``, ``J = J_lin`` (3 x nq);
* position + spray axis (orientation on, ``spray_axis_rotation: free``): 5-D, the angular error
  ``z x z_target`` and the angular Jacobian both projected on the tcp's current x and y axes
  (the rotation about the spray axis is left free);
* full pose (orientation on, 6-D): ``e = [p_target - p; log3(R_target R^T)]`` (world-aligned).

Joint limits are kept by clamping every iterate; collisions are not avoided, only checked (by
the shared :meth:`IKSolver.check`) and reported in the result's message. This is the yardstick
the CasADi solver is compared against (``paintopt compare-ik``), so it is deliberately plain: no
damping, no step limit, no restarts. Singular directions are cut by the pseudo-inverse's
relative singular-value threshold ``PINV_RCOND``.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from paintopt.ik.base import IKResult, IKSolver, pose_errors
from paintopt.problem import IKSettings

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)

#: singular values below this fraction of the largest are treated as zero
PINV_RCOND = 1e-6


class PinvIK(IKSolver):
    """Pseudo-inverse Newton-Raphson IK (see the module docstring).

    Args:
        robot: the Robot.
        settings: the ``ik`` section: ``pinv_gain``, ``pinv_orientation``, ``position_tolerance``
            [m], ``axis_tolerance_deg`` (axis / rotation tolerance) and ``max_iterations``.
        world: a CollisionWorld used only to report collisions, or None.
    """

    name = "pinv"

    def __init__(self, robot: Robot, *, settings: IKSettings, world: CollisionWorld | None = None) -> None:
        super().__init__(robot, settings=settings, world=world)
        self.gain = float(settings.pinv_gain)
        self.orientation = bool(settings.pinv_orientation)
        self._fid = robot.frame_id(robot.tcp_frame)

    def _task(self, q: np.ndarray, target: np.ndarray, axis_only: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(error e, task Jacobian J, achieved pose)`` at ``q``."""
        model, data = self.robot.model, self._data
        jac = pin.computeFrameJacobian(model, data, q, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        pose = data.oMf[self._fid]  # placed by the Jacobian's forward kinematics
        rot, pos = pose.rotation, pose.translation
        e_pos = target[:3, 3] - pos
        if not self.orientation:
            return e_pos, jac[:3], pose.homogeneous
        if axis_only:
            e_ang = np.cross(rot[:, 2], target[:3, 2])
            if float(rot[:, 2] @ target[:3, 2]) < 0.0 and np.linalg.norm(e_ang) < 1e-9:
                e_ang = rot[:, 0] * math.pi  # anti-parallel: turn about any perpendicular axis
            basis = rot[:, :2].T  # (2, 3): rotations about the spray axis are free
            return (np.concatenate([e_pos, basis @ e_ang]), np.vstack([jac[:3], basis @ jac[3:]]),
                    pose.homogeneous)
        e_ang = pin.log3(target[:3, :3] @ rot.T)
        return np.concatenate([e_pos, e_ang]), jac, pose.homogeneous

    def _converged(self, achieved: np.ndarray, target: np.ndarray, axis_only: bool) -> tuple[bool, float, float, float]:
        pos, axis, rot = pose_errors(achieved, target)
        ok = pos <= self.settings.position_tolerance
        if self.orientation:
            ok = ok and (axis if axis_only else rot) <= self.settings.axis_tolerance_deg
        return ok, pos, axis, rot

    def solve_pose(self, target: np.ndarray, q_seed: np.ndarray, *, axis_only: bool | None = None) -> IKResult:
        """Iterate from ``q_seed`` (warm start) toward ``target`` (4, 4); see the module docstring."""
        axis_only = self.axis_only_default if axis_only is None else axis_only
        t0 = time.perf_counter()
        target = np.asarray(target, dtype=float)
        q = np.clip(np.asarray(q_seed, dtype=float), self.lower, self.upper)
        it = 0
        while True:
            e, jac, achieved = self._task(q, target, axis_only)
            ok, pos, axis, rot = self._converged(achieved, target, axis_only)
            if ok or it >= self.settings.max_iterations:
                break
            q = np.clip(q + self.gain * (np.linalg.pinv(jac, rcond=PINV_RCOND) @ e), self.lower, self.upper)
            it += 1
        elapsed = time.perf_counter() - t0  # the report-only collision check is not the solver's time
        message = f"converged in {it} iterations" if ok else f"not converged after {it} iterations"
        if self.world is not None:
            hits = self.world.colliding(q)
            if hits:
                message += f"; collisions (not avoided): {', '.join(hits[:4])}" + (" ..." if len(hits) > 4 else "")
        return IKResult(q=q, success=bool(ok), position_error=pos, axis_error_deg=axis, iterations=it,
                        time_s=elapsed, message=message, rotation_error_deg=rot, method="pinv")

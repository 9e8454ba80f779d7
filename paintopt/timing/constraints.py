"""Constraints of the time parameterization, in toppra's canonical-linear form.

TOPP-RA works on ``x = sd^2`` (``sd = ds/dt``) and ``u = sdd`` at gridpoints ``s_i``. Joint velocity
and acceleration limits are toppra's own constraint classes; the paint speed on spray-on runs is
a bound on ``x`` alone: the speed of the reference point (TCP or spray spot, see ``tcp_rate``)
is ``|J_r(q(s)) q'(s)| * sd = w(s) * sd``, so a speed band
``[v_lo, v_hi]`` is ``(v_lo / w)^2 <= x <= (v_hi / w)^2``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import toppra.constraint as tc

from paintopt.problem import LimitSettings

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JointLimits:
    """Joint limits the trajectory must respect, already scaled.

    Attributes:
        velocity: (n,) [rad/s];  acceleration: (n,) [rad/s^2] (inf = none).
        lower, upper: (n,) position limits [rad].
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def from_robot(cls, robot: Robot, limits: LimitSettings) -> "JointLimits":
        """The robot's limits (from its limits YAML) times ``limits.velocity_scale`` / ``acceleration_scale``."""
        return cls(
            velocity=np.asarray(robot.velocity_limit, dtype=float) * limits.velocity_scale,
            acceleration=np.asarray(robot.acceleration_limit, dtype=float) * limits.acceleration_scale,
            lower=np.asarray(robot.lower, dtype=float),
            upper=np.asarray(robot.upper, dtype=float),
        )

    def toppra_constraints(self, *, vel_factor: float = 1.0, acc_factor: float = 1.0) -> list[tc.Constraint]:
        """toppra joint velocity and acceleration constraints, shrunk by the given factors."""
        out: list[tc.Constraint] = [tc.JointVelocityConstraint(self.velocity * vel_factor)]
        acc = self.acceleration * acc_factor
        if np.all(np.isfinite(acc)):
            a = np.stack([-acc, acc], axis=1)
            out.append(tc.JointAccelerationConstraint(a, discretization_scheme=tc.DiscretizationType.Interpolation))
        else:
            log.warning("no joint acceleration limit on some joints: only velocity limits are enforced")
        return out


class TcpSpeedBand(tc.LinearConstraint):
    """Reference-point speed band on chosen gridpoints: ``v_lo <= w(s_i) * sd_i <= v_hi``.

    Args:
        gridpoints: (N+1,) the gridpoints this constraint is evaluated on [m].
        w: (N+1,) reference-point speed per unit path speed, ``|J_r q'(s_i)|`` [m/m].
        v_lo: (N+1,) lower speed bound [m/s] (0 = none).
        v_hi: (N+1,) upper speed bound [m/s] (inf = none).
    """

    def __init__(self, gridpoints: np.ndarray, w: np.ndarray, v_lo: np.ndarray, v_hi: np.ndarray) -> None:
        super().__init__()
        self.gridpoints = np.asarray(gridpoints, dtype=float)
        w = np.maximum(np.asarray(w, dtype=float), 1e-12)
        self.x_lo = (np.asarray(v_lo, dtype=float) / w) ** 2
        self.x_hi = np.where(np.isfinite(v_hi), (np.asarray(v_hi, dtype=float) / w) ** 2, np.inf)
        self.dof = None
        self._format_string = "    TCP speed band\n"

    def get_dof(self):  # the band does not depend on the joint count
        return None

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        if len(gridpoints) != len(self.gridpoints) or not np.allclose(gridpoints, self.gridpoints):
            raise ValueError("TcpSpeedBand was built for other gridpoints")
        # toppra's solver wrapper wants finite bounds; 1e8 is far above any reachable sd^2
        xbound = np.stack([self.x_lo, np.minimum(self.x_hi, 1e8)], axis=1)
        return None, None, None, None, None, None, xbound


def tcp_rate(robot: Robot, q: np.ndarray, dq_ds: np.ndarray, *, offset: float = 0.0) -> np.ndarray:
    """Speed of the reference point per unit path speed, ``|J_r(q_i) q'_i|`` [m/m].

    The reference point is ``offset`` [m] ahead of the TCP along its +z (the spray axis):
    0 = the TCP, the standoff = the spray spot on the part. Its velocity is
    ``v + offset * (omega x z) = (J_v - offset [z]x J_w) qd``.
    """
    model, data = robot.model, robot.create_data()
    fid = robot.frame_id(robot.tcp_frame)
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    out = np.empty(len(q))
    for i in range(len(q)):
        # one call: forward kinematics, the frame placement and its Jacobian
        J = pin.computeFrameJacobian(model, data, q[i], fid, lwa)
        v = J[:3] @ dq_ds[i]
        if offset:
            z = data.oMf[fid].rotation[:, 2]
            v = v + offset * np.cross(J[3:] @ dq_ds[i], z)
        out[i] = math.sqrt(v @ v)
    return out


def max_constant_speed(
    q1: np.ndarray, q2: np.ndarray, w: np.ndarray, dw: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fastest constant reference-point speed at each gridpoint under the joint limits.

    At constant speed v, ``sd = v / w`` and ``sdd = sd * d(sd)/ds = -v^2 w' / w^3``, so
    ``qd = v q' / w`` and ``qdd = v^2 (q'' / w^2 - q' w' / w^3)``: joint velocity scales with v,
    acceleration with v^2.

    Args:
        q1, q2: (N, n) path derivatives q'(s), q''(s);  w, dw: (N,) w(s) and w'(s).
        velocity, acceleration: (n,) joint limits.

    Returns:
        (v_max (N,) [m/s], binding joint (N,), binding kind (N,) 0 = velocity, 1 = acceleration).
    """
    wv = np.maximum(w, 1e-12)[:, None]
    qd_unit = np.abs(q1 / wv)  # joint velocity at v = 1
    qdd_unit = np.abs(q2 / wv**2 - q1 * dw[:, None] / wv**3)  # joint acceleration at v = 1
    with np.errstate(divide="ignore"):
        v_vel = np.where(qd_unit > 0, velocity[None, :] / qd_unit, np.inf)
        v_acc = np.where(qdd_unit > 0, np.sqrt(acceleration[None, :] / qdd_unit), np.inf)
    both = np.concatenate([v_vel, v_acc], axis=1)
    k = np.argmin(both, axis=1)
    n = q1.shape[1]
    return both[np.arange(len(k)), k], k % n, k // n

"""Named, weighted least-squares cost terms of the CasADi IK (crocoddyl style).

Every term is a residual ``r(q, params)`` with a weight ``w``; the cost is
``sum_i w_i * |r_i|^2``. Each ``ik.weights.*`` key maps to exactly one term:

=============  ==================================  ==========================================
term           residual                            meaning
=============  ==================================  ==========================================
position       p_tcp(q) - p_target  [m]             TCP on the target point
axis           z_tcp(q) - z_target  (unit vectors)  spray axis on the target axis
roll           x_tcp(q) - x_target  (unit vectors)  rotation about the spray axis (6-D only)
previous       q - q_prev  [rad]                    stay close to the previous waypoint
nominal        q - q_home  [rad]                    stay close to the nominal configuration
smoothness     q_k - q_{k-1}  [rad]                 joint steps inside a stroke (stroke mode)
=============  ==================================  ==========================================

The unit-vector differences are chordal distances: ``|z - z_t| = 2 sin(angle / 2)``, smooth
everywhere (unlike ``acos``), so both the Gauss-Newton fast path and the NLP minimise the same
smooth least-squares cost.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import casadi as ca

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CostTerm:
    """One weighted residual: ``weight * |residual|^2``."""

    name: str
    residual: ca.SX
    weight: float


@dataclass
class CostSum:
    """An ordered set of named cost terms (names unique); terms with weight 0 are dropped."""

    terms: dict[str, CostTerm] = field(default_factory=dict)

    def add(self, name: str, residual: ca.SX, weight: float) -> None:
        if name in self.terms:
            raise ValueError(f"cost term {name!r} added twice")
        if weight < 0:
            raise ValueError(f"cost term {name!r}: weight must be >= 0, got {weight}")
        if weight > 0:
            self.terms[name] = CostTerm(name, residual, float(weight))

    @property
    def names(self) -> list[str]:
        return list(self.terms)

    def weighted_residual(self) -> ca.SX:
        """All residuals stacked, each scaled by sqrt(weight): cost = |r|^2."""
        return ca.vertcat(*(ca.sqrt(t.weight) * ca.vec(t.residual) for t in self.terms.values()))

    def value(self) -> ca.SX:
        return ca.sum1(ca.vertcat(*(t.weight * ca.sumsqr(t.residual) for t in self.terms.values())))


@dataclass(frozen=True)
class PoseParams:
    """Symbolic parameters of one waypoint problem."""

    p_target: ca.SX  # (3,) [m]
    r_target: ca.SX  # (3, 3) rotation, columns = target x, y, z axes
    q_prev: ca.SX  # (nq,) [rad]
    q_nominal: ca.SX  # (nq,) [rad]

    @classmethod
    def symbols(cls, nq: int, suffix: str = "") -> "PoseParams":
        return cls(
            ca.SX.sym("p_target" + suffix, 3),
            ca.SX.sym("R_target" + suffix, 3, 3),
            ca.SX.sym("q_prev" + suffix, nq),
            ca.SX.sym("q_nominal" + suffix, nq),
        )

    def vector(self) -> ca.SX:
        """All parameters as one column (p, vec(R) column-major, q_prev, q_nominal)."""
        return ca.vertcat(self.p_target, ca.vec(self.r_target), self.q_prev, self.q_nominal)


def tracking_residuals(p: ca.SX, rot: ca.SX, params: PoseParams, *, roll_fixed: bool) -> dict[str, ca.SX]:
    """Residuals of the tracking terms of one waypoint: position, axis and (if fixed) roll."""
    out = {"position": p - params.p_target, "axis": rot[:, 2] - params.r_target[:, 2]}
    if roll_fixed:
        out["roll"] = rot[:, 0] - params.r_target[:, 0]
    return out


def regularisation_residuals(q: ca.SX, params: PoseParams) -> dict[str, ca.SX]:
    """Residuals of the ``previous`` and ``nominal`` terms of one waypoint."""
    return {"previous": q - params.q_prev, "nominal": q - params.q_nominal}


def weight_of(weights: object, name: str) -> float:
    """The ``ik.weights`` value of term ``name`` [1]."""
    return float(getattr(weights, name))

"""Forward kinematics of many configurations at once, vectorised over the samples.

The validator resamples a trajectory at ~10^4-10^5 configurations; a Pinocchio call per
configuration costs ~3 us each in Python overhead alone. Here every joint's world placement is
computed for all samples with a few batched numpy products: ``oMi[j] = oMi[parent] *
jointPlacement[j] * X_j(q_j)``. Revolute and prismatic joints about / along a coordinate axis (RX .. PZ)
are handled; a model with any other joint type falls back to Pinocchio per
configuration (same result, slower).
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from paintopt.robot.joints import joint_kind

log = logging.getLogger(__name__)


def _joint_kind(joint) -> tuple[str, np.ndarray] | None:
    """("R" | "P", unit axis) of a one-dof joint about / along a coordinate axis, else None."""
    k = joint_kind(joint)
    return (k.kind, k.axis) if k.kind is not None and k.axis is not None and k.aligned else None


def _lincomb(A: np.ndarray, w) -> np.ndarray:
    """sum_j A[:, j] * w[j] over the non-zero constant weights (arrays are always used)."""
    out = None
    for j in range(3):
        wj = w[j]
        if isinstance(wj, float) and wj == 0.0:
            continue
        term = A[:, j] if (isinstance(wj, float) and wj == 1.0) else A[:, j] * wj
        out = term if out is None else out + term
    return np.zeros_like(A[:, 0]) if out is None else out


def _times_const(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(3, 3, N) stack times a constant (3, 3): column k = sum_j A[:, j] B[j, k]."""
    if np.array_equal(B, np.eye(3)):
        return A
    return np.stack([_lincomb(A, [float(B[j, k]) for j in range(3)]) for k in range(3)], axis=1)


def _apply_const(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, 3, N) stack applied to a constant vector (3,) -> (3, N)."""
    return _lincomb(A, [float(x) for x in v])


def _times_axis_rotation(A: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(3, 3, N) stack times rotations by ``angle`` (N,) about the coordinate ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    i = int(np.argmax(np.abs(axis)))
    a, b = (i + 1) % 3, (i + 2) % 3  # right-handed (a, b, i)
    cols = [A[:, 0], A[:, 1], A[:, 2]]  # column i stays, a and b turn
    cols[a] = A[:, a] * c + A[:, b] * s
    cols[b] = A[:, b] * c - A[:, a] * s
    return np.stack(cols, axis=1)


class BatchKinematics:
    """World placements of joints, frames and collision geometries for (N, nq) configurations.

    Args:
        model: a ``pin.Model`` (its root placement holds the robot's base pose).
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        kinds = [_joint_kind(model.joints[j]) for j in range(1, model.njoints)]
        self.vectorised = all(k is not None for k in kinds)
        if not self.vectorised:
            log.debug("batch kinematics: unsupported joint type, using Pinocchio per configuration")
        self._kinds: list[tuple[str, np.ndarray] | None] = [None, *kinds]
        self._parent = [int(p) for p in model.parents]
        self._iq = [int(model.joints[j].idx_q) for j in range(model.njoints)]
        self._place_R = [np.asarray(model.jointPlacements[j].rotation, dtype=float) for j in range(model.njoints)]
        self._place_p = [np.asarray(model.jointPlacements[j].translation, dtype=float) for j in range(model.njoints)]
        self._last: tuple[np.ndarray, np.ndarray, tuple[list[np.ndarray], list[np.ndarray]]] | None = None

    def soa(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per joint: rotation (3, 3, N) and position (3, N) in world (structure of arrays).

        The last result is kept for the same (unchanged) array: the validator asks for the TCP
        and for the collision elements of the same dense samples. Do not mutate the result."""
        if self._last is not None and self._last[0] is q and np.array_equal(self._last[1], q):
            return self._last[2]
        out = self._soa(np.asarray(q, dtype=float).reshape(-1, self.model.nq))
        self._last = (q, np.array(q, copy=True), out)
        return out

    def _soa(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        n, J = len(q), self.model.njoints
        Rs: list[np.ndarray] = [np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))]
        ps: list[np.ndarray] = [np.zeros((3, n))]
        if not self.vectorised:
            R = np.empty((J, 3, 3, n))
            p = np.empty((J, 3, n))
            for k in range(n):
                pin.forwardKinematics(self.model, self.data, q[k])
                for j in range(J):
                    R[j, :, :, k] = self.data.oMi[j].rotation
                    p[j, :, k] = self.data.oMi[j].translation
            return list(R), list(p)
        for j in range(1, J):
            jk = self._kinds[j]
            assert jk is not None  # vectorised: every moving joint has a kind
            kind, axis = jk
            par = self._parent[j]
            # parent * placement: the joint's frame before its motion
            Rb = _times_const(Rs[par], self._place_R[j])
            pb = ps[par] + _apply_const(Rs[par], self._place_p[j])
            qj = q[:, self._iq[j]]
            if kind == "R":
                Rs.append(_times_axis_rotation(Rb, axis, qj))
                ps.append(pb)
            else:
                Rs.append(Rb)
                ps.append(pb + _apply_const(Rb, axis) * qj[None])
        return Rs, ps

    def joints(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (njoints, N, 3, 3) and positions (njoints, N, 3) of every joint frame in world."""
        Rs, ps = self.soa(q)
        return np.stack([np.moveaxis(R, 2, 0) for R in Rs]), np.stack([p.T for p in ps])

    def frame(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """(N, 4, 4) world poses of frame ``frame_id``."""
        Rs, ps = self.soa(q)
        f = self.model.frames[frame_id]
        R, p = _place(Rs[f.parentJoint], ps[f.parentJoint], f.placement)
        out = np.zeros((R.shape[2], 4, 4))
        out[:, :3, :3] = np.moveaxis(R, 2, 0)
        out[:, :3, 3] = p.T
        out[:, 3, 3] = 1.0
        return out

    def geometries(self, q: np.ndarray, geometry_objects) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (E, N, 3, 3) and origins (E, N, 3) of the given geometry objects in world."""
        Rs, ps = self.soa(q)
        n = len(ps[0][0])
        Rg = np.empty((len(geometry_objects), n, 3, 3))
        pg = np.empty((len(geometry_objects), n, 3))
        for e, g in enumerate(geometry_objects):
            j = int(g.parentJoint)
            R, p = _place(Rs[j], ps[j], g.placement)
            Rg[e] = np.moveaxis(R, 2, 0)
            pg[e] = p.T
        return Rg, pg


def _place(R: np.ndarray, p: np.ndarray, placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) SoA stacks times a constant placement."""
    return (_times_const(R, np.asarray(placement.rotation, dtype=float)),
            p + _apply_const(R, np.asarray(placement.translation, dtype=float)))

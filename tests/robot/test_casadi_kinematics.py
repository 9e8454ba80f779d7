"""CasadiKinematics against numeric Pinocchio (independent implementation) and finite differences."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from paintopt.exceptions import RobotModelError
from paintopt.robot.casadi_kinematics import CasadiKinematics

URDF = Path(__file__).resolve().parents[2] / "robots" / "ur5" / "ur5_spray.urdf"
N_CONFIGS = 1000


def _ur5_model() -> pin.Model:
    if not URDF.is_file():
        pytest.skip(f"{URDF} not present")
    model = pin.buildModelFromUrdf(str(URDF))
    # a non-trivial base pose, as Robot bakes it into the model
    base = pin.SE3(pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.array([0.2, -0.1, 0.3]))
    model.jointPlacements[1] = base * model.jointPlacements[1]
    for i, f in enumerate(model.frames):
        if f.parentJoint == 0:
            f.placement = base * f.placement
            model.frames[i] = f
    return model


def _mixed_model() -> pin.Model:
    """Revolute about x/y/z and an unaligned axis, prismatic x/y/z and unaligned, fixed frames."""
    model = pin.Model()
    rng = np.random.default_rng(3)
    joints = [
        pin.JointModelRZ(), pin.JointModelPX(), pin.JointModelRevoluteUnaligned(0.3, -0.5, 0.81),
        pin.JointModelRY(), pin.JointModelPrismaticUnaligned(-0.2, 0.7, 0.4), pin.JointModelPY(),
        pin.JointModelRX(), pin.JointModelPZ(),
    ]
    parent = 0
    for i, jm in enumerate(joints):
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3)), rng.uniform(-0.3, 0.3, 3))
        parent = model.addJoint(parent, jm, placement, f"j{i}")
        model.addJointFrame(parent)
        body = model.addBodyFrame(f"link{i}", parent, pin.SE3.Identity(), -1)
    tip = pin.SE3(pin.rpy.rpyToMatrix(0.4, 0.2, -0.7), np.array([0.05, 0.1, 0.2]))
    model.addFrame(pin.Frame("tip", parent, body, tip, pin.FrameType.OP_FRAME))
    return model


def _random_q(model: pin.Model, n: int, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, np.pi)
    lo, hi = np.maximum(lo, -2 * np.pi), np.minimum(hi, 2 * np.pi)
    lo = np.where(hi > lo, lo, -np.pi)
    hi = np.where(hi > lo, hi, np.pi)
    return rng.uniform(lo, hi, size=(n, model.nq))


def _compare(model: pin.Model, frames: list[str], n: int) -> None:
    kin = CasadiKinematics(model)
    data = model.createData()
    rng = np.random.default_rng(0)
    qs = _random_q(model, n, rng)
    for frame in frames:
        fid = model.getFrameId(frame)
        fk = kin.fk(frame).map(n)
        jac = kin.jacobian(frame).map(n)
        p_all, r_all = (np.array(x) for x in fk(qs.T))
        j_all = np.array(jac(qs.T))
        r_all = r_all.reshape(3, n, 3)  # horzcat of n 3x3 blocks
        j_all = j_all.reshape(6, n, model.nq)
        for k, q in enumerate(qs):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            m = data.oMf[fid]
            j_ref = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(p_all[:, k], m.translation, atol=1e-10, rtol=0)
            np.testing.assert_allclose(r_all[:, k, :], m.rotation, atol=1e-10, rtol=0)
            np.testing.assert_allclose(j_all[:, k, :], j_ref, atol=1e-10, rtol=0)


def test_ur5_fk_and_jacobian_match_pinocchio():
    _compare(_ur5_model(), ["tcp", "tool0"], N_CONFIGS)


def test_mixed_joint_model_matches_pinocchio():
    _compare(_mixed_model(), ["tip", "link3", "link7"], N_CONFIGS)


@pytest.mark.parametrize("builder,frame", [(_ur5_model, "tcp"), (_mixed_model, "tip")])
def test_jacobian_matches_finite_differences(builder, frame):
    model = builder()
    kin = CasadiKinematics(model)
    fk, jac = kin.fk(frame), kin.jacobian(frame)
    rng = np.random.default_rng(1)
    h = 1e-6
    for q in _random_q(model, 20, rng):
        p0, r0 = (np.array(x) for x in fk(q))
        j = np.array(jac(q))
        for i in range(model.nq):
            dq = np.zeros(model.nq)
            dq[i] = h
            pp, rp = (np.array(x) for x in fk(q + dq))
            pm, rm = (np.array(x) for x in fk(q - dq))
            v = (pp - pm).ravel() / (2 * h)
            dr = (rp - rm) / (2 * h) @ r0.T  # = skew(omega) in world
            w = np.array([dr[2, 1], dr[0, 2], dr[1, 0]])
            np.testing.assert_allclose(j[:3, i], v, atol=1e-7)
            np.testing.assert_allclose(j[3:, i], w, atol=1e-7)


def test_symbolic_pose_inlines_into_sx_graph():
    import casadi as ca

    model = _mixed_model()
    kin = CasadiKinematics(model)
    q = ca.SX.sym("q", model.nq)
    p, _ = kin.frame_pose(q, "tip")
    f = ca.Function("f", [q], [ca.jacobian(p, q)])
    q0 = _random_q(model, 1, np.random.default_rng(2))[0]
    np.testing.assert_allclose(np.array(f(q0)), np.array(kin.jacobian("tip")(q0))[:3], atol=1e-10)


def test_unsupported_joint_and_missing_frame_raise():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(RobotModelError, match="ball"):
        CasadiKinematics(model)
    model = pin.Model()
    model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "continuous")
    with pytest.raises(RobotModelError, match="continuous"):
        CasadiKinematics(model)
    kin = CasadiKinematics(_mixed_model())
    with pytest.raises(RobotModelError, match="no_such_frame"):
        kin.fk("no_such_frame")

"""Batched forward kinematics against Pinocchio, one configuration at a time."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from paintopt.validate.kinematics import BatchKinematics


def test_frames_and_geometries_match_pinocchio(ur5):
    rng = np.random.default_rng(0)
    q = rng.uniform(ur5.lower, ur5.upper, (30, ur5.nq))
    kin = BatchKinematics(ur5.model)
    assert kin.vectorised
    data = ur5.model.createData()
    gdata = ur5.collision_model.createData()
    geoms = list(ur5.collision_model.geometryObjects)
    fid = ur5.frame_id(ur5.tcp_frame)
    T = kin.frame(q, fid)
    Rj, pj = kin.joints(q)
    Rg, pg = kin.geometries(q, geoms)
    for k in range(len(q)):
        pin.forwardKinematics(ur5.model, data, q[k])
        pin.updateFramePlacements(ur5.model, data)
        pin.updateGeometryPlacements(ur5.model, data, ur5.collision_model, gdata)
        assert np.allclose(T[k], data.oMf[fid].homogeneous, atol=1e-12)
        for j in range(ur5.model.njoints):
            assert np.allclose(Rj[j, k], data.oMi[j].rotation, atol=1e-12)
            assert np.allclose(pj[j, k], data.oMi[j].translation, atol=1e-12)
        for e in range(len(geoms)):
            assert np.allclose(Rg[e, k], gdata.oMg[e].rotation, atol=1e-12)
            assert np.allclose(pg[e, k], gdata.oMg[e].translation, atol=1e-12)


@pytest.mark.parametrize("axis", ["X", "Y", "Z"])
def test_axis_joints_and_prismatic(axis):
    """A small chain with every coordinate-axis revolute and prismatic joint, and an offset root."""
    model = pin.Model()
    root = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.1, -0.2, 0.3]))
    j1 = model.addJoint(0, getattr(pin, f"JointModelR{axis}")(), root, "r")
    place = pin.SE3(pin.utils.rpyToMatrix(-0.4, 0.1, 0.2), np.array([0.0, 0.2, 0.1]))
    j2 = model.addJoint(j1, getattr(pin, f"JointModelP{axis}")(), place, "p")
    j3 = model.addJoint(j2, pin.JointModelRZ(), place, "r2")
    model.addFrame(pin.Frame("tip", j3, pin.SE3(np.eye(3), np.array([0.05, 0.0, 0.1])), pin.FrameType.OP_FRAME))
    kin = BatchKinematics(model)
    assert kin.vectorised
    q = np.random.default_rng(1).uniform(-2, 2, (10, model.nq))
    T = kin.frame(q, model.getFrameId("tip"))
    data = model.createData()
    for k in range(len(q)):
        pin.framesForwardKinematics(model, data, q[k])
        assert np.allclose(T[k], data.oMf[model.getFrameId("tip")].homogeneous, atol=1e-12)


def test_unsupported_joint_falls_back():
    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), pin.SE3.Identity(), "u")
    model.addFrame(pin.Frame("tip", j1, pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    kin = BatchKinematics(model)
    assert not kin.vectorised
    q = np.array([[0.3], [-1.2]])
    T = kin.frame(q, model.getFrameId("tip"))
    data = model.createData()
    for k in range(2):
        pin.framesForwardKinematics(model, data, q[k])
        assert np.allclose(T[k], data.oMf[model.getFrameId("tip")].homogeneous, atol=1e-12)

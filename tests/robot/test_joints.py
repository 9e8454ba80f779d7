"""Joint kinds against what Pinocchio's joint models do: the UR5 URDF and a small URDF with
aligned, unaligned, prismatic, continuous and fixed joints (read back from the URDF text itself)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from paintopt.exceptions import RobotModelError
from paintopt.problem import PACKAGE_ROOT
from paintopt.robot.casadi_kinematics import CasadiKinematics
from paintopt.robot.joints import joint_kind, joint_kinds, revolute_mask
from paintopt.validate.kinematics import BatchKinematics

UR5_URDF = PACKAGE_ROOT / "robots" / "ur5" / "ur5_spray.urdf"

SMALL = """<?xml version="1.0"?>
<robot name="small">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="l5"/>
  <link name="l6"/>
  <joint name="r_z" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="r_tilted" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0.6 0.8"/>
    <origin xyz="0.1 0 0" rpy="0.2 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="p_x" type="prismatic"><parent link="l2"/><child link="l3"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="p_tilted" type="prismatic"><parent link="l3"/><child link="l4"/><axis xyz="3 0 4"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="spin" type="continuous"><parent link="l4"/><child link="l5"/><axis xyz="0 1 0"/></joint>
  <joint name="bolted" type="fixed"><parent link="l5"/><child link="l6"/><origin xyz="0 0 0.05"/></joint>
</robot>
"""


def _declared(urdf_text: str) -> dict[str, tuple[str, np.ndarray]]:
    """Joint name -> (URDF type, unit axis) from the URDF text (default axis x), movable joints only."""
    out = {}
    for j in ET.fromstring(urdf_text).iter("joint"):
        if j.get("type") == "fixed":
            continue
        ax = j.find("axis")
        axis = np.array([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()])
        out[j.get("name")] = (j.get("type"), axis / np.linalg.norm(axis))
    return out


def _moved(model: pin.Model, j: int, dq: float) -> pin.SE3:
    """Motion of joint j's frame relative to itself when its one coordinate moves by dq from neutral."""
    data = model.createData()
    q0 = pin.neutral(model)
    q1 = q0.copy()
    q1[model.joints[j].idx_q] += dq
    pin.forwardKinematics(model, data, q0)
    m0 = pin.SE3(data.oMi[j])
    pin.forwardKinematics(model, data, q1)
    return m0.actInv(data.oMi[j])


def _check_against_pinocchio(model: pin.Model, declared: dict[str, tuple[str, np.ndarray]]) -> None:
    kinds = joint_kinds(model)
    assert len(kinds) == model.njoints and kinds[0].kind is None  # the universe
    for j in range(1, model.njoints):
        k, (urdf_type, axis) = kinds[j], declared[model.names[j]]
        if urdf_type == "continuous":  # cos/sin coordinates: none of the kinds paintopt moves
            assert k.kind is None and k.axis is None and model.joints[j].nq == 2
            continue
        assert k.kind == {"revolute": "R", "prismatic": "P"}[urdf_type]
        np.testing.assert_allclose(k.axis, axis, atol=1e-12)
        assert k.aligned == bool(np.isclose(np.abs(axis).max(), 1.0))
        # what the joint does: a revolute turns 0.3 rad about its axis, a prismatic slides 0.3 m along it
        m = _moved(model, j, 0.3)
        if k.kind == "R":
            np.testing.assert_allclose(pin.log3(m.rotation), 0.3 * k.axis, atol=1e-12)
            np.testing.assert_allclose(m.translation, 0.0, atol=1e-12)
        else:
            np.testing.assert_allclose(m.rotation, np.eye(3), atol=1e-12)
            np.testing.assert_allclose(m.translation, 0.3 * k.axis, atol=1e-12)


def test_ur5_joints_are_aligned_revolutes():
    if not UR5_URDF.is_file():
        pytest.skip(f"{UR5_URDF} not present")
    text = UR5_URDF.read_text()
    model = pin.buildModelFromUrdf(str(UR5_URDF))
    _check_against_pinocchio(model, _declared(text))
    assert revolute_mask(model).tolist() == [True] * 6
    assert all(k.aligned for k in joint_kinds(model)[1:])


def test_small_urdf_with_every_joint_type(tmp_path):
    path = tmp_path / "small.urdf"
    path.write_text(SMALL)
    model = pin.buildModelFromUrdf(str(path))
    declared = _declared(SMALL)
    assert set(declared) == set(model.names[1:])
    _check_against_pinocchio(model, declared)
    kinds = {model.names[j]: joint_kind(model.joints[j]) for j in range(1, model.njoints)}
    assert {n: (k.kind, k.aligned) for n, k in kinds.items()} == {
        "r_z": ("R", True), "r_tilted": ("R", False), "p_x": ("P", True), "p_tilted": ("P", False),
        "spin": (None, False)}
    # the mask marks each revolute's q index; the continuous joint's two coordinates are not periodic ones
    mask = revolute_mask(model)
    assert model.nq == 6 and mask.tolist() == [True, True, False, False, False, False]


def test_the_users_of_the_kinds_agree(tmp_path):
    """The CasADi chain refuses the continuous joint; the batched FK falls back on the unaligned ones."""
    path = tmp_path / "small.urdf"
    path.write_text(SMALL)
    model = pin.buildModelFromUrdf(str(path))
    with pytest.raises(RobotModelError, match="'spin' has type JointModelRUBY"):
        CasadiKinematics(model)
    assert not BatchKinematics(model).vectorised
    if UR5_URDF.is_file():
        assert BatchKinematics(pin.buildModelFromUrdf(str(UR5_URDF))).vectorised

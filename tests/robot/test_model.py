"""Robot model: FK against an independent DH product, Jacobians, base pose, limits, errors."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from paintopt.exceptions import RobotModelError
from paintopt.problem import PACKAGE_ROOT, Pose, RobotSpec
from paintopt.robot.model import Robot, load_robot

URDF = PACKAGE_ROOT / "robots" / "ur5" / "ur5_spray.urdf"
LIMITS = PACKAGE_ROOT / "robots" / "ur5" / "limits.yaml"

# UR5 (CB3) DH table, written out again here so the test does not share code with the model
D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
AL = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
TCP_OFFSET = 0.14  # flange -> nozzle tip along flange +z [m], robots/ur5/README.md


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _tr(x, y, z):
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def dh_product(q):
    t = np.eye(4)
    for i in range(6):
        t = t @ _rz(q[i]) @ _tr(0, 0, D[i]) @ _tr(A[i], 0, 0) @ _rx(AL[i])
    return t


@pytest.fixture(scope="module")
def arm() -> Robot:
    return Robot.from_urdf(URDF, limits_yaml=LIMITS)


def test_fk_matches_dh_product_on_random_configurations(arm):
    rng = np.random.default_rng(1)
    qs = rng.uniform(arm.lower, arm.upper, size=(1000, 6))
    err = max(np.abs(arm.fk(q, "tool0") - dh_product(q)).max() for q in qs)
    assert err < 1e-9


def test_tcp_is_nozzle_tip_along_flange_z(arm):
    rng = np.random.default_rng(2)
    for q in rng.uniform(arm.lower, arm.upper, size=(20, 6)):
        expected = dh_product(q) @ _tr(0, 0, TCP_OFFSET)
        np.testing.assert_allclose(arm.fk(q), expected, atol=1e-9)
    np.testing.assert_allclose(arm.fk(q, "nozzle"), arm.fk(q, "tcp"), atol=1e-12)


def test_jacobian_matches_finite_differences(arm):
    rng = np.random.default_rng(3)
    h = 1e-6
    for frame in ("tcp", "wrist_2_link", "forearm_link"):
        for q in rng.uniform(-3, 3, size=(5, 6)):
            jac = arm.jacobian(q, frame)
            t0 = arm.fk(q, frame)
            num = np.zeros((6, 6))
            for k in range(6):
                dq = np.zeros(6)
                dq[k] = h
                tp, tm = arm.fk(q + dq, frame), arm.fk(q - dq, frame)
                num[:3, k] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
                # angular velocity from dR R^T (skew part)
                w = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T
                num[3:, k] = (w[2, 1], w[0, 2], w[1, 0])
            np.testing.assert_allclose(jac, num, atol=1e-6)


def test_base_pose_is_baked_in(arm):
    base = Pose(xyz=(0.2, -0.1, 0.3), rpy=(5.0, -10.0, 120.0)).matrix()
    moved = Robot.from_urdf(URDF, base_pose=base, limits_yaml=LIMITS)
    rng = np.random.default_rng(4)
    for q in rng.uniform(arm.lower, arm.upper, size=(20, 6)):
        for frame in ("tcp", "tool0", "shoulder_link", "base"):
            np.testing.assert_allclose(moved.fk(q, frame), base @ arm.fk(q, frame), atol=1e-12)
            np.testing.assert_allclose(moved.fk_base(q, frame), arm.fk(q, frame), atol=1e-12)
        np.testing.assert_allclose(moved.jacobian(q)[:3], base[:3, :3] @ arm.jacobian(q)[:3], atol=1e-12)
    # geometry too, including the base housing attached to the universe
    q = rng.uniform(-1, 1, 6)
    placements = []
    for r in (arm, moved):
        data, gdata = r.create_data(), pin.GeometryData(r.collision_model)
        pin.forwardKinematics(r.model, data, q)
        pin.updateGeometryPlacements(r.model, data, r.collision_model, gdata)
        placements.append([m.homogeneous for m in gdata.oMg])
    assert len(placements[0]) >= 10
    for m0, m1 in zip(*placements, strict=True):
        np.testing.assert_allclose(m1, base @ m0, atol=1e-12)


def test_data_separation(arm):
    d1, d2 = arm.create_data(), arm.create_data()
    q1, q2 = np.zeros(6), np.full(6, 0.5)
    t1 = arm.fk(q1, data=d1)
    arm.fk(q2, data=d2)
    np.testing.assert_allclose(d1.oMf[arm.frame_id("tcp")].homogeneous, t1)


def test_limits_from_urdf_and_yaml(arm, tmp_path):
    np.testing.assert_allclose(arm.upper, [2 * math.pi] * 2 + [math.pi] + [2 * math.pi] * 3)
    np.testing.assert_allclose(arm.lower, -arm.upper)
    np.testing.assert_allclose(arm.velocity_limit, [math.pi] * 6, rtol=1e-8)
    np.testing.assert_allclose(arm.acceleration_limit, [3.0] * 6)
    bare = Robot.from_urdf(URDF)
    assert np.all(np.isinf(bare.acceleration_limit))
    np.testing.assert_allclose(bare.velocity_limit, [math.pi] * 6, rtol=1e-8)
    # a YAML may narrow the position limits
    text = LIMITS.read_text().replace(
        "elbow_joint:         {velocity: 3.14159265,", "elbow_joint: {lower: -1.0, upper: 2.0, velocity: 1.5,"
    )
    p = tmp_path / "lim.yaml"
    p.write_text(text)
    r = Robot.from_urdf(URDF, limits_yaml=p)
    assert (r.lower[2], r.upper[2], r.velocity_limit[2]) == (-1.0, 2.0, 1.5)


def test_load_robot_from_spec():
    spec = RobotSpec()
    r = load_robot(spec)
    np.testing.assert_allclose(r.q_home, np.radians(spec.q_home))
    np.testing.assert_allclose(r.fk(r.q_home, "base"), spec.base_pose.matrix(), atol=1e-12)
    # the nominal pose: tool pointing down over the part area, elbow above the shoulder
    t = r.fk(r.q_home)
    assert t[2, 2] < -0.999
    assert 0.4 < t[0, 3] < 0.6 and abs(t[1, 3]) < 0.05
    assert r.fk(r.q_home, "forearm_link")[2, 3] > r.fk(r.q_home, "upper_arm_link")[2, 3] + 0.3


def test_missing_urdf(tmp_path):
    with pytest.raises(RobotModelError, match="URDF not found: .*nope.urdf"):
        Robot.from_urdf(tmp_path / "nope.urdf")


def test_invalid_urdf(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(RobotModelError, match="bad.urdf: invalid URDF"):
        Robot.from_urdf(p)


def test_unknown_frame(arm):
    with pytest.raises(RobotModelError, match="unknown frame 'gripper'.*frames: base, shoulder_link"):
        arm.fk(np.zeros(6), "gripper")
    with pytest.raises(RobotModelError, match="unknown frame 'tip'"):
        Robot.from_urdf(URDF, tcp_frame="tip")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("joints: [1, 2]", "must hold a mapping 'joints:"),
        ("joints: {shoulder_pan_joint: {velocity: 1, acceleration: 1}", "invalid YAML"),
        ("joints: {hand_joint: {velocity: 1, acceleration: 1}}", "joints.hand_joint: unknown joint"),
        ("joints: {shoulder_pan_joint: {velocity: 1, acceleration: 1}}", "joints.shoulder_lift_joint: missing"),
    ],
)
def test_malformed_limits_yaml(tmp_path, text, message):
    p = tmp_path / "limits.yaml"
    p.write_text(text)
    with pytest.raises(RobotModelError, match=message.replace("[", r"\[").replace("{", r"\{")):
        Robot.from_urdf(URDF, limits_yaml=p)


def _limits_with(entry: str) -> str:
    lines = LIMITS.read_text().splitlines()
    return "\n".join(("  wrist_3_joint: " + entry) if ln.strip().startswith("wrist_3_joint") else ln for ln in lines)


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ("{velocity: 3.1}", "joints.wrist_3_joint.acceleration: required key is missing"),
        ("{velocity: -1, acceleration: 3}", "joints.wrist_3_joint.velocity: must be > 0, got -1"),
        ("{velocity: fast, acceleration: 3}", "joints.wrist_3_joint.velocity: must be a finite number, got 'fast'"),
        ("{velocity: 1, acceleration: 3, jerk: 9}", "joints.wrist_3_joint.jerk: unknown key"),
        ("{velocity: 1, acceleration: 3, lower: 1, upper: 0}", "joints.wrist_3_joint: lower must be below upper"),
    ],
)
def test_bad_limit_values(tmp_path, entry, message):
    p = tmp_path / "limits.yaml"
    p.write_text(_limits_with(entry))
    with pytest.raises(RobotModelError, match=message):
        Robot.from_urdf(URDF, limits_yaml=p)


def test_missing_limits_file(tmp_path):
    with pytest.raises(RobotModelError, match="limits file not found"):
        Robot.from_urdf(URDF, limits_yaml=tmp_path / "none.yaml")


def test_bad_q_shape(arm):
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        arm.fk(np.zeros(5))


def test_collision_model_has_primitives_for_every_link(arm):
    links = {arm.model.frames[g.parentFrame].name for g in arm.collision_model.geometryObjects}
    assert {"base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
            "wrist_3_link", "spray_gun", "nozzle"} <= links
    nozzle = [g for g in arm.collision_model.geometryObjects if arm.model.frames[g.parentFrame].name == "nozzle"]
    assert len(nozzle) == 1
    assert len(arm.visual_model.geometryObjects) == len(arm.collision_model.geometryObjects)


def test_q_home_length_follows_the_model_not_a_fixed_six(tmp_path):
    """A problem's q_home is checked against the arm's joint count once the URDF is read."""
    from paintopt.exceptions import RobotModelError
    from paintopt.problem import parse_problem
    from paintopt.robot.model import load_robot

    p = parse_problem({"name": "t", "scene": {"part": {"kind": "box"}}, "robot": {"q_home": [0.0] * 5}})
    with pytest.raises(
        RobotModelError, match=r"robot.q_home: must have 6 values \(one per joint of .*ur5_spray.urdf\), got 5"
    ):
        load_robot(p.robot)

"""PinvIK: the pseudo-inverse Newton-Raphson reference solver."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from paintopt.collision.world import CollisionWorld
from paintopt.ik.base import make_solver
from paintopt.ik.pinv import PinvIK
from paintopt.problem import PACKAGE_ROOT, IKSettings, RobotSpec, load_problem
from paintopt.robot.model import Robot
from paintopt.types import STATUS_COLLISION, STATUS_OK, ToolPath


def _numeric_fk(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Independent of the solver's own bookkeeping: plain Pinocchio FK of the tcp."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return pin.updateFramePlacement(robot.model, data, robot.model.getFrameId(robot.tcp_frame)).homogeneous


def _axis_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a[:3, 2] @ b[:3, 2], -1, 1))))


def _targets(robot: Robot, n: int, seed: int, spread: float) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.clip(robot.q_home + rng.normal(0.0, spread, robot.nq), robot.lower, robot.upper)
        out.append((q, _numeric_fk(robot, q)))
    return out


def test_registered_as_pinv(ur5) -> None:
    assert isinstance(make_solver("pinv", ur5, IKSettings()), PinvIK)


def test_position_only_reference_settings(ur5) -> None:
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=False, position_tolerance=0.01, max_iterations=100))
    for _, target in _targets(ur5, 10, seed=1, spread=0.4):
        r = ik.solve_pose(target, ur5.q_home)
        assert r.success, r.message
        assert np.linalg.norm(_numeric_fk(ur5, r.q)[:3, 3] - target[:3, 3]) <= 0.01
        assert r.iterations <= 100


@pytest.mark.parametrize("axis_only", [False, True])
def test_pose_converges_to_1e_5(ur5, axis_only: bool) -> None:
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-5, axis_tolerance_deg=0.01))
    for _, target in _targets(ur5, 8, seed=2, spread=0.3):
        r = ik.solve_pose(target, ur5.q_home, axis_only=axis_only)
        assert r.success, r.message
        got = _numeric_fk(ur5, r.q)
        assert np.linalg.norm(got[:3, 3] - target[:3, 3]) <= 1e-5
        assert _axis_deg(got, target) <= 0.01
        if not axis_only:
            rel = target[:3, :3].T @ got[:3, :3]
            assert np.degrees(np.linalg.norm(pin.log3(rel))) <= 0.01


def test_axis_only_leaves_roll_free(ur5) -> None:
    """A target turned about its own spray axis: the 5-D task does not chase the roll."""
    q0 = ur5.q_home
    target = _numeric_fk(ur5, q0).copy()
    target[:3, 3] += (0.03, -0.02, 0.01)
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-5))
    r5 = ik.solve_pose(target @ _rot_z(1.0), q0, axis_only=True)
    r6 = ik.solve_pose(target @ _rot_z(1.0), q0, axis_only=False)
    assert r5.success and r6.success
    # 6-D turns wrist 3 by ~1 rad to match the roll; 5-D barely moves it
    assert abs(r6.q[5] - q0[5]) > 0.8 and abs(r5.q[5] - q0[5]) < 0.2


def _rot_z(a: float) -> np.ndarray:
    t = np.eye(4)
    t[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return t


def test_clamping_keeps_the_limits(tmp_path: Path) -> None:
    """Elbow limited to [-1, 1] rad; the target's own solution has the elbow at 2 rad."""
    text = (PACKAGE_ROOT / "robots/ur5/limits.yaml").read_text()
    text = text.replace("elbow_joint:         {velocity: 3.14159265, acceleration: 3.0}",
                        "elbow_joint:         {velocity: 3.14159265, acceleration: 3.0, lower: -1.0, upper: 1.0}")
    assert "lower: -1.0" in text
    limits = tmp_path / "limits.yaml"
    limits.write_text(text)
    spec = RobotSpec()
    robot = Robot.from_urdf(spec.urdf, base_pose=spec.base_pose.matrix(), limits_yaml=limits,
                            q_home=np.array([0.0, -1.2, 0.9, -1.3, -1.57, 0.0]))
    q_true = np.array([0.0, -2.2, 2.0, -1.4, -1.57, 0.0])
    target = _numeric_fk(robot, q_true)
    ik = PinvIK(robot, settings=IKSettings(pinv_orientation=False, position_tolerance=1e-5))
    r = ik.solve_pose(target, robot.q_home)
    assert np.all(r.q >= robot.lower) and np.all(r.q <= robot.upper)
    assert r.q[2] <= 1.0 + 1e-12
    # and the same solver without the narrowed limit goes past 1 rad
    wide = PinvIK(Robot.from_urdf(spec.urdf, base_pose=spec.base_pose.matrix(), q_home=robot.q_home),
                  settings=IKSettings(pinv_orientation=False, position_tolerance=1e-5))
    assert wide.solve_pose(target, robot.q_home).q[2] > 1.0


def test_collisions_are_reported_not_avoided(ur5) -> None:
    problem = load_problem(PACKAGE_ROOT / "problems" / "default.yaml")
    world = CollisionWorld.from_problem(ur5, problem)
    # reachable, but with the forearm and wrist under the ground past the table edge
    q_bad = np.array([np.pi - 0.25, 0.55, 1.0, 0.3, 0.2, 0.1])
    assert world.colliding(q_bad)
    target = _numeric_fk(ur5, q_bad)
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-5, allow_skip=True),
                world=world)
    r = ik.solve_pose(target, q_bad + 0.05, axis_only=False)
    assert r.success  # reached: the solver does not avoid collisions ...
    assert "collisions (not avoided)" in r.message  # ... it reports them
    assert ik.check(r.q, target, axis_only=False).status == STATUS_COLLISION


def test_solve_tool_path_warm_started(ur5) -> None:
    """The shared path loop with PinvIK: a short straight line, every waypoint ok."""
    start = _numeric_fk(ur5, ur5.q_home)
    poses = np.stack([start] * 6)
    poses[:, 0, 3] += np.linspace(0.0, 0.05, 6)
    tp = ToolPath(poses=poses, stroke=np.zeros(6, int), spray=np.ones(6, bool),
                  arc_length=np.linspace(0.0, 0.05, 6), surface_point=np.full((6, 3), np.nan),
                  surface_normal=np.full((6, 3), np.nan), standoff=0.15)
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-5, n_starts=2))
    jp = ik.solve(tp)
    assert list(jp.status) == [STATUS_OK] * 6 and jp.solver == "pinv"
    for q, t in zip(jp.q, poses, strict=True):
        assert np.linalg.norm(_numeric_fk(ur5, q)[:3, 3] - t[:3, 3]) <= 1e-5
    assert np.max(np.abs(np.diff(jp.q, axis=0))) < 0.1  # warm start: no jumps between waypoints

"""The closed-form reach against the numeric Pinocchio model: every solution it returns and every
configuration it accepts reaches the pose by Pinocchio FK, within the limits and margins, elbow up
by the planner's own test, on the branch it says."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from paintopt.ik.base import elbow_up
from paintopt.ik.branches import configuration_branch
from paintopt.place.reach import (
    N_BRANCHES,
    ReachSettings,
    branch_of,
    check_solutions,
    reach,
    reach_model,
    solve_all,
    spray_poses,
)
from paintopt.problem import Pose, RobotSpec
from paintopt.robot.model import load_robot

TABLE = 0.3


@pytest.fixture(scope="module")
def model(ur5):
    return reach_model(ur5, table_z=TABLE)


def _random_targets(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    q[:, 2] = rng.uniform(-math.pi, math.pi, size=n)
    return robot.fk_batch(q)


def test_every_solution_reaches_the_pose_by_pinocchio(ur5, model):
    targets = _random_targets(ur5, 200)
    sols = solve_all(model, targets)
    n_checked = 0
    for t, qs in zip(targets, sols, strict=True):
        for q in qs[np.all(np.isfinite(qs), axis=1)]:
            err = np.abs(ur5.fk(q) - t).max()
            assert err < 1e-6, err
            n_checked += 1
    assert n_checked >= 200 * 4  # a random pose reached by its own q has (almost always) 8 solutions


def test_accepted_configurations_keep_the_margins(ur5, model):
    settings = ReachSettings(limit_margin=math.radians(5), singularity_margin=math.radians(5), clearance=0.05)
    targets = _random_targets(ur5, 300, seed=1)
    r = check_solutions(model, solve_all(model, targets), settings)
    data = ur5.create_data()
    accepted = 0
    for i, t in enumerate(targets):
        for b in range(N_BRANCHES):
            if not r.ok[i, b]:
                assert np.all(np.isnan(r.q[i, b]))
                continue
            q = r.q[i, b]
            accepted += 1
            assert np.abs(ur5.fk(q, data=data) - t).max() < 1e-6
            assert np.all(q >= ur5.lower + settings.limit_margin - 1e-12)
            assert np.all(q <= ur5.upper - settings.limit_margin + 1e-12)
            assert abs(math.sin(q[4])) >= math.sin(settings.singularity_margin) - 1e-12
            assert elbow_up(ur5, q, data=data)
            shoulder, _, wrist = configuration_branch(ur5, q, data=data)
            assert b == 2 * (shoulder < 0) + (wrist < 0)
            pin.forwardKinematics(ur5.model, data, q)
            heights = [data.oMi[j].translation[2] for j in (3, 4, 5, 6)] + [ur5.fk(q, data=data)[2, 3]]
            assert min(heights) >= TABLE + settings.clearance - 1e-9
            assert r.slack[i, b] == pytest.approx(np.min(np.minimum(q - ur5.lower, ur5.upper - q)))
    assert accepted > 50


def test_a_rejected_pose_has_no_margin_solution(ur5, model):
    # the tcp 0.1 m under the table top, tool down: solvable, but the arm would be in the table
    pose = Pose(xyz=(0.45, 0.0, TABLE - 0.1), rpy=(180.0, 0.0, 0.0)).matrix()
    r = check_solutions(model, solve_all(model, pose[None]), ReachSettings())
    assert r.any_solution[0] and not r.ok[0].any()
    # far beyond the arm's reach: no solution at all
    far = Pose(xyz=(1.6, 0.0, 0.5), rpy=(180.0, 0.0, 0.0)).matrix()
    assert not np.isfinite(solve_all(model, far[None])).any()


def test_spray_poses_face_the_surface_at_the_standoff():
    p = np.array([[0.4, 0.1, 0.35], [0.5, -0.1, 0.4]])
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]])
    poses = spray_poses(p, n, 0.15, rolls=3)
    for k in range(3):
        assert np.allclose(poses[:, k, :3, 2], -n)
        assert np.allclose(poses[:, k, :3, 3], p + 0.15 * n)
        for m in poses[:, k]:
            assert np.allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-12)
            assert np.linalg.det(m[:3, :3]) == pytest.approx(1.0)


def test_the_base_pose_and_tcp_offset_are_accounted_for(ur5):
    # a base moved and turned: the same spray spot reached by Pinocchio from the moved base
    spec = RobotSpec(base_pose=Pose(xyz=(0.2, -0.3, 0.3), rpy=(0.0, 0.0, 120.0)))
    robot = load_robot(spec)
    m = reach_model(robot, table_z=TABLE)
    assert m.roll_free  # the gun lies on the flange axis
    assert np.allclose(m.tcp[:3, 3], [0.0, 0.0, 0.14])
    pts = np.array([[0.55, 0.0, 0.33], [0.45, 0.2, 0.35], [0.3, -0.5, 0.32]])
    nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    r = reach(m, pts, nrm, ReachSettings())
    targets = spray_poses(pts, nrm, 0.15)[:, 0]
    assert r.ok.any()
    for i, b in zip(*np.nonzero(r.ok), strict=True):
        achieved = robot.fk(r.q[i, b])
        assert np.abs(achieved[:3, 3] - targets[i, :3, 3]).max() < 1e-6
        assert np.allclose(achieved[:3, 2], targets[i, :3, 2], atol=1e-6)


def test_home_branch_is_the_planners_start(ur5):
    shoulder, _, wrist = configuration_branch(ur5, ur5.q_home)
    assert branch_of(ur5.q_home) == 2 * (shoulder < 0) + (wrist < 0)


def test_another_arm_is_refused(tmp_path, ur5):
    from paintopt.exceptions import PaintoptError
    from paintopt.resources import robot_file

    text = robot_file("ur5/ur5_spray.urdf").read_text()
    changed = text.replace('<origin xyz="-0.425 0 0" rpy="0 0 0"/>', '<origin xyz="-0.5 0 0" rpy="0 0 0"/>')
    assert changed != text
    urdf = tmp_path / "longer.urdf"
    urdf.write_text(changed)
    robot = load_robot(RobotSpec(urdf=urdf))
    with pytest.raises(PaintoptError, match="differs at tool0"):
        reach_model(robot)


def test_accepted_configurations_keep_the_arm_out_of_the_part_box(ur5, model):
    # a tall box in front of the arm; tool-down poses over and around it
    box = (np.array([0.25, -0.1, TABLE]), np.array([0.45, 0.1, TABLE + 0.3]))
    settings = ReachSettings()
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(0.1, 0.7, 300), rng.uniform(-0.4, 0.4, 300), np.full(300, TABLE + 0.3)])
    r = reach(model, pts, np.tile([0.0, 0.0, 1.0], (300, 1)), settings, obstacle=box)
    free = reach(model, pts, np.tile([0.0, 0.0, 1.0], (300, 1)), settings)
    assert r.ok.sum() < free.ok.sum()  # the box costs something
    data = ur5.create_data()
    lo, hi = box[0] - settings.link_radius, box[1] + settings.link_radius
    for i, b in zip(*np.nonzero(r.ok), strict=True):
        pin.forwardKinematics(ur5.model, data, r.q[i, b])
        s_, e_, w_ = (np.asarray(data.oMi[j].translation) for j in (2, 3, 4))
        links = [s_ + t * (e_ - s_) for t in (0.25, 0.5, 0.75)] + [e_ + t * (w_ - e_) for t in (0.25, 0.5, 0.75)]
        links += [np.asarray(data.oMi[j].translation) for j in (3, 4, 5, 6)]
        for p in links:
            assert not np.all((p > lo) & (p < hi)), (i, b, p)

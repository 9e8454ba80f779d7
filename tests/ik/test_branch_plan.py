"""ik.branches: CasADi IK with the closed-form branches (single pose, path plan) against
independent checks: Pinocchio FK, python-fcl distances, ik.branches' flip counts, brute force."""

from __future__ import annotations

import fcl
import numpy as np
import pinocchio as pin
import pytest

from paintopt.collision.geometry import box_obstacle
from paintopt.collision.world import CollisionWorld
from paintopt.ik.base import FLIP_STEP, pose_errors
from paintopt.ik.branches import count_flips
from paintopt.ik.casadi_solver import CasadiIK
from paintopt.problem import PACKAGE_ROOT, CollisionSettings, IKSettings
from paintopt.robot.model import Robot
from paintopt.types import STATUS_OK, ToolPath

pytest.importorskip("ur_analytic_ik")

AUTO = IKSettings(collision={"enabled": False}, branches="auto")
OFF = IKSettings(collision={"enabled": False}, branches="off")
TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


def _solver(robot, settings=AUTO, world=None) -> CasadiIK:
    return CasadiIK(robot, settings=settings, world=world, compile_if_missing=False)


def _pose(p, rot=TOOL_DOWN) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = p
    return t


def _path(poses: np.ndarray, stroke: np.ndarray) -> ToolPath:
    m = len(poses)
    return ToolPath(poses=poses, stroke=stroke, spray=stroke >= 0, arc_length=np.zeros(m),
                    surface_point=np.full((m, 3), np.nan), surface_normal=np.full((m, 3), np.nan), standoff=0.15)


def test_off_is_numeric_only_and_auto_finds_the_closed_form(ur5):
    assert _solver(ur5, OFF).closed_form is None
    assert _solver(ur5, AUTO).closed_form is not None
    nearest = _solver(ur5, IKSettings(collision={"enabled": False}, branches="nearest"))
    assert nearest.closed_form is not None
    path = _path(np.array([_pose([0.45, y, 0.5]) for y in (0.0, 0.02, 0.04)]), np.zeros(3, dtype=int))
    jp = nearest.solve(path, ur5.q_home)
    assert (jp.status == STATUS_OK).all() and nearest.ladder is None  # pose by pose, no plan


def test_another_arm_stays_numeric(tmp_path, ur5):
    text = (PACKAGE_ROOT / "robots" / "ur5" / "ur5_spray.urdf").read_text(encoding="utf-8")
    path = tmp_path / "arm.urdf"
    path.write_text(text.replace('<origin xyz="-0.425 0 0" rpy="0 0 0"/>', '<origin xyz="-0.44 0 0" rpy="0 0 0"/>'),
                    encoding="utf-8")
    robot = Robot.from_urdf(path, limits_yaml=PACKAGE_ROOT / "robots" / "ur5" / "limits.yaml",
                            base_pose=np.asarray(ur5.base_pose), q_home=np.asarray(ur5.q_home))
    ik = _solver(robot)
    assert ik.closed_form is None
    target = _pose([0.45, 0.1, 0.5])
    r = ik.solve_pose(target, robot.q_home)
    assert r.success and r.method == "gn"
    jp = ik.solve(_path(np.array([target, _pose([0.45, 0.12, 0.5])]), np.array([0, 0])))
    assert (jp.status == STATUS_OK).all()


def test_single_pose_is_the_nearest_solution_and_reaches_it(ur5):
    """Random reachable poses from one seed: every one solved at 1e-5 m / 1e-4 rad (Pinocchio
    FK), and the answer is the solution of least joint travel from the seed."""
    ik = _solver(ur5)
    cf = ik.closed_form
    rng = np.random.default_rng(11)
    seed = np.asarray(ur5.q_home)
    for _ in range(200):
        target = ur5.fk(rng.uniform(ur5.lower, ur5.upper))
        r = ik.solve_pose(target, seed, axis_only=False)
        pos, _, rot = pose_errors(ur5.fk(r.q), target)
        assert r.success and r.method == "closed-form"
        assert pos <= 1e-5 and np.radians(rot) <= 1e-4
        assert ur5.within_limits(r.q)
        sols = cf.solve(target, seed)
        assert np.sum(np.abs(r.q - seed)) == pytest.approx(np.min(np.sum(np.abs(sols.q - seed), axis=1)), abs=1e-9)


def test_single_pose_avoids_an_obstacle_on_the_nearest_branch(ur5):
    """A box at the elbow of the nearest solution: the answer keeps the margin (python-fcl
    distance computed here), on target."""
    target = _pose([0.45, 0.15, 0.45])
    free = _solver(ur5).solve_pose(target, ur5.q_home)
    assert free.success
    data = ur5.create_data()
    pin.forwardKinematics(ur5.model, data, free.q)
    size = np.array([0.1, 0.1, 0.1])
    box = np.eye(4)
    box[:3, 3] = data.oMi[3].translation + [0.0, 0.0, 0.075 + 0.05 - 0.015]
    margin = 0.01
    cs = CollisionSettings(margin=margin, self_collision=False)
    world = CollisionWorld(ur5, [box_obstacle("box", "other", size=size, pose=box)], settings=cs, standoff=0.15)
    ik = _solver(ur5, IKSettings(collision=cs, branches="auto"), world)
    r = ik.solve_pose(target, ur5.q_home)
    assert r.success, r.message
    pos, axis, _ = pose_errors(ur5.fk(r.q), target)
    assert pos <= 1e-5 and axis <= 0.5

    # distance of every robot collision element to the box, by python-fcl directly
    geom = ur5.collision_model
    gdata = pin.GeometryData(geom)
    pin.forwardKinematics(ur5.model, data, r.q)
    pin.updateGeometryPlacements(ur5.model, data, geom, gdata)
    box_obj = fcl.CollisionObject(fcl.Box(*size), fcl.Transform(box[:3, :3], box[:3, 3]))
    dmin = np.inf
    for k, g in enumerate(geom.geometryObjects):
        m = gdata.oMg[k]
        obj = fcl.CollisionObject(g.geometry, fcl.Transform(m.rotation, m.translation)) if isinstance(
            g.geometry, fcl.CollisionGeometry) else None
        if obj is None:
            continue
        dmin = min(dmin, fcl.distance(obj, box_obj, fcl.DistanceRequest(), fcl.DistanceResult()))
    assert dmin >= margin - 1e-4


def test_path_plan_has_no_flips_in_strokes_and_least_travel(ur5):
    """Two strokes over a panel and a link between them: with the plan every waypoint is ok, no
    flip inside a stroke (ik.branches' geometric count), the joint travel no more than the
    numeric warm start's, and each configuration reaches its pose (Pinocchio FK)."""
    poses, stroke = [], []
    for s, x in enumerate((0.40, 0.46, 0.52)):
        ys = np.linspace(-0.15, 0.15, 12) * (1 if s % 2 == 0 else -1)
        for y in ys:
            poses.append(_pose([x, y, 0.5]))
            stroke.append(s)
        if s < 2:
            poses.append(_pose([x + 0.03, ys[-1], 0.55]))
            stroke.append(-1)
    path = _path(np.array(poses), np.array(stroke))
    auto = _solver(ur5).solve(path, ur5.q_home)
    off = _solver(ur5, OFF).solve(path, ur5.q_home)
    assert (auto.status == STATUS_OK).all() and (off.status == STATUS_OK).all()
    _, _, inside, _ = count_flips(ur5, auto.q, np.ones(len(path), bool), path.stroke)
    assert inside == 0
    st = np.asarray(path.stroke)
    same = (st[1:] == st[:-1]) & (st[1:] >= 0)
    assert np.max(np.abs(np.diff(auto.q, axis=0))[same]) <= FLIP_STEP

    def travel(q):
        return float(np.sum(np.abs(np.diff(np.vstack([ur5.q_home, q]), axis=0))))

    assert travel(auto.q) <= travel(off.q) + 1e-3  # the numeric one is within tolerance, not exact
    for q, t in zip(auto.q, path.poses, strict=True):
        pos, axis, _ = pose_errors(ur5.fk(q), t)
        assert pos <= 1e-5 and axis <= 0.5


def test_branches_setting_is_validated():
    from pydantic import ValidationError

    assert IKSettings().branches in ("auto", "off")
    with pytest.raises(ValidationError):
        IKSettings(branches="sometimes")

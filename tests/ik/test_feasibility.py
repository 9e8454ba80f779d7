"""Feasibility report of a solved path."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.exceptions import NoSolutionFound
from paintopt.ik.feasibility import check_feasibility
from paintopt.ik.pinv import PinvIK
from paintopt.problem import IKSettings
from paintopt.types import STATUS_LIMIT, STATUS_OK, STATUS_UNREACHED, JointPath, ToolPath


def _tool_path(n: int, spray: np.ndarray) -> ToolPath:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.linspace(0.0, 0.1 * (n - 1), n)
    pts = poses[:, :3, 3] - (0, 0, 0.15)
    return ToolPath(poses=poses, stroke=np.where(spray, 0, -1), spray=spray, arc_length=poses[:, 0, 3].copy(),
                    surface_point=np.where(spray[:, None], pts, np.nan), surface_normal=np.full((n, 3), np.nan),
                    standoff=0.15)


def _joint_path(status: list[str], reasons: list[str]) -> JointPath:
    n = len(status)
    return JointPath(q=np.zeros((n, 6)), status=np.array(status), position_error=np.zeros(n),
                     axis_error_deg=np.zeros(n), solve_time=np.zeros(n), iterations=np.zeros(n, int),
                     min_clearance=np.full(n, np.nan), solver="test", reasons=tuple(reasons))


def test_lists_problems_with_reasons_and_measures_loss() -> None:
    spray = np.array([False, True, True, True, True, False])
    status = [STATUS_OK, STATUS_OK, STATUS_UNREACHED, STATUS_OK, STATUS_OK, STATUS_LIMIT]
    reasons = ["", "", "not reached: position error 12.000 mm", "", "", "outside joint limits: joint 3"]
    rep = check_feasibility(_tool_path(6, spray), _joint_path(status, reasons), allow_skip=True)
    assert [(p.index, p.status, p.spray) for p in rep.problems] == [
        (2, STATUS_UNREACHED, True),
        (5, STATUS_LIMIT, False),
    ]
    assert rep.problems[0].reason.startswith("not reached")
    assert not rep.feasible and len(rep.spray_problems) == 1
    # segments 1->2 and 2->3 spray and touch waypoint 2: 2 x 0.1 m; 4->5 does not spray
    assert rep.skipped_spray_length == pytest.approx(0.2)
    np.testing.assert_allclose(rep.skipped_surface_points, [[0.2, 0.0, -0.15]])
    d = rep.to_dict()
    assert d["by_status"] == {STATUS_UNREACHED: 1, STATUS_LIMIT: 1} and d["n_spray_problems"] == 1


def test_raises_when_skipping_not_allowed() -> None:
    spray = np.array([True, True, True])
    status = [STATUS_OK, STATUS_UNREACHED, STATUS_OK]
    with pytest.raises(NoSolutionFound) as exc:
        check_feasibility(_tool_path(3, spray), _joint_path(status, ["", "not reached: x", ""]), allow_skip=False)
    assert exc.value.waypoints == [1] and exc.value.reasons == ["not reached: x"]
    assert exc.value.result.skipped_spray_length == pytest.approx(0.2)
    assert "allow_skip" in str(exc.value)


def test_spray_off_problems_do_not_raise() -> None:
    spray = np.array([False, True, True])
    status = [STATUS_UNREACHED, STATUS_OK, STATUS_OK]
    rep = check_feasibility(_tool_path(3, spray), _joint_path(status, ["far", "", ""]), allow_skip=False)
    assert len(rep.problems) == 1 and rep.skipped_spray_length == pytest.approx(0.1)  # segment 0->1


def test_all_ok_is_feasible() -> None:
    spray = np.ones(4, bool)
    rep = check_feasibility(_tool_path(4, spray), _joint_path([STATUS_OK] * 4, [""] * 4), allow_skip=False)
    assert rep.feasible and rep.skipped_spray_length == 0.0 and rep.skipped_surface_points.shape == (0, 3)


def test_unreachable_waypoint_from_a_real_solve(ur5) -> None:
    """An end-to-end case: a waypoint 2 m away from the base is unreached, with its reason."""
    start = ur5.fk(ur5.q_home)
    poses = np.stack([start, start, start])
    poses[1, 0, 3] += 2.0
    poses[2, 0, 3] += 0.01
    tp = ToolPath(poses=poses, stroke=np.zeros(3, int), spray=np.ones(3, bool), arc_length=np.array([0.0, 2.0, 4.0]),
                  surface_point=poses[:, :3, 3] - (0, 0, 0.15), surface_normal=np.tile([0.0, 0, 1], (3, 1)),
                  standoff=0.15)
    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-5, allow_skip=True, n_starts=1))
    jp = ik.solve(tp)
    with pytest.raises(NoSolutionFound) as exc:
        check_feasibility(tp, jp, allow_skip=False)
    assert exc.value.waypoints == [1]
    assert "not reached" in exc.value.reasons[0]
    rep = check_feasibility(tp, jp, allow_skip=True)
    assert rep.problems[0].index == 1 and rep.skipped_spray_length == pytest.approx(4.0)

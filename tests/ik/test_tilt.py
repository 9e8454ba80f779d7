"""Tool tilt about the spray spot: geometry by hand, and a waypoint just beyond the square reach."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.ik import make_solver
from paintopt.ik.tilt import TILTED, tilt_failed_waypoints, tilt_key, tilted_pose
from paintopt.problem import IKSettings
from paintopt.types import STATUS_OK, STATUS_SKIPPED, JointPath, ToolPath


def _down(p):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # spray axis down
    T[:3, 3] = p
    return T


@pytest.mark.parametrize("deg", [5.0, 15.0, 20.0])
@pytest.mark.parametrize("az", [0.0, 1.0, 3.5])
def test_tilted_pose_keeps_the_spot_and_the_standoff(deg, az):
    T = _down([0.4, 0.1, 0.5])
    h = 0.15
    R = tilted_pose(T, h, deg, az)
    spot = T[:3, 3] + h * T[:3, 2]
    np.testing.assert_allclose(R[:3, 3] + h * R[:3, 2], spot, atol=1e-12)
    angle = np.degrees(np.arccos(np.clip(R[:3, 2] @ T[:3, 2], -1, 1)))
    assert angle == pytest.approx(deg, abs=1e-9)
    np.testing.assert_allclose(R[:3, :3] @ R[:3, :3].T, np.eye(3), atol=1e-12)
    # the tilt axis lies in the tool's x-y plane at the given azimuth: it is left unmoved
    a = T[:3, :3] @ np.array([np.cos(az), np.sin(az), 0.0])
    np.testing.assert_allclose(R[:3, :3] @ (T[:3, :3].T @ a), a, atol=1e-12)


def _path(robot, poses, status, q):
    m = len(poses)
    tp = ToolPath(poses=np.asarray(poses), stroke=np.zeros(m, int), spray=np.array([False] + [True] * (m - 1)),
                  arc_length=np.zeros(m), surface_point=np.full((m, 3), np.nan),
                  surface_normal=np.full((m, 3), np.nan), standoff=0.15, lead=np.zeros(m, bool))
    jp = JointPath(q=np.asarray(q, float), status=np.array(status), position_error=np.zeros(m),
                   axis_error_deg=np.zeros(m), solve_time=np.zeros(m), iterations=np.zeros(m, int),
                   min_clearance=np.full(m, np.nan), solver="test", reasons=("",) * m)
    return tp, jp


def _just_beyond(ik, T0, q0, direction, span, extra):
    """``T0`` moved along ``direction`` to where the square pose first fails (bisection over
    ``span`` [m]), then ``extra`` [m] further."""
    lo, hi = 0.0, span
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        T = T0.copy()
        T[:3, 3] += mid * direction
        if ik.check(ik.solve_pose(T, q0).q, T).status == STATUS_OK:
            lo = mid
        else:
            hi = mid
    T1 = T0.copy()
    T1[:3, 3] += (hi + extra) * direction
    return T1


def test_a_waypoint_just_beyond_the_square_reach_is_placed_tilted(ur5):
    ik = make_solver("casadi", ur5, IKSettings(), world=None)
    base = ur5.fk(ur5.q_home, "base")[:3, 3]
    T0 = _down(base + np.array([0.45, 0.0, 0.25]))
    r0 = ik.solve_pose(T0, ur5.q_home)
    assert ik.check(r0.q, T0).status == STATUS_OK
    # push outwards until the square pose fails, then 1 cm more
    T1 = _just_beyond(ik, T0, r0.q, np.array([1.0, 0.0, 0.0]), 0.6, 0.01)
    assert ik.check(ik.solve_pose(T1, r0.q).q, T1).status != STATUS_OK
    tp, jp = _path(ur5, [T0, T1], [STATUS_OK, STATUS_SKIPPED], [r0.q, np.full(6, np.nan)])
    tp2, jp2, rep = tilt_failed_waypoints(ik, tp, jp, max_tilt_deg=15.0)
    assert rep.tried == 1 and len(rep.tilted) == 1 and jp2.status[1] == STATUS_OK
    # the new target is the tilted pose about the same spray spot, and FK of q reaches it
    h = tp.standoff
    np.testing.assert_allclose(tp2.poses[1][:3, 3] + h * tp2.poses[1][:3, 2], T1[:3, 3] + h * T1[:3, 2], atol=1e-12)
    tilt = np.degrees(np.arccos(np.clip(tp2.poses[1][:3, 2] @ T1[:3, 2], -1, 1)))
    assert tilt == pytest.approx(rep.tilted[0]["tilt_deg"]) and 0 < tilt <= 15.0 + 1e-9
    reached = ur5.fk(jp2.q[1])
    assert np.linalg.norm(reached[:3, 3] - tp2.poses[1][:3, 3]) < 1e-4
    assert tilt_key(jp2.reasons[1]).startswith(TILTED) and tilt_key(jp2.reasons[0]) == ""
    assert rep.as_dict()["max_tilt_deg_per_stroke"] == {"0": pytest.approx(tilt)}
    # max_tilt_deg 0: nothing changes
    tp3, jp3, rep3 = tilt_failed_waypoints(ik, tp, jp, max_tilt_deg=0.0)
    assert rep3.tried == 0 and jp3.status[1] == STATUS_SKIPPED and tp3 is tp


@pytest.mark.parametrize("d", [-0.02, 0.015])
def test_a_standoff_change_keeps_the_spot_and_moves_the_nozzle_along_the_axis(d):
    T = _down([0.4, 0.1, 0.5])
    h = 0.15
    for deg, az in [(0.0, 0.0), (10.0, 2.0)]:
        R = tilted_pose(T, h, deg, az, standoff_change=d)
        spot = T[:3, 3] + h * T[:3, 2]
        np.testing.assert_allclose(R[:3, 3] + (h + d) * R[:3, 2], spot, atol=1e-12)
        np.testing.assert_allclose(R[:3, :3], tilted_pose(T, h, deg, az)[:3, :3], atol=1e-15)
    # the square pose moved by d along its own axis, away from the spot when d > 0
    np.testing.assert_allclose(tilted_pose(T, h, 0.0, 0.0, standoff_change=d)[:3, 3], T[:3, 3] - d * T[:3, 2])


def test_a_waypoint_just_above_the_reach_is_placed_nearer_the_surface(ur5):
    ik = make_solver("casadi", ur5, IKSettings(), world=None)
    base = ur5.fk(ur5.q_home, "base")[:3, 3]
    T0 = _down(base + np.array([0.45, 0.0, 0.25]))
    r0 = ik.solve_pose(T0, ur5.q_home)
    up = np.array([0.0, 0.0, 1.0])  # against the spray axis: the arm has to stretch upwards
    T1 = _just_beyond(ik, T0, r0.q, up, 0.8, 0.008)
    assert ik.check(ik.solve_pose(T1, r0.q).q, T1).status != STATUS_OK
    tp, jp = _path(ur5, [T0, T1], [STATUS_OK, STATUS_SKIPPED], [r0.q, np.full(6, np.nan)])
    # tilt alone is off: only the standoff band can place it, 20 mm nearer (down, towards the spot)
    tp2, jp2, rep = tilt_failed_waypoints(ik, tp, jp, max_tilt_deg=0.0, standoff_band=0.02)
    assert jp2.status[1] == STATUS_OK and rep.tilted[0]["standoff_change_m"] == pytest.approx(-0.02)
    np.testing.assert_allclose(tp2.poses[1][:3, 3], T1[:3, 3] - 0.02 * up, atol=1e-12)
    np.testing.assert_allclose(tp2.poses[1][:3, :3], T1[:3, :3], atol=1e-15)
    assert np.linalg.norm(ur5.fk(jp2.q[1])[:3, 3] - tp2.poses[1][:3, 3]) < 1e-4
    assert "standoff -20 mm" in jp2.reasons[1] and tilt_key(jp2.reasons[1]) != ""
    d = rep.as_dict()
    assert d["standoff_changed"] == 1 and d["max_standoff_change_m_per_stroke"] == {"0": pytest.approx(0.02)}
    # a band as wide as the standoff is refused
    with pytest.raises(ValueError, match="standoff_band"):
        tilt_failed_waypoints(ik, tp, jp, max_tilt_deg=0.0, standoff_band=0.15)

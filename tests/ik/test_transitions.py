"""Spray-off moves between strokes: checked in joint space, re-planned around obstacles, never
bridged with the spray on across skipped waypoints."""

from __future__ import annotations

import dataclasses
from itertools import pairwise

import numpy as np
import pytest

from paintopt.collision.geometry import box_obstacle
from paintopt.collision.world import CollisionWorld
from paintopt.exceptions import NoSolutionFound
from paintopt.ik.base import FLIP_STEP
from paintopt.ik.transitions import (
    CHECK_STEP,
    DIP_WINDOW,
    MIN_VIA_MOVE,
    off_path_strokes,
    plan_transitions,
    spray_off_around_skipped,
    stroke_dips,
    tighten_spray_off_moves,
)
from paintopt.problem import CollisionSettings
from paintopt.types import STATUS_OK, STATUS_SKIPPED, JointPath, ToolPath, Trajectory


def _paths(robot, qs, stroke, spray, status=None):
    qs = np.asarray(qs, dtype=float)
    m = len(qs)
    tp = ToolPath(poses=robot.fk_batch(qs), stroke=np.asarray(stroke), spray=np.asarray(spray, bool),
                  arc_length=np.zeros(m), surface_point=np.full((m, 3), np.nan),
                  surface_normal=np.full((m, 3), np.nan), standoff=0.15, lead=np.zeros(m, bool))
    st = np.array(status if status is not None else [STATUS_OK] * m)
    jp = JointPath(q=qs, status=st, position_error=np.zeros(m), axis_error_deg=np.zeros(m), solve_time=np.zeros(m),
                   iterations=np.zeros(m, int), min_clearance=np.full(m, np.nan), solver="test", reasons=("",) * m)
    return tp, jp


def _sweep(robot):
    """The arm stretched out sideways, swung by the first joint from -y to +y: a post in front of
    the base stands in the straight joint-space move's way."""
    qa = robot.q_home.copy()
    qa[0], qa[1], qa[2] = -1.2, -0.6, 0.6
    qb = qa.copy()
    qb[0] = 1.2
    pose = np.eye(4)
    tcp_mid = robot.fk(0.5 * (qa + qb))[:3, 3]
    pose[:3, 3] = [tcp_mid[0], tcp_mid[1], tcp_mid[2] - 0.25]
    post = box_obstacle("post", "other", size=np.array([0.12, 0.12, 0.5]), pose=pose)
    world = CollisionWorld(robot, [post], settings=CollisionSettings(self_collision=False), standoff=0.15)
    return qa, qb, world


def test_a_move_through_an_obstacle_is_replanned_around_it(ur5):
    robot = ur5
    qa, qb, world = _sweep(robot)
    assert world.min_clearance(qa) > 0 and world.min_clearance(qb) > 0
    line = [world.min_clearance(qa + t * (qb - qa)) for t in np.linspace(0, 1, 101)]
    assert min(line) < 0  # the straight move hits the post
    tp, jp = _paths(robot, [qa, qb], stroke=[0, 1], spray=[False, False])
    tp2, jp2, rep = plan_transitions(tp, jp, robot, world, rng=np.random.default_rng(0))
    assert len(rep.replanned) == 1 and rep.replanned[0]["straight_clearance_m"] < 0
    assert len(tp2) == len(jp2) > 2
    np.testing.assert_allclose(jp2.q[0], qa) and np.testing.assert_allclose(jp2.q[-1], qb)
    vias = slice(1, len(tp2) - 1)
    assert (tp2.stroke[vias] == -1).all() and not tp2.spray.any()
    # the vias' target poses are where the arm is there (FK, computed apart)
    np.testing.assert_allclose(tp2.poses[vias], robot.fk_batch(jp2.q[vias]), atol=1e-12)
    # the polyline through them clears the post, checked 6x finer than the planner did
    for a, b in pairwise(jp2.q):
        n = int(np.ceil(np.max(np.abs(b - a)) / (CHECK_STEP / 6))) + 1
        assert min(world.min_clearance(a + t * (b - a)) for t in np.linspace(0, 1, n)) >= -1e-4


def test_a_clear_move_is_left_alone_and_a_painted_one_is_not_touched(ur5):
    robot = ur5
    qa, qb, world = _sweep(robot)
    qc = qa.copy()
    qc[0] += 0.3  # short and clear
    tp, jp = _paths(robot, [qa, qc], stroke=[-1, 0], spray=[False, False])
    tp2, jp2, rep = plan_transitions(tp, jp, robot, world)
    assert rep.checked == 1 and not rep.replanned and len(tp2) == 2
    # a sprayed move (steps below a flip) is the IK's business
    qd = qa.copy()
    qd[0] += 0.9 * FLIP_STEP
    tp, jp = _paths(robot, [qa, qd], stroke=[0, 0], spray=[False, True])
    assert plan_transitions(tp, jp, robot, world)[2].checked == 0
    # but a configuration flip inside a stroke is never painted: spray off, planned as a transition
    tp, jp = _paths(robot, [qa, qb], stroke=[0, 0], spray=[False, True])
    assert np.max(np.abs(qb - qa)) > FLIP_STEP
    tp2, jp2, rep = plan_transitions(tp, jp, robot, world)
    assert rep.checked == 1 and rep.replanned and not spray_off_around_skipped(tp2, jp2)[0].spray.any()


def test_no_route_raises_naming_the_waypoints(ur5):
    robot = ur5
    qa, qb, world = _sweep(robot)
    import paintopt.ik.transitions as tr

    tp, jp = _paths(robot, [qa, qb], stroke=[0, 1], spray=[False, False])
    old = tr.RRT_MAX_NODES
    tr.RRT_MAX_NODES = 2
    try:
        with pytest.raises(NoSolutionFound, match="waypoint 0 .* waypoint 1"):
            plan_transitions(tp, jp, robot, world)
    finally:
        tr.RRT_MAX_NODES = old


def test_skipped_spray_waypoints_switch_the_spray_off_around_them(ur5):
    robot = ur5
    q = np.tile(robot.q_home, (5, 1)) + 0.01 * np.arange(5)[:, None]
    tp, jp = _paths(robot, q, stroke=[0] * 5, spray=[False, True, True, True, True],
                    status=[STATUS_OK, STATUS_OK, STATUS_SKIPPED, STATUS_OK, STATUS_OK])
    tp2, n = spray_off_around_skipped(tp, jp)
    assert n == 2 and tp2.spray.tolist() == [False, True, False, False, True]


def test_a_via_after_a_gap_does_not_carry_the_spray(ur5):
    """A stroke whose lead-in was skipped, with a via planned before its first painted waypoint:
    the move from the via into that waypoint is not a painted one (it is a joint-space move)."""
    q0 = ur5.q_home.copy()
    qs = [q0 + 0.01 * k for k in range(5)]
    tp, jp = _paths(ur5, qs, stroke=[0, 1, -1, 1, 1], spray=[False, False, False, True, True],
                    status=[STATUS_OK, STATUS_SKIPPED, STATUS_OK, STATUS_OK, STATUS_OK])
    tp2, _ = spray_off_around_skipped(tp, jp)
    assert tp2.spray.tolist() == [False, False, False, False, True]
    # with the path's tail skipped it ends at rest on the stroke: not while spraying
    tp, jp = _paths(ur5, qs, stroke=[0, 0, 0, 0, -1], spray=[False, True, True, True, False],
                    status=[STATUS_OK, STATUS_OK, STATUS_OK, STATUS_OK, STATUS_SKIPPED])
    assert spray_off_around_skipped(tp, jp)[0].spray.tolist() == [False, True, True, False, False]


def test_a_timed_move_that_bows_off_its_checked_line_is_tightened(ur5):
    """The straight joint move is clear; the timed spline bows off it into the post. The check of
    the timed motion finds it and puts vias on the straight move (where plan_transitions looked)."""
    qa, _, world = _sweep(ur5)
    qc = qa.copy()
    qc[0] += 0.3
    line = [world.min_clearance(qa + f * (qc - qa)) for f in np.linspace(0, 1, 51)]
    assert min(line) > 0
    bow = np.zeros(6)
    bow[0] = 1.2

    def spline(t):
        t = np.atleast_1d(t)
        q = qa + t[:, None] * (qc - qa) + np.sin(np.pi * t)[:, None] * bow
        return q, np.zeros_like(q), np.zeros_like(q)

    t = np.arange(0.0, 1.0 + 1e-9, 0.008)
    q = spline(t)[0]
    assert min(world.min_clearance(x) for x in q[::5]) < 0  # the bowed motion hits the post
    tr = Trajectory(t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), spray=np.zeros(len(t), bool), dt=0.008,
                    waypoint_time=np.array([0.0, 1.0]), spline=spline)
    tp, jp = _paths(ur5, [qa, qc], stroke=[0, 1], spray=[False, False])
    tp2, jp2, n = tighten_spray_off_moves(tp, jp, tr, ur5, world)
    assert n == 1 and len(tp2) > 4 and (tp2.stroke[1:-1] == -1).all() and not tp2.spray.any()
    # the vias lie on the straight move, in order
    f = (jp2.q[1:-1, 0] - qa[0]) / (qc[0] - qa[0])
    np.testing.assert_allclose(jp2.q[1:-1], qa + f[:, None] * (qc - qa), atol=1e-12)
    assert np.all(np.diff(f) > 0)
    # a clear timed motion is left alone
    q_line = qa + t[:, None] * (qc - qa)
    tr_line = Trajectory(t=t, q=q_line, qd=q_line, qdd=q_line, spray=tr.spray, dt=0.008,
                         waypoint_time=tr.waypoint_time,
                         spline=lambda t: (qa + np.atleast_1d(t)[:, None] * (qc - qa),) * 3)
    assert tighten_spray_off_moves(tp, jp, tr_line, ur5, world)[2] == 0


def _straight(qa, qb, spray):
    """A one-second straight joint motion qa -> qb sampled at 8 ms, sprayed or not."""
    t = np.arange(0.0, 1.0 + 1e-9, 0.008)

    def spline(t):
        t = np.atleast_1d(t)
        return qa + t[:, None] * (qb - qa), np.tile(qb - qa, (len(t), 1)), np.zeros((len(t), len(qa)))

    q = spline(t)[0]
    return Trajectory(t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), spray=np.full(len(t), spray), dt=0.008,
                      waypoint_time=np.array([0.0, 1.0]), spline=spline)


def test_a_sprayed_motion_that_dips_into_the_clearance_between_its_waypoints_is_found(ur5):
    """Two stroke waypoints on either side of the post, each clear of it by 1-4 mm (what the IK checks);
    the straight sprayed motion between them passes through it. Found, with both waypoints and the pair
    named; not when the move is a long dry one (the spray-off tightening's job) or the post is clear."""
    qa, qb, world = _sweep(ur5)
    mid = 0.5 * (qa + qb)
    assert world.min_clearance(mid) < 0

    def clear_at(f):  # clearance at mid + f (qb - mid), f in [0, 1]
        return world.min_clearance(mid + f * (qb - mid))

    lo, hi = 0.0, 1.0  # bisect for the angle where the arm is 2 mm clear of the post
    for _ in range(40):
        f = 0.5 * (lo + hi)
        lo, hi = (f, hi) if clear_at(f) < 0.002 else (lo, f)
    q1, q2 = mid - hi * (qb - mid), mid + hi * (qb - mid)
    ends = np.array([world.min_clearance(q1), world.min_clearance(q2)])
    assert (ends > 0).all() and (ends < DIP_WINDOW).all()
    tp, jp = _paths(ur5, [q1, q2], stroke=[0, 0], spray=[False, True])
    jp = dataclasses.replace(jp, min_clearance=ends)
    dips, why = stroke_dips(tp, jp, _straight(q1, q2, True), ur5, world)
    assert dips == [0, 1]
    assert "between waypoints 0 and 1" in why and any(name in why for name in world.pair_names)
    dry, _ = _paths(ur5, [q1, q2], stroke=[0, 0], spray=[False, False])  # a long dry move: tightened instead
    assert stroke_dips(dry, jp, _straight(q1, q2, False), ur5, world)[0] == []
    far = dataclasses.replace(jp, min_clearance=np.full(2, 2 * DIP_WINDOW))
    assert stroke_dips(tp, far, _straight(q1, q2, True), ur5, world)[0] == []  # outside the window: not swept
    q3 = q1 + 0.2 * (q1 - mid)  # a motion that stays on one side of the post
    tp, jp = _paths(ur5, [q3, q1], stroke=[0, 0], spray=[False, True])
    jp = dataclasses.replace(jp, min_clearance=np.array([world.min_clearance(q3), world.min_clearance(q1)]))
    assert stroke_dips(tp, jp, _straight(q3, q1, True), ur5, world)[0] == []


def test_a_short_spray_off_move_off_a_stroke_that_dips_is_the_strokes_to_leave(ur5):
    """A stroke's last waypoint 2 mm clear of the post and a spray-off move off it too short for a via
    (tighten_spray_off_moves skips it), the timed spline swinging into the post on the way: the
    stroke's waypoint is named (not the via). A longer move is the tightening's, not named here."""
    qa, qb, world = _sweep(ur5)
    mid = 0.5 * (qa + qb)
    lo, hi = 0.0, 1.0
    for _ in range(40):  # the angle where the arm is 2 mm clear of the post
        f = 0.5 * (lo + hi)
        lo, hi = (f, hi) if world.min_clearance(mid + f * (qb - mid)) < 0.002 else (lo, f)
    q1 = mid + hi * (qb - mid)
    swing = (mid - q1) * 1.5  # the bow carries the arm past the post's middle

    def bowed(q2):
        t = np.arange(0.0, 1.0 + 1e-9, 0.008)

        def spline(t):
            t = np.atleast_1d(t)
            q = q1 + t[:, None] * (q2 - q1) + np.sin(np.pi * t)[:, None] * swing
            return q, np.zeros_like(q), np.zeros_like(q)

        q = spline(t)[0]
        return Trajectory(t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q), spray=np.zeros(len(t), bool),
                          dt=0.008, waypoint_time=np.array([0.0, 1.0]), spline=spline)

    for step, named in ((0.5 * MIN_VIA_MOVE, [0]), (4 * MIN_VIA_MOVE, [])):
        q2 = q1.copy()
        q2[0] += step * np.sign(q1[0] - mid[0])  # away from the post
        tp, jp = _paths(ur5, [q1, q2], stroke=[0, -1], spray=[True, False])
        jp = dataclasses.replace(jp, min_clearance=np.array([world.min_clearance(q1), world.min_clearance(q2)]))
        assert min(world.min_clearance(x) for x in bowed(q2).q) < 0  # the timed move does dip
        assert stroke_dips(tp, jp, bowed(q2), ur5, world)[0] == named


def test_a_sprayed_motion_that_strays_off_its_stroke_between_waypoints_is_found(ur5):
    """Two stroke waypoints whose configurations differ by a swing of the base joint: the TCP moves on
    an arc, the target is the straight chord between their poses. Its bow (from Pinocchio FK at the
    middle of the motion) is past 1 mm for 0.3 rad and far under it for 0.02 rad: found only then,
    with both waypoints, and only while spraying."""
    q1 = ur5.q_home.copy()
    limits = {"max_position_error": 0.001, "max_axis_error_deg": 2.0}
    for swing, found in ((0.3, True), (0.02, False)):
        q2 = q1.copy()
        q2[0] += swing
        p1, p2, pm = (ur5.fk(q)[:3, 3] for q in (q1, q2, 0.5 * (q1 + q2)))
        bow = np.linalg.norm(pm - 0.5 * (p1 + p2))
        assert (bow > 0.002) if found else (bow < 0.0002)
        tp, jp = _paths(ur5, [q1, q2], stroke=[0, 0], spray=[False, True])
        w, why = off_path_strokes(tp, jp, _straight(q1, q2, True), ur5, **limits)
        assert w == ([0, 1] if found else [])
        if found:
            assert "between waypoints 0 and 1" in why and f"joint step {swing:.2f} rad" in why
        dry, _ = _paths(ur5, [q1, q2], stroke=[0, 0], spray=[False, False])
        assert off_path_strokes(dry, jp, _straight(q1, q2, False), ur5, **limits)[0] == []


def test_the_spray_breaks_where_the_tilt_changes(ur5):
    """A run of tilted waypoints inside a stroke is painted on its own: the moves into and out of
    it (where the TCP jumps sideways) are not."""
    q0 = ur5.q_home.copy()
    qs = [q0 + 0.01 * k for k in range(6)]
    tp, jp = _paths(ur5, qs, stroke=[0] * 6, spray=[False] + [True] * 5)
    t = "tilted 10 deg, azimuth 90 deg (the square pose failed: x)"
    jp = dataclasses.replace(jp, reasons=("", "", t, t, "", ""))
    assert spray_off_around_skipped(tp, jp)[0].spray.tolist() == [False, True, False, True, False, True]

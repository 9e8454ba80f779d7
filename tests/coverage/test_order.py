"""Stroke order, tool frames, spray flags, approach/retreat and transitions."""

from __future__ import annotations

from itertools import pairwise

import numpy as np

from paintopt.coverage import plan
from paintopt.coverage.modify import SnakeOrder
from paintopt.coverage.order import tool_frames
from paintopt.problem import CoverageSettings, SpraySettings
from paintopt.types import Stroke3D


def _stroke(line: int, x0: float, x1: float, n: int = 5) -> Stroke3D:
    """A forward stroke along world x at y = 0.1 line, its tool x with the travel."""
    p = np.stack([np.linspace(x0, x1, n), np.full(n, 0.1 * line), np.zeros(n)], axis=1)
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    return Stroke3D(surface_point=p, surface_normal=nrm, rotation=tool_frames(nrm, np.tile([1.0, 0, 0], (n, 1))),
                    lead=np.zeros(n, bool), line=line, heading=np.array([1.0, 0.0, 0.0]))


def test_snake_order_alternates_and_keeps_pieces_in_travel_order():
    strokes = [_stroke(0, 0.0, 1.0), _stroke(1, 0.0, 0.4), _stroke(1, 0.6, 1.0), _stroke(2, 0.0, 1.0)]
    order = SnakeOrder(CoverageSettings()).modify_strokes(strokes)
    # (line, where it starts, which way it runs)
    assert [(st.line, st.surface_point[0, 0], np.sign(st.surface_point[-1, 0] - st.surface_point[0, 0]))
            for st in order] == [(0, 0.0, 1), (1, 1.0, -1), (1, 0.4, -1), (2, 0.0, 1)]
    for st in order:  # the tool's x and the heading follow the travel; z stays on the normal
        d = np.diff(st.surface_point, axis=0)
        assert ((st.rotation[:-1, :, 0] * d).sum(1) > 0).all() and st.heading @ d[0] > 0
        assert np.allclose(st.rotation[:, :, 2], [0, 0, -1])
    assert strokes[1].surface_point[0, 0] == 0.0  # the inputs are not changed


def test_tool_frames_orthonormal_right_handed_x_along_travel(rng):
    n = rng.standard_normal((200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    travel = rng.standard_normal((200, 3))
    r = tool_frames(n, travel)
    assert np.allclose(np.einsum("nij,nik->njk", r, r), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[:, :, 2], -n)
    # x is the travel direction with its component along z removed
    t_perp = travel - (travel * n).sum(1, keepdims=True) * n
    t_perp /= np.linalg.norm(t_perp, axis=1, keepdims=True)
    assert np.allclose(r[:, :, 0], t_perp)


def test_path_structure(cloud_of):
    cloud, _ = cloud_of("sine")
    # this sine's troughs curve with the standoff's radius: the fold guard would lean the axis off
    # the normal there (tested in test_planner); here the axis stays normal to the surface
    cov = CoverageSettings(min_nozzle_speed_ratio=0.0)
    tp = plan(cloud, cov, SpraySettings())
    rot = tp.poses[:, :3, :3]
    # every frame orthonormal, right-handed, and a proper homogeneous transform
    assert np.allclose(np.einsum("nij,nik->njk", rot, rot), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.allclose(tp.poses[:, 3], [0, 0, 0, 1])
    strokes = np.unique(tp.stroke[tp.stroke >= 0])
    assert list(strokes) == list(range(len(strokes)))
    travel_dirs, x_ends = [], []
    for k in strokes:
        idx = np.flatnonzero(tp.stroke == k)
        assert np.all(np.diff(idx) == 1)  # a stroke is contiguous
        # spray[i]: sprays on the motion i-1 -> i; off into a stroke's first waypoint, on after
        assert not tp.spray[idx[0]] and tp.spray[idx[1:]].all()
        assert tp.lead[idx[0]] and tp.lead[idx[-1]]
        inner = idx[~tp.lead[idx]]
        p = tp.surface_point[inner]
        d = p[2:] - p[:-2]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        # x along the stroke over the surface (which is normal to the axis), one sense per stroke
        along = (tp.poses[inner[1:-1], :3, 0] * d).sum(1)
        assert (np.abs(along) > 0.995).all() and (np.all(along > 0) or np.all(along < 0))
        travel_dirs.append(p[-1] - p[0])
        x_ends.append(tp.poses[idx[[0, -1]], :3, 0])
        # orientation varies smoothly: neighbouring axes within a few degrees
        z = tp.axes[idx]
        assert np.degrees(np.arccos(np.clip((z[1:] * z[:-1]).sum(1), -1, 1))).max() < 6.0
    # snake: consecutive strokes run in opposite directions, the tool's x keeps its sense
    # (keep_roll: no half turn of the wrist between strokes)
    for a, b in pairwise(travel_dirs):
        assert a @ b < 0
    for a, b in pairwise(x_ends):
        assert a[1] @ b[0] > 0.5
    # free waypoints: no spray, no surface point
    free = tp.stroke < 0
    assert not tp.spray[free].any()
    assert np.isnan(tp.surface_point[free]).all() and np.isnan(tp.surface_normal[free]).all()
    # approach: approach_distance back along the first stroke pose's tool axis; retreat likewise
    first = np.flatnonzero(tp.stroke == 0)[0]
    assert first == 1 and tp.stroke[0] == -1
    assert np.allclose(tp.positions[0], tp.positions[1] - cov.approach_distance * tp.axes[1])
    assert tp.stroke[-1] == -1
    assert np.allclose(tp.positions[-1], tp.positions[-2] - cov.approach_distance * tp.axes[-2])
    # transitions lift off: the waypoint after a stroke's end is approach_distance back along its axis
    for k in strokes[:-1]:
        last = np.flatnonzero(tp.stroke == k)[-1]
        assert tp.stroke[last + 1] == -1
        assert np.allclose(tp.positions[last + 1], tp.positions[last] - cov.approach_distance * tp.axes[last])
    # arc length: cumulative TCP path length
    seg = np.linalg.norm(np.diff(tp.positions, axis=0), axis=1)
    assert np.allclose(tp.arc_length, np.concatenate([[0], np.cumsum(seg)]))


def test_lead_points_extend_tangent_past_edge(cloud_of):
    cloud, _ = cloud_of("flat")
    cov = CoverageSettings(lead_in=0.04, lead_out=0.02)
    tp = plan(cloud, cov, SpraySettings())
    for k in np.unique(tp.stroke[tp.stroke >= 0]):
        idx = np.flatnonzero(tp.stroke == k)
        lead = tp.lead[idx]
        on = idx[~lead]
        first_on, last_on = on[0], on[-1]
        d_in = np.linalg.norm(tp.surface_point[idx[0]] - tp.surface_point[first_on])
        d_out = np.linalg.norm(tp.surface_point[idx[-1]] - tp.surface_point[last_on])
        assert np.isclose(d_in, 0.04) and np.isclose(d_out, 0.02)
        # on the tangent (flat: same height), straight on along the edge pose's x
        assert abs(tp.surface_point[idx[0], 2] - tp.surface_point[first_on, 2]) < 1e-3
        for end, edge in ((idx[0], first_on), (idx[-1], last_on)):
            d = tp.surface_point[end] - tp.surface_point[edge]
            x = tp.poses[edge, :3, 0]
            assert abs(abs(d @ x) / np.linalg.norm(d) - 1) < 1e-9
        # the axis keeps (on a flat part, nearly) the edge pose's orientation: it only carries
        # on the turn it had at the edge
        for end, edge in ((idx[0], first_on), (idx[-1], last_on)):
            rel = tp.poses[end, :3, :3].T @ tp.poses[edge, :3, :3]
            assert np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))) < 0.5


def test_same_line_pieces_connect_without_lift(cloud_of):
    cloud, _ = cloud_of("hole")
    tp = plan(cloud, CoverageSettings(), SpraySettings())
    # over the hole: the last waypoint of one piece is followed directly by the next piece
    direct = np.flatnonzero((tp.stroke[1:] >= 0) & (tp.stroke[:-1] >= 0) & (tp.stroke[1:] != tp.stroke[:-1]))
    assert len(direct) >= 1
    assert not tp.spray[direct + 1].any()


def test_mid_transition_axis_bisects_the_two_strokes_axes(cloud_of):
    """Between lines on a drum (axes 40 deg apart, opposite travel): the raised mid waypoint's
    spray axis is the bisector of the lift's and the descent's (in their plane, no tilt along the
    drum from the half turn of the roll), its x normal to it."""
    cloud, _ = cloud_of("drum7", spacing=0.003, noise=0.001, normal_noise=0.02, sensor=(0.42, 0.0, 1.05))
    tp = plan(cloud, CoverageSettings(max_surface_tilt=85.0), SpraySettings())
    free = np.flatnonzero(tp.stroke < 0)
    mids = [i for i in free[1:-1] if tp.stroke[i - 1] < 0 and tp.stroke[i + 1] < 0]
    assert len(mids) == len(np.unique(tp.stroke[tp.stroke >= 0])) - 1  # every crossing is long here
    for i in mids:
        za, zm, zb = tp.axes[i - 1], tp.axes[i], tp.axes[i + 1]
        bis = (za + zb) / np.linalg.norm(za + zb)
        assert np.allclose(zm, bis, atol=1e-9)
        assert abs(zm[0]) < 0.05  # the drum's axis is world x: the mid axis stays across it
        assert abs(tp.poses[i, :3, 0] @ zm) < 1e-9


def test_keep_roll_turns_reversed_strokes_half_a_turn(cloud_of):
    cloud, _ = cloud_of("sine")
    kept = plan(cloud, CoverageSettings(), SpraySettings())
    plain = plan(cloud, CoverageSettings(keep_roll=False), SpraySettings())
    assert len(kept) == len(plain)
    np.testing.assert_allclose(kept.positions, plain.positions, atol=1e-12)
    half = np.diag([-1.0, -1.0, 1.0])  # a half turn about the spray axis
    flipped = 0
    for k in np.unique(plain.stroke[plain.stroke >= 0]):
        idx = np.flatnonzero(plain.stroke == k)
        a, b = plain.poses[idx, :3, :3], kept.poses[idx, :3, :3]
        # without keep_roll x runs with the travel on every stroke
        inner = idx[~plain.lead[idx]]
        d = np.diff(plain.surface_point[inner], axis=0)
        assert np.all((plain.poses[inner[:-1], :3, 0] * d).sum(1) > 0)
        same = np.allclose(a, b, atol=1e-12)
        turned = np.allclose(a @ half, b, atol=1e-12)
        assert same or turned
        flipped += int(turned and not same)
    assert flipped == len(np.unique(plain.stroke[plain.stroke >= 0])) // 2  # every other stroke of the snake

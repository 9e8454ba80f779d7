"""Workspace sampling, part box and tool-down reach test, against UR5 geometry facts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from paintopt.app.workspace import workspace_verdict
from paintopt.problem import FlatPanel, Pose, parse_problem
from paintopt.robot.workspace import check_reach, part_box, sample_workspace

D = [0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]
A = [0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]
AL = [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0]
TCP = 0.14  # flange -> nozzle tip [m]


def _dh_tcp(q):
    t = np.eye(4)
    for i in range(6):
        ct, st, ca, sa = math.cos(q[i]), math.sin(q[i]), math.cos(AL[i]), math.sin(AL[i])
        t = t @ np.array(
            [[ct, -st * ca, st * sa, A[i] * ct], [st, ct * ca, -ct * sa, A[i] * st], [0, sa, ca, D[i]], [0, 0, 0, 1]]
        )
    return t @ np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, TCP], [0, 0, 0, 1.0]])


@pytest.fixture(scope="module")
def ws(ur5_at_origin):
    return sample_workspace(ur5_at_origin, samples=3000, rng=np.random.default_rng(0))


def test_reach_radius_bounded_by_the_true_maximum(ws):
    shoulder = np.array([0.0, 0.0, D[0]])
    # independent maximum of |tcp - shoulder| over q: multi-start optimisation on the DH chain
    best = 0.0
    for q0 in np.random.default_rng(1).uniform(-math.pi, math.pi, (8, 6)):
        res = minimize(lambda q: -np.linalg.norm(_dh_tcp(q)[:3, 3] - shoulder), q0, method="BFGS")
        best = max(best, -res.fun)
    assert 1.0 < best < 0.425 + 0.39225 + 0.10915 + 0.09465 + 0.0823 + TCP  # triangle bound
    r = np.linalg.norm(ws.free_points - shoulder, axis=1)
    assert r.max() <= best + 1e-9
    assert r.max() > best - 0.06
    # wrist-1 centre: a planar 2-link arm, |a2| + |a3| exactly at most
    assert np.all(np.linalg.norm(ws.tcp - shoulder, axis=1) <= best + 1e-9)


def test_down_flag_matches_an_independent_fk(ws):
    cos10 = math.cos(math.radians(10.0))
    idx = np.random.default_rng(2).choice(len(ws.q), 300, replace=False)
    for k in idx:
        t = _dh_tcp(ws.q[k])
        np.testing.assert_allclose(ws.tcp[k], t[:3, 3], atol=1e-9)
        assert ws.down[k] == (-t[2, 2] >= cos10)
    assert ws.down[ws.n_uniform :].mean() > 0.3  # the wrist-down candidates do their job


def test_tool_down_hole_around_the_base_axis(ws):
    # tool vertical => wrist-2 and wrist-3 axes vertical => the tcp sits d4 off the arm plane,
    # so its horizontal distance from the pan axis is >= d4; a 10 deg tilt moves it by at most
    # (d5 + d6 + tcp) sin(10 deg)
    rho = np.linalg.norm(ws.down_points[:, :2], axis=1)
    assert rho.min() >= D[3] - (D[4] + D[5] + TCP) * math.sin(math.radians(10.0)) - 1e-9


def test_check_reach_against_geometry(ur5_at_origin, ws):
    pts = np.array([
        [-0.45, 0.1, 0.2],  # in front of the arm (base -x), well inside the reach
        [-0.06, 0.0, 0.4],  # closer than d4 to the pan axis: impossible with the tool down
        [-1.3, 0.0, 0.2],  # beyond the maximum reach
    ])
    chk = check_reach(ur5_at_origin, pts, ws)
    assert chk.reachable.tolist() == [True, False, False]
    t = _dh_tcp(chk.q[0])
    np.testing.assert_allclose(t[:3, 3], pts[0], atol=2e-4)
    assert -t[2, 2] > math.cos(math.radians(0.6))
    assert ur5_at_origin.within_limits(chk.q[0])


def test_part_box_flat_panel():
    spec = FlatPanel(kind="flat_panel", size=(0.4, 0.2), thickness=0.02, pose=Pose(xyz=(0.5, 0.1, 0.3), rpy=(0, 0, 90)))
    c = part_box(spec)
    # turned 90 deg: 0.2 along world x, 0.4 along world y; resting on z = 0.3
    np.testing.assert_allclose(c.min(axis=0), [0.4, -0.1, 0.3], atol=1e-12)
    np.testing.assert_allclose(c.max(axis=0), [0.6, 0.3, 0.32], atol=1e-12)
    assert part_box(None) is None


def _problem(tmp_path, x):
    data = {
        "name": "ws",
        "scene": {"part": {"kind": "box", "size": [0.2, 0.2, 0.1], "pose": {"xyz": [x, 0.0, 0.3]}}},
        "outputs": {"dir": str(tmp_path / "out")},
    }
    return parse_problem(data, path=tmp_path / "p.yaml")


def test_workspace_verdict_writes_png_and_verdict(tmp_path):
    near = workspace_verdict(_problem(tmp_path, 0.5), samples=1500)
    assert near.ok and "INSIDE" in near.message
    assert (tmp_path / "out" / "workspace.png").stat().st_size > 10_000
    out = tmp_path / "far.png"
    far = workspace_verdict(_problem(tmp_path, 1.4), out=out, samples=1500)
    assert not far.ok and "NOT inside" in far.message and far.plot == out
    assert out.is_file()


@pytest.mark.parametrize(
    "spec",
    [
        {"kind": "flat_panel", "size": [0.4, 0.3], "thickness": 0.02},
        {"kind": "sine_panel", "size": [0.4, 0.3], "amplitude": 0.03, "thickness": 0.03},
        {"kind": "cylinder", "radius": 0.1, "length": 0.3, "axis": "y"},
        {"kind": "cylinder", "radius": 0.1, "length": 0.3, "axis": "z"},
        {"kind": "box", "size": [0.3, 0.2, 0.15]},
        {"kind": "hood", "size": [0.5, 0.4], "crown": 0.08, "thickness": 0.01},
    ],
)
def test_part_box_matches_the_part_mesh(tmp_path, spec):
    # the scan lane's tessellated part (an independent construction) must fill the same box
    from paintopt.scan.parts import make_part

    spec = {**spec, "pose": {"xyz": [0.5, -0.1, 0.3], "rpy": [0, 0, 90]}}
    problem = parse_problem({"name": "b", "scene": {"part": spec}}, path=tmp_path / "p.yaml")
    lo, hi = make_part(problem.scene.part).bounds()
    c = part_box(problem.scene.part)
    np.testing.assert_allclose(c.min(axis=0), lo, atol=2e-3)
    np.testing.assert_allclose(c.max(axis=0), hi, atol=2e-3)

"""Film accumulation against analytic stroke profiles, brute force and geometric facts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from paintopt.exceptions import PaintError
from paintopt.paint import simulate, simulate_toolpath
from paintopt.paint.deposit import substeps
from paintopt.paint.models import make_model
from paintopt.problem import SpraySettings
from paintopt.types import Mesh, ToolPath

H = 0.15
SET = SpraySettings()  # a = 0.04, b = 0.02, beta1 = 2, beta2 = 1.5


def _stroke(x0: float, x1: float, *, y: float = 0.0, z: float = H, v: float = 0.2, n: int = 60):
    """A straight stroke along +x at height z (gun pointing down) as K samples."""
    xs = np.linspace(x0, x1, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x travel, z down, y = z cross x
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = xs, y, z
    t = (xs - x0) / v
    return T, t


def _hand_rate(u: float, w: float) -> float:
    a, b = SET.width / 2, SET.length / 2
    k = 1 - u * u / a**2
    if k <= 0 or u * u / a**2 + w * w / b**2 > 1:
        return 0.0
    return SET.film_rate * k ** (SET.beta1 - 1) * (1 - w * w / (b * b * k)) ** (SET.beta2 - 1)


def test_straight_stroke_gives_analytic_profile():
    T, t = _stroke(-0.1, 0.1)
    u = np.linspace(-0.045, 0.045, 19)
    pts = np.c_[np.zeros_like(u), u, np.zeros_like(u)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(u), 1))
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    a, b = SET.width / 2, SET.length / 2
    for ui, got in zip(u, r.thickness_um):
        half = b * math.sqrt(max(0.0, 1 - ui * ui / a**2))
        want = integrate.quad(lambda w: _hand_rate(ui, w), -half, half)[0] / 0.2 if half > 0 else 0.0
        assert got == pytest.approx(want, rel=2e-3, abs=0.05)
    assert r.thickness_um[0] == 0.0 and r.thickness_um[-1] == 0.0


def test_spray_off_gives_zero_and_flag_is_sample_and_hold():
    T, t = _stroke(-0.1, 0.1, n=41)
    pts = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0], [-0.06, 0.0, 0.0]])
    nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    off = simulate(T, t, np.zeros(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-6)
    assert np.all(off.thickness_um == 0.0) and off.spray_time_s == 0.0
    half = np.zeros(len(t), bool)
    half[20:] = True  # on from x = 0 onwards
    r = simulate(T, t, half, pts, nrm, SET, standoff=H, point_area=1e-6)
    assert r.thickness_um[2] == 0.0 and r.thickness_um[1] > 0.0
    assert r.spray_time_s == pytest.approx(t[-1] - t[20])


def test_points_facing_away_get_nothing():
    T, t = _stroke(-0.1, 0.1)
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0]])
    r = simulate(T, t, np.ones(len(t), bool), pts, -np.tile([0.0, 0.0, 1.0], (2, 1)), SET, standoff=H, point_area=1e-6)
    assert np.all(r.thickness_um == 0.0)


def _brute(T, t, spray, pts, nrm, settings, h, frac):
    """All sub-steps x all points, no spatial index."""
    gun, rot, dt = substeps(T, t, spray, standoff=h, max_step=frac * settings.length / 2)
    m = make_model(settings)
    th = np.zeros(len(pts))
    for g, R, d in zip(gun, rot, dt):
        th += m.surface_rate(pts, nrm, g[None, :], R[None, :, :], standoff=h) * d
    return th


def test_kdtree_equals_brute_force_on_a_dome():
    rng = np.random.default_rng(0)
    # spherical cap, radius 0.3, points + outward normals
    th, ph = rng.uniform(0, 0.5, 1500), rng.uniform(0, 2 * np.pi, 1500)
    nrm = np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    pts = 0.3 * nrm - [0.0, 0.0, 0.3]
    # a curved, tilting pass over the cap at the standoff along the normal
    s = np.linspace(-0.35, 0.35, 50)
    T = np.tile(np.eye(4), (len(s), 1, 1))
    for k, a in enumerate(s):
        n = np.array([math.sin(a), 0.05, math.cos(a)]); n /= np.linalg.norm(n)
        z = -n
        x = np.cross([0.0, 1.0, 0.0], z); x /= np.linalg.norm(x)
        T[k, :3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[k, :3, 3] = 0.3 * n - [0.0, 0.0, 0.3] + H * n
    t = np.linspace(0, 1.0, len(s))
    spray = np.ones(len(s), bool)
    spray[20:25] = False
    settings = SET.model_copy(update={"beta1": 2.5, "beta2": 2.0})
    r = simulate(T, t, spray, pts, nrm, settings, standoff=H, point_area=1e-5, depth_tolerance=0.06)
    want = _brute(T, t, spray, pts, nrm, settings, H, 0.1)
    assert np.count_nonzero(want) > 100
    np.testing.assert_allclose(r.thickness_um, want, rtol=1e-9, atol=1e-9)


def _rect(c, e1, e2) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([c - e1 - e2, c + e1 - e2, c + e1 + e2, c - e1 + e2])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_shadowing_by_a_plate_in_between():
    T, t = _stroke(-0.15, 0.15, n=80)
    # a small plate at z = 0.07 covering |x| < 0.03, |y| < 0.5 above the floor z = 0
    v1, f1 = _rect(np.array([0.0, 0.0, 0.07]), np.array([0.03, 0, 0]), np.array([0, 0.5, 0]))
    v0, f0 = _rect(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    mesh = Mesh(vertices=np.vstack([v0, v1]), triangles=np.vstack([f0, f1 + 4]))
    xs = np.linspace(-0.08, 0.08, 33)
    pts = np.c_[xs, np.zeros_like(xs), np.zeros_like(xs)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(xs), 1))
    free = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-6)
    shad = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, mesh=mesh, point_area=1e-6)
    assert np.all(free.thickness_um > 0)
    # straight below the plate's middle no ray from any gun position gets through (pattern is short along x)
    assert np.all(shad.thickness_um[np.abs(xs) < 0.01] == 0.0)
    assert np.all(shad.thickness_um <= free.thickness_um + 1e-12)
    # far enough out nothing is in the way: same film
    far = np.abs(xs) > 0.075
    np.testing.assert_allclose(shad.thickness_um[far], free.thickness_um[far], rtol=1e-12)


def test_overspray_is_zero_on_a_big_plane_and_half_on_a_half_plane():
    T, t = _stroke(-0.05, 0.05, n=30)
    g = np.arange(-0.15, 0.15, 0.001) + 0.0005
    X, Y = np.meshgrid(g, g)
    pts = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-6)
    assert abs(r.overspray) < 0.01
    keep = pts[:, 1] > 0  # the stroke runs along y = 0: half the pattern misses
    r2 = simulate(T, t, np.ones(len(t), bool), pts[keep], nrm[keep], SET, standoff=H, point_area=1e-6)
    assert r2.overspray == pytest.approx(0.5, abs=0.01)


def test_toolpath_timing_matches_constant_speed_stroke():
    T, t = _stroke(-0.1, 0.1, n=21)
    spray = np.ones(len(t), bool)
    spray[0] = False  # "spraying while moving into waypoint k": all but the first
    tp = ToolPath(poses=T, stroke=np.zeros(len(t), int), spray=spray, arc_length=np.zeros(len(t)),
                  surface_point=np.full((len(t), 3), np.nan), surface_normal=np.full((len(t), 3), np.nan), standoff=H)
    pts = np.array([[0.0, 0.0, 0.0]])
    nrm = np.array([[0.0, 0.0, 1.0]])
    r = simulate_toolpath(tp, pts, nrm, SET, speed=0.1, point_area=1e-6)
    want = make_model(SET).stroke_profile(np.array(0.0), 0.1)
    assert r.thickness_um[0] == pytest.approx(float(want), rel=5e-3)
    assert r.spray_time_s == pytest.approx(0.2 / 0.1)


def test_bad_input_raises_paint_error():
    T, t = _stroke(-0.1, 0.1)
    pts = np.zeros((3, 3))
    with pytest.raises(PaintError, match="surface_normals"):
        simulate(T, t, np.ones(len(t), bool), pts, np.zeros((2, 3)), SET, standoff=H)
    with pytest.raises(PaintError, match="tcp_poses"):
        simulate(T[:, :3], t, np.ones(len(t), bool), pts, pts, SET, standoff=H)
    with pytest.raises(PaintError, match="must not decrease"):
        simulate(T, t[::-1], np.ones(len(t), bool), pts, pts, SET, standoff=H)
    with pytest.raises(PaintError, match="empty"):
        simulate(T, t, np.ones(len(t), bool), np.zeros((0, 3)), np.zeros((0, 3)), SET, standoff=H)


def test_gaussian_stroke_profile():
    s = SET.model_copy(update={"model": "gaussian", "gaussian_sigma": 0.015})
    T, t = _stroke(-0.1, 0.1)
    u = np.linspace(-0.05, 0.05, 11)
    pts = np.c_[np.zeros_like(u), u, np.zeros_like(u)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(u), 1))
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, s, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    R = 3 * 0.015
    for ui, got in zip(u, r.thickness_um):
        half = math.sqrt(max(0.0, R * R - ui * ui))
        want = integrate.quad(lambda w: s.film_rate * math.exp(-(ui * ui + w * w) / (2 * 0.015**2)), -half, half)[0] / 0.2
        assert got == pytest.approx(want, rel=2e-3, abs=0.05)


def test_static_gun_over_tilted_plane():
    """A gun held still for 2 s over a 30 deg plane: film = rate formula x 2 s, point by point."""
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T[:, :3, 3] = [0.0, 0.0, H]
    t = np.array([0.0, 2.0])
    ang = math.radians(30)
    n = np.array([math.sin(ang), 0.0, math.cos(ang)])
    e1 = np.array([math.cos(ang), 0.0, -math.sin(ang)])
    s = np.linspace(-0.05, 0.05, 21)
    pts = np.array([a * e1 + [0.0, b, 0.0] for a in s for b in s])  # plane through the aim point (0, 0, 0)
    r = simulate(T, t, np.array([True, False]), pts, np.tile(n, (len(pts), 1)), SET, standoff=H, point_area=1e-6)
    gun = np.array([0.0, 0.0, H])
    for p, got in zip(pts, r.thickness_um):
        gp = p - gun
        d = np.linalg.norm(gp)
        cos_t = -gp[2] / d
        cos_a = -gp @ n / d
        q = gun + gp * H / (-gp[2])
        u, w = -(q[1] - gun[1]), q[0] - gun[0]  # tcp y = world -y, tcp x = world x
        want = 2.0 * _hand_rate(u, w) * H**2 * cos_a / (d * d * cos_t**3)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert np.count_nonzero(r.thickness_um) > 50


def test_paintable_is_the_facing_footprint():
    # a panel (top + one side wall) larger than the strokes' reach along y
    T, t = _stroke(-0.1, 0.1)
    g = np.arange(-0.08, 0.08001, 0.004)
    X, Y = np.meshgrid(g, g)
    top = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    wall = np.c_[np.full(10, 0.08), np.zeros(10), -np.linspace(0.001, 0.02, 10)]
    pts = np.vstack([top, wall])
    nrm = np.vstack([np.tile([0.0, 0.0, 1.0], (len(top), 1)), np.tile([1.0, 0.0, 0.0], (len(wall), 1))])
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1.6e-5)
    a = SET.width / 2
    # inside the pattern's reach across the stroke (|y| < a on the standoff plane, here the surface)
    ay = np.abs(top[:, 1])
    clear = (np.abs(ay - a) > 1e-6) & (np.abs(ay - 0.5 * a) > 1e-6)  # rows exactly on a boundary are a coin toss
    np.testing.assert_array_equal(r.paintable[: len(top)][clear], (ay < a)[clear])
    assert not r.paintable[len(top):].any()  # the wall is parallel to the spray axis
    narrow = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1.6e-5, footprint_scale=0.5)
    np.testing.assert_array_equal(narrow.paintable[: len(top)][clear], (ay < 0.5 * a)[clear])
    assert narrow.coverage == pytest.approx(1.0) and r.coverage < 1.0

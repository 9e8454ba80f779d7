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
    for ui, got in zip(u, r.thickness_um, strict=True):
        half = b * math.sqrt(max(0.0, 1 - ui * ui / a**2))
        want = integrate.quad(lambda w, ui: _hand_rate(ui, w), -half, half, args=(ui,))[0] / 0.2 if half > 0 else 0.0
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
    for g, R, d in zip(gun, rot, dt, strict=True):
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
        n = np.array([math.sin(a), 0.05, math.cos(a)])
        n /= np.linalg.norm(n)
        z = -n
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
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
    rate = lambda w, ui: s.film_rate * math.exp(-(ui * ui + w * w) / (2 * 0.015**2))
    for ui, got in zip(u, r.thickness_um, strict=True):
        half = math.sqrt(max(0.0, R * R - ui * ui))
        want = integrate.quad(rate, -half, half, args=(ui,))[0] / 0.2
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
    for p, got in zip(pts, r.thickness_um, strict=True):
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
    assert narrow.footprint_coverage == pytest.approx(1.0) and r.footprint_coverage < 1.0
    # coverage is over every point facing the spray, whatever the footprint: the same for both
    assert r.faceable[: len(top)].all() and not r.faceable[len(top):].any()
    assert narrow.coverage == pytest.approx(r.coverage) and r.coverage < 1.0


def _cylinder_stroke(phi: float, *, r: float, v: float = 0.2, half: float = 0.25, n: int = 200):
    """A straight stroke along +x around a cylinder (axis = world x, radius r): the gun at the
    standoff on the radius at angle ``phi`` [rad] from +z, spraying at the axis."""
    radial = np.array([0.0, math.sin(phi), math.cos(phi)])
    xs = np.linspace(-half, half, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    z = -radial
    x = np.array([1.0, 0.0, 0.0])
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, np.cross(z, x), z
    T[:, :3, 3] = xs[:, None] * x + (r + H) * radial
    return T, (xs + half) / v


def _line_film_on_cylinder(theta: float, phi: float, *, r: float, v: float = 0.2) -> float:
    """Film [um] at angle ``theta`` on the cylinder (x = 0) from an infinitely long stroke at
    ``phi``, by quadrature of the projected rate along the stroke: (1/v) int T_s dx, with
    T_s = T(u, w) h^2 cos(alpha) / (|gp|^2 cos^3(theta_ray)) (models.py's formula, written out)."""
    p = r * np.array([0.0, math.sin(theta), math.cos(theta)])
    n = p / r
    radial = np.array([0.0, math.sin(phi), math.cos(phi)])
    ez, ex = -radial, np.array([1.0, 0.0, 0.0])
    ey = np.cross(ez, ex)

    def rate(xg: float) -> float:
        gp = p - ((r + H) * radial + xg * ex)
        d = np.linalg.norm(gp)
        lz = gp @ ez
        cos_a = -(gp @ n) / d
        if lz <= 0 or cos_a <= 0:
            return 0.0
        u, w = (gp @ ey) * H / lz, (gp @ ex) * H / lz
        return _hand_rate(u, w) * H * H * cos_a / (d * d * (lz / d) ** 3)

    return integrate.quad(rate, -0.1, 0.1, limit=200, points=[0.0])[0] / v


def test_film_on_a_cylinder_matches_the_line_integral():
    """A stroke along a 7 cm cylinder (the drum's), axis on the normal: the simulated film on a
    ring of points across it equals the quadrature of the projected rate (convex surface:
    wider and thinner than on a plane, zero past the grazing ray)."""
    r, phi = 0.07, math.radians(30.0)
    th = np.radians(np.arange(-40.0, 100.0, 2.0))
    pts = r * np.stack([np.zeros_like(th), np.sin(th), np.cos(th)], axis=1)
    T, t = _cylinder_stroke(phi, r=r)
    res = simulate(T, t, np.ones(len(t), bool), pts, pts / r, SET, standoff=H, point_area=1e-6)
    ref = np.array([_line_film_on_cylinder(a, phi, r=r) for a in th])
    assert ref.max() > 10.0 and (ref == 0).sum() >= 5  # the pattern's rim lies inside the ring
    assert np.allclose(res.thickness_um, ref, rtol=0.01, atol=0.01 * ref.max())
    # wider on the cylinder than on the plane: film beyond a / h of the axis's angle
    reach = np.degrees(th[ref > 0]) - math.degrees(phi)
    assert reach.max() > math.degrees(math.atan(SET.width / 2 / H)) + 10


def test_strokes_at_equal_arc_paint_a_cylinder_evenly():
    """Strokes one spacing apart ALONG THE CIRCLE (r x 40 deg = 0.049 m = width (1 - 0.39)),
    0 and +-40, +-80 deg, on the 7 cm drum: the film over +-80 deg (simulated) is even, cov < 8 %,
    everywhere above half the mean (the coverage threshold); with strokes at equal steps IN THE
    PLANE instead (the same 5 strokes at y steps of 3.3 cm across the drum's 14 cm seen from
    above) the flanks get too little and the film is uneven."""
    r = 0.07
    th = np.radians(np.linspace(-80.0, 80.0, 81))
    pts = r * np.stack([np.zeros_like(th), np.sin(th), np.cos(th)], axis=1)

    def film(phis):
        total = np.zeros(len(th))
        for phi in phis:
            T, t = _cylinder_stroke(phi, r=r)
            total += simulate(T, t, np.ones(len(t), bool), pts, pts / r, SET, standoff=H, point_area=1e-6).thickness_um
        return total

    even = film(np.radians([-80.0, -40.0, 0.0, 40.0, 80.0]))
    assert even.std() / even.mean() < 0.08, even.std() / even.mean()
    assert even.min() > 0.5 * even.mean()
    planar = film(np.arcsin(np.array([-2, -1, 0, 1, 2]) * 0.0325 / r))
    assert planar.std() / planar.mean() > 0.15


def test_planned_drum_is_painted_evenly_down_its_flanks():
    """plan() on a scan-like cloud of problems/drum.yaml's drum seen from overhead (1 mm noise
    along the normal, 0.02 rad on the normals), painted at constant speed on the TRUE cylinder:
    the paintable surface is the wall within 85 deg of the top (the analytic area, to 3 %),
    covered >= 99 % with cov <= 8 %; the caps and the underside are not paintable."""
    from paintopt.coverage import plan
    from paintopt.problem import CoverageSettings, Cylinder, Pose
    from paintopt.scan.parts import make_part
    from paintopt.types import Cloud, ScanReport

    rng = np.random.default_rng(2)
    r, length, c = 0.07, 0.34, np.array([0.42, 0.0, 0.37])
    part = make_part(Cylinder(kind="cylinder", radius=r, length=length, axis="x", pose=Pose(xyz=(0.42, 0.0, 0.3))))
    sensor = np.array([0.42, 0.0, 1.05])
    p, n = part.sample_surface(0.003, rng=rng)
    seen = ((sensor - p) * n).sum(axis=1) > 0.05 * np.linalg.norm(sensor - p, axis=1)
    p, n = p[seen], n[seen]
    p = p + 0.001 * rng.standard_normal(len(p))[:, None] * n
    n = n + 0.02 * rng.standard_normal(n.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cloud = Cloud(points=p, normals=n, curvature=np.zeros(len(p)), sensor_origin=sensor, report=ScanReport(stages=()))
    spray = SpraySettings(paint_speed=0.12, film_rate=198.0)
    tp = plan(cloud, CoverageSettings(max_surface_tilt=85.0), spray)
    sp, sn = part.sample_surface(0.004, rng=rng)
    res = simulate_toolpath(tp, sp, sn, spray, mesh=part.mesh(), point_area=part.area() / len(sp), standoff=H)
    d = sp - c
    wall = np.abs(np.hypot(d[:, 1], d[:, 2]) - r) < 1e-6
    top = np.degrees(np.arccos(np.clip(d[:, 2] / r, -1, 1)))
    assert not res.paintable[~wall].any()  # caps: walls at the ends
    assert not res.paintable[wall & (top > 86.0)].any()
    assert res.paintable_area == pytest.approx(2 * math.radians(85.0) * r * length, rel=0.03)
    assert res.coverage >= 0.99 and res.cov <= 0.08, (res.coverage, res.cov)


def test_a_wall_the_spray_only_grazes_is_not_paintable():
    # the gun leans 8 deg toward +y, so the wall (normal -y) is within 85 deg of the mean spray
    # axis, but the spray meets it at ~86 deg from its normal from every gun position
    lean = math.radians(8.0)
    T, t = _stroke(-0.03, 0.03, n=20)
    c, s = math.cos(lean), math.sin(lean)
    T[:, :3, :3] = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]) @ T[0, :3, :3]
    z = np.linspace(-0.001, -0.02, 10)
    wall = np.c_[np.zeros(10), np.full(10, 0.01), z]
    nrm = np.tile([0.0, -1.0, 0.0], (10, 1))
    gp = wall[None, :, :] - T[:, None, :3, 3]
    incidence = np.degrees(np.arccos(np.clip(-(gp @ nrm[0]) / np.linalg.norm(gp, axis=2), -1, 1)))
    assert incidence.min() > 85.0 and nrm[0] @ -T[0, :3, 2] > math.cos(math.radians(85.0))
    r = simulate(T, t, np.ones(len(t), bool), wall, nrm, SET, standoff=H, point_area=1e-6)
    assert not r.paintable.any()
    # allowed up to 89 deg, the same wall is in the footprint (incidence < 89 deg somewhere)
    assert incidence.min() < 89.0
    wide = simulate(T, t, np.ones(len(t), bool), wall, nrm, SET, standoff=H, point_area=1e-6, max_normal_angle_deg=89.0)
    assert wide.paintable.any()


def test_flow_scales_the_film_like_the_speed():
    """Film ~ flow / speed: half the speed at half the flow lays the film of full speed at full
    flow (the analytic stroke above), and a flow outside [0, 1] is refused."""
    u = np.linspace(-0.03, 0.03, 7)
    pts = np.c_[np.zeros_like(u), u, np.zeros_like(u)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(u), 1))
    T, t = _stroke(-0.1, 0.1, v=0.2)
    full = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    T2, t2 = _stroke(-0.1, 0.1, v=0.1)
    half = simulate(T2, t2, np.full(len(t2), 0.5), pts, nrm, SET, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    np.testing.assert_allclose(half.thickness_um, full.thickness_um, rtol=1e-9)
    assert half.emitted_volume == pytest.approx(full.emitted_volume, rel=1e-9)
    with pytest.raises(PaintError, match="flow fractions"):
        simulate(T, t, np.full(len(t), 1.5), pts, nrm, SET, standoff=H, point_area=1e-6)


def test_transfer_efficiency_and_film_extremes():
    """Over a flat panel wider than the pattern: nothing misses, so deposited = emitted; the
    thinnest and thickest footprint points are found by hand."""
    T, t = _stroke(-0.1, 0.1)
    u = np.linspace(-0.05, 0.05, 41)
    x = np.linspace(-0.2, 0.2, 81)
    X, U = np.meshgrid(x, u)
    pts = np.c_[X.ravel(), U.ravel(), np.zeros(X.size)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    r = simulate(T, t, np.ones(len(t), bool), pts, nrm, SET, standoff=H, point_area=1e-4 * 0.005 / 0.005)
    assert r.transfer_efficiency == pytest.approx(r.deposited_volume / r.emitted_volume)
    ext = r.extremes()
    fp = np.flatnonzero(r.paintable)
    np.testing.assert_allclose(ext["thickest_xyz"], pts[fp[np.argmax(r.thickness_um[fp])]], atol=1e-4)
    np.testing.assert_allclose(ext["thinnest_xyz"], pts[fp[np.argmin(r.thickness_um[fp])]], atol=1e-4)
    assert ext["thinnest_um"] <= r.mean_thickness_um <= ext["thickest_um"]
    rep = r.to_report_dict()
    assert rep["transfer_efficiency"] == r.transfer_efficiency and rep["thickest_um"] == ext["thickest_um"]


def _segments_blocked(o: np.ndarray, p: np.ndarray, mesh: Mesh, tol: float) -> np.ndarray:
    """Möller-Trumbore in numpy: (M,) does the segment o -> p[m] meet a triangle more than ``tol`` before p[m]?"""
    v = mesh.vertices[mesh.triangles]
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]  # (F, 3)
    d = p - o
    dist = np.linalg.norm(d, axis=1)
    d = (d / dist[:, None])[:, None, :]  # (M, 1, 3)
    pv = np.cross(d, e2[None])  # (M, F, 3)
    det = np.einsum("fj,mfj->mf", e1, pv)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = o - v[:, 0]  # (F, 3)
    bu = np.einsum("fj,mfj->mf", tv, pv) * inv
    qv = np.cross(tv, e1)  # (F, 3)
    bv = np.einsum("mj,fj->mf", d[:, 0], qv) * inv
    t = np.einsum("fj,fj->f", e2, qv)[None] * inv
    hit = ok & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (t > 0) & (t < (dist - tol)[:, None])
    return hit.any(axis=1)


def test_film_with_shadows_equals_brute_force_within_tolerance():
    """The batched simulation against every point x every sub-step with the closed-form rate and an
    independent occlusion test: max |dT| <= 1e-6 x target (the documented tolerance; the two differ
    by round-off only)."""
    rng = np.random.default_rng(4)
    # a wavy height field z = f(x, y) as a mesh, a ridge across it that shadows part of it
    g = np.linspace(-0.12, 0.12, 25)
    X, Y = np.meshgrid(g, g)
    Z = 0.01 * np.sin(25 * X) * np.cos(15 * Y)
    Z[np.abs(Y - 0.025) < 0.006] += 0.08  # a ridge along the stroke
    verts = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    k = np.arange(24)
    a, b = (k[:, None] * 25 + k[None, :]).ravel(), (k[:, None] * 25 + k[None, :] + 1).ravel()
    tris = np.vstack([np.c_[a, b, a + 26], np.c_[a, a + 26, a + 25]])
    mesh = Mesh(vertices=verts, triangles=tris)
    # surface points: random points on random triangles, normals from the triangles (upward)
    f = rng.integers(0, len(tris), 1500)
    r1, r2 = rng.uniform(size=(2, len(f)))
    s1 = np.sqrt(r1)
    tv = verts[tris[f]]
    pts = (1 - s1)[:, None] * tv[:, 0] + (s1 * (1 - r2))[:, None] * tv[:, 1] + (s1 * r2)[:, None] * tv[:, 2]
    nrm = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1)[:, None] * np.sign(nrm[:, 2:3])
    # a tilting pass beside the ridge at ~the standoff
    T, t = _stroke(-0.1, 0.1, y=0.0, z=H + 0.01, n=30)
    for i, ang in enumerate(np.linspace(-0.3, 0.3, len(T))):
        c, s = math.cos(ang), math.sin(ang)
        T[i, :3, :3] = T[i, :3, :3] @ np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    spray = np.ones(len(t), bool)
    r = simulate(T, t, spray, pts, nrm, SET, standoff=H, mesh=mesh, point_area=1e-5, depth_tolerance=0.06)
    gun, rot, dt = substeps(T, t, spray, standoff=H, max_step=0.1 * SET.length / 2)
    m = make_model(SET)
    want = np.zeros(len(pts))
    blocked = 0
    for gk, rk, dk in zip(gun, rot, dt, strict=True):
        rate = m.surface_rate(pts, nrm, gk[None, :], rk[None, :, :], standoff=H)
        # the simulation visits points within its reach: the sphere around the aim point
        ea, eb = m.extent
        reach = math.hypot(0.06, max(ea, eb) * (H + 0.06) / H)
        rate[np.linalg.norm(pts - (gk + H * rk[:, 2]), axis=1) > reach] = 0.0
        lit = np.flatnonzero(rate > 0)
        hidden = lit[_segments_blocked(gk, pts[lit], mesh, 1e-3)]
        rate[hidden] = 0.0
        blocked += hidden.size
        want += rate * dk
    assert blocked > 100 and np.count_nonzero(want) > 300  # the ridge does shadow, the film is there
    assert np.max(np.abs(r.thickness_um - want)) <= 1e-6 * SET.target_thickness_um


def test_occlusion_scene_is_reused_for_the_same_mesh_only():
    from paintopt.paint import deposit

    v0, f0 = _rect(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    mesh = Mesh(vertices=v0, triangles=f0)
    same = Mesh(vertices=v0.copy(), triangles=f0.copy())
    moved = Mesh(vertices=v0 + [0.0, 0.0, 0.01], triangles=f0)
    assert deposit._scene(mesh) is deposit._scene(same)  # by content, not by object
    assert deposit._scene(moved) is not deposit._scene(mesh)

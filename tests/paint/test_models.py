"""Spray models against hand-evaluated formulas and numeric quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from paintopt.paint.models import DoubleBetaModel, GaussianModel, make_model, uniform_overlap
from paintopt.problem import SpraySettings

A, B, TMAX = 0.04, 0.02, 400.0


def hand_beta(u: float, w: float, b1: float, b2: float) -> float:
    """The double-beta formula written out directly (x across with a, y along with b)."""
    if u * u / A**2 + w * w / B**2 > 1.0:
        return 0.0
    k = 1.0 - u * u / A**2
    return TMAX * k ** (b1 - 1.0) * (1.0 - w * w / (B**2 * k)) ** (b2 - 1.0)


def test_rate_matches_hand_values():
    m = DoubleBetaModel(a=A, b=B, beta1=2.0, beta2=1.5, tmax=TMAX)
    # (0.02, 0.005): 400 * 0.75 * sqrt(1 - 0.0625 / 0.75) = 287.228...
    assert m.plane_rate(np.array(0.02), np.array(0.005)) == pytest.approx(
        300.0 * math.sqrt(1 - 0.0625 / 0.75), rel=1e-12
    )
    assert m.plane_rate(np.array(0.0), np.array(0.0)) == pytest.approx(TMAX)
    # outside the ellipse (inside the bounding box)
    assert m.plane_rate(np.array(0.039), np.array(0.015)) == 0.0
    assert m.plane_rate(np.array(0.05), np.array(0.0)) == 0.0
    rng = np.random.default_rng(1)
    u, w = rng.uniform(-A, A, 50), rng.uniform(-B, B, 50)
    for b1, b2 in ((2.0, 1.5), (3.0, 2.5), (1.0, 1.0)):
        m = DoubleBetaModel(a=A, b=B, beta1=b1, beta2=b2, tmax=TMAX)
        np.testing.assert_allclose(
            m.plane_rate(u, w), [hand_beta(x, y, b1, b2) for x, y in zip(u, w, strict=True)], rtol=1e-12
        )


@pytest.mark.parametrize("b1,b2", [(2.0, 1.5), (3.0, 2.0), (1.2, 1.0)])
def test_total_flux_vs_quadrature(b1, b2):
    m = DoubleBetaModel(a=A, b=B, beta1=b1, beta2=b2, tmax=TMAX)
    val, _ = integrate.dblquad(
        lambda w, u: hand_beta(u, w, b1, b2), -A, A, lambda u: -B * math.sqrt(max(0.0, 1 - u * u / A**2)),
        lambda u: B * math.sqrt(max(0.0, 1 - u * u / A**2)), epsabs=1e-12, epsrel=1e-9,
    )
    assert m.total_flux() == pytest.approx(val, rel=1e-6)


def test_gaussian_flux_and_profile_vs_quadrature():
    m = GaussianModel(sigma=0.02, tmax=TMAX)
    r = 3 * 0.02
    val, _ = integrate.dblquad(lambda w, u: TMAX * math.exp(-(u * u + w * w) / (2 * 0.02**2)), -r, r,
                               lambda u: -math.sqrt(r * r - u * u), lambda u: math.sqrt(r * r - u * u))
    assert m.total_flux() == pytest.approx(val, rel=1e-6)
    for u in (0.0, 0.015, 0.05):
        h = math.sqrt(r * r - u * u)
        num, _ = integrate.quad(lambda w, u: TMAX * math.exp(-(u * u + w * w) / (2 * 0.02**2)), -h, h, args=(u,))
        assert m.stroke_profile(np.array(u), 0.25) == pytest.approx(num / 0.25, rel=1e-8)


def test_stroke_profile_vs_quadrature():
    m = DoubleBetaModel(a=A, b=B, beta1=2.0, beta2=1.5, tmax=TMAX)
    for u in (0.0, 0.01, 0.03, 0.0399):
        h = B * math.sqrt(1 - u * u / A**2)
        num, _ = integrate.quad(lambda w, u: hand_beta(u, w, 2.0, 1.5), -h, h, args=(u,), epsabs=1e-12)
        assert m.stroke_profile(np.array(u), 0.2) == pytest.approx(num / 0.2, rel=1e-7)


def _frame(axis: np.ndarray, travel: np.ndarray) -> np.ndarray:
    z = axis / np.linalg.norm(axis)
    x = travel - travel @ z * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def test_tilted_plane_corrections_vs_formula():
    h = 0.15
    m = DoubleBetaModel(a=A, b=B, beta1=2.0, beta2=1.5, tmax=TMAX)
    gun = np.array([0.1, -0.05, 0.4])
    R = _frame(np.array([0.2, 0.1, -1.0]), np.array([1.0, 0.0, 0.0]))
    # plane through the aim point, tilted 35 deg about an arbitrary axis
    c = gun + h * R[:, 2]
    n = np.array([math.sin(math.radians(35)), 0.0, math.cos(math.radians(35))])
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    rng = np.random.default_rng(3)
    st = rng.uniform(-0.04, 0.04, (40, 2))
    pts = c + st[:, :1] * e1 + st[:, 1:] * e2
    got = m.surface_rate(pts, np.tile(n, (len(pts), 1)), gun, R, standoff=h)
    for p, g in zip(pts, got, strict=True):
        gp = p - gun
        d = np.linalg.norm(gp)
        theta = math.acos(gp @ R[:, 2] / d)
        alpha = math.acos(-gp @ n / d)
        q = gun + gp * (h / (gp @ R[:, 2]))  # ray meets the standoff plane
        u, w = (q - gun) @ R[:, 1], (q - gun) @ R[:, 0]
        want = hand_beta(u, w, 2.0, 1.5) * h**2 * math.cos(alpha) / (d**2 * math.cos(theta) ** 3)
        assert g == pytest.approx(want, rel=1e-10, abs=1e-12)
    assert np.count_nonzero(got) > 10


def test_flux_conserved_on_tilted_plane():
    """All emitted paint lands on a large plane: the projection conserves volume."""
    h = 0.15
    m = DoubleBetaModel(a=A, b=B, beta1=2.0, beta2=1.5, tmax=TMAX)
    R = _frame(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    gun = np.zeros(3)
    ang = math.radians(40)
    n = np.array([0.0, math.sin(ang), math.cos(ang)])
    c = gun + 0.17 * R[:, 2]  # plane slightly beyond the standoff
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(n, e1)
    s = np.arange(-0.12, 0.12, 0.0004) + 0.0002
    S1, S2 = np.meshgrid(s, s)
    pts = c + S1.reshape(-1, 1) * e1 + S2.reshape(-1, 1) * e2
    rate = m.surface_rate(pts, np.tile(n, (len(pts), 1)), gun, R, standoff=h)
    assert rate.sum() * 0.0004**2 == pytest.approx(m.total_flux(), rel=5e-3)


def test_facing_away_and_behind_are_zero():
    m = GaussianModel(sigma=0.02, tmax=TMAX)
    R = _frame(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    p = np.array([[0.0, 0.0, -0.15], [0.01, 0.0, -0.15], [0.0, 0.0, 0.15]])
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    rate_up = m.surface_rate(p, np.tile(up, (3, 1)), np.zeros(3), R, standoff=0.15)
    rate_down = m.surface_rate(p, np.tile(down, (3, 1)), np.zeros(3), R, standoff=0.15)
    assert rate_up[0] == pytest.approx(TMAX) and rate_up[1] > 0
    assert np.all(rate_down == 0.0)
    assert rate_up[2] == 0.0  # behind the gun, facing it
    # a behind point whose normal faces the gun
    assert m.surface_rate(p[2:], np.tile(down, (1, 1)), np.zeros(3), R, standoff=0.15)[0] == 0.0


def test_long_axis_is_across_the_stroke():
    m = make_model(SpraySettings())
    R = _frame(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    n = np.tile([0.0, 0.0, 1.0], (2, 1))
    # 0.03 m along tcp y (across) is inside a = 0.04; along tcp x it is outside b = 0.02
    p = np.array([[0.0, 0.03, -0.15], [0.03, 0.0, -0.15]])
    r = m.surface_rate(p, n, np.zeros(3), R, standoff=0.15)
    assert r[0] > 0 and r[1] == 0


def test_uniform_overlap_beats_neighbours():
    ov, cov = uniform_overlap(2.0)
    assert 0.35 < ov < 0.43 and cov < 0.03

    def film_cov(o: float) -> float:  # direct sum of shifted closed-form profiles
        m = DoubleBetaModel(a=A, b=B, beta1=2.0, beta2=1.5, tmax=TMAX)
        d = 2 * A * (1 - o)
        u = np.linspace(0, d, 400, endpoint=False)
        f = sum(m.stroke_profile(u - k * d, 0.2) for k in range(-4, 5))
        return f.std() / f.mean()

    assert film_cov(ov) == pytest.approx(cov, rel=0.05)
    assert film_cov(ov) < film_cov(ov - 0.08) and film_cov(ov) < film_cov(ov + 0.08)

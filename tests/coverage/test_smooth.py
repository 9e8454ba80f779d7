"""The stroke-level axis and trace smoothers, against independent dense computations and
analytic arcs."""

from __future__ import annotations

import numpy as np

from paintopt.coverage.smooth import edge_weights, rate_limit, smooth_axis, smooth_points, whittaker


def _dense_whittaker(y, w, lam, mu):
    """The same functional, its normal equations built from explicit difference matrices."""
    n = len(y)
    d2 = np.diff(np.eye(n), 2, axis=0)
    e = np.zeros((2, n))
    e[0, :2] = (-1, 1)
    e[1, -2:] = (-1, 1)
    a = np.diag(w) + lam * d2.T @ d2 + e.T @ np.diag(mu) @ e
    return np.linalg.solve(a, w[:, None] * y)


def test_whittaker_matches_dense_normal_equations():
    rng = np.random.default_rng(3)
    for n in (2, 3, 5, 40):
        y = rng.standard_normal((n, 3))
        w = rng.uniform(0.0, 1.0, n)
        w[0] = 1.0
        w[-1] = 0.5
        for mu in ((0.0, 0.0), (7.0, 0.0), (3.0, 11.0)):
            assert np.allclose(whittaker(y, w, lam=2.5, mu=mu), _dense_whittaker(y, w, 2.5, np.array(mu)))


def test_whittaker_keeps_linear_trends():
    s = np.linspace(0.0, 1.0, 30)
    y = np.stack([2 * s - 1, 0.5 + 0 * s, -3 * s], axis=1)
    w = np.linspace(0.1, 1.0, 30)
    assert np.allclose(whittaker(y, w, lam=1e4), y)


def test_rate_limit_caps_turn_and_keeps_slow_parts():
    ang = np.radians(np.r_[np.zeros(10), 30.0, 30.0 + np.arange(1, 41) * 0.5])  # one 30 deg jump
    z = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], axis=1)
    cap = np.radians(2.0)
    out = rate_limit(z, cap)
    turn = np.arccos(np.clip((out[1:] * out[:-1]).sum(axis=1), -1, 1))
    assert turn.max() <= cap + 1e-12
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0)
    # far from the jump the input already obeyed the cap and stays as it was
    assert np.allclose(out[:2], z[:2]) and np.allclose(out[-2:], z[-2:], atol=1e-12)
    assert np.allclose(rate_limit(z[-20:], cap), z[-20:])


def test_edge_weights_ramp_from_ends_and_gaps():
    inside = np.ones(21, bool)
    inside[10] = False  # a gap sprayed over
    w = edge_weights(inside, 0.01, 0.03)
    assert w[0] == w[-1] == w[10] == w.min() and w.min() > 0
    assert np.isclose(w[3], 1.0) and np.isclose(w[7], 1.0)
    assert np.all(np.diff(w[:4]) > 0) and w[1] < w[2] < w[3]


def test_smooth_axis_on_an_arc_with_a_bent_edge():
    """Axis turning at 2 deg/cm on the part (a cylinder along the stroke), the scanned normal bent
    40, 20, 8 deg toward the wall at one edge, noise elsewhere; 3 lead points each side."""
    rng = np.random.default_rng(0)
    step, k = 0.01, 3
    m = 40
    th = np.radians(2.0) * np.arange(m)  # the true turn along the part [rad]
    true = np.stack([np.sin(th), np.zeros(m), np.cos(th)], axis=1)
    meas = true + 0.01 * rng.standard_normal(true.shape)
    for i, bend in enumerate((40.0, 20.0, 8.0)):
        b = th[i] - np.radians(bend)
        meas[i] = (np.sin(b), 0.0, np.cos(b))
    meas /= np.linalg.norm(meas, axis=1, keepdims=True)
    n_all = np.concatenate([np.repeat(meas[:1], k, 0), meas, np.repeat(meas[-1:], k, 0)])
    weight = np.concatenate([np.zeros(k), edge_weights(np.ones(m, bool), step, 0.03), np.zeros(k)])
    z = smooth_axis(n_all, weight, step=step, smoothing=0.03, max_turn_rate=np.radians(500.0))
    on = z[k : k + m]
    err = np.degrees(np.arccos(np.clip((on * true).sum(axis=1), -1, 1)))
    assert err.max() <= 1.5, err
    assert np.median(err) <= 0.5
    turn = np.degrees(np.arccos(np.clip((z[1:] * z[:-1]).sum(axis=1), -1, 1)))
    # smooth: the turn changes by little from step to step, also through the part's edges into
    # the leads, which carry the edge's turn on
    assert np.abs(np.diff(turn)).max() <= 0.35, np.diff(turn)
    assert abs(turn[0] - 2.0) < 0.5 and abs(turn[-1] - 2.0) < 0.5, turn


def test_smooth_points_drops_an_edge_outlier_and_keeps_curvature():
    step = 0.01
    s = np.arange(30) * step
    r = 0.2  # a circular arc, radius 0.2 m
    p = np.stack([r * np.sin(s / r), np.zeros_like(s), r * np.cos(s / r)], axis=1)
    bad = p.copy()
    bad[0, 2] -= 0.005  # the fit at the edge pulled 5 mm toward the wall
    out = smooth_points(bad, np.ones(30), step=step, smoothing=step)
    err = np.linalg.norm(out - p, axis=1)
    assert err[0] <= 1e-3 and err[1:].max() <= 3.5e-4, err


def test_penalty_bands_match_explicit_difference_matrices():
    """The banded ``lam D^T D`` (+ end terms), built band by band, against the dense product of
    explicit k-th difference matrices, for orders 1-3 and short strokes (n <= order included)."""
    from paintopt.coverage.smooth import _penalty_bands

    for order in (1, 2, 3):
        for n in (1, 2, 3, 4, 5, 9, 31):
            for mu in ((0.0, 0.0), (4.0, 0.0), (0.0, 2.5), (1.5, 7.0)):
                dense = np.zeros((n, n))
                if n > order:
                    d = np.diff(np.eye(n), order, axis=0)
                    dense += 3.7 * d.T @ d
                if n >= 2:
                    e = np.zeros((2, n))
                    e[0, :2] = (-1, 1)
                    e[1, -2:] = (-1, 1)
                    dense += e.T @ np.diag(mu) @ e
                ab = _penalty_bands(n, 3.7, mu, order)
                for u in range(min(order, n - 1) + 1):
                    assert np.allclose(ab[order - u, u:], np.diagonal(dense, u)), (order, n, mu, u)
                assert not ab[: order - min(order, n - 1)].any()  # bands beyond the matrix stay empty


def test_whittaker_on_a_long_stroke_keeps_a_quadratic_arc():
    """50,000 samples (a 0.2 mm spacing over 10 m): the banded solve is linear in n (the dense
    normal equations would need 20 GB); a parabola passes order-2 smoothing almost unchanged
    (its second differences are constant, the penalty only shifts it at the two ends)."""
    n = 50_000
    s = np.linspace(-1.0, 1.0, n)
    y = np.stack([s, 0.5 * s**2, np.ones(n)], axis=1)
    out = whittaker(y, np.ones(n), lam=1e2)
    assert np.abs(out - y)[1000:-1000].max() < 1e-9
    assert np.abs(out - y).max() < 1e-6


def test_rate_limit_equals_the_plain_forward_backward_passes():
    """The fast path (skip to the first pair over the cap) against the textbook two full passes."""

    def plain(z, cap):
        z = z.copy()
        lim = np.broadcast_to(cap, (len(z) - 1,))

        def toward(a, b, c):
            ang = np.arccos(np.clip(a @ b, -1, 1))
            if ang <= c:
                return b
            perp = b - (a @ b) * a
            perp /= np.linalg.norm(perp)
            return np.cos(c) * a + np.sin(c) * perp

        for i in range(1, len(z)):
            z[i] = toward(z[i - 1], z[i], lim[i - 1])
        for i in range(len(z) - 2, -1, -1):
            z[i] = toward(z[i + 1], z[i], lim[i])
        return z

    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(2, 50))
        z = rng.standard_normal((n, 3)) * (0.02 if trial % 3 == 0 else 0.2) + [0.0, 0.0, 1.0]
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        cap = rng.uniform(0.02, 0.3, n - 1) if trial % 2 else float(rng.uniform(0.02, 0.3))
        assert np.allclose(rate_limit(z, cap), plain(z, cap), atol=1e-12), trial


def test_nozzle_speed_ratio_over_convex_and_concave_arcs():
    from paintopt.coverage.smooth import nozzle_speed_ratio

    h = 0.15
    phi = np.linspace(0.0, 0.6, 40)
    for radius in (0.05, 0.1, 0.3):
        out = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)  # outward from the centre
        spots = radius * out
        # convex: the gun outside, spraying toward the centre; concave: inside, spraying outward
        np.testing.assert_allclose(nozzle_speed_ratio(spots, -out, h), (radius + h) / radius, rtol=1e-9)
        np.testing.assert_allclose(nozzle_speed_ratio(spots, out, h), abs(radius - h) / radius, rtol=1e-9)
    line = np.stack([np.linspace(0, 0.3, 10), np.zeros(10), np.zeros(10)], axis=1)
    np.testing.assert_allclose(nozzle_speed_ratio(line, np.tile([0.0, 0.0, -1.0], (10, 1)), h), 1.0)

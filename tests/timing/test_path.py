"""The joint spline: interpolates, C1 at spray switches, runs found right."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.timing.path import build_joint_spline, spray_runs


def test_spray_runs():
    assert spray_runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert spray_runs(np.zeros(3, bool)) == []


def test_spline_interpolates_and_is_c1_at_switches():
    rng = np.random.default_rng(0)
    M = 30
    q = np.cumsum(rng.normal(scale=0.05, size=(M, 6)), axis=0)
    tcp = np.cumsum(np.abs(rng.normal(scale=0.01, size=(M, 3))), axis=0)
    spray = np.zeros(M, bool)
    spray[6:15] = True
    spray[20:27] = True
    sp = build_joint_spline(q, tcp, spray)
    assert np.allclose(sp(sp.ss), q, atol=1e-12)
    assert sp.runs == [(5, 14), (19, 26)]
    for k in (5, 14, 19, 26):
        # each piece's own derivative just left and right of the knot
        s = sp.ss[k]
        left, right = sp(s - 1e-11, 1), sp(s + 1e-11, 1)
        assert np.allclose(left, right, atol=1e-6), k
    # the parameter is the mixed-metric chord length
    step = np.sqrt(np.sum(np.diff(tcp, axis=0) ** 2, 1) + 0.01 * np.sum(np.diff(q, axis=0) ** 2, 1))
    assert np.allclose(np.diff(sp.ss), step)
    assert sp.spray_at(np.array([sp.ss[5], sp.ss[10], sp.ss[14], sp.ss[16]])).tolist() == [True, True, False, False]


def test_dense_noisy_run_is_thinned_not_interpolated():
    """0.2 mm waypoints of a smooth joint curve with 1e-5 rad noise: the spline keeps waypoints
    ~THIN_DS apart, follows the true curve to the noise level, and its curvature is the true
    one (interpolating every noisy waypoint gives |q''| ~ noise / ds^2 = 250 rad/m^2)."""
    from scipy.interpolate import CubicSpline

    from paintopt.timing.path import THIN_DS

    rng = np.random.default_rng(1)
    s_true = np.linspace(0.0, 0.3, 1501)  # 0.2 mm apart
    amp, k = np.array([0.3, -0.2, 0.1, 0.4, 0.05, -0.3]), 10.0
    q_true = amp * np.sin(k * s_true[:, None]) + 0.5 * s_true[:, None]
    noisy = q_true + rng.normal(scale=1e-5, size=q_true.shape)
    line = np.stack([np.zeros_like(s_true), s_true, np.zeros_like(s_true)], axis=1)  # 0.2 mm TCP steps
    # spray-off approach and retreat 5 cm away around the run, a lead-out at the end (spray, no hold)
    q = np.vstack([noisy[:1] - 0.05, noisy, noisy[-1:] + 0.05])
    tcp = np.vstack([line[:1] + [0, 0, 0.05], line, line[-1:] + [0, 0, 0.05]])
    M = len(q)
    spray = np.zeros(M, bool)
    spray[2 : M - 1] = True
    hold = spray.copy()
    hold[M - 101 : M - 1] = False  # the last 100 motions: lead-out
    sp = build_joint_spline(q, tcp, spray, hold)
    assert sp.runs == [(1, M - 2)] or sp.runs[0][0] == 1
    assert len(sp.ss) < 0.1 * M  # thinned
    inner = np.diff(sp.ss)[2:-2]
    assert np.median(inner) == pytest.approx(THIN_DS, rel=0.15) and inner.min() > 0.4 * THIN_DS
    # kept: both ends, the approach / retreat waypoints and their neighbours, the hold switch
    for k_must in (0, 1, M - 102, M - 2, M - 1):
        assert k_must in sp.keep, k_must
    assert np.all(np.isin(sp.keep, np.arange(M)))
    assert len(sp.s_all) == M and np.allclose(sp.s_all[sp.keep], sp.ss)
    run = np.arange(1, M - 1)
    # against the noise-free curve at every waypoint (kept or not), at its own s
    assert np.max(np.abs(sp(sp.s_all[run]) - q_true)) < 6e-5  # the noise is 1e-5 rad (6 sigma)
    # curvature: that of the noise-free waypoints interpolated on their own chord parameter
    step = np.sqrt(np.sum(np.diff(line, axis=0) ** 2, 1) + 0.01 * np.sum(np.diff(q_true, axis=0) ** 2, 1))
    ref = CubicSpline(np.concatenate([[0.0], np.cumsum(step)]), q_true)
    s_mid = sp.s_all[run][20:-20]
    q2_ref = ref(s_mid - sp.s_all[1], 2)
    assert np.max(np.abs(sp(s_mid, 2) - q2_ref)) < 0.15 * np.abs(q2_ref).max()
    # flags are those of the motions the kept intervals stand for
    k_sw = int(np.flatnonzero(sp.keep == M - 102)[0])
    assert sp.interval_hold[k_sw - 1] and not sp.interval_hold[k_sw] and sp.interval_spray[k_sw]
    # C1 at both spray switches
    for kk in (1, M - 2):
        s0 = sp.s_all[kk]
        assert np.allclose(sp(s0 - 1e-11, 1), sp(s0 + 1e-11, 1), atol=1e-6)


def test_sparse_run_still_interpolates():
    """Waypoints 1 cm apart are interpolated exactly (no fitting)."""
    s = np.linspace(0.0, 0.3, 31)
    q = np.sin(5 * s)[:, None] * np.ones(6)
    tcp = np.stack([np.zeros_like(s), s, np.zeros_like(s)], axis=1)
    spray = np.ones(len(s), bool)
    sp = build_joint_spline(q, tcp, spray)
    assert np.allclose(sp(sp.ss), q, atol=1e-12)
    assert np.allclose(sp.poly.x, sp.ss)

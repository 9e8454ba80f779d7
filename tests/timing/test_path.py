"""The joint spline: interpolates, C1 at spray switches, runs found right."""

from __future__ import annotations

import numpy as np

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

"""The speed / overlap tuner hits the target on a flat raster."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.paint import simulate
from paintopt.paint.tuning import tune_overlap, tune_speed
from paintopt.problem import SpraySettings

H = 0.15


def test_tune_speed_hits_target(raster, grid):
    pts, nrm = grid(0.16, 0.12, 0.005)
    s0 = SpraySettings(target_thickness_um=35.0)

    def sim(s: SpraySettings):
        T, t, spray = raster(
            0.16, 0.12, z0=0.0, standoff=H, spacing=s.width * (1 - 0.39), speed=s.paint_speed, lead=0.03
        )
        return simulate(T, t, spray, pts, nrm, s, standoff=H, point_area=2.5e-5)

    res = tune_speed(s0, sim)
    assert res.old_speed == s0.paint_speed
    assert abs(res.new_mean_um / 35.0 - 1) < 0.02
    # an independent re-run at the returned speed
    assert sim(res.settings).mean_thickness_um == pytest.approx(35.0, rel=0.02)
    assert res.new_speed > res.old_speed  # less film wanted than the default gives: faster


def test_tune_overlap_prefers_the_uniform_overlap(raster, grid):
    pts, nrm = grid(0.2, 0.16, 0.005)

    def replan(ov: float, s: SpraySettings):
        T, t, spray = raster(0.2, 0.16, z0=0.0, standoff=H, spacing=s.width * (1 - ov), speed=s.paint_speed, lead=0.03)
        return simulate(T, t, spray, pts, nrm, s, standoff=H, point_area=2.5e-5)

    res = tune_overlap(SpraySettings(), replan, [0.2, 0.3, 0.39, 0.5])
    assert res.best_overlap == 0.39
    covs = {tr.overlap: tr.cov for tr in res.trials}
    assert covs[0.39] < min(covs[0.2], covs[0.3], covs[0.5])
    assert abs(res.speed.new_mean_um / 50.0 - 1) < 0.02


def test_analytic_film_matches_simulated_interior(raster, grid):
    from paintopt.paint.tuning import analytic_film

    s = SpraySettings()
    est = analytic_film(s, overlap=0.3)
    pts, nrm = grid(0.2, 0.2, 0.002)
    T, t, spray = raster(0.2, 0.2, z0=0.0, standoff=H, spacing=est.spacing, speed=s.paint_speed, lead=0.03)
    r = simulate(T, t, spray, pts, nrm, s, standoff=H, point_area=4e-6)
    # interior: |y| < one spacing around the middle stroke (5 strokes, one on y = 0): two whole periods
    assert T[0, 1, 3] == pytest.approx(-2 * est.spacing)
    inner = (np.abs(pts[:, 0]) < 0.05) & (np.abs(pts[:, 1]) < est.spacing - 1e-9)
    th = r.thickness_um[inner]
    assert th.mean() == pytest.approx(est.mean_um, rel=0.01)
    assert th.std() / th.mean() == pytest.approx(est.cov, abs=0.01)
    assert est.speed_for_target == pytest.approx(s.paint_speed * est.mean_um / s.target_thickness_um)

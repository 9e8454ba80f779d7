"""Scaling fits: slopes of synthetic power laws, naming the super-linear stage."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.bench.scaling import (
    SUPERLINEAR_SLOPE,
    analyse,
    fit_loglog,
    resolution_for_rays,
    stage_fits,
    superlinear_stages,
)


def test_fit_recovers_power_law_exponent():
    n = np.array([250, 500, 1000, 2000, 4000, 8000, 16000], float)
    for k in (0.5, 1.0, 1.5, 2.0):
        f = fit_loglog(n, 3e-6 * n**k)
        assert f["slope"] == pytest.approx(k, abs=1e-9)
        assert f["intercept"] == pytest.approx(np.log(3e-6), abs=1e-9)
        assert f["r2"] == pytest.approx(1.0)


def test_fit_drops_bad_points_and_needs_two():
    f = fit_loglog([10, 100, 1000, 1e4], [1e-3, np.nan, 0.0, 1.0])  # only (10, 1e-3) and (1e4, 1) are usable
    assert f["n"] == 2
    assert f["slope"] == pytest.approx(1.0)
    assert fit_loglog([10], [1.0])["slope"] is None


def test_stage_fits_names_the_superlinear_stage():
    rng = np.random.default_rng(0)
    n = np.array([250, 500, 1000, 2000, 4000, 8000, 16000], float)
    noise = lambda: np.exp(rng.normal(0, 0.03, n.size))  # 3 % timing noise
    times = {
        "linear": 2e-4 * n * noise(),
        # fixed cost dominating the small sizes, linear above: not super-linear
        "fixed_plus_linear": (0.5 + 1e-5 * n) * noise(),
        "nlogn": 1e-5 * n * np.log(n) * noise(),
        "quadratic": 1e-8 * n**2 * noise(),
        "constant": 0.01 * noise(),
    }
    fits = stage_fits(n, times)
    assert superlinear_stages(fits) == ["quadratic"]
    assert fits["quadratic"]["judged_slope"] == pytest.approx(2.0, abs=0.1)
    assert fits["fixed_plus_linear"]["judged_slope"] < SUPERLINEAR_SLOPE
    assert fits["linear"]["judged_slope"] == pytest.approx(1.0, abs=0.1)
    # n log n grows faster than n but at these sizes its local slope is 1 + 1/ln n ~ 1.1
    assert 1.0 < fits["nlogn"]["judged_slope"] < SUPERLINEAR_SLOPE
    # the full-range slope of fixed + linear is well below 1, the upper half shows the growth
    assert fits["fixed_plus_linear"]["slope"] < fits["fixed_plus_linear"]["slope_upper"]


def test_growth_that_levels_off_is_still_named():
    # steep at small sizes, flat at the large ones (e.g. a neighbour count that saturates)
    n = np.array([1e4, 3e4, 1e5, 2.5e5, 5e5, 1e6])
    t = np.array([0.09, 0.27, 1.05, 8.3, 16.0, 12.5])
    f = stage_fits(n, {"normals": t})["normals"]
    assert f["slope_upper"] < 1.0 < SUPERLINEAR_SLOPE < f["slope"]
    assert f["superlinear"] and f["judged_slope"] == f["slope"]


def test_stage_fits_sorts_sizes():
    n = np.array([4000, 250, 1000, 16000, 500], float)
    fits = stage_fits(n, {"cubic": n**3})
    assert fits["cubic"]["slope_upper"] == pytest.approx(3.0)


@pytest.mark.parametrize("rays", [10_000, 250_000, 1_000_000])
def test_resolution_for_rays_matches_the_lidar_grid(rays):
    from paintopt.problem import Sensor
    from paintopt.scan.lidar import ray_grid

    fov = (60.0, 45.0)
    r = resolution_for_rays(fov, rays)
    d, _, _ = ray_grid(Sensor(fov_deg=fov, resolution_deg=(r, r)))
    assert abs(d.shape[0] * d.shape[1] - rays) / rays < 0.01


def test_analyse_on_synthetic_rows():
    def row(size_key, n, times, **kw):
        return {"status": "ok", size_key: n, "times_s": {k: {"median": v} for k, v in times.items()}, **kw}

    sizes = [10_000, 100_000, 1_000_000]
    cloud = [row("rays", n, {"raycast": 1e-6 * n, "preprocess": 1e-6 * n, "normals": 1e-11 * n**2,
                             "scan": 2e-6 * n, "path": 0.1}, peak_rss_mb=100 + n / 1000) for n in sizes]
    wsizes = [250, 500, 1000, 2000, 4000]
    wp = [row("waypoints", n, {"path": 1e-4 * n, "ik": 3e-4 * n, "solve": 4e-4 * n}) for n in wsizes]
    wp.append({"status": "failed", "error": "timed out", "target_waypoints": 8000})
    out = analyse({"cloud": {"rows": cloud, "voxel_size": None}, "waypoints": {"rows": wp}})
    assert out["superlinear"]["cloud"] == ["normals"]
    assert out["superlinear"]["waypoints"] == []
    assert out["solve_fit_250_4000"]["slope"] == pytest.approx(1.0)
    assert out["memory_largest_scan"] == {"rays": 1_000_000, "peak_rss_mb": 1100.0, "voxel_size": None}
    assert out["memory_1m_default"] is None


def test_solve_fit_counts_only_validated_sizes():
    def row(n, t, validated):
        return {"status": "ok", "waypoints": n, "validated": validated,
                "times_s": {"solve": {"median": t}, "path": {"median": 1e-4 * n}}}

    # a size whose trajectory failed validation is not "solved", whatever its time
    wp = [row(250, 0.25, True), row(1000, 1.0, True), row(4000, 4.0, True), row(2000, 100.0, False)]
    out = analyse({"cloud": {"rows": [], "voxel_size": None}, "waypoints": {"rows": wp}})
    assert out["solve_fit_250_4000"]["n"] == 3
    assert out["solve_fit_250_4000"]["slope"] == pytest.approx(1.0)

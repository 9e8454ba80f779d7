"""The film-in-the-loop speed profile: the linear film model against the deposition code, the
bounded least squares, the retimed speed profile, and whole solves (slow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.paint.deposit import simulate, trajectory_valve_poses
from paintopt.paint.optimize import MIN_SCALE, film_matrix, solve_dwell, stroke_knots
from paintopt.paint.stage import PaintSurface
from paintopt.problem import LimitSettings, SpraySettings
from paintopt.timing import time_parameterize
from tests.timing.conftest import raster

ROOT = Path(__file__).resolve().parents[2]
SPRAY = SpraySettings(paint_speed=0.1, flow="constant", trigger_on_s=0.0, trigger_off_s=0.0)


@pytest.fixture(scope="module")
def panel(ur5):
    """Three strokes 6 cm apart over a 0.3 m x 0.14 m panel at z = 0 (the tool path's standoff
    below the TCP), timed at the paint speed, with its surface samples."""
    tp, jp = raster(ur5, n_strokes=3, length=0.3, pitch=0.05, spray_lead=True)
    tr = time_parameterize(jp, tp, ur5, LimitSettings(), SPRAY)
    gx, gy = np.meshgrid(np.arange(-0.58, -0.42 + 1e-9, 0.004), np.arange(-0.15, 0.15 + 1e-9, 0.004))
    pts = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    surface = PaintSurface(pts, nrm, np.full(len(pts), 0.004**2), None, "part")
    return tp, jp, tr, surface


def _simulate(poses, t, flow, surface, standoff):
    return simulate(poses, t, flow, surface.points, surface.normals, SPRAY, standoff=standoff,
                    point_area=surface.area, shadows=False)


def test_linear_model_matches_the_deposition_code(ur5, panel):
    tp, _, tr, surface = panel
    knots = stroke_knots(tp, tr.waypoint_time, spacing=0.04, offset=0.0)
    assert len(knots.strokes) == 3 and len(knots) >= 3 * 8
    d0 = np.ones(len(knots))
    A, b = film_matrix(tr, ur5, surface, knots, d0, SPRAY, standoff=tp.standoff, shadows=False)
    poses, t, flow = trajectory_valve_poses(tr, ur5, SPRAY)
    now = _simulate(poses, t, flow, surface, tp.standoff).thickness_um
    assert now.max() > 20.0
    np.testing.assert_allclose(A @ d0 + b, now, rtol=1e-9, atol=1e-9 * now.max())
    # every stroke at half the speed: the same poses at twice the times, twice the film
    slow = _simulate(poses, 2.0 * t, flow, surface, tp.standoff).thickness_um
    np.testing.assert_allclose(slow, 2.0 * now, rtol=1e-9, atol=1e-9 * now.max())
    pred = A @ (2.0 * d0) + b
    # b is the paint laid off the strokes (nothing here but round-off at the run ends)
    assert np.abs(b).max() < 0.02 * now.max()
    np.testing.assert_allclose(pred, slow, atol=0.02 * slow.max())


def test_one_knot_scales_the_film_where_it_lies(ur5, panel):
    tp, _, tr, surface = panel
    knots = stroke_knots(tp, tr.waypoint_time, spacing=0.04, offset=0.0)
    d0 = np.ones(len(knots))
    A, b = film_matrix(tr, ur5, surface, knots, d0, SPRAY, standoff=tp.standoff, shadows=False)
    j = int(knots.first[1] + 3)  # a knot inside the middle stroke
    col = A[:, j].toarray().ravel()
    hit = col > 0.05 * col.max()
    # its film lies along the middle stroke (x = -0.5) near the knot, within the pattern
    centre = np.average(surface.points[hit], axis=0, weights=col[hit])
    assert abs(centre[0] + 0.5) < 0.01
    assert np.ptp(surface.points[hit, 1]) < 0.04 * 2 + 0.02


def test_bounded_least_squares_flattens_and_respects_bounds():
    # 1-D strip, 12 knots; hat columns of unit film; an edge where the film is thin
    from scipy import sparse

    from paintopt.paint.metrics import compute_metrics
    from paintopt.paint.optimize import StrokeKnots

    x = np.linspace(0.0, 1.0, 400)
    ks = np.linspace(0.0, 1.0, 12)
    cols = np.maximum(0.0, 1.0 - np.abs(x[:, None] - ks[None, :]) / (ks[1] - ks[0]))
    film0 = 50.0 * (1.0 - 0.4 * np.exp(-((x - 1.0) / 0.08) ** 2))  # thin towards x = 1
    A = sparse.csr_matrix(cols * film0[:, None])  # d = 1 gives film0
    b = np.zeros(len(x))
    pts = np.c_[x, np.zeros((len(x), 2))]
    res = compute_metrics(points=pts, normals=np.tile([0, 0, 1.0], (len(x), 1)), thickness_um=film0,
                          area=np.full(len(x), 1e-4), paintable=np.ones(len(x), bool), target_thickness_um=50.0,
                          emitted_volume=1.0, spray_time_s=1.0, n_samples=1, model="test")
    knots = StrokeKnots(stroke=np.zeros(12, int), s=ks, wp_stroke=np.zeros(2, int), wp_s=np.array([0.0, 1.0]),
                        first=np.array([0, 12]), strokes=np.array([0]))
    lo, hi = np.full(12, 0.5), np.full(12, 2.0)
    d = solve_dwell(A, b, res, lo, hi, np.ones(12), knots)
    assert np.all(d >= lo - 1e-12) and np.all(d <= hi + 1e-12)
    assert d[-1] > 1.5  # the thin end is slowed down (longer dwell)
    new = A @ d + b
    rms = lambda f: float(np.sqrt(np.mean((f - 50.0) ** 2)) / 50.0)  # noqa: E731  independent of film_rms
    assert rms(new) < 0.5 * rms(film0)
    # the bound binds: capping the dwell at 1.1 leaves the edge thinner than without the cap
    d_cap = solve_dwell(A, b, res, lo, np.full(12, 1.1), np.ones(12), knots)
    assert d_cap.max() <= 1.1 + 1e-12 and (A @ d_cap)[-1] < new[-1]


def test_speed_profile_is_followed_and_ones_is_todays_timing(ur5):
    from paintopt.validate import speed_share

    tp, jp = raster(ur5, n_strokes=2, length=0.3, pitch=0.05)
    spray = SpraySettings(paint_speed=0.1, flow="constant")
    base = time_parameterize(jp, tp, ur5, LimitSettings(), spray)
    same = time_parameterize(jp, tp, ur5, LimitSettings(), spray, speed_scale=np.ones(len(tp)))
    for a, b in ((base.t, same.t), (base.q, same.q), (base.qd, same.qd)):
        np.testing.assert_array_equal(a, b)
    # second stroke 30 % slower: its TCP speed (FK finite differences) follows
    scale = np.where(tp.stroke == 1, 0.7, 1.0)
    scale[tp.stroke < 0] = 1.0
    tr = time_parameterize(jp, tp, ur5, LimitSettings(), spray, speed_scale=scale)
    p = ur5.fk_batch(tr.q)[:, :3, 3]
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / tr.dt
    wt = tr.waypoint_time
    mine = np.flatnonzero((tp.stroke == 1) & tp.spray)
    mid = (tr.t[:-1] + tr.t[1:]) / 2
    inside = (mid > wt[mine[2]]) & (mid < wt[mine[-3]])
    assert np.median(v[inside]) == pytest.approx(0.07, rel=0.02)
    assert tr.duration > base.duration
    # the validator judges the speed against the profile when given it, else against the paint speed
    assert speed_share(tr, ur5, tp, paint_speed=0.1, reference="tcp", speed_scale=scale) > 0.95
    assert speed_share(tr, ur5, tp, paint_speed=0.1, reference="tcp") < 0.7


def test_bad_speed_scale_is_a_timing_error(ur5):
    from paintopt.exceptions import TimingError

    tp, jp = raster(ur5, n_strokes=2)
    with pytest.raises(TimingError, match="speed_scale"):
        time_parameterize(jp, tp, ur5, LimitSettings(), SPRAY, speed_scale=np.zeros(len(tp)))
    with pytest.raises(TimingError, match="speed_scale"):
        time_parameterize(jp, tp, ur5, LimitSettings(), SPRAY, speed_scale=np.ones(3))


def _rms_faceable(res) -> float:
    m = res.faceable
    a, t = res.area[m], res.thickness_um[m]
    return float(np.sqrt(np.sum(a * (t - res.target_thickness_um) ** 2) / a.sum()) / res.target_thickness_um)


def _cov(res) -> float:
    m = res.paintable
    a, t = res.area[m], res.thickness_um[m]
    mean = np.sum(a * t) / a.sum()
    return float(np.sqrt(np.sum(a * (t - mean) ** 2) / a.sum()) / mean)


def _off(problem):
    return problem.model_copy(update={"spray": problem.spray.model_copy(update={"optimize": "off"})})


@pytest.mark.slow
def test_flat_panel_film_flatter_within_limits():
    from paintopt import pipeline
    from paintopt.problem import load_problem

    problem = load_problem(ROOT / "problems" / "flat_panel.yaml")
    assert problem.spray.optimize == "speed_profile"  # the default
    off = pipeline.run(_off(problem))
    on = pipeline.run(problem)
    assert off.speed_profile is None and "speed_profile" not in off.report
    assert on.speed_profile is not None and on.speed_profile["status"] == "optimized"
    assert on.report["speed_profile"]["status"] == "optimized" and "optimize" in on.timings_s
    assert on.ok and on.validation.ok
    # the independent figures: f (faceable, edges included) and cov both lower, coverage kept
    assert _rms_faceable(on.paint) < 0.9 * _rms_faceable(off.paint)
    assert _cov(on.paint) < _cov(off.paint)
    assert on.paint.coverage >= off.paint.coverage - 1e-9
    assert on.speed_profile["after"]["f"] == pytest.approx(_rms_faceable(on.paint), rel=1e-9)
    assert on.speed_profile["before"]["f"] == pytest.approx(_rms_faceable(off.paint), rel=1e-9)
    # the profile within its bounds, the joint limits by finite differences of the samples
    sc = on.speed_scale[np.isfinite(on.trajectory.waypoint_time) & (on.tool_path.stroke >= 0)]
    assert sc.min() >= MIN_SCALE - 1e-9 and sc.max() <= 2.0 + 1e-9 and np.ptp(sc) > 0.01
    tr, robot = on.trajectory, on.robot
    vlim = np.asarray(robot.velocity_limit) * problem.limits.velocity_scale
    alim = np.asarray(robot.acceleration_limit) * problem.limits.acceleration_scale
    assert np.all(np.abs(np.diff(tr.q, axis=0)) / tr.dt <= vlim * 1.001)
    assert np.all(np.abs(np.diff(tr.q, 2, axis=0)) / tr.dt**2 <= alim * 1.01)
    # the linear prediction of the accepted step is close to what the paint code simulated
    step = on.speed_profile["rounds"][0]["steps"][-1]
    assert step["predicted"]["f"] == pytest.approx(step["simulated"]["f"], rel=0.1)


@pytest.mark.slow
def test_off_is_the_constant_speed_solve():
    """``spray.optimize: off`` never runs the optimiser: the trajectory is the one timed at the
    paint speed (the same samples as timing the solve's joint path again)."""
    from paintopt import pipeline
    from paintopt.problem import load_problem

    problem = _off(load_problem(ROOT / "problems" / "flat_panel.yaml"))
    r = pipeline.run(problem)
    assert r.speed_profile is None and r.speed_scale is None and "optimize" not in r.timings_s
    again = time_parameterize(r.joint_path, r.tool_path, r.robot, problem.limits, problem.spray)
    np.testing.assert_array_equal(again.q, r.trajectory.q)

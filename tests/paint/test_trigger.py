"""Gun trigger lead / lag: the command leads the valve, the film starts and stops where the paint is wanted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.optimize import minimize_scalar

from paintopt.paint import simulate
from paintopt.paint.deposit import simulate_trajectory
from paintopt.paint.trigger import delay_samples, spray_command, valve_flow, valve_intervals
from paintopt.problem import SpraySettings
from paintopt.types import Trajectory

H = 0.15
V = 0.2
DT = 0.008


def test_command_leads_each_switch_by_the_rounded_delay():
    spray = np.zeros(100, bool)
    spray[30:60] = True
    spray[80:95] = True
    cmd = spray_command(spray, DT, trigger_on_s=0.04, trigger_off_s=0.016)
    want = np.zeros(100, bool)
    want[25:58] = True  # 0.04 s = 5 samples earlier on, 0.016 s = 2 samples earlier off
    want[75:93] = True
    np.testing.assert_array_equal(cmd, want)
    # 0.05 s is 6.25 samples: the nearest sample, 6
    assert delay_samples(0.05, DT) == 6 and delay_samples(0.052, DT) == 7 and delay_samples(0.0, DT) == 0
    np.testing.assert_array_equal(spray_command(spray, DT, trigger_on_s=0.0, trigger_off_s=0.0), spray)


def test_command_edge_cases_clip_merge_and_keep_a_sample():
    spray = np.zeros(40, bool)
    spray[2:10] = True  # needs its output 5 samples early: clipped to the start
    spray[12:14] = True  # 2-sample gap: led 5 samples on but only 2 off, the command runs merge
    cmd = spray_command(spray, DT, trigger_on_s=0.04, trigger_off_s=0.016)
    np.testing.assert_array_equal(np.flatnonzero(cmd), np.arange(0, 12))
    t = np.arange(40) * DT
    iv = valve_intervals(cmd, t, trigger_on_s=0.04, trigger_off_s=0.016)
    # opens late (output at t = 0, valve 0.04 s later), closes when the second run wanted it closed
    assert len(iv) == 1 and iv[0] == pytest.approx((0.04, 14 * DT))
    # one wanted sample, the lag 3 samples longer than the lead: one sample of command still
    one = np.zeros(40, bool)
    one[30] = True
    cmd = spray_command(one, DT, trigger_on_s=0.016, trigger_off_s=0.04)
    np.testing.assert_array_equal(np.flatnonzero(cmd), [28])
    (iv1,) = valve_intervals(cmd, t, trigger_on_s=0.016, trigger_off_s=0.04)
    assert iv1 == pytest.approx((30 * DT, 29 * DT + 0.04))


def _hand_rate(u: float, w: float, s: SpraySettings) -> float:
    """The double-beta plane rate written out from Balkan & Arikan (docs/problem-format.md#spray)."""
    a, b = s.width / 2, s.length / 2
    k = 1 - u * u / a**2
    if k <= 0 or u * u / a**2 + w * w / b**2 > 1:
        return 0.0
    return s.film_rate * k ** (s.beta1 - 1) * (1 - w * w / (b * b * k)) ** (s.beta2 - 1)


class _LineRobot:
    """A 'robot' whose one joint is the gun's x [m]: gun at (x, 0, H) pointing down, travelling +x."""

    def create_data(self):
        return None

    def fk_batch(self, q, data=None):
        q = np.asarray(q, dtype=float).reshape(-1, 1)
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, :3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        T[:, 0, 3], T[:, 2, 3] = q[:, 0], H
        return T


def _stroke_trajectory(x_on: float, x_off: float, *, spline: bool = True) -> Trajectory:
    """Constant speed V along x from -0.2 m, paint wanted (tr.spray) from the first sample at or past
    ``x_on`` to the first at or past ``x_off``."""
    t = np.arange(int(0.4 / V / DT) + 1) * DT
    x = -0.2 + V * t
    spray = (x >= x_on - 1e-12) & (x < x_off - 1e-12)
    z = np.zeros((len(t), 1))

    def spl(tt):
        tt = np.asarray(tt, dtype=float)
        return ((-0.2 + V * tt)[:, None], np.full((len(tt), 1), V), np.zeros((len(tt), 1)))

    return Trajectory(t=t, q=x[:, None], qd=z + V, qdd=z, spray=spray, dt=DT, waypoint_time=np.zeros(0),
                      spline=spl if spline else None)


def _film_edge(points_x: np.ndarray, film: np.ndarray, level: float, *, rising: bool) -> float:
    """x where the film crosses ``level`` (linear between samples), the first rise or the last fall."""
    above = film >= level
    i = int(np.argmax(above)) if rising else int(len(above) - 1 - np.argmax(above[::-1]))
    j = i - 1 if rising else i + 1
    return float(points_x[j] + (level - film[j]) * (points_x[i] - points_x[j]) / (film[i] - film[j]))


@pytest.mark.parametrize("lead,lag,spline", [(0.05, 0.05, True), (0.045, 0.07, True), (0.045, 0.07, False),
                                             (0.0, 0.0, True)])
def test_film_starts_and_stops_where_the_paint_is_wanted(lead, lag, spline):
    # spline False: a trajectory read from file, q between samples interpolated linearly
    s = SpraySettings(trigger_on_s=lead, trigger_off_s=lag)
    tr = _stroke_trajectory(-0.05, 0.06, spline=spline)
    on = np.flatnonzero(tr.spray)
    x_start, x_stop = float(tr.q[on[0], 0]), float(tr.q[on[-1] + 1, 0])  # where the wanted spray begins / ends
    xs = np.arange(-0.1, 0.11, 0.0005)
    pts = np.c_[xs, np.zeros_like(xs), np.zeros_like(xs)]
    nrm = np.tile([0.0, 0.0, 1.0], (len(xs), 1))
    r = simulate_trajectory(tr, _LineRobot(), pts, nrm, s, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    # a straight pass at V over a panel in the standoff plane: the steady film on the centreline is
    # (1/V) * integral of T(0, w) dw; the pattern is symmetric along w, so half of it is reached
    # exactly where the valve opened (and, at the far end, where it closed)
    b = s.length / 2
    steady = integrate.quad(lambda w: _hand_rate(0.0, w, s), -b, b)[0] / V
    assert r.thickness_um[len(xs) // 2] == pytest.approx(steady, rel=2e-3)
    rise = _film_edge(xs, r.thickness_um, steady / 2, rising=True)
    fall = _film_edge(xs, r.thickness_um, steady / 2, rising=False)
    assert abs(rise - x_start) < 1e-3 and abs(fall - x_stop) < 1e-3
    # the whole ramp, not only its midpoint: film at x = (1/V) * int_{-b}^{x - x_open} T(0, w) dw
    iv = valve_intervals(spray_command(tr.spray, DT, trigger_on_s=lead, trigger_off_s=lag), tr.t,
                         trigger_on_s=lead, trigger_off_s=lag)
    x_open = -0.2 + V * iv[0][0]
    for x in (x_open - 0.015, x_open - 0.005, x_open + 0.008):
        want = integrate.quad(lambda w: _hand_rate(0.0, w, s), -b, min(b, x - x_open))[0] / V
        got = np.interp(x, xs, r.thickness_um)
        assert got == pytest.approx(want, rel=0.02, abs=0.3)


def test_an_uncompensated_gun_paints_late_and_the_simulation_shows_it():
    # the valve opening trigger_on_s after the wanted flags switch: what a gun does when its output
    # is not led; the film edge then lands lead x V (10 mm) past the stroke's start
    s = SpraySettings(trigger_on_s=0.05, trigger_off_s=0.05)
    tr = _stroke_trajectory(-0.05, 0.06)
    x_start = float(tr.q[np.flatnonzero(tr.spray)[0], 0])
    iv = valve_intervals(tr.spray, tr.t, trigger_on_s=0.05, trigger_off_s=0.05)
    tt = np.union1d(tr.t, [x for pair in iv for x in pair])
    flow = np.zeros(len(tt))
    for a, b in iv:
        flow[(tt >= a - 1e-9) & (tt < b - 1e-9)] = 1.0
    xs = np.arange(-0.1, 0.11, 0.0005)
    pts, nrm = np.c_[xs, 0 * xs, 0 * xs], np.tile([0.0, 0.0, 1.0], (len(xs), 1))
    late = simulate(_LineRobot().fk_batch(-0.2 + V * tt), tt, flow, pts, nrm, s, standoff=H, point_area=1e-6,
                    max_step_fraction=0.02)
    led = simulate_trajectory(tr, _LineRobot(), pts, nrm, s, standoff=H, point_area=1e-6, max_step_fraction=0.02)
    half = float(led.thickness_um[len(xs) // 2]) / 2
    assert _film_edge(xs, late.thickness_um, half, rising=True) - x_start == pytest.approx(0.05 * V, abs=1e-3)
    assert abs(_film_edge(xs, led.thickness_um, half, rising=True) - x_start) < 1e-3


def test_zero_delays_simulate_the_flags_as_they_are():
    s0 = SpraySettings(trigger_on_s=0.0, trigger_off_s=0.0)
    tr = _stroke_trajectory(-0.05, 0.06, spline=False)
    tt, flow = valve_flow(tr.t, tr.spray, None, dt=DT, trigger_on_s=0.0, trigger_off_s=0.0)
    np.testing.assert_array_equal(tt, tr.t)
    np.testing.assert_array_equal(flow, tr.spray.astype(float))
    xs = np.arange(-0.1, 0.11, 0.002)
    pts, nrm = np.c_[xs, 0 * xs, 0 * xs], np.tile([0.0, 0.0, 1.0], (len(xs), 1))
    a = simulate_trajectory(tr, _LineRobot(), pts, nrm, s0, standoff=H, point_area=1e-6)
    b = simulate(_LineRobot().fk_batch(tr.q), tr.t, tr.spray, pts, nrm, s0, standoff=H, point_area=1e-6)
    np.testing.assert_array_equal(a.thickness_um, b.thickness_um)


def test_valve_flow_keeps_the_flow_setting_and_is_zero_while_closed():
    spray = np.zeros(50, bool)
    spray[20:30] = True
    flow = np.where(spray, 0.5, 0.0)
    t = np.arange(50) * DT
    tt, f = valve_flow(t, spray, flow, dt=DT, trigger_on_s=0.05, trigger_off_s=0.03)
    # output on at sample 14 (0.05 s -> 6 samples), valve open at 14 dt + 0.05; off at 26 -> closed 26 dt + 0.03
    t_open, t_close = 14 * DT + 0.05, 26 * DT + 0.03
    assert t_open in tt and t_close in tt
    held = np.diff(np.append(tt, tt[-1])) * f
    assert held.sum() == pytest.approx(0.5 * (t_close - t_open), rel=1e-9)
    assert np.all(f[(tt < t_open - 1e-12) | (tt >= t_close - 1e-12)] == 0.0)
    assert math.isclose(f[np.searchsorted(tt, t_open)], 0.5)


@pytest.mark.slow
def test_flat_panel_solve_paints_from_where_the_spray_is_wanted():
    """A whole solve of problems/flat_panel.yaml without lead-ins (the spray starts at the panel's
    edge) and the default trigger delays: the output leads every switch by round(0.05 / 0.008) = 6
    samples in the files and the program, and the film along a stroke's centre line rises like the
    pattern swept over it from where the trajectory's spray turns on (within 1 mm)."""
    import yaml

    from paintopt.export.urscript import urscript_servoj
    from paintopt.pipeline import run
    from paintopt.problem import PACKAGE_ROOT, parse_problem

    data = yaml.safe_load((PACKAGE_ROOT / "problems" / "flat_panel.yaml").read_text())
    data.setdefault("coverage", {}).update({"lead_in": 0.0, "lead_out": 0.0})
    # the paint speed held from the edge on (the film ramp of one speed), slow enough for every stroke
    data["spray"] = {"flow": "constant", "paint_speed": 0.1}
    # held at the spray spot: the gun still turns a little as a stroke starts, and the film follows the spot
    data["limits"] = {"speed_reference": "surface"}
    problem = parse_problem(data)
    s = problem.spray
    assert (s.trigger_on_s, s.trigger_off_s) == (0.05, 0.05)
    res = run(problem)
    tr = res.trajectory
    on = np.asarray(tr.spray, bool)
    cmd = spray_command(on, tr.dt, trigger_on_s=0.05, trigger_off_s=0.05)
    rises, falls = np.flatnonzero(~on[:-1] & on[1:]) + 1, np.flatnonzero(on[:-1] & ~on[1:]) + 1
    c_rises, c_falls = np.flatnonzero(~cmd[:-1] & cmd[1:]) + 1, np.flatnonzero(cmd[:-1] & ~cmd[1:]) + 1
    assert len(rises) >= 3
    np.testing.assert_array_equal(c_rises, rises - 6)
    np.testing.assert_array_equal(c_falls, falls - 6)
    lines = urscript_servoj(tr, s, robot=res.robot).splitlines()
    servo = [i for i, ln in enumerate(lines) if ln.strip().startswith("servoj(")]
    sample_of = {li: k for k, li in enumerate(servo)}
    do_on = [sample_of[i + 1] for i, ln in enumerate(lines) if ln.strip() == "set_standard_digital_out(0, True)"]
    assert do_on == list(c_rises)
    assert not res.strokes_left_out

    paint = res.paint
    top = paint.normals[:, 2] > 0.99
    gun_xy = res.robot.fk_batch(tr.q[on])[:, :2, 3]
    run_of = np.cumsum(np.r_[0, np.diff(on.astype(int)) > 0])[on]  # spray run of each spray-on sample

    def site(k: int):
        """The stroke starting at sample k: gun pose, direction, speed, and the panel points near
        its centre line from 5 mm before to 35 mm into it, if it runs straight along the
        pattern's length and no other stroke passes within the pattern's half-width of them
        (the outer strokes follow the scanned edge and wander)."""
        T = res.robot.fk_batch(tr.q[k : k + 41])
        spot = T[:, :3, 3] + problem.coverage.standoff * T[:, :3, 2]  # the spray spot on the panel
        d = spot[40] - spot[20]
        v = float(np.linalg.norm(d)) / (20 * tr.dt)
        d /= np.linalg.norm(d)
        axis = T[0, :3, 2]
        rel = paint.points - spot[0]
        along, side = rel @ d, rel @ np.cross(axis, d)
        near = top & (np.abs(side) < 0.006) & (along > -0.005) & (along < 0.035)
        others = gun_xy[run_of != run_of[np.searchsorted(np.flatnonzero(on), k)]]
        clear = near.any() and np.min(np.linalg.norm(others[:, None] - paint.points[near][None, :, :2], axis=2)) > (
            s.width / 2 + 0.002)
        straight = np.degrees(np.arccos(d @ T[0, :3, 0])) < 2.0
        return (straight and clear), T[0], v, along, side, near

    k = next(int(r) for r in rises if site(int(r))[0])
    _, T0, v, along, side, near = site(k)
    assert v == pytest.approx(s.paint_speed, rel=0.01)
    assert near.sum() > 10
    b = s.length / 2
    # valve open time as the simulation has it (output + lead), from the spray-on sample's time
    iv = valve_intervals(cmd, tr.t, trigger_on_s=0.05, trigger_off_s=0.05)
    t_open = min(iv, key=lambda x: abs(x[0] - tr.t[k]))[0]
    assert abs(t_open - tr.t[k]) <= tr.dt / 2

    def want(x, shift):
        u = side[near]
        return np.array([integrate.quad(lambda w, ui=ui: _hand_rate(ui, w, s), -b, min(b, xi - shift))[0] / v
                         if xi - shift > -b else 0.0 for xi, ui in zip(x, u, strict=True)])

    x = along[near]
    fit = minimize_scalar(lambda sh: float(np.sum((paint.thickness_um[near] - want(x, sh)) ** 2)),
                          bounds=(-0.01, 0.01), method="bounded")
    assert abs(fit.x) < 1e-3, fit.x  # the film's edge within 1 mm of the spray-on position
    steady = integrate.quad(lambda w: _hand_rate(0.0, w, s), -b, b)[0] / v
    assert np.max(np.abs(paint.thickness_um[near] - want(x, fit.x))) < 0.03 * steady

"""The validator against analytic trajectories and deliberately broken ones."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from paintopt.problem import CollisionSettings, LimitSettings, SpraySettings
from paintopt.validate import speed_share, trajectory_report, validate

Q0 = np.radians([0.0, -100.0, 100.0, -90.0, -90.0, 0.0])
A = np.radians([40.0, 10.0, -15.0, 5.0, 0.0, 20.0])


T = 2.0


def _tcp_speed_of_base_rotation(robot, omega):
    """TCP speed when only the base joint turns at omega: omega * distance from the base axis."""
    p = robot.fk(Q0)[:3, 3]
    base = robot.fk(Q0, "base")[:3, 3]
    return abs(omega) * math.hypot(p[0] - base[0], p[1] - base[1])


def test_clean_trajectory_passes(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    for spline in (True, False):
        tr, tp = H.make_trajectory(ur5, f, spline=spline)
        v = validate(tr, ur5, tp, LimitSettings(min_speed_share=0.0), SpraySettings())
        assert v.ok, v.failures
        assert v.joint_limit_violations == 0
        assert v.max_position_error < 5e-4 and v.max_axis_error_deg < 0.5  # chords of a curved path
        assert v.check("collision").skipped
        # the stated maxima are the analytic ones
        assert v.check("joint_velocity").value == pytest.approx((f.max_qd / ur5.velocity_limit).max(), rel=1e-3)


@pytest.mark.parametrize("kind", ["velocity", "acceleration"])
def test_joint_rate_limits_to_one_percent(H, ur5, kind):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    if kind == "velocity":
        scale = float((f.max_qd / ur5.velocity_limit).max())
        mk = lambda s: LimitSettings(velocity_scale=s, min_speed_share=0.0)
    else:
        scale = float((f.max_qdd / ur5.acceleration_limit).max())
        mk = lambda s: LimitSettings(acceleration_scale=s, min_speed_share=0.0)
    assert validate(tr, ur5, tp, mk(1.01 * scale), SpraySettings()).ok
    bad = validate(tr, ur5, tp, mk(0.99 * scale), SpraySettings())
    assert not bad.ok and not bad.check(f"joint_{kind}").passed
    assert bad.joint_limit_violations > 0
    assert any(m.startswith(f"joint_{kind}") for m in bad.failures)


def test_position_limit(H, ur5):
    q0 = Q0.copy()
    q0[2] = math.pi - 0.05  # the elbow runs past +pi
    f = H.Analytic(q0, np.array([0, 0, 0.2, 0, 0, 0]), np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    v = validate(tr, ur5, tp, LimitSettings(min_speed_share=0.0), SpraySettings())
    assert not v.check("joint_position").passed
    assert v.check("joint_position").value == pytest.approx(0.15, abs=1e-3)


def test_time_gap_and_jump(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f, spline=False)
    keep = np.ones(len(tr.t), bool)
    keep[100:104] = False  # 4 samples missing: a 40 ms gap
    gap = dataclasses.replace(tr, t=tr.t[keep], q=tr.q[keep], qd=tr.qd[keep], qdd=tr.qdd[keep], spray=tr.spray[keep])
    v = validate(gap, ur5, tp, LimitSettings(min_speed_share=0.0), SpraySettings())
    assert not v.check("time_grid").passed and "instead of 0.008" in v.check("time_grid").detail
    # the same samples relabelled on a uniform grid: the motion jumps, the rate check catches it
    jump = dataclasses.replace(gap, t=np.arange(len(gap.t)) * tr.dt)
    v = validate(jump, ur5, tp, LimitSettings(min_speed_share=0.0, acceleration_scale=1.0), SpraySettings())
    assert not v.ok and not v.check("joint_acceleration").passed


def test_nan_is_caught(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f, spline=False)
    q = tr.q.copy()
    q[50, 3] = np.nan
    v = validate(dataclasses.replace(tr, q=q), ur5, tp, LimitSettings(), SpraySettings())
    assert not v.ok and v.failures[0].startswith("finite")


def test_position_and_axis_error(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    poses = tp.poses.copy()
    poses[:, 2, 3] += 0.005  # targets 5 mm higher
    v = validate(tr, ur5, dataclasses.replace(tp, poses=poses), LimitSettings(min_speed_share=0.0), SpraySettings())
    assert not v.check("position_error").passed
    assert v.max_position_error == pytest.approx(0.005, abs=2e-4)
    rot = Rotation.from_rotvec(np.radians(3.0) * np.array([1.0, 0, 0])).as_matrix()
    poses = tp.poses.copy()
    poses[:, :3, :3] = poses[:, :3, :3] @ rot  # tilt every target axis by 3 deg
    v = validate(tr, ur5, dataclasses.replace(tp, poses=poses), LimitSettings(min_speed_share=0.0), SpraySettings())
    assert not v.check("axis_error").passed and v.check("position_error").passed
    assert v.max_axis_error_deg == pytest.approx(3.0, abs=0.01)


def test_spray_flag_mismatch(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    spray = tr.spray.copy()
    spray[100:120] = False
    v = validate(dataclasses.replace(tr, spray=spray), ur5, tp, LimitSettings(min_speed_share=0.0), SpraySettings())
    assert not v.check("spray_flags").passed and v.check("spray_flags").value == 20


def test_speed_share_of_base_rotation(ur5):
    """Base turns at omega for the first half, 2 omega for the second: 1/3 of the length at omega."""
    omega = 0.4
    n = 251
    dt = 0.008
    t = np.arange(n) * dt
    rate = np.where(t < t[-1] / 2, omega, 2 * omega)
    base = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])

    class Piecewise:
        def __call__(self, tt):
            tt = np.atleast_1d(tt)
            r = np.where(tt < t[-1] / 2, omega, 2 * omega)
            b = np.where(tt < t[-1] / 2, omega * tt, omega * t[-1] / 2 + 2 * omega * (tt - t[-1] / 2))
            q = np.tile(Q0, (len(tt), 1))
            q[:, 0] += b
            qd = np.zeros_like(q)
            qd[:, 0] = r
            return q, qd, np.zeros_like(q)

    f = Piecewise()
    q, qd, qdd = f(t)
    del base
    wt = np.linspace(0, t[-1], 11)
    poses = ur5.fk_batch(f(wt)[0])
    spray = np.ones(11, bool)
    spray[0] = False
    from paintopt.types import ToolPath, Trajectory

    tp = ToolPath(poses=poses, stroke=np.zeros(11, int), spray=spray, arc_length=np.zeros(11),
                  surface_point=np.full((11, 3), np.nan), surface_normal=np.full((11, 3), np.nan), standoff=0.15)
    tr = Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=np.ones(n, bool), dt=dt, waypoint_time=wt, spline=f)
    v0 = _tcp_speed_of_base_rotation(ur5, omega)
    assert speed_share(tr, ur5, tp, paint_speed=v0, tolerance=0.05) == pytest.approx(1 / 3, abs=0.01)
    assert speed_share(tr, ur5, tp, paint_speed=2 * v0, tolerance=0.05) == pytest.approx(2 / 3, abs=0.01)
    assert speed_share(tr, ur5, tp, paint_speed=1.5 * v0, tolerance=0.05) == 0.0
    # leads are left out of the share
    lead = np.zeros(11, bool)
    lead[6:] = True  # the fast half is lead-out
    tp_lead = dataclasses.replace(tp, lead=lead)
    assert speed_share(tr, ur5, tp_lead, paint_speed=v0, tolerance=0.05) == pytest.approx(1.0, abs=0.01)
    # with the flow halved on the slow half, speed / flow is 2 v0 all along: film on target throughout
    flowed = dataclasses.replace(tr, flow=np.where(t < t[-1] / 2, 0.5, 1.0))
    assert speed_share(flowed, ur5, tp, paint_speed=2 * v0, tolerance=0.05) == pytest.approx(1.0, abs=0.01)
    assert speed_share(flowed, ur5, tp, paint_speed=v0, tolerance=0.05) == 0.0
    # the validator refuses a flow below spray.min_flow while spraying, or above full flow
    lim = LimitSettings(min_speed_share=0.0)
    ok = validate(flowed, ur5, tp, lim, SpraySettings(paint_speed=2 * v0, min_flow=0.5))
    assert next(c for c in ok.checks if c.name == "flow").passed
    bad = validate(flowed, ur5, tp, lim, SpraySettings(paint_speed=2 * v0, min_flow=0.6))
    assert not next(c for c in bad.checks if c.name == "flow").passed
    over = validate(dataclasses.replace(tr, flow=np.full(n, 1.2)), ur5, tp, lim, SpraySettings())
    assert not next(c for c in over.checks if c.name == "flow").passed


def _world(robot, center, size):
    from paintopt.collision.geometry import box_obstacle
    from paintopt.collision.world import CollisionWorld

    pose = np.eye(4)
    pose[:3, 3] = center
    obs = [box_obstacle("block", "other", size=np.asarray(size), pose=pose)]
    return CollisionWorld(robot, obs, settings=CollisionSettings(margin=0.01, self_collision=False), standoff=0.15)


def test_collision_is_caught(H, ur5):
    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    mid = ur5.fk(f(T / 2)[0][0])[:3, 3]
    settings = LimitSettings(min_speed_share=0.0)
    hit = validate(tr, ur5, tp, settings, SpraySettings(), world=_world(ur5, mid, (0.05, 0.05, 0.05)))
    assert not hit.ok and not hit.check("collision").passed and hit.collisions > 0
    assert "block" in hit.check("collision").detail and hit.min_clearance < 0.0
    far = validate(tr, ur5, tp, settings, SpraySettings(), world=_world(ur5, (3.0, 3.0, 0.0), (0.1, 0.1, 0.1)))
    assert far.ok and far.collisions == 0 and far.min_clearance > 1.0
    rep = trajectory_report(tr, far)
    for key in (
        "joint_limit_violations",
        "collisions",
        "min_clearance_mm",
        "duration_s",
        "tcp_speed_within_tolerance",
        "tcp_speed_within_5pct",
        "max_position_error_mm",
        "max_axis_error_deg",
    ):
        assert key in rep
    assert rep["duration_s"] == pytest.approx(T) and rep["min_clearance_mm"] > 1000


def test_collision_count_matches_brute_force(H, ur5):
    """Skipping samples by the clearance bound finds every colliding dense sample."""
    from paintopt.validate.checks import densify

    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, tp = H.make_trajectory(ur5, f)
    world = _world(ur5, ur5.fk(f(0.3 * T)[0][0])[:3, 3], (0.08, 0.08, 0.08))
    v = validate(tr, ur5, tp, LimitSettings(min_speed_share=0.0), SpraySettings(), world=world)
    d = densify(tr, ur5)
    gaps = np.array([np.min(world.distances(q).clearance) for q in d.q])
    assert (gaps < 0).sum() > 0
    assert v.collisions == int((gaps < 0).sum())
    assert v.min_clearance >= np.min([np.min(world.distances(q).distance) for q in d.q]) - 1e-12


def test_pair_rates_bound_distance_changes(ur5):
    """|change of every pair distance| <= rates . |dq| for random small steps (self pairs too)."""
    from paintopt.collision.geometry import box_obstacle
    from paintopt.collision.world import CollisionWorld
    from paintopt.validate.checks import pair_rates

    pose = np.eye(4)
    pose[:3, 3] = ur5.fk(Q0)[:3, 3] + [0.0, 0.0, -0.2]
    obs = [box_obstacle("block", "other", size=np.array([0.3, 0.3, 0.05]), pose=pose)]
    world = CollisionWorld(ur5, obs, settings=CollisionSettings(margin=0.01, self_collision=True), standoff=0.15)
    w = pair_rates(ur5, world.pair_names)
    assert w.shape == (world.n_pairs, 6) and np.all(w >= 0)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(40):
        q = Q0 + rng.uniform(-0.8, 0.8, 6)
        dq = rng.normal(size=6) * 2e-3
        g0 = world.distances(q).distance
        g1 = world.distances(q + dq).distance
        bound = w @ np.abs(dq)
        assert np.all(np.abs(g1 - g0) <= bound + 1e-6)
        worst = max(worst, float(np.max(np.abs(g1 - g0) / np.maximum(bound, 1e-12))))
    assert worst > 0.2  # the bound is not vacuous


@pytest.mark.parametrize("self_collision", [False, True])
def test_pair_travel_bounds_distance_drops(ur5, self_collision):
    """FCL distance drops from any sample to any later one along random joint motions stay
    below the travel bound (self pairs too), and the bound is tighter than the joint-rate one."""
    from paintopt.collision.geometry import box_obstacle
    from paintopt.collision.world import CollisionWorld
    from paintopt.validate.checks import FCL_ABS_TOL, FCL_REL_TOL, pair_rates, pair_travel

    pose = np.eye(4)
    pose[:3, 3] = ur5.fk(Q0)[:3, 3] + [0.0, 0.0, -0.2]
    obs = [box_obstacle("block", "other", size=np.array([0.3, 0.3, 0.05]), pose=pose)]
    world = CollisionWorld(ur5, obs, settings=CollisionSettings(margin=0.01, self_collision=self_collision),
                           standoff=0.15)
    w = pair_rates(ur5, world.pair_names)
    rng = np.random.default_rng(5)
    gain = 0.0
    for _ in range(8):
        q0 = Q0 + rng.uniform(-0.8, 0.8, 6)
        # a curved motion: the bound must hold for non-straight paths too
        s = np.linspace(0.0, 1.0, 41)[:, None]
        qs = q0 + s * rng.normal(size=6) * 0.3 + np.sin(3 * s) * rng.normal(size=6) * 0.1
        g = np.array([world.distances(q).distance for q in qs])  # (41, P)
        cum = pair_travel(ur5, world.pair_names, qs)  # (P, 41)
        assert cum.shape == (world.n_pairs, 41) and np.all(np.diff(cum, axis=1) >= 0)
        # every (i, k > i): g[i] - g[k] <= cum[k] - cum[i] (+ FCL's distance error at i)
        drop = g[:, None, :] - g[None, :, :]  # (i, k, P)
        bound = (cum.T[None, :, :] - cum.T[:, None, :]) + FCL_REL_TOL * np.abs(g)[:, None, :] + FCL_ABS_TOL
        later = np.triu(np.ones((41, 41), bool), 1)
        assert np.all(drop[later] <= bound[later])
        static = np.cumsum(np.abs(np.diff(qs, axis=0)) @ w.T, axis=0)[-1]
        gain = max(gain, float(np.median(static / np.maximum(cum[:, -1], 1e-12))))
    assert gain > 1.3


def test_speed_share_reference_point(ur5):
    """Only wrist 2 turns: TCP and spray spot circle its axis at their own distances from it."""
    import pinocchio as pin

    from paintopt.types import ToolPath, Trajectory

    omega, n, dt, d = 0.5, 126, 0.008, 0.15
    t = np.arange(n) * dt
    rate = np.zeros(6)
    rate[4] = omega

    def f(tt):
        tt = np.atleast_1d(tt)
        return Q0 + np.outer(tt, rate), np.tile(rate, (len(tt), 1)), np.zeros((len(tt), 6))

    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, Q0)
    M5 = data.oMi[5]  # wrist_2_joint, axis = its local z
    o, a = M5.translation, M5.rotation[:, 2]
    T = ur5.fk(Q0)
    dist = lambda p: np.linalg.norm(np.cross(p - o, a))
    v_tcp, v_spot = omega * dist(T[:3, 3]), omega * dist(T[:3, 3] + d * T[:3, 2])
    assert abs(v_tcp - v_spot) > 0.1 * v_tcp  # the two differ on this motion
    wt = np.linspace(0, t[-1], 6)
    spray = np.ones(6, bool)
    spray[0] = False
    tp = ToolPath(poses=ur5.fk_batch(f(wt)[0]), stroke=np.zeros(6, int), spray=spray, arc_length=np.zeros(6),
                  surface_point=np.full((6, 3), np.nan), surface_normal=np.full((6, 3), np.nan), standoff=d)
    q, qd, qdd = f(t)
    tr = Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=np.ones(n, bool), dt=dt, waypoint_time=wt, spline=f)
    assert speed_share(tr, ur5, tp, paint_speed=v_tcp, tolerance=0.01, reference="tcp") == pytest.approx(1.0)
    assert speed_share(tr, ur5, tp, paint_speed=v_spot, tolerance=0.01, reference="surface") == pytest.approx(1.0)
    assert speed_share(tr, ur5, tp, paint_speed=v_tcp, tolerance=0.01, reference="surface") == 0.0


def test_densify_spacing_brute_force(H, ur5):
    """Every pair of dense neighbours is <= 1 mm TCP and <= 0.5 deg per joint apart (FK by
    Pinocchio), the samples are among the dense ones, and slow stretches get fewer samples."""
    from paintopt.validate.checks import DENSE_JOINT_STEP, DENSE_TCP_STEP, densify

    f = H.Analytic(Q0, A, np.zeros(6), T)
    tr, _ = H.make_trajectory(ur5, f)
    d = densify(tr, ur5)
    p = ur5.fk_batch(d.q)[:, :3, 3]
    assert np.allclose(d.tcp, ur5.fk_batch(d.q), atol=1e-12)
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() <= DENSE_TCP_STEP
    assert np.abs(np.diff(d.q, axis=0)).max() <= DENSE_JOINT_STEP
    assert np.all(np.diff(d.t) > 0) and d.t[0] == tr.t[0] and d.t[-1] == tr.t[-1]
    assert np.all(np.isin(tr.t, d.t))
    assert np.all(d.t >= tr.t[d.sample]) and np.all(d.t[:-1] < tr.t[np.minimum(d.sample[:-1] + 1, len(tr.t) - 1)])
    # the cosine profile is slow at both ends: fewer dense samples there than a uniform factor gives
    assert len(d.t) < 0.8 * ((len(tr.t) - 1) * d.factor + 1)


def test_spray_intervals_match_a_plain_loop():
    """Spray intervals (vectorised) against a waypoint-by-waypoint loop, with left-out waypoints
    (NaN times), leads and touching intervals."""
    from paintopt.types import ToolPath, Trajectory
    from paintopt.validate.checks import spray_intervals

    rng = np.random.default_rng(2)
    M = 400
    wt = np.cumsum(rng.uniform(0.01, 0.1, M))
    wt[rng.random(M) < 0.1] = np.nan
    spray = rng.random(M) < 0.6
    lead = rng.random(M) < 0.15
    tp = ToolPath(poses=np.tile(np.eye(4), (M, 1, 1)), stroke=np.zeros(M, int), spray=spray,
                  arc_length=np.arange(M, dtype=float), surface_point=np.full((M, 3), np.nan),
                  surface_normal=np.full((M, 3), np.nan), standoff=0.15, lead=lead)
    tr = Trajectory(t=np.zeros(1), q=np.zeros((1, 6)), qd=np.zeros((1, 6)), qdd=np.zeros((1, 6)),
                    spray=np.zeros(1, bool), dt=0.008, waypoint_time=wt)
    for on_part in (False, True):
        on = spray & ~lead & ~np.concatenate([[False], lead[:-1]]) if on_part else spray
        out, last = [], None
        for k in range(M):
            if not np.isfinite(wt[k]):
                continue
            if last is not None and on[last + 1 : k + 1].any() and wt[k] > wt[last]:
                if out and wt[last] <= out[-1][1] + 1e-12:
                    out[-1][1] = max(out[-1][1], wt[k])
                else:
                    out.append([wt[last], wt[k]])
            last = k
        got = spray_intervals(tr, tp, on_part=on_part)
        assert got.shape == (len(out), 2) and len(out) > 5
        assert np.allclose(got, np.array(out))

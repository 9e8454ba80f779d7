"""Pair screening: the bound is certified (never above the true FCL gap), checked by brute force."""

from __future__ import annotations

import numpy as np

from paintopt.collision.geometry import box_obstacle, table_obstacle
from paintopt.collision.world import CollisionWorld
from paintopt.ik.screen import REFRESH, PairScreen, element_reach
from paintopt.problem import CollisionSettings


def _world(robot) -> CollisionWorld:
    pose = np.eye(4)
    pose[:3, 3] = [0.45, 0.1, 0.55]
    obstacles = [
        table_obstacle(center_xy=(0.4, 0.0), size_xy=(1.1, 0.8), top_z=0.3, bottom_z=0.0),
        box_obstacle("box", "other", size=np.array([0.1, 0.2, 0.1]), pose=pose),
    ]
    return CollisionWorld(robot, obstacles, settings=CollisionSettings(self_collision=True), standoff=0.15)


def test_reach_bounds_the_element_lever_by_brute_force(ur5):
    """R_j >= |point - joint origin| for sampled configurations (element centres + radius)."""
    import pinocchio as pin

    reach = element_reach(ur5)
    assert reach is not None
    data = ur5.create_data()
    gdata = pin.GeometryData(ur5.collision_model)
    rng = np.random.default_rng(0)
    for q in rng.uniform(ur5.lower, ur5.upper, size=(200, ur5.nq)):
        pin.forwardKinematics(ur5.model, data, q)
        pin.updateGeometryPlacements(ur5.model, data, ur5.collision_model, gdata)
        for e, g in enumerate(ur5.collision_model.geometryObjects):
            for j in range(1, ur5.model.njoints):
                if reach[e, j - 1] > 0:
                    lever = np.linalg.norm(gdata.oMg[e].translation - data.oMi[j].translation)
                    assert lever <= reach[e, j - 1] + 1e-9


def test_bound_is_certified_against_fcl(ur5):
    world = _world(ur5)
    screen = PairScreen(ur5, world)
    assert screen.enabled
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(40):
        q_ref = rng.uniform(ur5.lower, ur5.upper)
        screen.q_ref[:] = np.nan
        screen.gaps(q_ref)  # queries every pair at q_ref
        g_ref = screen.gap_ref.copy()
        for scale in (0.01, 0.05, 0.2):
            q = q_ref + rng.normal(0.0, scale, ur5.nq)
            true = world.distances(q)
            true_gap = true.distance - true.required
            lower = g_ref - screen.bound(q)
            assert np.all(lower <= true_gap + 1e-9), np.max(lower - true_gap)
            checked += 1
    assert checked == 120


def test_screened_gaps_never_exceed_the_truth_along_a_walk(ur5):
    world = _world(ur5)
    screen = PairScreen(ur5, world)
    rng = np.random.default_rng(2)
    q = ur5.q_home.copy()
    skipped = 0
    for _ in range(150):
        q = np.clip(q + rng.normal(0.0, 0.01, ur5.nq), ur5.lower, ur5.upper)
        got = screen.gaps(q)
        true = world.distances(q)
        true_gap = true.distance - true.required
        assert np.all(got.gap <= true_gap + 1e-9)
        np.testing.assert_allclose(got.gap[got.exact], true_gap[got.exact], atol=1e-12)
        assert np.all(got.exact | (got.gap >= REFRESH))  # everything near its limit is exact
        skipped += int(np.sum(~got.exact))
    assert skipped > 0.5 * 150 * world.n_pairs  # and it does save queries

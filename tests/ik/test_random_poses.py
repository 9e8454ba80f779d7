"""Random reachable-pose sets: within limits, collision-free, poses = FK of the configurations."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.collision.geometry import table_obstacle
from paintopt.collision.world import CollisionWorld
from paintopt.ik.random_poses import random_pose_set
from paintopt.problem import CollisionSettings


def test_pose_set_is_reachable_and_clear(ur5):
    world = CollisionWorld(ur5, [table_obstacle(center_xy=(0.4, 0.0), size_xy=(1.1, 0.8), top_z=0.3, bottom_z=0.0)],
                           settings=CollisionSettings(), standoff=0.15)
    ps = random_pose_set(ur5, 40, np.random.default_rng(0), world)
    assert len(ps) == 40 and ps.rejected > 0  # uniform samples do hit the table
    assert np.all(ps.q >= ur5.lower) and np.all(ps.q <= ur5.upper)
    fk = ur5.casadi.fk(ur5.tcp_frame)  # CasADi FK, independent of the Pinocchio FK used inside
    for q, pose in zip(ps.q, ps.poses, strict=True):
        d = world.distances(q)
        assert np.all(d.distance - d.required >= 0.0)
        p, rot = (np.array(x) for x in fk(q))
        np.testing.assert_allclose(pose[:3, 3], p.ravel(), atol=1e-10)
        np.testing.assert_allclose(pose[:3, :3], rot, atol=1e-10)
    again = random_pose_set(ur5, 40, np.random.default_rng(0), world)
    np.testing.assert_array_equal(again.q, ps.q)


def test_impossible_request_raises(ur5):
    class Blocked:
        def min_clearance(self, q):
            return -1.0

    with pytest.raises(ValueError, match="collision-free"):
        random_pose_set(ur5, 5, np.random.default_rng(0), Blocked(), max_draws=50)

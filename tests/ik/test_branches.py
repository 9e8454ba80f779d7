"""Configuration branches and flips (paintopt.ik.branches) of known UR5 configurations."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.ik.branches import configuration_branch, count_flips
from paintopt.problem import IKSettings


def test_branches_of_known_configurations(ur5) -> None:
    q = ur5.q_home.copy()
    s0, e0, w0 = configuration_branch(ur5, q)
    # wrist 2 through 0: the wrist branch flips, nothing else
    qw = q.copy()
    qw[4] = -qw[4]
    assert configuration_branch(ur5, qw) == (s0, e0, -w0)
    # the other elbow solution of the same tcp pose (found by the 6-D pseudo-inverse from a seed
    # with the elbow bent the other way): the elbow branch flips
    from paintopt.ik.pinv import PinvIK

    ik = PinvIK(ur5, settings=IKSettings(pinv_orientation=True, position_tolerance=1e-6))
    target = ur5.fk(q)
    seed = q.copy()
    seed[1], seed[2] = q[1] + q[2], -q[2]
    r = ik.solve_pose(target, seed, axis_only=False)
    assert r.success and np.sign(r.q[2]) == -np.sign(q[2])
    np.testing.assert_allclose(ur5.fk(r.q), target, atol=1e-5)
    assert configuration_branch(ur5, r.q)[1] == -e0
    # shoulder: the upper arm leaning back past vertical puts the wrist behind the shoulder
    # (world x < 0 here; at q_home it is in front, x > 0)
    qs = q.copy()
    qs[1], qs[2] = -np.pi + 0.3, 0.0
    wrist = lambda qq: ur5.fk(qq, "wrist_2_link")[:3, 3]
    assert wrist(q)[0] > 0.2 and wrist(qs)[0] < -0.2
    assert configuration_branch(ur5, qs)[0] == -s0


def test_count_flips_and_step(ur5) -> None:
    q = np.tile(ur5.q_home, (4, 1))
    q[2:, 4] = -q[2:, 4]  # wrist flip between waypoints 1 and 2
    q[3, 0] += 0.2
    flips, step = count_flips(ur5, q, np.ones(4, bool))
    assert flips == 1 and step == pytest.approx(2 * abs(ur5.q_home[4]))
    flips, _ = count_flips(ur5, q, np.array([True, True, False, False]))
    assert flips == 0


def test_elbow_branch_is_the_bend_of_the_elbow(ur5) -> None:
    """Elbow branch = the two elbow solutions of the UR analytic IK: the sign of sin(elbow)."""
    rng = np.random.default_rng(0)
    q = rng.uniform(ur5.lower, ur5.upper, size=(300, ur5.nq))
    q = q[np.abs(np.sin(q[:, 2])) > 1e-3]
    elbow = np.array([configuration_branch(ur5, qi)[1] for qi in q])
    s = np.sign(np.sin(q[:, 2]))
    assert np.all(elbow == s) or np.all(elbow == -s)
    # a folded arm turning through the vertical: a few mrad per step, no flip
    qf = np.radians([-35.9, -155.3, 148.3, -106.7, -74.1, -33.6])
    path = qf + np.linspace(0.0, 1.0, 20)[:, None] * np.radians([-30.0, -4.0, -2.0, 13.0, 9.0, -28.0])
    assert count_flips(ur5, path, np.ones(20, bool))[0] == 0


def test_flips_split_into_strokes_and_transitions(ur5) -> None:
    q = np.tile(ur5.q_home, (6, 1))
    q[2:, 4] = -q[2:, 4]  # wrist flip between 1 and 2: inside stroke 0
    q[4:, 4] = -q[4:, 4]  # and back between 3 and 4: from stroke 0 to the transition
    stroke = np.array([0, 0, 0, 0, -1, 1])
    flips, _, inside, between = count_flips(ur5, q, np.ones(6, bool), stroke)
    assert (flips, inside, between) == (2, 1, 1)
    # an unreached waypoint between two reached ones of the same stroke: still within the stroke
    reached = np.array([True, False, True, True, True, True])
    assert count_flips(ur5, q, reached, stroke)[2:] == (1, 1)

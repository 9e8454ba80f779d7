"""The ladder-graph branch search against brute-force enumeration of every branch sequence, on
synthetic ladders and on short UR5 strokes (closed-form solutions, checked by Pinocchio FK)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from paintopt.ik.ladder import (
    COLLISION_COST,
    FLIP_INSIDE,
    build_ladder,
    nodes_from_solutions,
    plan_branches,
    shortest_path,
)

N = 8
NQ = 6
STEP = 0.5
FLIP = 1.0
LOWER, UPPER = np.full(NQ, -2 * np.pi), np.full(NQ, 2 * np.pi)
PERIODIC = np.ones(NQ, dtype=bool)


def _angle(d: np.ndarray) -> np.ndarray:
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi)


def _brute(nodes, stroke, node_cost, weights, start):
    """Minimum over every sequence of one existing node per waypoint (waypoints without any node
    left out), the cost written out here from the definition."""
    m = len(nodes)
    keep = [k for k in range(m) if np.isfinite(nodes[k]).all(axis=1).any()]
    options = [[b for b in range(N) if np.isfinite(nodes[k][b]).all()] for k in keep]
    best, arg = math.inf, None
    for seq in itertools.product(*options):
        c = 0.0
        for i, (k, b) in enumerate(zip(keep, seq, strict=True)):
            q = nodes[k][b]
            c += node_cost[k][b]
            if i == 0:
                c += float(_angle(q - start) @ weights)
                continue
            kp, bp = keep[i - 1], seq[i - 1]
            d = _angle(q - nodes[kp][bp])
            c += float(d @ weights)
            same = all(stroke[j] == stroke[kp] and stroke[j] >= 0 for j in range(kp, k + 1))
            if b != bp or d.max() > STEP:
                c += FLIP_INSIDE if same else FLIP
        if c < best:
            best, arg = c, seq
    return best, arg


def _random_layers(rng: np.random.Generator, m: int, *, drift: float, missing: float) -> list[np.ndarray]:
    """m layers of N branch configurations that drift slowly (most steps below STEP, some not),
    wrapped to (-pi, pi], each node missing (NaN) with probability ``missing``."""
    base = rng.uniform(-np.pi, np.pi, size=(N, NQ))
    nodes = []
    for _ in range(m):
        base = base + rng.normal(0.0, drift, size=base.shape)
        layer = (base + np.pi) % (2 * np.pi) - np.pi
        layer[rng.random(N) < missing] = np.nan
        nodes.append(layer.copy())
    return nodes


@pytest.mark.parametrize("seed", range(12))
def test_dynamic_programming_equals_brute_force_on_random_ladders(seed):
    rng = np.random.default_rng(seed)
    m = 5
    nodes = _random_layers(rng, m, drift=0.25, missing=0.25)
    if seed % 3 == 0:
        nodes[2][:] = np.nan  # an unreachable waypoint
    stroke = np.array([[0, 0, 0, -1, 1], [0, 0, 0, 0, 0], [-1, 2, 2, 2, -1]][seed % 3])
    node_cost = rng.choice([0.0, 0.0, 0.3, 5.0], size=(m, N))
    weights = rng.uniform(0.5, 2.0, NQ)
    start = rng.uniform(-np.pi, np.pi, NQ)
    solutions = [(layer[np.isfinite(layer).all(axis=1)], np.flatnonzero(np.isfinite(layer).all(axis=1)))
                 for layer in nodes]
    ladder = build_ladder(nodes_from_solutions(solutions, NQ), stroke)
    choice, total = shortest_path(ladder, node_cost, weights=weights, periodic=PERIODIC, flip_step=STEP,
                                  flip_cost=FLIP, start=start)
    best, arg = _brute(nodes, stroke, node_cost, weights, start)
    assert total == pytest.approx(best, rel=1e-12, abs=1e-9)
    picked = tuple(int(b) for b in choice if b >= 0)
    assert picked == arg or total == pytest.approx(best)


@pytest.mark.parametrize("seed", range(4))
def test_memo_resumes_the_pass_with_the_numbers_of_a_fresh_one(seed):
    """Costs raised at random layers between calls (as the lazy rounds do): the resumed pass
    gives exactly the choice and total of a pass from the start, and brute force agrees."""
    rng = np.random.default_rng(100 + seed)
    m = 6
    nodes = _random_layers(rng, m, drift=0.3, missing=0.3)
    stroke = np.array([0, 0, 0, -1, 1, 1])
    solutions = [(layer[np.isfinite(layer).all(axis=1)], np.flatnonzero(np.isfinite(layer).all(axis=1)))
                 for layer in nodes]
    ladder = build_ladder(nodes_from_solutions(solutions, NQ), stroke)
    weights = rng.uniform(0.5, 2.0, NQ)
    start = rng.uniform(-np.pi, np.pi, NQ)
    kw = {"weights": weights, "periodic": PERIODIC, "flip_step": STEP, "flip_cost": FLIP, "start": start}
    node_cost = np.zeros((m, N))
    memo: dict = {}
    for _ in range(5):
        k = int(rng.integers(0, m))
        node_cost[k, rng.integers(0, N)] += COLLISION_COST * rng.random()
        resumed = shortest_path(ladder, node_cost, memo=memo, **kw)
        fresh = shortest_path(ladder, node_cost, **kw)
        assert np.array_equal(resumed[0], fresh[0]) and resumed[1] == fresh[1]
        assert resumed[1] == pytest.approx(_brute(nodes, stroke, node_cost, weights, start)[0], rel=1e-12)


def test_lazy_clearance_costs_give_the_eager_optimum():
    """Node costs from a gap function, evaluated lazily, give the optimum of the graph whose every
    node cost is known up front (brute force)."""
    rng = np.random.default_rng(7)
    m = 5
    base = rng.uniform(-np.pi, np.pi, size=(N, NQ))
    nodes = []
    for _ in range(m):
        base = base + rng.normal(0.0, 0.05, size=base.shape)
        nodes.append((base + np.pi) % (2 * np.pi) - np.pi)
    stroke = np.zeros(m, dtype=int)
    start = nodes[0][3] + 0.01  # the cheapest branch by motion is 3 ...
    blocked = {(2, 3), (4, 5)}  # ... but it collides at waypoint 2; branch 5 comes close at 4

    def gap(q, b):
        k = next(i for i in range(m) if np.allclose(nodes[i][b], q))
        return -0.01 if (k, b) == (2, 3) else (0.002 if (k, b) == (4, 5) else 0.1)

    res = plan_branches(np.array(nodes), stroke, start=start, lower=LOWER, upper=UPPER,
                        gap=gap, margin=0.005)
    cost = np.zeros((m, N))
    for k, b in blocked:
        g = gap(nodes[k][b], b)
        cost[k, b] = 100.0 * max(0.0, 0.005 - g) + (COLLISION_COST if g < 0 else 0.0)
    best, arg = _brute(nodes, stroke, cost, np.ones(NQ), start)
    assert res.cost == pytest.approx(best)
    assert tuple(res.branch.tolist()) == arg
    assert 3 not in res.branch.tolist()  # never the colliding branch inside the stroke
    assert res.evaluated < m * N  # lazily: not every node was queried


def test_turns_resolved_continuously_within_limits():
    # joint 1 turns 1.5 turns over a stroke, crossing +-pi twice: no 2 pi jump, within +-2 pi
    m = 40
    theta = np.linspace(0.0, 3 * np.pi, m)
    nodes = np.zeros((m, NQ))
    nodes[:, 0] = (theta + np.pi) % (2 * np.pi) - np.pi
    res = plan_branches(nodes_from_solutions([(nodes[k][None], np.array([0])) for k in range(m)], NQ),
                        np.zeros(m, dtype=int),
                        start=np.zeros(NQ), lower=LOWER, upper=UPPER)
    assert res.flips_in_strokes == 0
    assert np.max(np.abs(np.diff(res.q[:, 0]))) < 0.3
    assert np.all(res.q[:, 0] >= -2 * np.pi) and np.all(res.q[:, 0] <= 2 * np.pi)
    assert np.isclose(res.q[-1, 0] - res.q[0, 0], 3 * np.pi)
    # 3 pi of travel fits +-2 pi only from -2 pi: the stroke starts a turn below the start
    # configuration (that turn is made before the stroke) and the resolved travel counts it
    assert np.isclose(res.q[0, 0], -2 * np.pi)
    assert res.motion == pytest.approx(5 * np.pi)


def test_ur5_short_strokes_pick_the_least_joint_travel(ur5):
    """Two 3-waypoint strokes over a panel in front of the UR5, every closed-form branch: the
    plan's total joint travel is the brute-force minimum over all branch sequences, its
    configurations reach the poses by Pinocchio FK, and no stroke has a flip."""
    from paintopt.ik.analytic import URClosedForm

    cf = URClosedForm.detect(ur5)
    assert cf is not None
    rot = np.diag([1.0, -1.0, -1.0])
    poses = []
    for y, x in [(-0.1, 0.45), (-0.05, 0.45), (0.0, 0.45), (0.0, 0.5), (-0.05, 0.5), (-0.1, 0.5)]:
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = rot, [x, y, 0.55]
        poses.append(t)
    stroke = np.array([0, 0, 0, 1, 1, 1])
    sols = [cf.solve(t, ur5.q_home) for t in poses]
    assert all(len(s) >= 4 for s in sols)
    lower, upper = np.asarray(ur5.lower), np.asarray(ur5.upper)
    res = plan_branches(nodes_from_solutions([(s.q, s.branch) for s in sols], NQ), stroke,
                        start=np.asarray(ur5.q_home), lower=lower, upper=upper)
    nodes = [np.full((N, NQ), np.nan) for _ in poses]
    for k, s in enumerate(sols):
        nodes[k][s.branch] = s.q
    best, arg = _brute(nodes, stroke, np.zeros((len(poses), N)), np.ones(NQ), np.asarray(ur5.q_home))
    assert res.cost == pytest.approx(best)
    assert tuple(res.branch.tolist()) == arg
    assert res.flips_in_strokes == 0
    for q, t in zip(res.q, poses, strict=True):
        assert np.abs(ur5.fk(q) - t).max() < 1e-9
        assert ur5.within_limits(q)
    # the resolved path's travel is the ladder's measure (no extra turn was needed)
    assert res.motion == pytest.approx(best, abs=1e-9)

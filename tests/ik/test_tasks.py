"""Named cost terms: one per ik.weights key, values against a hand computation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from paintopt.ik.casadi_solver import CasadiIK
from paintopt.ik.tasks import CostSum, PoseParams
from paintopt.problem import IKSettings, IKWeights


def test_cost_sum_value_and_zero_weights():
    x = ca.SX.sym("x", 2)
    c = CostSum()
    c.add("a", x - 1.0, 2.0)
    c.add("b", x[0] * 3.0, 0.5)
    c.add("c", x, 0.0)  # dropped
    assert c.names == ["a", "b"]
    f = ca.Function("f", [x], [c.value(), ca.sumsqr(c.weighted_residual())])
    v, r2 = (float(o) for o in f([2.0, -1.0]))
    expected = 2.0 * ((2 - 1) ** 2 + (-1 - 1) ** 2) + 0.5 * 36.0
    assert v == pytest.approx(expected) and r2 == pytest.approx(expected)
    with pytest.raises(ValueError, match="twice"):
        c.add("a", x, 1.0)


@pytest.mark.parametrize("roll_fixed", [False, True])
def test_each_weight_is_one_named_term(ur5, roll_fixed):
    ik = CasadiIK(ur5, settings=IKSettings(collision={"enabled": False}), compile_if_missing=False)
    q = ca.SX.sym("q", ur5.nq)
    costs = ik._costs(q, PoseParams.symbols(ur5.nq), roll_fixed)
    expected = {"position", "axis", "previous", "nominal"} | ({"roll"} if roll_fixed else set())
    assert set(costs.names) == expected
    assert set(costs.names) <= set(IKWeights.model_fields)
    for name in costs.names:
        assert costs.terms[name].weight == getattr(ik.settings.weights, name)


def test_cost_value_matches_numeric_fk(ur5):
    """The symbolic cost at q equals the weighted sum computed from Pinocchio FK by hand."""
    w = IKWeights()
    ik = CasadiIK(ur5, settings=IKSettings(collision={"enabled": False}), compile_if_missing=False)
    q = ca.SX.sym("q", ur5.nq)
    params = PoseParams.symbols(ur5.nq)
    f = ca.Function("f", [q, params.vector()], [ik._costs(q, params, True).value()])
    rng = np.random.default_rng(4)
    q0, q_prev = rng.uniform(-2, 2, ur5.nq), rng.uniform(-2, 2, ur5.nq)
    target = ur5.fk(rng.uniform(-2, 2, ur5.nq))
    pvec = np.concatenate([target[:3, 3], target[:3, :3].reshape(-1, order="F"), q_prev, ur5.q_home])
    t = ur5.fk(q0)
    hand = (w.position * np.sum((t[:3, 3] - target[:3, 3]) ** 2) + w.axis * np.sum((t[:3, 2] - target[:3, 2]) ** 2)
            + w.roll * np.sum((t[:3, 0] - target[:3, 0]) ** 2) + w.previous * np.sum((q0 - q_prev) ** 2)
            + w.nominal * np.sum((q0 - ur5.q_home) ** 2))
    assert float(f(q0, pvec)) == pytest.approx(hand, rel=1e-10)

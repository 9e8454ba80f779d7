"""Spray-on strokes (lead-in, part, lead-out) of scanned problems are smooth enough to be painted
at constant TCP speed: checked geometrically from the poses alone, never from planner internals.

At constant speed v a turn of the axis by d theta over a step ds asks the wrist for an angular
velocity v d theta / ds, and a change of that turn between neighbouring steps for an angular
acceleration ~ v^2 d^2 theta / ds^2; a kink in the TCP trace likewise. Before the axis was
smoothed along the strokes, the scanned default problem had 24 deg turns between neighbouring
waypoints at the part's edges and 60 mm kinks in the TCP trace.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from paintopt.coverage import plan
from paintopt.problem import load_problem

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ["default", "flat_panel", "drum", "hood"]


@lru_cache(maxsize=None)
def _planned(name: str):
    scan_mod = pytest.importorskip("paintopt.scan")
    problem = load_problem(ROOT / "problems" / f"{name}.yaml")
    cloud = scan_mod.scan(problem)
    return problem, plan(cloud, problem.coverage, problem.spray)


def _runs(tp):
    """Index arrays of the waypoints of each spray-on run (a stroke's lead-in to lead-out)."""
    out, i, n = [], 1, len(tp)
    while i < n:
        if tp.spray[i]:
            j = i
            while j + 1 < n and tp.spray[j + 1]:
                j += 1
            out.append(np.arange(i - 1, j + 1))
            i = j + 1
        else:
            i += 1
    return out


def _angle(a, b):
    return np.arccos(np.clip((a * b).sum(axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1), -1, 1))


@pytest.mark.parametrize("name", PROBLEMS)
def test_spray_on_strokes_are_smooth(name):
    problem, tp = _planned(name)
    cov = problem.coverage
    runs = _runs(tp)
    assert len(runs) == tp.info.n_strokes
    rate = np.radians(cov.max_axis_turn_rate)  # [rad/m]
    for idx in runs:
        assert tp.lead[idx[0]] and tp.lead[idx[-1]] and not tp.lead[idx].all()
        pos, z, x = tp.positions[idx], tp.axes[idx], tp.poses[idx, :3, 0]
        sp = tp.surface_point[idx]
        # uniform spacing on the surface, through the junctions of leads and part
        s_step = np.linalg.norm(np.diff(sp, axis=0), axis=1)
        assert np.all(np.abs(s_step / cov.point_spacing - 1) <= 0.15), (name, idx[0], s_step)
        # the TCP spacing changes smoothly (it differs from the surface's only by the axis's turn)
        t_step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        assert np.all(np.abs(t_step[1:] / t_step[:-1] - 1) <= 0.1), (name, idx[0], t_step)
        # the axis turns at most at the rate limit, and that turn changes little from step to step
        turn = _angle(z[1:], z[:-1])
        assert np.all(turn <= rate * s_step + 1e-9), (name, idx[0], np.degrees(turn))
        d2z = np.linalg.norm(z[2:] - 2 * z[1:-1] + z[:-2], axis=1)
        assert np.degrees(d2z.max()) <= 0.6, (name, idx[0], np.degrees(d2z))
        # no kink in the TCP trace: its second difference is small next to the step
        d2p = np.linalg.norm(pos[2:] - 2 * pos[1:-1] + pos[:-2], axis=1)
        assert d2p.max() <= 1.5e-3, (name, idx[0], d2p)
        # frames: orthonormal, right-handed, x along the spray spot's travel (made normal to z),
        # or against it on a whole stroke (keep_roll)
        r = tp.poses[idx, :3, :3]
        assert np.allclose(np.einsum("nji,njk->nik", r, r), np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(r), 1.0)
        travel = np.gradient(sp, axis=0)
        travel -= (travel * z).sum(axis=1, keepdims=True) * z
        sense = np.sign(np.sum(travel * x))
        assert np.degrees(_angle(travel, sense * x).max()) <= 3.0, (name, idx[0])


def test_rate_limit_caps_the_turn():
    """A tighter turn-rate limit than the part's own curvature is honoured along the strokes."""
    problem, _ = _planned("hood")
    cov = problem.coverage.model_copy(update={"max_axis_turn_rate": 80.0})  # the hood turns up to ~200 deg/m
    from paintopt.scan import scan

    tp = plan(scan(problem), cov, problem.spray)
    for idx in _runs(tp):
        z = tp.axes[idx]
        step = np.linalg.norm(np.diff(tp.surface_point[idx], axis=0), axis=1)
        assert np.all(_angle(z[1:], z[:-1]) <= np.radians(80.0) * step + 1e-9)

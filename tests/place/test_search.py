"""The placement search: a known answer (a panel out of reach vs. in the sweet spot), placements
that really lie where ``scene.part.pose`` puts the part, on the table and clear of the base."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paintopt.place import place, placed_problem
from paintopt.place.reach import ReachSettings, reach_model
from paintopt.place.search import Evaluator, SearchSettings, part_surface
from paintopt.problem import PACKAGE_ROOT, parse_problem
from paintopt.scan.parts import make_part

FAST = SearchSettings(points=250, coarse_points=60, grid_step=0.1, yaw_step=90.0, refine_rounds=2, starts=2)


def _problem(part, table=None, **extra):
    data = {"name": "t", "scene": {"part": part, **({"table": table} if table else {})}, **extra}
    return parse_problem(data, base_dir=PACKAGE_ROOT / "problems")


BIG_TABLE = {"center": [0.4, 0.0], "size": [2.4, 2.0]}


def test_out_of_reach_scores_nothing_and_the_advisor_finds_the_sweet_spot(ur5):
    far = _problem({"kind": "flat_panel", "size": [0.3, 0.2], "pose": {"xyz": [1.35, 0.8, 0.3]}}, BIG_TABLE)
    res = place(far, ur5, settings=FAST, top=1)
    assert res.current.reached_share == 0.0  # 1.5 m from the base: beyond the UR5's 0.85 m
    best = res.best[0]
    assert best.reached_share > 0.95
    # independent: the chosen spot lies within the arm's tool-down reach of the shoulder axis
    assert 0.2 < math.hypot(best.x, best.y) < 0.75


def test_placed_points_lie_on_the_part_where_its_pose_puts_it():
    for part in ({"kind": "box", "size": [0.3, 0.2, 0.12], "pose": {"xyz": [0.4, 0.0, 0.3], "rpy": [0, 0, 15]}},
                 {"kind": "mesh", "file": "parts/bracket.stl", "pose": {"xyz": [0.42, 0.0, 0.3],
                                                                        "rpy": [90.0, 0.0, 30.0]}}):
        problem = _problem(part)
        surface = part_surface(problem, 300)
        for x, y, yaw in ((0.5, 0.1, 75.0), (0.3, -0.2, -140.0)):
            pts, nrm = surface.placed(x, y, yaw)
            from paintopt.place.search import Candidate

            c = Candidate(x, y, yaw, 0.0, 0.0, 1, 0.0, 0, np.zeros(0, bool))
            truth = make_part(placed_problem(problem, c).scene.part)
            q, n = truth.closest(pts)
            assert np.abs(q - pts).max() < 1e-3  # on the surface (mesh: to its tessellation)
            assert np.median(np.sum(n * nrm, axis=1)) > 0.999
            lo, hi = truth.bounds()
            fp = surface.footprint(x, y, yaw)
            assert np.allclose(fp.min(axis=0), lo[:2], atol=2e-3) and np.allclose(fp.max(axis=0), hi[:2], atol=2e-3)


def test_the_best_pose_is_on_the_table_and_clear_of_the_base(ur5):
    problem = _problem({"kind": "flat_panel", "size": [0.5, 0.3], "pose": "auto"})
    res = place(problem, ur5, settings=FAST, top=3)
    table = problem.scene.table
    t_lo = np.subtract(table.center, np.divide(table.size, 2)) - 1e-6
    t_hi = np.add(table.center, np.divide(table.size, 2)) + 1e-6
    for c in res.best:
        lo, hi = make_part(placed_problem(problem, c).scene.part).bounds()
        assert np.all(lo[:2] >= t_lo) and np.all(hi[:2] <= t_hi)
        # the base (world origin) is at least 0.15 m from the footprint's box
        dx = max(lo[0] - 0.0, 0.0 - hi[0], 0.0)
        dy = max(lo[1] - 0.0, 0.0 - hi[1], 0.0)
        assert math.hypot(dx, dy) >= 0.15 - 1e-6


def test_the_search_is_deterministic(ur5):
    problem = _problem({"kind": "hood", "size": [0.35, 0.42], "pose": {"xyz": [0.7, 0.25, 0.3]}})
    a = place(problem, ur5, settings=FAST, top=2)
    b = place(problem, ur5, settings=FAST, top=2)
    assert [c.to_dict() for c in a.best] == [c.to_dict() for c in b.best]


def test_base_search_moves_the_base_toward_a_far_part(ur5):
    problem = _problem({"kind": "flat_panel", "size": [0.3, 0.2], "pose": {"xyz": [1.2, 0.6, 0.3]}}, BIG_TABLE)
    res = place(problem, ur5, base=True, settings=FAST, top=1)
    best = res.best[0]
    assert res.current.reached_share == 0.0 and best.reached_share > 0.95
    assert 0.2 < math.hypot(best.x - 1.2, best.y - 0.6) < 0.75


def test_the_shares_divide_by_the_raster_and_the_faceable_surface(ur5):
    # a drum lying along x: its wall within 70 deg of +z is the raster surface (max_surface_tilt),
    # within 85 deg the paint simulation's faceable surface; the end caps (vertical) are neither
    problem = _problem({"kind": "cylinder", "radius": 0.07, "length": 0.3, "axis": "x",
                        "pose": {"xyz": [0.45, 0.0, 0.3]}})
    surface = part_surface(problem, 1500)
    model = reach_model(ur5, table_z=0.3)
    c = Evaluator(surface, model, ReachSettings()).score(0.45, 0.0, 0.0)
    assert c.reached_share == pytest.approx(1.0)
    assert c.predicted_coverage == pytest.approx(140.0 / 170.0, abs=0.03)


def test_with_every_branch_planned_a_pose_is_scored_on_its_best_branch(ur5):
    """``ik.branches: auto`` (the solve plans over every branch): each candidate takes the branch
    that reaches the most of it, ties going to ``q_home``'s; the share is that branch's own score."""
    from paintopt.place.reach import N_BRANCHES
    from paintopt.place.search import home_branch

    model = reach_model(ur5, table_z=0.3)
    home = home_branch(model, ur5)
    for part, xy in (({"kind": "flat_panel", "size": [0.3, 0.2]}, (0.45, 0.0)),
                     ({"kind": "cylinder", "radius": 0.1, "length": 0.3, "axis": "x"}, (-0.5, 0.2))):
        surface = part_surface(_problem({**part, "pose": {"xyz": [0.45, 0.0, 0.3]}}), 800)
        each = [Evaluator(surface, model, ReachSettings(), branch=b).score(*xy, 0.0).reached_share
                for b in range(N_BRANCHES)]
        best = Evaluator(surface, model, ReachSettings(), branch=home, best_branch=True).score(*xy, 0.0)
        assert best.reached_share == max(each)
        assert best.branch == (home if each[home] == max(each) else int(np.argmax(each)))
    assert best.branch != home  # the drum beside the base: another branch reaches more of it

"""The FK reference table and the ``paintopt fk`` check."""

from __future__ import annotations

import io

import numpy as np

from paintopt.problem import PACKAGE_ROOT, Pose
from paintopt.robot.model import Robot
from paintopt.robot.validation import dh_fk, fk_check_table, fk_reference_table, random_dh_error

URDF = PACKAGE_ROOT / "robots" / "ur5" / "ur5_spray.urdf"

# Published UR5 reference values (tool0 in base, DH joint convention); z given to 1e-5 there
PUBLISHED = [
    ((0, 0, 0, 0, 0, 0), (-0.81725, -0.19145, -0.00549)),
    ((0, -np.pi / 2, 0, 0, 0, 0), (-0.09465, -0.19145, 0.90641)),
    ((0, -np.pi / 2, np.pi / 2, 0, 0, 0), (-0.39225, -0.19145, 0.41951)),
]


def test_reference_positions_and_rotation():
    robot = Robot.from_urdf(URDF)
    for q, p in PUBLISHED:
        np.testing.assert_allclose(robot.fk(np.array(q, float), "tool0")[:3, 3], p, atol=1.1e-5)
    np.testing.assert_allclose(robot.fk(np.zeros(6), "tool0")[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-9)
    rows = fk_reference_table(robot)
    assert len(rows) == 4 and all(r.ok for r in rows)
    for (_q, p), row in zip(PUBLISHED, rows, strict=False):  # the 4th row has no published value
        np.testing.assert_allclose(row.expected, p, atol=1.1e-5)
        name, expected, computed, error = row
        assert error < 1e-6


def test_table_is_base_relative():
    moved = Robot.from_urdf(URDF, base_pose=Pose(xyz=(1, 2, 3), rpy=(0, 0, 90)).matrix())
    assert all(r.ok for r in fk_reference_table(moved))
    assert random_dh_error(moved, n=50) < 1e-9


def test_dh_fk_batch_matches_single():
    qs = np.random.default_rng(0).uniform(-3, 3, (7, 6))
    batch = dh_fk(qs)
    for q, t in zip(qs, batch, strict=True):
        np.testing.assert_allclose(dh_fk(q), t)


def test_fk_check_table_pass_and_fail(tmp_path):
    from rich.console import Console

    def text(table):
        console = Console(width=200, record=True, file=io.StringIO())
        console.print(table)
        return console.export_text()

    table, ok = fk_check_table()
    assert ok and "-0.817250" in text(table)
    # a URDF with a wrong forearm length must fail
    bad = tmp_path / "bad.urdf"
    bad.write_text(URDF.read_text().replace('xyz="-0.39225 0 0.10915"', 'xyz="-0.39 0 0.10915"'))
    assert bad.read_text() != URDF.read_text()
    table, ok = fk_check_table(urdf=bad)
    assert not ok and "FAIL" in text(table)

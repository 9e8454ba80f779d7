"""Forward-kinematics check of the UR5 model against reference poses and the DH product.

The reference positions of ``tool0`` in the ``base`` frame (joints in the DH convention) are
closed-form sums of the UR5 (CB3) DH lengths, independent of the URDF:

    q = 0                  -> (a2 + a3, -(d4 + d6), d1 - d5)      = (-0.81725, -0.19145, -0.005491)
    q = (0, -pi/2, 0, ...) -> (-d5, -(d4 + d6), d1 - a2 - a3)     = (-0.09465, -0.19145,  0.906409)
    q = (0, -pi/2, pi/2..) -> (a3, -(d4 + d6), d1 - a2 - d5)      = (-0.39225, -0.19145,  0.419509)

and the rotation at q = 0 is [[1, 0, 0], [0, 0, -1], [0, 1, 0]]. (Published tables round the
z values to 1e-5: -0.00549, 0.90641, 0.41951.)
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from paintopt.robot.model import Robot

if TYPE_CHECKING:
    from rich.table import Table

log = logging.getLogger(__name__)

#: UR5 (CB3) standard DH parameters, Universal Robots [m], [rad]
UR5_DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

TOLERANCE = 1e-6  # [m] and [-] (rotation-matrix entries)
_D1, _A2, _A3, _D4, _D5, _D6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823

#: (name, q [rad], expected tool0 position in base [m])
REFERENCE_POSITIONS: tuple[tuple[str, tuple[float, ...], tuple[float, float, float]], ...] = (
    ("q = 0", (0.0,) * 6, (_A2 + _A3, -(_D4 + _D6), _D1 - _D5)),
    ("q = (0, -90, 0, 0, 0, 0) deg", (0.0, -math.pi / 2, 0.0, 0.0, 0.0, 0.0), (-_D5, -(_D4 + _D6), _D1 - _A2 - _A3)),
    (
        "q = (0, -90, 90, 0, 0, 0) deg",
        (0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0),
        (_A3, -(_D4 + _D6), _D1 - _A2 - _D5),
    ),
)
REFERENCE_ROTATION_Q0 = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))


def dh_fk(q: np.ndarray, d=UR5_DH_D, a=UR5_DH_A, alpha=UR5_DH_ALPHA) -> np.ndarray:
    """Standard-DH product T_1 ... T_6 with T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).

    Args:
        q: (6,) or (N, 6) joint angles [rad].
    Returns:
        (4, 4) or (N, 4, 4) pose of DH frame 6 in DH frame 0.
    """
    q = np.asarray(q, dtype=float)
    qs = np.atleast_2d(q)
    n = qs.shape[0]
    out = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    for i in range(6):
        ct, st = np.cos(qs[:, i]), np.sin(qs[:, i])
        ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
        t = np.zeros((n, 4, 4))
        t[:, 0, 0], t[:, 0, 1], t[:, 0, 2], t[:, 0, 3] = ct, -st * ca, st * sa, a[i] * ct
        t[:, 1, 0], t[:, 1, 1], t[:, 1, 2], t[:, 1, 3] = st, ct * ca, -ct * sa, a[i] * st
        t[:, 2, 1], t[:, 2, 2], t[:, 2, 3] = sa, ca, d[i]
        t[:, 3, 3] = 1.0
        out = out @ t
    return out[0] if q.ndim == 1 else out


@dataclass(frozen=True)
class FKRow:
    """One reference case: expected and computed values and the max abs error."""

    name: str
    q: np.ndarray
    expected: np.ndarray
    computed: np.ndarray
    dh: np.ndarray
    error: float

    @property
    def ok(self) -> bool:
        return self.error <= TOLERANCE

    def __iter__(self):  # unpack as (name, expected, computed, error)
        return iter((self.name, self.expected, self.computed, self.error))


def fk_reference_table(robot: Robot, *, frame: str = "tool0") -> list[FKRow]:
    """Reference cases for ``frame`` (default tool0) relative to the robot's base frame.

    Each row unpacks as ``(name, expected, computed, error)``; ``row.dh`` is the independent
    DH product. The error is the max abs difference between expected and computed.
    """
    rows = []
    for name, q, expected in REFERENCE_POSITIONS:
        qa = np.asarray(q)
        comp = robot.fk_base(qa, frame)[:3, 3]
        exp = np.asarray(expected)
        rows.append(FKRow(name + " position", qa, exp, comp, dh_fk(qa)[:3, 3], float(np.abs(comp - exp).max())))
    q0 = np.zeros(robot.nq)
    rot = robot.fk_base(q0, frame)[:3, :3]
    exp_r = np.asarray(REFERENCE_ROTATION_Q0)
    rows.append(FKRow("q = 0 rotation", q0, exp_r, rot, dh_fk(q0)[:3, :3], float(np.abs(rot - exp_r).max())))
    return rows


def random_dh_error(robot: Robot, *, n: int = 1000, seed: int = 0, frame: str = "tool0") -> float:
    """Max abs difference of the 4x4 pose between the model and the DH product on ``n`` random
    configurations drawn uniformly within the joint limits."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    base_inv = np.linalg.inv(robot.base_pose)
    model = base_inv @ robot.fk_batch(qs, frame)
    return float(np.abs(model - dh_fk(qs)).max())


def _fmt(v: np.ndarray) -> str:
    v = np.asarray(v)
    if v.ndim == 2:
        return "\n".join(" ".join(f"{x: .6f}" for x in r) for r in v)
    return " ".join(f"{x: .6f}" for x in v)


def fk_check_table(urdf: Path | str | None = None) -> tuple["Table", bool]:
    """The FK validation table (CLI ``paintopt fk`` prints it) and whether every check passes."""
    from rich.table import Table

    from paintopt.resources import DEFAULT_URDF, robot_file

    path = Path(urdf) if urdf is not None else robot_file(DEFAULT_URDF)
    robot = Robot.from_urdf(path)
    rows = fk_reference_table(robot)
    table = Table(title=f"FK base -> tool0 of {path.name} (tolerance {TOLERANCE:g})")
    for col in ("case", "expected", "computed (URDF)", "DH product", "error", ""):
        table.add_column(col, justify="left" if col == "case" else "right", no_wrap=True)
    ok = True
    for row in rows:
        dh_err = float(np.abs(row.dh - row.expected).max())
        good = row.ok and dh_err <= TOLERANCE
        ok &= good
        table.add_row(
            row.name,
            _fmt(row.expected),
            _fmt(row.computed),
            _fmt(row.dh),
            f"{row.error:.1e}",
            "[green]ok[/green]" if good else "[red]FAIL[/red]",
        )
    n = 1000
    err = random_dh_error(robot, n=n)
    good = err <= TOLERANCE
    ok &= good
    table.add_row(
        f"{n} random q: URDF vs DH (4x4)", "", "", "", f"{err:.1e}", "[green]ok[/green]" if good else "[red]FAIL[/red]"
    )
    return table, ok

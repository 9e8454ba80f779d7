"""Reachable TCP workspace of the arm, and whether the part lies inside it with the tool down.

Two reach sets are sampled (joint space, uniform within the limits, ``rng`` passed in):

* *free*: TCP positions without an orientation constraint;
* *tool down*: TCP positions whose spray axis (tcp +z) is within ``down_tol_deg`` of world -z.
  Uniform samples rarely point down (about 0.8 % within 10 deg), so for arms with a UR-type wrist
  (three parallel axes, then two) extra candidates set ``q4 = +-pi/2 - q2 - q3``,
  ``q5 = +-pi/2`` (plus noise); every candidate then passes the same exact angle filter, so for
  other arms the set is still right, only sparser.

The part test does not rely on sample density: for each test point (8 corners + centre of the
part's box, at the point itself and lifted by the standoff) a damped least-squares IK is run
from the nearest tool-down samples; a point counts as reachable if position and spray-axis
errors drop below tolerance within the joint limits (collisions are not considered here).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from paintopt.robot.model import Robot

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import PartSpec

log = logging.getLogger(__name__)

DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Workspace:
    """Sampled reach sets.

    Attributes:
        q: (N, nq) joint samples [rad].
        tcp: (N, 3) TCP positions in world [m].
        axis: (N, 3) TCP +z (spray axis) in world.
        down: (N,) True where the spray axis is within ``down_tol_deg`` of world -z.
        down_tol_deg: [deg].
        n_uniform: how many of the samples are the uniform ones (the first ``n_uniform``).
    """

    q: np.ndarray
    tcp: np.ndarray
    axis: np.ndarray
    down: np.ndarray
    down_tol_deg: float
    n_uniform: int

    @property
    def free_points(self) -> np.ndarray:
        """(M, 3) TCP positions of the uniform samples (no orientation constraint) [m]."""
        return self.tcp[: self.n_uniform]

    @property
    def down_points(self) -> np.ndarray:
        """(K, 3) TCP positions with the tool pointing down [m]."""
        return self.tcp[self.down]


def _wrist_down_candidates(robot: Robot, n: int, rng: np.random.Generator) -> np.ndarray:
    """UR-type wrist configurations with the flange axis vertical (up or down), plus noise."""
    q = rng.uniform(robot.lower, robot.upper, size=(n, robot.nq))
    if robot.nq != 6:
        return q
    s4 = rng.choice([-0.5 * math.pi, 0.5 * math.pi], size=n)
    s5 = rng.choice([-0.5 * math.pi, 0.5 * math.pi], size=n)
    noise = rng.normal(0.0, math.radians(3.0), size=(n, 2))
    q[:, 3] = s4 - q[:, 1] - q[:, 2] + noise[:, 0]
    q[:, 4] = s5 + noise[:, 1]
    # bring q4 back into its range by whole turns (the pose is 2 pi periodic)
    two_pi = 2 * math.pi
    q[:, 3] = np.where(q[:, 3] > robot.upper[3], q[:, 3] - two_pi, q[:, 3])
    q[:, 3] = np.where(q[:, 3] < robot.lower[3], q[:, 3] + two_pi, q[:, 3])
    return np.clip(q, robot.lower, robot.upper)


def sample_workspace(
    robot: Robot, *, samples: int, rng: np.random.Generator, down_tol_deg: float = 10.0
) -> Workspace:
    """Sample ``samples`` uniform configurations plus as many tool-down candidates.

    Args:
        samples: number of uniform joint samples (the same number of wrist-down candidates
            is added).
        rng: random generator.
        down_tol_deg: cone half-angle around world -z for the tool-down set [deg].
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    q_uni = rng.uniform(robot.lower, robot.upper, size=(samples, robot.nq))
    q_down = _wrist_down_candidates(robot, samples, rng)
    q = np.vstack([q_uni, q_down])
    poses = robot.fk_batch(q)
    axis = poses[:, :3, 2]
    down = axis @ DOWN >= math.cos(math.radians(down_tol_deg))
    log.debug("workspace: %d samples, %d with the tool down", q.shape[0], int(down.sum()))
    return Workspace(q, poses[:, :3, 3].copy(), axis.copy(), down, float(down_tol_deg), samples)


def part_box(spec: "PartSpec | None") -> np.ndarray | None:
    """(8, 3) world corners of the part's bounding box (its local box moved by ``spec.pose``).

    Local frames as in ``paintopt.scan.parts``: resting on z = 0, centred in x and y. A mesh part
    is asked for its bounds from the scan lane's loader; None if there is no part.
    """
    if spec is None:
        return None
    if spec.kind == "mesh":
        from paintopt.scan.parts import make_part

        lo, hi = make_part(spec).bounds()
        return _box_corners(np.asarray(lo), np.asarray(hi))
    ext: tuple[float, ...]
    if spec.kind == "flat_panel":
        ext = (spec.size[0], spec.size[1], spec.thickness)
    elif spec.kind == "sine_panel":
        ext = (spec.size[0], spec.size[1], spec.thickness + 2 * spec.amplitude)
    elif spec.kind == "box":
        ext = tuple(spec.size)
    elif spec.kind == "hood":
        ext = (spec.size[0], spec.size[1], spec.thickness + spec.crown)
    elif spec.kind == "cylinder":
        d = 2 * spec.radius
        ext = {"x": (spec.length, d, d), "y": (d, spec.length, d), "z": (d, d, spec.length)}[spec.axis]
    else:  # pragma: no cover - the schema has no other kinds
        raise ValueError(f"unknown part kind {spec.kind!r}")
    lo = np.array([-ext[0] / 2, -ext[1] / 2, 0.0])
    hi = np.array([ext[0] / 2, ext[1] / 2, ext[2]])
    local = _box_corners(lo, hi)
    pose = spec.pose.matrix()
    return local @ pose[:3, :3].T + pose[:3, 3]


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    idx = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.where(idx == 0, lo, hi).astype(float)


def solve_tool_down(
    robot: Robot,
    target: np.ndarray,
    seeds: np.ndarray,
    *,
    position_tol: float = 1e-4,
    axis_tol_deg: float = 0.5,
    max_iterations: int = 150,
    damping: float = 1e-2,
) -> tuple[bool, np.ndarray, float]:
    """Damped least-squares IK: tcp at ``target`` [m] with the spray axis along world -z.

    Tries each seed (K, nq) in turn; the spin about the spray axis is left free.
    Returns (reached, q [rad], position error [m] of the best try).
    """
    data = robot.create_data()
    cos_tol = math.cos(math.radians(axis_tol_deg))
    best_q, best_err = np.asarray(seeds[0], float), math.inf
    for seed in np.atleast_2d(seeds):
        q = np.clip(np.asarray(seed, float), robot.lower, robot.upper)
        last = math.inf
        for it in range(max_iterations):
            t = robot.fk(q, data=data)
            e_pos = target - t[:3, 3]
            z = t[:3, 2]
            e_rot = np.cross(z, DOWN)  # rotation turning z toward -z (no spin term)
            err = float(np.linalg.norm(e_pos))
            if err < best_err:
                best_q, best_err = q.copy(), err
            if err < position_tol and z @ DOWN >= cos_tol:
                return True, q, err
            total = err + float(np.linalg.norm(e_rot))
            if it % 20 == 19:  # stalled (out of reach or against a limit): next seed
                if total > 0.98 * last:
                    break
                last = total
            jac = robot.jacobian(q, data=data)
            # only the 5 constrained directions: drop the spin about z from the angular rows
            proj = np.eye(3) - np.outer(z, z)
            j5 = np.vstack([jac[:3], proj @ jac[3:]])
            e = np.concatenate([e_pos, e_rot])
            dq = j5.T @ np.linalg.solve(j5 @ j5.T + damping**2 * np.eye(6), e)
            step = float(np.abs(dq).max())
            if step > 0.3:  # keep steps small far from the solution
                dq *= 0.3 / step
            q = np.clip(q + dq, robot.lower, robot.upper)
    return False, best_q, best_err


@dataclass(frozen=True)
class ReachCheck:
    """Reachability of test points with the tool down.

    Attributes:
        labels: one name per point. points: (M, 3) [m]. reachable: (M,) bool.
        error: (M,) best position error [m]. q: (M, nq) best configuration [rad].
    """

    labels: tuple[str, ...]
    points: np.ndarray
    reachable: np.ndarray
    error: np.ndarray
    q: np.ndarray

    @property
    def all_reachable(self) -> bool:
        return bool(self.reachable.all())


def check_reach(
    robot: Robot,
    points: np.ndarray,
    workspace: Workspace,
    *,
    labels: tuple[str, ...] | None = None,
    n_seeds: int = 4,
) -> ReachCheck:
    """Test each point for a tool-down IK solution, seeded by the nearest tool-down samples
    and ``robot.q_home``."""
    points = np.atleast_2d(np.asarray(points, float))
    labels = labels or tuple(f"p{i}" for i in range(len(points)))
    dq = workspace.q[workspace.down]
    dp = workspace.tcp[workspace.down]
    ok = np.zeros(len(points), bool)
    err = np.zeros(len(points))
    qs = np.zeros((len(points), robot.nq))
    for i, p in enumerate(points):
        if len(dp):
            near = np.argsort(np.linalg.norm(dp - p, axis=1))[:n_seeds]
            seeds = np.vstack([dq[near], robot.q_home])
        else:
            seeds = robot.q_home[None]
        ok[i], qs[i], err[i] = solve_tool_down(robot, p, seeds)
    return ReachCheck(tuple(labels), points, ok, err, qs)


def shoulder_point(robot: Robot) -> np.ndarray:
    """World position of the second joint (the shoulder of an arm) [m]."""
    pin_data = robot.create_data()
    pin.forwardKinematics(robot.model, pin_data, robot.q_home)
    j = 2 if robot.model.njoints > 2 else 1
    return np.array(pin_data.oMi[j].translation)

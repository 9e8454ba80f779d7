"""Random reachable-pose sets: the protocol of IK benchmarks (TRAC-IK, Beeson & Ames 2015).

Sample configurations uniformly within the joint limits, keep the collision-free ones (if a
collision world is given), and take their tcp poses as targets: every target is reachable by
construction, so any miss is the solver's.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PoseSet:
    """Targets with one known solution each.

    Attributes:
        q: (N, nq) the sampled configurations [rad] (one solution per target, not the only one).
        poses: (N, 4, 4) their tcp poses in world.
        rejected: configurations drawn and rejected as colliding.
    """

    q: np.ndarray
    poses: np.ndarray
    rejected: int = 0

    def __len__(self) -> int:
        return int(self.q.shape[0])


def random_pose_set(
    robot: Robot,
    n: int,
    rng: np.random.Generator,
    world: CollisionWorld | None = None,
    *,
    max_draws: int | None = None,
) -> PoseSet:
    """``n`` random collision-free configurations within limits and their tcp poses.

    Args:
        robot: the Robot (limits ``lower``/``upper`` [rad], ``fk``).
        n: number of targets.
        rng: the random generator (``np.random.default_rng(seed)``).
        world: a CollisionWorld; configurations with ``min_clearance(q) < 0`` (closer than a
            pair's required distance, self-collision included) are rejected. None = no check.
        max_draws: give up after this many draws (default ``100 * n``).

    Raises:
        ValueError: fewer than ``n`` collision-free configurations in ``max_draws`` draws.
    """
    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    max_draws = 100 * n if max_draws is None else max_draws
    kept: list[np.ndarray] = []
    draws = 0
    while len(kept) < n:
        batch = rng.uniform(lower, upper, size=(max(n - len(kept), 16), lower.size))
        for q in batch:
            if draws >= max_draws:
                raise ValueError(f"only {len(kept)} of {n} collision-free configurations in {draws} draws")
            draws += 1
            if world is None or world.min_clearance(q) >= 0.0:
                kept.append(q)
                if len(kept) == n:
                    break
    qs = np.asarray(kept)
    poses = robot.fk_batch(qs)
    log.debug("random pose set: %d targets, %d colliding draws rejected", n, draws - n)
    return PoseSet(q=qs, poses=poses, rejected=draws - n)

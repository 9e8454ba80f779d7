"""Certified screening of collision pairs between nearby configurations.

Along a path consecutive configurations differ by a few milliradians, and most robot-obstacle
pairs are far from their required distance; querying FCL for every pair at every waypoint is
most of the cost of a waypoint. When joint ``j`` turns by ``dq_j``, a point at distance ``rho_j``
from its axis moves by at most ``|dq_j| rho_j``. Along the straight joint-space segment from
``q_ref`` to ``q`` the distance to axis ``j`` changes only through the joints after ``j``, each
moving the point by at most ``|dq_k| R_k`` (``R_k``: a configuration-independent lever bound,
link offsets along the chain plus the element's bounding radius), so every point of an element
moves by at most

    delta = sum_j |dq_j| (rho_j(q_ref) + sum_{k>j} |dq_k| R_k)

(``rho_j(q_ref)``: element centre to axis ``j`` at ``q_ref`` plus the bounding radius), and
``gap(q) >= gap(q_ref) - delta`` (robot-obstacle), ``- delta_a - delta_b`` (self pairs). A pair
is queried exactly only when that lower bound falls below :data:`REFRESH` [m]; otherwise the
bound stands in for it. So every gap below ``REFRESH`` is exact and no violation can be missed;
larger gaps are reported as certified lower bounds.

Only revolute chains of primitive elements are screened (a prismatic joint changes the lever
arms, a mesh element has no cheap radius); otherwise every pair is always queried.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

log = logging.getLogger(__name__)

#: pairs whose certified lower bound is below this are queried exactly [m]
REFRESH = 0.005
#: once a query is due, pairs with a bound below this are refreshed with it (one FK and
#: placement pass serves them all, and their next refreshes fall together) [m]
REFRESH_BATCH = 0.06

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}


@dataclass(frozen=True)
class PairGaps:
    """Gaps ``distance - required`` (P,) [m] at one configuration.

    Attributes:
        gap: exact where ``exact``, else a certified lower bound (>= REFRESH).
        exact: (P,) which gaps come from an FCL query at this configuration.
        pairs: (P,) pair names.
        distance: (P,) the FCL distance where exact, NaN elsewhere [m].
        required: (P,) the required distance [m].
    """

    gap: np.ndarray
    exact: np.ndarray
    pairs: tuple[str, ...]
    distance: np.ndarray
    required: np.ndarray


def _bounding_radius(geometry: Any) -> float | None:
    name = type(geometry).__name__
    if name == "Sphere":
        return float(geometry.radius)
    if name in ("Cylinder", "Capsule", "Cone"):
        return float(np.hypot(geometry.radius, geometry.halfLength) + (geometry.radius if name == "Capsule" else 0.0))
    if name == "Box":
        return float(np.linalg.norm(geometry.halfSide))
    return None


def _joint_axis(jm: Any) -> np.ndarray:
    name = jm.shortname()
    if name == "JointModelRevoluteUnaligned":
        a = np.asarray(jm.extract().axis, dtype=float)
        return a / np.linalg.norm(a)
    return np.eye(3)["XYZ".index(name[-1])]


def element_reach(robot: Any) -> np.ndarray | None:
    """(E, nq) ``R_j`` per collision element [m] (0 for joints that do not move it), or None
    if the model cannot be screened."""
    model = robot.model
    for j in range(1, model.njoints):
        if model.joints[j].shortname() not in _REVOLUTE:
            return None
    geoms = list(robot.collision_model.geometryObjects)
    out = np.zeros((len(geoms), model.nq))
    for e, g in enumerate(geoms):
        rad = _bounding_radius(g.geometry)
        if rad is None:
            return None
        length = float(np.linalg.norm(g.placement.translation)) + rad
        k = int(g.parentJoint)
        # walk up the chain: the lever from joint k's origin grows by each joint offset
        while k > 0:
            out[e, model.joints[k].idx_q] = length
            length += float(np.linalg.norm(model.jointPlacements[k].translation))
            k = int(model.parents[k])
    return out


class PairScreen:
    """Per-pair reference gaps and levers, and the bound that certifies skipping a query.

    Args:
        robot: the Robot (its ``collision_model`` must be the one the world uses).
        world: the CollisionWorld (``pair_names``, ``required``, ``distances(q, pairs=...)``).
    """

    def __init__(self, robot: Any, world: Any) -> None:
        self.world = world
        self.model = robot.model
        self._data = robot.model.createData()
        self.names = tuple(world.pair_names)
        self.required = np.asarray(world.required, dtype=float)
        n = len(self.names)
        nq = int(robot.nq)
        reach = element_reach(robot)
        geoms = list(robot.collision_model.geometryObjects)
        elements = {g.name: i for i, g in enumerate(geoms)}
        self.enabled = reach is not None and n > 0
        self._side_a = np.zeros(n, dtype=np.int64)
        self._side_b = np.full(n, -1, dtype=np.int64)
        if self.enabled:
            for p, name in enumerate(self.names):
                a, _, b = name.partition(":")
                if a not in elements:
                    self.enabled = False
                    break
                self._side_a[p] = elements[a]
                self._side_b[p] = elements.get(b, -1)  # another element: a self pair
        if not self.enabled:
            if n:
                log.debug("pair screening off: not a revolute chain of primitive elements")
            reach = np.zeros((len(geoms), nq))
        self._reach = reach
        self._self = self._side_b >= 0
        # R per pair (both sides for self pairs)
        self.reach = reach[self._side_a] + np.where(self._self[:, None], reach[np.maximum(self._side_b, 0)], 0.0)
        self._elem_joint = np.array([int(g.parentJoint) for g in geoms], dtype=np.int64)
        self._elem_place = [g.placement for g in geoms]
        self._elem_rad = np.array([_bounding_radius(g.geometry) or 0.0 for g in geoms])
        self._moves = reach > 0  # (E, nq): joint j moves element e
        self._place_t = np.array([pl.translation for pl in self._elem_place]).reshape(-1, 3)
        self._joint_of_q = np.zeros(nq, dtype=np.int64)
        for j in range(1, self.model.njoints):
            self._joint_of_q[self.model.joints[j].idx_q] = j
        self._axes_local = np.array([_joint_axis(self.model.joints[int(j)]) if self.enabled else np.zeros(3)
                                     for j in self._joint_of_q]).reshape(-1, 3)
        self.q_ref = np.full((n, nq), np.nan)
        self.gap_ref = np.full(n, -np.inf)
        self.lever = np.zeros((n, nq))  # rho at q_ref per pair (both sides for self pairs)
        self.n_queries = 0
        self.n_pair_queries = 0

    def _rho(self, q: np.ndarray) -> np.ndarray:
        """(E, nq) element centre to joint axis distance plus bounding radius at ``q`` [m]."""
        pin.forwardKinematics(self.model, self._data, q)
        mats = self._data.oMi.tolist()
        rot = np.array([m.rotation for m in mats])
        trans = np.array([m.translation for m in mats])
        ej = self._elem_joint
        centres = np.einsum("eik,ek->ei", rot[ej], self._place_t) + trans[ej]
        jq = self._joint_of_q
        axes = np.einsum("jik,jk->ji", rot[jq], self._axes_local)
        v = centres[:, None, :] - trans[jq][None, :, :]  # (E, nq, 3)
        along = np.einsum("ejk,jk->ej", v, axes)
        perp = np.sqrt(np.maximum(np.einsum("ejk,ejk->ej", v, v) - along**2, 0.0))
        return np.where(self._moves, perp + self._elem_rad[:, None], 0.0)

    def bound(self, q: np.ndarray) -> np.ndarray:
        """(P,) certified bound on |gap(q) - gap(q_ref)| per pair [m] (NaN if never queried)."""
        a = np.abs(np.asarray(q, dtype=float) - self.q_ref)
        # sum_{k>j} a_k R_k, per pair and joint
        ar = a * self.reach
        tail = np.cumsum(ar[:, ::-1], axis=1)[:, ::-1] - ar
        return np.einsum("pj,pj->p", a, self.lever + tail)

    def gaps(self, q: np.ndarray) -> PairGaps:
        q = np.asarray(q, dtype=float)
        n = len(self.names)
        if self.enabled:
            lower = self.gap_ref - self.bound(q)  # NaN (never queried) compares False below
            todo = np.flatnonzero(~(lower >= REFRESH))
            if todo.size:
                todo = np.flatnonzero(~(lower >= REFRESH_BATCH))
        else:
            lower = np.full(n, -np.inf)
            todo = np.arange(n)
        if not todo.size:
            return PairGaps(gap=lower, exact=np.zeros(n, dtype=bool), pairs=self.names,
                            distance=np.full(n, np.nan), required=self.required)
        gap = lower.copy()
        exact = np.zeros(n, dtype=bool)
        dist = np.full(n, np.nan)
        if todo.size:
            d = self.world.distances(q, pairs=todo) if todo.size < n else self.world.distances(q)
            g = np.asarray(d.distance) - np.asarray(d.required)
            gap[todo], exact[todo], dist[todo] = g, True, d.distance
            self.q_ref[todo] = q
            self.gap_ref[todo] = g
            if self.enabled:
                rho = self._rho(q)
                lev = rho[self._side_a[todo]]
                sb = self._side_b[todo]
                lev = lev + np.where((sb >= 0)[:, None], rho[np.maximum(sb, 0)], 0.0)
                self.lever[todo] = lev
            self.n_queries += 1
            self.n_pair_queries += int(todo.size)
        return PairGaps(gap=gap, exact=exact, pairs=self.names, distance=dist, required=self.required)

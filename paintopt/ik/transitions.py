"""Spray-off motions checked and re-planned in joint space, between IK and timing.

The timing stage joins consecutive usable waypoints by a spline; between strokes, and across
waypoints the IK had to skip, that is a joint-space move nobody aimed. Here every such move is
checked against the collision world (the straight joint-space line, sampled finely); one that
comes closer than the required clearance is re-planned with a bidirectional RRT in joint space
(RRT-Connect), shortened, and inserted as spray-off via waypoints, so a valid output never
swings the arm through the part between two strokes. Skipped spray waypoints end the spray
before them and start it again after them: a gap is never bridged with the gun on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from itertools import pairwise
from typing import TYPE_CHECKING, Any

import numpy as np

from paintopt.exceptions import NoSolutionFound
from paintopt.ik.base import FLIP_STEP
from paintopt.ik.tilt import tilt_key
from paintopt.types import STATUS_OK, STATUS_SKIPPED, JointPath, ToolPath, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.robot.model import Robot
    from paintopt.validate.checks import Dense

log = logging.getLogger(__name__)

#: [rad] largest joint step between collision checks along a straight joint-space move
CHECK_STEP = 0.03
#: [rad] RRT extension step
RRT_STEP = 0.25
#: RRT nodes per tree before giving up on a move
RRT_MAX_NODES = 1500
#: [rad] spacing of the via waypoints laid along a re-planned move (the spline then follows it)
VIA_STEP = 0.15
#: [rad] a checked straight move longer than this gets vias along it too
LONG_MOVE = 3 * VIA_STEP
#: [rad] a timed spray-off move shorter than this is not tightened with vias
MIN_VIA_MOVE = 0.25 * VIA_STEP
#: [m] a sprayed motion between two waypoints of which one keeps less than this beyond its required
#: clearance is swept for a dip below it (the validator sweeps every sample; a stroke step of ~1 cm
#: does not bring the arm 5 mm nearer an obstacle than both its ends)
DIP_WINDOW = 0.005


@dataclass(frozen=True)
class TransitionReport:
    """What the transition stage did.

    Attributes:
        checked: spray-off moves checked.
        replanned: per re-planned move: waypoints (from, to), vias inserted, clearance [m] of the
            straight move that was refused, and the pair that was too close.
        spray_gaps: waypoints whose spray was switched off because a neighbour was skipped.
    """

    checked: int
    replanned: tuple[dict[str, Any], ...]
    spray_gaps: int

    def as_dict(self) -> dict[str, Any]:
        return {"checked": self.checked, "replanned": list(self.replanned), "spray_gaps": self.spray_gaps}


def spray_off_around_skipped(tool_path: ToolPath, joint_path: JointPath) -> tuple[ToolPath, int]:
    """Spray off into and out of every skipped waypoint: the stroke ends before the gap and starts
    again after it; likewise across a configuration flip left inside a stroke (a joint step above
    :data:`paintopt.ik.base.FLIP_STEP`), where the gun's tilt changes (:mod:`paintopt.ik.tilt`),
    and into a waypoint whose previous usable one belongs to another stroke or is a via. Returns the
    tool path and how many spray flags were switched off."""
    is_skipped = np.asarray(joint_path.status) == STATUS_SKIPPED
    q = np.asarray(joint_path.q, dtype=float)
    spray = np.asarray(tool_path.spray, dtype=bool).copy()
    before = int(spray.sum())
    spray[is_skipped] = False
    # the move into a waypoint is sprayed only from the previous usable waypoint of the same
    # stroke with nothing skipped between (a via inserted after a gap does not carry the spray)
    used = np.flatnonzero(~is_skipped)
    stroke = np.asarray(tool_path.stroke)
    if len(used) > 1:
        a, b = used[:-1], used[1:]
        cut = (b - a > 1) | (stroke[a] != stroke[b]) | (stroke[b] < 0)
        # where the gun's tilt changes (paintopt.ik.tilt) the TCP jumps sideways: not painted
        keys = [tilt_key(r) for r in (joint_path.reasons or [""] * len(joint_path))]
        cut |= np.array([keys[i] != keys[j] for i, j in zip(a.tolist(), b.tolist(), strict=True)], dtype=bool)
        # a configuration flip the IK left inside a stroke breaks it too: that move is planned
        # as a spray-off transition, never painted as a joint-space swing
        with np.errstate(invalid="ignore"):
            flip = spray[b] & (np.max(np.abs(q[b] - q[a]), axis=1) > FLIP_STEP)
        if flip.any():
            log.info("spray off across %d configuration flips inside strokes (waypoints %s): the arm turns "
                        "over there and the move is planned as a transition", int(flip.sum()),
                        ", ".join(map(str, b[flip][:5].tolist())))
        spray[b[cut | flip]] = False
    if len(used):
        spray[used[0]] = False
        lead = np.zeros(len(spray), bool) if tool_path.lead is None else np.asarray(tool_path.lead, bool)
        if used[-1] < len(spray) - 1 or lead[used[-1]]:
            # the path's tail (its retreat) is skipped, or it ends on a lead (no retreat laid: out of
            # reach): it ends at rest on a stroke; not while spraying, where the timing cannot hold any
            # speed and the film would pile up (a stroke end on the part is the crawl check's)
            spray[used[-1]] = False
    return replace(tool_path, spray=spray), before - int(spray.sum())


class _Checker:
    """Clearance along joint-space segments, the endpoints' own clearance as the floor."""

    def __init__(self, world: CollisionWorld, lower: np.ndarray, upper: np.ndarray) -> None:
        self.world = world
        self.lower, self.upper = lower, upper
        self.calls = 0

    def clearance(self, q: np.ndarray) -> float:
        self.calls += 1
        return self.world.min_clearance(q)

    def shortfall(self, q: np.ndarray) -> float:
        """``min(0, clearance(q))`` [m], exact only where q is short of clearance (rare)."""
        self.calls += 1
        return 0.0 if self.world.is_clear(q) else min(0.0, self.clearance(q))

    def segment_ok(self, qa: np.ndarray, qb: np.ndarray, floor: float) -> bool:
        n = max(int(np.ceil(np.max(np.abs(qb - qa)) / CHECK_STEP)), 1)
        for t in np.linspace(0.0, 1.0, n + 1)[1:]:
            self.calls += 1
            if not self.world.is_clear(qa + t * (qb - qa), slack=-floor):
                return False
        return True

    def worst_on_segment(self, qa: np.ndarray, qb: np.ndarray) -> float:
        n = max(int(np.ceil(np.max(np.abs(qb - qa)) / CHECK_STEP)), 1)
        return min(self.clearance(qa + t * (qb - qa)) for t in np.linspace(0.0, 1.0, n + 1))


def _rrt_connect(chk: _Checker, qa: np.ndarray, qb: np.ndarray, floor: float,
                 rng: np.random.Generator) -> list[np.ndarray] | None:
    """A joint-space path qa .. qb whose segments keep ``floor`` clearance, or None."""
    trees = [[qa], [qb]]
    parents: list[list[int]] = [[-1], [-1]]

    def extend(k: int, target: np.ndarray) -> tuple[int, bool]:
        if len(trees[k]) >= RRT_MAX_NODES:
            return -1, False
        nodes = np.asarray(trees[k])
        i = int(np.argmin(np.max(np.abs(nodes - target), axis=1)))
        q = nodes[i]
        d = target - q
        step = np.max(np.abs(d))
        reached = step <= RRT_STEP
        q_new = target if reached else q + d * (RRT_STEP / step)
        if not chk.segment_ok(q, q_new, floor):
            return -1, False
        trees[k].append(q_new)
        parents[k].append(i)
        return len(trees[k]) - 1, reached

    def branch(k: int, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(trees[k][i])
            i = parents[k][i]
        return out

    for it in range(2 * RRT_MAX_NODES):
        a = it % 2
        sample = rng.uniform(chk.lower, chk.upper) if rng.random() > 0.1 else trees[1 - a][0]
        i, _ = extend(a, sample)
        if i < 0:
            continue
        # connect the other tree toward the new node as far as it goes
        target = trees[a][i]
        while True:
            j, reached = extend(1 - a, target)
            if j < 0:
                break
            if reached:
                pa, pb = branch(a, i), branch(1 - a, j)
                path = pa[::-1] + pb[1:] if a == 0 else pb[::-1] + pa[1:]
                return path
        if max(len(trees[0]), len(trees[1])) >= RRT_MAX_NODES:
            break
    return None


def _shortcut(chk: _Checker, path: list[np.ndarray], floor: float, rng: np.random.Generator,
              rounds: int = 60) -> list[np.ndarray]:
    path = list(path)
    for _ in range(rounds):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False).tolist())
        if j - i < 2:
            continue
        if chk.segment_ok(path[i], path[j], floor):
            path = path[:i + 1] + path[j:]
    return path


def _densify(path: list[np.ndarray]) -> np.ndarray:
    """The interior points of ``path`` plus points every ``VIA_STEP`` along its segments."""
    out: list[np.ndarray] = []
    for a, b in pairwise(path):
        n = max(int(np.ceil(np.max(np.abs(b - a)) / VIA_STEP)), 1)
        out.extend(a + t * (b - a) for t in np.linspace(0.0, 1.0, n + 1)[1:])
    return np.asarray(out[:-1])  # the last one is the move's end waypoint itself


def plan_transitions(
    tool_path: ToolPath,
    joint_path: JointPath,
    robot: Robot,
    world: CollisionWorld | None,
    *,
    rng: np.random.Generator | None = None,
) -> tuple[ToolPath, JointPath, TransitionReport]:
    """Check every spray-off move between consecutive usable waypoints (counting moves across
    skipped waypoints as spray-off: :func:`spray_off_around_skipped` makes them so, after the
    feasibility report has seen the original flags); re-plan the ones that collide.

    Args:
        tool_path, joint_path: the IK's input and output (same length).
        robot: the robot (``fk``, joint limits).
        world: the :class:`~paintopt.collision.CollisionWorld`, or None (nothing to check).
        rng: for the RRT's samples; default ``default_rng(0)``.

    Returns:
        the tool path and joint path with via waypoints inserted (stroke -1, spray off), and the
        report.

    Raises:
        NoSolutionFound: a move collides and no collision-free route was found; names the
            waypoints, their xyz and the pair that was too close.
    """
    gapped, gaps = spray_off_around_skipped(tool_path, joint_path)
    if world is None or len(tool_path) < 2:
        return tool_path, joint_path, TransitionReport(0, (), gaps)
    rng = rng if rng is not None else np.random.default_rng(0)
    model = robot.model
    chk = _Checker(world, np.asarray(model.lowerPositionLimit, float), np.asarray(model.upperPositionLimit, float))
    q = np.asarray(joint_path.q, dtype=float)
    usable = np.flatnonzero(np.all(np.isfinite(q), axis=1) & (np.asarray(joint_path.status) != STATUS_SKIPPED))
    spray = np.asarray(gapped.spray, dtype=bool)
    inserts: list[tuple[int, np.ndarray]] = []
    replanned: list[dict[str, Any]] = []
    checked = 0
    for a, b in pairwise(usable.tolist()):
        if spray[a + 1:b + 1].any():
            continue  # painting: the IK placed every waypoint of it
        checked += 1
        qa, qb = q[a], q[b]
        floor = min(chk.shortfall(qa), chk.shortfall(qb)) - 1e-4
        if chk.segment_ok(qa, qb, floor):
            if np.max(np.abs(qb - qa)) > LONG_MOVE:
                # the spline through the two ends alone may bow away from the line just checked
                inserts.append((b, _densify([qa, qb])))
            continue
        worst = chk.worst_on_segment(qa, qb)
        path = _rrt_connect(chk, qa, qb, floor, rng)
        if path is None:
            pa, pb = np.round(tool_path.poses[a, :3, 3], 3).tolist(), np.round(tool_path.poses[b, :3, 3], 3).tolist()
            raise NoSolutionFound(
                f"transitions: the spray-off move from waypoint {a} (tcp at {pa}) to waypoint {b} (tcp at {pb}) "
                f"comes {1e3 * -worst:.1f} mm inside the required clearance and no collision-free joint-space route "
                f"was found ({RRT_MAX_NODES} RRT nodes per tree)", waypoints=[a, b], result=joint_path)
        vias = _densify(_shortcut(chk, path, floor, rng))
        if len(vias):
            inserts.append((b, vias))
        replanned.append({"from": a, "to": b, "vias": int(len(vias)), "straight_clearance_m": float(worst)})
    if replanned:
        log.info("transitions: %d of %d spray-off moves re-planned around collisions (%d vias, %d clearance checks)",
                 len(replanned), checked, sum(r["vias"] for r in replanned), chk.calls)
    tool_path, joint_path = _insert(tool_path, joint_path, inserts, robot, world)
    return tool_path, joint_path, TransitionReport(checked, tuple(replanned), gaps)


def _insert(tool_path: ToolPath, joint_path: JointPath, inserts: list[tuple[int, np.ndarray]], robot: Robot,
            world: CollisionWorld) -> tuple[ToolPath, JointPath]:
    """Via waypoints (configurations ``vias``) before waypoint ``b``, for each (b, vias)."""
    if not inserts:
        return tool_path, joint_path
    order = np.arange(len(tool_path), dtype=float)
    keys = [order]
    rows_q = []
    for b, vias in inserts:
        keys.append(b - 1.0 + np.linspace(0.0, 1.0, len(vias) + 2)[1:-1])
        rows_q.append(vias)
    key = np.concatenate(keys)
    perm = np.argsort(key, kind="stable")
    new_q = np.vstack(rows_q)
    k = len(new_q)
    poses = np.asarray([robot.fk(qq) for qq in new_q])

    def cat(old: np.ndarray, new: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(old), new])[perm]

    nan3 = np.full((k, 3), np.nan)
    pos = cat(tool_path.poses, poses)[:, :3, 3]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    lead = None if tool_path.lead is None else cat(tool_path.lead, np.zeros(k, bool))
    tp = replace(tool_path, poses=cat(tool_path.poses, poses), stroke=cat(tool_path.stroke, np.full(k, -1)),
                 spray=cat(tool_path.spray, np.zeros(k, bool)), arc_length=arc,
                 surface_point=cat(tool_path.surface_point, nan3), surface_normal=cat(tool_path.surface_normal, nan3),
                 lead=lead, strokes=None)
    clear = np.array([world.min_clearance(qq) for qq in new_q])
    reasons = tuple(np.concatenate([np.asarray(joint_path.reasons or [""] * len(joint_path), dtype=object),
                                    np.full(k, "", dtype=object)])[perm].tolist())
    jp = replace(joint_path, q=cat(joint_path.q, new_q), status=cat(joint_path.status, np.full(k, STATUS_OK)),
                 position_error=cat(joint_path.position_error, np.zeros(k)),
                 axis_error_deg=cat(joint_path.axis_error_deg, np.zeros(k)),
                 solve_time=cat(joint_path.solve_time, np.zeros(k)),
                 iterations=cat(joint_path.iterations, np.zeros(k, dtype=np.asarray(joint_path.iterations).dtype)),
                 min_clearance=cat(joint_path.min_clearance, clear), reasons=reasons)
    return tp, jp




def tighten_spray_off_moves(
    tool_path: ToolPath, joint_path: JointPath, trajectory: Trajectory, robot: Robot, world: CollisionWorld | None,
) -> tuple[ToolPath, JointPath, int]:
    """Check the *timed* spray-off motion, not only the straight joint moves
    :func:`plan_transitions` checked: the spline joins a stroke's end tangent to the next move and
    may bow off the checked line (past a stroke whose lead-out was left out, into the part). Where
    a spray-off sample is short of the clearance its two ends have, points on the checked straight
    move are inserted as vias, so the re-timed spline keeps to it.

    Returns:
        the tool path and joint path with the vias, and how many moves were tightened (0: the
        timed motion is clear and nothing changed).
    """
    if world is None or trajectory.spline is None:
        return tool_path, joint_path, 0
    wt = np.asarray(trajectory.waypoint_time, dtype=float)
    used = np.flatnonzero(np.isfinite(wt))
    if len(used) < 2:
        return tool_path, joint_path, 0
    from paintopt.validate.checks import collision_sweep  # the validator's own sweep: what it will see

    q_wp = np.asarray(joint_path.q, dtype=float)
    t = np.asarray(trajectory.t, dtype=float)
    off = np.flatnonzero(~np.asarray(trajectory.spray, dtype=bool))
    hit = np.zeros(len(t), dtype=bool)
    # the spray-off samples alone (the sweep's bounds hold between any two samples it is given)
    hit[off] = collision_sweep(world, np.asarray(trajectory.q, dtype=float)[off], robot)[0]
    seg = np.clip(np.searchsorted(wt[used], t, side="right") - 1, 0, len(used) - 2)
    bad: set[int] = set()
    for g in np.unique(seg[hit]).tolist():
        a, b = used[g], used[g + 1]
        # a move whose own ends are short of the clearance (the IK accepted them) is not the spline's doing;
        # nor is one too short for a via (they would crowd the spline's knots, and it swings between them)
        if world.is_clear(q_wp[a]) and world.is_clear(q_wp[b]) and np.max(np.abs(q_wp[b] - q_wp[a])) > MIN_VIA_MOVE:
            bad.add(g)
    if not bad:
        return tool_path, joint_path, 0
    inserts = []
    for g in sorted(bad):
        a, b = used[g], used[g + 1]
        qa, qb = q_wp[a], q_wp[b]
        n = max(int(np.ceil(np.max(np.abs(qb - qa)) / (0.25 * VIA_STEP))), 4)
        inserts.append((b, qa + np.linspace(0.0, 1.0, n + 1)[1:-1, None] * (qb - qa)))
    log.info(
        "transitions: %d timed spray-off moves bowed off their checked line into the clearance; "
        "tightened with vias (waypoints %s)",
        len(bad),
        ", ".join(f"{used[g]}-{used[g + 1]}" for g in sorted(bad)[:5]),
    )
    tp, jp = _insert(tool_path, joint_path, inserts, robot, world)
    return tp, jp, len(bad)


def stroke_dips(tool_path: ToolPath, joint_path: JointPath, trajectory: Trajectory, robot: Robot,
                world: CollisionWorld | None, *, dense: Dense | None = None) -> tuple[list[int], str]:
    """The stroke waypoints between which the *timed*, sprayed motion comes closer than required
    to the collision world, though the IK accepted both ends (its constraints hold at the waypoints
    only), or next to which a spray-off move too short for a via does: the stroke ends of each such
    motion, and why (the pair and how far short). Only motions with an end within
    :data:`DIP_WINDOW` of its required clearance are swept (the validator's own sweep).
    ``dense``: the trajectory as :func:`paintopt.validate.checks.densify` samples it, if at hand.
    """
    if world is None or trajectory.spline is None:
        return [], ""
    from paintopt.validate.checks import collision_sweep, densify  # the validator's own sampling and sweep

    wt = np.asarray(trajectory.waypoint_time, dtype=float)
    used = np.flatnonzero(np.isfinite(wt))
    if len(used) < 2:
        return [], ""
    slack = np.asarray(joint_path.min_clearance, dtype=float)
    q = np.asarray(joint_path.q, dtype=float)
    stroke = np.asarray(tool_path.stroke)
    wet = np.asarray(tool_path.spray, dtype=bool)
    a, b = used[:-1], used[1:]
    low = np.fmin(slack[a], slack[b])
    # a sprayed motion, or one leaving or joining a stroke too short for a via to straighten
    # (tighten_spray_off_moves' job otherwise): the spline carries the stroke's motion into it
    short = np.max(np.abs(q[b] - q[a]), axis=1) <= MIN_VIA_MOVE
    near = (((stroke[b] >= 0) & wet[b]) | (((stroke[a] >= 0) | (stroke[b] >= 0)) & short)) & ~(low >= DIP_WINDOW)
    if not near.any():  # NaN (unchecked) is swept too
        return [], ""
    dense = densify(trajectory, robot) if dense is None else dense  # as the validator samples it
    seg = np.clip(np.searchsorted(wt[used], dense.t, side="right") - 1, 0, len(used) - 2)
    pick = np.flatnonzero(near[seg])
    if not len(pick):
        return [], ""
    hit, _, worst, _ = collision_sweep(world, dense.q[pick], robot)
    if not hit.any():
        return [], ""
    bad = np.unique(seg[pick[hit]])
    pair, gap = min(worst.items(), key=lambda kv: kv[1])
    first = int(a[bad[0]])
    why = (f"the timed motion between waypoints {first} and {int(b[bad[0]])} brings {pair} "
           f"{1e3 * -gap:.2f} mm inside its clearance (the IK holds it at the waypoints only)")
    return sorted({int(w) for g in bad.tolist() for w in (a[g], b[g]) if stroke[w] >= 0}), why


def off_path_strokes(tool_path: ToolPath, joint_path: JointPath, trajectory: Trajectory, robot: Robot, *,
                     max_position_error: float, max_axis_error_deg: float, dense: Dense | None = None
                     ) -> tuple[list[int], str]:
    """The stroke waypoints between which the *timed*, sprayed motion strays from the stroke by more
    than the validator allows (``limits.max_position_error`` [m], ``limits.max_axis_error_deg``
    [deg]), measured as the validator measures it: a joint swing between two accepted waypoints
    (the IK matches the poses at the waypoints only). The ends of each such motion, and why."""
    if trajectory.spline is None:
        return [], ""
    from paintopt.validate.checks import densify, sprayed_deviation

    wt = np.asarray(trajectory.waypoint_time, dtype=float)
    ok = np.asarray(joint_path.reached, dtype=bool) & np.isfinite(wt)
    dense = densify(trajectory, robot) if dense is None else dense
    dev = sprayed_deviation(trajectory, dense, tool_path, ok)
    if dev is None:
        return [], ""
    _, seg_a, seg_b, seg, dist, ang = dev
    bad_sample = (dist > max_position_error) | (ang > max_axis_error_deg)
    if not bad_sample.any():
        return [], ""
    bad = np.unique(seg[bad_sample])
    worst = int(np.argmax(np.where(bad_sample, dist, -np.inf)))
    a, b = int(seg_a[seg[worst]]), int(seg_b[seg[worst]])
    q = np.asarray(joint_path.q, dtype=float)
    why = (f"the timed motion between waypoints {a} and {b} strays {1e3 * dist[worst]:.2f} mm / "
           f"{ang[worst]:.2f} deg from the stroke (joint step {np.max(np.abs(q[b] - q[a])):.2f} rad; "
           f"the IK matches the poses at the waypoints only)")
    stroke = np.asarray(tool_path.stroke)
    return sorted({int(w) for g in bad.tolist() for w in (seg_a[g], seg_b[g]) if stroke[w] >= 0}), why

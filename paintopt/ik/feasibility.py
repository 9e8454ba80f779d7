"""Which waypoints of a solved path are not usable, why, and how much paint that costs.

``check_feasibility(tool_path, joint_path, allow_skip=...)`` lists every waypoint whose status is
not ``ok`` (unreached, reached only in collision or at a joint limit, skipped) with the solver's
reason, and measures what skipping them would lose: the spray length of every spray-on segment
with a bad end, and the surface points of the bad spray-on waypoints. If a spray-on waypoint is
bad and skipping is not allowed it raises :class:`~paintopt.exceptions.NoSolutionFound`.
Approach, transition and retreat waypoints (spray off) are listed but never raise: a planner
may route around them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from paintopt.exceptions import NoSolutionFound
from paintopt.types import STATUS_OK, JointPath, ToolPath

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WaypointProblem:
    """One waypoint that is not ``ok``.

    Attributes:
        index: waypoint index in the ToolPath / JointPath.
        status: ``unreached``, ``collision``, ``limit`` or ``skipped``.
        reason: what the solver or the check said.
        spray: whether the gun sprays into this waypoint.
        stroke: stroke index (-1 for approach / transition / retreat).
    """

    index: int
    status: str
    reason: str
    spray: bool
    stroke: int


@dataclass(frozen=True)
class FeasibilityReport:
    """Feasibility of one solved path.

    Attributes:
        problems: every waypoint that is not ``ok``, in path order.
        skipped_spray_length: total length [m] of the spray-on segments (into a spray-on
            waypoint) that have a bad waypoint at either end.
        skipped_surface_points: (K, 3) surface points [m] of the bad spray-on waypoints.
        n_waypoints: waypoints in the path.
        n_spray_waypoints: spray-on waypoints in the path.
    """

    problems: tuple[WaypointProblem, ...]
    skipped_spray_length: float
    skipped_surface_points: np.ndarray
    n_waypoints: int
    n_spray_waypoints: int

    @property
    def feasible(self) -> bool:
        """True if every waypoint is ``ok``."""
        return not self.problems

    @property
    def spray_problems(self) -> tuple[WaypointProblem, ...]:
        return tuple(p for p in self.problems if p.spray)

    def to_dict(self) -> dict:
        counts: dict[str, int] = {}
        for p in self.problems:
            counts[p.status] = counts.get(p.status, 0) + 1
        return {
            "feasible": self.feasible,
            "n_waypoints": self.n_waypoints,
            "n_spray_waypoints": self.n_spray_waypoints,
            "n_problems": len(self.problems),
            "n_spray_problems": len(self.spray_problems),
            "by_status": counts,
            "skipped_spray_length_m": self.skipped_spray_length,
            "skipped_surface_points": int(len(self.skipped_surface_points)),
            "problems": [
                {"index": p.index, "status": p.status, "reason": p.reason, "spray": p.spray, "stroke": p.stroke}
                for p in self.problems
            ],
        }


def check_feasibility(tool_path: ToolPath, joint_path: JointPath, *, allow_skip: bool) -> FeasibilityReport:
    """Report the waypoints of ``joint_path`` that are not ``ok`` (see the module docstring).

    Args:
        tool_path: the targets.
        joint_path: the IK result for them (same length).
        allow_skip: if False, bad spray-on waypoints raise instead of being reported.

    Raises:
        ValueError: the two paths differ in length.
        NoSolutionFound: spray-on waypoints are bad and ``allow_skip`` is False; carries their
            indices, reasons, and this report as ``result``.
    """
    m = len(tool_path)
    if len(joint_path) != m:
        raise ValueError(f"tool path has {m} waypoints but the joint path {len(joint_path)}")
    status = np.asarray(joint_path.status).astype(str)
    spray = np.asarray(tool_path.spray, dtype=bool)
    stroke = np.asarray(tool_path.stroke)
    reasons = list(joint_path.reasons) if len(joint_path.reasons) == m else [""] * m
    bad = status != STATUS_OK
    problems = tuple(
        WaypointProblem(int(i), str(status[i]), reasons[i] or f"status {status[i]}", bool(spray[i]), int(stroke[i]))
        for i in np.flatnonzero(bad)
    )
    # segment k-1 -> k sprays if waypoint k sprays; it is lost if either end is bad
    seg = np.diff(np.asarray(tool_path.arc_length, dtype=float))
    lost = spray[1:] & (bad[1:] | bad[:-1])
    skipped_length = float(np.sum(seg[lost])) if m > 1 else 0.0
    bad_spray = bad & spray
    pts = np.asarray(tool_path.surface_point, dtype=float)[bad_spray]
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    report = FeasibilityReport(problems, skipped_length, pts, m, int(spray.sum()))
    if problems:
        log.info("feasibility: %d of %d waypoints not ok (%d spraying), %.3f m of spray lost",
                 len(problems), m, int(bad_spray.sum()), skipped_length)
    if bad_spray.any() and not allow_skip:
        idx = [p.index for p in problems if p.spray]
        why = [p.reason for p in problems if p.spray]
        raise NoSolutionFound(
            f"{len(idx)} spray-on waypoint(s) of {m} cannot be used ({skipped_length:.3f} m of spray); "
            f"first: waypoint {idx[0]}: {why[0]}; set ik.allow_skip: true to skip them",
            waypoints=idx, reasons=why, result=report,
        )
    return report

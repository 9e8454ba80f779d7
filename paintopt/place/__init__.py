"""Placement advisor: where to put the part on the table (or the robot's base) so that the most of
its faceable surface is reached with margin, by closed-form reachability of sampled surface
points (no solve). See :mod:`paintopt.place.search` and :mod:`paintopt.place.reach`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from paintopt.place.search import Candidate, PlaceResult, SearchSettings, place

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Problem

__all__ = ["Candidate", "PlaceResult", "SearchSettings", "auto_pose_requested", "place", "placed_problem",
           "resolve_auto_pose"]


def auto_pose_requested(problem: Problem) -> bool:
    """True if the problem says ``scene.part.pose: auto``."""
    from paintopt.problem import AutoPose

    part = problem.scene.part
    return part is not None and isinstance(part.pose, AutoPose)


def placed_problem(problem: Problem, best: Candidate) -> Problem:
    """``problem`` with the part at ``best`` (x, y, yaw; the height and the resting roll and pitch kept)."""
    from paintopt.problem import AutoPose, Pose

    part = problem.scene.part
    assert part is not None
    pose = part.pose.start(problem.scene.table) if isinstance(part.pose, AutoPose) else part.pose
    new = Pose(xyz=(best.x, best.y, pose.xyz[2]), rpy=(pose.rpy[0], pose.rpy[1], best.yaw))
    scene = problem.scene.model_copy(update={"part": part.model_copy(update={"pose": new})})
    return problem.model_copy(update={"scene": scene})


def resolve_auto_pose(problem: Problem) -> tuple[Problem, dict[str, Any] | None]:
    """For ``scene.part.pose: auto``: run the advisor and return the problem with the best pose and
    the ``report.json`` ``placement`` entry; otherwise ``(problem, None)``."""
    if not auto_pose_requested(problem):
        return problem, None
    res = place(problem, top=1)
    best = res.best[0]
    entry = {"pose": "auto", "chosen": best.to_dict(), "time_s": round(res.time_s, 3),
             "evaluated": res.evaluated, "ik_calls": res.ik_calls, "margins": res.to_dict()["margins"]}
    return placed_problem(problem, best), entry

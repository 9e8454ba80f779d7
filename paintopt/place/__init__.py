"""Placement advisor: where to put the part on the table (or the robot's base) so that the most of
its faceable surface is reached with margin, by closed-form reachability of sampled surface
points (no solve). See :mod:`paintopt.place.search` and :mod:`paintopt.place.reach`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from paintopt.place.search import Candidate, PlaceResult, SearchSettings, place

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Problem

__all__ = ["Candidate", "PlaceResult", "SearchSettings", "auto_pose_requested", "place", "placed_problem",
           "placement_entry", "resolve_auto_pose"]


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


def placement_entry(result: PlaceResult, best: Candidate) -> dict[str, Any]:
    """The ``report.json`` ``placement`` mapping for the pose ``best`` of ``result``."""
    return {"pose": "auto", "chosen": best.to_dict(), "time_s": round(result.time_s, 3),
            "evaluated": result.evaluated, "ik_calls": result.ik_calls, "margins": result.to_dict()["margins"]}


def resolve_auto_pose(problem: Problem, *, top: int = 3) -> tuple[list[tuple[Problem, Candidate]], PlaceResult]:
    """For ``scene.part.pose: auto``: the advisor's ``top`` poses, best first, each as the problem
    with the part there, and the advisor's result.

    Raises:
        PaintoptError: the pose is not ``auto``, or no placement fits.
    """
    from paintopt.exceptions import PaintoptError

    if not auto_pose_requested(problem):
        raise PaintoptError("place: scene.part.pose is not auto")
    res = place(problem, top=top)
    return [(placed_problem(problem, c), c) for c in res.best], res

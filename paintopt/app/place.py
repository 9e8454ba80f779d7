"""``paintopt place PROBLEM.yaml``: the placement advisor's files, ``place.json``, ``place.png`` and
``place.yaml`` (the problem snippet with the best pose), written atomically."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import yaml

from paintopt.place.search import PlaceResult
from paintopt.problem import Problem

log = logging.getLogger(__name__)

OUTPUT_FILES = ("place.json", "place.png", "place.yaml")


def snippet(problem: Problem, result: PlaceResult) -> dict[str, Any]:
    """The problem keys that put the part (or the base) at the best pose."""
    from paintopt.problem import AutoPose

    best = result.best[0]
    if result.mode == "base":
        bp = problem.robot.base_pose
        return {"robot": {"base_pose": {"xyz": [round(best.x, 4), round(best.y, 4), bp.xyz[2]], "rpy": list(bp.rpy)}}}
    part = problem.scene.part
    if part is None:  # a scanned cloud: the move to make, as the object's new place
        s = result.surface
        return {"move_scanned_part": {"from_xy": [round(s.x0, 4), round(s.y0, 4)],
                                      "to_xy": [round(best.x, 4), round(best.y, 4)],
                                      "turn_deg": round(best.yaw - s.yaw0, 2)}}
    pose = part.pose.start(problem.scene.table) if isinstance(part.pose, AutoPose) else part.pose
    return {"scene": {"part": {"pose": {"xyz": [round(best.x, 4), round(best.y, 4), pose.xyz[2]],
                                        "rpy": [pose.rpy[0], pose.rpy[1], round(best.yaw, 2)]}}}}


def run_place(problem: Problem, *, out: Path | str | None = None, top: int = 3, base: bool = False,
              force: bool = False) -> tuple[PlaceResult, Path]:
    """Run the advisor and write its files; a scan file's part is placed from its scanned cloud.

    Raises:
        OutputDirError: before the search, if the output folder may not be written.
        PaintoptError: nothing to place, not a UR5, no placement fits.
    """
    from paintopt.export.folder import OutputDir
    from paintopt.place import place
    from paintopt.viz.plot_place import plot_place

    with OutputDir(out if out is not None else problem.outputs.dir, problem_file=problem.source, force=force,
                   merge=True, command="place") as target:
        cloud = None
        if problem.scene.part is None or problem.scan.source == "file":
            from paintopt.scan import scan

            cloud = scan(problem)  # the part as the file saw it
        result = place(problem, cloud=cloud, top=top, base=base)
        with target.write() as tmp:
            doc = {"problem": problem.name, "problem_file": str(problem.source) if problem.source else None,
                   **result.to_dict(), "snippet": snippet(problem, result)}
            (tmp / "place.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
            best, cur = result.best[0].reached_share, result.current.reached_share
            head = (f"# paintopt place {problem.name}: {100 * best:.1f} % of the raster surface reached with margin "
                    f"(the problem's own pose: {100 * cur:.1f} %)\n")
            (tmp / "place.yaml").write_text(head + yaml.safe_dump(doc["snippet"], sort_keys=False), encoding="utf-8")
            plot_place(result, problem.scene.table, tmp / "place.png", title=problem.name)
    return result, target.path

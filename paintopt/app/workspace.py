"""``paintopt workspace PROBLEM.yaml``: sample the reachable workspace, test the part box, draw the PNG."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from paintopt.exceptions import PaintoptError

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Problem
    from paintopt.robot.workspace import ReachCheck

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorkspaceVerdict:
    """What ``paintopt workspace`` found: ``ok`` (part box reachable tool-down, or no box to
    test), a one-line ``message``, the written ``plot`` and the per-point ``check`` (None for a
    real scan)."""

    ok: bool
    message: str
    plot: Path
    check: ReachCheck | None


def workspace_verdict(
    problem: Problem, *, out: Path | str | None = None, samples: int = 20000, seed: int = 0
) -> WorkspaceVerdict:
    """Sample the workspace, test the part box, write the PNG (CLI ``paintopt workspace``).

    Args:
        out: PNG file; default ``<outputs.dir>/workspace.png``.
        samples: uniform joint samples (plus as many tool-down candidates).
        seed: random seed.

    The verdict is ok if the part box (corners + centre, at the surface and at the standoff) is
    reachable with the tool down, or if there is no part to test.
    """
    from paintopt.robot.model import load_robot
    from paintopt.robot.workspace import check_reach, part_box, sample_workspace, shoulder_point
    from paintopt.viz.plot_workspace import plot_workspace

    robot = load_robot(problem.robot)
    rng = np.random.default_rng(seed)
    ws = sample_workspace(robot, samples=samples, rng=rng)
    corners = part_box(problem.scene.part)
    check: ReachCheck | None = None
    if corners is not None:
        centre = corners.mean(axis=0)
        pts = np.vstack([corners, centre])
        lift = np.array([0.0, 0.0, problem.coverage.standoff])
        names = tuple(f"corner{i}" for i in range(8)) + ("centre",)
        check = check_reach(
            robot,
            np.vstack([pts, pts + lift]),
            ws,
            labels=names + tuple(n + "+standoff" for n in names),
        )
    def draw(path: Path) -> None:
        plot_workspace(ws, path, table=problem.scene.table, part_corners=corners, check=check, title=problem.name)

    if out is not None:  # a PNG file the user named
        out_path = Path(out)
        if out_path.is_dir():
            raise PaintoptError(f"--out {out_path}: is a folder; give the PNG file to write")
        out_path.parent.mkdir(parents=True, exist_ok=True)
        draw(out_path)
    else:  # into the problem's output folder, as a paintopt output
        from paintopt.export.folder import atomic_output_dir

        with atomic_output_dir(problem.outputs.dir, merge=True, problem_file=problem.source,
                               command="workspace") as tmp:
            draw(tmp / "workspace.png")
        out_path = Path(problem.outputs.dir) / "workspace.png"
    reach = np.linalg.norm(ws.free_points - shoulder_point(robot), axis=1).max()
    log.info(
        "workspace: %d samples, %d tool-down, max TCP distance from the shoulder %.3f m; plot %s",
        ws.tcp.shape[0], int(ws.down.sum()), reach, out_path,
    )
    if check is None:
        return WorkspaceVerdict(True, f"workspace: no part box to test (real scan); plot written to {out_path}",
                                out_path, None)
    for lab, p, r, e in zip(check.labels, check.points, check.reachable, check.error, strict=True):
        if not r:
            log.info("not reachable with the tool down: %s at %s (best error %.3f m)", lab, np.round(p, 3).tolist(), e)
    n_ok, n = int(check.reachable.sum()), len(check.reachable)
    verdict = "INSIDE" if check.all_reachable else "NOT inside"
    message = (
        f"workspace: part box {verdict} the tool-down reach: {n_ok}/{n} test points reachable "
        f"(8 corners + centre, at the part and {problem.coverage.standoff:g} m above); plot written to {out_path}"
    )
    return WorkspaceVerdict(bool(check.all_reachable), message, out_path, check)

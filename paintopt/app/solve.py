"""The output folder of ``paintopt solve``: the stages' files (:func:`paintopt.pipeline.write_outputs`)
plus the plots and the playback page, drawn here from the solve's result."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from paintopt import pipeline

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.app.background import BackgroundJob
    from paintopt.export.folder import OutputDir
    from paintopt.pipeline import SolveResult, TimedPlan


def write_outputs(
    result: SolveResult,
    out_dir: Path | str | None = None,
    *,
    playback: bool | None = None,
    plots: bool | None = None,
    target: OutputDir | None = None,
    force: bool = False,
    background: Mapping[str, BackgroundJob] | None = None,
) -> Path:
    """Write the whole output folder atomically; returns its path.

    The files of :func:`paintopt.pipeline.write_outputs`, and ``plots/*.png`` (tool path, target
    vs achieved TCP path, joints, TCP speed, film thickness) and ``playback.html``.

    Args:
        out_dir: the folder (default ``outputs.dir``); ignored when ``target`` is given.
        playback, plots: write playback.html / plots/*.png (default ``outputs.playback`` / ``outputs.plots``).
        target: an entered :class:`~paintopt.export.folder.OutputDir`; default one made here.
        force: replace a paintopt output that holds files paintopt did not write.
        background: started workers (:func:`paintopt.app.background.start_jobs`) by job name
            (``plots``, ``playback``): that job is drawn there while the other files are written;
            the others are drawn here.

    Raises:
        OutputDirError: the folder may not be written (never a folder paintopt did not write).
    """
    problem = result.problem
    playback = problem.outputs.playback if playback is None else playback
    plots = problem.outputs.plots if plots is None else plots
    jobs = dict(background or {})
    before: list[tuple[str, pipeline.OutputWriter]] = []
    writers: list[tuple[str, pipeline.OutputWriter]] = []
    for name, wanted, dest, draw in (("plots", plots, "plots", write_plots),
                                     ("playback", playback, "playback.html", write_playback)):
        if not wanted:
            continue
        if name in jobs:
            before.append((name, functools.partial(_hand_over, jobs[name], result, dest)))
        else:
            writers.append((name, functools.partial(_draw, draw, result, dest)))
    return pipeline.write_outputs(result, out_dir, target=target, force=force, writers=writers, before=before)


def _draw(draw: Callable[[SolveResult, Path], object], result: SolveResult, dest: str, tmp: Path) -> None:
    draw(result, tmp / dest)


def _hand_over(job: BackgroundJob, result: SolveResult, dest: str, tmp: Path) -> Callable[[], None]:
    job.submit(result, tmp / dest)
    return job.wait


#: the plots of :func:`write_plots`: ``thickness`` needs the paint simulation, the others only the
#: timed plan (:class:`paintopt.pipeline.TimedPlan`), so they can be drawn while the solve goes on
PLOT_PARTS = ("thickness", "toolpath", "trajectory")


def write_plots(result: SolveResult | TimedPlan, folder: Path, parts: Sequence[str] = PLOT_PARTS) -> None:
    """``toolpath.png``, the trajectory plots and (with a paint simulation) ``thickness.png`` in ``folder``
    (``parts``: only those of :data:`PLOT_PARTS`)."""
    folder.mkdir(parents=True, exist_ok=True)
    paint = getattr(result, "paint", None)
    if "thickness" in parts and paint is not None:
        from paintopt.viz.plot_paint import plot_thickness

        plot_thickness(paint, folder / "thickness.png")
    if "toolpath" in parts:
        from paintopt.viz.plot_toolpath import plot_toolpath

        plot_toolpath(result.tool_path, result.cloud, folder / "toolpath.png")
    if "trajectory" in parts:
        from paintopt.viz.plot_trajectory import plot_trajectory

        limits = result.problem.limits
        plot_trajectory(result.trajectory, result.robot, result.tool_path, folder,
                        paint_speed=result.problem.spray.paint_speed, speed_tolerance=limits.speed_tolerance,
                        reference=limits.speed_reference)


def write_playback(result: SolveResult, path: Path) -> Path:
    """The self-contained playback page of the solve (:func:`paintopt.viz.write_playback_html`)."""
    from paintopt.viz import write_playback_html

    problem = result.problem
    return write_playback_html(
        path, result.robot, result.scene_meshes, result.cloud, result.tool_path, result.trajectory,
        spray_width=problem.spray.width, thickness=result.paint, title=problem.name,
    )

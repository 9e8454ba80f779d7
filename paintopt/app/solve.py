"""The output folder of ``paintopt solve``: the stages' files (:func:`paintopt.pipeline.write_outputs`)
plus the plots and the playback page, drawn here from the solve's result."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from paintopt import pipeline

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.export.folder import OutputDir
    from paintopt.pipeline import SolveResult


def write_outputs(
    result: SolveResult,
    out_dir: Path | str | None = None,
    *,
    playback: bool | None = None,
    plots: bool | None = None,
    target: OutputDir | None = None,
    force: bool = False,
) -> Path:
    """Write the whole output folder atomically; returns its path.

    The files of :func:`paintopt.pipeline.write_outputs`, and ``plots/*.png`` (tool path, target
    vs achieved TCP path, joints, TCP speed, film thickness) and ``playback.html``.

    Args:
        out_dir: the folder (default ``outputs.dir``); ignored when ``target`` is given.
        playback, plots: write playback.html / plots/*.png (default ``outputs.playback`` / ``outputs.plots``).
        target: an entered :class:`~paintopt.export.folder.OutputDir`; default one made here.
        force: replace a paintopt output that holds files paintopt did not write.

    Raises:
        OutputDirError: the folder may not be written (never a folder paintopt did not write).
    """
    problem = result.problem
    playback = problem.outputs.playback if playback is None else playback
    plots = problem.outputs.plots if plots is None else plots
    writers: list[tuple[str, pipeline.OutputWriter]] = []
    if plots:
        writers.append(("plots", lambda tmp: write_plots(result, tmp / "plots")))
    if playback:
        writers.append(("playback", lambda tmp: write_playback(result, tmp / "playback.html")))
    return pipeline.write_outputs(result, out_dir, target=target, force=force, writers=writers)


def write_plots(result: SolveResult, folder: Path) -> None:
    """``toolpath.png``, the trajectory plots and (with a paint simulation) ``thickness.png`` in ``folder``."""
    from paintopt.viz.plot_toolpath import plot_toolpath
    from paintopt.viz.plot_trajectory import plot_trajectory

    folder.mkdir(parents=True, exist_ok=True)
    if result.paint is not None:
        from paintopt.viz.plot_paint import plot_thickness

        plot_thickness(result.paint, folder / "thickness.png")
    plot_toolpath(result.tool_path, result.cloud, folder / "toolpath.png")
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

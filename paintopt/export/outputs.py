"""Write the trajectory files of an output folder in one call."""

from __future__ import annotations

from pathlib import Path

from paintopt.export.trajectory_io import write_trajectory_csv, write_trajectory_json
from paintopt.export.urscript import write_urscript
from paintopt.problem import OutputSettings, SpraySettings
from paintopt.types import ToolPath, Trajectory


def write_trajectory_files(
    out_dir: Path | str,
    trajectory: Trajectory,
    *,
    robot,
    tool_path: ToolPath,
    spray: SpraySettings,
    outputs: OutputSettings,
) -> dict[str, Path]:
    """``trajectory.csv``, ``trajectory.json`` and ``program.script`` (``outputs.urscript`` style)
    into ``out_dir`` (normally the temporary folder of :func:`atomic_output_dir`)."""
    out = Path(out_dir)
    names = getattr(robot, "joint_names", None)
    return {
        "trajectory.csv": write_trajectory_csv(out / "trajectory.csv", trajectory, spray=spray),
        "trajectory.json": write_trajectory_json(out / "trajectory.json", trajectory, names, spray=spray),
        "program.script": write_urscript(out / "program.script", trajectory, spray, robot=robot,
                                         tool_path=tool_path, mode=outputs.urscript),
    }

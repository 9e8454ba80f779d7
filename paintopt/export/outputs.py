"""Write the trajectory files of an output folder in one call."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from paintopt.export.trajectory_io import valve_command, write_trajectory_csv, write_trajectory_json
from paintopt.export.urscript import write_urscript
from paintopt.problem import OutputSettings, SpraySettings
from paintopt.types import ToolPath, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot


def write_trajectory_files(
    out_dir: Path | str,
    trajectory: Trajectory,
    *,
    robot: Robot,
    tool_path: ToolPath,
    spray: SpraySettings,
    outputs: OutputSettings,
) -> dict[str, Path]:
    """``trajectory.csv``, ``trajectory.json`` and ``program.script`` (``outputs.urscript`` style)
    into ``out_dir`` (normally the temporary folder of :func:`atomic_output_dir`), and with
    ``outputs.ros2`` the files under ``ros2/`` (:func:`paintopt.export.ros2.write_ros2`)."""
    out = Path(out_dir)
    names = robot.joint_names
    command = valve_command(trajectory, spray)  # once: every file switches the valve at the same samples
    files = {
        "trajectory.csv": write_trajectory_csv(out / "trajectory.csv", trajectory, spray=spray, command=command),
        "trajectory.json": write_trajectory_json(out / "trajectory.json", trajectory, names, spray=spray,
                                                 command=command),
        "program.script": write_urscript(out / "program.script", trajectory, spray, robot=robot,
                                         tool_path=tool_path, mode=outputs.urscript, command=command),
    }
    if outputs.ros2:
        from paintopt.export.ros2 import write_ros2

        files.update(write_ros2(out, trajectory, names, spray_command=command).files)
    return files

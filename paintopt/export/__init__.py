"""Exports: trajectory.csv / .json, program.script (URScript), report.json, atomic output folder."""

from paintopt.export.folder import atomic_output_dir
from paintopt.export.outputs import write_trajectory_files
from paintopt.export.report import report_json, write_report
from paintopt.export.trajectory_io import (
    read_trajectory_csv,
    read_trajectory_json,
    trajectory_to_dict,
    write_trajectory_csv,
    write_trajectory_json,
)
from paintopt.export.urscript import urscript_movel, urscript_servoj, write_urscript

__all__ = [
    "atomic_output_dir",
    "read_trajectory_csv",
    "read_trajectory_json",
    "report_json",
    "trajectory_to_dict",
    "urscript_movel",
    "urscript_servoj",
    "write_report",
    "write_trajectory_csv",
    "write_trajectory_files",
    "write_trajectory_json",
    "write_urscript",
]

"""Independent validation of timed trajectories (never imports ``paintopt.timing``).

``validate(trajectory, robot, tool_path, limits, spray, *, world=None) -> Validation``
"""

from paintopt.validate.checks import densify, speed_share, spray_intervals, validate
from paintopt.validate.report import trajectory_report

__all__ = ["densify", "speed_share", "spray_intervals", "trajectory_report", "validate"]

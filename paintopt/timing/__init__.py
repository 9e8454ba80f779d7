"""Time parameterization of joint paths (TOPP-RA): Path -> Constraints -> Algorithm.

``time_parameterize(joint_path, tool_path, robot, limits, spray) -> Trajectory``
"""

from paintopt.timing.algorithm import SERVO_DT, SProfile, TimedPath, time_parameterize
from paintopt.timing.constraints import JointLimits, TcpSpeedBand
from paintopt.timing.path import JointSpline, build_joint_spline

__all__ = [
    "SERVO_DT",
    "JointLimits",
    "JointSpline",
    "SProfile",
    "TcpSpeedBand",
    "TimedPath",
    "build_joint_spline",
    "time_parameterize",
]

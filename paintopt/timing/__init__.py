"""Time parameterization of joint paths (TOPP-RA): Path -> Constraints -> Algorithm.

``time_parameterize(joint_path, tool_path, robot, limits, spray) -> Trajectory``
"""

from paintopt._lazy import import_toppra

import_toppra()  # before the submodules import toppra: without its matplotlib import (~0.8 s)

from paintopt.timing.algorithm import (  # noqa: E402
    SERVO_DT,
    SProfile,
    TimedPath,
    stroke_speed_limits,
    time_parameterize,
)
from paintopt.timing.constraints import JointLimits, TcpSpeedBand  # noqa: E402
from paintopt.timing.path import JointSpline, build_joint_spline  # noqa: E402

__all__ = [
    "SERVO_DT",
    "JointLimits",
    "JointSpline",
    "SProfile",
    "TcpSpeedBand",
    "TimedPath",
    "build_joint_spline",
    "stroke_speed_limits",
    "time_parameterize",
]

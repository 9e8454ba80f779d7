"""Shared fixtures for every lane's tests."""

from __future__ import annotations

import pytest

from paintopt.problem import PACKAGE_ROOT, RobotSpec
from paintopt.robot.model import Robot, load_robot

UR5_URDF = PACKAGE_ROOT / "robots" / "ur5" / "ur5_spray.urdf"
UR5_LIMITS = PACKAGE_ROOT / "robots" / "ur5" / "limits.yaml"


@pytest.fixture(scope="session")
def ur5() -> Robot:
    """The default UR5 + spray gun as in a problem with default ``robot:`` keys.

    Base on the table top (``RobotSpec().base_pose``: world (0, 0, 0.3), yaw 180 deg), limits
    from robots/ur5/limits.yaml, ``q_home`` = ``RobotSpec().q_home`` (elbow up, tool down over
    the part area). Session-scoped and shared: never mutate its model; use
    ``ur5.create_data()`` for a Data of your own.
    """
    return load_robot(RobotSpec())


@pytest.fixture(scope="session")
def ur5_at_origin() -> Robot:
    """The same arm with its base frame at the world origin (identity base pose)."""
    return Robot.from_urdf(UR5_URDF, limits_yaml=UR5_LIMITS)

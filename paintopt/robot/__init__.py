"""Robot model: Pinocchio kinematics/geometry of the arm in the world frame, limits, checks."""

from paintopt.robot.model import Robot, load_robot

__all__ = ["Robot", "load_robot"]

"""Files paintopt ships: the robot descriptions (``robots/`` in a checkout, ``paintopt.robots``
in an installed wheel), found with ``importlib.resources`` so an installed copy needs no checkout."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from paintopt.exceptions import RobotModelError

#: Robot files of the default arm, relative to the robots package.
DEFAULT_URDF = "ur5/ur5_spray.urdf"
DEFAULT_LIMITS = "ur5/limits.yaml"


def robots_dir() -> Path:
    """The folder of the shipped robot descriptions."""
    return Path(str(resources.files("paintopt.robots")))


def robot_file(relative: str) -> Path:
    """A shipped robot file, e.g. ``robot_file("ur5/ur5_spray.urdf")``.

    Raises:
        RobotModelError: the file is not part of this installation.
    """
    path = robots_dir() / relative
    if not path.is_file():
        raise RobotModelError(
            f"robot file {relative!r} is not shipped with this installation (looked in {robots_dir()})"
        )
    return path

"""The IK solver registry: a name -> ``"module.path:ClassName"``, imported only when a solver is built.

Kept free of heavy imports (no numpy, no pinocchio): :mod:`paintopt.problem` checks ``ik.solver``
against it whenever a problem is validated. A name is one registered with :func:`register_solver`
(``casadi`` and ``pinv`` are built in), or ``"module.path:ClassName"`` itself: that class is
imported, checked to be an :class:`~paintopt.ik.base.IKSolver`, and registered under that string.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

from paintopt._plugins import is_target, load_class
from paintopt.exceptions import IKError

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.collision.world import CollisionWorld
    from paintopt.ik.base import IKSolver
    from paintopt.problem import IKSettings
    from paintopt.robot.model import Robot

BUILTIN_SOLVERS: dict[str, str] = {
    "casadi": "paintopt.ik.casadi_solver:CasadiIK",
    "pinv": "paintopt.ik.pinv:PinvIK",
}
_REGISTRY: dict[str, str] = dict(BUILTIN_SOLVERS)


def register_solver(name: str, target: str) -> None:
    """Register ``name`` -> ``"module.path:ClassName"`` (imported lazily by :func:`make_solver`)."""
    _REGISTRY[name] = target


def solver_names() -> list[str]:
    return sorted(_REGISTRY)


def _load(name: str, target: str) -> type[IKSolver]:
    from paintopt.ik.base import IKSolver

    what = f"IK solver {name!r}" + (f" ({target})" if target != name else "")
    return cast("type[IKSolver]", load_class(target, IKSolver, what=what, error=IKError, article="an"))


def resolve_solver(name: str) -> str:
    """The registry name of ``name``: a registered name as it is; ``"module.path:ClassName"``
    (not registered yet) is imported, checked and registered under that string.

    Raises:
        IKError: an unknown name (naming the known ones), or a class that cannot be imported or
            is not an IKSolver.
    """
    if name in _REGISTRY:
        return name
    if not is_target(name):
        raise IKError(f"unknown IK solver {name!r}; known: {', '.join(solver_names())}, "
                      "or module.path:ClassName of an IKSolver subclass")
    _load(name, name)
    register_solver(name, name)
    return name


def make_solver(name: str, robot: Robot, settings: IKSettings, world: CollisionWorld | None = None) -> IKSolver:
    """Build the solver registered as ``name`` (``"casadi"``, ``"pinv"``, ``"module.path:ClassName"``, ...)."""
    name = resolve_solver(name)
    return _load(name, _REGISTRY[name])(robot, settings=settings, world=world)

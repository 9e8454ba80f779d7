"""Inverse kinematics: the shared interface (:mod:`paintopt.ik.base`) and its solvers.

The solver registry (:mod:`paintopt.ik.registry`) is imported at once; the interface (and with it
pinocchio) when first used, so that checking ``ik.solver`` while a problem loads stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from paintopt.ik.registry import make_solver, register_solver, resolve_solver, solver_names

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.ik.base import IKResult, IKSolver

__all__ = ["IKResult", "IKSolver", "make_solver", "register_solver", "resolve_solver", "solver_names"]


def __getattr__(name: str) -> Any:
    if name in ("IKResult", "IKSolver"):
        from paintopt.ik import base

        return getattr(base, name)
    raise AttributeError(f"module 'paintopt.ik' has no attribute {name!r}")

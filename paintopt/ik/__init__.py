"""Inverse kinematics: the shared interface (:mod:`paintopt.ik.base`) and its solvers."""

from paintopt.ik.base import IKResult, IKSolver, make_solver, register_solver, solver_names

__all__ = ["IKResult", "IKSolver", "make_solver", "register_solver", "solver_names"]

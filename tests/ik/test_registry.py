"""The IK solver registry: a solver of one's own selected from a problem file and the command line."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from paintopt.exceptions import ProblemError
from paintopt.ik import registry
from paintopt.ik.pinv import PinvIK
from paintopt.ik.registry import make_solver, register_solver, solver_names
from paintopt.problem import PACKAGE_ROOT, load_problem
from paintopt.types import ToolPath


class HalfStepPinv(PinvIK):
    """The pseudo-inverse solver at half the Newton step (``ik.pinv_gain`` halved): the same
    solutions, reached in more iterations."""

    name = "pinv-half"

    def __init__(self, robot, *, settings, world=None) -> None:
        super().__init__(robot, settings=settings, world=world)
        self.gain = 0.5 * float(settings.pinv_gain)


class NotASolver:
    pass


TARGET = f"{__name__}:HalfStepPinv"


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # registrations end with the test


def _problem_file(tmp_path, solver: str):
    data = yaml.safe_load((PACKAGE_ROOT / "problems" / "default.yaml").read_text())
    data.setdefault("ik", {})["solver"] = solver
    data["ik"]["collision"] = {"enabled": False}
    data["outputs"] = {"dir": str(tmp_path / "out")}
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _line(robot, n: int = 6) -> ToolPath:
    """A 6 cm line of tool-down poses below the home pose's TCP."""
    start = robot.fk(robot.q_home)
    poses = np.stack([start] * n)
    poses[:, 1, 3] += np.linspace(0.0, 0.06, n)
    return ToolPath(poses=poses, stroke=np.zeros(n, int), spray=np.ones(n, bool), arc_length=np.linspace(0, 0.06, n),
                    surface_point=np.full((n, 3), np.nan), surface_normal=np.full((n, 3), np.nan), standoff=0.15)


def test_a_class_named_in_the_problem_file_is_registered_and_solves(ur5, tmp_path):
    problem = load_problem(_problem_file(tmp_path, TARGET))
    assert problem.ik.solver == TARGET and TARGET in solver_names()
    ik = make_solver(problem.ik.solver, ur5, problem.ik)
    assert type(ik) is HalfStepPinv
    path = _line(ur5)
    jp = ik.solve(path, ur5.q_home)
    assert jp.solver == "pinv-half" and jp.reached.all()
    # the half step is what ran: the same poses need more iterations than the plain solver's
    plain = make_solver("pinv", ur5, problem.ik).solve(path, ur5.q_home)
    assert plain.solver == "pinv" and plain.reached.all()
    assert jp.iterations[1:].sum() > plain.iterations[1:].sum()
    np.testing.assert_allclose(ur5.fk_batch(jp.q)[:, :3, 3], path.poses[:, :3, 3], atol=2e-5)


def test_a_registered_name_is_selected_from_yaml(ur5, tmp_path):
    register_solver("pinv-half", TARGET)
    problem = load_problem(_problem_file(tmp_path, "pinv-half"))
    assert type(make_solver(problem.ik.solver, ur5, problem.ik)) is HalfStepPinv


@pytest.mark.parametrize(
    ("solver", "reason"),
    [
        ("kdl", "unknown IK solver 'kdl'; known: casadi, pinv"),
        ("paintopt.no_such_module:X", "not available: ModuleNotFoundError: No module named 'paintopt.no_such_module'"),
        (f"{__name__}:Absent", "is not available"),
        (f"{__name__}:NotASolver", "is not an IKSolver subclass"),
        (".relative:X", "is not available: TypeError"),
        ("a..b:X", "is not available"),
    ],
)
def test_an_unknown_solver_is_refused_naming_file_field_and_known_ones(tmp_path, solver, reason):
    path = _problem_file(tmp_path, solver)
    with pytest.raises(ProblemError) as exc:
        load_problem(path)
    msg = str(exc.value)
    assert str(path) in msg and "ik.solver" in msg and reason in msg
    assert solver not in solver_names()


def test_the_known_solvers_listed_include_registered_ones(tmp_path):
    register_solver("pinv-half", TARGET)
    with pytest.raises(ProblemError, match="known: casadi, pinv, pinv-half"):
        load_problem(_problem_file(tmp_path, "nope"))


def test_cli_solver_option_is_checked_before_the_solve(tmp_path, capsys):
    from paintopt.cli import main

    path = _problem_file(tmp_path, "pinv")
    assert main(["solve", str(path), "--solver", "nope", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--solver: unknown IK solver 'nope'; known: casadi, pinv" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_whole_solve_runs_the_class_named_in_yaml(tmp_path):
    from paintopt import pipeline

    problem = load_problem(_problem_file(tmp_path, TARGET))
    result = pipeline.run(problem, paint=False)
    assert result.solver == TARGET and result.report["solver"] == TARGET
    assert result.joint_path.solver == "pinv-half"

"""Analytic trajectories (no paintopt.timing): known rates, known TCP speed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.types import ToolPath, Trajectory

ROOT = Path(__file__).resolve().parents[2]
Q0 = np.radians([0.0, -100.0, 100.0, -90.0, -90.0, 0.0])


class Analytic:
    """q(t) = q0 + a * (1 - cos(pi t / T)) / 2 + omega * t, for t in [0, T]."""

    def __init__(self, q0, a, omega, T):
        self.q0, self.a, self.omega, self.T = np.asarray(q0, float), np.asarray(a, float), np.asarray(omega, float), T

    def __call__(self, t):
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.T)[:, None]
        w = np.pi / self.T
        q = self.q0 + self.a * (1 - np.cos(w * t)) / 2 + self.omega * t
        qd = self.a * w / 2 * np.sin(w * t) + self.omega + 0 * t
        qdd = self.a * w**2 / 2 * np.cos(w * t)
        return q, qd, qdd

    @property
    def max_qd(self):
        return np.abs(self.a) * np.pi / self.T / 2 + np.abs(self.omega)

    @property
    def max_qdd(self):
        return np.abs(self.a) * (np.pi / self.T) ** 2 / 2


def make_trajectory(robot, f: Analytic, *, dt=0.008, n_wp=25, spline=True, spray_from=1):
    """Samples of f, a tool path from FK at n_wp waypoint times, spray on from waypoint spray_from."""
    n = int(round(f.T / dt)) + 1
    t = np.arange(n) * dt
    q, qd, qdd = f(t)
    wt = np.linspace(0.0, f.T, n_wp)
    poses = robot.fk_batch(f(wt)[0])
    spray_wp = np.arange(n_wp) >= spray_from
    spray_wp[0] = False
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])
    tp = ToolPath(poses=poses, stroke=np.where(spray_wp, 0, -1), spray=spray_wp, arc_length=arc,
                  surface_point=np.full((n_wp, 3), np.nan), surface_normal=np.full((n_wp, 3), np.nan), standoff=0.15)
    # a sample sprays when it lies on a sprayed motion between two waypoints
    k = np.clip(np.searchsorted(wt, t, side="right"), 1, n_wp - 1)
    spray = spray_wp[k] & (t < f.T)
    tr = Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=spray, dt=dt, waypoint_time=wt, spline=f if spline else None)
    return tr, tp


@pytest.fixture(scope="session")
def H():
    """The analytic helpers (conftest modules cannot be imported under importlib mode)."""
    import types

    return types.SimpleNamespace(Analytic=Analytic, make_trajectory=make_trajectory)


@pytest.fixture(scope="session")
def ur5():
    from paintopt.robot.model import Robot

    return Robot.from_urdf(ROOT / "robots/ur5/ur5_spray.urdf", limits_yaml=ROOT / "robots/ur5/limits.yaml")

"""plot_trajectory writes its three PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from paintopt.types import ToolPath, Trajectory

ROOT = Path(__file__).resolve().parents[2]


def test_plot_trajectory_writes_pngs(tmp_path):
    from paintopt.robot.model import Robot
    from paintopt.viz.plot_trajectory import plot_trajectory

    robot = Robot.from_urdf(ROOT / "robots/ur5/ur5_spray.urdf", limits_yaml=ROOT / "robots/ur5/limits.yaml")
    t = np.arange(100) * 0.008
    q = np.radians([0.0, -100.0, 100.0, -90.0, -90.0, 0.0]) + np.outer(np.sin(t), [0.3, 0.1, 0, 0, 0, 0])
    tr = Trajectory(t=t, q=q, qd=np.gradient(q, t, axis=0), qdd=np.zeros_like(q), spray=t > 0.3, dt=0.008,
                    waypoint_time=np.linspace(0, t[-1], 5))
    poses = robot.fk_batch(q[::25])
    tp = ToolPath(poses=poses, stroke=np.zeros(4, int), spray=np.ones(4, bool), arc_length=np.zeros(4),
                  surface_point=np.full((4, 3), np.nan), surface_normal=np.full((4, 3), np.nan), standoff=0.15)
    paths = plot_trajectory(tr, robot, tp, tmp_path / "plots", paint_speed=0.2)
    assert len(plot_trajectory(tr, robot, tp, tmp_path / "p2")) == 3  # the band is optional
    assert [p.name for p in paths] == ["trajectory_tcp_path.png", "trajectory_joints.png", "trajectory_tcp_speed.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000

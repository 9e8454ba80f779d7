"""Synthetic inputs for the viz tests: a real robot and scene, a made-up motion.

The motion needs no IK: the arm moves between two configurations (so arm pixels must change),
spraying in the middle third. The tool path is a raster over the panel top.
"""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.problem import parse_problem
from paintopt.types import Cloud, ScanReport, ToolPath, Trajectory

Q0 = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
Q1 = np.radians([60.0, -50.0, 40.0, -80.0, -90.0, 30.0])

PROBLEM = {
    "name": "viz-test",
    "robot": {"base_pose": {"xyz": [0.0, 0.0, 0.3]}},
    "scene": {"part": {"kind": "flat_panel", "size": [0.4, 0.3], "thickness": 0.02, "pose": {"xyz": [0.55, 0.0, 0.3]}}},
}


@pytest.fixture(scope="session")
def viz_problem():
    return parse_problem(PROBLEM)


@pytest.fixture(scope="session")
def viz_robot(viz_problem):
    from paintopt.robot.model import load_robot

    return load_robot(viz_problem.robot)


@pytest.fixture(scope="session")
def viz_meshes(viz_problem):
    from paintopt.scan import scene_meshes

    return scene_meshes(viz_problem, resolution=0.01)  # coarse: no decimation needed, fast tests


@pytest.fixture(scope="session")
def viz_cloud(viz_problem):
    from paintopt.scan import make_part

    rng = np.random.default_rng(0)
    pts, nrm = make_part(viz_problem.scene.part).sample_surface(0.01, rng=rng)
    top = nrm[:, 2] > 0.9
    pts, nrm = pts[top], nrm[top]
    return Cloud(pts, nrm, np.zeros(len(pts)), np.array([0.55, -0.6, 1.1]), ScanReport(stages=()))


@pytest.fixture(scope="session")
def viz_tool_path():
    xs = np.linspace(0.38, 0.72, 18)
    rows = []
    for i, y in enumerate((-0.1, 0.0, 0.1)):
        rows.append(np.stack([xs if i % 2 == 0 else xs[::-1], np.full_like(xs, y), np.full_like(xs, 0.47)], 1))
    p = np.concatenate(rows)
    m = len(p)
    poses = np.tile(np.eye(4), (m, 1, 1))
    poses[:, :3, :3] = np.diag([1.0, -1.0, -1.0])  # tcp +z down at the panel
    poses[:, :3, 3] = p
    stroke = np.repeat(np.arange(3), len(xs))
    spray = np.ones(m, bool)
    spray[:: len(xs)] = False  # moving onto each stroke's start is travel
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    nan = np.full((m, 3), np.nan)
    return ToolPath(poses, stroke, spray, arc, nan, nan, 0.15)


def make_trajectory(duration: float = 3.0, dt: float = 0.008) -> Trajectory:
    t = np.arange(int(round(duration / dt)) + 1) * dt
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    q = Q0 + s[:, None] * (Q1 - Q0)
    qd = np.gradient(q, dt, axis=0)
    spray = (t > duration / 3) & (t < 2 * duration / 3)
    return Trajectory(t, q, qd, np.gradient(qd, dt, axis=0), spray, dt, np.array([0.0, duration]))


@pytest.fixture(scope="session")
def viz_trajectory():
    return make_trajectory()


def write_out_dir(out, viz_problem_dict, viz_cloud, viz_tool_path, viz_trajectory, thickness=None):
    """An output folder like `paintopt solve` writes (the files `paintopt play` reads)."""
    import json

    import open3d as o3d
    import yaml

    out.mkdir(parents=True, exist_ok=True)
    (out / "problem.yaml").write_text(yaml.safe_dump(viz_problem_dict), encoding="utf-8")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(viz_cloud.points))
    pc.normals = o3d.utility.Vector3dVector(viz_cloud.normals)
    o3d.io.write_point_cloud(str(out / "cloud.ply"), pc)
    try:
        from paintopt.coverage import save_toolpath
    except ImportError:
        save_toolpath = None
    if save_toolpath is not None:
        save_toolpath(viz_tool_path, out / "toolpath.json")
    else:
        w = {k: np.asarray(getattr(viz_tool_path, k)).tolist() for k in ("poses", "stroke", "spray", "arc_length")}
        tp = {"format": "paintopt.toolpath", "version": 1, "standoff": viz_tool_path.standoff, "waypoints": w}
        (out / "toolpath.json").write_text(json.dumps(tp), encoding="utf-8")
    try:
        from paintopt.export import write_trajectory_json
    except ImportError:
        write_trajectory_json = None
    if write_trajectory_json is not None:
        write_trajectory_json(out / "trajectory.json", viz_trajectory)
    else:
        tr = {k: np.asarray(getattr(viz_trajectory, k)).tolist() for k in ("t", "q", "qd", "qdd", "spray")}
        tr["dt"] = viz_trajectory.dt
        (out / "trajectory.json").write_text(json.dumps(tr), encoding="utf-8")
    if thickness is not None:
        pts, vals = thickness
        t = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.asarray(pts, np.float32)))
        t.point["thickness"] = o3d.core.Tensor(np.asarray(vals, np.float32)[:, None])
        o3d.t.io.write_point_cloud(str(out / "thickness.ply"), t)
    return out


@pytest.fixture(scope="session")
def viz_problem_dict():
    return PROBLEM


@pytest.fixture(scope="session")
def viz_out_writer():
    """``write_out_dir`` as a fixture (tests cannot import conftest in importlib mode)."""
    return write_out_dir

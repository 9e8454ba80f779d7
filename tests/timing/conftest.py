"""Synthetic raster tool paths and their joint paths (a small damped least-squares IK here, so
these tests do not depend on the IK lane)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from paintopt.types import STATUS_OK, JointPath, ToolPath

ROOT = Path(__file__).resolve().parents[2]


def load_ur5():
    from paintopt.robot.model import Robot

    return Robot.from_urdf(ROOT / "robots/ur5/ur5_spray.urdf", limits_yaml=ROOT / "robots/ur5/limits.yaml")


def dls_ik(robot, poses: np.ndarray, q0: np.ndarray, iters: int = 60) -> np.ndarray:
    """Damped least squares on the full pose, warm-started along the path."""
    out = np.empty((len(poses), robot.nq))
    q = np.array(q0, dtype=float)
    for k, target in enumerate(poses):
        for _ in range(iters):
            cur = robot.fk(q)
            ep = target[:3, 3] - cur[:3, 3]
            eo = 0.5 * sum(np.cross(cur[:3, i], target[:3, i]) for i in range(3))
            e = np.concatenate([ep, eo])
            if np.linalg.norm(e) < 1e-10:
                break
            J = robot.jacobian(q)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        out[k] = q
    return out


def raster(robot, *, n_strokes: int = 2, length: float = 0.3, spacing: float = 0.01, pitch: float = 0.06,
           lead: float = 0.03, center=(-0.5, 0.0, 0.15), spray_lead: bool = False):
    """Tool-down raster strokes along world y, rows stepping in x; lead-in/out spray-off
    (or sprayed with ``spray_lead``); transitions and approach/retreat spray-off."""
    cx, cy, cz = center
    pts, spray, stroke = [], [], []

    def add(p, on, s):
        pts.append(np.asarray(p, dtype=float))
        spray.append(on)
        stroke.append(s)

    y0, y1 = cy - length / 2, cy + length / 2
    add((cx, y0 - lead, cz + 0.06), False, -1)  # approach
    for k in range(n_strokes):
        x = cx + (k - (n_strokes - 1) / 2) * pitch
        d = 1.0 if k % 2 == 0 else -1.0
        a, b = (y0, y1) if d > 0 else (y1, y0)
        ys = np.linspace(a - d * lead, b + d * lead, int(round((length + 2 * lead) / spacing)) + 1)
        for i, y in enumerate(ys):
            in_lead = (d * (y - a) < -1e-9) or (d * (y - b) > 1e-9)
            on = i > 0 and (spray_lead or not in_lead) and not (d * (y - a) <= 1e-9 and not spray_lead)
            add((x, y, cz), bool(on), k)
        if k < n_strokes - 1:
            xn = cx + (k + 1 - (n_strokes - 1) / 2) * pitch
            add((0.5 * (x + xn), ys[-1] + d * 0.02, cz + 0.02), False, -1)  # transition
    add((pts[-1][0], pts[-1][1], cz + 0.06), False, -1)  # retreat
    P = np.array(pts)
    M = len(P)
    poses = np.tile(np.eye(4), (M, 1, 1))
    # tcp +z down (spray at the part), +x along travel (world +-y), y = z cross x
    for i in range(M):
        travel = np.array([0.0, 1.0, 0.0])
        zt = np.array([0.0, 0.0, -1.0])
        poses[i, :3, 0] = travel
        poses[i, :3, 1] = np.cross(zt, travel)
        poses[i, :3, 2] = zt
        poses[i, :3, 3] = P[i]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    tp = ToolPath(poses=poses, stroke=np.array(stroke), spray=np.array(spray), arc_length=arc,
                  surface_point=np.full((M, 3), np.nan), surface_normal=np.full((M, 3), np.nan), standoff=0.15)
    q = dls_ik(robot, poses, np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0]))
    jp = JointPath(q=q, status=np.array([STATUS_OK] * M), position_error=np.zeros(M), axis_error_deg=np.zeros(M),
                   solve_time=np.zeros(M), iterations=np.zeros(M, dtype=int), min_clearance=np.full(M, np.nan),
                   solver="dls-test")
    return tp, jp


@pytest.fixture(scope="session")
def ur5():
    return load_ur5()


@pytest.fixture(scope="session")
def raster_paths(ur5):
    return raster(ur5)


@pytest.fixture(scope="session")
def make_raster():
    """The ``raster(robot, **kw)`` builder, for tests that need their own variant."""
    return raster


def arc_stroke(robot, *, radius: float = 0.25, half_angle_deg: float = 20.0, spacing: float = 0.01,
               center=(-0.5, 0.0, -0.1), standoff: float = 0.15):
    """One stroke on a circular arc in the y-z plane, the tool aimed at the arc's centre (a concave
    surface of radius ``radius - standoff``): the spray spot moves (radius - standoff) / radius as
    fast as the TCP."""
    c = np.asarray(center, dtype=float)
    a = np.radians(half_angle_deg)
    n = int(np.ceil(2 * a * radius / spacing)) + 1
    th = np.linspace(-a, a, n)
    M = n + 2
    poses = np.tile(np.eye(4), (M, 1, 1))
    for i, t in enumerate(th):
        radial = np.array([0.0, np.sin(t), np.cos(t)])
        z = -radial
        x = np.array([0.0, np.cos(t), -np.sin(t)])
        poses[i + 1, :3, 0], poses[i + 1, :3, 1], poses[i + 1, :3, 2] = x, np.cross(z, x), z
        poses[i + 1, :3, 3] = c + radius * radial
    poses[0] = poses[1]
    poses[0, :3, 3] = poses[1, :3, 3] - 0.05 * poses[1, :3, 2]  # approach: back along the axis
    poses[-1] = poses[-2]
    poses[-1, :3, 3] = poses[-2, :3, 3] - 0.05 * poses[-2, :3, 2]
    spray = np.zeros(M, bool)
    spray[2:M - 1] = True
    P = poses[:, :3, 3]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    lead = np.zeros(M, bool)
    lead[1:4] = lead[M - 4:M - 1] = True  # 2 cm lead-in / lead-out
    tp = ToolPath(poses=poses, stroke=np.where(spray, 0, -1), spray=spray, arc_length=arc,
                  surface_point=np.full((M, 3), np.nan), surface_normal=np.full((M, 3), np.nan), standoff=standoff,
                  lead=lead)
    q = dls_ik(robot, poses, np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0]))
    jp = JointPath(q=q, status=np.array([STATUS_OK] * M, dtype=object), position_error=np.zeros(M),
                   axis_error_deg=np.zeros(M), solve_time=np.zeros(M), iterations=np.zeros(M, dtype=int),
                   min_clearance=np.full(M, np.nan), solver="dls-test")
    return tp, jp


@pytest.fixture(scope="session")
def make_arc():
    return arc_stroke

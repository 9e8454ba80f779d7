"""Synthetic clouds for the coverage tests: exact surfaces (the scan lane's analytic parts) seen
from a sensor, with noise on the points and on the normals, so every check can compare the path
against the TRUE surface."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt.problem import CoverageSettings, Cylinder, FlatPanel, Pose, SinePanel, SpraySettings
from paintopt.types import Cloud, ScanReport

SENSOR = np.array([0.55, -0.6, 1.1])


def make_cloud(points, normals, *, rng, noise=0.0, normal_noise=0.0, sensor=SENSOR) -> Cloud:
    """A Cloud from exact surface samples: Gaussian noise [m] along the normal, normals tilted by
    ``normal_noise`` [rad] (per component) and renormalised."""
    p = points + noise * rng.standard_normal(len(points))[:, None] * normals
    n = normals + normal_noise * rng.standard_normal(normals.shape)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return Cloud(points=p, normals=n, curvature=np.zeros(len(p)), sensor_origin=np.asarray(sensor, float),
                 report=ScanReport(stages=()))


def visible(part, spacing, rng, sensor=SENSOR):
    """Surface samples whose normal faces the sensor (the parts used here are convex enough from
    the sensor that no occlusion test is needed)."""
    p, n = part.sample_surface(spacing, rng=rng)
    facing = ((sensor - p) * n).sum(axis=1) > 0.05 * np.linalg.norm(sensor - p, axis=1)
    return p[facing], n[facing]


@pytest.fixture
def rng():
    return np.random.default_rng(1)


@pytest.fixture
def settings():
    return CoverageSettings(), SpraySettings()


@pytest.fixture
def parts():
    from paintopt.scan.parts import make_part

    return {
        "flat": make_part(FlatPanel(kind="flat_panel", pose=Pose(xyz=(0.55, 0.0, 0.3)))),
        "hole": make_part(
            FlatPanel(kind="flat_panel", size=(0.4, 0.3), holes=((0.0, 0.0, 0.05),), pose=Pose(xyz=(0.55, 0.0, 0.3)))
        ),
        "sine": make_part(SinePanel(kind="sine_panel", pose=Pose(xyz=(0.55, 0.0, 0.3)))),
        "drum": make_part(
            Cylinder(kind="cylinder", radius=0.12, length=0.4, axis="x", pose=Pose(xyz=(0.55, 0.0, 0.3)))
        ),
        # problems/drum.yaml's drum (axis at y = 0, z = 0.37), to be seen from OVERHEAD
        "drum7": make_part(
            Cylinder(kind="cylinder", radius=0.07, length=0.34, axis="x", pose=Pose(xyz=(0.42, 0.0, 0.3)))
        ),
        "long30": make_part(
            FlatPanel(kind="flat_panel", size=(0.5, 0.15), pose=Pose(xyz=(0.55, 0.0, 0.3), rpy=(0.0, 0.0, 30.0)))
        ),
    }


@pytest.fixture
def cloud_of(parts, rng):
    """cloud_of(name, spacing=0.004, noise=0.001, normal_noise=0.02, sensor=SENSOR) -> (Cloud, Part)."""

    def make(name, spacing=0.004, noise=0.001, normal_noise=0.02, sensor=SENSOR):
        part = parts[name]
        p, n = visible(part, spacing, rng, sensor=np.asarray(sensor, float))
        return make_cloud(p, n, rng=rng, noise=noise, normal_noise=normal_noise, sensor=sensor), part

    return make


# ----------------------------------------------------------------------------- analytic truth
# Infinite analytic surfaces (no side faces), in the world frame of the parts above.


def plane_closest(p, z0):
    q = p.copy()
    q[:, 2] = z0
    n = np.zeros_like(p)
    n[:, 2] = 1.0
    return q, n


def sine_closest(p, *, x0, z0, a, b):
    """Closest point on z = z0 + a + a sin(b (x - x0)) (extruded along y): 1D Newton on x from
    many starts, the best kept."""
    px, pz = p[:, 0] - x0, p[:, 2] - z0
    best_d, best_x = np.full(len(p), np.inf), px.copy()
    for off in np.linspace(-0.3, 0.3, 13):
        x = px + off
        for _ in range(30):
            f = a + a * np.sin(b * x)
            f1 = a * b * np.cos(b * x)
            f2 = -a * b * b * np.sin(b * x)
            g = (x - px) + (f - pz) * f1  # d/dx of half the squared distance
            h = 1 + f1 * f1 + (f - pz) * f2
            x = x - g / np.where(np.abs(h) > 1e-9, h, 1e-9)
        d = (x - px) ** 2 + (a + a * np.sin(b * x) - pz) ** 2
        better = d < best_d
        best_d, best_x = np.where(better, d, best_d), np.where(better, x, best_x)
    x = best_x
    q = np.stack([x + x0, p[:, 1], z0 + a + a * np.sin(b * x)], axis=1)
    n = np.stack([-a * b * np.cos(b * x), np.zeros(len(p)), np.ones(len(p))], axis=1)
    return q, n / np.linalg.norm(n, axis=1, keepdims=True)


def cylinder_closest(p, *, y0, z0, r):
    """Closest point on the infinite cylinder along x through (y0, z0), radius r."""
    d = p[:, 1:] - np.array([y0, z0])
    n2 = d / np.linalg.norm(d, axis=1, keepdims=True)
    q = p.copy()
    q[:, 1:] = np.array([y0, z0]) + r * n2
    n = np.zeros_like(p)
    n[:, 1:] = n2
    return q, n


@pytest.fixture
def truth():
    """truth[name](points) -> (closest points, unit normals) on the analytic surface."""
    return {
        "flat": lambda p: plane_closest(p, 0.32),
        "hole": lambda p: plane_closest(p, 0.32),
        "long30": lambda p: plane_closest(p, 0.32),
        "sine": lambda p: sine_closest(p, x0=0.55, z0=0.35, a=0.03, b=15.0),
        "drum": lambda p: cylinder_closest(p, y0=0.0, z0=0.42, r=0.12),
        "drum7": lambda p: cylinder_closest(p, y0=0.0, z0=0.37, r=0.07),
    }


def spray_on_poses(tp, *, include_lead=False):
    """Mask of waypoints at either end of a spray-on motion (optionally without lead points)."""
    m = tp.spray.copy()
    m[:-1] |= tp.spray[1:]
    return m if include_lead else m & ~tp.lead


@pytest.fixture
def on_poses():
    """The :func:`spray_on_poses` helper (fixtures are how importlib-mode tests share code)."""
    return spray_on_poses

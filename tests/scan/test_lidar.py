"""Simulated lidar: frame conventions, ray grid, hits on the known surfaces, occlusion, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paintopt.problem import Sensor, parse_problem
from paintopt.scan.lidar import RaycastScene, ray_grid, sensor_pose, simulate
from paintopt.scan.parts import make_part, scene_meshes
from paintopt.scan.preprocess import transform

SENSOR = dict(position=[0.5, -0.55, 1.05], look_at=[0.5, 0.0, 0.33], fov_deg=[50.0, 40.0], resolution_deg=[0.4, 0.4])


def _problem(part: dict, **sensor) -> object:
    return parse_problem({"name": "t", "scene": {"part": part, "sensor": {**SENSOR, **sensor}}})


def test_sensor_pose_axes():
    s = Sensor(**SENSOR)
    T = sensor_pose(s)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    fwd = np.subtract(s.look_at, s.position)
    np.testing.assert_allclose(R[:, 0], fwd / np.linalg.norm(fwd), atol=1e-12)
    assert abs(R[2, 1]) < 1e-12  # y (left) is horizontal
    assert R[2, 2] > 0  # z has an upward component
    # looking from -y toward +y, "left" is -x in the world
    assert R[0, 1] < -0.99
    np.testing.assert_allclose(T[:3, 3], s.position)


def test_sensor_pose_straight_down_is_well_defined():
    T = sensor_pose(Sensor(position=(0.5, 0, 1.2), look_at=(0.5, 0, 0.3)))
    np.testing.assert_allclose(T[:3, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_ray_grid_shape_and_angles():
    s = Sensor(fov_deg=(60.0, 45.0), resolution_deg=(0.5, 0.25))
    d, az, el = ray_grid(s)
    assert d.shape == (181, 121, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    assert az[0] == pytest.approx(math.radians(30)) and az[-1] == pytest.approx(math.radians(-30))
    assert el[0] == pytest.approx(math.radians(22.5)) and el[-1] == pytest.approx(math.radians(-22.5))
    # row 0 looks up, column 0 looks left (+y)
    assert d[0, 60, 2] > 0 and d[90, 0, 1] > 0
    np.testing.assert_allclose(d[90, 60], [1, 0, 0], atol=1e-12)


def test_noise_free_hits_lie_on_the_known_surfaces():
    pr = _problem({"kind": "sine_panel", "pose": {"xyz": [0.5, 0.0, 0.3]}}, noise_std=0.0)
    part = make_part(pr.scene.part)
    frame = simulate(pr.scene.sensor, scene_meshes(pr), rng=np.random.default_rng(0))
    H, W = frame.points.shape[:2]
    assert frame.labels.shape == (H, W) and frame.n_rays == H * W
    assert np.array_equal(np.isnan(frame.ranges), frame.labels < 0)
    pw = transform(frame.points.reshape(-1, 3), frame.pose)
    lab = frame.labels.reshape(-1)
    names = frame.names
    on_part = lab == names.index("part")
    assert on_part.sum() > 1000
    q, _ = part.closest(pw[on_part])
    assert np.abs(np.linalg.norm(q - pw[on_part], axis=1)).max() < 2e-4  # float32 rays, mesh chords
    tab = pw[lab == names.index("table")]
    top = np.abs(tab[:, 2] - 0.3) < 1e-4
    assert top.mean() > 0.9  # the rest are on the table's front face (y = -0.4)
    np.testing.assert_allclose(tab[~top, 1], -0.4, atol=1e-4)
    gnd = pw[lab == names.index("ground")]
    np.testing.assert_allclose(gnd[:, 2], 0.0, atol=1e-4)


def _segment_hits_box(o, p, lo, hi):
    """Slab test: does the open segment o -> p pass through the box [lo, hi]?"""
    d = p - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o) / d, (hi - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return (tmax >= tmin) & (tmin < 1 - 1e-6) & (tmax > 1e-6)


def test_occlusion_is_real():
    # table returns never lie in the part's shadow: their sight line misses the (axis-aligned) box
    pr = _problem({"kind": "box", "size": [0.3, 0.2, 0.12], "pose": {"xyz": [0.5, 0.0, 0.3]}}, noise_std=0.0)
    frame = simulate(pr.scene.sensor, scene_meshes(pr), rng=np.random.default_rng(0))
    pw = transform(frame.points.reshape(-1, 3), frame.pose)
    lab = frame.labels.reshape(-1)
    tab = pw[lab == frame.names.index("table")]
    o = np.asarray(pr.scene.sensor.position)
    lo, hi = np.array([0.35, -0.1, 0.3]), np.array([0.65, 0.1, 0.42])
    hits_box = _segment_hits_box(o, tab - 1e-4 * (tab - o) / np.linalg.norm(tab - o, axis=1, keepdims=True), lo, hi)
    assert not hits_box.any()
    # and the shadow exists: table points straight behind the box (seen from the sensor) are absent
    behind = (np.abs(tab[:, 0] - 0.5) < 0.1) & (tab[:, 1] > 0.1) & (tab[:, 1] < 0.2)
    assert behind.sum() == 0


def test_range_noise_and_gating():
    pr = _problem({"kind": "flat_panel", "pose": {"xyz": [0.5, 0.0, 0.3]}}, noise_std=0.003)
    meshes = scene_meshes(pr)
    rc = RaycastScene(meshes)
    clean = simulate(pr.scene.sensor.model_copy(update={"noise_std": 0.0}), {}, rng=np.random.default_rng(0), scene=rc)
    noisy = simulate(pr.scene.sensor, {}, rng=np.random.default_rng(1), scene=rc)
    both = np.isfinite(clean.ranges) & np.isfinite(noisy.ranges)
    err = (noisy.ranges - clean.ranges)[both]
    assert abs(err.mean()) < 3 * 0.003 / math.sqrt(err.size)
    assert err.std() == pytest.approx(0.003, rel=0.03)
    # a noisy point stays on its ray
    d = noisy.points[both] / noisy.ranges[both][:, None]
    d0 = clean.points[both] / clean.ranges[both][:, None]
    np.testing.assert_allclose(d, d0, atol=1e-9)
    # range gating: a max range shorter than the table leaves only NaN where it is exceeded
    short = simulate(
        pr.scene.sensor.model_copy(update={"range": (0.1, 0.9), "noise_std": 0.0}),
        {},
        rng=np.random.default_rng(0),
        scene=rc,
    )
    assert np.nanmax(short.ranges) <= 0.9
    assert np.array_equal(np.isnan(short.ranges), ~(clean.ranges <= 0.9))


def test_sensor_frame_round_trip():
    pr = _problem({"kind": "flat_panel", "pose": {"xyz": [0.5, 0.0, 0.3]}})
    frame = simulate(pr.scene.sensor, scene_meshes(pr), rng=np.random.default_rng(0))
    p = frame.points.reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    back = transform(transform(p, frame.pose), np.linalg.inv(frame.pose))
    np.testing.assert_allclose(back, p, atol=1e-12)
    # sensor-frame ranges are the norms of the points
    np.testing.assert_allclose(
        np.linalg.norm(frame.points, axis=-1)[np.isfinite(frame.ranges)],
        frame.ranges[np.isfinite(frame.ranges)],
        rtol=1e-12,
    )

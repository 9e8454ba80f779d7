"""What the scan saw (paintopt.scan.report): the cover radius against its formula and the
in-scan test against points placed at known distances from a cloud."""

from __future__ import annotations

import math

import numpy as np

from paintopt.scan.report import cover_radius, in_scan


def test_the_cover_radius_is_the_voxel_or_the_lidar_spacing_there():
    # 1.5 x max(voxel, r * angular step): 1 m at 0.12 deg is 2.1 mm, under a 5 mm voxel; 5 m is 10.5 mm
    r = cover_radius(np.array([1.0, 5.0]), 0.12, 0.005)
    np.testing.assert_allclose(r, [1.5 * 0.005, 1.5 * 5.0 * math.radians(0.12)])
    np.testing.assert_allclose(cover_radius(np.array([1.0]), 0.12, None), [1.5 * math.radians(0.12)])


def test_a_point_counts_as_seen_only_near_a_cloud_point():
    g = np.arange(0.0, 0.2, 0.004)
    u, v = np.meshgrid(g, g, indexing="ij")
    cloud = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)  # a plate at z = 0, 4 mm grid
    origin = np.array([0.1, 0.1, 1.0])
    query = np.array([[0.05, 0.05, 0.0],    # on the plate
                      [0.05, 0.05, 0.006],  # 6 mm above it: within 1.5 x 5 mm
                      [0.05, 0.05, 0.009],  # 9 mm: outside
                      [0.25, 0.05, 0.0],    # beyond the plate's edge by 5.4 cm
                      [0.05, 0.05, -0.05]])  # its underside 5 cm down (another wall)
    seen = in_scan(query, cloud, sensor_origin=origin, resolution_deg=0.12, voxel_size=0.005)
    assert seen.tolist() == [True, True, False, False, False]
    # far from the sensor a sparse lidar's spacing sets the radius: 9 mm counts at 1 deg from ~1 m
    far = in_scan(query[2:3], cloud, sensor_origin=origin, resolution_deg=1.0, voxel_size=0.005)
    assert far.tolist() == [True]
    assert in_scan(query, cloud[:0], sensor_origin=origin, resolution_deg=0.12, voxel_size=0.005).sum() == 0

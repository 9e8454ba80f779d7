"""What the path may never do: follow the sensor's view instead of the part, put the nozzle under
the table, spray upward at a surface facing down (unless asked)."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from paintopt.coverage import plan
from paintopt.coverage.footprint import raster_frame, resolve_raster_plane
from paintopt.exceptions import CoverageError
from paintopt.problem import BoxPart, CoverageSettings, Pose, SpraySettings, parse_problem
from paintopt.scan.parts import make_part

from .conftest import make_cloud, visible  # noqa: TID252


def test_a_body_seen_from_the_side_is_rastered_from_above(rng):
    """A tall box seen from across the table and above it, as the Kinect scans of
    problems/real/ see theirs (the top and two walls): its mean normal points at the sensor;
    ``auto`` lays the raster on world +z instead."""
    sensor = np.array([1.0, -0.35, 0.75])
    box = make_part(BoxPart(kind="box", size=(0.1, 0.15, 0.25), pose=Pose(xyz=(0.45, 0.0, 0.3))))
    cloud = make_cloud(*visible(box, 0.004, rng, sensor=sensor), rng=rng, sensor=sensor)
    lean = np.degrees(np.arccos(raster_frame(cloud.points, cloud.normals, "mean_normal").normal[2]))
    assert lean > 40.0
    assert resolve_raster_plane(cloud.points, cloud.normals, "auto") == "world_z"
    np.testing.assert_allclose(raster_frame(cloud.points, cloud.normals).normal, [0, 0, 1])


def test_a_tilted_sheet_keeps_its_own_plane(rng):
    """A flat sheet leaning 40 deg keeps its plane: it is a sheet, not a body seen from one side."""
    from paintopt.problem import FlatPanel

    sheet = make_part(FlatPanel(kind="flat_panel", size=(0.3, 0.2), thickness=0.002,
                                pose=Pose(xyz=(0.45, 0.0, 0.4), rpy=(0.0, -40.0, 0.0))))
    p, n = sheet.sample_surface(0.004, rng=rng)
    up = n @ np.array([-np.sin(np.radians(40)), 0, np.cos(np.radians(40))]) > 0.9
    cloud = make_cloud(p[up], n[up], rng=rng)
    assert resolve_raster_plane(cloud.points, cloud.normals, "auto") == "mean_normal"
    lean = np.degrees(np.arccos(raster_frame(cloud.points, cloud.normals).normal[2]))
    assert lean == pytest.approx(40.0, abs=2.0)


def _low_wall(rng):
    """A plate hanging over the table's edge (z 0.24-0.44, facing +x): strokes across it from
    the side put the nozzle at the height of what it sprays, partly under the table top."""
    z, y = np.meshgrid(np.arange(0.24, 0.44, 0.004), np.arange(-0.12, 0.12, 0.004))
    p = np.column_stack([np.full(z.size, 0.6), y.ravel(), z.ravel()])
    n = np.tile([1.0, 0.0, 0.0], (len(p), 1))
    return make_cloud(p, n, rng=rng, sensor=np.array([1.2, 0.0, 0.4]))


WALL = CoverageSettings(raster_plane="mean_normal")


def test_the_nozzle_never_goes_under_the_table(rng):
    cloud = _low_wall(rng)
    free = plan(cloud, WALL, SpraySettings())
    assert free.poses[:, 2, 3].min() < 0.3  # without the floor, some TCPs are under the table top
    cut = plan(cloud, WALL, SpraySettings(), floor_z=0.3)
    assert cut.poses[:, 2, 3].min() >= 0.3 + 0.02 - 1e-9


def test_check_tool_path_names_the_waypoint_stroke_and_xyz(rng):
    from paintopt.pipeline import check_tool_path

    tp = plan(_low_wall(rng), WALL, SpraySettings())
    problem = parse_problem({"name": "t", "scene": {"part": {"kind": "box", "pose": {"xyz": [0.45, 0.0, 0.3]}}}})
    with pytest.raises(
        CoverageError, match=r"under the table top; first: waypoint \d+ \((stroke \d+|a spray-off via point)\) at \["
    ):
        check_tool_path(problem, tp)


def _drum_cloud(rng):
    from paintopt.problem import Cylinder

    drum = make_part(Cylinder(kind="cylinder", radius=0.12, length=0.3, axis="x", pose=Pose(xyz=(0.45, 0.0, 0.3))))
    p, n = drum.sample_surface(0.004, rng=rng)
    side = np.abs(n[:, 0]) < 0.5  # the curved wall, all round
    return make_cloud(p[side], n[side], rng=rng)


def test_surfaces_facing_down_are_left_out_unless_asked(rng):
    """The underside of a drum faces down: with ``allow_upward`` off no spray axis points up."""
    cloud = _drum_cloud(rng)
    cov = CoverageSettings(max_surface_tilt=89.0, raster_plane="world_z")
    tp = plan(cloud, cov, SpraySettings())
    spray_axis_z = tp.poses[tp.spray.astype(bool), 2, 2]
    assert spray_axis_z.max() < np.sin(np.radians(10.0))  # never more than a little upward
    up = plan(cloud, cov.model_copy(update={"allow_upward": True}), SpraySettings())
    assert len(up) >= len(tp)


def _panel_with_a_rib(rng):
    """A 0.4 x 0.3 panel at z = 0.3 with a rib across it (2 cm wide, 10 cm high, along y at
    x = 0.55): top of panel, top and both sides of the rib, 4 mm apart."""
    u, v = np.meshgrid(np.arange(0.35, 0.75, 0.004), np.arange(-0.15, 0.15, 0.004), indexing="ij")
    u, v = u.ravel(), v.ravel()
    off = np.abs(u - 0.55) > 0.01
    panel = np.column_stack([u[off], v[off], np.full(off.sum(), 0.3)])
    yy, zz = np.meshgrid(np.arange(-0.15, 0.15, 0.004), np.arange(0.3, 0.4, 0.004), indexing="ij")
    yy, zz = yy.ravel(), zz.ravel()
    xs, ys = np.meshgrid(np.arange(0.54, 0.5601, 0.004), np.arange(-0.15, 0.15, 0.004), indexing="ij")
    parts = [
        (panel, np.tile([0.0, 0.0, 1.0], (len(panel), 1))),
        (np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.4)]), np.tile([0.0, 0.0, 1.0], (xs.size, 1))),
        (np.column_stack([np.full(yy.size, 0.54), yy, zz]), np.tile([-1.0, 0.0, 0.0], (yy.size, 1))),
        (np.column_stack([np.full(yy.size, 0.56), yy, zz]), np.tile([1.0, 0.0, 0.0], (yy.size, 1))),
    ]
    return make_cloud(np.vstack([p for p, _ in parts]), np.vstack([n for _, n in parts]), rng=rng)


def _rib_distance(p: np.ndarray) -> np.ndarray:
    """Exact distance [m] to the panel's top plane and the rib (a box), whichever is nearer."""
    c, h = np.array([0.55, 0.0, 0.35]), np.array([0.01, 0.15, 0.05])
    box = np.linalg.norm(np.maximum(np.abs(p - c) - h, 0.0), axis=1)
    return np.minimum(box, p[:, 2] - 0.3)


def test_strokes_are_cut_where_the_nozzle_would_come_too_close_to_the_part(rng):
    """Strokes across a rib: at the standoff over the panel the nozzle would pass within a few cm
    of the rib's top. With ``tcp_clearance`` every sprayed TCP keeps it (checked against the exact
    geometry, not the cloud), the clear runs become strokes lifted apart, and the cuts are listed."""
    cloud = _panel_with_a_rib(rng)
    cov = CoverageSettings()
    spray = SpraySettings()
    free = plan(cloud, cov, spray)
    assert (_rib_distance(free.poses[free.spray, :3, 3]) < 0.09).any()  # the problem is real
    clearance = 0.11
    tp = plan(cloud, cov, spray, tcp_clearance=clearance)
    tcp = tp.poses[:, :3, 3]
    on = tp.stroke >= 0
    assert _rib_distance(tcp[on]).min() >= clearance - 0.003  # the cloud's 1 mm noise, 4 mm spacing
    cuts = tp.info.clearance_cuts
    assert cuts and all(c.distance < clearance for c in cuts)
    assert tp.info.n_strokes > free.info.n_strokes
    # between two pieces of one raster line the TCP lifts off the surface (a spray-off via point
    # above both ends), never straight through the cut at the standoff
    ks = np.unique(tp.stroke[on])
    for a, b in pairwise(ks):
        end, start = np.flatnonzero(tp.stroke == a)[-1], np.flatnonzero(tp.stroke == b)[0]
        between = tcp[end + 1:start]
        assert len(between) >= 2 and not tp.spray[end + 1:start + 1].any()

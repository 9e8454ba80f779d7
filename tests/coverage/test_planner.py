"""plan() against the true surfaces: coverage of the footprint, standoff and spray axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from paintopt.coverage import plan, stroke_spacing
from paintopt.exceptions import CoverageError
from paintopt.problem import CoverageSettings, SpraySettings


def _seg_dist(points, a, b):
    """Distance from each point (P, 3) to the nearest of the segments a[i]-b[i] (S, 3)."""
    ab = b - a
    t = np.einsum("psk,sk->ps", points[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-18)
    t = np.clip(t, 0.0, 1.0)
    c = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - c, axis=2).min(axis=1)


def _outside_rect(p, center, half):
    """Distance [m] of points (N, 2) outside an axis-aligned rectangle (0 inside)."""
    d = np.maximum(np.abs(p - center) - half, 0.0)
    return np.linalg.norm(d, axis=1)


def test_flat_panel_spray_covers_footprint(cloud_of, rng, on_poses):
    cloud, part = cloud_of("flat")
    cov, spray = CoverageSettings(), SpraySettings()
    tp = plan(cloud, cov, spray)
    i = np.flatnonzero(tp.spray)
    a, b = tp.surface_point[i - 1], tp.surface_point[i]
    # every TRUE top-surface point within half the spray width of a spray-on surface trace
    p, n = part.sample_surface(0.005, rng=rng)
    top = p[n[:, 2] > 0.99]
    assert len(top) > 3000
    d = _seg_dist(top, a, b)
    assert d.max() <= spray.width / 2, d.max()
    # no spray-on waypoint farther than the lead-in past the true edge (+ one grid cell)
    on = on_poses(tp, include_lead=True)
    out = _outside_rect(tp.surface_point[on][:, :2], np.array([0.55, 0.0]), np.array([0.2, 0.15]))
    assert out.max() <= cov.lead_in + cov.grid_resolution + 1e-3, out.max()
    # the spray starts and ends off the part: first/last waypoint of each stroke beyond the edge
    for k in np.unique(tp.stroke[tp.stroke >= 0]):
        idx = np.flatnonzero(tp.stroke == k)
        ends = tp.surface_point[[idx[0], idx[-1]]][:, :2]
        assert (_outside_rect(ends, np.array([0.55, 0.0]), np.array([0.2, 0.15])) > 0.5 * cov.lead_in).all()


@pytest.mark.parametrize("name", ["flat", "sine", "drum"])
@pytest.mark.parametrize("projection", ["nearest", "raycast"])
def test_standoff_and_axis_against_true_surface(cloud_of, truth, name, projection, on_poses):
    cloud, _ = cloud_of(name, noise=0.001, normal_noise=0.02)
    # the sine's troughs curve with the standoff's radius, where the fold guard leans the axis on
    # purpose (test_a_trough_tighter_than_the_standoff_gets_a_smoother_axis): here the fit itself
    cov = CoverageSettings(projection=projection, min_nozzle_speed_ratio=0.0)
    tp = plan(cloud, cov, SpraySettings())
    m = on_poses(tp)  # lead-in/out (beyond the edge) excluded
    assert m.sum() > 100
    pos, axis = tp.positions[m], tp.axes[m]
    # the true surface point the nozzle aims at: closest to the nominal aim point
    q, nq = truth[name](pos + cov.standoff * axis)
    dist = np.linalg.norm(pos - q, axis=1)
    assert np.abs(dist - cov.standoff).max() <= 1e-3, np.abs(dist - cov.standoff).max()
    ang = np.degrees(np.arccos(np.clip((-axis * nq).sum(axis=1), -1, 1)))
    assert ang.max() <= 3.0, ang.max()
    # the recorded surface point is on the true surface and the recorded normal the true one
    sq, sn = truth[name](tp.surface_point[m])
    assert np.linalg.norm(tp.surface_point[m] - sq, axis=1).max() <= 1e-3
    assert np.allclose(-tp.surface_normal[m], axis)


def test_drum_strokes_along_axis_spaced_on_surface(cloud_of, on_poses):
    cloud, _ = cloud_of("drum")
    cov, spray = CoverageSettings(), SpraySettings()
    tp = plan(cloud, cov, spray)
    d = np.asarray(tp.info.direction)
    assert abs(d[0]) > 0.99, d  # strokes run along the cylinder axis (world x)
    m = on_poses(tp)
    sp, st = tp.surface_point[m], tp.stroke[m]
    # angular position of each stroke around the axis (y0 = 0, z0 = 0.42)
    phi = np.array([np.arctan2(sp[st == k, 1], sp[st == k, 2] - 0.42).mean() for k in np.unique(st)])
    phi = np.sort(phi)
    assert np.ptp(np.degrees(phi)) > 60  # normals vary across strokes
    arc = np.diff(phi) * 0.12
    spacing = stroke_spacing(spray.width, cov.overlap)
    # measured ON the surface: equal arc steps (within 10 %), not equal steps in the plane
    assert np.allclose(arc, spacing, rtol=0.1), (arc, spacing)


def test_hole_switches_spray_off(cloud_of, on_poses):
    cloud, _ = cloud_of("hole")
    cov = CoverageSettings()
    tp = plan(cloud, cov, SpraySettings())
    c, r = np.array([0.55, 0.0]), 0.05
    sp = tp.surface_point
    # no on-part spray-on waypoint inside the hole
    m = on_poses(tp)
    assert (np.linalg.norm(sp[m][:, :2] - c, axis=1) >= r - cov.grid_resolution).all()
    # a spray-off motion between two stroke waypoints crosses the hole's middle
    i = np.flatnonzero(~tp.spray[1:] & (tp.stroke[1:] >= 0) & (tp.stroke[:-1] >= 0)) + 1
    assert len(i) > 0
    mid = 0.5 * (sp[i - 1, :2] + sp[i, :2])
    assert (np.linalg.norm(mid - c, axis=1) < r).any()
    assert tp.info.n_strokes > tp.info.n_lines
    assert tp.info.footprint_holes == 1


def test_small_hole_is_sprayed_over(cloud_of):
    cloud, _ = cloud_of("hole")
    # a 10 cm hole counts as small when the minimum hole diameter is 12 cm
    tp = plan(cloud, CoverageSettings(min_hole_diameter=0.12), SpraySettings())
    assert tp.info.n_strokes == tp.info.n_lines
    assert tp.info.footprint_filled_holes == 1


def test_auto_direction_fewest_strokes_rotated_rectangle(cloud_of):
    cloud, _ = cloud_of("long30")
    cov, spray = CoverageSettings(), SpraySettings()
    tp = plan(cloud, cov, spray)
    d = np.asarray(tp.info.direction)
    long_axis = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    assert abs(d @ long_axis) > math.cos(math.radians(2.0)), d
    s = stroke_spacing(spray.width, cov.overlap)
    assert tp.info.n_lines == math.ceil(0.15 / s)  # across the 15 cm side, not the 50 cm one
    assert sorted(tp.info.direction_choice.candidate_strokes) == [math.ceil(0.15 / s), math.ceil(0.5 / s)]


def test_fixed_direction(cloud_of):
    cloud, _ = cloud_of("flat")
    cov, spray = CoverageSettings(direction=90.0), SpraySettings()
    tp = plan(cloud, cov, spray)
    d = np.asarray(tp.info.direction)
    assert abs(d[1]) > 0.999
    assert tp.info.n_lines == math.ceil(0.4 / stroke_spacing(spray.width, cov.overlap))


def test_uniform_arc_length_sampling(cloud_of):
    cloud, _ = cloud_of("sine")
    cov = CoverageSettings()
    tp = plan(cloud, cov, SpraySettings())
    for k in np.unique(tp.stroke[tp.stroke >= 0]):
        idx = np.flatnonzero((tp.stroke == k) & ~tp.lead)
        step = np.linalg.norm(np.diff(tp.surface_point[idx], axis=0), axis=1)
        assert np.all(step <= cov.point_spacing * 1.1) and np.all(step >= cov.point_spacing * 0.8), step


@pytest.mark.parametrize(
    "make, msg",
    [
        (lambda c: c[:20], "cloud too small"),
    ],
)
def test_errors_small_cloud(cloud_of, make, msg):
    cloud, _ = cloud_of("flat")
    from dataclasses import replace

    small = replace(cloud, points=make(cloud.points), normals=make(cloud.normals), curvature=make(cloud.curvature))
    with pytest.raises(CoverageError, match=msg):
        plan(small, CoverageSettings(), SpraySettings())


def test_a_part_narrower_than_the_spray_gets_one_stroke_over_it(cloud_of):
    """A 4 x 4 cm patch under an 8 cm spray (lines 4.9 cm apart): one stroke along its middle, not a
    refusal, and the film (the independent paint model, leads and all) covers the patch."""
    from dataclasses import replace

    from paintopt.paint.deposit import simulate_toolpath

    cloud, _ = cloud_of("flat")
    c = np.median(cloud.points, axis=0)
    keep = (np.abs(cloud.points[:, 0] - c[0]) < 0.02) & (np.abs(cloud.points[:, 1] - c[1]) < 0.02)
    patch = replace(cloud, points=cloud.points[keep], normals=cloud.normals[keep], curvature=cloud.curvature[keep])
    spray = SpraySettings()
    assert spray.width > 0.04
    tp = plan(patch, CoverageSettings(), spray)
    assert tp.stroke.max() == 0
    on = (tp.stroke == 0) & ~tp.lead
    across = np.cross(tp.info.raster_normal, tp.info.direction)
    offset = (tp.surface_point[on] - patch.points.mean(axis=0)) @ across
    assert np.abs(offset).max() < 0.005
    film = simulate_toolpath(tp, patch.points, patch.normals, spray, shadows=False).thickness_um
    assert (film >= 0.5 * spray.target_thickness_um).mean() > 0.95
    # as a face of a larger part (coverage.faces) it is left to the strokes beside it
    with pytest.raises(CoverageError, match="left to the strokes beside it"):
        plan(patch, CoverageSettings(), spray, region=np.ones(len(patch.points), bool))


def test_error_no_stroke_long_enough(cloud_of):
    cloud, _ = cloud_of("flat")
    with pytest.raises(CoverageError, match="min_stroke_length"):
        plan(cloud, CoverageSettings(min_stroke_length=1.0), SpraySettings())


def test_drum_seen_from_above_strokes_at_equal_arc_down_both_flanks(cloud_of, truth, on_poses):
    """problems/drum.yaml's drum (r = 7 cm), scanned from overhead, rastered down to 85 deg:
    neighbouring strokes one spacing apart ALONG THE CIRCLE (r x angle, not in the plane),
    symmetric about the top, the outermost far down the flanks, the axis along the true normal."""
    r, y0, z0 = 0.07, 0.0, 0.37
    cloud, _ = cloud_of("drum7", spacing=0.003, noise=0.001, normal_noise=0.02, sensor=(0.42, 0.0, 1.05))
    cov, spray = CoverageSettings(max_surface_tilt=85.0), SpraySettings()
    tp = plan(cloud, cov, spray)
    assert abs(np.asarray(tp.info.direction)[0]) > 0.99
    m = on_poses(tp)
    sp, st = tp.surface_point[m], tp.stroke[m]
    phi = np.sort([np.arctan2(sp[st == k, 1] - y0, sp[st == k, 2] - z0).mean() for k in np.unique(st)])
    spacing = stroke_spacing(spray.width, cov.overlap)
    # the analytic arc between neighbours: r x their angle apart
    assert np.allclose(r * np.diff(phi), spacing, rtol=0.03), (np.degrees(phi), r * np.diff(phi))
    # the cloud reaches ~84 deg each side: ceil(arc / spacing) lines centred on it
    seen = np.arctan2(cloud.points[:, 1] - y0, cloud.points[:, 2] - z0)
    arc = r * (seen.max() - seen.min())
    assert len(phi) == math.ceil(arc / spacing - 1e-9)
    assert abs(phi[0] + phi[-1]) < np.radians(2.0)  # centred on the top
    assert np.degrees(min(-phi[0], phi[-1])) > 75.0
    # standoff and spray axis against the analytic cylinder
    q, nq = truth["drum7"](tp.positions[m] + cov.standoff * tp.axes[m])
    assert np.abs(np.linalg.norm(tp.positions[m] - q, axis=1) - cov.standoff).max() <= 1.5e-3
    ang = np.degrees(np.arccos(np.clip((-tp.axes[m] * nq).sum(axis=1), -1, 1)))
    assert ang.max() <= 3.0, ang.max()


def test_drum_strokes_run_the_whole_length_over_a_sparse_rim(parts, on_poses):
    """The outermost lines run nearly tangent to the footprint's edge, where a scan's rim points
    are sparse (here 10-25 % kept beyond 70 deg: cells missing here and there): every one of the
    five strokes still spans the drum's length (0.25 to 0.59 m)."""
    from paintopt.types import Cloud, ScanReport

    sensor = np.array([0.42, 0.0, 1.05])
    for seed in range(3):
        rng = np.random.default_rng(seed)
        p, n = parts["drum7"].sample_surface(0.003, rng=rng)
        seen = ((sensor - p) * n).sum(axis=1) > 0.05 * np.linalg.norm(sensor - p, axis=1)
        p, n = p[seen] + 0.001 * rng.standard_normal((seen.sum(), 1)) * n[seen], n[seen]
        ang = np.degrees(np.arctan2(np.abs(p[:, 1]), p[:, 2] - 0.37))
        for share in (0.1, 0.25):
            keep = (ang < 70.0) | (rng.random(len(ang)) < share)
            cloud = Cloud(points=p[keep], normals=n[keep], curvature=np.zeros(keep.sum()), sensor_origin=sensor,
                          report=ScanReport(stages=()))
            tp = plan(cloud, CoverageSettings(max_surface_tilt=85.0), SpraySettings())
            m = on_poses(tp)
            strokes = np.unique(tp.stroke[m])
            assert len(strokes) == 5, (seed, share, len(strokes))
            for k in strokes:
                x = tp.surface_point[m & (tp.stroke == k), 0]
                assert x.min() < 0.265 and x.max() > 0.575, (seed, share, k, x.min(), x.max())


def test_a_trough_tighter_than_the_standoff_gets_a_smoother_axis(rng):
    """z = A sin(B x) with A B^2 = 18.75 1/m: troughs of radius 5 cm under a 15 cm standoff. An axis
    that follows the normal folds the nozzle path (the TCP nearly stops while the spot runs on);
    the planner smooths those strokes' axis until the TCP keeps half the spot's speed."""
    from paintopt.coverage.smooth import nozzle_speed_ratio
    from paintopt.problem import Pose, SinePanel
    from paintopt.scan.parts import make_part
    from tests.coverage.conftest import make_cloud, visible

    part = make_part(SinePanel(kind="sine_panel", frequency=25.0, pose=Pose(xyz=(0.55, 0.0, 0.3))))
    p, n = visible(part, 0.004, rng)
    cloud = make_cloud(p, n, rng=rng, noise=0.001, normal_noise=0.02)
    spray = SpraySettings()

    def ratios(tp):
        out = []
        for s in np.unique(tp.stroke[tp.stroke >= 0]):
            k = np.flatnonzero((tp.stroke == s) & ~tp.lead)
            out.append(float(nozzle_speed_ratio(tp.surface_point[k], tp.poses[k, :3, 2], tp.standoff).min()))
        return np.array(out)

    # strokes across the waves (direction 0: along x)
    off = plan(cloud, CoverageSettings(direction=0.0, min_nozzle_speed_ratio=0.0), spray)
    on = plan(cloud, CoverageSettings(direction=0.0), spray)
    r_off, r_on = ratios(off), ratios(on)
    assert (r_off < 0.2).all(), r_off  # the fold is there without the guard
    assert (r_on >= CoverageSettings().min_nozzle_speed_ratio).all(), r_on
    widened = on.info.axis_smoothing_widened
    assert [w.stroke for w in widened] == list(range(len(r_on)))
    for w, before, after in zip(widened, r_off, r_on, strict=True):
        assert w.axis_smoothing > CoverageSettings().axis_smoothing
        assert w.ratio_before == pytest.approx(before, abs=1e-9)
        assert w.ratio_after == pytest.approx(after, abs=1e-9)
    assert on.info.to_dict()["axis_smoothing_widened"][0]["axis_smoothing_m"] == widened[0].axis_smoothing
    # the spots on the part stay where they were; only the axis (and so the TCP) moved
    assert len(on) == len(off) and off.info.axis_smoothing_widened == ()
    k = ~on.lead & (on.stroke >= 0)
    np.testing.assert_allclose(on.surface_point[k], off.surface_point[k], atol=1e-12)
    tilt = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", on.poses[k, :3, 2], off.poses[k, :3, 2]), -1, 1)))
    assert tilt.max() <= max(w.max_axis_change_deg for w in widened) + 1e-6
    # strokes along the waves see no fold: nothing changes
    along = plan(cloud, CoverageSettings(direction=90.0), spray)
    assert along.info.axis_smoothing_widened == ()


def test_zero_line_shifts_reproduce_the_default_path(cloud_of):
    """The per-line override with every shift zero plans the very same path (every pose, flag
    and layout fact); a shifted plan keeps the direction and moves the lines' surface points."""
    from dataclasses import replace as _replace

    cloud, _ = cloud_of("sine")
    cov, spray = CoverageSettings(), SpraySettings()
    ref = plan(cloud, cov, spray)
    n = len(ref.info.line_offsets)
    zero = plan(cloud, cov, spray, line_shifts=[0.0] * n)
    np.testing.assert_array_equal(zero.poses, ref.poses)
    np.testing.assert_array_equal(zero.stroke, ref.stroke)
    np.testing.assert_array_equal(zero.spray, ref.spray)
    assert _replace(zero.info) == ref.info
    d = np.full(n, 0.004)
    moved = plan(cloud, cov, spray, line_shifts=d.tolist())
    assert moved.info.direction_deg == ref.info.direction_deg and len(moved.info.line_offsets) == n
    assert np.all(np.asarray(moved.info.line_offsets) > np.asarray(ref.info.line_offsets))
    with pytest.raises(CoverageError, match="line shifts"):
        plan(cloud, cov, spray, line_shifts=[0.0] * (n + 1))


@pytest.mark.parametrize("name", ["sine", "drum"])
def test_every_stroke_is_found_on_its_raster_line(cloud_of, name):
    """The spacing stage's line of each waypoint (paintopt.paint.spacing.raster_lines) is the
    planner's own: each stroke's record names its line, and its surface points lie at that line's
    offset across the raster (on the drum's flanks too, where the lines are close in the plane)."""
    from paintopt.paint.spacing import raster_lines

    cloud, _ = cloud_of(name)
    tp = plan(cloud, CoverageSettings(), SpraySettings())
    lines = raster_lines(tp)
    assert lines is not None and len(lines) == len(tp.info.line_offsets)
    stroke = np.asarray(tp.stroke)
    for k, rec in enumerate(tp.strokes):
        mine = stroke == k
        assert np.all(lines.waypoint_line[mine] == rec.line)
    assert np.all(lines.waypoint_line[stroke < 0] == -1)
    body = (stroke >= 0) & ~tp.lead
    t = lines.t_of(tp.surface_point[body])
    off = lines.offsets[lines.waypoint_line[body]]
    gap = np.min(np.diff(lines.offsets))
    assert np.median(np.abs(t - off)) < 0.1 * gap

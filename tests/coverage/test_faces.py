"""A raster per face (paintopt.coverage.faces): the segmentation against analytic normals, the
joined path against the planner's own strokes, and the film a per-face plan lays on the side faces
of a box, computed by the independent paint model, against a single top-down raster's."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from paintopt.coverage.faces import (
    FACE_MIN_REACH,
    MIN_NEW_SHARE,
    TABLE_CLEARANCE,
    WALL_MIN_REACH,
    plan_faces,
    segment_faces,
    strokes_of,
)
from paintopt.coverage.order import assemble
from paintopt.coverage.planner import plan
from paintopt.paint.deposit import simulate_toolpath
from paintopt.problem import CoverageSettings, SpraySettings, load_problem, parse_problem
from paintopt.types import Cloud, ScanReport

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data"


def _cloud(points: np.ndarray, normals: np.ndarray) -> Cloud:
    return Cloud(points=points, normals=normals, curvature=np.zeros(len(points)),
                 sensor_origin=np.array([0.4, -0.6, 1.0]), report=ScanReport(stages=()))


def box_cloud(center=(0.4, 0.0, 0.3), size=(0.3, 0.2, 0.15), step=0.005, yaw_deg=0.0):
    """Top and the four walls of a box standing on z = center z (no bottom), with exact normals;
    also each point's face label (0 top, 1 +x, 2 -x, 3 +y, 4 -y, in the box's own axes)."""
    sx, sy, sz = size
    pts, nrm, lab = [], [], []

    def grid(a, b):
        u = np.arange(-a / 2 + step / 2, a / 2, step)
        v = np.arange(-b / 2 + step / 2, b / 2, step)
        return np.meshgrid(u, v, indexing="ij")

    u, v = grid(sx, sy)
    pts.append(np.stack([u.ravel(), v.ravel(), np.full(u.size, sz)], 1))
    nrm.append(np.tile([0.0, 0.0, 1.0], (u.size, 1)))
    lab.append(np.full(u.size, 0))
    for k, (axis, sign) in enumerate(((0, 1), (0, -1), (1, 1), (1, -1)), start=1):
        other = 1 - axis
        a, h = grid((sx, sy)[other], sz)
        p = np.zeros((a.size, 3))
        p[:, axis] = sign * (sx, sy)[axis] / 2
        p[:, other] = a.ravel()
        p[:, 2] = h.ravel() + sz / 2
        n = np.zeros((a.size, 3))
        n[:, axis] = sign
        pts.append(p)
        nrm.append(n)
        lab.append(np.full(a.size, k))
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.concatenate(pts) @ rot.T + np.asarray(center)
    return p, np.concatenate(nrm) @ rot.T, np.concatenate(lab), rot


def cylinder_cloud(center=(0.4, 0.0, 0.3), radius=0.1, height=0.15, step=0.005):
    """Top cap and wall of a cylinder standing on z = center z, exact normals."""
    cx, cy, cz = center
    g = np.arange(-radius, radius + 1e-9, step)
    u, v = np.meshgrid(g, g, indexing="ij")
    inside = u**2 + v**2 <= radius**2
    top = np.stack([cx + u[inside], cy + v[inside], np.full(inside.sum(), cz + height)], 1)
    phi = np.arange(0.0, 2 * math.pi, step / radius)
    z = np.arange(step / 2, height, step)
    pp, zz = np.meshgrid(phi, z, indexing="ij")
    wall = np.stack([cx + radius * np.cos(pp.ravel()), cy + radius * np.sin(pp.ravel()), cz + zz.ravel()], 1)
    wn = np.stack([np.cos(pp.ravel()), np.sin(pp.ravel()), np.zeros(pp.size)], 1)
    return (np.concatenate([top, wall]), np.concatenate([np.tile([0.0, 0.0, 1.0], (len(top), 1)), wn]),
            np.concatenate([np.zeros(len(top), bool), np.ones(len(wall), bool)]), pp.ravel())


@pytest.mark.parametrize("yaw", [0.0, 15.0, 40.0])
def test_a_box_splits_into_its_top_and_four_walls(yaw):
    p, n, lab, rot = box_cloud(yaw_deg=yaw)
    faces = segment_faces(p, n, np.array([0.0, 0.0, 1.0]))
    assert [f.kind for f in faces] == ["top"] + ["side"] * 4
    expected = {0: np.array([0.0, 0.0, 1.0])}
    for k, v in {1: (1, 0, 0), 2: (-1, 0, 0), 3: (0, 1, 0), 4: (0, -1, 0)}.items():
        expected[k] = rot @ np.asarray(v, float)
    seen = set()
    for f in faces:
        labels = np.unique(lab[f.mask])
        assert len(labels) == 1, f"a face mixes box faces {labels}"
        k = int(labels[0])
        assert f.mask.sum() == (lab == k).sum()  # the whole of it
        assert math.degrees(math.acos(min(1.0, float(f.normal @ expected[k])))) < 0.5
        seen.add(k)
    assert seen == {0, 1, 2, 3, 4}


def test_a_cylinder_wall_splits_into_sectors_around_its_axis():
    p, n, wall, phi = cylinder_cloud()
    faces = segment_faces(p, n, np.array([0.0, 0.0, 1.0]), sectors=4)
    sides = [f for f in faces if f.kind == "side"]
    assert len(sides) == 4
    assert np.array_equal(np.logical_or.reduce([f.mask for f in sides]), wall)
    assert np.array_equal(faces[0].mask, ~wall)
    for f in sides:
        assert abs(f.normal[2]) < 1e-9
        # every point of a face within half a sector (45 deg) of the face's direction
        az = math.atan2(f.normal[1], f.normal[0])
        d = np.degrees(np.abs(np.angle(np.exp(1j * (phi[f.mask[wall]] - az)))))
        assert d.max() <= 45.0 + 2.0
    dirs = sorted(math.degrees(math.atan2(f.normal[1], f.normal[0])) % 360 for f in sides)
    assert np.allclose(np.diff(dirs), 90.0, atol=2.0)


def test_two_boxes_facing_the_same_way_are_separate_faces():
    p1, n1, l1, _ = box_cloud(center=(0.3, -0.2, 0.3), size=(0.12, 0.12, 0.1))
    p2, n2, l2, _ = box_cloud(center=(0.3, 0.2, 0.3), size=(0.12, 0.12, 0.1))
    p, n = np.concatenate([p1, p2]), np.concatenate([n1, n2])
    faces = segment_faces(p, n, np.array([0.0, 0.0, 1.0]))
    minus_x = [f for f in faces if f.kind == "side" and f.normal[0] < -0.99]
    assert len(minus_x) == 2
    assert sorted(float(p[f.mask, 1].mean()) for f in minus_x) == pytest.approx([-0.2, 0.2], abs=1e-6)


def test_a_joined_path_rebuilds_the_planners_path_exactly():
    p, n, _, _ = box_cloud()
    tp = plan(_cloud(p, n), CoverageSettings(), SpraySettings())
    from paintopt.coverage.faces import rebuilt_strokes

    # from its stroke records, and rebuilt from the waypoints of the same path without them
    for strokes, _ in (strokes_of(tp), strokes_of(replace(tp, strokes=None)), rebuilt_strokes(tp)):
        again = assemble(strokes, standoff=tp.standoff, approach_distance=CoverageSettings().approach_distance,
                         info=tp.info)
        assert np.array_equal(again.stroke, tp.stroke) and np.array_equal(again.spray, tp.spray)
        assert np.array_equal(again.lead, tp.lead) and np.allclose(again.poses, tp.poses)


def _problem(**coverage):
    return parse_problem({"name": "faces_box", "scene": {"part": {"kind": "box", "size": [0.3, 0.2, 0.15],
                                                                  "pose": {"xyz": [0.4, 0.0, 0.3]}}},
                          "coverage": coverage})


def test_a_raster_per_face_paints_the_walls_a_top_down_raster_misses():
    p, n, lab, _ = box_cloud()
    cloud = _cloud(p, n)
    problem = _problem(faces="all")
    single = plan(cloud, problem.coverage, problem.spray)
    faced = plan_faces(cloud, problem)
    entries = {(e["kind"], round(e["normal"][0]), round(e["normal"][1])): e for e in faced.info.faces}
    assert len(entries) == 5
    spray = problem.spray
    limit = 0.5 * spray.target_thickness_um
    film_single = simulate_toolpath(single, p, n, spray, shadows=False).thickness_um
    film_faced = simulate_toolpath(faced, p, n, spray, shadows=False).thickness_um
    # the arm keeps its joints TABLE_CLEARANCE above the table on a side face: the wall above that
    high = p[:, 2] >= problem.scene.table.height + TABLE_CLEARANCE
    planned = 0
    for (kind, nx, ny), e in entries.items():
        if kind == "top":
            continue
        k = {(1, 0): 1, (-1, 0): 2, (0, 1): 3, (0, -1): 4}[(nx, ny)]
        wall = lab == k
        assert (film_single[wall] >= limit).mean() < 0.2  # the top raster only grazes the walls
        if e["status"] == "planned":
            planned += 1
            assert (film_faced[wall & high] >= limit).mean() > 0.9, e
        else:  # left out only because the arm does not reach it
            assert e["status"] == "unreachable" and e["reached_share"] < FACE_MIN_REACH, e
    # the walls beside the arm (+-y) are within its reach; the far one (+x) is not
    assert entries[("side", 0, 1)]["status"] == entries[("side", 0, -1)]["status"] == "planned"
    assert entries[("side", 1, 0)]["status"] == "unreachable"
    assert planned >= 2
    # the top is painted as well as by the single raster
    assert (film_faced[lab == 0] >= limit).mean() >= (film_single[lab == 0] >= limit).mean() - 1e-9


def test_auto_leaves_walls_the_arm_reaches_in_part_to_the_top_raster():
    """A box's vertical walls are not faceable from above (paintopt.paint.metrics); auto paints such a
    wall only if the arm reaches most of it (this one's foot is out of reach), while a flank at 75
    deg, faceable, is rastered as far as it is reached."""
    p, n, _, _ = box_cloud()
    cloud = _cloud(p, n)
    tp = plan_faces(cloud, _problem())
    for e in tp.info.faces:
        if e["kind"] == "side":
            assert e["status"] == "unreachable" and e["faceable_share"] < MIN_NEW_SHARE, e
            assert e["reached_share"] < WALL_MIN_REACH, e
    assert np.allclose(tp.poses, plan(cloud, CoverageSettings(), SpraySettings(), floor_z=0.3,
                                      tcp_clearance=0.11).poses)
    # the same box with its walls leaning back 15 deg (normals 75 deg from +z)
    lean = math.radians(15.0)
    side = np.abs(n[:, 2]) < 0.5
    n2 = n.copy()
    n2[side] = n[side] * math.cos(lean) + np.array([0.0, 0.0, math.sin(lean)])
    tp2 = plan_faces(_cloud(p, n2), _problem())
    planned = [e for e in tp2.info.faces if e["kind"] == "side" and e["status"] == "planned"]
    assert planned and all(FACE_MIN_REACH <= e["reached_share"] < WALL_MIN_REACH for e in planned)


def test_single_is_the_one_top_down_raster():
    p, n, _, _ = box_cloud()
    problem = _problem(faces="single")
    from paintopt.coverage.planner import plan_for_problem

    tp = plan_for_problem(_cloud(p, n), problem)
    ref = plan(_cloud(p, n), problem.coverage, problem.spray, floor_z=0.3,
               tcp_clearance=problem.coverage.standoff - problem.ik.collision.nozzle_margin
               + problem.ik.collision.part_cell)
    assert tp.info.faces == ()
    assert np.allclose(tp.poses, ref.poses)


def test_faces_is_validated_naming_the_key(tmp_path):
    from paintopt.exceptions import ProblemError

    f = tmp_path / "p.yaml"
    f.write_text("name: x\ncoverage: {faces: sideways}\n")
    with pytest.raises(ProblemError, match="coverage.faces"):
        load_problem(f)


@pytest.mark.slow
@pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} is absent: the real-part problems read the public scans "
                    "from ../shared/data, which a clone of the repository does not have")
def test_the_milk_cartons_walls_are_painted_from_the_side():
    """The Kinect carton (problems/real/kinect_milk.yaml): its walls the camera saw are rastered from the
    side, their low strokes pitched down (the carton is seen mostly from the side); the paint
    simulation covers far more of its faceable surface than the top raster alone (72 % when the walls
    were painted square, 92 % pitched), and the trajectory still validates with no collision and no
    flip inside a stroke."""
    from paintopt import pipeline
    from paintopt.bench.suite import stroke_flips

    problem = ROOT / "problems" / "real" / "kinect_milk.yaml"
    single = pipeline.run(load_problem(problem, {"coverage.faces": "single"}))
    faced = pipeline.run(load_problem(problem))
    assert single.paint is not None and faced.paint is not None
    sides = [e for e in faced.tool_path.info.faces if e["kind"] == "side" and e["status"] == "planned"]
    assert len(sides) >= 2
    assert faced.paint.coverage > single.paint.coverage + 0.2
    assert faced.paint.coverage > 0.85
    assert _off_square_deg(faced.tool_path).max() > 5.0
    for r in (single, faced):
        assert r.validation.ok, r.validation.failures
        assert r.report["collisions"] == 0
        assert stroke_flips(r.robot, r.joint_path, r.tool_path)[0] == 0


def test_a_face_reported_unreachable_is_out_of_the_numeric_iks_reach_too():
    """The closed form's verdict cross-checked with the CasADi IK and the collision world: spray poses
    on the box's far wall (+x, reported unreachable) are all missed, those on a wall beside the arm
    (-y, planned) reached."""
    from paintopt.collision import CollisionWorld
    from paintopt.ik import make_solver
    from paintopt.place.reach import spray_poses
    from paintopt.robot import load_robot

    p, n, lab, _ = box_cloud()
    cloud = _cloud(p, n)
    problem = _problem(faces="all")
    status = {(round(e["normal"][0]), round(e["normal"][1])): e["status"]
              for e in plan_faces(cloud, problem).info.faces if e["kind"] == "side"}
    assert status[(1, 0)] == "unreachable" and status[(0, -1)] == "planned"
    robot = load_robot(problem.robot)
    ik = make_solver("casadi", robot, problem.ik, world=CollisionWorld.from_problem(robot, problem, cloud))

    def reached_share(k: int) -> float:
        sel = np.flatnonzero((lab == k) & (p[:, 2] > problem.scene.table.height + 0.09))[::40][:8]
        poses = spray_poses(p[sel], n[sel], problem.coverage.standoff)[:, 0]
        return float(np.mean([ik.check(ik.solve_pose(t, robot.q_home).q, t).status == "ok" for t in poses]))

    assert reached_share(1) == 0.0
    assert reached_share(4) >= 0.75


def test_a_low_wall_is_painted_with_the_gun_pitched_down():
    """Laid square to the wall, the box's lowest side strokes put the arm's wrist under its floor over
    the table; pitched down (faces: all), the spray spot and standoff stay, the tcps rise to the floor
    and the whole wall is painted (independent film model), its foot too (the face is laid down to
    where the pitch lifts the tcp clear), at most MAX_PITCH_DEG off square."""
    from paintopt.coverage.faces import MAX_PITCH_DEG, PITCH_MARGIN

    p, n, lab, _ = box_cloud()
    cloud = _cloud(p, n)
    problem = _problem(faces="all")
    table = problem.scene.table.height
    flat = plan_faces(cloud, problem)  # no floor given: square to the wall, cut to what is reached
    tp = plan_faces(cloud, problem, floor_z=table)
    beside = [e for e in tp.info.faces if e["kind"] == "side" and abs(e["normal"][1]) > 0.99]
    assert [e["status"] for e in beside] == ["planned", "planned"] and all(e["reached_share"] == 1.0 for e in beside)
    on = tp.stroke >= 0
    spot = tp.poses[on, :3, 3] + tp.standoff * tp.poses[on, :3, 2]
    assert np.allclose(spot, tp.surface_point[on], atol=1e-9)
    assert tp.poses[on, 2, 3].min() >= table + TABLE_CLEARANCE + PITCH_MARGIN - 1e-6
    off_square = np.degrees(np.arccos(np.clip(-(tp.poses[on, :3, 2] * tp.surface_normal[on]).sum(axis=1), -1, 1)))
    assert 5.0 < off_square.max() <= MAX_PITCH_DEG + 1e-6
    limit = 0.5 * problem.spray.target_thickness_um
    film = simulate_toolpath(tp, p, n, problem.spray, shadows=False).thickness_um
    film_flat = simulate_toolpath(flat, p, n, problem.spray, shadows=False).thickness_um
    for k in (3, 4):  # +y, -y: the walls beside the arm
        assert (film[lab == k] >= limit).mean() > 0.9
        assert (film[lab == k] >= limit).mean() > (film_flat[lab == k] >= limit).mean() + 0.2
        # down to the foot: laid where the pitch lifts the tcp clear, not only where square would be
        foot = (lab == k) & (p[:, 2] < table + 0.02)
        assert (film[foot] >= limit).mean() > 0.9


def _off_square_deg(tp) -> np.ndarray:
    """(n,) angle between the spray axis and the reversed surface normal of each stroke waypoint [deg]."""
    on = tp.stroke >= 0
    c = -(tp.poses[on, :3, 2] * tp.surface_normal[on]).sum(axis=1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def test_auto_pitches_the_walls_down_only_on_a_part_seen_mostly_from_the_side():
    """``faces: auto`` on a box whose walls hold most of its surface (top 29 % of the points) pitches the
    low wall strokes down as ``all`` does; on a flat box seen from above (top 65 %) its low walls are the
    rim: every stroke auto lays stays square to the surface, where ``all`` pitches some."""
    from paintopt.coverage.faces import SIDE_VIEW_TOP_SHARE

    tall = box_cloud()
    flat = box_cloud(size=(0.5, 0.4, 0.06))
    for (p, n, lab, _), side_view in ((tall, True), (flat, False)):
        assert ((lab == 0).mean() < SIDE_VIEW_TOP_SHARE) == side_view
        problem = _problem(faces="auto")
        table = problem.scene.table.height
        auto = plan_faces(_cloud(p, n), problem, floor_z=table)
        every = plan_faces(_cloud(p, n), _problem(faces="all"), floor_z=table)
        assert _off_square_deg(every).max() > 5.0
        if side_view:
            assert _off_square_deg(auto).max() > 5.0
            assert sum(e["status"] == "planned" for e in auto.info.faces if e["kind"] == "side") >= 2
        else:
            assert _off_square_deg(auto).max() < 1.0


@pytest.mark.parametrize("direction", [0.0, 90.0])
def test_a_fixed_direction_turns_the_top_raster_only(direction):
    """``coverage.direction`` fixes the top raster's strokes (world x projected, turned by the angle);
    a side face picks its own, the fewest strokes: along the box's walls, which are wider than tall,
    so every side stroke runs level, and the walls get as many strokes as with ``direction: auto``."""
    p, n, _, _ = box_cloud()
    cloud = _cloud(p, n)
    fixed = plan_faces(cloud, _problem(faces="all", direction=direction))
    auto = plan_faces(cloud, _problem(faces="all"))
    assert abs(float(np.asarray(fixed.info.direction) @ [math.cos(math.radians(direction)),
                                                          math.sin(math.radians(direction)), 0.0])) > 0.99
    sides = [e for e in fixed.info.faces if e["kind"] == "side" and e["status"] == "planned"]
    assert len(sides) >= 2
    assert [e["strokes"] for e in sides] == [e["strokes"] for e in auto.info.faces
                                             if e["kind"] == "side" and e["status"] == "planned"]
    for st in strokes_of(fixed)[0]:
        if abs(st.surface_normal[:, 2].mean()) < 0.5:  # a wall's stroke
            d = np.diff(st.surface_point[~st.lead], axis=0)
            assert np.abs(d[:, 2]).max() < 1e-6 + 0.05 * np.linalg.norm(d, axis=1).max()


# ----------------------------------------------------------------------------- stroke ends cut to the reach


def _led_stroke(n_part=12, step=0.01, lead=0.03, line=0):
    """A straight stroke along +x on the plane z = 0.3 (gun down), with lead_in_out's leads."""
    from paintopt.coverage.modify import LeadInOut
    from paintopt.coverage.order import tool_frames
    from paintopt.types import Stroke3D

    p = np.stack([0.3 + step * np.arange(n_part), np.zeros(n_part), np.full(n_part, 0.3)], axis=1)
    nrm = np.tile([0.0, 0.0, 1.0], (n_part, 1))
    st = Stroke3D(surface_point=p, surface_normal=nrm, rotation=tool_frames(nrm, np.tile([1.0, 0, 0], (n_part, 1))),
                  lead=np.zeros(n_part, bool), line=line, step=step, heading=np.array([1.0, 0.0, 0.0]))
    return LeadInOut(CoverageSettings(lead_in=lead)).modify_strokes([st])[0]


def test_a_piece_cut_on_the_part_gets_its_lead_again_where_the_arm_reaches_it():
    """Cut in the middle of the part (samples after 9 out of reach), the first piece keeps its
    lead-in and gets a lead-out laid again: straight on along the travel from the cut end, the
    lead's length in steps of the stroke's, its frame the edge's; the piece's other samples stay."""
    from paintopt.coverage.faces import _keep_reached

    st = _led_stroke()
    ok = np.ones(len(st), bool)
    ok[3 + 7:] = False  # lead-in (3) + 7 part samples reached
    kept, notes = _keep_reached([st], [ok], reach=lambda s: np.ones(len(s), bool))
    assert len(kept) == 1 and notes == []
    piece = kept[0]
    assert piece.lead.tolist() == [True] * 3 + [False] * 7 + [True] * 3 and piece.unled == (0, 0)
    assert np.array_equal(piece.surface_point[:10], st.surface_point[:10])
    edge = st.surface_point[9]
    assert np.allclose(piece.surface_point[10:] - edge, [[0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]], atol=1e-12)
    assert np.allclose(piece.rotation[10:], st.rotation[9])
    # run the other way with the tool x kept against the travel (keep_roll): the lead still goes on
    from paintopt.coverage.modify import reverse_stroke

    back = reverse_stroke(st)
    back = replace(back, rotation=back.rotation * np.array([-1.0, -1.0, 1.0]))  # x against the travel
    kept, _ = _keep_reached([back], [ok[::-1]], reach=lambda s: np.ones(len(s), bool))
    lead_in = kept[0].surface_point[:3]
    assert np.allclose(lead_in - kept[0].surface_point[3], [[0.03, 0, 0], [0.02, 0, 0], [0.01, 0, 0]], atol=1e-12)


def test_a_cut_end_without_a_lead_the_arm_reaches_is_marked_for_the_timing():
    """The lead past the cut out of reach: the piece stays as cut (sprayed), its last lead-length of
    samples marked unled, which the joined path lists (meta.ends_without_lead) for the timing."""
    from paintopt.coverage.faces import _keep_reached

    st = _led_stroke()
    ok = np.ones(len(st), bool)
    ok[3 + 7:] = False
    kept, notes = _keep_reached([st], [ok], reach=lambda s: np.zeros(len(s), bool))
    piece = kept[0]
    assert piece.unled == (0, 3) and np.array_equal(piece.lead, st.lead[:10])
    assert [(n["end"], n["samples"]) for n in notes] == [("end", 3)]
    tp = assemble([piece], standoff=0.2, approach_distance=0.05)
    assert tp.spray[tp.stroke == 0].tolist() == [False] + [True] * 9  # sprayed as cut
    # without a reach check (an arm the closed form does not model) nothing changes
    kept, notes = _keep_reached([st], [ok])
    assert len(kept) == 1 and np.array_equal(kept[0].lead, st.lead[:10]) and kept[0].unled == (0, 0) and notes == []


def test_a_stroke_without_leads_asked_gets_none_at_a_cut():
    """With lead_in_out left out of coverage.modifiers (lead_length 0) a cut piece stays as cut."""
    from paintopt.coverage.faces import _keep_reached

    st = _led_stroke()
    bare = replace(st.sliced(slice(3, 15)), lead_length=(0.0, 0.0))
    ok = np.ones(len(bare), bool)
    ok[7:] = False
    kept, notes = _keep_reached([bare], [ok], reach=lambda s: np.zeros(len(s), bool))
    assert len(kept) == 1 and not kept[0].lead.any() and kept[0].unled == (0, 0) and notes == []


def _long_box():
    size, center = [0.7, 0.2, 0.15], [0.45, 0.0, 0.3]
    p, n, _, _ = box_cloud(center=tuple(center), size=tuple(size))
    problem = parse_problem({"name": "long_box", "scene": {"part": {"kind": "box", "size": size,
                                                                    "pose": {"xyz": center}}},
                             "coverage": {"faces": "all"}})
    return _cloud(p, n), problem


def test_side_face_ends_cut_without_a_lead_are_listed_and_passed_dry_on_request():
    """A long box's walls beside the arm, their strokes along it cut to what the arm reaches (a flat
    wall: the lead past the cut goes on out of reach too). Every sprayed end of a side-face stroke
    that is not on a lead is listed in meta.ends_without_lead with the lead's length of samples;
    pass_dry (the timing's, where the arm crawls) switches the spray off over exactly those."""
    from paintopt.pipeline import _dry_spans, pass_dry

    cloud, problem = _long_box()
    tp = plan_faces(cloud, problem)
    top = sum(e["strokes"] for e in tp.info.faces if e["kind"] == "top")
    listed = {(e["stroke"], e["end"]): e["samples"] for e in tp.info.ends_without_lead}
    unled = set()
    for k in range(top, int(tp.stroke.max()) + 1):
        idx = np.flatnonzero(tp.stroke == k)
        if not tp.lead[idx[0]]:
            unled.add((k, "start"))
        if not tp.lead[idx[-1]]:
            unled.add((k, "end"))
    assert unled and set(listed) == unled
    step = problem.coverage.point_spacing
    assert all(round(problem.coverage.lead_in / step) - 1 <= n <= round(problem.coverage.lead_in / step) + 1
               for n in listed.values())
    ends = [{**e, "min_speed_m_s": 0.001, "floor_m_s": 0.02} for e in tp.info.ends_without_lead]
    dry = pass_dry(tp, ends)
    changed = np.flatnonzero(dry.spray != tp.spray)
    want = []
    for e in tp.info.ends_without_lead:
        idx = np.flatnonzero(tp.stroke == e["stroke"])
        n = e["samples"]
        want += list(idx[1:n + 1] if e["end"] == "start" else idx[len(idx) - n:])
    assert sorted(changed.tolist()) == sorted(int(w) for w in want) and not dry.spray[changed].any()
    spans = _dry_spans(dry, ends)
    assert [(s["stroke"], s["waypoints"], s["kind"]) for s in spans] == \
        [(e["stroke"], e["samples"], "dry_end") for e in tp.info.ends_without_lead]
    assert not any(s["whole_stroke"] for s in spans)


def test_the_joined_path_is_the_same_from_the_stroke_records_and_from_the_waypoints(monkeypatch):
    """plan_faces joins the planner's own stroke records (ToolPath.strokes); a path without them
    (read from a file) is rebuilt from its waypoints, to the same joined path."""
    import paintopt.coverage.faces as faces_mod

    p, n, _, _ = box_cloud()
    cloud = _cloud(p, n)
    problem = _problem(faces="all")
    table = problem.scene.table.height
    cases = [{}, {"floor_z": table}]
    with_records = [plan_faces(cloud, problem, **kw) for kw in cases]
    planner = faces_mod.plan
    calls = []

    def without_records(*args, **kwargs):
        tp = planner(*args, **kwargs)
        calls.append(tp.strokes is not None)
        return replace(tp, strokes=None)

    monkeypatch.setattr(faces_mod, "plan", without_records)
    rebuilt = [plan_faces(cloud, problem, **kw) for kw in cases]
    assert calls and all(calls)
    for a, b in zip(with_records, rebuilt, strict=True):
        assert np.array_equal(a.stroke, b.stroke) and np.array_equal(a.spray, b.spray)
        assert np.array_equal(a.lead, b.lead)
        assert np.allclose(a.poses, b.poses, atol=1e-12)
        assert a.info.faces == b.info.faces and a.info.ends_without_lead == b.info.ends_without_lead

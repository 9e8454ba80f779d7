"""The recorded Meshcat scene and animation, decoded and checked against Pinocchio directly."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from paintopt.viz.meshcat_scene import (
    FilmThickness,
    SceneStyle,
    _capsule_mesh,
    _rot_x90,
    animate_trajectory,
    build_scene,
    color_bar_for,
    recording_visualizer,
    sample_trajectory,
    subsample_indices,
    thickness_colors,
)

REPO = Path(__file__).resolve().parents[2]


def decoded(window) -> list[dict]:
    return [umsgpack.unpackb(c) for c in window.commands()]


def by_type(cmds, kind):
    return [c for c in cmds if c["type"] == kind]


def transforms(cmds) -> dict[str, np.ndarray]:
    return {c["path"]: np.asarray(c["matrix"], float).reshape(4, 4).T for c in by_type(cmds, "set_transform")}


def quat_to_matrix(x, y, z, w):
    """Textbook unit-quaternion rotation matrix (independent of scipy/meshcat)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="module")
def recorded(viz_robot, viz_meshes, viz_cloud, viz_tool_path, viz_trajectory):
    vis, window = recording_visualizer()
    info = build_scene(vis, viz_robot, viz_meshes, viz_cloud, viz_tool_path, q=viz_trajectory.q[0])
    anim = animate_trajectory(vis, viz_robot, viz_trajectory, speed=1.0)
    return decoded(window), info, anim


def test_recording_window_keeps_last_state_like_the_server():
    import meshcat.geometry as mg

    vis, window = recording_visualizer()
    vis["a"].set_object(mg.Box([1, 1, 1]))
    vis["a"].set_property("visible", False)
    vis["a"].set_object(mg.Sphere(0.5))  # replaces the object and drops its properties
    vis["b"].set_object(mg.Box([1, 2, 3]))
    vis["b"].delete()
    cmds = decoded(window)
    objs = by_type(cmds, "set_object")
    assert [c["path"] for c in objs] == ["/meshcat/a"]
    assert objs[0]["object"]["geometries"][0]["type"] == "SphereGeometry"
    assert not by_type(cmds, "set_property")


def test_robot_geometry_world_placement_matches_pinocchio(recorded, viz_robot, viz_trajectory):
    cmds, info, _ = recorded
    T = transforms(cmds)
    data, gdata = viz_robot.model.createData(), pin.GeometryData(viz_robot.visual_model)
    pin.forwardKinematics(viz_robot.model, data, viz_trajectory.q[0])
    pin.updateGeometryPlacements(viz_robot.model, data, viz_robot.visual_model, gdata)
    assert info.n_robot_geometries == len(viz_robot.visual_model.geometryObjects)
    for i, go in enumerate(viz_robot.visual_model.geometryObjects):
        jname = viz_robot.model.names[go.parentJoint]
        node = f"/meshcat/robot/{jname}"
        # universe geometry hangs under an untransformed node
        world_joint = T.get(node, np.eye(4))
        drawn = world_joint @ T[f"{node}/{go.name}"]
        expected = gdata.oMg[i].homogeneous @ _rot_x90()  # every UR5 visual is a cylinder
        np.testing.assert_allclose(drawn, expected, atol=1e-5)


def test_tool_and_link_tracks_follow_fk(recorded, viz_robot, viz_trajectory):
    cmds, _, anim = recorded
    (set_anim,) = by_type(cmds, "set_animation")
    clips = {a["path"]: a["clip"] for a in set_anim["animations"]}
    tool = clips["/meshcat/tool"]
    tracks = {t["name"]: t["keys"] for t in tool["tracks"]}
    assert tool["fps"] == pytest.approx(anim.fps)
    keys_p, keys_q = tracks[".position"], tracks[".quaternion"]
    assert len(keys_p) == anim.n_frames
    for k in (0, len(keys_p) // 2, len(keys_p) - 1):
        t = keys_p[k]["time"] / tool["fps"]
        q = np.array([np.interp(t, viz_trajectory.t, viz_trajectory.q[:, j]) for j in range(viz_robot.nq)])
        T = viz_robot.fk(q)
        np.testing.assert_allclose(keys_p[k]["value"], T[:3, 3], atol=1e-5)
        np.testing.assert_allclose(quat_to_matrix(*keys_q[k]["value"]), T[:3, :3], atol=1e-5)
    # the last key is the trajectory's end, at real speed
    assert keys_p[-1]["time"] / tool["fps"] == pytest.approx(viz_trajectory.duration, abs=1e-6)
    # every moving joint has its own clip
    for j in range(1, viz_robot.model.njoints):
        assert f"/meshcat/robot/{viz_robot.model.names[j]}" in clips


def test_spray_cone_visible_exactly_while_spraying(recorded, viz_trajectory):
    cmds, _, anim = recorded
    (set_anim,) = by_type(cmds, "set_animation")
    clip = next(a["clip"] for a in set_anim["animations"] if a["path"] == "/meshcat/tool/spray_cone")
    (track,) = clip["tracks"]
    assert track["name"] == ".visible" and track["type"] == "boolean"
    times = np.array([k["time"] / clip["fps"] for k in track["keys"]])
    vals = [k["value"] for k in track["keys"]]
    on = viz_trajectory.t[viz_trajectory.spray]
    # switches on at the first frame at/after spraying starts, off at the first after it stops
    assert vals[:3] == [False, True, False]
    assert times[1] == pytest.approx(np.ceil(on[0] * anim.fps) / anim.fps, abs=1e-6)
    assert on[-1] < times[2] <= on[-1] + 1 / anim.fps + 1e-9
    # static state before the animation starts: hidden
    props = [c for c in by_type(cmds, "set_property") if c["path"] == "/meshcat/tool/spray_cone"]
    assert props[-1]["value"] is False


def test_speed_scales_clip_rate_not_samples(viz_robot, viz_meshes, viz_cloud, viz_tool_path, viz_trajectory):
    vis, window = recording_visualizer()
    build_scene(vis, viz_robot, viz_meshes, viz_cloud, viz_tool_path)
    anim = animate_trajectory(vis, viz_robot, viz_trajectory, speed=2.0)
    (set_anim,) = by_type(decoded(window), "set_animation")
    clip = set_anim["animations"][0]["clip"]
    assert clip["fps"] == pytest.approx(2 * anim.fps)
    last = clip["tracks"][0]["keys"][-1]["time"]
    assert last / clip["fps"] == pytest.approx(viz_trajectory.duration / 2, abs=1e-6)


def test_frame_cap_lowers_fps(viz_robot, viz_meshes, viz_trajectory):
    style = SceneStyle(max_frames=30)
    vis, _ = recording_visualizer()
    build_scene(vis, viz_robot, viz_meshes, None, None, style=style)
    anim = animate_trajectory(vis, viz_robot, viz_trajectory, style=style)
    assert anim.n_frames <= 31 and anim.fps == pytest.approx(30 / viz_trajectory.duration)


def test_sample_trajectory_step_spray_and_endpoints(viz_trajectory):
    times, qs, spray = sample_trajectory(viz_trajectory, 10.0)
    assert times[0] == 0 and times[-1] == pytest.approx(viz_trajectory.duration)
    np.testing.assert_allclose(qs[0], viz_trajectory.q[0])
    np.testing.assert_allclose(qs[-1], viz_trajectory.q[-1])
    expected = (times > viz_trajectory.duration / 3) & (times < 2 * viz_trajectory.duration / 3)
    # a sample-and-hold can lag the analytic switch by at most one 8 ms sample
    assert np.sum(spray != expected) <= 2


def test_cloud_subsampled_and_drawn(viz_robot, viz_meshes, viz_tool_path):
    from paintopt.types import Cloud, ScanReport

    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (50_000, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    big = Cloud(pts, nrm, np.zeros(len(pts)), np.zeros(3), ScanReport(stages=()))
    vis, window = recording_visualizer()
    info = build_scene(
        vis, viz_robot, viz_meshes, big, viz_tool_path, style=SceneStyle(max_cloud_points=20_000, n_normals=100)
    )
    assert info.n_cloud_points <= 20_000 and info.n_normals == 100
    obj = next(c for c in decoded(window) if c["path"] == "/meshcat/cloud/points")["object"]
    pos = obj["geometries"][0]["data"]["attributes"]["position"]
    assert len(pos["array"].data) == info.n_cloud_points * 3 * 4  # float32 xyz


def test_toolpath_segments_split_by_spray(viz_robot, viz_meshes, viz_tool_path):
    vis, window = recording_visualizer()
    build_scene(vis, viz_robot, viz_meshes, None, viz_tool_path)
    cmds = {c["path"]: c for c in by_type(decoded(window), "set_object")}
    n = {}
    for name in ("spray", "travel"):
        attrs = cmds[f"/meshcat/toolpath/{name}"]["object"]["geometries"][0]["data"]["attributes"]
        n[name] = len(attrs["position"]["array"].data) // (2 * 3 * 4)
    # segment i-1 -> i is spraying when waypoint i sprays
    assert n["spray"] == int(viz_tool_path.spray[1:].sum())
    assert n["travel"] == int((~viz_tool_path.spray[1:]).sum())


def test_thickness_colours_use_the_colormap_at_nearest_sample():
    import matplotlib

    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    film = FilmThickness(pts, np.array([0.0, 50.0, 200.0]), target=50.0)
    bar = color_bar_for(film, "viridis")
    assert (bar.vmin, bar.vmax) == (0.0, 100.0)
    query = np.array([[0.9, 0.1, 0.0], [2.2, 0.0, 0.0], [-0.3, 0.0, 0.0]])
    cols = thickness_colors(query, film, bar)
    cmap = matplotlib.colormaps["viridis"]
    np.testing.assert_allclose(cols[0], cmap(0.5)[:3], atol=1e-6)
    np.testing.assert_allclose(cols[1], cmap(1.0)[:3], atol=1e-6)  # clipped above vmax
    np.testing.assert_allclose(cols[2], cmap(0.0)[:3], atol=1e-6)
    assert "viridis" in bar.describe() and "100 um" in bar.describe()


def test_thickness_without_cloud_draws_its_own_points(viz_robot, viz_meshes):
    pts = np.array([[0.5, 0.0, 0.4], [0.6, 0.0, 0.4]])
    vis, window = recording_visualizer()
    info = build_scene(
        vis, viz_robot, viz_meshes, None, None, thickness=FilmThickness(pts, np.array([10.0, 90.0]), 50.0)
    )
    assert info.n_cloud_points == 2 and info.color_bar is not None
    assert "/meshcat/cloud/points" in {c["path"] for c in by_type(decoded(window), "set_object")}
    # Visualizer.static_html() works on the recording window too
    assert "MeshCat.Viewer" in vis.static_html()


def test_paint_result_like_record_is_accepted():
    from types import SimpleNamespace

    from paintopt.viz.meshcat_scene import as_film_thickness

    rec = SimpleNamespace(points=np.zeros((2, 3)), thickness_um=np.array([1.0, 2.0]), target_thickness_um=40.0)
    film = as_film_thickness(rec)
    assert film.target == 40.0 and film.values.tolist() == [1.0, 2.0]
    with pytest.raises(TypeError, match="thickness_um"):
        as_film_thickness(SimpleNamespace(points=np.zeros((2, 3))))


def test_cylinder_axis_and_capsule_shape():
    # meshcat cylinders run along +y; URDF ones along +z
    np.testing.assert_allclose(_rot_x90()[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    r, h = 0.05, 0.2
    v, f = _capsule_mesh(r, h)
    # distance from every vertex to the axis segment |z| <= h is the radius
    zc = np.clip(v[:, 2], -h, h)
    d = np.linalg.norm(v - np.stack([np.zeros_like(zc), np.zeros_like(zc), zc], 1), axis=1)
    np.testing.assert_allclose(d, r, atol=1e-12)
    assert f.max() < len(v) and v[:, 2].max() == pytest.approx(h + r)


def test_decimate_keeps_shape(viz_meshes):
    from paintopt.viz.meshcat_scene import decimate

    part = viz_meshes["part"]
    small = decimate(part, 1000)
    assert len(small.triangles) <= 1000 < len(part.triangles)
    assert decimate(part, len(part.triangles)) is part
    # clustering moves a vertex by less than one cell: bounding box kept within a cell size
    cell = np.sqrt(2 * part.face_areas.sum() / 1000) * 1.25**3
    np.testing.assert_allclose(small.vertices.min(0), part.vertices.min(0), atol=cell)
    np.testing.assert_allclose(small.vertices.max(0), part.vertices.max(0), atol=cell)
    # and the area stays close (a flat slab keeps its faces)
    assert abs(small.face_areas.sum() / part.face_areas.sum() - 1) < 0.15


def test_subsample_indices():
    assert subsample_indices(5, 10).tolist() == [0, 1, 2, 3, 4]
    idx = subsample_indices(1000, 7)
    assert len(idx) == 7 and idx[0] == 0 and idx[-1] == 999


def test_only_viz_imports_meshcat():
    pattern = re.compile(r"^\s*(import meshcat|from meshcat)", re.M)
    offenders = [
        str(p.relative_to(REPO))
        for p in (REPO / "paintopt").rglob("*.py")
        if "viz" not in p.relative_to(REPO / "paintopt").parts[:1] and pattern.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []


def test_viz_package_import_is_light():
    import subprocess
    import sys

    code = "import sys, paintopt.viz; print('meshcat' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert out.stdout.strip() == "False"


def test_pack_command_gives_umsgpacks_single_precision_bytes(viz_robot, viz_meshes, viz_tool_path, viz_trajectory):
    """The compiled packing against meshcat's own umsgpack, on every command of a recorded scene
    (typed arrays, transforms, materials, the animation) and on the edge values of each type."""
    from paintopt.viz.meshcat_scene import animate_trajectory, build_scene, pack_command, recording_visualizer

    vis, window = recording_visualizer()
    sent = []
    original = window.send
    window.send = lambda command: (sent.append(command.lower()), original(command))  # type: ignore[method-assign]
    build_scene(vis, viz_robot, viz_meshes, None, viz_tool_path)
    animate_trajectory(vis, viz_robot, viz_trajectory)
    edge = {"ints": [0, 1, -1, 127, 128, -33, 2**16, -(2**31), 2**40], "floats": [0.0, -1.5, 1e-30, 3.4e38, 1 / 3],
            "str": ["", "a" * 31, "b" * 32, "é" * 200, "c" * 70000], "bin": [b"", b"\x00" * 300],
            "ext": umsgpack.Ext(0x17, b"\x01\x02\x03\x04"), "misc": [True, False, None, (1, 2)],
            "map": {str(i): i for i in range(20)}}
    assert len(sent) > 10
    for data in [*sent, edge]:
        assert pack_command(data) == umsgpack.packb(data, force_float_precision="single")

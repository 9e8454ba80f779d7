"""Bad input of every class, as a hostile user would give it: each is one stderr line naming the
file and the key or cause, exit code 2, no traceback, nothing written or left behind, no file of
the user's touched, and bounded time and memory (the whole process, measured from outside)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from .conftest import ROOT, Sandbox, snapshot  # noqa: TID252 - the sandbox lives beside the cases

# each case is a whole paintopt process
pytestmark = pytest.mark.slow

LOAD_S = 30.0  # a refusal at load: imports and a YAML parse
LATE_S = 90.0  # a refusal after the scan or at the IK's start
MAX_MB = 1500.0


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Sandbox], list[str]]  # writes the inputs, returns the command line
    expect: tuple[str, ...]  # substrings of the one error line
    max_s: float = LOAD_S
    names_file: str = "problem.yaml"  # the file the line must name


def solve(sb: Sandbox, base: str = "box", patch: dict | None = None, *extra: str, **kw) -> list[str]:
    return ["solve", str(sb.problem(base, patch, **kw)), "--no-playback", *extra]


def with_problem(cmd: str, base: str = "box", patch: dict | None = None, *extra: str) -> Callable[[Sandbox], list[str]]:
    return lambda sb: [cmd, str(sb.problem(base, patch)), *extra]


def patch(p: dict, base: str = "box", *extra: str) -> Callable[[Sandbox], list[str]]:
    return lambda sb: solve(sb, base, p, *extra)


def raw(text: str | bytes) -> Callable[[Sandbox], list[str]]:
    return lambda sb: ["solve", str(sb.problem(text=text)), "--no-playback"]


def data_file(
    name: str, content: bytes | Callable[[Path], None], key: tuple[str, ...], base: str
) -> Callable[[Sandbox], list[str]]:
    """A problem whose ``key`` names a file in the sandbox's data folder holding ``content``."""

    def build(sb: Sandbox) -> list[str]:
        f = sb.data / name
        if callable(content):
            content(f)
        else:
            f.write_bytes(content)
        p: dict = {}
        node = p
        for k in key[:-1]:
            node = node.setdefault(k, {})
        node[key[-1]] = str(f)
        return solve(sb, base, p)

    return build


# ----------------------------------------------------------------------------- input files


def _scan_frame() -> np.ndarray:
    return np.load(ROOT / "problems" / "scans" / "sine_panel_frame.npy")


def _cloud_file(ext: str, cut: float | None = None) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        from paintopt.scan.io import save_cloud

        pts = _scan_frame().reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        save_cloud(path, pts)
        if cut is not None:
            b = path.read_bytes()
            path.write_bytes(b[: int(len(b) * cut)])

    return make


def _pcd_ascii_cut(path: Path) -> None:
    pts = _scan_frame().reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {len(pts)}\n"
            f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n")
    body = "".join(f"{x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in pts[: len(pts) // 3])
    path.write_text(head + body)


def _bracket(cut: float | None = None, binary: bool = False) -> Callable[[Path], None]:
    def make(path: Path) -> None:
        from paintopt.scan.parts import load_mesh_file

        if binary:
            v, t = load_mesh_file(ROOT / "problems" / "parts" / "bracket.stl")
            import struct

            body = b"".join(struct.pack("<12fH", 0, 0, 1, *v[a], *v[b], *v[c], 0) for a, b, c in t)
            data = b"\0" * 80 + struct.pack("<I", len(t)) + body
        else:
            data = (ROOT / "problems" / "parts" / "bracket.stl").read_bytes()
        path.write_bytes(data if cut is None else data[: int(len(data) * cut)])

    return make


def _obj_cut(path: Path) -> None:
    """The bracket as OBJ, cut inside its 10th face line (as a download that stopped)."""
    from paintopt.scan.parts import load_mesh_file

    v, t = load_mesh_file(ROOT / "problems" / "parts" / "bracket.stl")
    faces = [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in t[:10]]
    text = "".join(f"v {a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in v) + "\n".join(faces[:9]) + "\n" + faces[9][:5]
    path.write_text(text)


def _obj_missing_vertices(path: Path) -> None:
    path.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\nf 1 2 40\n")


def _zero_area_stl(path: Path) -> None:
    facets = "".join(
        "facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 0.1 0 0\n  vertex 0.2 0 0\n endloop\nendfacet\n"
        for _ in range(4))
    path.write_text(f"solid flat\n{facets}endsolid flat\n")


def _npy(arr: np.ndarray) -> Callable[[Path], None]:
    return lambda path: np.save(path, arr)


def _symlink_loop(path: Path) -> None:
    other = path.with_name("loop_b.npy")
    os.symlink(other, path)
    os.symlink(path, other)


SCAN_FILE = ("scan", "file")
PART_FILE = ("scene", "part", "file")


# ----------------------------------------------------------------------------- output folders


def _out_user_folder(cmd: str) -> Callable[[Sandbox], list[str]]:
    def build(sb: Sandbox) -> list[str]:
        args = [cmd, str(sb.problem()), "--out", str(sb.work / "mine")]
        return args + (["--no-playback"] if cmd == "solve" else [])

    return build


def _out(value: str, *extra: str) -> Callable[[Sandbox], list[str]]:
    return lambda sb: ["solve", str(sb.problem()), "--no-playback", "--out", value.format(sb=sb), *extra]


def _out_symlink(sb: Sandbox) -> list[str]:
    os.symlink(sb.work / "mine", sb.work / "link")
    return ["solve", str(sb.problem()), "--no-playback", "--out", str(sb.work / "link")]


def _outputs_dir_problem_folder(sb: Sandbox) -> list[str]:
    return ["solve", str(sb.problem(patch={"outputs": {"dir": "."}}, where=sb.data)), "--no-playback"]


def _outputs_dir_parent(sb: Sandbox) -> list[str]:
    return ["solve", str(sb.problem(patch={"outputs": {"dir": ".."}}, where=sb.data)), "--no-playback"]


def _paintopt_output_with_foreign_file(sb: Sandbox) -> list[str]:
    out = sb.work / "prev"
    out.mkdir()
    (out / "report.json").write_text("{}\n")
    (out / ".paintopt-output.json").write_text(json.dumps({"kind": "paintopt-output", "files": ["report.json"]}))
    (out / "my_notes.txt").write_text("not paintopt's\n")
    return ["solve", str(sb.problem()), "--no-playback", "--out", str(out)]


def _out_parent_is_file(sb: Sandbox) -> list[str]:
    (sb.work / "afile").write_text("x")
    return ["solve", str(sb.problem()), "--no-playback", "--out", str(sb.work / "afile" / "run")]


def _out_is_file(sb: Sandbox) -> list[str]:
    return ["solve", str(sb.problem()), "--no-playback", "--out", str(sb.work / "mine" / "notes.txt")]


def _cut_output(sb: Sandbox, name: str) -> list[str]:
    """An output folder whose ``name`` was cut to a third (a copy that stopped half-way)."""
    from paintopt.scan.io import save_cloud

    out = sb.data / "run"
    out.mkdir()
    from paintopt.coverage import save_toolpath
    from paintopt.types import ToolPath

    sb.problem(where=out)
    pts = np.random.default_rng(0).uniform(0, 0.1, (3000, 3)) + [0.4, 0.0, 0.3]
    save_cloud(out / "cloud.ply", pts, np.tile([0.0, 0.0, 1.0], (3000, 1)))
    t = np.arange(50) * 0.008
    (out / "trajectory.json").write_text(json.dumps({"t": t.tolist(), "q": [[0.0] * 6] * 50, "spray": [0] * 50}))
    m = 4
    save_toolpath(ToolPath(poses=np.tile(np.eye(4), (m, 1, 1)), stroke=np.zeros(m, int), spray=np.ones(m, bool),
                           arc_length=np.zeros(m), surface_point=np.zeros((m, 3)), surface_normal=np.zeros((m, 3)),
                           standoff=0.15), out / "toolpath.json")
    data = (out / name).read_bytes()
    (out / name).write_bytes(data[: len(data) // 3])
    return ["play", str(out), "--no-open"]


def _alias_bomb() -> str:
    lines = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        prev, cur = chr(96 + i), chr(97 + i)
        lines.append(f"{cur}: &{cur} [{', '.join(['*' + prev] * 9)}]")
    return "\n".join(lines) + "\nname: bomb\nscene: {part: {kind: box}}\n"


CASES: list[Case] = [
    # never delete what paintopt did not write
    Case("out-user-folder", _out_user_folder("solve"), ("--out", "mine", "paintopt did not write"), names_file="mine"),
    Case("scan-out-user-folder", _out_user_folder("scan"), ("--out", "paintopt did not write"), names_file="mine"),
    Case("path-out-user-folder", _out_user_folder("path"), ("--out", "paintopt did not write"), names_file="mine"),
    Case("out-dot", _out("."), ("--out", "the working folder"), names_file="work"),
    Case("out-empty", _out(""), ("--out", "empty"), names_file="--out"),
    Case("out-dotdot", _out(".."), ("--out", "a parent of the working folder"), names_file="--out"),
    Case("out-root", _out("/"), ("--out", "root folder"), names_file="--out"),
    Case("out-home", _out("{sb.home}"), ("--out", "home folder"), names_file="home"),
    Case("out-dot-forced", _out(".", "--force"), ("--out", "the working folder"), names_file="work"),
    Case("out-symlink", _out_symlink, ("--out", "symbolic link"), names_file="link"),
    Case("outputs-dir-problem-folder", _outputs_dir_problem_folder, ("outputs.dir", "the problem file's folder")),
    Case("outputs-dir-parent", _outputs_dir_parent, ("outputs.dir", "parent of the problem file's folder")),
    Case(
        "out-paintopt-with-foreign", _paintopt_output_with_foreign_file, ("my_notes.txt", "--force"), names_file="prev"
    ),
    Case("out-parent-is-file", _out_parent_is_file, ("--out", "is a file, not a folder"), names_file="afile"),
    Case("out-is-file", _out_is_file, ("--out", "not a folder"), names_file="notes.txt"),
    Case("out-name-too-long", _out("{sb.work}/" + "x" * 300), ("--out", "bytes long"), names_file="--out"),
    Case("out-unwritable", _out("/proc/paintopt-test/run"), ("--out", "cannot"), names_file="--out"),
    # a problem's name is a plain name
    Case("name-dotdot-path", patch({"name": "../../x"}), ("name:", "plain name")),
    Case("name-absolute", patch({"name": "/an/absolute/path"}), ("name:", "plain name")),
    Case("name-nested", patch({"name": "a/b/c"}), ("name:", "plain name")),
    Case("name-dot", patch({"name": "."}), ("name:", "plain name")),
    Case("name-long", patch({"name": "n" * 10_000}), ("name:", "plain name")),
    Case("name-empty", patch({"name": ""}), ("name:", "plain name")),
    Case("name-binary", raw("name: !!binary aGVsbG8=\nscene: {part: {kind: box}}\n"), ("name:",)),
    # NaN and inf anywhere
    Case("ground-z-nan", patch({"scene": {"ground": {"z": float("nan")}}}), ("scene.ground.z", "finite")),
    Case(
        "table-size-inf",
        patch({"scene": {"table": {"size": [float("inf"), float("inf")]}}}),
        ("scene.table.size", "finite"),
    ),
    Case("table-yaw-nan", patch({"scene": {"table": {"yaw": float("nan")}}}), ("scene.table.yaw", "finite")),
    Case(
        "part-pose-nan",
        patch({"scene": {"part": {"pose": {"xyz": [float("nan"), 0, 0.3]}}}}),
        ("scene.part.pose.xyz", "finite"),
    ),
    Case(
        "sensor-inf",
        patch({"scene": {"sensor": {"position": [0.4, float("-inf"), 1.0]}}}),
        ("scene.sensor.position", "finite"),
    ),
    Case("q-home-nan", patch({"robot": {"q_home": [0, float("nan"), 0, 0, 0, 0]}}), ("robot.q_home", "finite")),
    Case(
        "base-pose-inf",
        patch({"robot": {"base_pose": {"rpy": [0, 0, float("inf")]}}}),
        ("robot.base_pose.rpy", "finite"),
    ),
    Case("paint-speed-nan", patch({"spray": {"paint_speed": float("nan")}}), ("spray.paint_speed", "finite")),
    Case("spray-width-inf", patch({"spray": {"width": float("inf")}}), ("spray.width", "finite")),
    Case("limits-nan", patch({"limits": {"velocity_scale": float("nan")}}), ("limits.velocity_scale", "finite")),
    Case("direction-nan", patch({"coverage": {"direction": float("nan")}}), ("coverage.direction",)),
    Case(
        "spray-cmd-inf",
        with_problem("spray", "box", {"spray": {"film_rate": float("inf")}}),
        ("spray.film_rate", "finite"),
    ),
    # absurd sizes
    Case(
        "lidar-resolution",
        patch({"scene": {"sensor": {"resolution_deg": [1e-4, 1e-4]}}}),
        ("scene.sensor.resolution_deg", "rays"),
    ),
    Case("n-starts", patch({"ik": {"n_starts": 10**9}}), ("ik.n_starts", "1000")),
    Case(
        "ransac-iterations",
        patch({"scan": {"plane_removal": {"iterations": 10**9}}}),
        ("scan.plane_removal.iterations",),
    ),
    Case(
        "nb-neighbors",
        patch({"scan": {"outlier_removal": {"nb_neighbors": 10**9}}}),
        ("scan.outlier_removal.nb_neighbors",),
    ),
    Case("max-nn", patch({"normals": {"max_nn": 10**9}}), ("normals.max_nn",)),
    Case("min-points", patch({"scan": {"cluster": {"min_points": 10**9}}}), ("scan.cluster.min_points",)),
    Case("part-cell", patch({"ik": {"collision": {"part_cell": 1e-6}}}), ("ik.collision.part_cell",)),
    Case("part-100m", patch({"scene": {"part": {"size": [100.0, 100.0, 1.0]}}}), ("scene.part.size",)),
    Case("overlap", patch({"coverage": {"overlap": 0.9999}}), ("coverage.overlap", "strokes")),
    Case("point-spacing", patch({"coverage": {"point_spacing": 1e-6}}), ("coverage.point_spacing", "waypoints")),
    Case("grid-resolution", patch({"coverage": {"grid_resolution": 1e-7}}), ("coverage.grid_resolution", "cells")),
    Case("seed-negative", patch({"scan": {"seed": -1}}), ("scan.seed",)),
    Case(
        "mesh-scale",
        patch({"scene": {"part": {"scale": 1e5}}}, "mesh_part"),
        ("scene.part.scale", "m across"),
        max_s=LATE_S,
    ),
    # YAML
    Case("alias-bomb", raw(_alias_bomb()), ("expands to more than",)),
    Case("deep-nesting", raw("name: deep\nscene: " + "[" * 5000 + "]" * 5000 + "\n"), ("nested",)),
    Case("self-alias", raw("name: &n [1, *n]\nscene: {part: {kind: box}}\n"), ("alias",)),
    Case("duplicate-key", raw("name: a\nname: b\nscene: {part: {kind: box}}\n"), ("duplicate key 'name'",)),
    Case(
        "huge-file",
        raw("name: big\nscene: {part: {kind: box}}\ndescription: [" + "1, " * 500_000 + "1]\n"),
        ("at most 1,000,000 bytes",),
    ),
    Case("null-byte", raw(b"name: a\x00b\nscene: {part: {kind: box}}\n"), ("null byte",)),
    Case("escaped-null", raw('name: "a\\0b"\nscene: {part: {kind: box}}\n'), ("null byte",)),
    Case("python-tag", raw("name: !!python/object/apply:os.system ['echo pwned']\nscene: {}\n"), ("invalid YAML",)),
    Case("syntax", raw("name: t\nscene: [unclosed\n"), ("invalid YAML at line",)),
    Case("top-level-list", raw("- 1\n- 2\n"), ("mapping",)),
    Case("not-utf8", raw(b"name: caf\xe9\nscene: {part: {kind: box}}\n"), ("UTF-8",)),
    Case("empty-file", raw(""), ("mapping",)),
    Case("missing-problem", lambda sb: ["solve", str(sb.work / "problem.yaml")], ("file not found",)),
    Case("problem-is-folder", lambda sb: ["solve", str(sb.work / "mine")], ("folder",), names_file="mine"),
    # types
    Case("bool-standoff", patch({"coverage": {"standoff": True}}), ("coverage.standoff", "must be a number")),
    Case(
        "bool-in-size", patch({"scene": {"part": {"size": [True, 0.2, 0.1]}}}), ("scene.part.size", "must be a number")
    ),
    Case("bool-seed", patch({"ik": {"seed": False}}), ("ik.seed", "must be a number")),
    Case("string-number", patch({"spray": {"width": "wide"}}), ("spray.width",)),
    Case("unknown-key", patch({"coverage": {"standof": 0.1}}), ("coverage.standof", "unknown key")),
    Case("nested-list-key", raw("name: t\nscene: {part: {kind: box}, [1, 2]: 3}\n"), ("key",)),
    # files
    Case(
        "npy-complex",
        data_file("c.npy", _npy(np.ones((100, 3), complex)), SCAN_FILE, "real_scan"),
        ("c.npy", "real numbers"),
        max_s=LATE_S,
        names_file="c.npy",
    ),
    Case(
        "npy-object",
        data_file(
            "o.npy", lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True), SCAN_FILE, "real_scan"
        ),
        ("o.npy",),
        max_s=LATE_S,
        names_file="o.npy",
    ),
    Case(
        "npy-garbage",
        data_file("g.npy", os.urandom(3000), SCAN_FILE, "real_scan"),
        ("g.npy", "cannot read"),
        max_s=LATE_S,
        names_file="g.npy",
    ),
    Case(
        "npy-truncated",
        data_file(
            "t.npy", lambda p: (np.save(p, _scan_frame()), p.write_bytes(p.read_bytes()[:5000])), SCAN_FILE, "real_scan"
        ),
        ("t.npy",),
        max_s=LATE_S,
        names_file="t.npy",
    ),
    Case(
        "ply-truncated",
        data_file("cut.ply", _cloud_file(".ply", 1 / 3), SCAN_FILE, "real_scan"),
        ("cut.ply", "truncated"),
        max_s=LATE_S,
        names_file="cut.ply",
    ),
    Case(
        "pcd-truncated-binary",
        data_file("cut.pcd", _cloud_file(".pcd", 1 / 3), SCAN_FILE, "real_scan"),
        ("cut.pcd", "truncated"),
        max_s=LATE_S,
        names_file="cut.pcd",
    ),
    Case(
        "pcd-truncated-ascii",
        data_file("cuta.pcd", _pcd_ascii_cut, SCAN_FILE, "real_scan"),
        ("cuta.pcd", "points"),
        max_s=LATE_S,
        names_file="cuta.pcd",
    ),
    Case(
        "xyz-text-garbage",
        data_file("g.xyz", b"1 2 3\n4 five 6\n", SCAN_FILE, "real_scan"),
        ("g.xyz",),
        max_s=LATE_S,
        names_file="g.xyz",
    ),
    Case(
        "scan-symlink-loop",
        data_file("loop_a.npy", _symlink_loop, SCAN_FILE, "real_scan"),
        ("scan.file",),
        names_file="loop_a.npy",
    ),
    Case(
        "scan-file-folder", lambda sb: solve(sb, "real_scan", {"scan": {"file": str(sb.data)}}), ("scan.file", "folder")
    ),
    Case(
        "scan-file-empty", data_file("e.npy", b"", SCAN_FILE, "real_scan"), ("scan.file", "empty"), names_file="e.npy"
    ),
    Case(
        "stl-truncated-ascii",
        data_file("cut.stl", _bracket(0.5), PART_FILE, "mesh_part"),
        ("cut.stl", "truncated"),
        max_s=LATE_S,
        names_file="cut.stl",
    ),
    Case(
        "stl-truncated-binary",
        data_file("cutb.stl", _bracket(0.6, binary=True), PART_FILE, "mesh_part"),
        ("cutb.stl", "truncated"),
        max_s=LATE_S,
        names_file="cutb.stl",
    ),
    Case(
        "obj-truncated",
        data_file("cut.obj", _obj_cut, PART_FILE, "mesh_part"),
        ("cut.obj",),
        max_s=LATE_S,
        names_file="cut.obj",
    ),
    Case(
        "obj-missing-vertex",
        data_file("m.obj", _obj_missing_vertices, PART_FILE, "mesh_part"),
        ("m.obj", "vertex 40"),
        max_s=LATE_S,
        names_file="m.obj",
    ),
    Case(
        "mesh-zero-area",
        data_file("flat.stl", _zero_area_stl, PART_FILE, "mesh_part"),
        ("flat.stl", "zero area"),
        max_s=LATE_S,
        names_file="flat.stl",
    ),
    Case(
        "mesh-missing",
        lambda sb: solve(sb, "mesh_part", {"scene": {"part": {"file": "nope.stl"}}}),
        ("scene.part.file", "file not found"),
    ),
    Case(
        "urdf-garbage",
        data_file("r.urdf", b"<robot name='x'><link", ("robot", "urdf"), "box"),
        ("r.urdf",),
        max_s=LATE_S,
        names_file="r.urdf",
    ),
    # other commands
    Case("workspace-samples-0", with_problem("workspace", "box", None, "--samples", "0"), ("--samples",)),
    Case(
        "play-speed-nan",
        lambda sb: ["play", str(sb.work / "mine"), "--no-open", "--speed", "nan"],
        ("--speed",),
        names_file="--speed",
    ),
    Case("play-not-an-output", lambda sb: ["play", str(sb.work / "mine"), "--no-open"], ("mine",), names_file="mine"),
    Case("play-cut-cloud", lambda sb: _cut_output(sb, "cloud.ply"), ("cloud.ply",), names_file="cloud.ply"),
    Case(
        "play-cut-trajectory",
        lambda sb: _cut_output(sb, "trajectory.json"),
        ("trajectory.json",),
        names_file="trajectory.json",
    ),
    Case(
        "cache-is-file",
        lambda sb: ((sb.data / "cachefile").write_text("x"), solve(sb))[1],
        ("PAINTOPT_CACHE",),
        max_s=LATE_S,
        names_file="cachefile",
    ),
    Case("compare-ik-negative", lambda sb: ["compare-ik", "--n", "-1"], ("--n",), names_file="--n"),
    # unreachable: fail in seconds, not minutes
    Case(
        "base-inside-table",
        patch({"robot": {"base_pose": {"xyz": [0, 0, 0.1]}}}),
        ("robot.base_pose", "contact"),
        max_s=LATE_S,
    ),
    Case(
        "base-upside-down",
        patch({"robot": {"base_pose": {"xyz": [0, 0, 0.3], "rpy": [180, 0, 180]}}}),
        ("robot.base_pose", "contact"),
        max_s=LATE_S,
    ),
    Case(
        "tall-column",
        patch(
            {
                "scene": {
                    "part": {"size": [0.1, 0.1, 1.2]},
                    "sensor": {"position": [0.42, -0.5, 2.2], "look_at": [0.42, 0, 1.4]},
                },
                "scan": {"crop_box": {"min": [0.2, -0.3, 0.28], "max": [0.7, 0.3, 1.6]}},
            }
        ),
        ("scene.part.pose",),
        max_s=LATE_S,
    ),
    Case(
        "part-out-of-reach",
        patch(
            {
                "scene": {
                    "table": {"center": [0.9, 0.0], "size": [2.2, 0.8]},
                    "part": {"pose": {"xyz": [1.5, 0.0, 0.3]}},
                    "sensor": {"position": [1.5, -0.55, 1.05], "look_at": [1.5, 0.0, 0.36]},
                },
                "scan": {"crop_box": {"min": [1.25, -0.2, 0.28], "max": [1.75, 0.2, 0.5]}},
            }
        ),
        ("beyond the arm's reach",),
        max_s=LATE_S,
    ),
    Case(
        "part-floating",
        patch({"scene": {"part": {"pose": {"xyz": [0.42, 0.0, 0.45]}}}}),
        ("off the table",),
        max_s=LATE_S,
    ),
    Case(
        "sensor-sees-nothing",
        patch({"scene": {"sensor": {"look_at": [0.42, 3.0, 1.4]}}}),
        ("sees no point",),
        max_s=LATE_S,
    ),
]


def test_at_least_sixty_cases():
    assert len(CASES) >= 60
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_exit_2(sandbox: Sandbox, case: Case):
    env = {"PAINTOPT_CACHE": str(sandbox.data / "cachefile")} if case.id == "cache-is-file" else None
    args = case.build(sandbox)
    before = snapshot(sandbox.root)
    run = sandbox.run(*args, timeout=case.max_s + 60, env=env)
    after = snapshot(sandbox.root)
    out = run.stdout + run.stderr
    assert run.returncode == 2, f"exit {run.returncode}\nstdout: {run.stdout[-2000:]}\nstderr: {run.stderr[-2000:]}"
    assert "Traceback" not in out, out[-3000:]
    assert len(run.error_lines) == 1, run.stderr
    line = run.error_lines[0]
    assert line.startswith("paintopt ") and "error" in line, line
    assert case.names_file in line, line
    for text in case.expect:
        assert text in line, f"{text!r} not in: {line}"
    assert after == before, f"files changed: {sorted(set(after) ^ set(before)) or 'contents'}"
    assert run.seconds < case.max_s, f"{run.seconds:.1f} s"
    assert run.peak_mb < MAX_MB, f"{run.peak_mb:.0f} MB"

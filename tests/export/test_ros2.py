"""ROS 2 export: JointTrajectory YAML, FollowJointTrajectory goal YAML, rosbag2 (MCAP).

The bag is read back with rosbags' AnyReader from the definitions embedded in the bag itself, the
YAML with yaml.safe_load (what the ROS 2 command line uses); both are compared with hand-written
values (synthetic trajectory) and with trajectory.csv / trajectory.json of a real solve.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from paintopt import cli
from paintopt.exceptions import PaintoptError
from paintopt.export import atomic_output_dir, write_trajectory_csv, write_trajectory_json
from paintopt.export.folder import MARKER, read_manifest
from paintopt.export.ros2 import (
    BAG,
    FLOW_TOPIC,
    GOAL_YAML,
    MESSAGE_YAML,
    SPRAY_TOPIC,
    TRAJECTORY_TOPIC,
    UR_JOINT_NAMES,
    export_ros2,
    goal_yaml,
    joint_trajectory_yaml,
    write_ros2,
)
from paintopt.types import Trajectory

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
         "wrist_3_joint"]


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(timestamp [ns], message)], deserialised from the bag's own message definitions."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:  # no default typestore: the embedded definitions or nothing
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types[TRAJECTORY_TOPIC] == "trajectory_msgs/msg/JointTrajectory"
    assert types[SPRAY_TOPIC] == "std_msgs/msg/Bool"
    return out


# ----------------------------------------------------------------------------- synthetic, exact


@pytest.fixture(scope="module")
def small():
    """7 samples with awkward times and values: an exact time (2 s + 1 ns), a value that repr
    writes as 1e-05 (PyYAML reads that as a string), -0.0, a huge and a tiny number."""
    t = np.array([0.0, 0.008, 0.5, 1.25, 2.000000001, 2.5, 3.0])
    q = np.arange(42, dtype=float).reshape(7, 6) / 7.0
    q[1, 2] = 1e-05
    q[3, 0] = -0.0
    q[4, 5] = 1.5e20
    qd = -q / 3.0
    qd[2, 1] = 2.5e-300
    qdd = q * 1.0000001
    spray = np.array([0, 0, 1, 1, 1, 0, 1], dtype=bool)
    flow = np.array([0.0, 0.0, 1.0, 0.4, 0.4, 0.0, 0.7])
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=spray, dt=0.008, waypoint_time=np.zeros(0), flow=flow)


# time_from_start of `small`, by hand
SMALL_TFS = [(0, 0), (0, 8_000_000), (0, 500_000_000), (1, 250_000_000), (2, 1), (2, 500_000_000), (3, 0)]


def _points_of_yaml(msg: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int]]]:
    pts = msg["points"]
    for p in pts:
        for k in ("positions", "velocities", "accelerations"):
            assert all(type(x) is float for x in p[k]), p[k]  # never a string: the CLI would refuse it
    return (np.array([p["positions"] for p in pts]), np.array([p["velocities"] for p in pts]),
            np.array([p["accelerations"] for p in pts]),
            [(p["time_from_start"]["sec"], p["time_from_start"]["nanosec"]) for p in pts])


def test_yaml_parses_back_to_the_exact_values(small):
    msg = yaml.safe_load(joint_trajectory_yaml(small, NAMES))
    assert set(msg) == {"header", "joint_names", "points"}
    assert msg["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    assert msg["joint_names"] == NAMES
    q, qd, qdd, tfs = _points_of_yaml(msg)
    assert np.array_equal(q, small.q) and np.array_equal(qd, small.qd) and np.array_equal(qdd, small.qdd)
    assert q[1, 2] == 1e-05 and qd[2, 1] == 2.5e-300 and q[4, 5] == 1.5e20
    assert np.signbit(q[3, 0])
    assert tfs == SMALL_TFS


def test_goal_yaml_is_the_message_under_trajectory(small):
    goal = yaml.safe_load(goal_yaml(small, NAMES))
    assert list(goal) == ["trajectory"]
    assert goal["trajectory"] == yaml.safe_load(joint_trajectory_yaml(small, NAMES))


def test_bag_holds_the_message_and_the_switches(tmp_path, small):
    written = write_ros2(tmp_path, small, NAMES)
    assert sorted(written.files) == sorted([MESSAGE_YAML, GOAL_YAML, f"{BAG}/bag.mcap", f"{BAG}/metadata.yaml"])
    assert written.points == 7 and written.spray_messages == 4 and written.flow_messages == 5
    bag = read_bag(tmp_path / BAG)
    [(stamp, msg)] = bag[TRAJECTORY_TOPIC]
    assert stamp == 0 and msg.joint_names == NAMES
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
    assert len(msg.points) == 7
    for i, p in enumerate(msg.points):
        assert np.array_equal(p.positions, small.q[i]) and np.array_equal(p.velocities, small.qd[i])
        assert np.array_equal(p.accelerations, small.qdd[i]) and len(p.effort) == 0
        assert (p.time_from_start.sec, p.time_from_start.nanosec) == SMALL_TFS[i]
    # spray 0 0 1 1 1 0 1: off at 0, on at 0.5 s, off at 2.5 s, on at 3 s
    assert [(s, m.data) for s, m in bag[SPRAY_TOPIC]] == [
        (0, False), (500_000_000, True), (2_500_000_000, False), (3_000_000_000, True)]
    # flow 0 0 1 .4 .4 0 .7
    assert [(s, m.data) for s, m in bag[FLOW_TOPIC]] == [
        (0, 0.0), (500_000_000, 1.0), (1_250_000_000, 0.4), (2_500_000_000, 0.0), (3_000_000_000, 0.7)]
    meta = yaml.safe_load((tmp_path / BAG / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["message_count"] == 1 + 4 + 5


def test_spray_topic_follows_the_led_valve_command(tmp_path, small):
    # the valve output switches earlier than the spray state (trigger delays): the gun is driven by it
    command = np.array([0, 1, 1, 1, 0, 1, 1], dtype=bool)
    write_ros2(tmp_path, small, NAMES, spray_command=command)
    bag = read_bag(tmp_path / BAG)
    assert [(s, m.data) for s, m in bag[SPRAY_TOPIC]] == [
        (0, False), (8_000_000, True), (2_000_000_001, False), (2_500_000_000, True)]
    with pytest.raises(PaintoptError, match="6 valve commands for 7 samples"):
        write_ros2(tmp_path / "x", small, NAMES, spray_command=command[:6])


def test_no_flow_topic_without_a_flow(tmp_path, small):
    write_ros2(tmp_path, dataclasses.replace(small, flow=None), NAMES)
    assert FLOW_TOPIC not in read_bag(tmp_path / BAG)


def test_joint_names_are_the_models_own(small):
    other = ["j_a", "j_b", "j_c", "j_d", "j_e", "j_f"]
    assert yaml.safe_load(joint_trajectory_yaml(small, other))["joint_names"] == other
    assert yaml.safe_load(joint_trajectory_yaml(small, None))["joint_names"] == list(UR_JOINT_NAMES) == NAMES
    with pytest.raises(PaintoptError, match="5 joint names for 6 joints"):
        joint_trajectory_yaml(small, other[:5])
    with pytest.raises(PaintoptError, match="distinct"):
        joint_trajectory_yaml(small, ["a"] * 6)


def test_ur5_urdf_uses_the_drivers_names(ur5_at_origin):
    assert ur5_at_origin.joint_names == NAMES


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"t": np.array([0.0, 0.008, 0.008, 1.25, 2.0, 2.5, 3.0])}, "increase strictly"),
        ({"t": np.array([0.0, 0.008, 0.5, 1.25, np.nan, 2.5, 3.0])}, "finite"),
        ({"q": np.full((7, 6), np.nan)}, "q holds NaN"),
        ({"qdd": np.zeros((7, 5))}, "qdd has shape"),
    ],
    ids=["repeated-time", "nan-time", "nan-q", "bad-shape"],
)
def test_bad_trajectories_are_refused(tmp_path, small, change, message):
    with pytest.raises(PaintoptError, match=message):
        write_ros2(tmp_path, dataclasses.replace(small, **change), NAMES)


# ----------------------------------------------------------------------------- paintopt export --ros2


def _fake_solve_output(folder: Path, tr: Trajectory) -> Path:
    """A paintopt output with the files a solve writes for the trajectory (by the real writers)."""
    with atomic_output_dir(folder, command="solve") as tmp:
        write_trajectory_csv(tmp / "trajectory.csv", tr)
        write_trajectory_json(tmp / "trajectory.json", tr, NAMES)
        (tmp / "report.json").write_text("{}\n")
    return folder


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_export_adds_ros2_and_touches_nothing_else(tmp_path, small, capsys):
    out = _fake_solve_output(tmp_path / "run", small)
    before = _snapshot(out)
    assert cli.main(["export", str(out), "--ros2"]) == 0
    after = _snapshot(out)
    added = sorted(set(after) - set(before))
    assert added == sorted([MESSAGE_YAML, GOAL_YAML, f"{BAG}/bag.mcap", f"{BAG}/metadata.yaml"])
    assert all(after[k] == v for k, v in before.items() if k != MARKER)
    assert set(read_manifest(out)["files"]) == set(after) - {MARKER}
    msg = yaml.safe_load((out / MESSAGE_YAML).read_text())
    q, _, _, tfs = _points_of_yaml(msg)
    assert np.array_equal(q, small.q) and tfs == SMALL_TFS
    assert "7 points, 4 spray messages" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary folder or lock left
    # again: the previous ros2/ files are replaced, the result is the same
    assert cli.main(["export", str(out), "--ros2"]) == 0
    again = _snapshot(out)
    assert {k: again[k] for k in added} == {k: after[k] for k in added}


def _bad_folder(tmp_path: Path, small: Trajectory, kind: str) -> Path:
    out = tmp_path / "run"
    if kind == "missing":
        return out
    if kind == "file":
        out.write_text("x")
        return out
    if kind == "no-manifest":
        out.mkdir()
        write_trajectory_json(out / "trajectory.json", small, NAMES)
        return out
    _fake_solve_output(out, small)
    if kind == "no-trajectory":
        (out / "trajectory.json").unlink()
    elif kind == "truncated-json":
        text = (out / "trajectory.json").read_text()
        (out / "trajectory.json").write_text(text[: len(text) // 2])
    elif kind == "csv-disagrees":
        lines = (out / "trajectory.csv").read_text().splitlines()
        cells = lines[3].split(",")
        cells[1] = f"{float(cells[1]) + 1e-6:.9f}"
        lines[3] = ",".join(cells)
        (out / "trajectory.csv").write_text("\n".join(lines) + "\n")
    elif kind == "csv-short":
        lines = (out / "trajectory.csv").read_text().splitlines()
        (out / "trajectory.csv").write_text("\n".join(lines[:-2]) + "\n")
    return out


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("missing", "no such folder"),
        ("file", "is not a folder"),
        ("no-manifest", "not a paintopt output folder"),
        ("no-trajectory", "trajectory.json: missing"),
        ("truncated-json", "cannot read trajectory JSON"),
        ("csv-disagrees", "q of sample 2 differs from trajectory.json"),
        ("csv-short", "5 samples of 6 joints, trajectory.json has 7 of 6"),
    ],
)
def test_export_bad_folder_is_one_line_exit_2_nothing_written(tmp_path, small, capsys, kind, message):
    out = _bad_folder(tmp_path, small, kind)
    before = _snapshot(out) if out.is_dir() else None
    assert cli.main(["export", str(out), "--ros2"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("paintopt export: error: "), err
    assert message in lines[0] and "Traceback" not in err
    if before is not None:
        assert _snapshot(out) == before
    assert not (out / "ros2").exists()
    assert [p.name for p in tmp_path.iterdir()] == (["run"] if kind != "missing" else [])


def test_export_without_a_format_is_an_error(tmp_path, small, capsys):
    out = _fake_solve_output(tmp_path / "run", small)
    assert cli.main(["export", str(out)]) == 2
    assert "nothing to export: give --ros2" in capsys.readouterr().err


def test_export_library_call_returns_the_files(tmp_path, small):
    out = _fake_solve_output(tmp_path / "run", small)
    folder, written = export_ros2(out)
    assert folder == out.resolve() and all(p.is_file() and p.is_relative_to(folder) for p in written.files.values())


# ----------------------------------------------------------------------------- a real solve


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """flat_panel solved once, written twice: with ``outputs.ros2: true`` and without (no paint
    simulation, playback or plots: they do not change the trajectory)."""
    from paintopt import pipeline
    from paintopt.problem import load_problem

    base = tmp_path_factory.mktemp("ros2_solve")
    problem = load_problem(ROOT / "problems" / "flat_panel.yaml")
    result = pipeline.run(problem, paint=False)
    assert result.ok
    with_ros2 = dataclasses.replace(
        result, problem=problem.model_copy(update={"outputs": problem.outputs.model_copy(update={"ros2": True})}))
    a = pipeline.write_outputs(with_ros2, base / "with_ros2")
    b = pipeline.write_outputs(result, base / "without")
    return a, b


def _csv(folder: Path) -> tuple[list[str], np.ndarray]:
    text = (folder / "trajectory.csv").read_text().splitlines()
    return text[0].split(","), np.loadtxt(text[1:], delimiter=",", ndmin=2)


@pytest.mark.slow
def test_solve_bag_matches_trajectory_csv_point_by_point(solved):
    out, _ = solved
    header, data = _csv(out)
    n = 6
    t, q, qd = data[:, 0], data[:, 1:1 + n], data[:, 1 + n:1 + 2 * n]
    # the bag switches the valve output: the spray_command column (led by the trigger delays) where
    # the CSV has one, else the spray state
    assert "spray_command" in header  # the default trigger delays lead the valve
    spray = data[:, header.index("spray_command")] > 0.5
    assert not np.array_equal(spray, data[:, header.index("spray")] > 0.5)
    bag = read_bag(out / BAG)
    [(stamp, msg)] = bag[TRAJECTORY_TOPIC]
    assert stamp == 0 and msg.joint_names == NAMES and len(msg.points) == len(t) > 1000
    bq = np.array([p.positions for p in msg.points])
    bqd = np.array([p.velocities for p in msg.points])
    bt = np.array([p.time_from_start.sec * 1e9 + p.time_from_start.nanosec for p in msg.points])
    # the CSV prints q, qd with 9 decimals and t with 6: agreement to half a unit of the last digit
    assert np.max(np.abs(bq - q)) <= 5.01e-10 and np.max(np.abs(bqd - qd)) <= 5.01e-10
    assert np.max(np.abs(bt - t * 1e9)) <= 501.0
    assert all(0 <= p.time_from_start.nanosec < 10**9 for p in msg.points)
    # spray: one Bool at the start and one at each switch of the CSV's valve column, at that sample
    switches = [0] + [i for i in range(1, len(spray)) if spray[i] != spray[i - 1]]
    got = bag[SPRAY_TOPIC]
    assert len(switches) > 2 and [m.data for _, m in got] == [bool(spray[i]) for i in switches]
    assert np.max(np.abs(np.array([s for s, _ in got]) - t[switches] * 1e9)) <= 501.0
    if "flow" in header:  # the flow, where the trajectory carries one, the same way (CSV: 5 decimals)
        flow = data[:, header.index("flow")]
        fl = bag[FLOW_TOPIC]
        stamps = np.array([s for s, _ in fl])
        idx = np.searchsorted(np.rint(t * 1e9), stamps - 501)
        assert np.max(np.abs(np.array([m.data for _, m in fl]) - flow[idx])) <= 5.01e-6
        # between two messages the CSV's flow stays put
        seg = np.repeat(np.array([m.data for _, m in fl]), np.diff(np.append(idx, len(t))))
        assert np.max(np.abs(seg - flow)) <= 5.01e-6


@pytest.mark.slow
def test_solve_yaml_matches_trajectory_json_and_csv(solved):
    out, _ = solved
    d = json.loads((out / "trajectory.json").read_text())
    msg = yaml.safe_load((out / MESSAGE_YAML).read_text())
    q, qd, qdd, tfs = _points_of_yaml(msg)
    assert msg["joint_names"] == d["joint_names"] == NAMES
    assert np.array_equal(q, np.array(d["q"])) and np.array_equal(qd, np.array(d["qd"]))
    assert np.array_equal(qdd, np.array(d["qdd"]))
    ns = np.array([s * 10**9 + n for s, n in tfs])
    assert np.array_equal(ns, np.rint(np.array(d["t"]) * 1e9).astype(np.int64))
    _, data = _csv(out)
    assert np.max(np.abs(q - data[:, 1:7])) <= 5.01e-10 and np.max(np.abs(ns - data[:, 0] * 1e9)) <= 501.0
    # libyaml's parser with safe_load's resolver (the same YAML 1.1 rules), 3x faster on 1.5 MB
    goal = yaml.load((out / GOAL_YAML).read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    assert goal == {"trajectory": msg}
    # the joint trajectory controller rejects a last point faster than float epsilon (unless
    # allow_nonzero_velocity_at_trajectory_end), and a time that does not increase
    assert np.all(np.abs(qd[-1]) <= np.finfo(np.float32).eps) and np.all(np.diff(ns) > 0)


@pytest.mark.slow
def test_solve_report_and_manifest_list_the_ros2_files(solved):
    out, without = solved
    files = sorted([MESSAGE_YAML, GOAL_YAML, f"{BAG}/bag.mcap", f"{BAG}/metadata.yaml"])
    report = json.loads((out / "report.json").read_text())
    entry = report["ros2"]
    assert entry["files"] == files and entry["trajectory_topic"] == TRAJECTORY_TOPIC
    assert entry["goal_bytes"] == (out / GOAL_YAML).stat().st_size and entry["goal_fits_one_argument"] is False
    assert set(files) <= set(read_manifest(out)["files"])
    assert "ros2" not in json.loads((without / "report.json").read_text()) and not (without / "ros2").exists()


@pytest.mark.slow
def test_export_command_on_a_solve_gives_the_solves_files(solved, tmp_path):
    """`paintopt export OUT --ros2` (a process) on the output written without ROS 2 files writes
    the same YAML as the solve itself and the same bag messages, and changes no other file."""
    with_ros2, without = solved
    before = _snapshot(without)
    res = subprocess.run([sys.executable, "-m", "paintopt.cli", "export", str(without), "--ros2"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    after = _snapshot(without)
    assert all(after[k] == v for k, v in before.items() if k != MARKER)
    for name in (MESSAGE_YAML, GOAL_YAML):
        assert after[name] == (with_ros2 / name).read_bytes()
    a, b = read_bag(with_ros2 / BAG), read_bag(without / BAG)
    assert a.keys() == b.keys()
    assert [(s, m.data) for s, m in a[SPRAY_TOPIC]] == [(s, m.data) for s, m in b[SPRAY_TOPIC]]
    pa, pb = a[TRAJECTORY_TOPIC][0][1].points, b[TRAJECTORY_TOPIC][0][1].points
    assert all(np.array_equal(x.positions, y.positions) and np.array_equal(x.accelerations, y.accelerations)
               for x, y in zip(pa, pb, strict=True))


def test_outputs_ros2_key_is_read_and_checked(tmp_path):
    from paintopt.exceptions import ProblemError
    from paintopt.problem import load_problem

    data = yaml.safe_load((ROOT / "problems" / "flat_panel.yaml").read_text())
    assert load_problem(ROOT / "problems" / "flat_panel.yaml").outputs.ros2 is False
    for value, ok in ((True, True), ("maybe", False)):
        data["outputs"] = {"ros2": value}
        f = tmp_path / "p.yaml"
        f.write_text(yaml.safe_dump(data))
        if ok:
            assert load_problem(f).outputs.ros2 is True
        else:
            with pytest.raises(ProblemError, match="outputs.ros2"):
                load_problem(f)


def test_export_joint_prefix_reaches_yaml_and_bag(tmp_path, small, capsys):
    out = _fake_solve_output(tmp_path / "run", small)
    assert cli.main(["export", str(out), "--ros2", "--joint-prefix", "ur_"]) == 0
    want = ["ur_" + x for x in NAMES]
    assert yaml.safe_load((out / MESSAGE_YAML).read_text())["joint_names"] == want
    assert yaml.safe_load((out / GOAL_YAML).read_text())["trajectory"]["joint_names"] == want
    assert read_bag(out / BAG)[TRAJECTORY_TOPIC][0][1].joint_names == want
    assert cli.main(["export", str(out), "--ros2", "--joint-prefix", "ur prefix"]) == 2
    assert "--joint-prefix: letters, digits" in capsys.readouterr().err

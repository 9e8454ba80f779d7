"""ROS 2 export: the timed trajectory for the UR ROS 2 driver, with no ROS install needed.

Files (under ``ros2/`` in the output folder):

- ``joint_trajectory.yaml``: a ``trajectory_msgs/msg/JointTrajectory`` in the YAML form
  ``ros2 topic pub`` reads (one point per 125 Hz sample: positions [rad], velocities [rad/s],
  accelerations [rad/s^2], ``time_from_start`` as ``sec``/``nanosec``; header stamp 0 = "start on
  receipt");
- ``follow_joint_trajectory_goal.yaml``: the same message as a
  ``control_msgs/action/FollowJointTrajectory`` goal (``trajectory:`` key, tolerances left to the
  controller's own);
- ``bag/`` (``metadata.yaml`` + ``bag.mcap``): a rosbag2, MCAP storage, written with the pure-Python
  ``rosbags`` library: the message on :data:`TRAJECTORY_TOPIC` at bag time 0, the spray valve as
  ``std_msgs/msg/Bool`` on :data:`SPRAY_TOPIC` (its state at time 0, then one message per switch,
  stamped at the sample where it switches) and, when the flow follows the speed, the flow fraction
  as ``std_msgs/msg/Float64`` on :data:`FLOW_TOPIC` (same rule). Bag time is the trajectory's time
  base: ``t`` [s] of a sample is bag time ``round(t * 1e9)`` [ns].

Floats are written with Python's shortest round-trip form (``repr``), so the YAML parses back to
exactly the values of ``trajectory.json``; a form PyYAML (and so the ROS 2 command line) would read
as a string, ``1e-05``, is written ``1.0e-05``. Joint names are the robot model's (its URDF's): the
default UR5 URDF already uses the UR driver's names (:data:`UR_JOINT_NAMES`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from paintopt.exceptions import PaintoptError
from paintopt.types import Trajectory

log = logging.getLogger(__name__)

#: The joint names of the UR ROS 2 driver (``ur_robot_driver``, no ``tf_prefix``), base to wrist.
UR_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: The topic the driver's ``scaled_joint_trajectory_controller`` takes a whole trajectory on.
TRAJECTORY_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
SPRAY_TOPIC = "/paintopt/spray"
FLOW_TOPIC = "/paintopt/flow"

FOLDER = "ros2"
MESSAGE_YAML = f"{FOLDER}/joint_trajectory.yaml"
GOAL_YAML = f"{FOLDER}/follow_joint_trajectory_goal.yaml"
BAG = f"{FOLDER}/bag"
#: rosbag2 metadata version: 8 still writes QoS profiles as one YAML string, the form older readers
#: (Humble's) parse; 9 made them a list
BAG_VERSION: Literal[8] = 8
#: Linux's limit on one command-line argument (MAX_ARG_STRLEN) [bytes]: a longer YAML cannot be
#: given to ``ros2 action send_goal`` / ``ros2 topic pub`` as ``"$(cat FILE)"``
MAX_ARG_BYTES = 131072

_NS = 1_000_000_000


@dataclass(frozen=True)
class Ros2Files:
    """What :func:`write_ros2` wrote.

    Attributes:
        files: output-folder-relative name (``ros2/...``) -> path, bag files one by one.
        points: trajectory points (one per sample).
        spray_messages: ``std_msgs/msg/Bool`` messages on :data:`SPRAY_TOPIC` (1 + switches).
        flow_messages: ``std_msgs/msg/Float64`` messages on :data:`FLOW_TOPIC` (0 without a flow).
        goal_bytes: size of the goal YAML [bytes] (see :data:`MAX_ARG_BYTES`).
    """

    files: dict[str, Path]
    points: int
    spray_messages: int
    flow_messages: int
    goal_bytes: int


# ----------------------------------------------------------------------------- pure parts


def joint_names_for(n: int, joint_names: Sequence[str] | None) -> list[str]:
    """The joint names the ROS 2 files carry: the robot model's own (for the default UR5 URDF,
    the driver's); None = the driver's for a 6-joint arm.

    Raises:
        PaintoptError: a count that does not match ``n``, an empty or repeated name.
    """
    if joint_names is None:
        if n != len(UR_JOINT_NAMES):
            raise PaintoptError(f"ROS 2 export: {n} joints and no joint names (the UR names are for 6)")
        return list(UR_JOINT_NAMES)
    names = [str(x) for x in joint_names]
    if len(names) != n:
        raise PaintoptError(f"ROS 2 export: {len(names)} joint names for {n} joints")
    if any(not x.strip() for x in names) or len(set(names)) != len(names):
        raise PaintoptError(f"ROS 2 export: joint names must be distinct and not empty, got {names}")
    if names != list(UR_JOINT_NAMES):
        log.info("ROS 2 export: joint names %s are the robot model's, not the UR driver's", ", ".join(names))
    return names


def time_from_start_ns(t: np.ndarray) -> np.ndarray:
    """(K,) int64 ``time_from_start`` [ns] of the samples at ``t`` [s] (rounded to the ns).

    Raises:
        PaintoptError: a time that is not finite, negative, or not strictly increasing once rounded
            (the joint trajectory controller rejects such a trajectory).
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or not len(t):
        raise PaintoptError("ROS 2 export: the trajectory has no samples")
    if not np.all(np.isfinite(t)) or t[0] < 0:
        raise PaintoptError("ROS 2 export: sample times must be finite and >= 0")
    ns = np.rint(t * _NS).astype(np.int64)
    bad = np.flatnonzero(np.diff(ns) <= 0)
    if len(bad):
        i = int(bad[0])
        raise PaintoptError(f"ROS 2 export: sample times must increase strictly, "
                            f"t[{i}] = {t[i]!r} s and t[{i + 1}] = {t[i + 1]!r} s")
    return ns


def switch_events(ns: np.ndarray, values: np.ndarray) -> list[tuple[int, Any]]:
    """``(time [ns], value)`` at the first sample and at every sample whose value differs from
    the one before (sample-and-hold signals: spray on/off, flow fraction)."""
    values = np.asarray(values)
    idx = np.concatenate([[0], 1 + np.flatnonzero(values[1:] != values[:-1])])
    return [(int(ns[i]), values[i].item()) for i in idx]


def _f(x: float) -> str:
    """A float as YAML that PyYAML reads back as the same float (``repr``: shortest round trip)."""
    r = repr(float(x))
    if not math.isfinite(x):
        raise PaintoptError(f"ROS 2 export: a joint value is {r}")
    if "e" in r and "." not in r:  # 1e-05: PyYAML's YAML 1.1 float needs a dot (and a signed exponent)
        m, e = r.split("e")
        r = f"{m}.0e{e}"
    return r


def _row(a: np.ndarray) -> str:
    return "[" + ", ".join(_f(x) for x in a.tolist()) + "]"


def _check_arrays(tr: Trajectory, names: list[str]) -> None:
    n = len(names)
    for key in ("q", "qd", "qdd"):
        a = np.asarray(getattr(tr, key))
        if a.shape != (len(tr.t), n):
            raise PaintoptError(f"ROS 2 export: {key} has shape {a.shape}, expected ({len(tr.t)}, {n})")
        if not np.all(np.isfinite(a)):
            raise PaintoptError(f"ROS 2 export: {key} holds NaN or inf")


def _message_lines(tr: Trajectory, names: list[str], ns: np.ndarray) -> list[str]:
    lines = [
        "header:",
        "  stamp: {sec: 0, nanosec: 0}",  # 0: the controller starts the trajectory when it arrives
        "  frame_id: ''",
        "joint_names: [" + ", ".join(json.dumps(x) for x in names) + "]",  # a JSON string is YAML too
        "points:",
    ]
    q, qd, qdd = np.asarray(tr.q, float), np.asarray(tr.qd, float), np.asarray(tr.qdd, float)
    for i in range(len(ns)):
        sec, nsec = divmod(int(ns[i]), _NS)
        lines.append(f"- {{positions: {_row(q[i])}, velocities: {_row(qd[i])}, accelerations: {_row(qdd[i])}, "
                     f"time_from_start: {{sec: {sec}, nanosec: {nsec}}}}}")
    return lines


def joint_trajectory_yaml(trajectory: Trajectory, joint_names: Sequence[str] | None = None) -> str:
    """The ``trajectory_msgs/msg/JointTrajectory`` YAML (``ros2 topic pub`` form)."""
    return _message(trajectory, joint_names_for(np.asarray(trajectory.q).shape[1], joint_names))


def _message(tr: Trajectory, names: list[str]) -> str:
    _check_arrays(tr, names)
    return "\n".join(_message_lines(tr, names, time_from_start_ns(tr.t))) + "\n"


def goal_yaml(trajectory: Trajectory, joint_names: Sequence[str] | None = None) -> str:
    """The ``control_msgs/action/FollowJointTrajectory`` goal YAML: the message under ``trajectory:``."""
    return _goal_text(joint_trajectory_yaml(trajectory, joint_names))


def _goal_text(message: str) -> str:
    return "trajectory:\n" + "".join("  " + ln + "\n" for ln in message.splitlines())


def _header(what: str, names: list[str], tr: Trajectory) -> str:
    return (f"# paintopt: {what}; {len(tr.t)} points, {float(tr.t[-1]):.3f} s, joints "
            f"{', '.join(names)}; positions [rad], velocities [rad/s], accelerations [rad/s^2]\n")


# ----------------------------------------------------------------------------- writers


def _bag(path: Path, tr: Trajectory, names: list[str], valve: np.ndarray | None = None) -> tuple[int, int]:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    _check_arrays(tr, names)
    ns = time_from_start_ns(tr.t)
    store = get_typestore(Stores.ROS2_JAZZY)  # these messages are the same in every ROS 2 release
    T = store.types
    Time, Duration = T["builtin_interfaces/msg/Time"], T["builtin_interfaces/msg/Duration"]
    Point = T["trajectory_msgs/msg/JointTrajectoryPoint"]
    q, qd, qdd = (np.ascontiguousarray(a, dtype=np.float64) for a in (tr.q, tr.qd, tr.qdd))
    empty = np.zeros(0, dtype=np.float64)
    points = [Point(positions=q[i], velocities=qd[i], accelerations=qdd[i], effort=empty,
                    time_from_start=Duration(sec=int(ns[i] // _NS), nanosec=int(ns[i] % _NS)))
              for i in range(len(ns))]
    msg = T["trajectory_msgs/msg/JointTrajectory"](
        header=T["std_msgs/msg/Header"](stamp=Time(sec=0, nanosec=0), frame_id=""), joint_names=names, points=points)
    # the valve output (led by the trigger delays) is what a relay node switches the gun with
    spray = switch_events(ns, np.asarray(tr.spray if valve is None else valve, dtype=bool))
    flow = switch_events(ns, np.asarray(tr.flow_fraction, dtype=float)) if tr.flow is not None else []
    if flow and not all(math.isfinite(v) for _, v in flow):
        raise PaintoptError("ROS 2 export: the flow holds NaN or inf")
    with Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as bag:
        c = bag.add_connection(TRAJECTORY_TOPIC, msg.__msgtype__, typestore=store)
        bag.write(c, 0, store.serialize_cdr(msg, msg.__msgtype__))
        c = bag.add_connection(SPRAY_TOPIC, "std_msgs/msg/Bool", typestore=store)
        for stamp, on in spray:
            bag.write(c, stamp, store.serialize_cdr(T["std_msgs/msg/Bool"](data=bool(on)), "std_msgs/msg/Bool"))
        if flow:
            c = bag.add_connection(FLOW_TOPIC, "std_msgs/msg/Float64", typestore=store)
            for stamp, v in flow:
                bag.write(c, stamp, store.serialize_cdr(T["std_msgs/msg/Float64"](data=float(v)),
                                                        "std_msgs/msg/Float64"))
    return len(spray), len(flow)


def write_ros2(out_dir: Path | str, trajectory: Trajectory, joint_names: Sequence[str] | None = None, *,
               spray_command: np.ndarray | None = None) -> Ros2Files:
    """Write ``ros2/`` (the two YAML files and the bag) into ``out_dir`` (normally the temporary
    folder of an :class:`~paintopt.export.folder.OutputDir`).

    Args:
        spray_command: the valve output per sample, led by ``spray.trigger_on_s``/``trigger_off_s``
            (the ``spray_command`` column); None: the spray state itself (no trigger delays).
    """
    out = Path(out_dir)
    tr = trajectory
    names = joint_names_for(np.asarray(tr.q).shape[1], joint_names)
    message = _message(tr, names)
    goal = _goal_text(message)
    (out / FOLDER).mkdir(parents=True, exist_ok=True)
    files = {MESSAGE_YAML: out / MESSAGE_YAML, GOAL_YAML: out / GOAL_YAML}
    files[MESSAGE_YAML].write_text(_header("trajectory_msgs/msg/JointTrajectory", names, tr) + message,
                                   encoding="utf-8")
    goal_text = _header("control_msgs/action/FollowJointTrajectory goal", names, tr) + goal
    files[GOAL_YAML].write_text(goal_text, encoding="utf-8")
    if spray_command is not None and len(spray_command) != len(tr.t):
        raise PaintoptError(f"ROS 2 export: {len(spray_command)} valve commands for {len(tr.t)} samples")
    n_spray, n_flow = _bag(out / BAG, tr, names, spray_command)
    for f in sorted((out / BAG).iterdir()):
        files[f"{BAG}/{f.name}"] = f
    size = len(goal_text.encode())
    if size >= MAX_ARG_BYTES:
        log.debug("ROS 2 goal YAML is %.1f MB, too long for one command-line argument: send it with "
                 "`ros2 bag play` (see docs/ros2.md)", size / 1e6)
    return Ros2Files(files=files, points=len(tr.t), spray_messages=n_spray, flow_messages=n_flow, goal_bytes=size)


def report_entry(folder: Path | str, trajectory: Trajectory, spray_command: np.ndarray | None = None) -> dict[str, Any]:
    """The ``report.json`` ``ros2`` entry of an output folder (or its temporary folder) whose
    ``ros2/`` was written from ``trajectory``: files, topics, message counts, goal size."""
    folder = Path(folder)
    files = sorted(str(f.relative_to(folder)) for f in (folder / FOLDER).rglob("*") if f.is_file())
    ns = time_from_start_ns(trajectory.t)
    n_flow = len(switch_events(ns, trajectory.flow_fraction)) if trajectory.flow is not None else 0
    size = (folder / GOAL_YAML).stat().st_size
    return {
        "files": files,
        "points": len(ns),
        "trajectory_topic": TRAJECTORY_TOPIC,
        "spray_topic": SPRAY_TOPIC,
        "spray_messages": len(switch_events(ns, np.asarray(
            trajectory.spray if spray_command is None else spray_command, dtype=bool))),
        **({"flow_topic": FLOW_TOPIC, "flow_messages": n_flow} if n_flow else {}),
        "goal_bytes": size,
        "goal_fits_one_argument": size < MAX_ARG_BYTES,
    }


# ----------------------------------------------------------------------------- paintopt export --ros2


def _check_csv_agrees(folder: Path, tr: Trajectory) -> None:
    """trajectory.csv (when present) must hold the same samples as trajectory.json, to its
    printed precision (t to 1e-6 s, q and qd to 1e-9): a folder whose files disagree is corrupt."""
    from paintopt.export.trajectory_io import read_trajectory_csv

    path = folder / "trajectory.csv"
    if not path.exists():
        return
    csv = read_trajectory_csv(path)
    if csv.q.shape != tr.q.shape:
        raise PaintoptError(f"{path}: {csv.q.shape[0]} samples of {csv.q.shape[1]} joints, trajectory.json has "
                            f"{tr.q.shape[0]} of {tr.q.shape[1]}; the folder is inconsistent, solve again")
    checks = (("t", csv.t, tr.t, 6e-7), ("q", csv.q, tr.q, 6e-10), ("qd", csv.qd, tr.qd, 6e-10))
    for key, a, b, tol in checks:
        err = np.abs(a - b)
        if not np.all(err <= tol):
            i = int(np.unravel_index(np.nanargmax(np.where(np.isfinite(err), err, np.inf)), err.shape)[0])
            raise PaintoptError(f"{path}: {key} of sample {i} differs from trajectory.json; the folder is "
                                "inconsistent, solve again")
    if not np.array_equal(csv.spray, np.asarray(tr.spray, dtype=bool)):
        raise PaintoptError(f"{path}: the spray column differs from trajectory.json; the folder is inconsistent, "
                            "solve again")


def export_ros2(out_dir: Path | str, *, force: bool = False, joint_prefix: str = "") -> tuple[Path, Ros2Files]:
    """``paintopt export OUT_DIR --ros2``: read a solve's ``trajectory.json`` (checked against
    ``trajectory.csv``) and add ``ros2/`` to the folder, atomically; nothing else in it changes
    but the manifest, which lists the new files.

    Args:
        force: overwrite a file under ``ros2/`` that paintopt did not write.
        joint_prefix: put before every joint name (the driver's ``tf_prefix``, e.g. ``"ur_"``).

    Returns:
        the folder and what was written.

    Raises:
        PaintoptError: no such folder, not a paintopt output, no or a corrupt trajectory.json, a
            trajectory.csv that disagrees with it; OutputDirError for a folder paintopt may not write.
    """
    from paintopt.export.folder import MARKER, OutputDir, read_manifest
    from paintopt.export.trajectory_io import load_trajectory_json, trajectory_from_dict

    folder = Path(out_dir).expanduser()
    if not folder.exists():
        raise PaintoptError(f"{folder}: no such folder (give the output folder of `paintopt solve`)")
    if not folder.is_dir():
        raise PaintoptError(f"{folder}: is not a folder (give the output folder of `paintopt solve`)")
    if read_manifest(folder) is None:
        raise PaintoptError(f"{folder}: not a paintopt output folder (no {MARKER})")
    with OutputDir(folder, merge=True, force=force, command="export --ros2") as target:
        src = target.path / "trajectory.json"
        if not src.exists():
            raise PaintoptError(f"{src}: missing; this folder holds no solved trajectory")
        data = load_trajectory_json(src)
        tr, names = trajectory_from_dict(data, src)
        _check_csv_agrees(target.path, tr)
        names = [joint_prefix + x for x in names]
        command = _valve_command(data.get("spray_command"), src, len(tr.t))
        with target.write() as tmp:
            written = write_ros2(tmp, tr, names, spray_command=command)
    return target.path, dataclasses.replace(written, files={k: target.path / k for k in written.files})


def _valve_command(raw: Any, path: Path, n: int) -> np.ndarray | None:
    """trajectory.json's ``spray_command`` (written when trigger delays lead the valve), or None."""
    if raw is None:
        return None
    if not isinstance(raw, list) or len(raw) != n or not all(isinstance(v, (bool, int)) for v in raw):
        raise PaintoptError(f"{path}: spray_command must list one 0/1 per sample ({n})")
    return np.asarray(raw, dtype=bool)

"""trajectory.csv and trajectory.json: writers and readers.

``trajectory.csv``: header ``t,q1..qn,qd1..qdn,spray[,spray_command][,flow]``; [s], [rad], [rad/s],
spray 0/1 (the gun valve state wanted: paint on), spray_command 0/1 (the valve output, led by the
gun's trigger delays; written when ``spray.trigger_on_s`` or ``trigger_off_s`` is not 0), flow
(fraction of full flow; with ``spray.flow: track_speed``).
``trajectory.json``: ``{"format": "paintopt.trajectory", "version": 1, "dt", "joint_names", "t",
"q", "qd", "qdd", "spray", "waypoint_time", "units"}`` (+ ``spray_command``, ``flow`` as in the
CSV); NaN waypoint times (waypoints left out) are written as null.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from paintopt.exceptions import PaintoptError
from paintopt.problem import SpraySettings
from paintopt.types import Trajectory

FORMAT = "paintopt.trajectory"
VERSION = 1


def _names(n: int, joint_names) -> list[str]:
    names = list(joint_names) if joint_names is not None else [f"q{i + 1}" for i in range(n)]
    if len(names) != n:
        raise PaintoptError(f"{len(names)} joint names for {n} joints")
    return names


def valve_command(trajectory: Trajectory, spray: SpraySettings | None) -> np.ndarray | None:
    """The valve output led by the trigger delays, None when there are none (or no settings)."""
    if spray is None or not (spray.trigger_on_s or spray.trigger_off_s):
        return None
    from paintopt.paint.trigger import spray_command

    return spray_command(trajectory.spray, trajectory.dt, trigger_on_s=spray.trigger_on_s,
                         trigger_off_s=spray.trigger_off_s)


def write_trajectory_csv(path: Path | str, trajectory: Trajectory, *, spray: SpraySettings | None = None,
                         command: np.ndarray | None = None) -> Path:
    """Write ``t,q1..qn,qd1..qdn,spray`` (one row per sample), plus ``spray_command`` (the valve
    output) when ``spray`` has trigger delays and ``flow`` (fraction of full flow) when the
    trajectory has one.

    Args:
        command: the valve output, when the caller has it (:func:`valve_command`); else derived here.
    """
    path = Path(path)
    tr = trajectory
    n = tr.q.shape[1]
    header = ["t"] + [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)] + ["spray"]
    cols = [tr.t, tr.q, tr.qd, np.asarray(tr.spray, dtype=int)]
    fmt = ["%.6f"] + ["%.9f"] * (2 * n) + ["%d"]
    command = valve_command(tr, spray) if command is None else command
    if command is not None:
        header.append("spray_command")
        cols.append(command.astype(int))
        fmt.append("%d")
    if tr.flow is not None:
        header.append("flow")
        cols.append(tr.flow_fraction)
        fmt.append("%.5f")
    data = np.column_stack(cols)
    with path.open("w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, data, fmt=fmt, delimiter=",")
    return path


def read_trajectory_csv(path: Path | str) -> Trajectory:
    """Read a trajectory.csv back. ``qdd`` is not stored: it is the central difference of qd."""
    path = Path(path)
    try:
        with path.open(encoding="utf-8") as fh:
            header = next(csv.reader(fh))
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, StopIteration, ValueError) as exc:
        raise PaintoptError(f"{path}: cannot read trajectory CSV: {exc}") from None
    has_flow = bool(header) and header[-1] == "flow"
    cols = header[:-1] if has_flow else header
    # the valve output is derived from spray and the trigger delays: read past it
    cols = cols[:-1] if cols and cols[-1] == "spray_command" else cols
    n = (len(cols) - 2) // 2
    if not cols or cols[0] != "t" or cols[-1] != "spray" or len(cols) != 2 * n + 2 or data.shape[1] != len(header):
        raise PaintoptError(f"{path}: header must be t,q1..qn,qd1..qdn,spray[,spray_command][,flow], "
                            f"got {','.join(header)}")
    t, q, qd = data[:, 0], data[:, 1 : 1 + n], data[:, 1 + n : 1 + 2 * n]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    qdd = np.gradient(qd, t, axis=0) if len(t) > 2 else np.zeros_like(qd)
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=data[:, 1 + 2 * n] > 0.5, dt=dt, waypoint_time=np.zeros(0),
                      flow=data[:, -1].copy() if has_flow else None)


def trajectory_to_dict(
    trajectory: Trajectory, joint_names=None, *, spray: SpraySettings | None = None,
    command: np.ndarray | None = None,
) -> dict[str, Any]:
    tr = trajectory
    command = valve_command(tr, spray) if command is None else command
    wt = [None if not math.isfinite(x) else float(x) for x in np.asarray(tr.waypoint_time, dtype=float)]
    return {
        "format": FORMAT,
        "version": VERSION,
        "dt": float(tr.dt),
        "joint_names": _names(tr.q.shape[1], joint_names),
        "units": {"t": "s", "q": "rad", "qd": "rad/s", "qdd": "rad/s^2", "waypoint_time": "s"},
        "t": np.round(tr.t, 9).tolist(),
        "q": tr.q.tolist(),
        "qd": tr.qd.tolist(),
        "qdd": tr.qdd.tolist(),
        "spray": [bool(s) for s in tr.spray],
        **({"spray_command": [bool(s) for s in command]} if command is not None else {}),
        "waypoint_time": wt,
        **({"flow": tr.flow_fraction.tolist()} if tr.flow is not None else {}),
    }


def write_trajectory_json(path: Path | str, trajectory: Trajectory, joint_names=None, *,
                          spray: SpraySettings | None = None, command: np.ndarray | None = None) -> Path:
    """Write trajectory.json (full precision, JSON floats round-trip exactly); ``spray_command``
    and ``command`` as in :func:`write_trajectory_csv`."""
    path = Path(path)
    data = trajectory_to_dict(trajectory, joint_names, spray=spray, command=command)
    path.write_text(json.dumps(data) + "\n", encoding="utf-8")
    return path


def read_trajectory_json(path: Path | str) -> tuple[Trajectory, list[str]]:
    """Read trajectory.json: ``(trajectory, joint_names)`` (``trajectory.spline`` is None)."""
    path = Path(path)
    return trajectory_from_dict(load_trajectory_json(path), path)


def load_trajectory_json(path: Path | str) -> dict[str, Any]:
    """The parsed trajectory.json, its format and version checked (see :func:`trajectory_from_dict`)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PaintoptError(f"{path}: cannot read trajectory JSON: {exc}") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise PaintoptError(f"{path}: not a {FORMAT} file")
    if d.get("version") != VERSION:
        raise PaintoptError(f"{path}: version {d.get('version')!r} not supported (expected {VERSION})")
    return d


def trajectory_from_dict(d: dict[str, Any], path: Path | str = "<trajectory>") -> tuple[Trajectory, list[str]]:
    """``(trajectory, joint_names)`` of a parsed trajectory.json (``path`` names it in errors)."""
    try:
        t = np.asarray(d["t"], dtype=float)
        q = np.asarray(d["q"], dtype=float).reshape(len(t), -1)
        qd = np.asarray(d["qd"], dtype=float).reshape(q.shape)
        qdd = np.asarray(d["qdd"], dtype=float).reshape(q.shape)
        spray = np.asarray(d["spray"], dtype=bool).reshape(len(t))
        wt = np.array([np.nan if x is None else x for x in d["waypoint_time"]], dtype=float)
        flow = np.asarray(d["flow"], dtype=float).reshape(len(t)) if d.get("flow") is not None else None
        dt = float(d["dt"])
        names = [str(n) for n in d["joint_names"]]
    except (KeyError, ValueError, TypeError) as exc:
        raise PaintoptError(f"{path}: malformed trajectory JSON: {exc!r}") from None
    if len(names) != q.shape[1]:
        raise PaintoptError(f"{path}: {len(names)} joint names for {q.shape[1]} joints")
    if flow is not None and not np.all((flow >= 0) & (flow <= 1)):
        raise PaintoptError(f"{path}: flow: fractions must lie in [0, 1]")
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, spray=spray, dt=dt, waypoint_time=wt, flow=flow), names

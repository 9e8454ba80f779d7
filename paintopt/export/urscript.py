"""program.script: a URScript program that a UR5 (CB3 / e-Series) controller runs.

Joint convention: the URDF (robots/ur5) is built from the UR DH parameters, its joint angles are
the controller's joint angles (same zero, same sign, same order: base, shoulder, elbow,
wrist 1-3), and its ``base`` frame is the controller's base frame. So ``q`` is written as is;
poses for ``movel`` are TCP poses relative to ``base`` with the controller's TCP set to the
flange (``tool0``) -> ``tcp`` offset of the URDF.

Modes (``outputs.urscript``):

* ``servoj`` (default): ``movej`` to the first sample, then one
  ``servoj(q, 0, 0, dt, 0.1, 300)`` per sample at the trajectory's dt (0.008 s = 125 Hz), which
  replays the timed trajectory exactly; the spray valve is switched with
  ``set_standard_digital_out(N, True/False)`` just before the first sample of each on/off
  stretch of the valve command (``paintopt.paint.trigger.spray_command``: the spray flags led by
  ``spray.trigger_on_s`` / ``trigger_off_s``, rounded to the nearest sample); with a flow that
  tracks the speed (``spray.flow: track_speed``) the flow is set with
  ``set_standard_analog_out(spray.analog_output, f)`` (0..1 = none..full flow) whenever it
  changes by more than 1 % of full flow.
* ``movel``: ``movej`` to the first waypoint, then one ``movel`` per waypoint at the interval's
  mean TCP speed from the timed trajectory (the paint speed on strokes), blending where the spray
  does not switch. The controller then does its own timing; use it for teach-pendant review. The
  valve output switches at the waypoints: the trigger delays are not compensated in this mode.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from paintopt.exceptions import PaintoptError
from paintopt.paint.trigger import flow_level, spray_command
from paintopt.problem import SpraySettings
from paintopt.types import ToolPath, Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot

log = logging.getLogger(__name__)

SERVOJ_LOOKAHEAD = 0.1  # [s] URScript lookahead_time, range 0.03-0.2
SERVOJ_GAIN = 300  # URScript gain, range 100-2000
MOVEJ_A = 1.0  # [rad/s^2] to the start
MOVEJ_V = 0.5  # [rad/s]
MOVEL_A = 1.0  # [m/s^2]
MOVEL_BLEND = 0.005  # [m]


def _vec(q: np.ndarray) -> str:
    # tolist: Python floats (iterating the array makes a numpy scalar per element, ~3x slower)
    return "[" + ", ".join(f"{round(x, 6) + 0.0:.6f}" for x in np.asarray(q, dtype=float).tolist()) + "]"


def _pose(T: np.ndarray) -> str:
    rv = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return "p[" + ", ".join(f"{round(float(x), 6) + 0.0:.6f}" for x in (*T[:3, 3], *rv)) + "]"


def _header(name: str, robot: Robot | None, spray: SpraySettings, trajectory: Trajectory, mode: str) -> list[str]:
    tcp_off = robot.fk_base(trajectory.q[0], "tool0") if robot is not None else None
    lines = [
        f"def {name}():",
        f"  # paintopt {mode} program: {trajectory.duration:.3f} s, "
        f"{len(trajectory.t)} samples at dt {trajectory.dt:g} s",
        "  # joint angles [rad] in the UR controller's convention (the URDF is built from the UR DH",
        "  # parameters: same zero, sign and order); poses relative to the controller's base frame",
        f"  # spray gun valve on standard digital output {spray.digital_output}",
    ]
    if trajectory.flow is not None:
        lines.append(f"  # gun flow on standard analog output {spray.analog_output} (0..1 = none..full flow)")
    if tcp_off is not None and robot is not None:
        flange_tcp = np.linalg.inv(tcp_off) @ robot.fk_base(trajectory.q[0])
        lines.append(f"  set_tcp({_pose(flange_tcp)})")
    lines.append(f"  set_standard_digital_out({spray.digital_output}, False)")
    return lines


def _set_flow(lines: list[str], spray: SpraySettings, flow: float, current: float) -> float:
    """Append a ``set_standard_analog_out`` when ``flow`` differs from ``current`` by more than 1 %
    of full flow; returns the flow now set."""
    if abs(flow - current) <= 0.01:
        return current
    current = round(flow, 3)
    lines.append(f"  set_standard_analog_out({spray.analog_output}, {current:.3f})")
    return current


def urscript_servoj(
    trajectory: Trajectory, spray: SpraySettings, *, robot: Robot | None = None, name: str = "paintopt_program",
    command: np.ndarray | None = None,
) -> str:
    """URScript text replaying every sample with servoj at the trajectory's dt (``command``: the
    valve output when the caller has it; else derived from the spray and the trigger delays)."""
    tr = trajectory
    if len(tr.t) == 0:
        raise PaintoptError("cannot write URScript for an empty trajectory")
    n = spray.digital_output
    lines = _header(name, robot, spray, tr, "servoj")
    if spray.trigger_on_s or spray.trigger_off_s:
        lines.append(f"  # valve output switched {spray.trigger_on_s:g} s before the paint is wanted on and "
                     f"{spray.trigger_off_s:g} s before it is wanted off (spray.trigger_on_s / trigger_off_s)")
    lines.append(f"  movej({_vec(tr.q[0])}, a={MOVEJ_A}, v={MOVEJ_V})")
    on = False
    # the output leads the valve state wanted (tr.spray) by the gun's trigger delays
    if command is None:
        command = spray_command(tr.spray, tr.dt, trigger_on_s=spray.trigger_on_s, trigger_off_s=spray.trigger_off_s)
    flow = flow_level(tr.spray, tr.flow_fraction) if tr.flow is not None else None
    f_set = -1.0
    for k in range(len(tr.t)):
        s = bool(command[k])
        if flow is not None and s:
            f_set = _set_flow(lines, spray, float(flow[k]), f_set)
        if s != on:
            lines.append(f"  set_standard_digital_out({n}, {'True' if s else 'False'})")
            on = s
        lines.append(f"  servoj({_vec(tr.q[k])}, 0, 0, {tr.dt:g}, {SERVOJ_LOOKAHEAD}, {SERVOJ_GAIN})")
    if on:
        lines.append(f"  set_standard_digital_out({n}, False)")
    lines += ["  stopj(2.0)", "end", ""]
    return "\n".join(lines)


def urscript_movel(
    trajectory: Trajectory, tool_path: ToolPath, robot, spray: SpraySettings, *, name: str = "paintopt_program"
) -> str:
    """URScript text with one movel per waypoint (speeds from the timed trajectory)."""
    tr = trajectory
    wt = np.asarray(tr.waypoint_time, dtype=float)
    idx = np.flatnonzero(np.isfinite(wt))
    if len(idx) < 2 or tr.spline is None and len(tr.t) == 0:
        raise PaintoptError("movel URScript needs a trajectory with waypoint times")
    q_wp = np.array([tr.q[min(int(round(t / tr.dt)), len(tr.q) - 1)] for t in wt[idx]])
    if tr.spline is not None:
        q_wp = np.asarray(tr.spline(wt[idx])[0])
    poses = np.array([robot.fk_base(q) for q in q_wp])
    n = spray.digital_output
    sp = np.asarray(tool_path.spray, dtype=bool)
    lines = _header(name, robot, spray, tr, "movel")
    if spray.trigger_on_s or spray.trigger_off_s:
        # no time base to lead on: the controller times the movel segments itself
        log.warning("outputs.urscript movel: the valve output switches at the waypoints; the trigger delays "
                    "(spray.trigger_on_s / trigger_off_s) are compensated in servoj mode only")
        lines.append("  # valve output switched at the waypoints: spray trigger delays not compensated (movel mode)")
    lines.append(f"  movej({_vec(q_wp[0])}, a={MOVEJ_A}, v={MOVEJ_V})")
    on = False
    f_set = -1.0
    for j in range(1, len(idx)):
        a, b = idx[j - 1], idx[j]
        s = bool(sp[a + 1 : b + 1].any())
        if s != on:
            lines.append(f"  set_standard_digital_out({n}, {'True' if s else 'False'})")
            on = s
        chord = float(np.linalg.norm(poses[j, :3, 3] - poses[j - 1, :3, 3]))
        v = spray.paint_speed if s else max(chord / max(wt[b] - wt[a], 1e-6), 0.01)
        if s and tr.flow is not None:
            # a slowed stroke: its own speed, the flow turned down with it
            v = min(spray.paint_speed, max(chord / max(wt[b] - wt[a], 1e-6), 1e-3))
            ks = (tr.t >= wt[a]) & (tr.t < wt[b])
            f = float(np.mean(tr.flow_fraction[ks])) if ks.any() else 1.0
            f_set = _set_flow(lines, spray, f, f_set)
        nxt = bool(sp[b + 1 : idx[j + 1] + 1].any()) if j + 1 < len(idx) else s
        r = MOVEL_BLEND if (nxt == s and j + 1 < len(idx)) else 0.0
        r = min(r, 0.4 * chord)
        lines.append(f"  movel({_pose(poses[j])}, a={MOVEL_A}, v={v:.4f}, r={r:.4f})")
    if on:
        lines.append(f"  set_standard_digital_out({n}, False)")
    lines += ["  stopl(1.0)", "end", ""]
    return "\n".join(lines)


def write_urscript(
    path: Path | str,
    trajectory: Trajectory,
    spray: SpraySettings,
    *,
    robot=None,
    tool_path: ToolPath | None = None,
    mode: str = "servoj",
    command: np.ndarray | None = None,
) -> Path:
    """Write program.script in ``mode`` ``servoj`` or ``movel`` (movel needs robot and tool_path);
    ``command`` as in :func:`urscript_servoj`."""
    path = Path(path)
    if mode == "servoj":
        text = urscript_servoj(trajectory, spray, robot=robot, command=command)
    elif mode == "movel":
        if robot is None or tool_path is None:
            raise PaintoptError("outputs.urscript: movel needs the robot and the tool path")
        text = urscript_movel(trajectory, tool_path, robot, spray)
    else:
        raise PaintoptError(f"outputs.urscript: must be servoj or movel, got {mode!r}")
    path.write_text(text, encoding="utf-8")
    return path

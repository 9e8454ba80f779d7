"""Plots of a timed trajectory (matplotlib Agg): target vs achieved TCP path, joints, TCP speed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from paintopt.types import ToolPath, Trajectory
from paintopt.viz import PNG_SAVE

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.robot.model import Robot


def _figure(nrows: int, ncols: int, size: tuple[float, float]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(nrows, ncols, figsize=size, squeeze=False)


#: samples drawn per series at most: more than a plot's pixels across, far fewer than 125 Hz gives
MAX_DRAWN = 2500


def _decimated(tr: Trajectory) -> Trajectory:
    """Every k-th sample (and the last) so that at most :data:`MAX_DRAWN` are drawn; ``dt`` is the new step."""
    k = int(np.ceil(len(tr.t) / MAX_DRAWN))
    if k <= 1:
        return tr
    idx = np.unique(np.concatenate([np.arange(0, len(tr.t), k), [len(tr.t) - 1]]))
    return replace(tr, t=tr.t[idx], q=tr.q[idx], qd=tr.qd[idx], qdd=tr.qdd[idx], spray=np.asarray(tr.spray)[idx],
                   dt=float(tr.dt * k), flow=None if tr.flow is None else np.asarray(tr.flow)[idx])


def plot_trajectory(
    trajectory: Trajectory,
    robot: Robot,
    tool_path: ToolPath,
    out_dir: Path | str,
    *,
    paint_speed: float | None = None,
    speed_tolerance: float = 0.05,
    velocity_limit: np.ndarray | None = None,
    reference: str = "surface",
    prefix: str = "trajectory",
) -> list[Path]:
    """Write three PNGs into ``out_dir`` and return their paths.

    ``<prefix>_tcp_path.png``: target waypoints vs the achieved TCP path (top view and side view),
    spray on in red. ``<prefix>_joints.png``: joint angles [deg] and velocities [deg/s] against
    the (scaled) velocity limit. ``<prefix>_tcp_speed.png``: speed [m/s] by FK finite
    differences of the spray spot (``tool_path.standoff`` ahead along the spray axis) and of the
    TCP, with the paint-speed band (held at the spot for ``reference="surface"``, else the TCP).

    Args:
        paint_speed: [m/s] (None: no band drawn);  speed_tolerance: relative band half-width.
        velocity_limit: (n,) [rad/s] to draw (default the robot's).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tr = _decimated(trajectory)
    poses = robot.fk_batch(tr.q)
    tcp = poses[:, :3, 3]
    spot = tcp + float(tool_path.standoff) * poses[:, :3, 2]
    target = tool_path.positions
    spray = np.asarray(tr.spray, dtype=bool)
    paths = []

    plt, fig, ax = _figure(1, 2, (12, 5))
    for a, (i, j, name) in zip(ax[0], ((0, 1, "top view (x-y)"), (0, 2, "side view (x-z)")), strict=True):
        a.plot(target[:, i], target[:, j], "o", ms=3, mfc="none", color="0.4", label="target waypoints")
        a.plot(tcp[:, i], tcp[:, j], "-", lw=0.8, color="tab:blue", label="achieved (spray off)")
        on = np.where(spray, tcp[:, j], np.nan)
        a.plot(tcp[:, i], on, "-", lw=1.6, color="tab:red", label="achieved (spray on)")
        a.set_xlabel("xyz"[i] + " [m]")
        a.set_ylabel("xyz"[j] + " [m]")
        a.set_title(name)
        a.set_aspect("equal", adjustable="datalim")
        a.grid(alpha=0.3)
    ax[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(f"TCP path: {tr.duration:.2f} s")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.1, top=0.88, wspace=0.2)
    p = out_dir / f"{prefix}_tcp_path.png"
    fig.savefig(p, dpi=110, **PNG_SAVE)
    plt.close(fig)
    paths.append(p)

    vlim = np.asarray(robot.velocity_limit if velocity_limit is None else velocity_limit, dtype=float)
    plt, fig, ax = _figure(2, 1, (11, 7))
    joint_names = robot.joint_names
    for j in range(tr.q.shape[1]):
        ax[0, 0].plot(tr.t, np.degrees(tr.q[:, j]), lw=1, label=joint_names[j])
        ax[1, 0].plot(tr.t, np.degrees(tr.qd[:, j]), lw=1)
    ax[1, 0].axhline(np.degrees(vlim.min()), color="k", ls="--", lw=0.8, label="velocity limit")
    ax[1, 0].axhline(-np.degrees(vlim.min()), color="k", ls="--", lw=0.8)
    ax[0, 0].set_ylabel("joint angle [deg]")
    ax[1, 0].set_ylabel("joint velocity [deg/s]")
    ax[1, 0].set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7, ncol=3)
    ax[1, 0].legend(fontsize=7)
    for a in ax[:, 0]:
        a.grid(alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.97, hspace=0.15)
    p = out_dir / f"{prefix}_joints.png"
    fig.savefig(p, dpi=110, **PNG_SAVE)
    plt.close(fig)
    paths.append(p)

    plt, fig, ax = _figure(1, 1, (11, 4))
    a = ax[0, 0]
    if len(tr.t) > 1:
        tm = 0.5 * (tr.t[1:] + tr.t[:-1])
        h = np.maximum(np.diff(tr.t), 1e-12)
        v_tcp = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / h
        v_spot = np.linalg.norm(np.diff(spot, axis=0), axis=1) / h
        main, other = (v_spot, v_tcp) if reference == "surface" else (v_tcp, v_spot)
        names = ("spray spot", "TCP") if reference == "surface" else ("TCP", "spray spot")
        a.plot(tm, other, lw=0.7, color="0.6", label=f"{names[1]} speed")
        a.plot(tm, main, lw=1.1, color="tab:blue", label=f"{names[0]} speed (FK finite differences)")
        top = max(main.max(), other.max()) * 1.05
        a.fill_between(tm, 0, top, where=spray[1:] & spray[:-1], color="tab:red", alpha=0.12, label="spray on")
    if paint_speed is not None:
        a.axhspan(paint_speed * (1 - speed_tolerance), paint_speed * (1 + speed_tolerance), color="tab:green",
                  alpha=0.25, label=f"paint speed +-{100 * speed_tolerance:g} %")
    a.set_xlabel("t [s]")
    a.set_ylabel("speed [m/s]")
    a.grid(alpha=0.3)
    a.legend(fontsize=8, loc="upper right")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.95)
    p = out_dir / f"{prefix}_tcp_speed.png"
    fig.savefig(p, dpi=110, **PNG_SAVE)
    plt.close(fig)
    paths.append(p)
    return paths

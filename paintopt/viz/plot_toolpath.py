"""Plot a ToolPath over its cloud: top view in the raster plane and a 3D view (matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from paintopt.types import Cloud, ToolPath
from paintopt.viz import PNG_SAVE


def _segments(pos: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(K, 2, D) segments i-1 -> i for which mask[i] holds."""
    idx = np.flatnonzero(mask[1:]) + 1
    return np.stack([pos[idx - 1], pos[idx]], axis=1)


def plot_toolpath(
    tp: ToolPath, cloud: Cloud | None, path: Path | str, *, max_cloud_points: int = 6000, title: str = ""
) -> Path:
    """Write a PNG: spray-on motions in red (lead-in/out orange), spray-off in dashed blue.

    Left: top view in the raster plane (``tp.info`` frame; world XY if absent), surface trace of
    the strokes over the cloud. Right: 3D view of the TCP path over the cloud.

    Args:
        tp: the path. cloud: the scanned cloud (None: path only). path: PNG file.
        max_cloud_points: the cloud is subsampled (evenly, deterministic) to at most this many.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    info = tp.info
    n = np.asarray(info.raster_normal if info else (0.0, 0.0, 1.0), float)
    e_u = np.asarray(info.raster_e_u if info else (1.0, 0.0, 0.0), float)
    e_v = np.cross(n, e_u)
    origin = np.asarray(info.raster_origin if info else (0.0, 0.0, 0.0), float)

    def plane(p: np.ndarray) -> np.ndarray:
        d = p - origin
        return np.stack([d @ e_u, d @ e_v], axis=-1)

    pos = tp.positions
    sp = tp.surface_point
    lead = tp.lead if tp.lead is not None else np.zeros(len(tp), bool)
    on = tp.spray.astype(bool)
    on_part = on & ~lead & ~np.roll(lead, 1)
    on_lead = on & ~on_part
    off = ~on

    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    if cloud is not None and len(cloud):
        step = max(1, len(cloud) // max_cloud_points)
        c = cloud.points[::step]
        cp = plane(c)
        ax.scatter(cp[:, 0], cp[:, 1], s=0.3, c="0.7", rasterized=True)
        ax3.scatter(c[:, 0], c[:, 1], c[:, 2], s=0.2, c="0.6", alpha=0.4, rasterized=True)
    # top view: surface trace for strokes, TCP projection for spray-off moves
    trace = np.where(np.isfinite(sp).all(axis=1)[:, None], sp, pos)
    tr2 = plane(trace)
    for mask, colour, style, label in (
        (on_part, "tab:red", "-", "spray on"),
        (on_lead, "tab:orange", "-", "lead-in/out"),
        (off, "tab:blue", "--", "spray off"),
    ):
        if mask[1:].any():
            # the stub asks for a Sequence; matplotlib documents an (N, 2, 2) array as well
            segments = _segments(tr2, mask)
            ax.add_collection(LineCollection(segments, colors=colour, linestyles=style, lw=1.2, label=label))  # type: ignore[arg-type]
            ax3.add_collection3d(Line3DCollection(_segments(pos, mask), colors=colour, linestyles=style, lw=1.0))
    first = tp.spray.astype(int)
    starts = np.flatnonzero((tp.stroke >= 0) & (first == 0))
    ax.plot(tr2[starts, 0], tr2[starts, 1], "k>", ms=4, label="stroke start")
    ax.set_aspect("equal")
    ax.autoscale()
    ax.set_xlabel("u [m] (raster plane)")
    ax.set_ylabel("v [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"{len(np.unique(tp.stroke[tp.stroke >= 0]))} strokes, {len(tp)} waypoints")
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    if cloud is not None and len(cloud):
        lo, hi = np.minimum(lo, cloud.points.min(axis=0)), np.maximum(hi, cloud.points.max(axis=0))
    mid, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-3)
    ax3.set_xlim(mid[0] - half, mid[0] + half)
    ax3.set_ylim(mid[1] - half, mid[1] + half)
    ax3.set_zlim(mid[2] - half, mid[2] + half)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("TCP path (world)")
    # fixed margins: tight_layout draws the whole figure once more to measure it
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.09, top=0.93, wspace=0.12)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, **PNG_SAVE)
    plt.close(fig)
    return path

"""``place.png``: top view of the table, the part at the advised pose coloured reached / unreached,
the robot's base and its reach circle (``paintopt place``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.place.search import PlaceResult
    from paintopt.problem import Table


def plot_place(result: PlaceResult, table: Table, path: Path | str, *, title: str = "") -> Path:
    """Draw the best pose of ``result`` (and the problem's own pose as an outline) into ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    best, cur = result.best[0], result.current
    s = result.surface
    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=110)
    if table.enabled:
        a = math.radians(table.yaw)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        hx, hy = np.asarray(table.size) / 2
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) @ rot.T + np.asarray(table.center)
        ax.add_patch(Polygon(corners, closed=True, fc="#e8e1d3", ec="#8a7f6a", lw=1.2, label="table"))
    base = result.model.base[:2, 3] if result.mode == "part" else np.array([best.x, best.y])
    ax.add_patch(Circle(tuple(base), 0.075, fc="#3b6ea5", ec="k", lw=0.8, label="robot base"))
    ax.add_patch(Circle(tuple(base), result.reach_radius, fill=False, ls="--", ec="#3b6ea5", lw=1.0,
                        label=f"tool-down reach at the table top: {result.reach_radius:.2f} m"))
    if result.mode == "part":
        ax.add_patch(Polygon(s.footprint(cur.x, cur.y, cur.yaw), closed=True, fill=False, ec="0.4", ls=":",
                             lw=1.2, label=f"problem's pose: {100 * cur.reached_share:.0f} % reached"))
        pts, _ = s.placed(best.x, best.y, best.yaw)
    else:
        ax.add_patch(Circle(tuple(result.model.base[:2, 3]), 0.075, fill=False, ec="0.4", ls=":",
                            label=f"problem's base: {100 * cur.reached_share:.0f} % reached"))
        pts, _ = s.placed(s.x0, s.y0, s.yaw0)
    sel = best.idx if best.idx is not None else np.arange(len(s.points))
    raster = s.raster[sel]
    p = pts[sel]
    ok = best.reached
    ax.scatter(p[~raster, 0], p[~raster, 1], s=5, c="0.75", label="not on the raster (steep / facing away)")
    ax.scatter(p[raster & ~ok, 0], p[raster & ~ok, 1], s=7, c="#d62728", label="unreached")
    ax.scatter(p[raster & ok, 0], p[raster & ok, 1], s=7, c="#2ca02c", label="reached with margin")
    what = "part" if result.mode == "part" else "base"
    ax.set_title(f"{title}: best {what} pose ({best.x:.3f}, {best.y:.3f}) m, yaw {best.yaw:.1f} deg: "
                 f"{100 * best.reached_share:.1f} % reached", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("world x [m]")
    ax.set_ylabel("world y [m]")
    ax.autoscale_view()
    lo = np.minimum(p[:, :2].min(axis=0), base - 0.1)
    hi = np.maximum(p[:, :2].max(axis=0), base + 0.1)
    if table.enabled:
        lo, hi = np.minimum(lo, corners.min(axis=0)), np.maximum(hi, corners.max(axis=0))
    lo, hi = lo - 0.1, hi + 0.1
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out

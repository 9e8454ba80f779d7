"""Plot the sampled TCP workspace with the table and part boxes: top and side view (Agg)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from paintopt.problem import Table
    from paintopt.robot.workspace import ReachCheck, Workspace


def _table_outline(table: "Table") -> np.ndarray:
    """(5, 2) closed outline of the table top in world x, y [m]."""
    hx, hy = table.size[0] / 2, table.size[1] / 2
    c, s = math.cos(math.radians(table.yaw)), math.sin(math.radians(table.yaw))
    loc = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
    return loc @ np.array([[c, s], [-s, c]]) + np.asarray(table.center)


def _box_edges(corners: np.ndarray) -> list[tuple[int, int]]:
    # corners are ordered by (i, j, k) bits as in paintopt.robot.workspace._box_corners
    return [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def plot_workspace(
    ws: "Workspace",
    path: Path | str,
    *,
    table: "Table | None" = None,
    part_corners: np.ndarray | None = None,
    check: "ReachCheck | None" = None,
    title: str = "",
    max_points: int = 15000,
) -> Path:
    """Write a PNG: top view (x-y) and side view (x-z) of the free and tool-down reach sets.

    Args:
        ws: sampled workspace. path: PNG file. table: drawn as its top outline / side slab.
        part_corners: (8, 3) part box corners [m]. check: test points, green reached, red not.
        max_points: each set is subsampled (evenly, deterministic) to at most this many.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def thin(p: np.ndarray) -> np.ndarray:
        return p[:: max(1, int(math.ceil(len(p) / max_points)))]

    free, down = thin(ws.free_points), thin(ws.down_points)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    for ax, (i, j), name in zip(axes, ((0, 1), (0, 2)), ("top view", "side view"), strict=True):
        ax.scatter(free[:, i], free[:, j], s=1, c="0.75", alpha=0.4, lw=0, label=f"free ({len(ws.free_points)})")
        ax.scatter(
            down[:, i], down[:, j], s=2, c="tab:blue", alpha=0.5, lw=0,
            label=f"tool down within {ws.down_tol_deg:g} deg ({len(ws.down_points)})",
        )
        if table is not None and table.enabled:
            out = _table_outline(table)
            if j == 1:
                ax.plot(out[:, 0], out[:, 1], color="saddlebrown", lw=1.5, label="table")
            else:
                x0, x1 = out[:, 0].min(), out[:, 0].max()
                ax.fill_between([x0, x1], 0.0, table.height, color="saddlebrown", alpha=0.3, label="table")
        if part_corners is not None:
            for a, b in _box_edges(part_corners):
                ax.plot(part_corners[[a, b], i], part_corners[[a, b], j], color="darkorange", lw=1.5)
            ax.plot([], [], color="darkorange", label="part box")
        if check is not None:
            ok = check.reachable
            ax.scatter(
                check.points[ok, i], check.points[ok, j], s=25, c="green", marker="o", label="reached (tool down)"
            )
            ax.scatter(check.points[~ok, i], check.points[~ok, j], s=40, c="red", marker="x", label="not reached")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]" if j == 1 else "z [m]")
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        ax.set_title(name)
    leg = axes[0].legend(loc="upper left", fontsize=7)
    for h in leg.legend_handles:
        if hasattr(h, "set_sizes"):
            h.set_sizes([20.0])
    fig.suptitle(f"TCP workspace {title} (joint limits only, no collision check)".replace("  ", " "))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""A sweep's trade-offs: cycle time against film uniformity, coverage, paint used and clearance,
one point per task, the Pareto front ringed (matplotlib, Agg canvas)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

_PANELS = (("cov", "film cov [%]", 100.0), ("coverage", "coverage [%]", 100.0),
           ("paint_used_ml", "paint used [ml]", 1.0), ("min_clearance_mm", "min clearance [mm]", 1.0))
_SOLVED = ("ok", "partial", "failed_validation")


def _value(row: Mapping[str, Any], key: str) -> float:
    v = row.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")


def plot_sweep(rows: Sequence[Mapping[str, Any]], sweep_keys: Sequence[str], path: Path | str) -> Path:
    """Write the trade-off PNG of a sweep's rows (``pareto`` marks the front; unsolved rows are
    listed in the title, not drawn).

    Args:
        rows: the batch table (``cycle_time_s``, ``cov``, ``coverage``, ``paint_used_ml``,
            ``min_clearance_mm``, ``status``, ``pareto`` and the swept keys).
        sweep_keys: the swept keys; the first one colours the points.
    """
    path = Path(path)
    solved = [r for r in rows if r.get("status") in _SOLVED]
    fig = Figure(figsize=(11, 8), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    x = np.array([_value(r, "cycle_time_s") for r in solved])
    colour_key = sweep_keys[0] if sweep_keys else None
    cval = np.array([_value(r, colour_key) for r in solved]) if colour_key else np.zeros(len(solved))
    numeric = bool(len(cval)) and bool(np.all(np.isfinite(cval)))
    front = np.array([bool(r.get("pareto")) for r in solved], bool)
    sc = None
    for ax, (key, label, scale) in zip(axes, _PANELS, strict=True):
        y = np.array([_value(r, key) for r in solved]) * scale
        sc = ax.scatter(x, y, c=cval if numeric else "tab:blue", cmap="viridis", s=28, zorder=2)
        if front.any():
            ax.scatter(x[front], y[front], s=110, facecolors="none", edgecolors="tab:red", linewidths=1.5,
                       label="Pareto front (cycle time, cov, coverage)", zorder=3)
            order = np.argsort(x[front])
            ax.plot(x[front][order], y[front][order], color="tab:red", lw=0.8, alpha=0.6, zorder=1)
        ax.set_xlabel("cycle time [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    axes[0].legend(loc="best", fontsize=8)
    if numeric and sc is not None and colour_key:
        fig.colorbar(sc, ax=list(axes), shrink=0.6, label=colour_key)
    failed = len(rows) - len(solved)
    fig.suptitle(f"sweep of {', '.join(sweep_keys)}: {len(solved)} solved" + (f", {failed} failed" if failed else ""))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path

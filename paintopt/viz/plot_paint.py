"""Film-thickness plots (matplotlib, Agg canvas; no global backend change)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from paintopt.paint.metrics import PaintResult
from paintopt.viz import PNG_SAVE

log = logging.getLogger(__name__)


def plot_thickness(
    result: PaintResult, path: Path | str, *, title: str | None = None, vmax: float | None = None
) -> Path:
    """Top view (world x-y) of the faceable points coloured by film thickness, plus a histogram.

    Args:
        result: the paint simulation.
        path: PNG file to write.
        title: figure title; default a summary of the figures.
        vmax: colour-scale top [um]; default 2 x target.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    vmax = 2.0 * result.target_thickness_um if vmax is None else vmax
    # every point the spray could face, so what the path left out shows (red rings, area labels)
    sel = result.faceable if result.faceable.any() else np.ones(len(result.points), dtype=bool)
    p, th = result.points[sel], result.thickness_um[sel]
    order = np.argsort(p[:, 2])  # draw the highest points last: a top view
    # fixed margins: a constrained layout measures the whole figure's text once more (~1/3 of the time)
    fig = Figure(figsize=(11, 4.8))
    FigureCanvasAgg(fig)
    ax, axh = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2.2, 1]})
    size = max(1.0, min(12.0, 40000.0 / max(len(p), 1)))
    sc = ax.scatter(p[order, 0], p[order, 1], c=th[order], s=size, cmap="viridis", vmin=0.0, vmax=vmax, linewidths=0)
    limit = result.coverage_threshold * result.target_thickness_um
    low = th < limit
    if low.any():
        ax.scatter(
            p[low, 0],
            p[low, 1],
            s=size * 2,
            facecolors="none",
            edgecolors="red",
            linewidths=0.4,
            label=f"< {limit:g} um",
        )
        ax.legend(loc="upper right", fontsize=8)
    for r in result.uncovered[:10]:
        ax.annotate(f"{r.area * 1e4:.1f} cm²", r.centroid[:2], fontsize=7, color="red")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.colorbar(sc, ax=ax, label="film thickness [um]")
    w = result.area[sel]
    # one filled outline: the same bars at a fraction of 60 patches' cost
    axh.hist(th, bins=60, weights=w / max(w.sum(), 1e-15) * 100.0, color="0.4", histtype="stepfilled")
    axh.axvline(result.target_thickness_um, color="green", label="target")
    axh.axvline(limit, color="red", linestyle="--", label="coverage threshold")
    axh.axvline(result.mean_thickness_um, color="blue", linestyle=":", label="mean")
    axh.set_xlabel("film thickness [um]")
    axh.set_ylabel("share of faceable area [%]")
    axh.legend(fontsize=8)
    fig.suptitle(
        title
        or (
            f"coverage {result.coverage * 100:.2f} %   mean {result.mean_thickness_um:.1f} um   "
            f"cov {result.cov * 100:.1f} %   overspray {result.overspray * 100:.0f} %"
        )
    )
    fig.subplots_adjust(left=0.075, right=0.985, bottom=0.11, top=0.9, wspace=0.15)
    fig.savefig(path, dpi=110, **PNG_SAVE)
    log.info("wrote %s", path)
    return path

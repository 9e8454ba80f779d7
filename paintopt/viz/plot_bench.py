"""Plots of the benchmark figures (matplotlib, Agg): scaling curves and the suite's stage times."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _sweep(ax, rows: list[dict[str, Any]], size_key: str, stages: tuple[str, ...], fits: dict[str, Any],
           xlabel: str) -> None:
    ok = sorted((r for r in rows if r.get("status") == "ok"), key=lambda r: r[size_key])
    if not ok:
        ax.text(0.5, 0.5, "no successful run", ha="center", va="center", transform=ax.transAxes)
        return
    n = np.array([r[size_key] for r in ok], float)
    for s in stages:
        med = np.array([r["times_s"].get(s, {}).get("median", np.nan) for r in ok], float)
        lo = np.array([r["times_s"].get(s, {}).get("min", np.nan) for r in ok], float)
        hi = np.array([r["times_s"].get(s, {}).get("max", np.nan) for r in ok], float)
        if not np.isfinite(med).any():
            continue
        f = fits.get(s, {})
        slope = f.get("judged_slope")
        label = s if slope is None else f"{s} (slope {slope:.2f}{', SUPER-LINEAR' if f.get('superlinear') else ''})"
        line, = ax.loglog(n, med, "o-", label=label, lw=2.2 if f.get("superlinear") else 1.2)
        ax.fill_between(n, lo, hi, color=line.get_color(), alpha=0.15)
    # slope-1 guide through the first point of the slowest curve
    t0 = max((r["times_s"].get(s, {}).get("median", 0) or 0) for r in ok[:1] for s in stages)
    if t0 > 0:
        ax.loglog(n, t0 * n / n[0], "k:", lw=0.8, label="slope 1")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("time [s]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def plot_scaling(scaling: dict[str, Any], path: Path | str, *, cloud_stages: Sequence[str],
                 waypoint_stages: Sequence[str]) -> Path:
    """Log-log time against size for the cloud sweep and the waypoint sweep, with the fitted
    slopes in the legend (super-linear stages drawn thicker), and peak memory of the cloud sweep.

    ``cloud_stages``, ``waypoint_stages``: the timed stages drawn for each sweep, in order."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2))
    _sweep(axes[0], scaling["cloud"]["rows"], "rays", tuple(cloud_stages), scaling.get("cloud_fits", {}), "lidar rays")
    axes[0].set_title("cloud size")
    _sweep(axes[1], scaling["waypoints"]["rows"], "waypoints", tuple(waypoint_stages),
           scaling.get("waypoint_fits", {}), "waypoints")
    axes[1].set_title(f"waypoints ({scaling.get('solver')})")
    ok = sorted((r for r in scaling["cloud"]["rows"] if r.get("status") == "ok"), key=lambda r: r["rays"])
    if ok:
        axes[2].semilogx([r["rays"] for r in ok], [r.get("peak_rss_mb", np.nan) for r in ok], "o-", label="cloud sweep")
    wp = sorted((r for r in scaling["waypoints"]["rows"] if r.get("status") == "ok"), key=lambda r: r["waypoints"])
    axes[2].axhline(1536, color="r", ls="--", lw=0.8, label="1.5 GB target")
    axes[2].set_xlabel("lidar rays")
    axes[2].set_ylabel("peak RSS of the worker [MB]")
    axes[2].set_title("peak memory")
    if wp:
        ax = axes[2].twiny()
        ax.semilogx([r["waypoints"] for r in wp], [r.get("peak_rss_mb", np.nan) for r in wp], "s--", color="C1",
                    label="waypoint sweep")
        ax.set_xlabel("waypoints", color="C1")
    axes[2].legend(fontsize=7, loc="upper left")
    axes[2].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_suite(bench: dict[str, Any], path: Path | str, *, stages: Sequence[str]) -> Path:
    """Stacked bars of the median times of ``stages`` per (problem, solver) case, with a whisker
    on the total; failed cases marked."""
    plt = _plt()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cases = bench.get("cases", [])
    labels = [f"{c.get('problem')}\n{c.get('solver')}" for c in cases]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(cases) + 2), 5))
    x = np.arange(len(cases))
    bottom = np.zeros(len(cases))
    for s in stages:
        h = np.array([(c.get("timings_s") or {}).get(s, {}).get("median") or 0.0 for c in cases], float)
        ax.bar(x, h, 0.7, bottom=bottom, label=s)
        bottom += h
    for i, c in enumerate(cases):
        if c.get("status") != "ok":
            ax.text(i, 0, "failed", rotation=90, ha="center", va="bottom", color="r", fontsize=8)
        else:
            tot = c["timings_s"].get("total", {})
            if tot.get("min") is not None:
                ax.errorbar(i, tot["median"], yerr=[[tot["median"] - tot["min"]], [tot["max"] - tot["median"]]],
                            fmt="k_", capsize=3, lw=0.8)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel("median time [s] (whisker: total min-max)")
    ax.set_title("paintopt bench: time per stage")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

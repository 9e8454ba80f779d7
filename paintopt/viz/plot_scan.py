"""Plot a scanned Cloud: top view coloured by normal error (or curvature), error histogram,
points per preprocessing stage (matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from paintopt.types import Cloud


def plot_scan(cloud: Cloud, path: Path | str, *, part=None, max_points: int = 30000, title: str = "") -> Path:
    """Write a PNG of a scan.

    Left: top view (world x, y) of the cloud, coloured by the angle to the true normal [deg] when
    ``part`` (a :class:`paintopt.scan.parts.Part`) is given, else by curvature. Middle: histogram
    of the normal error (or of curvature). Right: points left after each preprocessing stage.

    Args:
        cloud: the scan result.  path: PNG file.  part: the true part, if known.
        max_points: the cloud is subsampled evenly (deterministic) to at most this many.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    step = max(1, len(cloud) // max_points)
    p = cloud.points[::step]
    if part is not None:
        _, n_true = part.closest(p)
        val = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", cloud.normals[::step], n_true), -1, 1)))
        label, vmax = "normal error [deg]", max(5.0, float(np.percentile(val, 99)))
    else:
        val = cloud.curvature[::step]
        label, vmax = "curvature (surface variation)", max(1e-3, float(np.percentile(val, 99)))
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6), gridspec_kw={"width_ratios": [1.3, 1, 1]})
    sc = ax[0].scatter(p[:, 0], p[:, 1], c=val, s=1.5, cmap="viridis", vmin=0.0, vmax=vmax)
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x [m]")
    ax[0].set_ylabel("y [m]")
    ax[0].set_title(f"{len(cloud)} points, top view")
    fig.colorbar(sc, ax=ax[0], label=label, shrink=0.85)
    ax[1].hist(np.clip(val, 0, vmax), bins=60, color="tab:blue")
    ax[1].set_xlabel(label)
    ax[1].set_ylabel("points")
    ne = cloud.report.normal_error_deg
    if ne is not None:
        for k, c in (("median", "tab:green"), ("p95", "tab:orange")):
            ax[1].axvline(min(ne[k], vmax), color=c, label=f"{k} {ne[k]:.2f}")
        ax[1].legend()
    st = cloud.report.stages
    ax[2].barh([s.name for s in st][::-1], [s.n_points for s in st][::-1], color="tab:gray")
    ax[2].set_xscale("log")
    ax[2].set_xlabel("points after stage")
    for i, s in enumerate(st[::-1]):
        ax[2].text(s.n_points, i, f" {s.n_points}  {1e3 * s.time_s:.0f} ms", va="center", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

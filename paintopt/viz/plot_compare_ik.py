"""Plot a compare-ik report: success rate and solve time per case and solver (matplotlib Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np


class CompareRow(Protocol):
    """What the plot reads of one row (``paintopt.app.compare_ik.SolverStats``): times [ms]."""

    @property
    def case(self) -> str: ...
    @property
    def solver(self) -> str: ...
    @property
    def success_rate(self) -> float: ...
    @property
    def time_median_ms(self) -> float: ...
    @property
    def time_p95_ms(self) -> float: ...


class CompareTable(Protocol):
    """A compare-ik report (``paintopt.app.compare_ik.CompareReport``): its rows."""

    @property
    def rows(self) -> Sequence[CompareRow]: ...


def plot_compare_ik(report: CompareTable, path: Path | str) -> Path:
    """Write a PNG with two grouped bar charts: success rate [%] and median solve time [ms]
    (log scale, whiskers to the 95th percentile), one group per case, one bar per solver."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r.case for r in report.rows))
    solvers = list(dict.fromkeys(r.solver for r in report.rows))
    table = {(r.case, r.solver): r for r in report.rows}
    x = np.arange(len(cases))
    width = 0.8 / max(len(solvers), 1)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(max(6.0, 1.4 * len(cases) + 3), 7), sharex=True)
    for k, s in enumerate(solvers):
        rows = [table.get((c, s)) for c in cases]
        off = x + (k - (len(solvers) - 1) / 2) * width
        rate = [100 * r.success_rate if r else np.nan for r in rows]
        med = np.array([r.time_median_ms if r else np.nan for r in rows])
        p95 = np.array([r.time_p95_ms if r else np.nan for r in rows])
        ax1.bar(off, rate, width, label=s)
        ax2.bar(off, med, width, label=s)
        ax2.errorbar(off, med, yerr=[np.zeros_like(med), np.maximum(p95 - med, 0)], fmt="none", ecolor="k",
                     capsize=2, lw=0.8)
    ax1.set_ylabel("success [%]")
    ax1.set_ylim(0, 105)
    ax1.legend(fontsize=8, ncol=len(solvers))
    ax1.set_title("IK solvers: success and solve time (median, whisker = p95)")
    ax2.set_yscale("log")
    ax2.set_ylabel("solve time per pose [ms]")
    ax2.set_xticks(x, cases, rotation=20)
    for ax in (ax1, ax2):
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

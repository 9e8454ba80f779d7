"""Small array helpers shared by stages that must not depend on each other (timing, validate)."""

from __future__ import annotations

import numpy as np


def span_count(flags: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """For consecutive kept indices ``(i, j)`` of ``idx``: how many of ``flags[i+1 .. j]`` are set."""
    c = np.concatenate([[0], np.cumsum(np.asarray(flags, dtype=np.int64))])  # c[k] = sum(flags[:k])
    return c[idx[1:] + 1] - c[idx[:-1] + 1]


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in ``mask`` as ``(start, stop)`` index pairs (stop exclusive)."""
    d = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))

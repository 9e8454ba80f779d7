"""Matplotlib's listed colour maps (viridis, magma, ...) without importing matplotlib (~0.35 s).

The writers of ``thickness.ply`` and of the playback page colour the film with a colour map; the
process that writes them does not otherwise need matplotlib (the plots are drawn by a worker).
A listed map is a table of 256 colours in ``matplotlib/_cm_listed.py``: the table is read from
that file as a literal, without running matplotlib, and looked up the way
``matplotlib.colors.Colormap.__call__`` does (``x`` in [0, 1] -> entry ``min(floor(256 x), 255)``),
so the colours are the same. Any other map name, or a matplotlib whose file is laid out
differently, falls back to ``matplotlib.colormaps``.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import logging
import re
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


@functools.lru_cache(maxsize=8)
def _listed_table(name: str) -> np.ndarray | None:
    """(N, 3) colours of the listed map ``name`` from matplotlib's source, or None."""
    try:
        spec = importlib.util.find_spec("matplotlib")  # finds the package without importing it
        if spec is None or not spec.submodule_search_locations:
            return None
        text = (Path(next(iter(spec.submodule_search_locations))) / "_cm_listed.py").read_text(encoding="utf-8")
        m = re.search(rf"^_{re.escape(name)}_data = (\[.*?\]\])", text, flags=re.M | re.S)
        if m is None:
            return None
        table = np.asarray(ast.literal_eval(m.group(1)), dtype=float)
    except (OSError, ValueError, SyntaxError, ImportError) as exc:
        log.debug("colour map %s: not read from matplotlib's table (%s)", name, exc)
        return None
    return table if table.ndim == 2 and table.shape[1] == 3 and len(table) >= 2 else None


def colormap_rgb(name: str, x: np.ndarray) -> np.ndarray:
    """``(..., 3)`` RGB in [0, 1] of the matplotlib colour map ``name`` at ``x`` (clipped to [0, 1];
    NaN -> black), equal to ``matplotlib.colormaps[name](x)[..., :3]``."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    table = _listed_table(name)
    if table is None:
        import matplotlib

        return np.asarray(matplotlib.colormaps[name](x))[..., :3]
    n = len(table)
    bad = np.isnan(x)
    idx = np.minimum((np.where(bad, 0.0, x) * n).astype(int), n - 1)
    out = table[idx]
    out[bad] = 0.0
    return out

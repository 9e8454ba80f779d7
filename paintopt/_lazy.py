"""Importing a library without the parts of it paintopt never uses.

Some libraries import heavy modules at import time for features paintopt does not call: toppra
imports ``matplotlib.pyplot`` (~0.8 s) for its plotting helpers, Open3D imports
``open3d.visualization`` (Dash, Plotly, ~0.4 s) whatever is used. :func:`import_deferring`
imports such a library while stand-ins hold the places of those modules: the library keeps a
stand-in, which imports the real module the first time one of its attributes is used. The
stand-ins leave ``sys.modules`` when the import is done, so any later ``import`` gets the real
module.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any


class _Deferred(types.ModuleType):
    """Stands in for a module until one of its attributes is used."""

    def __getattr__(self, name: str) -> Any:
        real_name = self.__name__
        if sys.modules.get(real_name) is self:  # still in the import that deferred it
            del sys.modules[real_name]
        return getattr(importlib.import_module(real_name), name)


def import_deferring(name: str, defer: tuple[str, ...]) -> types.ModuleType:
    """Import ``name`` (if not imported yet) with stand-ins for the modules ``defer`` while it imports.

    A parent package comes before its submodules in ``defer`` (``("matplotlib", "matplotlib.pyplot")``):
    the parent's stand-in carries the submodule's, so ``import matplotlib.pyplot as plt`` binds it.
    A module already imported is used as it is. Returns the module ``name``.
    """
    if name in sys.modules:
        return sys.modules[name]
    placed: dict[str, _Deferred] = {}
    for mod in defer:
        if mod in sys.modules:
            continue
        stand_in = _Deferred(mod)
        parent, _, child = mod.rpartition(".")
        if parent in placed:
            setattr(placed[parent], child, stand_in)
        placed[mod] = stand_in
        sys.modules[mod] = stand_in
    try:
        module = importlib.import_module(name)
    finally:
        for mod, stand_in in placed.items():
            if sys.modules.get(mod) is stand_in:
                del sys.modules[mod]
    # a deferred submodule of ``name`` itself: the import found it in sys.modules and did not bind
    # it as an attribute of its package; bind the stand-in so ``pkg.sub.x`` still works
    for mod, stand_in in placed.items():
        parent, _, child = mod.rpartition(".")
        if parent in sys.modules and not hasattr(sys.modules[parent], child):
            setattr(sys.modules[parent], child, stand_in)
    return module


def import_open3d() -> types.ModuleType:
    """``open3d`` without ``open3d.visualization`` (imported when first used)."""
    return import_deferring("open3d", ("open3d.visualization",))


def import_toppra() -> types.ModuleType:
    """``toppra`` without ``matplotlib.pyplot`` (its plotting helpers import it when first used)."""
    return import_deferring("toppra", ("matplotlib", "matplotlib.pyplot"))

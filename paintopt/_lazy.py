"""Importing a library without the parts of it paintopt never uses.

Some libraries import heavy modules at import time for features paintopt does not call: toppra
imports ``matplotlib.pyplot`` (~0.8 s) for its plotting helpers, Open3D imports
``open3d.visualization`` (Dash, Plotly, ~0.4 s) whatever is used, Meshcat imports IPython (for
notebook display) and its own Tornado/ZeroMQ server (~0.4 s together) even when it only records
a page. :func:`import_deferring`
imports such a library while stand-ins hold the places of those modules: the library keeps a
stand-in, which imports the real module the first time one of its attributes is used. The
stand-ins leave ``sys.modules`` when the import is done, so any later ``import`` gets the real
module. A name the library takes with ``from module import name`` is a stand-in too, which
imports the module when it is called.
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Mapping
from typing import Any


class _Deferred(types.ModuleType):
    """Stands in for a module until one of its attributes is used."""

    def __getattr__(self, name: str) -> Any:
        if name == "__path__":  # asked by ``from module import name``: a plain module, take the name as is
            raise AttributeError(name)
        real_name = self.__name__
        if sys.modules.get(real_name) is self:  # still in the import that deferred it
            del sys.modules[real_name]
        return getattr(importlib.import_module(real_name), name)


class _DeferredName:
    """Stands in for ``from module import name`` until it is called or one of its attributes is used."""

    def __init__(self, module: str, name: str) -> None:
        self._module, self._name = module, name

    def _real(self) -> Any:
        if isinstance(sys.modules.get(self._module), _Deferred):  # still in the import that deferred it
            del sys.modules[self._module]
        return getattr(importlib.import_module(self._module), self._name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._real()(*args, **kwargs)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._real(), attr)


def import_deferring(
    name: str, defer: tuple[str, ...], names: Mapping[str, tuple[str, ...]] | None = None
) -> types.ModuleType:
    """Import ``name`` (if not imported yet) with stand-ins for the modules ``defer`` while it imports.

    A parent package comes before its submodules in ``defer`` (``("matplotlib", "matplotlib.pyplot")``):
    the parent's stand-in carries the submodule's, so ``import matplotlib.pyplot as plt`` binds it.
    ``names``: for a deferred module, the names the library imports from it (``from m import n``),
    each a stand-in that imports ``m`` when called. A module already imported is used as it is.
    Returns the module ``name``.
    """
    if name in sys.modules:
        return sys.modules[name]
    placed: dict[str, _Deferred] = {}
    for mod in defer:
        if mod in sys.modules:
            continue
        stand_in = _Deferred(mod)
        for attr in (names or {}).get(mod, ()):
            setattr(stand_in, attr, _DeferredName(mod, attr))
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


def import_meshcat() -> types.ModuleType:
    """``meshcat`` without IPython, PIL and its Tornado/ZeroMQ server module (imported when first
    used: a notebook display, an image capture, ``paintopt play``'s server)."""
    return import_deferring(
        "meshcat", ("IPython", "IPython.display", "PIL", "PIL.Image", "meshcat.servers.zmqserver"),
        names={"IPython.display": ("HTML",), "meshcat.servers.zmqserver": ("start_zmq_server_as_subprocess",)},
    )

"""Visualisation: Meshcat scene and playback (``meshcat_scene``, ``playback``), matplotlib plots
(``plot_<stage>.py``, one per stage).

This is the only package that imports meshcat; the core stages never import ``paintopt.viz``.
Kept free of heavy imports: ``from paintopt.viz import write_playback_html`` loads the Meshcat
modules only when the name is first used.
"""

from __future__ import annotations

from typing import Any

#: ``savefig`` keywords of the solve's plots: zlib level 3 encodes in about half the time of
#: Pillow's default 6, the files within 10 % of the size (the pixels are the same)
PNG_SAVE: dict[str, Any] = {"pil_kwargs": {"compress_level": 3}}

_LAZY = {
    "build_scene": "paintopt.viz.meshcat_scene",
    "animate_trajectory": "paintopt.viz.meshcat_scene",
    "FilmThickness": "paintopt.viz.meshcat_scene",
    "SceneStyle": "paintopt.viz.meshcat_scene",
    "RecordingWindow": "paintopt.viz.meshcat_scene",
    "write_playback_html": "paintopt.viz.playback",
    "playback_html": "paintopt.viz.playback",
    "load_run": "paintopt.viz.playback",
    "run_play": "paintopt.viz.playback",
}

# spelled out (not sorted(_LAZY)) so linters and type checkers can read it; a test keeps the two equal
__all__ = [
    "FilmThickness",
    "RecordingWindow",
    "SceneStyle",
    "animate_trajectory",
    "build_scene",
    "load_run",
    "playback_html",
    "run_play",
    "write_playback_html",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'paintopt.viz' has no attribute {name!r}")

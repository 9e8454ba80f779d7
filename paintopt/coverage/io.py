"""``toolpath.json``: a ToolPath as plain JSON (NaN written as null), and back.

Layout (version 1)::

    {"format": "paintopt.toolpath", "version": 1, "standoff": m, "summary": {...},
     "meta": {...}, "waypoints": {"poses": [[4x4], ...], "stroke": [...], "spray": [...],
     "lead": [...], "arc_length": [...], "surface_point": [[x, y, z] | [null x3], ...],
     "surface_normal": [...]}}

``spray[i]`` is True iff the gun sprays on the motion from waypoint i-1 to i.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from paintopt.exceptions import CoverageError
from paintopt.types import PathInfo, ToolPath

FORMAT = "paintopt.toolpath"
VERSION = 1


def summarize(tp: ToolPath) -> dict[str, Any]:
    """Strokes, waypoints, sprayed and total TCP path length [m]."""
    seg = np.linalg.norm(np.diff(tp.positions, axis=0), axis=1) if len(tp) > 1 else np.zeros(0)
    strokes = np.unique(tp.stroke[tp.stroke >= 0])
    return {
        "strokes": int(len(strokes)),
        "waypoints": int(len(tp)),
        "spray_length": float(seg[tp.spray[1:]].sum()) if len(seg) else 0.0,
        "total_length": float(seg.sum()),
    }


def _nan_to_none(a: np.ndarray) -> list:
    return [[None if not np.isfinite(v) else float(v) for v in row] for row in np.asarray(a, float)]


def toolpath_to_json(tp: ToolPath) -> dict[str, Any]:
    """A JSON-ready dict of ``tp`` (see the module docstring)."""
    lead = tp.lead if tp.lead is not None else np.zeros(len(tp), bool)
    return {
        "format": FORMAT,
        "version": VERSION,
        "standoff": float(tp.standoff),
        "summary": summarize(tp),
        "meta": tp.info.to_dict() if tp.info is not None else {},
        "waypoints": {
            "poses": np.asarray(tp.poses, float).tolist(),
            "stroke": np.asarray(tp.stroke, int).tolist(),
            "spray": np.asarray(tp.spray, bool).tolist(),
            "lead": np.asarray(lead, bool).tolist(),
            "arc_length": np.asarray(tp.arc_length, float).tolist(),
            "surface_point": _nan_to_none(tp.surface_point),
            "surface_normal": _nan_to_none(tp.surface_normal),
        },
    }


def _none_to_nan(v: Any) -> Any:
    if v is None:
        return np.nan
    if isinstance(v, list):
        return [_none_to_nan(x) for x in v]
    return v


def _arr(d: dict, key: str, dtype: Any, shape_tail: tuple[int, ...]) -> np.ndarray:
    if key not in d:
        raise CoverageError(f"toolpath json: waypoints.{key}: required key is missing")
    try:
        a = np.array(_none_to_nan(d[key]), dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise CoverageError(f"toolpath json: waypoints.{key}: {exc}") from None
    if len(a) == 0:
        a = a.reshape((0, *shape_tail))
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise CoverageError(f"toolpath json: waypoints.{key}: expected shape (M, {shape_tail}), got {a.shape}")
    return a


def toolpath_from_json(d: dict[str, Any]) -> ToolPath:
    """Inverse of :func:`toolpath_to_json`. Raises CoverageError on a malformed dict."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise CoverageError(f"toolpath json: not a {FORMAT} document")
    if d.get("version") != VERSION:
        raise CoverageError(f"toolpath json: version {d.get('version')!r} not supported (want {VERSION})")
    w = d.get("waypoints")
    if not isinstance(w, dict):
        raise CoverageError("toolpath json: waypoints: required mapping is missing")
    poses = _arr(w, "poses", float, (4, 4))
    m = len(poses)
    arrays = {
        "stroke": _arr(w, "stroke", np.int64, ()),
        "spray": _arr(w, "spray", bool, ()),
        "arc_length": _arr(w, "arc_length", float, ()),
        "surface_point": _arr(w, "surface_point", float, (3,)),
        "surface_normal": _arr(w, "surface_normal", float, (3,)),
    }
    lead = _arr(w, "lead", bool, ()) if "lead" in w else None
    for k, a in {**arrays, **({"lead": lead} if lead is not None else {})}.items():
        if len(a) != m:
            raise CoverageError(f"toolpath json: waypoints.{k}: {len(a)} entries for {m} poses")
    meta = d.get("meta") or {}
    try:
        info = PathInfo.from_dict(meta) if meta else None
    except KeyError as exc:
        raise CoverageError(f"toolpath json: meta.{exc.args[0]}: required key is missing") from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise CoverageError(f"toolpath json: meta: malformed: {type(exc).__name__}: {exc}") from None
    return ToolPath(poses=poses, stroke=arrays["stroke"], spray=arrays["spray"], arc_length=arrays["arc_length"],
                    surface_point=arrays["surface_point"], surface_normal=arrays["surface_normal"],
                    standoff=float(d["standoff"]), lead=lead, info=info)


def save_toolpath(tp: ToolPath, path: Path | str) -> Path:
    """Write ``toolpath.json`` atomically (temp file + rename). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(toolpath_to_json(tp), f, allow_nan=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_toolpath(path: Path | str) -> ToolPath:
    """Read a ``toolpath.json``. Raises CoverageError if unreadable or malformed."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise CoverageError(f"{path}: cannot read toolpath: {exc}") from None
    try:
        return toolpath_from_json(d)
    except CoverageError as exc:  # name the file, not only what is wrong in it
        raise CoverageError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise CoverageError(f"{path}: malformed toolpath: {type(exc).__name__}: {exc}") from None

"""report.json: a pure function from plain dicts to JSON text, and its writer."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def _plain(x: Any) -> Any:
    """numpy scalars/arrays, Paths, tuples -> JSON types; NaN / inf -> None (JSON has neither)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    if x is None or isinstance(x, str):
        return x
    raise TypeError(f"report.json: cannot write a {type(x).__name__}")


def report_json(report: dict[str, Any]) -> str:
    """JSON text of a report (keys in the given order, 2-space indent, NaN written as null)."""
    return json.dumps(_plain(report), indent=2, allow_nan=False) + "\n"


def write_report(path: Path | str, report: dict[str, Any]) -> Path:
    """Write ``report`` to ``path`` (normally ``OUT_DIR/report.json``)."""
    path = Path(path)
    path.write_text(report_json(report), encoding="utf-8")
    return path

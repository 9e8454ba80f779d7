"""Tasks of a batch or a sweep: which problem, which overrides, which folder, which content.

A task is what one ``paintopt solve`` would do. Its content hash covers the validated problem
(overrides included) and the bytes of every file it reads, so a re-run can tell an unchanged
task from one whose problem, scan or robot file changed.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from paintopt.exceptions import PaintoptError

#: Most tasks one batch or sweep may hold (a catalogue of parts is thousands, not millions).
MAX_TASKS = 10_000
#: Most values one ``--set lo:hi:n`` range may give.
MAX_RANGE = 1_000


class BatchError(PaintoptError):
    """A batch or sweep that cannot start: no problem files, a bad ``--set``, a bad folder."""


@dataclass(frozen=True)
class Task:
    """One solve of a batch.

    Attributes:
        name: the task's folder name under the batch folder (unique in the batch).
        problem: the problem file.
        overrides: dotted keys set on the problem before validation (``spray.paint_speed``: 0.2).
        out: the task's output folder.
        digest: content hash of the validated problem and the files it reads ("" if it did not
            load: such a task always runs, and its row says why it failed).
    """

    name: str
    problem: Path
    out: Path
    overrides: Mapping[str, Any] = field(default_factory=dict)
    digest: str = ""

    def spec(self, *, force: bool = False, plots: bool | None = None) -> dict[str, Any]:
        """The task as plain JSON data (what a worker process or a Ray task receives)."""
        return {"name": self.name, "problem": str(self.problem), "out": str(self.out),
                "overrides": dict(self.overrides), "digest": self.digest, "force": force, "plots": plots}


def problem_files(inputs: Sequence[Path | str]) -> list[Path]:
    """Problem files named directly, and the ``*.yaml``/``*.yml`` files of named folders (not
    recursive), in the order given, each folder's files sorted; a file named twice counts once.

    Raises:
        BatchError: an input does not exist, or a folder holds no problem file.
    """
    out: list[Path] = []
    for item in inputs:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix in (".yaml", ".yml") and q.is_file())
            if not found:
                raise BatchError(f"{p}: folder holds no problem file (*.yaml)")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise BatchError(f"{p}: no such problem file or folder")
    seen: set[Path] = set()
    unique = []
    for p in out:
        if p.resolve() not in seen:
            seen.add(p.resolve())
            unique.append(p)
    if len(unique) > MAX_TASKS:
        raise BatchError(f"{len(unique):,} problem files; a batch holds at most {MAX_TASKS:,}")
    return unique


def unique_names(stems: Iterable[str]) -> list[str]:
    """Folder names from stems, ``-2``, ``-3`` ... appended to repeats (``a``, ``a-2``)."""
    used: dict[str, int] = {}
    names = []
    taken: set[str] = set()
    for stem in stems:
        name, n = stem, used.get(stem, 1)
        while name in taken:
            n += 1
            name = f"{stem}-{n}"
        used[stem] = n
        taken.add(name)
        names.append(name)
    return names


# ----------------------------------------------------------------------------- sweep values

_RANGE = re.compile(r"^\s*([^:]+):([^:]+):(\d+)\s*$")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+$")


def parse_set(text: str) -> tuple[str, list[Any]]:
    """``"spray.paint_speed=0.15,0.2"`` -> ``("spray.paint_speed", [0.15, 0.2])``; ``"k=lo:hi:n"``
    gives ``n`` evenly spaced values from ``lo`` to ``hi`` inclusive. Values are read as YAML
    scalars (``0.2`` a number, ``true`` a boolean, ``movel`` text).

    Raises:
        BatchError: no ``=``, a key that is not dotted, an empty value, a NaN or infinite number,
            or a range that is not ``lo:hi:n`` with finite numbers and 2 <= n <= :data:`MAX_RANGE`.
    """
    from paintopt.problem import parse_scalar

    key, sep, values = text.partition("=")
    key = key.strip()
    where = f"--set {text!r}"
    if not sep:
        raise BatchError(f"{where}: expected KEY=VALUES, e.g. spray.paint_speed=0.15,0.2")
    if not _KEY.match(key):
        raise BatchError(f"{where}: {key!r} is not a dotted key such as spray.paint_speed")
    m = _RANGE.match(values)
    if m:
        lo, hi, n = _number(m.group(1), where), _number(m.group(2), where), int(m.group(3))
        if not 2 <= n <= MAX_RANGE:
            raise BatchError(f"{where}: a range lo:hi:n needs 2 <= n <= {MAX_RANGE}, got n = {n}")
        # round away the binary noise of lo + i*step so folder names and tables read as typed
        return key, [float(f"{lo + (hi - lo) * i / (n - 1):.12g}") for i in range(n)]
    out = []
    for part in values.split(","):
        if not part.strip():
            raise BatchError(f"{where}: empty value in {values!r}")
        try:
            v = parse_scalar(part)  # as the problem file would read it (on / off stay words)
        except yaml.YAMLError:
            raise BatchError(f"{where}: {part!r} is not a value") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise BatchError(f"{where}: {part.strip()!r} is not a finite number")
        if isinstance(v, (dict, list)) or v is None:
            raise BatchError(f"{where}: {part.strip()!r} is not a single value")
        out.append(v)
    if len(out) != len({json.dumps(v) for v in out}):
        raise BatchError(f"{where}: a value is listed twice")
    return key, out


def _number(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise BatchError(f"{where}: {text.strip()!r} is not a number (a range is lo:hi:n)") from None
    if not math.isfinite(v):
        raise BatchError(f"{where}: {text.strip()!r} is not a finite number")
    return v


def sweep_grid(sets: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """Every combination of the swept values (the first key varies slowest)."""
    keys = [k for k, _ in sets]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise BatchError(f"--set {dup}: given twice (list its values in one --set)")
    n = math.prod(len(v) for _, v in sets)
    if n > MAX_TASKS:
        raise BatchError(f"the sweep expands to {n:,} tasks; at most {MAX_TASKS:,}")
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in sets))]


def sweep_name(stem: str, overrides: Mapping[str, Any]) -> str:
    """A readable folder name: ``default__paint_speed=0.2__overlap=0.35``."""
    parts = [stem]
    for k, v in overrides.items():
        text = re.sub(r"[^A-Za-z0-9_.=+-]", "_", f"{k.rsplit('.', 1)[-1]}={v}")
        parts.append(text)
    return "__".join(parts)


# ----------------------------------------------------------------------------- content hash

def _file_digest(path: Path, cache: dict[Path, str]) -> str:
    if path not in cache:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        cache[path] = h.hexdigest()
    return cache[path]


def problem_digest(problem: Any, files: dict[Path, str] | None = None) -> str:
    """Content hash of a validated problem: its settings (without the output folder and the source
    file's name) and the bytes of every file it reads (robot, limits, part mesh, scan).

    Args:
        files: a cache of file digests shared across the tasks of one batch.
    """
    from paintopt import __version__
    from paintopt.problem import INPUT_FILE_KEYS

    cache = {} if files is None else files
    data = problem.model_dump(mode="json", exclude={"source"})
    data.get("outputs", {}).pop("dir", None)
    reads = {}
    for keys in INPUT_FILE_KEYS:
        node: Any = problem
        for k in keys:
            node = getattr(node, k, None)
        if node is None:
            continue
        # a file counts by its bytes, not by where it is
        parent = data
        for k in keys[:-1]:
            parent = parent.get(k) or {}
        parent.pop(keys[-1], None)
        if Path(node).is_file():
            reads[".".join(keys)] = _file_digest(Path(node), cache)
    text = json.dumps({"paintopt": __version__, "problem": data, "files": reads}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()

"""Seeded random mutations of the suite's problems: loading either gives a Problem or one
ProblemError line naming the file, never another exception, in bounded time and memory; a sample
of them goes through ``paintopt solve`` as a process, which ends with exit 0, 1 or 2, at most one
error line, no traceback and nothing left behind."""

from __future__ import annotations

import copy
import math
import resource
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from paintopt.exceptions import ProblemError
from paintopt.problem import Problem, load_problem

from .conftest import ROOT, Sandbox, snapshot, with_absolute_files  # noqa: TID252

N_MUTANTS = 300
SEED = 20261217
SUITE = sorted((ROOT / "problems").glob("*.yaml"))

BAD_VALUES = [
    float("nan"), float("inf"), -float("inf"), -1, 0, 1e9, -1e9, 1e-12, 10**12, True, False, None, "", "x" * 5000,
    "../..", [], {}, [1], [1, 2, 3, 4], [[1, 2]], {"a": 1}, 0.5, 3, "auto", "1e-9", [float("nan")] * 3,
]


def _paths(d, prefix=()):
    """Every key path in a nested mapping (lists by index)."""
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _parent(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


def mutate(d: dict, rng: np.random.Generator) -> dict:
    d = copy.deepcopy(d)
    for _ in range(int(rng.integers(1, 4))):
        paths = _paths(d)
        if not paths:
            break
        path = paths[int(rng.integers(len(paths)))]
        parent = _parent(d, path)
        op = rng.integers(5)
        if op == 0:
            parent[path[-1]] = BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]
        elif op == 1 and isinstance(parent, dict):
            del parent[path[-1]]
        elif op == 2 and isinstance(parent, dict):
            parent[f"unknown_{int(rng.integers(100))}"] = 1
        elif op == 3:
            v = parent[path[-1]]
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                parent[path[-1]] = v * 10.0 ** float(rng.integers(-6, 7)) * float(rng.choice([-1, 1]))
        else:
            parent[path[-1]] = [parent[path[-1]]]
    return d


def _suite_dicts() -> list[tuple[Path, dict]]:
    return [(f, with_absolute_files(yaml.safe_load(f.read_text()), f.parent)) for f in SUITE]


def _mutants() -> list[dict]:
    rng = np.random.default_rng(SEED)
    suite = _suite_dicts()
    return [mutate(suite[int(rng.integers(len(suite)))][1], rng) for _ in range(N_MUTANTS)]


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    """Each mutant loaded in-process: (file, Problem | ProblemError, seconds)."""
    folder = tmp_path_factory.mktemp("fuzz")
    out = []
    for i, m in enumerate(_mutants()):
        f = folder / f"m{i:03d}.yaml"
        f.write_text(yaml.safe_dump(m, sort_keys=False))
        t0 = time.perf_counter()
        try:
            res: Problem | ProblemError = load_problem(f)
        except ProblemError as exc:
            res = exc
        out.append((f, res, time.perf_counter() - t0))
    return out


def test_every_mutant_loads_or_is_one_problem_error(loaded):
    assert len(loaded) == N_MUTANTS
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    errors = [r for _, r, _ in loaded if isinstance(r, ProblemError)]
    assert len(errors) > N_MUTANTS // 2  # most mutations are bad input
    for f, r, seconds in loaded:
        assert seconds < 2.0, (f, seconds)
        if isinstance(r, ProblemError):
            text = str(r)
            assert "\n" not in text and text.startswith(str(f)), text
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 500_000  # KB


def _cli_sample(loaded, n_bad: int = 16, n_ok: int = 3):
    bad = [f for f, r, _ in loaded if isinstance(r, ProblemError)][:n_bad]
    ok = [f for f, r, _ in loaded if isinstance(r, Problem)][:n_ok]
    return bad + ok


@pytest.mark.slow
def test_a_sample_of_mutants_through_solve(loaded, tmp_path):
    for i, f in enumerate(_cli_sample(loaded)):
        sb = Sandbox(tmp_path / f"s{i}")
        problem = sb.problem(text=f.read_text())
        before = snapshot(sb.root)
        run = sb.run("solve", str(problem), "--no-playback", "--no-paint", "--out", str(sb.work / "out"),
                     timeout=240)
        out = run.stdout + run.stderr
        assert run.returncode in (0, 1, 2), (f, run.returncode, run.stderr[-2000:])
        assert "Traceback" not in out, (f, out[-3000:])
        if run.returncode == 2:
            assert len(run.error_lines) == 1, (f, run.stderr)
            after = snapshot(sb.root)
            assert after == before, (f, sorted(set(after) ^ set(before)))
        else:
            leftovers = [p.name for p in sb.work.iterdir() if p.name.startswith(".")]
            assert leftovers == [], leftovers
            assert (sb.work / "mine" / "notes.txt").read_text() == "the user's own file\n"
        assert run.peak_mb < 1500, (f, run.peak_mb)

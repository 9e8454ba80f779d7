"""Problems for end-to-end batch tests: quick suite problems, a bad one, and a slow one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from paintopt.problem import PACKAGE_ROOT

ROOT = PACKAGE_ROOT
PROBLEMS = ROOT / "problems"

#: A real job that takes minutes: a 0.4 x 0.3 m panel at 2 mm/s with 90 % overlap (over 5 min
#: here), the task that must meet the timeout.
SLOW_PROBLEM = """\
name: slow
scene:
  part: {kind: flat_panel, size: [0.4, 0.3], thickness: 0.02, pose: {xyz: [0.42, 0.0, 0.3]}}
  sensor: {position: [0.42, -0.55, 1.05], look_at: [0.42, 0.0, 0.32]}
scan:
  crop_box: {min: [0.17, -0.2, 0.28], max: [0.67, 0.2, 0.5]}
spray: {paint_speed: 0.002}
coverage: {overlap: 0.9}
"""
BAD_PROBLEM = "name: bad\nscene: {part: {kind: flat_panel, size: [0.4, -0.3]}}\n"


@pytest.fixture
def slow_and_bad(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "extra").mkdir()
    slow, bad = tmp_path / "extra" / "slow.yaml", tmp_path / "extra" / "bad.yaml"
    slow.write_text(SLOW_PROBLEM)
    bad.write_text(BAD_PROBLEM)
    return slow, bad


def solve_cli(problem: Path, out: Path) -> subprocess.CompletedProcess:
    """``paintopt solve`` in a fresh process, the reference a batch task must equal."""
    return subprocess.run([sys.executable, "-m", "paintopt.cli", "-q", "solve", str(problem), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


def same_result(task_out: Path, solo_out: Path) -> None:
    """The files of a batch task equal those of ``paintopt solve`` (the report but for its timings)."""
    import json

    for name in ("trajectory.csv", "toolpath.json", "program.script", "thickness.npy"):
        assert (task_out / name).read_bytes() == (solo_out / name).read_bytes(), name
    a, b = (_untimed(json.loads((d / "report.json").read_text())) for d in (task_out, solo_out))
    assert a == b


def _untimed(d):
    """A report without its clock readings (compute times differ between any two runs)."""
    if isinstance(d, dict):
        clock = ("timings_s", "problem_file", "stage_cpu_s")
        return {k: _untimed(v) for k, v in d.items()
                if k not in clock and not k.endswith(("time_s", "time_ms", "cpu_s"))
                or k in ("cycle_time_s", "spray_time_s")}
    if isinstance(d, list):
        return [_untimed(v) for v in d]
    return d

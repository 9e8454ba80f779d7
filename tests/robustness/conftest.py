"""A sandbox per case and a runner that measures the command as a whole process.

Every case runs ``python -m paintopt.cli ...`` in a fresh folder tree ``tmp/{home,work,data}``
with ``HOME`` pointed at ``tmp/home`` (so nothing of the real home is in reach) and a file of the
user's in ``work/mine/``. After the run the tree must be exactly as before: no output, no temp
folder, no lock file, no foreign file touched.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
REAL_CACHE = Path(os.environ.get("PAINTOPT_CACHE") or Path.home() / ".cache" / "paintopt")
# libraries' own caches (matplotlib's font list) stay where they were, out of the sandbox
MPL_CONFIG = Path(os.environ.get("MPLCONFIGDIR") or Path.home() / ".config" / "matplotlib")


@dataclass(frozen=True)
class Run:
    returncode: int
    stdout: str
    stderr: str
    seconds: float
    peak_mb: float

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.strip()]


def snapshot(root: Path) -> dict[str, tuple[str, int]]:
    """Every entry under ``root``: files by content hash and mode, folders and links by kind."""
    out: dict[str, tuple[str, int]] = {}
    for dirpath, dirs, files in os.walk(root, followlinks=False):
        for name in dirs + files:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            st = os.lstat(p)
            if p.is_symlink():
                out[rel] = ("link:" + os.readlink(p), 0)
            elif p.is_dir():
                out[rel] = ("dir", st.st_mode)
            else:
                out[rel] = (hashlib.sha256(p.read_bytes()).hexdigest(), st.st_mode)
    return out


class Sandbox:
    """Folders of one case: ``home`` ($HOME), ``work`` (the working folder), ``data``."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.home = root / "home"
        self.work = root / "work"
        self.data = root / "data"
        for d in (self.home, self.work, self.data, self.work / "mine"):
            d.mkdir(parents=True, exist_ok=True)
        (self.work / "mine" / "notes.txt").write_text("the user's own file\n")
        (self.home / "keep.txt").write_text("home file\n")

    def base(self, name: str) -> dict:
        """A suite problem as a mapping, its relative file paths made absolute."""
        src = ROOT / "problems" / f"{name}.yaml"
        return with_absolute_files(yaml.safe_load(src.read_text()), src.parent)

    def problem(self, base: str = "box", patch: dict | None = None, *, text: str | bytes | None = None,
                where: Path | None = None, name: str = "problem.yaml") -> Path:
        """Write a problem file (a suite problem with ``patch`` merged in, or raw ``text``)."""
        path = (where or self.work) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if text is not None:
            (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
            return path
        d = self.base(base)
        _merge(d, patch or {})
        path.write_text(yaml.safe_dump(d, sort_keys=False))
        return path

    def run(self, *args: str, timeout: float = 120.0, env: dict | None = None) -> Run:
        return run_cli(list(args), cwd=self.work, home=self.home, timeout=timeout, env=env)


def with_absolute_files(d: dict, folder: Path) -> dict:
    """``d`` (a problem mapping) with its part and scan file paths made absolute against ``folder``,
    so that the problem can be written anywhere."""
    for keys in (("scene", "part", "file"), ("scan", "file")):
        node = d
        for k in keys[:-1]:
            node = node.get(k) if isinstance(node, dict) else None
        if isinstance(node, dict) and isinstance(node.get(keys[-1]), str):
            node[keys[-1]] = str((folder / node[keys[-1]]).resolve())
    return d


def _merge(d: dict, patch: dict) -> None:
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            _merge(d[k], v)
        else:
            d[k] = v


def run_cli(args: list[str], *, cwd: Path, home: Path, timeout: float = 120.0, env: dict | None = None) -> Run:
    """Run ``paintopt ARGS`` as its own process; its wall time and peak resident memory."""
    e = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    e.update({"HOME": str(home), "PAINTOPT_CACHE": str(REAL_CACHE), "COLUMNS": "200", "PYTHONWARNINGS": "",
              "MPLCONFIGDIR": str(MPL_CONFIG)})
    e.update(env or {})
    out_f = cwd.parent / ".stdout"
    err_f = cwd.parent / ".stderr"
    t0 = time.perf_counter()
    with open(out_f, "wb") as so, open(err_f, "wb") as se:
        proc = subprocess.Popen([sys.executable, "-m", "paintopt.cli", *args], cwd=cwd, env=e, stdout=so,
                                stderr=se, stdin=subprocess.DEVNULL)
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
    proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.perf_counter() - t0
    run = Run(proc.returncode, out_f.read_text(errors="replace"), err_f.read_text(errors="replace"), seconds,
              usage.ru_maxrss / 1024.0)
    out_f.unlink()
    err_f.unlink()
    return run


@pytest.fixture
def sandbox(tmp_path: Path) -> Sandbox:
    return Sandbox(tmp_path)

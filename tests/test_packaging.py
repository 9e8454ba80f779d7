"""The package as others install it: a wheel that carries the robot files and py.typed, installed
into a fresh virtual environment, solves the default problem from a folder outside the checkout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_names_every_subpackage():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {"paintopt"} | {f"paintopt.{p.parent.name}" for p in (ROOT / "paintopt").glob("*/__init__.py")}
    assert listed == on_disk | {"paintopt.robots"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = tmp_path_factory.mktemp("build")
    src = build / "src"
    # build from a copy: the checkout's own build/ and egg-info are left alone
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "out", "build", "*.egg-info",
                                                             "__pycache__", ".pytest_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out),
                    str(src)], check=True, capture_output=True, text=True, timeout=300)
    (whl,) = out.glob("paintopt-*.whl")
    return whl


def test_the_wheel_carries_the_robot_files_and_py_typed(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("paintopt/py.typed", "paintopt/robots/ur5/ur5_spray.urdf", "paintopt/robots/ur5/limits.yaml",
              "paintopt/robots/__init__.py"):
        assert f in names, f


@pytest.mark.slow
def test_an_installed_wheel_solves_outside_the_checkout(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True, timeout=120)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
                   check=True, capture_output=True, text=True, timeout=300)
    # the dependencies come from the test environment's site-packages (after the wheel on sys.path)
    (site / "zz_deps.pth").write_text(f"import site; site.addsitedir({sysconfig.get_paths()['purelib']!r})\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copy(ROOT / "problems" / "default.yaml", work / "p.yaml")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run([str(py), "-c", "import paintopt, paintopt.resources as r; "
                            "print(paintopt.__file__); print(r.robots_dir())"],
                           capture_output=True, text=True, cwd=work, env=env, check=True)
    pkg, robots = where.stdout.split()
    assert pkg.startswith(str(site)) and robots.startswith(str(site)), where.stdout
    res = subprocess.run([str(py), "-m", "paintopt.cli", "solve", "p.yaml", "--out", "run", "--no-playback",
                          "--no-paint"], capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads((work / "run" / "report.json").read_text())
    assert report["status"] == "ok" and report["reached"] == report["waypoints"]

"""Importing a library with stand-ins for the heavy modules it imports but paintopt does not use."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from paintopt._lazy import import_deferring

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def packages(tmp_path, monkeypatch):
    """``lib`` imports ``heavy.plot as plt`` and its own submodule ``lib.viz``; importing either
    real module appends to ``heavy.LOG`` / ``lib_viz_log`` on ``sys`` so the test sees when it ran."""
    (tmp_path / "heavy").mkdir()
    (tmp_path / "heavy" / "__init__.py").write_text("import sys\nsys.heavy_log.append('heavy')\n")
    (tmp_path / "heavy" / "plot.py").write_text("import sys\nsys.heavy_log.append('heavy.plot')\n"
                                               "def figure():\n    return 'figure'\n")
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "__init__.py").write_text("import heavy.plot as plt\nimport lib.viz\n\n"
                                                 "def draw():\n    return plt.figure()\n")
    (tmp_path / "lib" / "viz.py").write_text("import sys\nsys.heavy_log.append('lib.viz')\nVALUE = 7\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "heavy_log", [], raising=False)
    yield sys.heavy_log
    for name in ("lib", "lib.viz", "heavy", "heavy.plot"):
        sys.modules.pop(name, None)


def test_deferred_modules_load_on_first_use_only(packages):
    lib = import_deferring("lib", ("heavy", "heavy.plot", "lib.viz"))
    assert packages == []  # neither heavy module nor lib.viz ran
    assert not {"heavy", "heavy.plot", "lib.viz"} & set(sys.modules)  # later imports get the real ones
    assert lib.draw() == "figure"
    assert packages == ["heavy", "heavy.plot"]
    assert lib.viz.VALUE == 7  # a deferred submodule of the library itself stays reachable as an attribute
    assert packages == ["heavy", "heavy.plot", "lib.viz"]
    import heavy.plot

    assert heavy.plot.figure() == "figure" and packages.count("heavy.plot") == 1  # the real module, run once


def test_already_imported_module_is_used_as_it_is(packages):
    import heavy.plot

    lib = import_deferring("lib", ("heavy", "heavy.plot"))
    assert lib.plt is heavy.plot and packages == ["heavy", "heavy.plot", "lib.viz"]


@pytest.mark.slow
def test_solve_imports_without_matplotlib_or_dash_and_toppra_still_plots(tmp_path):
    """In a fresh process: the pipeline's imports leave matplotlib, Dash and Plotly out, and what
    toppra and Open3D hold in their place still works."""
    code = textwrap.dedent("""
        import json, sys
        from paintopt.pipeline import preload
        preload()
        before = sorted(m for m in ("matplotlib", "matplotlib.pyplot", "dash", "plotly") if m in sys.modules)
        import open3d, toppra.parametrizer
        fig = toppra.parametrizer.plt.figure()
        has_plotly = hasattr(open3d.visualization, "draw_plotly")
        print(json.dumps({"before": before, "figure": type(fig).__name__, "plotly": has_plotly}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "PATH": ""})
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"before": [], "figure": "Figure", "plotly": True}


def test_from_imports_of_deferred_modules_load_when_called(packages, tmp_path):
    """``from heavy.plot import figure`` and ``from heavy import plot`` in the library: stand-ins
    that import the real module the first time they are used."""
    (tmp_path / "lib2.py").write_text("from heavy.plot import figure\nfrom heavy import plot\n")
    try:
        lib2 = import_deferring("lib2", ("heavy", "heavy.plot"), names={"heavy.plot": ("figure",)})
        assert packages == []
        assert lib2.figure() == "figure"  # called: the real heavy.plot runs
        assert packages == ["heavy", "heavy.plot"]
        assert lib2.plot.figure() == "figure" and packages == ["heavy", "heavy.plot"]
    finally:
        sys.modules.pop("lib2", None)


@pytest.mark.slow
def test_playback_module_imports_without_ipython_or_the_meshcat_server():
    """In a fresh process: the playback page's module leaves IPython, Tornado and PIL out; Meshcat's
    names from them still work."""
    code = textwrap.dedent("""
        import json, sys
        import paintopt.viz.playback
        before = sorted(m for m in ("IPython", "tornado", "PIL", "matplotlib", "meshcat.servers.zmqserver")
                        if m in sys.modules)
        import meshcat.visualizer as v
        html = type(v.HTML("<b>x</b>")).__name__
        print(json.dumps({"before": before, "html": html, "server": callable(v.start_zmq_server_as_subprocess)}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"before": [], "html": "HTML", "server": True}

"""The layers do not loop: the stages never import the drawing, application or benchmark layers,
and the drawing layer imports neither of the two above it. Every ``import`` statement counts,
inside functions and ``TYPE_CHECKING`` blocks too, relative ones resolved, and so does a module
path written as text (what ``importlib.import_module`` would be given)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "paintopt"

#: the stage packages and the top-level core modules (everything but the layers above and the CLI)
STAGES = ("scan", "coverage", "robot", "collision", "ik", "timing", "validate", "paint", "export", "place")
CORE_MODULES = ("pipeline.py", "problem.py", "types.py", "exceptions.py", "resources.py", "_arrays.py", "_stdio.py",
                "_proc.py", "_lazy.py", "_colormap.py", "_plugins.py", "__init__.py")
_MODULE_TEXT = re.compile(r"^paintopt(\.\w+)+(:\w+)?$")
#: layer -> the layers it must not import
FORBIDDEN = {"stages": ("viz", "app", "batch", "bench"), "viz": ("app", "batch", "bench"), "app": ("batch", "bench"),
             "batch": ("bench",)}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, root: Path = PACKAGE.parent) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in the file (``root``: the folder above the package);
    ``from a import b`` gives ``a.b`` too (b may be a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_TEXT.match(node.value):
            # a module named in text, as importlib.import_module or a registry's "module:Class" takes it
            out.append((node.lineno, node.value.partition(":")[0]))
    return out


def _layer_files(layer: str) -> list[Path]:
    if layer == "stages":
        files = [f for s in STAGES for f in sorted((PACKAGE / s).rglob("*.py"))]
        return files + [PACKAGE / m for m in CORE_MODULES]
    return sorted((PACKAGE / layer).rglob("*.py"))


def _hits(layer: str) -> list[str]:
    bad = []
    for f in _layer_files(layer):
        for line, mod in imported_modules(f):
            for upper in FORBIDDEN[layer]:
                if mod == f"paintopt.{upper}" or mod.startswith(f"paintopt.{upper}."):
                    bad.append(f"{f.relative_to(PACKAGE.parent)}:{line} imports {mod}")
    return sorted(set(bad))


def test_every_package_is_in_a_layer():
    on_disk = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert on_disk == {*STAGES, *FORBIDDEN["stages"]}
    modules = {p.name for p in PACKAGE.glob("*.py")}
    assert modules - set(CORE_MODULES) == {"cli.py"}


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_does_not_import_the_layers_above(layer):
    assert _layer_files(layer)
    assert _hits(layer) == []


def test_the_check_sees_imports_inside_functions_and_relative_ones(tmp_path):
    """The parser itself: a lazy import in a function, a TYPE_CHECKING one and a relative one are found."""
    pkg = tmp_path / "paintopt" / "coverage"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from paintopt.app.solve import write_outputs\n"
        "def f():\n    import paintopt.viz.plot_paint\n    from ..bench import run\n    return run\n"
        "def g():\n    import importlib\n    return importlib.import_module('paintopt.viz.playback')\n"
    )
    mods = {m for _, m in imported_modules(pkg / "mod.py", tmp_path)}
    assert {"paintopt.app.solve", "paintopt.viz.plot_paint", "paintopt.bench", "paintopt.bench.run",
            "paintopt.viz.playback"} <= mods

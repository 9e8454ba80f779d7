"""Tasks of a batch or a sweep: --set parsing, the grid, names, folders, content hashes."""

from __future__ import annotations

import itertools
import shutil

import numpy as np
import pytest

from paintopt.batch.tasks import (
    MAX_TASKS,
    BatchError,
    parse_set,
    problem_digest,
    problem_files,
    sweep_grid,
    sweep_name,
    unique_names,
)
from paintopt.exceptions import ProblemError
from paintopt.problem import PACKAGE_ROOT, load_problem

PROBLEMS = PACKAGE_ROOT / "problems"


def test_parse_set_lists_read_as_yaml_scalars():
    assert parse_set("spray.paint_speed=0.15,0.2,0.25") == ("spray.paint_speed", [0.15, 0.2, 0.25])
    assert parse_set("outputs.urscript=servoj,movel") == ("outputs.urscript", ["servoj", "movel"])
    key, vals = parse_set("coverage.keep_roll=true,false")
    assert vals == [True, False] and all(isinstance(v, bool) for v in vals)
    assert parse_set("ik.max_iter=10,20")[1] == [10, 20]


def test_parse_set_range_matches_linspace():
    key, vals = parse_set("coverage.overlap=0.3:0.5:5")
    assert key == "coverage.overlap"
    np.testing.assert_allclose(vals, np.linspace(0.3, 0.5, 5), rtol=0, atol=1e-12)
    assert vals[0] == 0.3 and vals[-1] == 0.5 and vals[1] == 0.35  # typed values, not 0.35000000000000003


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("spray.paint_speed", "expected KEY=VALUES"),
        ("paint_speed=0.1", "not a dotted key"),
        ("spray.paint speed=0.1", "not a dotted key"),
        ("spray.paint_speed=0.1,,0.2", "empty value"),
        ("spray.paint_speed=.nan", "not a finite number"),
        ("spray.paint_speed=0.1,.inf", "not a finite number"),
        ("spray.paint_speed=0.1:0.2:1", "2 <= n"),
        ("spray.paint_speed=0.1:0.2:5000", "2 <= n"),
        ("spray.paint_speed=0.1:nan:3", "not a finite number"),
        ("spray.paint_speed=a:0.2:3", "not a number"),
        ("spray.paint_speed=0.1,0.1", "listed twice"),
        ("spray.paint_speed={a: 1}", "not a single value"),
        ("spray.paint_speed=[1", "not a value"),
    ],
)
def test_parse_set_refuses(text, message):
    with pytest.raises(BatchError, match=message):
        parse_set(text)


def test_sweep_grid_is_the_product_first_key_slowest():
    grid = sweep_grid([("a.x", [1, 2]), ("b.y", ["u", "v", "w"])])
    assert grid == [{"a.x": a, "b.y": b} for a, b in itertools.product([1, 2], ["u", "v", "w"])]
    with pytest.raises(BatchError, match="given twice"):
        sweep_grid([("a.x", [1]), ("a.x", [2])])
    with pytest.raises(BatchError, match=f"at most {MAX_TASKS:,}"):
        sweep_grid([("a.x", list(range(200))), ("b.y", list(range(200)))])


def test_names():
    assert unique_names(["a", "b", "a", "a", "a-2"]) == ["a", "b", "a-2", "a-3", "a-2-2"]
    assert sweep_name("panel", {"spray.paint_speed": 0.2, "outputs.urscript": "movel"}) == \
        "panel__paint_speed=0.2__urscript=movel"
    assert sweep_name("panel", {"x.y": "a/b c"}) == "panel__y=a_b_c"


def test_problem_files(tmp_path):
    (tmp_path / "b.yaml").write_text("name: b\n")
    (tmp_path / "a.yml").write_text("name: a\n")
    (tmp_path / "notes.txt").write_text("x")
    one = tmp_path / "b.yaml"
    assert problem_files([tmp_path]) == [tmp_path / "a.yml", tmp_path / "b.yaml"]
    assert problem_files([one, tmp_path]) == [one, tmp_path / "a.yml"]  # b.yaml once
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BatchError, match="folder holds no problem file"):
        problem_files([empty])
    with pytest.raises(BatchError, match="no such problem file or folder"):
        problem_files([tmp_path / "missing.yaml"])


def test_load_problem_overrides_are_validated_like_the_file():
    base = load_problem(PROBLEMS / "flat_panel.yaml")
    p = load_problem(PROBLEMS / "flat_panel.yaml", {"spray.paint_speed": 0.123, "coverage.overlap": 0.45})
    assert p.spray.paint_speed == 0.123 and p.coverage.overlap == 0.45
    assert p.scene == base.scene and p.ik == base.ik
    with pytest.raises(ProblemError, match=r"spray\.paint_speed"):
        load_problem(PROBLEMS / "flat_panel.yaml", {"spray.paint_speed": -1.0})
    with pytest.raises(ProblemError, match=r"spray\.paint_sped"):
        load_problem(PROBLEMS / "flat_panel.yaml", {"spray.paint_sped": 0.2})
    with pytest.raises(ProblemError, match=r"name: holds .* not a mapping"):
        load_problem(PROBLEMS / "flat_panel.yaml", {"name.x": 1})


def test_digest_follows_settings_and_file_bytes(tmp_path):
    src = PROBLEMS / "mesh_part.yaml"  # names its mesh relative to its folder: parts/bracket.stl
    (tmp_path / "parts").mkdir()
    shutil.copy(PROBLEMS / "parts" / "bracket.stl", tmp_path / "parts" / "bracket.stl")
    copy = tmp_path / "copy.yaml"
    shutil.copy(src, copy)
    d0 = problem_digest(load_problem(src))
    assert problem_digest(load_problem(copy)) == d0  # another place, the same content
    assert problem_digest(load_problem(src, {"outputs.dir": str(tmp_path / "elsewhere")})) == d0
    assert problem_digest(load_problem(src, {"spray.paint_speed": 0.21})) != d0
    with open(tmp_path / "parts" / "bracket.stl", "ab") as f:
        f.write(b"\n")  # the same settings, other bytes in the mesh
    assert problem_digest(load_problem(copy)) != d0


def test_parse_set_keeps_on_and_off_as_words_and_a_bool_field_takes_them():
    from paintopt.problem import load_problem

    assert parse_set("spray.optimize=off,speed_profile") == ("spray.optimize", ["off", "speed_profile"])
    assert parse_set("outputs.plots=true,no") == ("outputs.plots", [True, "no"])
    p = load_problem(PROBLEMS / "flat_panel.yaml", {"spray.optimize": "off", "outputs.plots": "no"})
    assert p.spray.optimize == "off" and p.outputs.plots is False

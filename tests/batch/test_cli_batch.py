"""``paintopt batch`` / ``sweep`` refuse bad arguments with one line and exit 2, writing nothing."""

from __future__ import annotations

import pytest

from paintopt.cli import EXIT_BAD_INPUT, main
from tests.batch.conftest import PROBLEMS


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sweep", str(PROBLEMS / "flat_panel.yaml"), "--set", "spray.paint_speed=0.1,-0.2"], "spray.paint_speed"),
        (["sweep", str(PROBLEMS / "flat_panel.yaml"), "--set", "spray.paint_sped=0.1"], "spray.paint_sped"),
        (["sweep", str(PROBLEMS / "flat_panel.yaml"), "--set", "coverage.overlap=0.3:0.5:1"], "2 <= n"),
        (["sweep", str(PROBLEMS / "missing.yaml"), "--set", "spray.paint_speed=0.1"], "file not found"),
        (["batch", str(PROBLEMS / "missing.yaml")], "no such problem file or folder"),
        (["batch", str(PROBLEMS / "flat_panel.yaml"), "--address", "auto"], "--address is for --engine ray"),
    ],
    ids=["bad-value", "bad-key", "bad-range", "missing-problem", "missing-batch-input", "address-without-ray"],
)
def test_refused_before_anything_runs(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith(f"paintopt {argv[0]}: error:"), err
    assert not out.exists()


@pytest.mark.parametrize("flag", [["--timeout", "nan"], ["--timeout", "-1"], ["--workers", "0"], ["--workers", "x"]])
def test_bad_numbers(tmp_path, capsys, flag):
    with pytest.raises(SystemExit) as exc:
        main(["batch", str(PROBLEMS / "flat_panel.yaml"), *flag, "--out", str(tmp_path / "out")])
    assert exc.value.code == EXIT_BAD_INPUT
    assert flag[0] in capsys.readouterr().err
    assert not (tmp_path / "out").exists()

"""Output folders: never a user's folder, never a half-written one, never two writers at once."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from paintopt.exceptions import OutputDirError
from paintopt.export.folder import MARKER, OutputDir, atomic_output_dir, check_output_dir, clean_stale, read_manifest


def _tree(p: Path) -> list[str]:
    return sorted(str(x.relative_to(p)) for x in p.rglob("*"))


def test_new_folder_gets_a_manifest_of_its_files(tmp_path):
    with atomic_output_dir(tmp_path / "run", command="test") as d:
        (d / "a.txt").write_text("a")
        (d / "plots").mkdir()
        (d / "plots" / "b.png").write_bytes(b"b")
    m = read_manifest(tmp_path / "run")
    assert m is not None and m["files"] == ["a.txt", "plots/b.png"] and m["command"] == "test"
    assert m["state"] == "done"


def test_a_folder_of_the_users_files_is_never_replaced(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(OutputDirError, match="paintopt did not write"):
        with atomic_output_dir(mine) as d:
            (d / "report.json").write_text("{}")
    assert _tree(mine) == ["thesis.tex"]
    assert _tree(tmp_path) == ["mine", "mine/thesis.tex"]  # no temp folder, no lock file
    # not with --force either: force only covers paintopt outputs
    with pytest.raises(OutputDirError, match="paintopt did not write"):
        check_output_dir(mine, force=True)


def test_an_empty_folder_may_be_used(tmp_path):
    (tmp_path / "empty").mkdir()
    with atomic_output_dir(tmp_path / "empty") as d:
        (d / "x").write_text("x")
    assert _tree(tmp_path / "empty") == [MARKER, "x"]


def test_paintopt_output_with_foreign_files_needs_force(tmp_path):
    out = tmp_path / "run"
    with atomic_output_dir(out) as d:
        (d / "report.json").write_text("{}")
    (out / "my_notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match=r"my_notes\.txt.*--force"):
        check_output_dir(out)
    with atomic_output_dir(out, force=True) as d:
        (d / "report.json").write_text("{}")
    assert _tree(out) == [MARKER, "report.json"]


@pytest.mark.parametrize("which", ["cwd", "cwd_parent", "problem_dir", "problem_parent", "home", "root"])
def test_protected_folders_are_refused_even_with_force(tmp_path, monkeypatch, which):
    work = tmp_path / "a" / "work"
    probdir = tmp_path / "b" / "probs"
    home = tmp_path / "home"
    for d in (work, probdir, home):
        d.mkdir(parents=True)
    (probdir / "p.yaml").write_text("name: p\n")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(home))
    target = {"cwd": work, "cwd_parent": work.parent, "problem_dir": probdir, "problem_parent": probdir.parent,
              "home": home, "root": Path("/")}[which]
    with pytest.raises(OutputDirError, match="never writes its output there"):
        check_output_dir(target, problem_file=probdir / "p.yaml", force=True)
    for rel in (".", "..", ""):
        with pytest.raises(OutputDirError):
            check_output_dir(rel)
    assert (probdir / "p.yaml").read_text() == "name: p\n"


def test_symlink_as_output_is_refused_and_its_target_kept(tmp_path):
    target = tmp_path / "real"
    target.mkdir()
    (target / "data.bin").write_bytes(b"1")
    (tmp_path / "link").symlink_to(target)
    with pytest.raises(OutputDirError, match="symbolic link"):
        with atomic_output_dir(tmp_path / "link") as d:
            (d / "x").write_text("x")
    assert _tree(target) == ["data.bin"]


def test_merge_keeps_other_files_and_refuses_to_overwrite_a_foreign_one(tmp_path):
    out = tmp_path / "run"
    with atomic_output_dir(out) as d:
        (d / "report.json").write_text("1")
    (out / "mine.txt").write_text("keep")
    with atomic_output_dir(out, merge=True) as d:
        (d / "cloud.ply").write_text("c")
        (d / "report.json").write_text("2")
    assert _tree(out) == [MARKER, "cloud.ply", "mine.txt", "report.json"]
    assert (out / "mine.txt").read_text() == "keep" and (out / "report.json").read_text() == "2"
    assert set(read_manifest(out)["files"]) == {"cloud.ply", "report.json"}
    with pytest.raises(OutputDirError, match="mine.txt"):
        with atomic_output_dir(out, merge=True) as d:
            (d / "mine.txt").write_text("overwritten")
    assert (out / "mine.txt").read_text() == "keep"


def test_every_file_gets_the_same_mode(tmp_path):
    import tempfile

    with atomic_output_dir(tmp_path / "run") as d:
        fd, p = tempfile.mkstemp(dir=d)  # 0600, as a writer using mkstemp leaves it
        os.close(fd)
        os.rename(p, d / "toolpath.json")
        (d / "trajectory.csv").write_text("t")
        (d / "plots").mkdir(mode=0o700)
        (d / "plots" / "a.png").write_text("p")
    mask = os.umask(0)
    os.umask(mask)
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert {stat.S_IMODE(p.stat().st_mode) for p in files} == {0o666 & ~mask}
    assert stat.S_IMODE((tmp_path / "run" / "plots").stat().st_mode) == 0o777 & ~mask
    assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o777 & ~mask


def test_unwritable_places_are_refused_before_any_work(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputDirError, match="is a file"):
        check_output_dir(tmp_path / "f" / "run")
    with pytest.raises(OutputDirError, match="bytes long"):
        check_output_dir(tmp_path / ("x" * 300))
    with pytest.raises(OutputDirError, match="cannot"):
        check_output_dir("/proc/paintopt-no/run")
    with pytest.raises(OutputDirError, match="null byte"):
        check_output_dir(str(tmp_path / "a\x00b"))


# ----------------------------------------------------------------------------- processes

WRITER = textwrap.dedent("""
    import sys, time
    from paintopt.export.folder import atomic_output_dir
    from paintopt.exceptions import OutputDirError
    from paintopt.cli import _install_signal_handlers
    _install_signal_handlers()
    out, tag, hold = sys.argv[1], sys.argv[2], float(sys.argv[3])
    try:
        with atomic_output_dir(out) as d:
            for i in range(20):
                (d / f"part{i}.txt").write_text(tag * 1000)
            print("writing", flush=True)
            time.sleep(hold)
    except OutputDirError as exc:
        print("refused:", exc, flush=True)
        sys.exit(2)
""")


def _writer(tmp_path: Path, out: Path, tag: str, hold: float) -> subprocess.Popen:
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    return subprocess.Popen([sys.executable, str(script), str(out), tag, str(hold)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_writing(proc: subprocess.Popen) -> None:
    line = proc.stdout.readline()
    assert line.startswith("writing"), line + proc.stderr.read()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_while_writing_leaves_nothing(tmp_path, sig):
    out = tmp_path / "out" / "run"
    proc = _writer(tmp_path, out, "a", 30)
    _wait_writing(proc)
    assert any(p.name.startswith(".run.tmp-") for p in out.parent.iterdir())
    proc.send_signal(sig)
    proc.wait(timeout=20)
    assert proc.returncode != 0
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_a_killed_writers_temp_folder_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "run"
    proc = _writer(tmp_path, out, "a", 30)
    _wait_writing(proc)
    proc.kill()
    proc.wait(timeout=20)
    stale = [p for p in tmp_path.iterdir() if p.name.startswith(".run.")]
    assert stale, "SIGKILL leaves the temp folder (and lock file) behind"
    # a temp folder of a live process, and a look-alike folder of the user's, are kept
    live = tmp_path / f".run.tmp-{os.getpid()}-abcdefgh"
    live.mkdir()
    (live / MARKER).write_text(json.dumps({"kind": "paintopt-output", "files": [], "pid": os.getpid()}))
    lookalike = tmp_path / ".run.tmp-1-zzzzzzzz"
    lookalike.mkdir()
    (lookalike / "mine").write_text("x")
    with atomic_output_dir(out) as d:
        (d / "x").write_text("x")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["run", live.name, lookalike.name, "writer.py"])
    assert clean_stale(tmp_path) == []


def test_concurrent_writers_end_with_one_complete_output(tmp_path):
    out = tmp_path / "run"
    procs = [_writer(tmp_path, out, tag, 1.5) for tag in "abcd"]
    results = [(p, *p.communicate(timeout=60)) for p in procs]
    ok = [p for p, _, _ in results if p.returncode == 0]
    refused = [(p, o) for p, o, _ in results if p.returncode == 2]
    assert len(ok) >= 1 and len(ok) + len(refused) == 4, [(p.returncode, e) for p, _, e in results]
    for _, o in refused:
        assert "being written by another paintopt process" in o
    # one writer's whole output: 20 parts, all from the same writer
    texts = {(out / f"part{i}.txt").read_text() for i in range(20)}
    assert len(texts) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "writer.py"]


def test_lock_is_released_after_a_writer_finishes(tmp_path):
    out = tmp_path / "run"
    with OutputDir(out) as target:
        with pytest.raises(OutputDirError, match="being written"):
            with OutputDir(out):
                pass
        with target.write() as d:
            (d / "x").write_text("1")
    with atomic_output_dir(out) as d:
        (d / "x").write_text("2")
    assert (out / "x").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_solve_into_a_previous_solve_replaces_it(tmp_path):
    """Once written, a folder is paintopt's: the next run replaces it (the usual re-run)."""
    out = tmp_path / "run"
    for tag in ("1", "2"):
        with atomic_output_dir(out, command="solve") as d:
            (d / "report.json").write_text(tag)
        time.sleep(0.01)
    assert (out / "report.json").read_text() == "2"

"""Output folders that never lose a user's files and never show a half-written state.

Every folder paintopt writes holds a manifest, :data:`MARKER`, listing the files it wrote. An
existing folder is replaced (or, for the single-stage commands, added to) only when it is empty or
is a paintopt output holding nothing but the files its manifest lists; ``force`` also replaces a
paintopt output with foreign files in it. A folder without the manifest is never touched, and the
working folder, the problem's own folder, a parent of either, ``/`` and ``$HOME`` are never an
output folder at all.

Writing goes to a temporary folder ``.NAME.tmp-PID-XXXXXXXX`` beside the target, renamed into
place on success. A lock file ``.NAME.lock`` (``flock``, released by the kernel when the process
dies) lets one process at a time write a folder: the others fail at once with a clear error.
Temporary folders of processes that are gone (SIGKILL, power loss) are removed by the next run
into the same parent; for SIGTERM and SIGHUP the command line turns the signal into an exception,
so the usual clean-up runs.

Typical use::

    with OutputDir(out, problem_file=problem.source) as target:   # checks and locks, before the solve
        result = pipeline.run(problem)
        with target.write() as tmp:                                # tmp is renamed into place on success
            write_files(tmp)
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path

from paintopt._proc import process_alive, start_time
from paintopt.exceptions import OutputDirError

log = logging.getLogger(__name__)

#: The manifest every paintopt output folder holds.
MARKER = ".paintopt-output.json"
_MARKER_KIND = "paintopt-output"
_TMP_RE = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<pid>\d+)-[A-Za-z0-9_]{8}$")
#: Longest folder name [bytes] left after the ``.NAME.tmp-PID-XXXXXXXX`` decoration fits in 255.
MAX_NAME_BYTES = 200


# ----------------------------------------------------------------------------- process identity


# ----------------------------------------------------------------------------- manifest


def read_manifest(folder: Path) -> dict | None:
    """The manifest of ``folder`` if it is a paintopt output (else None)."""
    try:
        data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("kind") != _MARKER_KIND or not isinstance(data.get("files"), list):
        return None
    return data


def _write_manifest(folder: Path, files: Iterable[str], *, state: str, command: str | None) -> None:
    from paintopt import __version__

    data = {
        "kind": _MARKER_KIND,
        "paintopt": __version__,
        "state": state,
        "pid": os.getpid(),
        "pid_start": start_time(os.getpid()),
        "written": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "files": sorted(set(files)),
    }
    (folder / MARKER).write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def _tree_files(folder: Path) -> list[str]:
    """Relative paths of every file (and link) under ``folder``, folders left out."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [str(rel / f) if str(rel) != "." else f for f in files]
        out += [str(rel / d) if str(rel) != "." else d for d in dirs if (Path(root) / d).is_symlink()]
    return [f for f in out if f != MARKER]


def foreign_files(folder: Path) -> list[str] | None:
    """Files in ``folder`` that its manifest does not list; None if it is no paintopt output."""
    manifest = read_manifest(folder)
    if manifest is None:
        return None
    listed = set(manifest["files"])
    return sorted(f for f in _tree_files(folder) if f not in listed)


# ----------------------------------------------------------------------------- checks


def protected_folders(problem_file: Path | str | None = None) -> list[Path]:
    """Folders that are never an output folder: ``/``, ``$HOME``, the working folder, the
    problem's folder (a parent of the last two is refused too, see :func:`check_output_dir`)."""
    out = [Path("/"), Path.home().resolve(), Path.cwd().resolve()]
    if problem_file is not None:
        out.append(Path(problem_file).resolve().parent)
    return out


def _describe(p: Path, problem_file: Path | str | None) -> str:
    cwd = Path.cwd().resolve()
    names = []
    if p == Path("/"):
        names.append("the root folder")
    if p == Path.home().resolve():
        names.append("your home folder")
    if p == cwd:
        names.append("the working folder")
    elif cwd.is_relative_to(p):
        names.append("a parent of the working folder")
    if problem_file is not None:
        pd = Path(problem_file).resolve().parent
        if p == pd:
            names.append("the problem file's folder")
        elif pd.is_relative_to(p):
            names.append("a parent of the problem file's folder")
    return " and ".join(dict.fromkeys(names)) or "a protected folder"


def check_output_dir(
    out: Path | str, *, problem_file: Path | str | None = None, force: bool = False, merge: bool = False
) -> Path:
    """Check that ``out`` may be written as an output folder, before any work is done.

    Args:
        out: the folder asked for (``--out`` or ``outputs.dir``).
        problem_file: the problem file, whose folder (and its parents) is protected.
        force: also replace a paintopt output that holds files paintopt did not write.
        merge: files will be added to an existing output rather than replacing it.

    Returns:
        the absolute folder (symbolic links in its parents resolved).

    Raises:
        OutputDirError: naming the folder and why it may not be written.
    """
    raw = str(out)
    if not raw.strip():
        raise OutputDirError(raw, "is empty: give a folder")
    if "\x00" in raw:
        raise OutputDirError(raw.replace("\x00", "\\0"), "contains a null byte")
    given = Path(raw).expanduser()
    given = given if given.is_absolute() else Path.cwd() / given
    if given.name in ("", ".", ".."):
        given = Path(os.path.normpath(given))
    for part in given.parts:
        if len(os.fsencode(part)) > 255:
            raise OutputDirError(given, f"a path component is {len(os.fsencode(part))} bytes long (at most 255)")
    if len(os.fsencode(str(given))) > 4000:
        raise OutputDirError(given, "the path is longer than 4000 bytes")
    if given.is_symlink():
        raise OutputDirError(given, "is a symbolic link; give the folder it points to, or another folder")
    try:
        final = given.parent.resolve(strict=False) / given.name if given.name else given.resolve()
    except (RuntimeError, OSError) as exc:  # a symlink loop among the parents
        raise OutputDirError(given, f"cannot be resolved: {exc}") from None
    if len(os.fsencode(final.name)) > MAX_NAME_BYTES:
        raise OutputDirError(
            final, f"the folder name is {len(os.fsencode(final.name))} bytes long (at most {MAX_NAME_BYTES})"
        )
    for p in protected_folders(problem_file):
        if final == p or (p != Path("/") and p.is_relative_to(final)) or final == Path("/"):
            raise OutputDirError(final, f"is {_describe(final, problem_file)}; paintopt never writes its output there")
    if final.exists() or final.is_symlink():
        if not final.is_dir():
            raise OutputDirError(final, "exists and is not a folder")
        try:
            entries = os.listdir(final)
        except OSError as exc:
            raise OutputDirError(final, f"cannot be read: {exc.strerror}") from None
        if entries:
            extra = foreign_files(final)
            if extra is None:
                raise OutputDirError(
                    final, f"holds files paintopt did not write (no {MARKER}); choose another folder or empty it"
                )
            if extra and not force and not merge:
                shown = ", ".join(extra[:3]) + (f" and {len(extra) - 3} more" if len(extra) > 3 else "")
                raise OutputDirError(
                    final, f"is a paintopt output but also holds files paintopt did not write ({shown}); "
                    "move them away, or pass --force to replace the folder with them"
                )
    _check_writable(final)
    return final


def _check_writable(final: Path) -> None:
    """Walk up to the first existing ancestor; it must be a folder paintopt can create in."""
    anc = final.parent
    while not anc.exists():
        if anc.is_symlink():
            raise OutputDirError(final, f"{anc} is a dangling symbolic link")
        if anc == anc.parent:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise OutputDirError(final, f"{anc} is a file, not a folder")
    try:
        probe = tempfile.mkdtemp(prefix=".paintopt-probe-", dir=anc)
        os.rmdir(probe)
    except OSError as exc:
        raise OutputDirError(final, f"cannot create files in {anc}: {exc.strerror or exc}") from None


# ----------------------------------------------------------------------------- clean-up


def clean_stale(parent: Path) -> list[Path]:
    """Remove the temporary folders paintopt left in ``parent`` from processes that are gone.

    Only folders named ``.NAME.tmp-PID-XXXXXXXX`` / ``.NAME.old-PID-XXXXXXXX`` whose manifest
    says a paintopt process (by pid and start time) wrote them, and that process is gone."""
    removed: list[Path] = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_RE.match(e.name)
        if not m or not e.is_dir(follow_symlinks=False):
            continue
        manifest = read_manifest(Path(e.path))
        if manifest is None or manifest.get("pid") != int(m["pid"]):
            continue
        if process_alive(int(m["pid"]), manifest.get("pid_start")):
            continue
        shutil.rmtree(e.path, ignore_errors=True)
        removed.append(Path(e.path))
        log.info("removed %s, left by a paintopt process that is gone", e.path)
    for e in entries:
        if e.name.startswith(".") and e.name.endswith(".lock") and e.is_file(follow_symlinks=False):
            if _Lock.remove_if_stale(Path(e.path)):
                removed.append(Path(e.path))
    return removed


# ----------------------------------------------------------------------------- lock


class _Lock:
    """An exclusive, non-blocking ``flock`` on ``.NAME.lock`` beside the folder."""

    def __init__(self, final: Path) -> None:
        self.path = final.parent / f".{final.name}.lock"
        self.fd: int | None = None

    def acquire(self, final: Path) -> None:
        for _ in range(20):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    holder = self._holder()
                    raise OutputDirError(
                        final,
                        f"is being written by another paintopt process{holder}; wait for it or choose another folder",
                    ) from None
                raise
            # the file may have been unlinked by its last holder between open and flock
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self.fd = fd
                return
            os.close(fd)
        raise OutputDirError(final, "could not take its lock file (it kept changing)")

    @staticmethod
    def remove_if_stale(path: Path) -> bool:
        """Unlink a lock file that no process holds and whose writer (its pid) is gone."""
        try:
            pid_text = path.read_text().strip()
        except OSError:
            return False
        if not pid_text.isdigit() or process_alive(int(pid_text)):
            return False
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                os.unlink(path)
                return True
        except FileNotFoundError:
            pass
        finally:
            os.close(fd)
        return False

    def _holder(self) -> str:
        try:
            pid = self.path.read_text().strip()
        except OSError:
            return ""
        return f" (pid {pid})" if pid.isdigit() else ""

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        os.close(self.fd)
        self.fd = None


# ----------------------------------------------------------------------------- the folder


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: Path | str, text: str) -> Path:
    """Write one file so that a reader sees the old file or the whole new one, never a part
    (a temporary file beside it, renamed over it; mode as a plain write would give)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _normalise_modes(folder: Path) -> None:
    """Give every file and folder the modes a plain ``open()``/``mkdir`` would (umask applied):
    some writers use ``mkstemp``/``mkdtemp``, which create 0600/0700."""
    mask = _umask()
    os.chmod(folder, 0o777 & ~mask)
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            p = os.path.join(root, d)
            if not os.path.islink(p):
                os.chmod(p, 0o777 & ~mask)
        for f in files:
            p = os.path.join(root, f)
            if not os.path.islink(p):
                os.chmod(p, 0o666 & ~mask)


class OutputDir:
    """One output folder, checked and locked for the time a command works on it.

    Args:
        out: the folder.
        problem_file: the problem file (its folder and the folder's parents are protected).
        force: replace a paintopt output even if it holds files paintopt did not write.
        merge: :meth:`write` adds its files to an existing output instead of replacing it.
        command: recorded in the manifest (e.g. ``"solve"``).

    Raises (on entering):
        OutputDirError: the folder may not be written (see :func:`check_output_dir`), or another
            process is writing it.
    """

    def __init__(
        self,
        out: Path | str,
        *,
        problem_file: Path | str | None = None,
        force: bool = False,
        merge: bool = False,
        command: str | None = None,
    ) -> None:
        self.problem_file = problem_file
        self.force = force
        self.merge = merge
        self.command = command
        self.path = check_output_dir(out, problem_file=problem_file, force=force, merge=merge)
        self._lock = _Lock(self.path)
        self._created: list[Path] = []

    def __enter__(self) -> "OutputDir":
        missing = []
        anc = self.path.parent
        while not anc.exists():
            missing.append(anc)
            anc = anc.parent
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputDirError(self.path, f"cannot create {self.path.parent}: {exc.strerror or exc}") from None
        self._created = missing
        try:
            self._lock.acquire(self.path)
        except BaseException:
            self._remove_created_parents()
            raise
        clean_stale(self.path.parent)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._lock.release()
        if exc_type is not None:
            self._remove_created_parents()

    def _remove_created_parents(self) -> None:
        for p in self._created:  # innermost first; only folders this run created, only if still empty
            try:
                p.rmdir()
            except OSError:
                break
        self._created = []

    @contextmanager
    def write(self) -> Iterator[Path]:
        """Yield a temporary folder; on success it becomes (or, with ``merge``, is moved into) the
        output folder; on any exception it is removed and the output folder stays as it was."""
        if self._lock.fd is None:
            raise RuntimeError("OutputDir.write() outside its with-block")
        final = self.path
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-{os.getpid()}-", dir=final.parent))
        try:
            _write_manifest(tmp, [], state="writing", command=self.command)
            yield tmp
            self._commit(tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _commit(self, tmp: Path) -> None:
        final = self.path
        written = _tree_files(tmp)
        # re-check: the folder may have changed while the command worked
        check_output_dir(final, problem_file=self.problem_file, force=self.force, merge=self.merge)
        if self.merge and final.is_dir() and os.listdir(final):
            old = read_manifest(final)
            listed = set(old["files"]) if old else set()
            clash = [f for f in written if (final / f).exists() and f not in listed]
            if clash and not self.force:
                raise OutputDirError(final, f"holds {clash[0]}, which paintopt did not write; "
                                     "move it away, or pass --force to overwrite it")
            _write_manifest(tmp, listed | set(written), state="done", command=self.command)
            _normalise_modes(tmp)
            for f in sorted(written, key=lambda s: s.count("/")):
                src, dst = tmp / f, final / f
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
            os.replace(tmp / MARKER, final / MARKER)  # modes were set in tmp: os.replace keeps them
            shutil.rmtree(tmp, ignore_errors=True)
            log.info("wrote into %s", final)
            return
        _write_manifest(tmp, written, state="done", command=self.command)
        _normalise_modes(tmp)
        backup = None
        if final.exists():
            backup = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-{os.getpid()}-", dir=final.parent))
            _write_manifest(backup, [], state="writing", command=self.command)
            os.replace(final, backup / final.name)
        try:
            os.rename(tmp, final)
        except BaseException:
            if backup is not None:
                os.replace(backup / final.name, final)
                shutil.rmtree(backup, ignore_errors=True)
            raise
        if backup is not None:
            shutil.rmtree(backup, ignore_errors=True)
        log.info("wrote %s", final)


@contextmanager
def atomic_output_dir(
    final_dir: Path | str,
    *,
    merge: bool = False,
    force: bool = False,
    problem_file: Path | str | None = None,
    command: str | None = None,
) -> Iterator[Path]:
    """Check, lock and write ``final_dir`` in one step (see :class:`OutputDir`).

    Yields the temporary folder to write into; on success it replaces ``final_dir`` (or with
    ``merge`` its files are moved into it), on an exception nothing changes.
    """
    with OutputDir(final_dir, problem_file=problem_file, force=force, merge=merge, command=command) as target:
        with target.write() as tmp:
            yield tmp


def record_files(folder: Path | str, files: Iterable[Path | str], *, command: str | None = None) -> None:
    """Add ``files`` (inside ``folder``) to its manifest, creating it: for writers that fill a
    folder over a long run (``paintopt bench``) after :func:`check_output_dir` with ``merge``."""
    folder = Path(folder)
    old = read_manifest(folder)
    names = set(old["files"]) if old else set()
    names |= {str(Path(f).resolve().relative_to(folder.resolve())) for f in files}
    _write_manifest(folder, names, state="done", command=command)

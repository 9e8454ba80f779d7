"""Atomic output folders: a failed run leaves no half-written folder behind."""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from paintopt.exceptions import PaintoptError

log = logging.getLogger(__name__)


@contextmanager
def atomic_output_dir(final_dir: Path | str, *, merge: bool = False) -> Iterator[Path]:
    """Write into a temporary folder beside ``final_dir``; rename it into place on success.

    On an exception the temporary folder is removed and the exception propagates, so
    ``final_dir`` is untouched (an existing one is kept as it was). On success an existing
    ``final_dir`` is replaced (renamed away, then removed), or with ``merge`` only the files
    written are moved into it (single-stage commands that add to a solve's folder).

    Yields:
        the temporary folder to write into.
    """
    final = Path(final_dir).expanduser().resolve()
    if final.exists() and not final.is_dir():
        raise PaintoptError(f"output folder {final} exists and is not a folder")
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if merge and final.exists():
        for f in tmp.iterdir():
            os.replace(f, final / f.name)
        shutil.rmtree(tmp, ignore_errors=True)
        log.info("wrote into %s", final)
        return
    backup = None
    if final.exists():
        backup = final.parent / f".{final.name}.old-{uuid.uuid4().hex[:8]}"
        os.rename(final, backup)
    try:
        os.rename(tmp, final)
    except BaseException:
        if backup is not None:
            os.rename(backup, final)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if backup is not None:
        shutil.rmtree(backup, ignore_errors=True)
    log.info("wrote %s", final)

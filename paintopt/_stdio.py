"""Keep C libraries' own messages (Open3D's PLY reader, urdfdom) off the user's terminal.

Those libraries write to file descriptor 2 directly, ahead of paintopt's one-line error; the
text is caught in a temporary file and logged at debug level instead (``paintopt -v`` shows it).
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


@contextmanager
def native_stderr_to_log(what: str) -> Iterator[None]:
    """Redirect fd 2 while a native call runs; log what it wrote (at debug level) afterwards."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, ValueError, OSError):  # no real stderr (e.g. pytest capture): nothing to hide
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), fd)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            text = sink.read(1 << 16).decode("utf-8", errors="replace").strip()
            if text:
                log.debug("%s wrote: %s", what, text)

"""A task in a process of its own: ``python -m paintopt.batch.worker SPEC.json ROW.json``.

The ``local`` engine starts one per task, so a task that hangs or crashes is killed or lost alone.
SIGTERM unwinds like Ctrl-C, so the task's temporary output folder is removed.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
from pathlib import Path


class _Terminated(BaseException):
    pass


def _on_term(signum: int, frame: object) -> None:
    raise _Terminated(signum)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m paintopt.batch.worker SPEC.json ROW.json", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _on_term)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    logging.captureWarnings(True)
    logging.getLogger("py.warnings").setLevel(logging.ERROR)
    from paintopt.batch.run import run_task

    spec = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
    try:
        row = run_task(spec)
    except _Terminated:
        return 143
    tmp = Path(argv[1] + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(row, default=str), encoding="utf-8")
    os.replace(tmp, argv[1])
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))

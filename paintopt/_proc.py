"""Facts about processes from /proc (Linux): is a pid alive, its start time, this process's memory."""

from __future__ import annotations

import os
from pathlib import Path


def start_time(pid: int) -> str | None:
    """Kernel start time of ``pid`` (field 22 of /proc/PID/stat), to tell a reused pid apart."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[19]


def process_alive(pid: int, start: str | None = None) -> bool:
    """``pid`` runs (not a zombie, ended but not yet reaped) and, with ``start``, is the process
    that started then (not another that reuses its pid)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()
    except OSError:
        return True
    if fields and fields[0] == "Z":
        return False
    return start is None or len(fields) < 20 or fields[19] == start


def _status_mb(key: str) -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def rss_now_mb() -> float:
    """Current resident set of this process [MB] from /proc/self/status (NaN if unavailable)."""
    return _status_mb("VmRSS")


def peak_rss_mb() -> float:
    """High-water mark of this process's resident set since its exec [MB] (VmHWM; NaN if unavailable)."""
    return _status_mb("VmHWM")

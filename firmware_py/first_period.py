"""When a process ran its first control period, for the start-up benchmark (bench_startup.py).

With AFTC_MARK_FIRST_PERIOD=1 in its environment, a process writes one line to stderr the
first time `mark(what)` is called: ``AFTC_FIRST_PERIOD <what> <s>``, s the seconds since the
process was created (Linux: /proc/self/stat's start time against /proc/uptime, in 10 ms
steps), so the interpreter's own start and every import count. Otherwise `mark` does nothing.
"""
from __future__ import annotations

import os
import sys

_ON = os.environ.get("AFTC_MARK_FIRST_PERIOD") == "1"
_marked: set[str] = set()


def mark(what: str) -> None:
    if not _ON or what in _marked:
        return
    _marked.add(what)
    sys.stderr.write(f"AFTC_FIRST_PERIOD {what} {since_start():.3f}\n")
    sys.stderr.flush()


def since_start() -> float:
    """Seconds since this process was created (NaN where /proc cannot say)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])     # field 22, starttime
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")

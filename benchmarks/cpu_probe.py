"""CPU of processes from /proc (utime + stime), for the cell benchmarks."""

from __future__ import annotations

import os
import time

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK


def cpu_share(pids: dict[str, int], seconds: float) -> dict[str, float]:
    """Share of one core (0..1 per core) each process used over the next `seconds`."""
    t0 = {k: cpu_seconds(p) for k, p in pids.items()}
    w0 = time.monotonic()
    time.sleep(seconds)
    w = time.monotonic() - w0
    return {k: (cpu_seconds(p) - t0[k]) / w for k, p in pids.items()}

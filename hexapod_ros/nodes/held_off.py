"""Who held a real-time loop off: the stacks of every thread, written once when the loop has not ticked in time.

joint_driver_linuxcnc's bridge must write LinuxCNC's stream every few milliseconds; when it is held off for
most of its stream lead, the log should say who held it (another thread inside a blocking call that keeps
the GIL, a stalled process). faulthandler's timer dump did this from a C thread that reads the other
threads' frames without the GIL, and that is not safe: the driver died of a SIGSEGV inside such a dump
while a profiler held it off (a frame freed under the reader). This watch takes the stacks with
sys._current_frames(), holding the GIL: it writes them as soon as it can run, so it shows the threads as
they are when the hold ends, which is where a blocking call still is; and it never crashes the driver.

The loop calls tick(armed) every wake-up; the watch's thread checks every `period` s and writes one report
per episode (an episode ends at the next tick), at most one every `min_interval` s.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable

from hexapod_ros.core.errors import ConfigurationError


class HeldOffWatch:
    """Reports a loop that has not ticked within `limit` s while armed (see the module text)."""

    def __init__(self, name: str, limit: float, write: Callable[[str], object] | None = None,
                 period: float | None = None, min_interval: float = 10.0) -> None:
        if not limit > 0:
            raise ConfigurationError(f"held-off watch {name}: limit must be a positive number of seconds, got {limit!r}")
        self.name, self.limit, self.min_interval = name, float(limit), float(min_interval)
        self.period = float(period) if period is not None else max(self.limit / 4.0, 0.005)
        self._write = write if write is not None else sys.stderr.write
        self._last = time.monotonic()
        self._armed = False
        self._episode_reported = False
        self._last_report = -float("inf")
        self._loop_thread: int | None = None
        self.reports = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{name}-held-off-watch", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def tick(self, armed: bool) -> None:
        """The loop's wake-up: it ran now; `armed`: a hold-off from now on is worth a report."""
        self._last = time.monotonic()
        self._armed = armed
        self._episode_reported = False
        self._loop_thread = threading.get_ident()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            now = time.monotonic()
            late = now - self._last
            if (not self._armed or self._episode_reported or late <= self.limit
                    or now - self._last_report < self.min_interval):
                continue
            self._episode_reported = True
            self._last_report = now
            self.reports += 1
            self._write(self._report(late))

    def _report(self, late: float) -> str:
        names = {t.ident: t.name for t in threading.enumerate()}
        me = threading.get_ident()
        lines = [f"{self.name}: held off {late * 1e3:.0f} ms (more than {self.limit * 1e3:.0f} ms); the threads now:\n"]
        for ident, frame in sys._current_frames().items():
            if ident == me:
                continue
            mark = " (the loop)" if ident == self._loop_thread else ""
            lines.append(f"Thread {names.get(ident, '?')}{mark}:\n")
            lines.extend(traceback.format_stack(frame))
        return "".join(lines)

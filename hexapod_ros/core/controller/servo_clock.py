"""The driver's reading of a controller's servo clock: when the sample with index 0 is commanded.

A streaming driver (joint_driver_linuxcnc) hands the controller one sample per servo period and has to know
when each will be commanded, so that a sample computed for time t is commanded at t. It reads the stream's
consumption every wake-up; each reading gives an estimate of the anchor (the time of sample 0), to within
the reading's own uncertainty (about one period).

On a kernel without PREEMPT_RT the controller's servo thread can be descheduled for milliseconds; LinuxCNC
then runs the late periods back to back and is on time again. A reading in between is off by the stall.
Following it would step the trajectory's clock, and with it the legs (by the velocity times the offset:
0.14 mm for a 3 ms step at 47 mm/s). So:

* a reading within `tolerance` of the anchor is followed, smoothed (`gain`), when it was read cleanly (the
  reader was not descheduled across it);
* a reading further off is a late servo thread: counted, its offset recorded as timing error, never followed;
* only an offset that persists over `persist` readings, and agrees with itself within a period, moves the
  anchor (the controller lost periods or was restarted), and only while the legs are at rest.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ServoClock:
    """The anchor (s, the driver's clock) of a stream of samples `period` s apart."""

    period: float
    tolerance_periods: float = 3.0
    gain: float = 0.02
    persist: int = 20
    anchor: float | None = None
    late_readings: int = 0  # readings more than the tolerance off (a late servo thread)
    reanchorings: int = 0  # anchor moves after a persistent offset, at rest
    timing: deque[float] = field(default_factory=lambda: deque(maxlen=2000))  # s: reading minus anchor
    _late: deque[float] = field(default_factory=deque)

    def reset(self) -> None:
        """Forget the anchor (the next reading sets it): after the controller was switched on again."""
        self.anchor = None
        self._late.clear()

    def reading(self, estimate: float, clean: bool, at_rest: bool) -> float:
        """One reading of the anchor (s); `clean`: read without being descheduled across it; `at_rest`: no leg
        moves and none is about to. Returns the anchor to use for the samples written now."""
        if self.anchor is None:
            self.anchor = estimate
            self._late.clear()
            return estimate
        dev = estimate - self.anchor
        if abs(dev) <= self.tolerance_periods * self.period:
            self._late.clear()
            if clean:
                self.anchor += self.gain * dev
                self.timing.append(estimate - self.anchor)
            return self.anchor
        self.late_readings += 1
        self._late.append(dev)
        while len(self._late) > self.persist:
            self._late.popleft()
        if clean:
            self.timing.append(dev)
        if at_rest and len(self._late) == self.persist and float(np.ptp(np.array(self._late))) < self.period:
            self.reanchorings += 1
            self.anchor = estimate
            self._late.clear()
        return self.anchor

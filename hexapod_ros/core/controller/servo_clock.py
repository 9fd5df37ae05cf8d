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
  anchor (the controller lost periods or was restarted), and only while the legs are at rest;
* while the legs move, the samples' times never step with the anchor (`sample_times`): a smoothed reading
  moves the anchor by up to gain x 3 periods (10 us is typical), and new samples placed on it at once stepped
  the legs by v x that (0.24 um at 24 mm/s), which the drives saw as acceleration spikes of 0.15-0.18 m/s^2
  every few wake-ups at constant speed (issue 36 §1.3: added to a stop's deceleration they passed the leg
  limit). The samples' clock slews to the anchor instead, by `slew_gain` of the offset per period and at most
  `max_slew` s per period (100 ppm): a step of the anchor becomes a change of speed of at most
  v x max_slew / period (5e-6 m/s at 50 mm/s, spread over many periods).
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
    #: s: reading minus anchor, of the readings while the legs move or are about to (the samples' timing matters
    #: then; at rest the driver reads the clock less often, and a hold-off there would fill the statistics for long)
    timing: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    slew_gain: float = 0.01  # the share of the samples' clock offset taken out per period while moving
    max_slew: float = 1e-7  # s per period: the fastest the samples' clock slews (100 ppm of a 1 ms period)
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
                if not at_rest:
                    self.timing.append(estimate - self.anchor)
            return self.anchor
        self.late_readings += 1
        self._late.append(dev)
        while len(self._late) > self.persist:
            self._late.popleft()
        if clean and not at_rest:
            self.timing.append(dev)
        if at_rest and len(self._late) == self.persist and float(np.ptp(np.array(self._late))) < self.period:
            self.reanchorings += 1
            self.anchor = estimate
            self._late.clear()
        return self.anchor

    def sample_times(self, first: int, n: int, previous: float | None) -> np.ndarray:
        """The times (n,), s, of samples first .. first + n - 1 on the anchor (which must be set).

        previous: the time of sample first - 1 while the legs move (the samples' clock then slews to the
        anchor, never stepping: see the module text), or None at rest or at a stream's start (the samples
        are placed on the anchor itself: nothing moves, a step of the clock moves nothing)."""
        assert self.anchor is not None
        target = self.anchor + self.period * np.arange(first, first + n, dtype=np.float64)
        if previous is None or n == 0:
            return target
        # E_j: the offset (the anchor's time of sample first + j - 1 minus its time) before sample first + j is
        # placed; each sample takes out c = clip(slew_gain x E, +-max_slew): E_{j+1} = E_j - c_j, and the time of
        # sample first + j is previous + (j + 1) T + E_0 - E_{j+1}. Closed form: max_slew per period while
        # slew_gain x |E| exceeds it, then geometric
        e0 = float(target[0] - self.period - previous)
        mag, sign, cap, g = abs(e0), float(np.sign(e0)), self.max_slew, self.slew_gain
        clipped = max(0, int(np.ceil((mag - cap / g) / cap))) if mag * g > cap else 0
        j = np.arange(1, n + 1, dtype=np.float64)
        e_m = mag - clipped * cap
        e = np.where(j <= clipped, mag - j * cap, e_m * (1.0 - g) ** np.maximum(j - clipped, 0.0))
        out: np.ndarray = previous + self.period * j + sign * (mag - e)
        return out

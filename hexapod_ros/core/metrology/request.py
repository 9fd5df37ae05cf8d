"""A measurement on request: named targets asked of a tracker source, answered target by target.

Every source answers the same way (core of the ingester's /tracker/measure): the simulated tracker at once,
a T2SA client command by command, a stream adapter line by line, an operator by importing an export. Each
target ends arrived (a point), failed (why) or timed out; the request is done when none is pending. Thread
safe: answers come from the source's thread, the service waits in its own.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.types import FloatArray


@dataclass(frozen=True)
class TargetOutcome:
    name: str
    point: FloatArray | None  # (3,) m, tracker frame; None when failed
    covariance: FloatArray | None  # (3, 3) m^2 as the source gave it (an export's uncertainties), None: the model's
    error: str  # "" when arrived
    stamp: float | None = None  # s, the source's time of the measurement (None: the time it arrived)
    shots: int = 1
    note: str = ""  # the source's remark (retries, busy waits)

    @property
    def ok(self) -> bool:
        return self.point is not None


class MeasurementRequest:
    """The targets `names` (unique, in order), `repeats` shots each, due `timeout` s from now."""

    def __init__(self, request_id: int, names: list[str], repeats: int, timeout: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if len(set(names)) != len(names):
            raise RequestError(f"names: a target named twice in one request: {names}")
        self.request_id = request_id
        self.names = list(names)
        self.repeats = max(1, int(repeats))
        self.timeout = float(timeout)
        self._clock = clock
        self.started = clock()
        self.deadline = self.started + self.timeout
        self._cond = threading.Condition()
        self._out: dict[str, TargetOutcome] = {}
        self.aborted = ""

    # ---------------------------------------------------------------- answers (any thread)
    def offer(self, name: str, point: FloatArray, covariance: FloatArray | None = None, stamp: float | None = None,
              shots: int = 1, note: str = "") -> bool:
        """A point for `name`: True when the target was pending (it is now arrived)."""
        p = np.asarray(point, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            self.fail(name, f"non-finite point {p.tolist()}")
            return False  # not taken as a point: the target failed
        with self._cond:
            if name not in self.names or name in self._out or self.aborted:
                return False
            self._out[name] = TargetOutcome(name, p, covariance, "", stamp, shots, note)
            self._cond.notify_all()
            return True

    def fail(self, name: str, why: str) -> bool:
        with self._cond:
            if name not in self.names or name in self._out:
                return False
            self._out[name] = TargetOutcome(name, None, None, why or "failed")
            self._cond.notify_all()
            return True

    def again(self, name: str) -> bool:
        """Measure `name` again: its outcome is dropped and it is pending (True when it had one)."""
        with self._cond:
            if name not in self.names or self.aborted:
                return False
            return self._out.pop(name, None) is not None

    def abort(self, why: str) -> list[str]:
        """Every pending target fails with `why`; returns them."""
        with self._cond:
            self.aborted = why or "aborted"
            left = [n for n in self.names if n not in self._out]
            for n in left:
                self._out[n] = TargetOutcome(n, None, None, self.aborted)
            self._cond.notify_all()
            return left

    # ---------------------------------------------------------------- the waiting side
    def pending(self) -> list[str]:
        with self._cond:
            return [n for n in self.names if n not in self._out]

    def done(self) -> bool:
        return not self.pending()

    def wait(self, timeout: float | None = None) -> bool:
        """Until done, the deadline or `timeout` s; True when done."""
        end = self.deadline if timeout is None else min(self.deadline, self._clock() + timeout)
        with self._cond:
            while any(n not in self._out for n in self.names):
                left = end - self._clock()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.5))
            return True

    def outcomes(self) -> list[TargetOutcome]:
        """One per target, in order; a target still pending has timed out."""
        with self._cond:
            waited = self._clock() - self.started
            return [self._out.get(n) or TargetOutcome(n, None, None, f"timed out: no measurement in {waited:.1f} s "
                                                                       f"(timeout {self.timeout:g} s)")
                    for n in self.names]

"""One jog, streamed: the jog profile (core.console.jog) along the path the guard checked, as time-stamped setpoints
on a fixed time grid, on a thread of its own. Without ROS: the console injects how a setpoint is published, the
node's clock, what it says to the operator, and (in tests) the monotonic clock and the sleep."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.console.jog import JogAxis, JogProfile, jog_poses
from hexapod_ros.core.types import FloatArray


@dataclass
class JogClock:
    """What a jog runs on: `stamp()` the node clock now (s, what setpoints are stamped on), `monotonic()` and
    `sleep(s)` the wall time its grid is paced by."""

    stamp: Callable[[], float]
    monotonic: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep


@dataclass
class JogRun:
    """One jog: `publish(position (3,), rotation (3, 3), stamp s)` sends a setpoint; `say(text, level)` tells the
    operator. `limit` is how far the guard allows (<= asked), `reason` why not further."""

    axis: JogAxis
    p0: FloatArray
    r0: FloatArray
    profile: JogProfile
    sign: float
    limit: float
    asked: float
    reason: str
    label: str
    unit: str
    scale: float  # to the unit shown (1e3 mm/m, or 180/pi deg/rad)
    publish: Callable[[FloatArray, FloatArray, float], None]
    say: Callable[[str, str], None]
    clock: JogClock
    stream_rate: float  # Hz
    lead: float  # s each setpoint is stamped ahead
    s: float = 0.0
    v: float = 0.0
    active: bool = False
    outcome: str = ""
    ended_at: float = float("inf")
    released_s: float | None = None  # travel when a held jog's hold ended (release or dead man)
    _held_until: float | None = None
    _continuous: bool = False
    _timeout: float = 0.4
    _abort: str = ""
    _thread: threading.Thread | None = field(default=None, repr=False)

    def describe_plan(self) -> str:
        d = f"{self.asked * self.scale:.2f} {self.unit}"
        if self.limit < self.asked:
            return (f"jog {self.label}: the guard allows {self.limit * self.scale:.2f} {self.unit} of {d}; "
                    f"it will stop at the boundary ({self.reason})")
        return f"jog {self.label}: {d} checked by the guard"

    def start(self, held: float | None, timeout: float, thread: bool = True) -> None:
        """Begin: `held` the monotonic time the operator pressed (a continuous jog, ended by release or after
        `timeout` s without a hold: the dead man), None for a step. `thread` False runs it here (tests)."""
        self._continuous = held is not None
        self._timeout = timeout
        if held is not None:
            self._held_until = held + timeout
        self.active = True
        if thread:
            self._thread = threading.Thread(target=self.run, name="jog", daemon=True)
            self._thread.start()
        else:
            self.run()

    def hold(self) -> None:
        self._held_until = self.clock.monotonic() + self._timeout

    def release(self) -> None:
        self._held_until = 0.0

    def abort(self, why: str) -> None:
        self._abort = why

    def status(self) -> dict[str, Any]:
        return {"label": self.label, "active": self.active, "travelled": self.s * self.scale, "unit": self.unit,
                "limit": self.limit * self.scale, "boundary_reason": self.reason if self.limit < self.asked else "",
                "outcome": self.outcome,
                "released_at": None if self.released_s is None else self.released_s * self.scale}

    def _send(self, s: float, t: float) -> None:
        pos, rot = jog_poses(self.axis, self.p0, self.r0, np.array([self.sign * s]))
        self.publish(pos[0], rot[0], t)

    def run(self) -> None:
        """Stream the jog profile on a fixed time grid t_j = t_0 + j dt: the setpoint of sample j is the profile at
        t_j, stamped t_j + lead. A wake-up that comes late (a busy machine) advances the profile through the samples
        it missed and publishes the newest one: positions and stamps stay one motion, whatever the delays.
        (Stamping "now" on a profile advanced one dt per wake-up made a late wake-up look like a stop and the
        catch-up burst like a leap: the driver refused a 2.7 mm jump from its extrapolated stream and faulted, with
        one core busy.)"""
        c = self.clock
        dt = 1.0 / self.stream_rate
        t0_mono = c.monotonic()
        t0_stamp = c.stamp() + self.lead
        j = 0
        settle = 0
        try:
            while True:
                now = c.monotonic()
                if self._abort:
                    self.outcome = f"aborted: {self._abort}"
                    return  # stop: the driver's own controlled stop takes over
                held = (now <= self._held_until) if self._continuous and self._held_until is not None else True
                if not held and self.released_s is None:
                    self.released_s = self.s
                due = max(j + 1, int((now - t0_mono) / dt) + 1)  # the next grid sample not yet in the past
                while j < due:
                    self.s, self.v = self.profile.advance(self.s, self.v, dt, self.limit, held)
                    j += 1
                self._send(self.s, t0_stamp + j * dt)
                if self.v == 0.0 and (self.s >= self.limit or not held):
                    settle += 1
                    if settle > int(0.3 * self.stream_rate):  # the last setpoint a few more times, then done
                        break
                c.sleep(max(0.0, t0_mono + j * dt - c.monotonic()))
            travelled = f"{self.s * self.scale:.2f} {self.unit}"
            if self.s >= self.limit and self.limit < self.asked:
                self.outcome = f"stopped at the workspace boundary after {travelled}: {self.reason}"
                self.say(f"jog {self.label}: {self.outcome}", "warn")
            else:
                self.outcome = f"done: {travelled}"
                self.say(f"jog {self.label}: {self.outcome}", "info")
        finally:
            self.ended_at = c.monotonic()  # the guard may report this stream for a moment after (its lead)
            self.active = False

"""One motion at a time, and STOP ends it for good: the guard's motion arbiter.

Every motion of the cell passes the workspace guard, as a setpoint stream (jogging, teleoperation) or as
a trajectory handed over in segments (the planner). The guard's limits say whether a pose is safe; this
module says whether a setpoint or a segment belongs to *the* motion of the cell:

- A setpoint stream is a run of setpoints without a silence of `stream_gap` s. A setpoint that continues
  the run must continue its motion: a stamp after the previous one, and leg lengths within `max_jump`
  of the previous setpoints carried on to its stamp (the driver's own continuity rule, tighter). A
  second stream interleaved with the first (two consoles, a console and a teleoperation node) fails
  that, and is refused while the first goes on: the driver never sees two streams.
- A trajectory is a run of segments of one trajectory id. A new trajectory is refused while a stream
  moves the cell (and a stream while a trajectory's samples are still due).
- STOP (the guard's own stop service, or a stop the driver reports, whoever asked it) ends the motion
  in force: the trajectories seen until then are refused for good, and the setpoint run in force is
  refused until it falls silent for `stream_gap` s. A stream that ignores STOP stays refused while it
  goes on; only a new motion, commanded after STOP, moves the cell again.

Arbitration refusals do not latch the guard off (the motion in force goes on); they are counted and
named. All times in seconds on one clock (the guard's); lengths in metres.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.types import FloatArray

#: trajectory ids remembered as stopped (a planner starts a new id per goal)
DEAD_IDS = 256


@dataclass(frozen=True)
class ArbiterLimits:
    stream_gap: float = 0.5  # s of silence that ends a setpoint run
    max_jump: float = 1.0e-3  # m per leg from the run's setpoints carried on to the stamp (the driver allows 2 mm)
    max_velocity_change: float = 0.05  # m/s per leg between consecutive setpoints (a jog changes by 1 mm/s)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.stream_gap) and 0.05 <= self.stream_gap <= 10.0):
            raise ConfigurationError(f"stream_gap must be in [0.05, 10] s, got {self.stream_gap}")
        if not (np.isfinite(self.max_jump) and 1e-5 <= self.max_jump <= 0.05):
            raise ConfigurationError(f"max_jump must be in [1e-5, 0.05] m, got {self.max_jump}")
        if not (np.isfinite(self.max_velocity_change) and 1e-3 <= self.max_velocity_change <= 1.0):
            raise ConfigurationError(f"max_velocity_change must be in [0.001, 1] m/s, got {self.max_velocity_change}")


@dataclass
class MotionArbiter:
    limits: ArbiterLimits = field(default_factory=ArbiterLimits)
    stops: int = 0  # STOPs so far (each ends the motion in force)
    refused: int = 0  # setpoints and segments refused as not the cell's motion
    last_refusal: str = ""
    last_stop_reason: str = ""
    _arrival: float = -np.inf  # last setpoint's arrival (forwarded or not)
    _run_stopped: bool = False  # the setpoint run in force was ended by STOP
    _stamps: deque[float] = field(default_factory=lambda: deque(maxlen=2))
    _points: deque[FloatArray] = field(default_factory=lambda: deque(maxlen=2))
    _trajectory: int = -1  # id of the trajectory in force (-1: none)
    _trajectory_until: float = -np.inf  # its samples are due until then
    _dead: deque[int] = field(default_factory=lambda: deque(maxlen=DEAD_IDS))

    # ------------------------------------------------------------ state
    def stream_live(self, now: float) -> bool:
        """A setpoint run is moving the cell (forwarded setpoints within stream_gap, not stopped)."""
        return bool(self._stamps) and not self._run_stopped and now - self._arrival < self.limits.stream_gap

    def stream_moving(self, now: float) -> bool:
        """A live run that still moves the cell: its setpoints change, or the last one is still due. A
        jog that has come to rest (its last setpoint repeated, now past) lets a trajectory in."""
        if not self.stream_live(now):
            return False
        if now < self._stamps[-1]:
            return True
        if len(self._stamps) < 2:
            return False
        return bool(np.max(np.abs(self._points[-1] - self._points[0])) > 1e-9)

    def trajectory_ended(self, trajectory_id: int) -> None:
        """The driver reports this trajectory done or aborted: its samples are no longer due."""
        if int(trajectory_id) == self._trajectory:
            self._trajectory_until = -np.inf

    def trajectory_live(self, now: float) -> bool:
        return self._trajectory >= 0 and now < self._trajectory_until

    def motion(self, now: float) -> str:
        """'' at rest, 'stream' or 'trajectory <id>'."""
        if self.trajectory_live(now):
            return f"trajectory {self._trajectory}"
        return "stream" if self.stream_moving(now) else ""

    def _refuse(self, why: str) -> tuple[bool, str]:
        self.refused += 1
        self.last_refusal = why
        return False, why

    # ------------------------------------------------------------ setpoints
    def offer_setpoint(self, arrival: float, stamp: float, lengths: FloatArray) -> tuple[bool, str]:
        """May this setpoint (leg lengths (6,) m, applying at `stamp`; arrived at `arrival`) be forwarded?
        On True the caller forwards it (the arbiter has taken it into the run)."""
        x = np.asarray(lengths, dtype=np.float64)
        gap = arrival - self._arrival
        self._arrival = max(self._arrival, arrival)
        if gap >= self.limits.stream_gap:  # a new run
            self._run_stopped = False
            self._stamps.clear()
            self._points.clear()
        if self._run_stopped:
            return self._refuse(f"setpoint refused: its stream was stopped (STOP: {self.last_stop_reason}); a new "
                                f"motion starts after {self.limits.stream_gap:.2f} s without setpoints")
        if self.trajectory_live(arrival):
            return self._refuse(f"setpoint refused: trajectory {self._trajectory} is executing (one motion at a time)")
        if self._stamps:
            t1, x1 = self._stamps[-1], self._points[-1]
            if stamp <= t1:
                return self._refuse(f"setpoint refused: stamp {stamp:.6f} s not after the stream's {t1:.6f} s "
                                    "(a second setpoint stream? one motion at a time)")
            v = (x1 - self._points[0]) / (t1 - self._stamps[0]) if len(self._stamps) == 2 else np.zeros(6)
            jump = np.abs(x - (x1 + v * (stamp - t1)))
            k = int(np.argmax(jump))
            if jump[k] > self.limits.max_jump:
                return self._refuse(f"setpoint refused: {LEG_NAMES[k]} {jump[k] * 1e3:.3f} mm off the stream in force "
                                    f"(limit {self.limits.max_jump * 1e3:.3f} mm): a second setpoint stream? one "
                                    "motion at a time")
            dv = np.abs((x - x1) / (stamp - t1) - v)
            k = int(np.argmax(dv))
            if dv[k] > self.limits.max_velocity_change:
                return self._refuse(f"setpoint refused: {LEG_NAMES[k]} would change speed by {dv[k] * 1e3:.1f} mm/s "
                                    f"from one setpoint to the next (limit {self.limits.max_velocity_change * 1e3:.0f} "
                                    "mm/s): a second setpoint stream? one motion at a time")
        self._stamps.append(float(stamp))
        self._points.append(x.copy())
        return True, ""

    # ------------------------------------------------------------ trajectories
    def offer_segment(self, now: float, trajectory_id: int, end: float, replace: bool = False) -> tuple[bool, str]:
        """May a segment of `trajectory_id`, whose samples are due until `end`, be forwarded? A REPLACE
        segment (a stop along the path) sets the end anew."""
        tid = int(trajectory_id)
        if tid in self._dead:
            return self._refuse(f"trajectory {tid} refused: it was stopped (STOP: {self.last_stop_reason})")
        if tid != self._trajectory:
            if self.stream_moving(now):
                return self._refuse(f"trajectory {tid} refused: a setpoint stream is moving the cell (one motion "
                                    "at a time)")
            if self.trajectory_live(now):
                return self._refuse(f"trajectory {tid} refused: trajectory {self._trajectory} is executing (one "
                                    "motion at a time)")
            self._trajectory, self._trajectory_until = tid, -np.inf
        self._trajectory_until = end if replace else max(self._trajectory_until, end)
        return True, ""

    # ------------------------------------------------------------ STOP
    def stop(self, now: float, reason: str) -> None:
        """End the motion in force: its trajectory for good, its setpoint run until silent."""
        self.stops += 1
        self.last_stop_reason = reason
        if self._trajectory >= 0:
            self._dead.append(self._trajectory)
        self._trajectory, self._trajectory_until = -1, -np.inf
        if now - self._arrival < self.limits.stream_gap:
            self._run_stopped = True
        self._stamps.clear()
        self._points.clear()

"""The driver's motion buffer: leg-space trajectory segments queued ahead, interpolated on its own clock.

A motion (one trajectory id) arrives as segments, each a run of samples (time, positions (6,) m,
velocities (6,) m/s) handed over well before they are due, as a PMAC motion program or ros2_control's
JointTrajectoryController takes a trajectory ahead. Between samples the desired leg state is the cubic
Hermite interpolant of positions and velocities (C1; the acceleration feed-forward is its second
derivative), evaluated at the servo rate on the driver's clock. Nothing here waits for a message
while moving: the queue holds the motion for as long as the planner keeps it filled.

Rules (each refusal names the trajectory, the segment, the sample and the leg):
  * a new trajectory starts at rest at the driver's desired position (first sample within the join
    tolerance of it, velocity below the velocity tolerance); a first segment that arrives after its
    own start time is shifted to start now (the shift is reported as the trajectory's offset);
  * APPEND continues the previous segment: its first sample one interval after the previous last,
    position and velocity joining it (the interval's trapezoid rule, and the velocity step within the
    acceleration limit);
  * REPLACE (a stop along the path) cuts the queue at its first sample's time, which must still be
    ahead of the clock, and must join the queue there in position and velocity;
  * inside a segment, samples must be finite, increasing in time, within the velocity limit and
    consecutive samples must agree (trapezoid rule, acceleration limit);
  * the queue running dry before the last segment's end while moving is reported (the driver then
    stops under control and declares a FAULT).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.types import FloatArray


class TrajectoryState(IntEnum):
    """Values match DriverState.msg TRAJECTORY_*."""

    NONE = 0
    QUEUED = 1
    RUNNING = 2
    DONE = 3
    ABORTED = 4


@dataclass(frozen=True)
class LegSegment:
    """One segment: samples at `start + time_from_start` (N,), positions and velocities (N, 6)."""

    trajectory_id: int
    sequence: int
    start: float  # s, the time time_from_start = 0 refers to (driver clock)
    time_from_start: FloatArray  # (N,) s, increasing
    positions: FloatArray  # (N, 6) m
    velocities: FloatArray  # (N, 6) m/s
    replace: bool = False
    last: bool = False

    @property
    def times(self) -> FloatArray:
        return np.asarray(self.start + self.time_from_start)


@dataclass(frozen=True)
class QueueLimits:
    """Tolerances of the queue's checks (SI)."""

    join_position: float = 50e-6  # m: a sample's position against its predecessor's trapezoid rule
    join_velocity: float = 0.02  # m/s: first sample at rest / REPLACE against the queue
    max_velocity: float = 0.5  # m/s per leg
    max_acceleration: float = 10.0  # m/s^2 per leg between two samples
    min_lead: float = 0.002  # s: a REPLACE must start at least this far ahead of the clock


@dataclass
class Desired:
    """Desired leg state at one instant."""

    x: FloatArray
    v: FloatArray
    a: FloatArray
    state: TrajectoryState
    dry: bool = False  # the queue ran out before its last segment


@dataclass
class TrajectoryQueue:
    """Queued samples of one trajectory. Not thread-safe (the driver serialises calls)."""

    limits: QueueLimits = field(default_factory=QueueLimits)
    trajectory_id: int = 0
    state: TrajectoryState = TrajectoryState.NONE
    offset: float = 0.0
    start_time: float = 0.0  # driver-clock time of the trajectory's time_from_start = 0 (offset included)
    max_tracking_error: float = 0.0
    message: str = ""
    segments_accepted: int = 0
    segments_refused: int = 0
    _t: FloatArray = field(default_factory=lambda: np.empty(0))  # (M,) driver-clock sample times
    _x: FloatArray = field(default_factory=lambda: np.empty((0, 6)))
    _v: FloatArray = field(default_factory=lambda: np.empty((0, 6)))
    _seq: int = -1
    _last: bool = False
    _k: int = 0  # interval index of the last evaluation (times only increase)
    _now: float = 0.0

    # ---------------------------------------------------------------- queries
    @property
    def active(self) -> bool:
        """A trajectory is queued or running (the driver follows the queue)."""
        return self.state in (TrajectoryState.QUEUED, TrajectoryState.RUNNING)

    @property
    def queued_until(self) -> float:
        """End of the queue along the trajectory, s (time_from_start of its last sample)."""
        return float(self._t[-1] - self.start_time) if self._t.size else 0.0

    def trajectory_time(self, t: float) -> float:
        return float(t - self.start_time) if self.state != TrajectoryState.NONE else 0.0

    # ---------------------------------------------------------------- segments in
    def offer(self, seg: LegSegment, now: float, x_d: FloatArray, at_rest: bool,
              stroke: tuple[FloatArray, FloatArray] | None = None) -> tuple[bool, str]:
        """Queue a segment at driver time `now`, the drive's desired position x_d (6,). Returns
        (accepted, why not). A refusal of a segment of the running trajectory aborts it (the caller
        stops the drive); a refused first segment leaves the drive as it was."""
        why = self._check_samples(seg, stroke)
        new = seg.trajectory_id != self.trajectory_id or self.state in (TrajectoryState.NONE,)
        if not why:
            why = self._check_new(seg, now, x_d, at_rest) if new else self._check_join(seg, now)
        if why:
            self.segments_refused += 1
            self.message = why
            if not new and self.active:
                self.abort(why)
            return False, why
        if new:
            self.trajectory_id, self.state, self._seq, self._last = seg.trajectory_id, TrajectoryState.QUEUED, -1, False
            self.offset = max(0.0, now - seg.start)
            self.start_time = seg.start + self.offset
            self.max_tracking_error, self.message = 0.0, ""
            self._t, self._x, self._v, self._k = np.empty(0), np.empty((0, 6)), np.empty((0, 6)), 0
        times = seg.times + self.offset
        if seg.replace:
            keep = self._t < times[0]
            self._t, self._x, self._v = self._t[keep], self._x[keep], self._v[keep]
            self._k = min(self._k, max(self._t.size - 1, 0))
        self._t = np.concatenate([self._t, times])
        self._x = np.concatenate([self._x, seg.positions])
        self._v = np.concatenate([self._v, seg.velocities])
        self._seq, self._last = seg.sequence, seg.last
        self.segments_accepted += 1
        return True, ""

    def _name(self, seg: LegSegment) -> str:
        return f"trajectory {seg.trajectory_id} segment {seg.sequence}"

    def _check_samples(self, seg: LegSegment, stroke: tuple[FloatArray, FloatArray] | None) -> str:
        name = self._name(seg)
        tf, x, v = seg.time_from_start, seg.positions, seg.velocities
        if tf.ndim != 1 or tf.size == 0 or x.shape != (tf.size, 6) or v.shape != (tf.size, 6):
            return (f"{name} refused: need N times and N x 6 positions and velocities, got {tf.shape}, {x.shape}, "
                    f"{v.shape}")
        if not (np.isfinite(seg.start) and np.all(np.isfinite(tf)) and np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            return f"{name} refused: non-finite times, positions or velocities"
        if np.any(np.diff(tf) <= 0):
            k = int(np.flatnonzero(np.diff(tf) <= 0)[0])
            return f"{name} refused: time_from_start not increasing at sample {k + 1} ({tf[k + 1]:.6f} s)"
        lim = self.limits
        fast = np.abs(v) > lim.max_velocity
        if np.any(fast):
            k, i = np.argwhere(fast)[0]
            return (f"{name} refused: {LEG_NAMES[i]} velocity {v[k, i]:.4f} m/s at sample {k} beyond "
                    f"{lim.max_velocity:.3f} m/s")
        if stroke is not None:
            lo, hi = stroke
            out = (x < lo - 1e-6) | (x > hi + 1e-6)
            if np.any(out):
                k, i = np.argwhere(out)[0]
                return (f"{name} refused: {LEG_NAMES[i]} = {x[k, i]:.6f} m at sample {k} beyond the driver's stroke "
                        f"[{lo[i]:.4f}, {hi[i]:.4f}] m")
        if tf.size > 1:
            bad = self._join_error(tf[:-1], x[:-1], v[:-1], tf[1:], x[1:], v[1:])
            if bad:
                k, i, what = bad
                return f"{name} refused: {LEG_NAMES[i]} jumps between samples {k} and {k + 1} ({what})"
        return ""

    def _join_error(self, t0: FloatArray, x0: FloatArray, v0: FloatArray, t1: FloatArray, x1: FloatArray,
                    v1: FloatArray) -> tuple[int, int, str] | None:
        """First interval (k, leg, text) whose end disagrees with its start: position against the
        trapezoid rule, velocity step against the acceleration limit. Arrays (K,) and (K, 6)."""
        lim = self.limits
        h = (t1 - t0)[:, None]
        dx = np.abs(x1 - x0 - 0.5 * h * (v0 + v1))
        # a path's last sample can lie a few microseconds after the one before it (its end time is not
        # a whole number of periods): the velocity step is judged over at least a millisecond
        acc = np.abs(v1 - v0) / np.maximum(h, 1e-3)
        bad = (dx > lim.join_position) | (acc > lim.max_acceleration)
        if not np.any(bad):
            return None
        k, i = (int(a) for a in np.argwhere(bad)[0])
        if dx[k, i] > lim.join_position:
            return k, i, f"position off by {dx[k, i] * 1e3:.3f} mm, tolerance {lim.join_position * 1e3:.3f} mm"
        return k, i, f"velocity step {abs(v1[k, i] - v0[k, i]) * 1e3:.2f} mm/s in {h[k, 0] * 1e3:.1f} ms"

    def _check_new(self, seg: LegSegment, now: float, x_d: FloatArray, at_rest: bool) -> str:
        name = self._name(seg)
        lim = self.limits
        if seg.replace or seg.sequence != 0:
            return f"{name} refused: a trajectory starts with segment 0 in APPEND mode (no trajectory {seg.trajectory_id} queued)"
        if self.active:
            return f"{name} refused: trajectory {self.trajectory_id} is still executing"
        if not at_rest:
            return f"{name} refused: the legs are moving"
        dx = np.abs(seg.positions[0] - x_d)
        i = int(np.argmax(dx))
        if dx[i] > lim.join_position:
            return (f"{name} refused: {LEG_NAMES[i]} starts {dx[i] * 1e3:.3f} mm from the drive's position "
                    f"(tolerance {lim.join_position * 1e3:.3f} mm)")
        vi = int(np.argmax(np.abs(seg.velocities[0])))
        if abs(seg.velocities[0, vi]) > lim.join_velocity:
            return f"{name} refused: {LEG_NAMES[vi]} starts at {seg.velocities[0, vi]:.4f} m/s, not at rest"
        return ""

    def _check_join(self, seg: LegSegment, now: float) -> str:
        name = self._name(seg)
        lim = self.limits
        if not self.active:
            return f"{name} refused: trajectory {self.trajectory_id} is {self.state.name.lower()}" + (
                f" ({self.message})" if self.message else "")
        times = seg.times + self.offset
        if seg.replace:
            if times[0] < now + lim.min_lead:
                return (f"{name} refused: its REPLACE point t = {times[0] - self.start_time:.3f} s along the "
                        f"trajectory is already past ({(now - times[0]) * 1e3:.1f} ms ago)")
            if times[0] > self._t[-1] + 1e-9:
                return f"{name} refused: its REPLACE point lies beyond the queue's end"
            x, v, _ = self._hermite(times[0])
            dx = np.abs(seg.positions[0] - x)
            dv = np.abs(seg.velocities[0] - v)
            i, j = int(np.argmax(dx)), int(np.argmax(dv))
            if dx[i] > lim.join_position:
                return f"{name} refused: {LEG_NAMES[i]} is {dx[i] * 1e3:.3f} mm off the queue at its REPLACE point"
            if dv[j] > lim.join_velocity:
                return f"{name} refused: {LEG_NAMES[j]} velocity is {dv[j] * 1e3:.2f} mm/s off the queue at its REPLACE point"
            return ""
        if self._last:
            return f"{name} refused: segment {self._seq} was the last of trajectory {self.trajectory_id}"
        if seg.sequence != self._seq + 1:
            return f"{name} refused: segment {self._seq + 1} expected next"
        if self._t[-1] < now:
            return f"{name} refused: the queue had run dry {(now - self._t[-1]) * 1e3:.1f} ms before it arrived"
        if times[0] <= self._t[-1]:
            return f"{name} refused: its first sample is not after the queue's last ({times[0] - self._t[-1]:.6f} s)"
        bad = self._join_error(self._t[-1:], self._x[-1:], self._v[-1:], times[:1], seg.positions[:1], seg.velocities[:1])
        if bad:
            _, i, what = bad
            return f"{name} refused: {LEG_NAMES[i]} does not join segment {self._seq} ({what})"
        return ""

    # ---------------------------------------------------------------- evaluation
    def _hermite(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Cubic Hermite interpolant of the queue at t (clamped to its samples)."""
        ts = self._t
        n = ts.size
        if n == 1 or t <= ts[0]:
            return self._x[0].copy(), (self._v[0].copy() if t >= ts[0] else np.zeros(6)), np.zeros(6)
        if t >= ts[-1]:
            return self._x[-1].copy(), self._v[-1].copy(), np.zeros(6)
        k = self._k if self._k < n - 1 and ts[self._k] <= t else int(np.searchsorted(ts, t, side="right") - 1)
        while k < n - 2 and ts[k + 1] <= t:
            k += 1
        self._k = k
        h = ts[k + 1] - ts[k]
        s = (t - ts[k]) / h
        x0, x1, v0, v1 = self._x[k], self._x[k + 1], self._v[k] * h, self._v[k + 1] * h
        s2, s3 = s * s, s * s * s
        x = (2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * v1
        v = ((6 * s2 - 6 * s) * x0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * x1 + (3 * s2 - 2 * s) * v1) / h
        a = ((12 * s - 6) * x0 + (6 * s - 4) * v0 + (-12 * s + 6) * x1 + (6 * s - 2) * v1) / (h * h)
        return x, v, a

    def desired(self, t: float) -> Desired:
        """Desired state at driver time t (only while active)."""
        ts = self._t
        if t < ts[0]:
            return Desired(self._x[0].copy(), np.zeros(6), np.zeros(6), TrajectoryState.QUEUED)
        self.state = TrajectoryState.RUNNING
        if t >= ts[-1]:
            if self._last:
                self.state = TrajectoryState.DONE
                return Desired(self._x[-1].copy(), np.zeros(6), np.zeros(6), TrajectoryState.DONE)
            return Desired(self._x[-1].copy(), self._v[-1].copy(), np.zeros(6), TrajectoryState.RUNNING, dry=True)
        _, x, v, a = self.desired_many(np.array([t]))  # the batch formula, so both paths agree to the bit
        return Desired(x[0], v[0], a[0], TrajectoryState.RUNNING)

    def desired_many(self, t: FloatArray) -> tuple[int, FloatArray, FloatArray, FloatArray]:
        """Desired states (n, 6) at increasing times t (n,) while the queue holds them: the first m
        times that need no event (the queue's end: done or dry) are evaluated at once; returns
        (m, x, v, a) for those. The caller takes the rest one by one through `desired`."""
        ts = self._t
        m = int(np.searchsorted(t, ts[-1], side="left"))  # times before the last sample
        tt = t[:m]
        x, v, a = np.empty((m, 6)), np.zeros((m, 6)), np.zeros((m, 6))
        if m == 0:
            return 0, x, v, a
        before = tt < ts[0]
        x[before] = self._x[0]
        sel = ~before
        if np.any(sel):
            self.state = TrajectoryState.RUNNING
            k = np.clip(np.searchsorted(ts, tt[sel], side="right") - 1, 0, ts.size - 2)
            h = (ts[k + 1] - ts[k])[:, None]
            s = (tt[sel] - ts[k])[:, None]
            s = s / h
            x0, x1, v0, v1 = self._x[k], self._x[k + 1], self._v[k] * h, self._v[k + 1] * h
            s2, s3 = s * s, s * s * s
            x[sel] = (2 * s3 - 3 * s2 + 1) * x0 + (s3 - 2 * s2 + s) * v0 + (-2 * s3 + 3 * s2) * x1 + (s3 - s2) * v1
            v[sel] = ((6 * s2 - 6 * s) * x0 + (3 * s2 - 4 * s + 1) * v0 + (-6 * s2 + 6 * s) * x1
                      + (3 * s2 - 2 * s) * v1) / h
            a[sel] = ((12 * s - 6) * x0 + (6 * s - 4) * v0 + (-12 * s + 6) * x1 + (6 * s - 2) * v1) / (h * h)
            self._k = int(k[-1])
            if self._k > 8:  # drop what has been executed (keep the interval in use)
                drop = self._k - 1
                self._t, self._x, self._v, self._k = ts[drop:], self._x[drop:], self._v[drop:], self._k - drop
        return m, x, v, a

    def abort(self, why: str) -> None:
        """End the trajectory (stop, fault, refusal); the queue is emptied."""
        if self.state in (TrajectoryState.QUEUED, TrajectoryState.RUNNING):
            self.state = TrajectoryState.ABORTED
            self.message = why
        self._t, self._x, self._v, self._k = np.empty(0), np.empty((0, 6)), np.empty((0, 6)), 0

    def track(self, error: float) -> None:
        if self.state == TrajectoryState.RUNNING and error > self.max_tracking_error:
            self.max_tracking_error = error

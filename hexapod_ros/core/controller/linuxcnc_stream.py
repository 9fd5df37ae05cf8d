"""The LinuxCNC backend's stream work, each wake-up of joint_driver_linuxcnc's bridge, without ROS or LinuxCNC: read
what LinuxCNC did (its sampler's rows), estimate LinuxCNC's servo clock from the stream's consumption, run the drive
state machine (core.controller.drive over core.controller.stream_follower) for the periods up to `stream_lead` ahead,
write their samples, measure the tracking error, and keep LinuxCNC's stream guard (re-arming after an enable, a
latch found set: an underrun).

The link (`StreamLink`) is LinuxCNC's HAL as linuxcnc.connection.DriverLink reaches it; test/test_linuxcnc_stream.py
drives the same code over a fake link. Sample rows (n, 13): the drive commands (0..5, mm), the encoders (6..11, mm)
and the index of the stream sample commanded (12) of each servo period, in period order (core.controller.
linuxcnc_driver_config: SAMPLE_CFG).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Protocol

import numpy as np

from hexapod_ros.core.controller.drive import DriveState, DriveStateMachine
from hexapod_ros.core.controller.linuxcnc_config import SERVO_PERIOD
from hexapod_ros.core.controller.linuxcnc_driver_config import EOFFSET_SCALE_MM, STREAM_DELAY_PERIODS, follower_lead
from hexapod_ros.core.controller.linuxcnc_health import ServoProgress
from hexapod_ros.core.controller.servo_clock import ServoClock
from hexapod_ros.core.controller.stream_follower import CommandFollower
from hexapod_ros.core.types import FloatArray

TRACKING_WARN = 10e-6  # m: a tracking error worth a line in the log (the contract's bound is 20 µm)
LATE_PERSIST = 20  # readings an offset of LinuxCNC's clock must persist (re-anchored at rest only: 0.8 s at rest)
REARM_HOLD = 0.004  # s the guard latch's reset is held, and then left before it is read (several servo periods)
RING = 8192  # samples remembered by index (8 s at 1 kHz): the tracking error looks each commanded sample up


class StreamLink(Protocol):
    """LinuxCNC's stream as the bridge uses it (linuxcnc.connection.DriverLink)."""

    written: int  # samples written since connecting

    def read_samples(self) -> np.ndarray:
        """The sampler's rows (n, 13) recorded since the last call."""
        ...

    def fifo_depth(self) -> int:
        """Samples written and not yet consumed by LinuxCNC's servo thread."""
        ...

    def feedback(self) -> FloatArray:
        """The drives' encoders now (6,) m."""
        ...

    def write(self, counts: np.ndarray, first_index: int) -> int:
        """Samples (n, 6) in eoffset counts, the first numbered `first_index`; returns how many were taken."""
        ...

    def underruns(self) -> int:
        """Servo periods the FIFO was found empty, since LinuxCNC started."""
        ...

    def stall_latched(self) -> bool:
        """The stream guard holds the legs (it latched on an underrun, or was tripped)."""
        ...

    def rearm_begin(self) -> None: ...

    def rearm_end(self) -> None: ...


def counts_of(x: FloatArray, base: FloatArray, count_base: np.ndarray) -> np.ndarray:
    """The external-offset counts (n, 6) that put the legs at x (n, 6) m, from LinuxCNC's planned position
    `base` (6,) m with the streamer at `count_base` (6,) when the offsets were zero."""
    return count_base[None, :] + np.round((np.asarray(x) - base[None, :]) * 1e3 / EOFFSET_SCALE_MM).astype(np.int64)


class LinuxCncStream:
    """The stream's state between wake-ups; every method runs under the node's lock."""

    def __init__(self, start: FloatArray, machine: object | None, js_every: int,
                 warn: Callable[[str, str], None] | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        """`start` (6,) m: LinuxCNC's position; `machine`: the simulated machine behind simulated drives (an
        ActuatorBank stepped on LinuxCNC's drive commands) or None; `js_every`: a joint state every this many servo
        periods; `warn(kind, text)`: the log (the node throttles per kind)."""
        self.machine = machine
        self.js_every = max(1, int(js_every))
        self.warn = warn or (lambda kind, text: None)
        self.monotonic = monotonic
        self.ring = np.broadcast_to(np.asarray(start, dtype=np.float64), (RING, 6)).copy()  # samples by index
        self.base = np.zeros(6)
        self.count_base = np.zeros(6, dtype=np.int64)
        self.machine_on = False
        self.servo_clock = ServoClock(SERVO_PERIOD, persist=LATE_PERSIST)  # LinuxCNC's clock as the stream shows it
        self.progress = ServoProgress()
        self.idx_hist = np.zeros(0, dtype=np.int64)  # the sample indices of the last periods (the delay line)
        self.first_index = 1 << 62  # the first sample streamed since the last enable
        self.underruns_seen = 0
        self.rest_underruns = 0  # underruns at rest (nothing moved; the guard re-armed at once)
        self.rearm = 0  # the stream guard's re-arming after an enable: 0 done, 1 to begin, 2 to end, 3 to check
        self.rearm_t = 0.0
        self.held = False  # the stream guard holds the legs (it stopped them: the driver has declared the FAULT)
        self.last_fb = np.asarray(start, dtype=np.float64).copy()
        self.last_fb_t = 0.0
        self.last_cmd: FloatArray | None = None
        self.periods_commanded = 0
        self.rows_seen = 0
        # the joint states due: every js_every-th servo period's encoders, (time s, (6,) m)
        self.js_due: deque[tuple[float, FloatArray]] = deque(maxlen=2000)

    # ---------------------------------------------------------------- enable, faults
    def begin(self, drv: DriveStateMachine, link: StreamLink, base: FloatArray, counts: np.ndarray) -> None:
        """LinuxCNC switched on at `base` (6,) m with eoffset `counts` (6,): the stream starts there, the state
        machine's enable, the guard's re-arming to begin."""
        self.base, self.count_base = np.asarray(base, dtype=np.float64), np.asarray(counts, dtype=np.int64)
        follower(drv).place(self.base)
        self.ring[:] = self.base
        self.servo_clock.reset()
        self.underruns_seen = link.underruns()
        self.first_index = link.written
        self.held = False
        self.rearm = 1
        self.machine_on = True

    def hold_at(self, position: FloatArray) -> None:
        """The legs stopped at `position` (6,) m by LinuxCNC: every remembered sample is there (no tracking error
        against samples LinuxCNC never commanded)."""
        self.ring[:] = position

    def lost(self) -> None:
        """LinuxCNC went away: nothing is streamed until an enable connects again."""
        self.machine_on = False
        self.rearm = 0
        self.held = False
        self.servo_clock.timing.clear()

    def reconnected(self) -> None:
        self.progress.reset(self.monotonic())
        self.idx_hist = np.zeros(0, dtype=np.int64)

    # ---------------------------------------------------------------- each wake-up
    def step(self, drv: DriveStateMachine, link: StreamLink, now_s: Callable[[], float], lead_periods: int) -> int:
        """One wake-up's stream work; returns the samples written."""
        rows = link.read_samples()
        t_read = now_s()
        self.progress.rows(rows.shape[0], self.monotonic())
        if rows.shape[0]:  # the joint states due: row k of n was recorded about (n - 1 - k) periods before the read
            n_rows = rows.shape[0]
            ks = np.arange(-self.rows_seen % self.js_every, n_rows, self.js_every)
            self.rows_seen += n_rows
            enc = rows[ks, 6:12] * 1e-3
            stamps = (t_read - (n_rows - 1 - ks) * SERVO_PERIOD).tolist()
            for j, t_k in enumerate(stamps):
                self.js_due.append((t_k, enc[j]))
        cmd_err = self.command_error(rows)
        if rows.shape[0] and self.machine is not None:  # the machine behind the drives, every servo period
            x = np.ascontiguousarray(rows[:, :6] * 1e-3)
            prev = x[0] if self.last_cmd is None else self.last_cmd
            v = np.diff(np.vstack([prev, x]), axis=0) / SERVO_PERIOD
            self.machine.steps(x, np.ascontiguousarray(v), np.zeros_like(x), drv.load,  # type: ignore[attr-defined]
                               self.machine_on)
            self.last_cmd = x[-1].copy()
            self.periods_commanded += rows.shape[0]
        t0 = now_s()
        depth = link.fifo_depth()
        t1 = now_s()
        t = 0.5 * (t0 + t1)
        consumed = link.written - depth
        # the drives' encoders now: the sampler's newest row holds them (it runs last in the servo thread)
        fb = rows[-1, 6:12] * 1e-3 if rows.shape[0] else link.feedback()
        if not self.machine_on:
            return 0
        # the sample emitted in the current period is consumed - 1, some time in the last servo period (the middle
        # of it is taken); LinuxCNC commands it STREAM_DELAY_PERIODS later. A reading the bridge was descheduled
        # across (another thread had the GIL) says nothing about LinuxCNC's clock: skipped
        estimate = t + (STREAM_DELAY_PERIODS - 0.5) * SERVO_PERIOD - (consumed - 1) * SERVO_PERIOD
        self.servo_clock.reading(estimate, t1 - t0 < 2e-4, at_rest(drv))
        under = self.guard_step(drv, link, lead_periods)
        n = consumed + lead_periods - link.written
        if n <= 0:
            return 0
        first = link.written
        # while the legs move the samples' clock slews to the anchor, never steps (ServoClock.sample_times)
        times = self.servo_clock.sample_times(first, n, None if at_rest(drv) else drv.time)
        if times[0] <= drv.time:  # the clock never runs back (a re-estimate within the smoothing)
            times = drv.time + SERVO_PERIOD * np.arange(1, n + 1, dtype=np.float64)
        drv.step_many(times)
        x, v = follower(drv).take()
        wrote: int = link.write(counts_of(x + follower_lead(v), self.base, self.count_base), first)
        if wrote and self.rearm == 1:  # samples at the legs' position in the FIFO: the guard may follow them
            link.rearm_begin()
            self.rearm, self.rearm_t = 2, self.monotonic()
        ring = self.ring
        ring[(first + np.arange(wrote)) % ring.shape[0]] = x[:wrote]
        # the tracking error: each period's sample against the encoders after LinuxCNC commanded it (sampler)
        if cmd_err is None or self.held:  # a stop the stream guard made is not a tracking error of the stream
            return wrote
        err = cmd_err[1]
        e = max(float(np.max(np.abs(err))), cmd_err[0])
        drv.report_tracking(err, e, t)
        if e > TRACKING_WARN:  # what the stream and the clock did when it happened, for the cell's log
            clock = self.servo_clock
            self.warn("tracking", f"tracking error {e * 1e6:.1f} µm (sample {first - 1}, stream depth {depth}, late "
                      f"clock readings {clock.late_readings}, re-anchorings {clock.reanchorings}, underruns {under})")
        self.last_fb, self.last_fb_t = fb, t
        return wrote

    def guard_step(self, drv: DriveStateMachine, link: StreamLink, lead_periods: int) -> int:
        """LinuxCNC's stream guard, each wake-up: the re-arming after an enable, and a latch found set (the FIFO ran
        dry: the bridge was later than stream_lead; or the driver tripped it) while the machine is on: a FAULT, the
        legs stopped and held in LinuxCNC's servo thread. Returns the underrun count."""
        under: int = link.underruns()
        now = self.monotonic()
        if self.rearm and not at_rest(drv):  # a motion began before the guard followed again
            self.rearm, self.held = 0, True
            drv.controller_fault("LinuxCNC's stream guard was re-arming when a motion began: the legs stay held",
                                 link.feedback())
            self.ring[:] = drv.bank.measured
            return under
        if self.rearm == 2:  # the latch's reset held over a few servo periods (wake-ups can come back to back)
            if now - self.rearm_t >= REARM_HOLD:
                link.rearm_end()
                self.rearm, self.rearm_t = 3, now
            return under
        latched = link.stall_latched()
        if self.rearm == 3:
            if now - self.rearm_t < REARM_HOLD:
                return under
            self.rearm = 0
            self.underruns_seen = under
            if latched:
                self.held = True
            return under
        if latched and not self.held and self.rearm == 0:
            missed = under - self.underruns_seen
            if at_rest(drv):
                # nothing moved: the guard latched its own position (a bridge held off at rest); it follows the hold
                # samples again at once, a warning and a count, no FAULT
                self.rest_underruns += 1
                self.warn("rest-underrun", f"stream underrun at rest: the FIFO ran dry for {missed} servo period(s) "
                          f"(the bridge was held off more than stream_lead = {lead_periods} ms); nothing moved, "
                          "LinuxCNC's stream guard re-armed")
                self.rearm = 1
            else:
                if missed > 0:
                    why = (f"stream underrun: the FIFO ran dry for {missed} servo period(s) (the bridge was more than "
                           f"stream_lead = {lead_periods} ms late); LinuxCNC's stream guard stopped the legs at the "
                           "cell's leg acceleration and holds them")
                else:
                    why = "LinuxCNC's stream guard stopped the legs (tripped) and holds them"
                self.held = True
                drv.controller_fault(why, link.feedback())
                self.ring[:] = drv.bank.measured
        self.underruns_seen = under
        return under

    def command_error(self, rows: np.ndarray) -> tuple[float, FloatArray] | None:
        """The tracking error: (max over the rows' periods of |sample - the encoders after LinuxCNC commanded it| m,
        the last period's (6,) m) for the sampler's rows (n, 13); the command of period k is the sample emitted
        STREAM_DELAY_PERIODS before. None when no row has a sample streamed since the enable."""
        idx_all = np.concatenate([self.idx_hist, rows[:, 12].astype(np.int64)])
        self.idx_hist = idx_all[-STREAM_DELAY_PERIODS:]
        if rows.shape[0] == 0 or idx_all.size < STREAM_DELAY_PERIODS + rows.shape[0]:
            return None
        src = idx_all[: rows.shape[0]]
        ok = src >= self.first_index
        if not self.machine_on or not np.any(ok):
            return None
        err = self.ring[src[ok] % self.ring.shape[0]] - rows[ok, 6:12] * 1e-3
        return float(np.max(np.abs(err))), err[-1]

    def take_joint_states(self) -> list[tuple[float, FloatArray]]:
        """The joint states due since the last call, (time s, encoders (6,) m), in order."""
        due = list(self.js_due)
        self.js_due.clear()
        return due


def at_rest(drv: DriveStateMachine) -> bool:
    """No leg moves and none is about to: no trajectory queued or running, no homing or stop under way."""
    return not (drv.moving or drv.queue.active or drv.state in (DriveState.HOMING, DriveState.STOPPING))


def follower(drv: DriveStateMachine) -> CommandFollower:
    bank = drv.bank
    assert isinstance(bank, CommandFollower)
    return bank

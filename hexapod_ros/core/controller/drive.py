"""The drive state machine: one lifecycle of the drive electronics over a backend (ros2_control's SystemInterface
pattern): the simulated actuator bank (core.sim.actuator, as mock_components/GenericSystem is to ros2_control) or a
real controller's sample stream (core.controller.stream_follower: LinuxCNC). The state machine holds the commands, the
checks and the faults; the backend moves the legs (or streams where they are to go) and reads them back.

States: DISABLED (drives off, brakes hold), ENABLED (servoing on the setpoint stream, or holding),
HOMING (its own jerk-limited move to mid-stroke), STOPPING (controlled, jerk-limited deceleration
along the current leg-space direction), FAULT (holding after a stop; `enable` clears it).

Setpoint stream: leg lengths in controller units with the time they apply to (the stamp). The
planner sends them a little ahead of time (its stream lead), the driver buffers them and
interpolates at its servo rate between the setpoints around the current time, so transport jitter
shorter than the lead costs nothing. Past the newest setpoint it holds that setpoint's velocity
(first-order extrapolation), so a stream delayed at constant velocity is still tracked. If the stream is
late by more than `extrapolation_limit` while moving, the driver decelerates (controlled stop);
if no valid setpoint arrives for `watchdog_timeout` while moving it declares a FAULT.

The driver refuses, whatever the guard said, and then stops with a FAULT: a setpoint beyond its
own stroke limits, a non-finite setpoint, a setpoint jumping more than `max_setpoint_jump` from
the current desired position. A leg reaching its mechanical hard stop is a FAULT too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Protocol, runtime_checkable

import numpy as np
import ruckig

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.motion.leg_trajectory import LegSegment, QueueLimits, TrajectoryQueue, TrajectoryState
from hexapod_ros.core.types import FloatArray

STREAM_BUFFER = 512  # setpoints held ahead of time (about 1 s at 500 Hz)


def with_consequence(cause: str, consequence: str) -> str:
    """A fault's text: the first cause stays first, what followed from it is appended ('' cause: the
    consequence is the cause). The same consequence is not appended twice."""
    if not cause:
        return consequence
    if not consequence or consequence == cause or f"; then: {consequence}" in cause:
        return cause
    return f"{cause}; then: {consequence}"


class DriveBackend(Protocol):
    """What the state machine drives: six legs, servoed (or streamed) on the desired state of each period.

    Feedback: `measured` (6,) m, the encoders at the end of the last period; `measured_velocity` (6,) m/s; `v` (6,) m/s
    the legs' velocity (what `moving` looks at); `force` (6,) N; `at_hard_stop` (6,) bool; `rod` (6,) m the rods' real
    lengths (the ground truth of a simulated machine). Commands: `step`/`steps` one or n periods of desired position,
    velocity and acceleration (servo off: the brakes hold); `release_brakes` on enable; `set_gains` at run time
    (refused with a RequestError where the gains are the controller's)."""

    measured: FloatArray
    measured_velocity: FloatArray
    v: FloatArray
    force: FloatArray
    at_hard_stop: np.ndarray

    @property
    def rod(self) -> FloatArray: ...

    def release_brakes(self, load: FloatArray) -> None:
        """Enable: the servo starts from rest, holding `load` (6,) N from the first period (no sag)."""

    def set_gains(self, params: object) -> None:
        """New drive gains at run time (checked by the backend)."""

    def step(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool) -> None:
        """One servo period toward the desired state (6,) each."""

    def steps(self, x_d: FloatArray, v_d: FloatArray, a_d: FloatArray, load: FloatArray, servo_on: bool
              ) -> tuple[int, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Periods of (n, 6) desired states until done or a hard stop: (periods done, |tracking error| max per period
        (n,), encoders (n, 6), their velocities (n, 6), forces (n, 6))."""
        ...


@runtime_checkable
class ControllerBackend(Protocol):
    """A backend whose controller can stop the legs itself (its own limits, E-stop, a stream guard): the state
    machine is told where they stopped."""

    def place(self, position: FloatArray) -> None:
        """The legs are at `position` (6,) m (the controller's feedback)."""


class DriveState(IntEnum):
    DISABLED = 0
    ENABLED = 1
    HOMING = 2
    STOPPING = 3
    FAULT = 4


@dataclass(frozen=True)
class DriverParams:
    """Driver settings, SI. Stop and homing limits are per leg (leg space)."""

    servo_rate: float = 1000.0  # Hz
    watchdog_timeout: float = 0.35  # s without a valid setpoint while moving -> stop + FAULT
    extrapolation_limit: float = 0.10  # s a late stream is extrapolated before the driver decelerates
    max_setpoint_jump: float = 0.002  # m from the current desired position
    stroke_tolerance: float = 1e-6  # m beyond the nominal stroke still accepted (rounding)
    stop_deceleration: float = 2.0  # m/s^2, controlled stop
    stop_jerk: float = 100.0  # m/s^3
    home_velocity: float = 0.05  # m/s
    home_acceleration: float = 0.2  # m/s^2
    home_jerk: float = 2.0  # m/s^3
    moving_velocity: float = 1e-4  # m/s: above this a leg counts as moving (for the watchdog, disable)
    segment_join_tolerance: float = 50e-6  # m: consecutive trajectory samples must agree this well
    segment_velocity_tolerance: float = 0.02  # m/s: a trajectory starts at rest / a REPLACE joins the queue
    max_leg_velocity: float = 0.5  # m/s: trajectory samples beyond it are refused
    max_leg_acceleration: float = 10.0  # m/s^2 between two trajectory samples

    def __post_init__(self) -> None:
        if not (np.isfinite(self.servo_rate) and 500.0 <= self.servo_rate <= 10_000.0):
            raise ConfigurationError(f"servo_rate must be in [500, 10000] Hz (never below 500 Hz), got {self.servo_rate!r}")
        for name in ("watchdog_timeout", "extrapolation_limit", "max_setpoint_jump", "stop_deceleration", "stop_jerk",
                     "home_velocity", "home_acceleration", "home_jerk", "moving_velocity", "segment_join_tolerance",
                     "segment_velocity_tolerance", "max_leg_velocity", "max_leg_acceleration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"{name} must be a finite positive number, got {v!r}")
        if self.extrapolation_limit >= self.watchdog_timeout:
            raise ConfigurationError(f"extrapolation_limit ({self.extrapolation_limit} s) must be below watchdog_timeout "
                             f"({self.watchdog_timeout} s)")


class _Ramp:
    """A jerk-limited 1-D profile of the normalised path s(t) (Ruckig), applied as
    x_d(t) = x0 + direction * s(t): the six legs stay synchronised on one leg-space line."""

    def __init__(self, x0: FloatArray, direction: FloatArray, traj: ruckig.Trajectory, t0: float) -> None:
        self.x0, self.direction, self.traj, self.t0 = x0, direction, traj, t0

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
        tau = min(max(t - self.t0, 0.0), self.traj.duration)
        s, sd, sdd = self.traj.at_time(tau)
        done = t - self.t0 >= self.traj.duration
        return self.x0 + self.direction * s[0], self.direction * sd[0], self.direction * sdd[0], done


def _ramp_to_rest(x0: FloatArray, v0: FloatArray, t0: float, decel: float, jerk: float) -> _Ramp:
    """Controlled stop from desired velocity v0 (6,): along v0's direction, the fastest leg
    decelerating at `decel` with jerk `jerk`."""
    speed = float(np.max(np.abs(v0)))
    if speed <= 0.0:
        direction = np.zeros(6)
        speed = 0.0
    else:
        direction = v0 / speed
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [speed], [0.0]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [max(speed, 1e-9) * 1.01], [decel], [jerk]
    traj = ruckig.Trajectory(1)
    otg.calculate(inp, traj)
    return _Ramp(x0.copy(), direction, traj, t0)


def _move_to(x0: FloatArray, x1: FloatArray, t0: float, v: float, a: float, j: float) -> _Ramp:
    """Synchronised straight leg-space move from x0 to x1 (6,), fastest leg within v, a, j."""
    d = x1 - x0
    dist = float(np.max(np.abs(d)))
    direction = d / dist if dist > 0 else np.zeros(6)
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [dist], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    traj = ruckig.Trajectory(1)
    otg.calculate(inp, traj)
    return _Ramp(x0.copy(), direction, traj, t0)


class DriveStateMachine:
    """The drive state machine over a DriveBackend on the as-built cell (its stroke, its loads, its thermal
    profile). Not thread-safe: the node serialises calls with a lock."""

    def __init__(self, cell: AsBuiltCell, params: DriverParams, bank: DriveBackend) -> None:
        """`bank`: the backend the state machine drives (servo period 1 / params.servo_rate)."""
        self.cell = cell
        self.params = params
        self.dt = 1.0 / self.params.servo_rate
        nominal = cell.nominal
        self.stroke_min = nominal.stroke_min.copy()
        self.stroke_max = nominal.stroke_max.copy()
        self.home_lengths = np.asarray(nominal.stroke_mid, dtype=np.float64).copy()
        self.bank = bank
        # the tracking error: the state machine's own (desired against the backend's encoders) over simulated
        # actuators; a controller's backend streams ahead of the legs, and the controller's encoders are measured
        # against each sample when it commands it (report_tracking)
        self._measures_tracking = not isinstance(bank, ControllerBackend)
        self.state = DriveState.DISABLED
        self.fault = ""
        self.time = 0.0
        self._t_start: float | None = None  # the clock at the first servo period (the thermal profile's 0)
        self.x_d = self.bank.measured.copy()
        self.v_d = np.zeros(6)
        self.a_d = np.zeros(6)
        self._ramp: _Ramp | None = None
        self._pending_fault = ""
        # time-stamped setpoints not yet passed (the stream may run ahead of time by its lead)
        self._stamps: deque[float] = deque(maxlen=STREAM_BUFFER)
        self._points: deque[FloatArray] = deque(maxlen=STREAM_BUFFER)
        self._v_stream = np.zeros(6)  # velocity of the newest stream segment
        self._last_valid_arrival = -np.inf
        self._stream_interrupted = False
        self.events: list[str] = []  # what happened, for the node's log (drained by the caller)
        self.setpoints_accepted = 0
        self.setpoints_refused = 0
        self.load = cell.leg_loads(cell.true_kin.home_position, cell.true_kin.home_rotation)
        self.max_tracking_error = 0.0
        self._tracking_error = np.zeros(6)
        self.max_tracking_error_time = 0.0
        self.sample_time = 0.0  # time of the encoder sample in `measured`
        p = self.params
        self.queue = TrajectoryQueue(QueueLimits(p.segment_join_tolerance, p.segment_velocity_tolerance,
                                                 p.max_leg_velocity, p.max_leg_acceleration, 2.0 * self.dt))

    # ---------------------------------------------------------------- state queries
    @property
    def measured(self) -> FloatArray:
        return self.bank.measured

    @property
    def real_lengths(self) -> FloatArray:
        """Joint-centre to joint-centre lengths (6,) m now: the rods' (the nuts' within the lost motion, ringing
        after a stop), grown by the cell's temperature (as-built `lost_motion`, `settling`, `thermal`; the
        encoders see none of them)."""
        if self.cell.thermal is None:
            return self.bank.rod
        return np.asarray(self.bank.rod * (1.0 + self.cell.leg_growth(self.elapsed)))

    def cell_temperature(self) -> float:
        """The cell's temperature now, deg C, as an ideal sensor on the legs reads it: the as-built thermal
        profile (the same clock as the legs' growth), else its reference (a cell without drift: 20)."""
        thermal = self.cell.thermal
        if thermal is None:
            return 20.0
        return float(thermal.temperature(self.elapsed))

    @property
    def elapsed(self) -> float:
        """s since the first servo period (0 before it): the clock of the cell's thermal profile. The node
        steps on its clock (seconds since 1970, or a simulated clock), so the profile starts at the first
        period, not at the clock's zero."""
        return 0.0 if self._t_start is None else self.time - self._t_start

    @property
    def tracking_error(self) -> FloatArray:
        """Desired minus measured leg lengths (6,), m (controller units), both at the start of the
        last servo period (the instant the drive sampled its encoders)."""
        return self._tracking_error

    def report_tracking(self, error: FloatArray, worst: float, t: float) -> None:
        """The tracking error as a controller backend measures it (each streamed sample against the encoders after
        the controller commanded it): `error` (6,) m of the last period, `worst` m the largest since the last
        report, at `t` s (the trajectory's path tolerance watches it)."""
        self._tracking_error = np.asarray(error, dtype=np.float64)
        if worst > self.max_tracking_error:
            self.max_tracking_error, self.max_tracking_error_time = worst, t
        if self.queue.active:
            self.queue.track(worst)

    #: driver settings a running driver takes at run time (the rest are fixed when it is built)
    LIVE_PARAMS = ("watchdog_timeout", "extrapolation_limit", "max_setpoint_jump", "stop_deceleration", "stop_jerk",
                   "home_velocity", "home_acceleration", "home_jerk")

    def retune(self, params: DriverParams | None = None, actuator: object | None = None) -> str:
        """New driver limits and/or drive gains at run time; refused (the reason, else '') while the legs
        move or a trajectory executes: a gain changed under way changes the motion being tracked."""
        if self.moving or self.queue.active or self.state == DriveState.STOPPING:
            return "refused while the legs move or a trajectory executes: stop first"
        if params is not None:
            fixed = [f.name for f in fields(DriverParams) if f.name not in self.LIVE_PARAMS
                     and getattr(params, f.name) != getattr(self.params, f.name)]
            if fixed:
                return f"{', '.join(fixed)}: fixed when the driver is configured"
        if actuator is not None:
            self.bank.set_gains(actuator)
        if params is not None:
            self.params = params
        return ""

    @property
    def streaming(self) -> bool:
        """Jog setpoints are held (a stream runs, or has just ended and is extrapolated to its limit)."""
        return bool(self._stamps) or self._stream_interrupted

    @property
    def moving(self) -> bool:
        lim = self.params.moving_velocity
        return bool(np.max(np.abs(self.v_d)) > lim or np.max(np.abs(self.bank.v)) > 10 * lim)

    # ---------------------------------------------------------------- commands
    def enable(self) -> tuple[bool, str]:
        if self.state in (DriveState.ENABLED, DriveState.HOMING):
            return True, f"already {self.state.name}"
        if self.state == DriveState.STOPPING:
            return False, "stopping: wait until the stop completes, then enable"
        was = self.state
        self._hold_here()
        # brake release with the holding force preset (as drives do): the legs do not sag under the load
        self.bank.release_brakes(self.load)
        self.max_tracking_error = 0.0
        self.state = DriveState.ENABLED
        cleared = f" (fault cleared: {self.fault})" if was == DriveState.FAULT else ""
        self.fault = ""
        return True, f"enabled, holding at the current lengths{cleared}"

    def disable(self) -> tuple[bool, str]:
        if self.state == DriveState.DISABLED:
            return True, "already disabled"
        if self.moving or self.queue.active:
            return False, "legs are moving: call stop first (disable would drop a moving 2.5 t platform on its brakes)"
        self.state = DriveState.DISABLED
        self._ramp = None
        self._hold_here()
        return True, "disabled: drives off, brakes holding"

    def stop(self, reason: str = "") -> tuple[bool, str]:
        """Controlled stop (jerk-limited) to ENABLED holding; with `reason`, to FAULT. A FAULT holds already: it
        stays (only enable clears it), with `reason` added as a consequence."""
        if self.state in (DriveState.DISABLED,):
            return True, "disabled: not moving"
        if self.state == DriveState.FAULT:
            if reason:
                self.fault = with_consequence(self.fault, reason)
            return True, f"FAULT: holding ({self.fault})"
        if self.state == DriveState.STOPPING:
            if reason:
                self._pending_fault = with_consequence(self._pending_fault, reason)
            return True, "already stopping"
        p = self.params
        self._ramp = _ramp_to_rest(self.x_d, self.v_d, self.time, p.stop_deceleration, p.stop_jerk)
        self._pending_fault = reason
        self.state = DriveState.STOPPING
        self._clear_stream()
        self.queue.abort(reason or "stopped (stop requested)")
        if reason:
            self.events.append(f"stopping: {reason}")
        return True, "stopping (controlled deceleration)" + (f": {reason}" if reason else "")

    def home(self) -> tuple[bool, str]:
        if self.state != DriveState.ENABLED:
            return False, f"home needs the drives ENABLED (state {self.state.name})"
        if self.moving or self.queue.active:
            return False, "legs are moving (or a trajectory is queued): stop first"
        p = self.params
        self._ramp = _move_to(self.x_d, self.home_lengths, self.time, p.home_velocity, p.home_acceleration, p.home_jerk)
        self.state = DriveState.HOMING
        self._clear_stream()
        return True, f"homing to mid-stroke ({self._ramp.traj.duration:.2f} s)"

    def setpoint(self, stamp: float, lengths: FloatArray, arrival: float | None = None) -> tuple[bool, str]:
        """Offer one setpoint (6,) m applying at time `stamp` (s). Refused unless ENABLED; a refusal
        for a limit stops the drive with a FAULT."""
        x = np.asarray(lengths, dtype=np.float64)
        if self.state != DriveState.ENABLED:
            self.setpoints_refused += 1
            return False, f"setpoint ignored: drive is {self.state.name}"
        if self.queue.active:
            self.setpoints_refused += 1
            return False, f"setpoint ignored: trajectory {self.queue.trajectory_id} is executing (the jog stream waits)"
        why = self._refusal(x, stamp)
        if why:
            self.setpoints_refused += 1
            self.stop(why)
            return False, why
        if self._stamps and stamp <= self._stamps[-1]:
            self.setpoints_refused += 1
            return False, f"setpoint stamp {stamp:.6f} s not after the previous {self._stamps[-1]:.6f} s: ignored"
        if self._stamps:
            self._v_stream = (x - self._points[-1]) / (stamp - self._stamps[-1])
        else:
            self._v_stream = np.zeros(6)
        self._stamps.append(stamp)
        self._points.append(x)
        self._last_valid_arrival = self.time if arrival is None else arrival
        self.setpoints_accepted += 1
        self._stream_interrupted = False
        return True, ""

    def offer_segment(self, seg: LegSegment) -> tuple[bool, str]:
        """Queue a leg-space trajectory segment (samples at driver-clock times). Refused unless ENABLED
        and no jog stream is moving; a refused segment of the executing trajectory stops the drive
        under control with a FAULT naming the leg."""
        if self.state != DriveState.ENABLED:
            self.queue.segments_refused += 1
            return False, f"trajectory {seg.trajectory_id} segment {seg.sequence} ignored: drive is {self.state.name}"
        if self._stamps and self._stamps[-1] > self.time - self.params.extrapolation_limit:
            self.queue.segments_refused += 1
            return False, (f"trajectory {seg.trajectory_id} segment {seg.sequence} refused: the jog stream is active "
                           "(setpoints are still due)")
        running = self.queue.active and self.queue.trajectory_id == seg.trajectory_id
        ok, why = self.queue.offer(seg, self.time, self.x_d, not self.moving, (self.stroke_min, self.stroke_max))
        if ok:
            # the trajectory takes over from a jog stream that has ended: its last setpoints, still
            # held, must not pull the legs back to where the jog ended once the trajectory is done
            self._clear_stream()
        elif running:
            self.stop(why)
        return ok, why

    def _refusal(self, x: FloatArray, stamp: float) -> str:
        if x.shape != (6,) or not np.all(np.isfinite(x)):
            return f"setpoint refused: need 6 finite leg lengths (m), got {np.asarray(x).tolist()}"
        tol = self.params.stroke_tolerance
        bad = [f"{LEG_NAMES[i]} = {x[i]:.6f} m" for i in range(6)
               if x[i] < self.stroke_min[i] - tol or x[i] > self.stroke_max[i] + tol]
        if bad:
            return (f"setpoint refused: {', '.join(bad)} beyond the driver's stroke "
                    f"[{self.stroke_min.min():.4f}, {self.stroke_max.max():.4f}] m")
        if self._points:
            # against the stream carried on to this stamp: a setpoint after a few lost ones (a
            # best-effort stream) is no jump, a setpoint off the stream's motion is
            ref = self._points[-1] + self._v_stream * max(stamp - self._stamps[-1], 0.0)
            what = "the stream's previous setpoints carried on to its stamp"
        else:
            ref, what = self.x_d, "its desired position"
        jump = np.abs(x - ref)
        k = int(np.argmax(jump))
        if jump[k] > self.params.max_setpoint_jump:
            return (f"setpoint refused: {LEG_NAMES[k]} jumps {jump[k] * 1e3:.3f} mm from {what} "
                    f"(limit {self.params.max_setpoint_jump * 1e3:.3f} mm)")
        return ""

    def _clear_stream(self) -> None:
        self._stamps.clear()
        self._points.clear()
        self._v_stream = np.zeros(6)

    def _desired_from_stream(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired position, velocity, acceleration at t: linear interpolation between the
        setpoints around t (acceleration from the slopes of the neighbouring segments); after the
        newest setpoint, its velocity held (first-order extrapolation); before the oldest, hold."""
        stamps, pts = self._stamps, self._points
        while len(stamps) > 3 and stamps[2] <= t:  # keep one segment behind t for the acceleration
            stamps.popleft()
            pts.popleft()
        n = len(stamps)
        if n == 1 or t <= stamps[0]:
            return pts[0].copy(), np.zeros(6), np.zeros(6)
        k = 1
        while k < n - 1 and stamps[k] < t:
            k += 1
        t0, t1 = stamps[k - 1], stamps[k]
        v = (pts[k] - pts[k - 1]) / (t1 - t0)
        if t >= t1:  # beyond the newest setpoint
            return pts[k] + v * (t - t1), v, np.zeros(6)
        x = pts[k - 1] + v * (t - t0)
        if k >= 2:
            v_prev = (pts[k - 1] - pts[k - 2]) / (t0 - stamps[k - 2])
            a = (v - v_prev) / (0.5 * (t1 - stamps[k - 2]))
        else:
            a = np.zeros(6)
        return x, v, a

    def _hold_here(self) -> None:
        self.x_d = self.bank.measured.copy()
        self.v_d = np.zeros(6)
        self.a_d = np.zeros(6)
        self._clear_stream()

    # ---------------------------------------------------------------- one servo period
    def step(self, now: float | None = None) -> None:
        """Advance one servo period; `now` (s) is the clock the setpoint stamps refer to."""
        self.time = self.time + self.dt if now is None else float(now)
        if self._t_start is None:
            self._t_start = self.time
        t = self.time
        p = self.params
        if self.state == DriveState.ENABLED and self.queue.active:
            d = self.queue.desired(t)
            if d.dry:
                why = (f"trajectory {self.queue.trajectory_id}: queue ran dry while moving (no segment after "
                       f"t = {self.queue.queued_until:.3f} s along it)")
                self.x_d, self.v_d, self.a_d = d.x, d.v, np.zeros(6)
                self.stop(why)
            else:
                self.x_d, self.v_d, self.a_d = d.x, d.v, d.a
        elif self.state == DriveState.ENABLED and self._stamps:
            late = t - self._stamps[-1]
            if late > p.extrapolation_limit and np.max(np.abs(self._v_stream)) > p.moving_velocity:
                # the stream stopped while moving: controlled stop, and a FAULT once at rest (a stream
                # that resumes later is not followed: the planner must start a new motion)
                self.stop(f"watchdog: setpoint stream interrupted while moving (no setpoint for "
                          f"{late * 1e3:.0f} ms past the last one)")
                self._stream_interrupted = True
            elif late > p.extrapolation_limit:
                # the stream ended at (near) rest: hold where its extrapolation got to at the limit; never
                # creep on below moving_velocity with no setpoint coming
                self.x_d, _, _ = self._desired_from_stream(self._stamps[-1] + p.extrapolation_limit)
                self.v_d, self.a_d = np.zeros(6), np.zeros(6)
                self._clear_stream()
            else:
                self.x_d, self.v_d, self.a_d = self._desired_from_stream(t)
        if self.state in (DriveState.STOPPING, DriveState.HOMING) and self._ramp is not None:
            self.x_d, self.v_d, self.a_d, done = self._ramp.at(t)
            if done:
                self.v_d, self.a_d = np.zeros(6), np.zeros(6)
                self._ramp = None
                if self.state == DriveState.STOPPING and self._pending_fault:
                    self.state, self.fault = DriveState.FAULT, self._pending_fault
                else:
                    self.state = DriveState.ENABLED
                self._pending_fault = ""
                self._clear_stream()
        if self._stream_interrupted and t - self._last_valid_arrival > p.watchdog_timeout:
            why = f"watchdog: no valid setpoint for {p.watchdog_timeout * 1e3:.0f} ms while moving"
            self._stream_interrupted = False
            if self.state == DriveState.STOPPING:
                self._pending_fault = with_consequence(self._pending_fault, why)
            elif self.state == DriveState.ENABLED:
                self.state, self.fault = DriveState.FAULT, why
        servo_on = self.state != DriveState.DISABLED
        error = self.x_d - self.bank.measured
        self.bank.step(self.x_d, self.v_d, self.a_d, self.load, servo_on)
        self._check_hard_stop()
        self.sample_time = t + self.dt
        if servo_on and self._measures_tracking:
            self._tracking_error = error
            e = float(np.max(np.abs(error)))
            if e > self.max_tracking_error:
                self.max_tracking_error, self.max_tracking_error_time = e, t
            if self.queue.state == TrajectoryState.RUNNING:
                self.queue.track(e)

    def step_many(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Advance one servo period per time in `times` (n,), s: the same periods as calling `step`
        for each, with the common cases (drives off, holding, executing the trajectory queue) run as
        one compiled batch and the rest (the jog stream, stops, homing, the queue's end, a hard stop)
        period by period. Returns the encoder (n, 6), its velocity (n, 6) and the forces (n, 6) after
        each period (for the joint states)."""
        t = np.asarray(times, dtype=np.float64)
        n = t.size
        meas, vel, frc = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
        k = 0
        while k < n:
            m, xd, vd, ad = self._batchable(t[k:])
            if m == 0:  # one period the careful way
                self.step(float(t[k]))
                meas[k], vel[k], frc[k] = self.bank.measured, self.bank.measured_velocity, self.bank.force
                k += 1
                continue
            servo_on = self.state != DriveState.DISABLED
            before = self.bank.measured.copy()
            done, err, bm, bv, bf = self.bank.steps(xd, vd, ad, self.load, servo_on)
            meas[k : k + done], vel[k : k + done], frc[k : k + done] = bm, bv, bf
            j = k + done - 1
            if self._t_start is None:
                self._t_start = float(t[k])
            self.time = float(t[j])
            self.x_d, self.v_d, self.a_d = xd[done - 1].copy(), vd[done - 1].copy(), ad[done - 1].copy()
            self.sample_time = self.time + self.dt
            if servo_on and self._measures_tracking:
                # tracking error as `step` reports it: desired minus the encoder at the start of the period
                self._tracking_error = xd[done - 1] - (bm[done - 2] if done >= 2 else before)
                e = float(err.max())
                if e > self.max_tracking_error:
                    self.max_tracking_error, self.max_tracking_error_time = e, float(t[k + int(np.argmax(err))])
                if self.queue.state == TrajectoryState.RUNNING:
                    self.queue.track(e)
            self._check_hard_stop()
            k += done
        return meas, vel, frc

    def _batchable(self, t: FloatArray) -> tuple[int, FloatArray, FloatArray, FloatArray]:
        """How many of the periods at t can run as one batch, and their desired states."""
        if self._ramp is not None or self._stream_interrupted or self._stamps:
            return 0, np.empty((0, 6)), np.empty((0, 6)), np.empty((0, 6))
        if self.state == DriveState.ENABLED and self.queue.active:
            m, x, v, a = self.queue.desired_many(t)
            return m, x, v, a
        if self.state in (DriveState.ENABLED, DriveState.DISABLED, DriveState.FAULT):
            n = t.size
            return n, np.broadcast_to(self.x_d, (n, 6)).copy(), np.zeros((n, 6)), np.zeros((n, 6))
        return 0, np.empty((0, 6)), np.empty((0, 6)), np.empty((0, 6))

    def _check_hard_stop(self) -> None:
        """A leg at its mechanical end of travel: hold there, FAULT naming the legs, trajectory aborted."""
        if np.any(self.bank.at_hard_stop) and self.state != DriveState.FAULT:
            legs = [LEG_NAMES[i] for i in np.flatnonzero(self.bank.at_hard_stop)]
            self._hold_here()
            why = f"{', '.join(legs)} hit the mechanical hard stop"
            self.state, self.fault = DriveState.FAULT, with_consequence(self._pending_fault, why)
            self._pending_fault = ""
            self._ramp = None
            self.queue.abort(self.fault)

    def controller_fault(self, why: str, position: FloatArray) -> None:
        """The controller behind the drives stopped the legs itself at `position` (6,) m and says `why`: FAULT,
        holding there, the trajectory aborted (a controller-driven bank only)."""
        if isinstance(self.bank, ControllerBackend):
            self.bank.place(position)
        self._hold_here()
        self._ramp = None
        # the first cause stays the fault's text: a stop already under way for a fault, or a FAULT already
        # declared, was the cause; this is its consequence
        first = self.fault if self.state == DriveState.FAULT else self._pending_fault
        self._pending_fault = ""
        fault = with_consequence(first, why)
        if fault != self.fault or self.state != DriveState.FAULT:
            self.events.append(f"FAULT: {fault}")
        self.state, self.fault = DriveState.FAULT, fault
        self.queue.abort(first or why)

    def update_load(self, position: FloatArray, rotation: FloatArray) -> None:
        """Recompute the legs' gravity load at the true platform pose (called at a low rate)."""
        self.load = self.cell.leg_loads(position, rotation)

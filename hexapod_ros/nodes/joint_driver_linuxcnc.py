"""joint_driver_linuxcnc: the cell's six actuators driven by a running LinuxCNC (a lifecycle node).

The same contract as joint_driver_sim (topics, services, parameters, DriverState, the guard's seal): the
same drive state machine (core.sim.driver: trajectory queue and its checks, REPLACE stops along the path,
homing, jog stream, watchdog) runs `stream_lead` ahead of LinuxCNC and streams one sample of the six drive
lengths per LinuxCNC servo period into LinuxCNC (core.controller.linuxcnc_driver_config says how and why:
streamer -> external offsets, identity kinematics). LinuxCNC commands each sample at its own time, and keeps
what a controller keeps: machine on / E-stop, soft limits, following errors, limit switches, amplifier
faults. Each of those becomes a FAULT naming LinuxCNC's message.

LinuxCNC must be running with the driver configuration before this node is configured (`hexapod cell
--controller linuxcnc` starts it; by hand: docs/linuxcnc.md). `enable` switches LinuxCNC's machine on (E-stop reset,
on, homed from the absolute encoders, MDI mode); `disable` switches it off.

Timing: the state machine's clock is the time each sample is commanded by LinuxCNC (the node re-estimates
it from the stream's consumption every wake-up; DriverState.servo_period_jitter_* report the deviation).
A stop asked of this driver (stop service, watchdog) takes effect after the samples already handed over,
at most `stream_lead` later; a planner's REPLACE arrives its own stop lead ahead and is exact. LinuxCNC's
following-error trip acts in the next servo period; an E-stop or machine-off sent through NML goes through
LinuxCNC's task first (docs/linuxcnc.md, Stops: 25-33 ms measured by benchmarks/bench_linuxcnc_stops.py).

Supervision of LinuxCNC itself (core.controller.linuxcnc_health): its processes (rtapi_app with the servo thread,
the task controller, io, linuxcncsvr) and the servo thread's progress are watched every 20 ms (40 ms at rest). When one stops,
the driver trips the stream guard (the legs stop in LinuxCNC's servo thread, if it still runs), declares a FAULT
naming the part, and leaves LinuxCNC's HAL, so that LinuxCNC can be restarted; `enable` connects to the
LinuxCNC running then, or says plainly that none runs. A stream that runs dry (the bridge stalled past
`stream_lead`) is stopped by LinuxCNC's stream guard at the cell's leg acceleration and is a FAULT too.

With simulated drives (drives_sim.hal) the node also simulates the machine behind them: the as-built cell
(`as_built_file`, every error source) driven by the drive commands LinuxCNC outputs (recorded by HAL every
servo period) gives the platform's true pose on /hexapod/sim/ground_truth, as joint_driver_sim does.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from collections import deque
from typing import Any

import numpy as np
import rclpy.utilities
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from hexapod_ros.core.controller.linuxcnc_config import SERVO_PERIOD
from hexapod_ros.core.controller.linuxcnc_driver_config import STREAM_DELAY_PERIODS, follower_lead
from hexapod_ros.core.controller.linuxcnc_health import ServoProgress
from hexapod_ros.core.controller.servo_clock import ServoClock
from hexapod_ros.core.controller.stream_follower import CommandFollower
from hexapod_ros.core.errors import ConfigurationError, HexapodError
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams
from hexapod_ros.core.sim.driver import DriverParams, DriveState, SimulatedDriver
from hexapod_ros.core.stamps import split_seconds
from hexapod_ros.linuxcnc.connection import counts_of
from hexapod_ros.nodes.common import autostart, run_node
from hexapod_ros.nodes.held_off import HeldOffWatch
from hexapod_ros.nodes.joint_driver_sim import JointDriverSim
from hexapod_ros.resources import config_dir

#: joint_driver_sim's parameters of its simulated drives (and every `actuator.*`): not this driver's
SIMULATOR_ONLY_PARAMS = frozenset({"servo_rate", "initial_lengths", "batch_period", "idle_batch_period"})
TRACKING_WARN = 10e-6  # m: a tracking error worth a line in the log (the contract's bound is 20 µm)
LATE_PERSIST = 20  # readings an offset of LinuxCNC's clock must persist (re-anchored at rest only: 0.8 s at rest_bridge_period)
REARM_TIMEOUT = 0.5  # s an enable waits for LinuxCNC's stream guard to open again
WATCH_PERIOD, WATCH_PERIOD_AT_REST = 0.02, 0.04  # s between looks at LinuxCNC's health (processes, errors, state)
REARM_HOLD = 0.004  # s the guard latch's reset is held, and then left before it is read (several servo periods)


def leg_names_in(message: str) -> str:
    """LinuxCNC's message with each 'joint N' named by its leg ('joint 0 (leg_1)')."""
    return re.sub(r"[Jj]oint (\d)", lambda m: f"{m.group(0)} ({LEG_NAMES[int(m.group(1))]})"
                  if int(m.group(1)) < 6 else m.group(0), message)


class JointDriverLinuxCnc(JointDriverSim):
    """Thin ROS shell: the drive state machine of joint_driver_sim over LinuxCNC's sample stream."""

    def __init__(self) -> None:
        super().__init__("joint_driver_linuxcnc")
        # the simulated drives' own parameters are not this driver's: LinuxCNC's drives are tuned in its HAL and INI,
        # its servo runs at SERVO_PERIOD. Undeclared, so that neither `ros2 param` nor a parameters file can set them;
        # one given at start-up is refused by name when the driver configures (issue 38 §1)
        given = sorted(n for n in self._parameter_overrides if n in SIMULATOR_ONLY_PARAMS or n.startswith("actuator."))
        for name in [n for n in list(self._parameters) if n in SIMULATOR_ONLY_PARAMS or n.startswith("actuator.")]:
            self.undeclare_parameter(name)
        self._refused_params = given
        desc = ParameterDescriptor
        self.declare_parameter("stream_lead", 0.1, desc(
            description="s of samples handed to LinuxCNC ahead of time (0.02..1): covers the bridge's stalls; a "
                        "stop of this driver takes effect after them", read_only=True))
        self.declare_parameter("bridge_period", 0.005, desc(
            description="s between the bridge's wake-ups (it refills the stream, reads the feedback)", read_only=True))
        self.declare_parameter("rest_bridge_period", 0.04, desc(
            description="s between the bridge's wake-ups while the legs are at rest, nothing is queued and no jog or "
                        "stop runs (bridge_period..stream_lead / 2): a wake-up costs about 1 ms of CPU whatever its "
                        "samples (the idle driver's largest cost); a command waits at most this for its first "
                        "samples, which still go stream_lead ahead; a hold-off at rest longer than stream_lead minus "
                        "this is an underrun at rest (nothing moves; a warning)", read_only=True))
        self.declare_parameter("linuxcnc_timeout", 10.0, desc(
            description="s LinuxCNC may take to switch on and home", read_only=True))
        self._link: Any = None
        self._machine: ActuatorBank | None = None
        self._nml_lock = threading.Lock()  # LinuxCNC's command and status channels (services vs. the bridge)
        self._base = np.zeros(6)
        self._count_base = np.zeros(6, dtype=np.int64)
        self._machine_on = False
        self._servo_clock = ServoClock(SERVO_PERIOD, persist=LATE_PERSIST)  # LinuxCNC's servo clock, as the stream shows it
        self._ring = np.zeros((1, 6))
        self._underruns_seen = 0
        self._last_fb = np.zeros(6)
        self._last_fb_t = 0.0
        self._periods_commanded = 0
        self._idx_hist = np.zeros(0, dtype=np.int64)  # the sample indices of the last periods (the delay line)
        self._first_index = 1 << 62  # the first sample streamed since the last enable
        self._lost = ""  # why the LinuxCNC under this driver was lost ('' while connected and whole)
        self._progress = ServoProgress()
        self._rearm = 0  # the stream guard's re-arming after an enable: 0 done, 1 to begin, 2 to end, 3 to check
        self._rearm_t = 0.0  # when its last step was taken (monotonic s)
        self._rest_underruns = 0  # underruns at rest (nothing moved; the guard re-armed at once), for diagnostics
        self._pub_thread: threading.Thread | None = None  # the topics' thread (_publish_loop)
        # the joint states due: every js_every-th servo period's encoders from the sampler's rows, (time s, (6,) m),
        # published by the publisher thread in the bursts the bridge reads them in (one DDS wake-up per burst)
        self._js_due: deque[tuple[float, np.ndarray]] = deque(maxlen=2000)
        self._js_every = 10
        self._rows_seen = 0
        self._resting_now = False  # the bridge's wake-ups are rest_bridge_period apart
        self._held = False  # the stream guard holds the legs (it stopped them: the driver has declared the FAULT)

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        from hexapod_ros.core.motion.seal import Verifier, load_key
        from hexapod_ros.linuxcnc.connection import DriverLink

        g = self.get_parameter
        try:
            if self._refused_params:
                raise ConfigurationError(f"{', '.join(self._refused_params)}: parameters of joint_driver_sim's simulated "
                                         "drives, not of joint_driver_linuxcnc (LinuxCNC's drives are tuned in its "
                                         "HAL and INI; its servo period is the driver configuration's)")
            lead = float(g("stream_lead").value)
            if not (np.isfinite(lead) and 0.02 <= lead <= 1.0):
                raise ConfigurationError(f"stream_lead must be in [0.02, 1] s, got {lead}")
            period = float(g("bridge_period").value)
            if not (np.isfinite(period) and 0.001 <= period <= lead / 4):
                raise ConfigurationError(f"bridge_period must be in [0.001, stream_lead / 4] s, got {period}")
            rest = float(g("rest_bridge_period").value)
            if not (np.isfinite(rest) and period <= rest <= lead / 2):
                raise ConfigurationError(f"rest_bridge_period must be in [bridge_period, stream_lead / 2] = "
                                         f"[{period:g}, {lead / 2:g}] s, got {rest}")
            path = str(g("as_built_file").value) or str(config_dir() / "as_built_sim.yaml")
            cell = load_as_built(path, geometry_dir=config_dir())
            dparams = DriverParams(servo_rate=1.0 / SERVO_PERIOD,
                                   watchdog_timeout=float(g("watchdog_timeout").value),
                                   extrapolation_limit=float(g("extrapolation_limit").value),
                                   max_setpoint_jump=float(g("max_setpoint_jump").value),
                                   stop_deceleration=float(g("stop_deceleration").value),
                                   stop_jerk=float(g("stop_jerk").value), home_velocity=float(g("home_velocity").value),
                                   home_acceleration=float(g("home_acceleration").value),
                                   home_jerk=float(g("home_jerk").value))
            for name in ("joint_state_rate", "ground_truth_rate"):
                v = float(g(name).value)
                if not (np.isfinite(v) and 1.0 <= v <= 1.0 / period):
                    raise ConfigurationError(f"{name} must be in [1, 1 / bridge_period] Hz, got {v}")
            self._js_every = max(1, round(1.0 / (SERVO_PERIOD * float(g("joint_state_rate").value))))
            link = DriverLink(timeout=float(g("linuxcnc_timeout").value))
            start = link.feedback()
            aparams = ActuatorParams()
            machine = ActuatorBank(aparams, cell.actuator_errors, cell.hard_stop_min, cell.hard_stop_max,
                                   cell.actuator_errors.real_from_commanded(start), SERVO_PERIOD,
                                   np.random.default_rng(int(g("seed").value)), cell.lost_motion,
                                   None if cell.settling is None else cell.settling.kernel_rows)
            follower = CommandFollower(start, machine)
            driver = SimulatedDriver(cell, dparams, None, start, bank=follower)
            verifier = Verifier(load_key(str(g("seal_key_file").value), self.get_namespace()))
        except HexapodError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._driver = driver
            self._verifier = verifier
            self._link = link
            self._machine = machine
            self._ring = np.broadcast_to(start, (8192, 6)).copy()
        self._truth_period = 1.0 / float(g("ground_truth_rate").value)
        self._create_entities()
        self._publish_state("inactive")
        self.get_logger().info(f"configured: LinuxCNC driver stream (lead {lead * 1e3:.0f} ms), machine behind the "
                               f"drives '{cell.true.name}' ({path})")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        out = super().on_cleanup(state)
        self._disconnect()
        return out

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        out = super().on_shutdown(state)
        self._disconnect()
        return out

    def _disconnect(self) -> None:
        with self._lock:
            link, self._link = self._link, None
        if link is not None:
            link.close()

    # ---------------------------------------------------------------- services
    def _enable(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        """LinuxCNC's machine on (after the samples still queued have run out), then the drive state machine's
        enable at LinuxCNC's position, and LinuxCNC's stream guard re-armed (the legs follow the stream again).
        A LinuxCNC lost since (a process died) is connected again if one runs now."""
        with self._lock:
            drv, link = self._driver, self._link
            label = self.lifecycle_label()
            if drv is None or label != "active":
                resp.success, resp.message = False, f"enable: driver is {label}, not active (lifecycle)"
                return resp
            if link is not None and drv.state in (DriveState.ENABLED, DriveState.HOMING) and self._machine_on:
                resp.success, resp.message = True, f"already {drv.state.name}"
                return resp
            if drv.state == DriveState.STOPPING:
                resp.success, resp.message = False, "stopping: wait until the stop completes, then enable"
                return resp
            self._machine_on = False  # the bridge writes nothing until LinuxCNC is on and re-anchored
        if link is None:
            link = self._reconnect(resp)
            if link is None:
                return resp
        try:
            end = time.monotonic() + float(self.get_parameter("stream_lead").value) + 1.0
            while link.fifo_depth() > 0 and time.monotonic() < end:  # samples from before: let them run out
                time.sleep(0.002)
            self._wait_guard_at_rest(link)
            with self._nml_lock:
                link.poll_error()  # what LinuxCNC said before this enable is not this enable's fault
                link.machine_on()
                base = link.position()
            counts = link.offset_counts()
        except HexapodError as exc:
            resp.success, resp.message = False, f"enable: {leg_names_in(str(exc))}"
            self.get_logger().error(resp.message)
            self._publish_state()
            return resp
        with self._lock:
            self._base, self._count_base = base, counts
            self._follower(drv).place(base)
            self._ring[:] = base
            self._servo_clock.reset()
            self._underruns_seen = link.underruns()
            self._first_index = link.written
            resp.success, resp.message = drv.enable()
            self._held = False
            self._rearm = 1
            self._machine_on = True
        end = time.monotonic() + REARM_TIMEOUT
        while self._rearm and time.monotonic() < end:
            time.sleep(0.002)
        with self._lock:
            rearmed = self._rearm == 0 and self._link is link and not self._held
        if not rearmed:
            why = "LinuxCNC's stream guard did not open again (hxs-stall stays set): the legs stay held"
            with self._lock:
                if self._driver is not None:
                    self._driver.controller_fault(why, self._driver.measured)
            resp.success, resp.message = False, f"enable: {why}"
            self.get_logger().error(resp.message)
            self._publish_state()
            return resp
        resp.message += " (LinuxCNC: machine on, homed, stream guard armed)"
        self.get_logger().info(f"enable: {resp.message}")
        self._publish_state()
        return resp

    def _reconnect(self, resp: Trigger.Response) -> Any:
        """A link to the LinuxCNC running now, after the last one was lost; None (resp says why) if none runs."""
        from hexapod_ros.linuxcnc.connection import DriverLink

        try:
            link = DriverLink(timeout=float(self.get_parameter("linuxcnc_timeout").value))
        except HexapodError as exc:
            resp.success = False
            resp.message = (f"enable: LinuxCNC is not running here ({exc}); it was lost: {self._lost or 'not connected'}. "
                            "Start LinuxCNC with the driver configuration again (hexapod cell --controller linuxcnc "
                            "restarts it), then enable")
            self.get_logger().error(resp.message)
            return None
        with self._lock:
            self._link = link
            self._lost = ""
            self._progress.reset(time.monotonic())
            self._idx_hist = np.zeros(0, dtype=np.int64)
        self.get_logger().info(f"connected to LinuxCNC again ({link.parts.describe()})")
        return link

    @staticmethod
    def _wait_guard_at_rest(link: Any, timeout: float = 3.0) -> None:
        """Until the stream guard's output has stopped moving (a stop it made has ended): re-anchoring on a
        moving leg would step it."""
        end = time.monotonic() + timeout
        last = link.guard_output()
        while time.monotonic() < end:
            time.sleep(0.02)
            now = link.guard_output()
            if np.max(np.abs(now - last)) < 1e-9:
                return
            last = now
        raise HexapodError(f"LinuxCNC's stream guard still moves the legs after {timeout:.0f} s")

    def _disable(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        with self._lock:
            drv, link = self._driver, self._link
            label = self.lifecycle_label()
            if drv is None or label != "active":
                resp.success, resp.message = False, f"disable: driver is {label}, not active (lifecycle)"
                return resp
            resp.success, resp.message = drv.disable()
            if not resp.success:
                return resp
            self._machine_on = False
        if link is None:
            resp.message += f" (LinuxCNC not connected: {self._lost})"
            self._publish_state()
            return resp
        with self._nml_lock:
            try:
                link.machine_off()
            except HexapodError as exc:
                resp.message += f" (LinuxCNC: {exc})"
        resp.message += " (LinuxCNC: machine off)"
        self.get_logger().info(f"disable: {resp.message}")
        self._publish_state()
        return resp

    # ---------------------------------------------------------------- the bridge
    def _servo_loop(self) -> None:
        """The bridge, every `bridge_period`: read what LinuxCNC did (the sampler's drive commands, its feedback),
        estimate when the next samples will be commanded, run the drive state machine for the periods up to
        `stream_lead` ahead and write their samples; every 20 ms (40 at rest), LinuxCNC's health and errors. Nothing here
        waits on DDS: a publish can block (a reliable writer's history full of samples a slow reader has not
        acknowledged: 200 ms and more seen), and a bridge held that long runs the stream dry. The topics go out
        from the publisher thread (_publish_loop)."""
        assert self._driver is not None
        self._set_realtime_priority()
        g = self.get_parameter
        periods = float(g("bridge_period").value), float(g("rest_bridge_period").value)
        lead_periods = round(float(g("stream_lead").value) / SERVO_PERIOD)
        now_s = self._wall_clock()
        # streaming, a bridge held off for most of the stream lead: every thread's stack goes to the log (who
        # held it). Not while LinuxCNC is off: enable's NML commands hold the GIL for 100s of ms, harmlessly
        watch = HeldOffWatch(self.get_name() + " bridge", 0.8 * lead_periods * SERVO_PERIOD)
        watch.start()
        try:
            self._bridge_loop(now_s, periods, lead_periods, watch)
        finally:
            watch.close()

    def _bridge_loop(self, now_s: Any, periods: tuple[float, float], lead_periods: int, watch: HeldOffWatch) -> None:
        """The bridge's wake-ups (see _servo_loop) on absolute deadlines, `periods` (bridge_period,
        rest_bridge_period) apart: the second while nothing moves or is about to (JointDriverSim._resting), each
        ticking the held-off watch."""
        next_nml = now_s()
        deadline = last = time.perf_counter()
        resting = False
        while self._running.is_set():
            deadline += periods[1] if resting else periods[0]
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:
                deadline = time.perf_counter()
            tick = time.perf_counter()
            watch.tick(self._machine_on)
            with self._lock:
                drv = self._driver
                if drv is None:
                    break
                n = self._bridge_step(now_s, lead_periods) if self._link is not None else 0
                resting = self._resting(drv)
            self._resting_now = resting
            self._periods.append((tick - last, n))
            last = tick
            t_now = now_s()
            if t_now >= next_nml:  # LinuxCNC's health: every 20 ms, every 40 ms at rest (a FAULT within 0.2 s)
                next_nml = t_now + (WATCH_PERIOD_AT_REST if resting else WATCH_PERIOD)
                self._watch_linuxcnc()

    def _publish_loop(self) -> None:
        """The topics, on a thread of their own: joint states (the encoders of the periods the bridge read since,
        every joint_state_period, or rest_bridge_period at rest: in bursts, as the bridge reads them), the driver
        state and the ground truth, each at its rate."""
        g = self.get_parameter
        js_period = 1.0 / float(g("joint_state_rate").value)
        rest_period = max(js_period, float(g("rest_bridge_period").value))
        state_period = 1.0 / max(float(g("state_rate").value), 1.0)
        now_s = self._wall_clock()
        next_js = next_state = next_truth = now_s()
        while self._running.is_set():
            t_now = now_s()
            due = min(next_js, next_state, next_truth)
            if self._resting_now:  # at rest one wake-up per burst of joint states: the others go out with it
                due = max(due, next_js)
            if due > t_now:
                time.sleep(min(due - t_now, 0.05))
                continue
            try:
                if t_now >= next_js:
                    every = rest_period if self._resting_now else js_period
                    next_js = max(next_js + every, t_now - every)
                    self._publish_joint_state(t_now)
                if t_now >= next_state:
                    next_state = max(next_state + state_period, t_now - state_period)
                    self._state_timer()
                if t_now >= next_truth:
                    next_truth = max(next_truth + self._truth_period, t_now - self._truth_period)
                    self._publish_truth(t_now)
            except Exception:
                if not rclpy.utilities.ok():
                    return
                raise

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        out = super().on_activate(state)
        self._pub_thread = threading.Thread(target=self._publish_loop, name="publisher", daemon=True)
        self._pub_thread.start()
        return out

    def _halt_thread(self) -> None:
        super()._halt_thread()
        thread, self._pub_thread = self._pub_thread, None
        if thread is not None:
            thread.join(timeout=2.0)

    def _bridge_step(self, now_s: Any, lead_periods: int) -> int:
        """One wake-up's stream work (under the node lock); returns the samples written."""
        drv, link = self._driver, self._link
        assert drv is not None and link is not None
        rows = link.read_samples()
        t_read = now_s()
        self._progress.rows(rows.shape[0], time.monotonic())
        if rows.shape[0]:  # the joint states due: row k of n was recorded about (n - 1 - k) periods before the read
            n_rows = rows.shape[0]
            ks = np.arange(-self._rows_seen % self._js_every, n_rows, self._js_every)
            self._rows_seen += n_rows
            enc = rows[ks, 6:12] * 1e-3
            stamps = (t_read - (n_rows - 1 - ks) * SERVO_PERIOD).tolist()
            for j, t_k in enumerate(stamps):
                self._js_due.append((t_k, enc[j]))
        cmd_err = self._command_error(rows)
        if rows.shape[0] and self._machine is not None:  # the machine behind the drives, every servo period
            x = np.ascontiguousarray(rows[:, :6] * 1e-3)
            v = np.diff(np.vstack([self._machine_cmd_last(x[0]), x]), axis=0) / SERVO_PERIOD
            self._machine.steps(x, np.ascontiguousarray(v), np.zeros_like(x), drv.load, self._machine_on)
            self._last_cmd = x[-1].copy()
            self._periods_commanded += rows.shape[0]
        t0 = now_s()
        depth = link.fifo_depth()
        t1 = now_s()
        t = 0.5 * (t0 + t1)
        consumed = link.written - depth
        # the drives' encoders now (the joint states, the tracking error): the sampler's newest row holds them
        # (it runs last in the servo thread, after the pins were written); six HAL pin look-ups by name cost
        # more than the rest of a wake-up at rest
        fb = rows[-1, 6:12] * 1e-3 if rows.shape[0] else link.feedback()
        if not self._machine_on:
            return 0
        # the sample emitted in the current period is consumed - 1, some time in the last servo period (the
        # middle of it is taken); LinuxCNC commands it STREAM_DELAY_PERIODS later. A reading the bridge was
        # descheduled across (another thread had the GIL) says nothing about LinuxCNC's clock: skipped
        estimate = t + (STREAM_DELAY_PERIODS - 0.5) * SERVO_PERIOD - (consumed - 1) * SERVO_PERIOD
        self._servo_clock.reading(estimate, t1 - t0 < 2e-4, self._at_rest(drv))
        under = self._guard_step(drv, link, lead_periods)
        n = consumed + lead_periods - link.written
        if n <= 0:
            return 0
        first = link.written
        # while the legs move the samples' clock slews to the anchor, never steps (ServoClock.sample_times)
        times = self._servo_clock.sample_times(first, n, None if self._at_rest(drv) else drv.time)
        if times[0] <= drv.time:  # the clock never runs back (a re-estimate within the smoothing)
            times = drv.time + SERVO_PERIOD * np.arange(1, n + 1, dtype=np.float64)
        drv.step_many(times)
        x, v = self._follower(drv).take()
        wrote: int = link.write(counts_of(x + follower_lead(v), self._base, self._count_base), first)
        if wrote and self._rearm == 1:  # samples at the legs' position in the FIFO: the guard may follow them
            link.rearm_begin()
            self._rearm, self._rearm_t = 2, time.monotonic()
        ring = self._ring
        idx = (first + np.arange(wrote)) % ring.shape[0]
        ring[idx] = x[:wrote]
        # the tracking error: each period's sample against the encoders after LinuxCNC commanded it (sampler)
        if cmd_err is None or self._held:  # a stop the stream guard made is not a tracking error of the stream
            return wrote
        err = cmd_err[1]
        drv._tracking_error = err
        e = max(float(np.max(np.abs(err))), cmd_err[0])
        if e > drv.max_tracking_error:
            drv.max_tracking_error, drv.max_tracking_error_time = e, t
        if e > TRACKING_WARN:  # what the stream and the clock did when it happened, for the cell's log
            clock = self._servo_clock
            self.get_logger().warn(
                f"tracking error {e * 1e6:.1f} µm (sample {first - 1}, stream depth {depth}, late clock readings "
                f"{clock.late_readings}, re-anchorings {clock.reanchorings}, underruns {under})",
                throttle_duration_sec=1.0)
        if drv.queue.active:
            drv.queue.track(e)
        self._last_fb, self._last_fb_t = fb, t
        return wrote

    def _guard_step(self, drv: SimulatedDriver, link: Any, lead_periods: int) -> int:
        """LinuxCNC's stream guard, each wake-up: the re-arming after an enable, and a latch found set (the FIFO
        ran dry: the bridge was later than stream_lead; or the driver tripped it) while the machine is on: a
        FAULT, the legs stopped and held in LinuxCNC's servo thread. Returns the underrun count."""
        under: int = link.underruns()
        now = time.monotonic()
        if self._rearm and not self._at_rest(drv):  # a motion began before the guard followed again
            self._rearm, self._held = 0, True
            drv.controller_fault("LinuxCNC's stream guard was re-arming when a motion began: the legs stay held",
                                 link.feedback())
            self._ring[:] = drv.bank.measured
            return under
        if self._rearm == 2:  # the latch's reset held over a few servo periods (wake-ups can come back to back)
            if now - self._rearm_t >= REARM_HOLD:
                link.rearm_end()
                self._rearm, self._rearm_t = 3, now
            return under
        latched = link.stall_latched()
        if self._rearm == 3:
            if now - self._rearm_t < REARM_HOLD:
                return under
            self._rearm = 0
            self._underruns_seen = under
            if latched:
                self._held = True
            return under
        if latched and not self._held and self._rearm == 0:
            missed = under - self._underruns_seen
            if self._at_rest(drv):
                # nothing moved: the guard latched its own position (a bridge held off at rest); it follows the
                # hold samples again at once, a warning and a count, no FAULT
                self._rest_underruns += 1
                self.get_logger().warn(f"stream underrun at rest: the FIFO ran dry for {missed} servo period(s) (the "
                                       f"bridge was held off more than stream_lead = {lead_periods} ms); nothing moved, "
                                       "LinuxCNC's stream guard re-armed", throttle_duration_sec=1.0)
                self._rearm = 1
            else:
                if missed > 0:
                    why = (f"stream underrun: the FIFO ran dry for {missed} servo period(s) (the bridge was more than "
                           f"stream_lead = {lead_periods} ms late); LinuxCNC's stream guard stopped the legs at the "
                           "cell's leg acceleration and holds them")
                else:
                    why = "LinuxCNC's stream guard stopped the legs (tripped) and holds them"
                self._held = True
                drv.controller_fault(why, link.feedback())
                self._ring[:] = drv.bank.measured
        self._underruns_seen = under
        return under

    @staticmethod
    def _at_rest(drv: SimulatedDriver) -> bool:
        """No leg moves and none is about to: no trajectory queued or running, no homing or stop under way."""
        return not (drv.moving or drv.queue.active or drv.state in (DriveState.HOMING, DriveState.STOPPING))

    @staticmethod
    def _follower(drv: SimulatedDriver) -> CommandFollower:
        bank = drv.bank
        assert isinstance(bank, CommandFollower)
        return bank

    def _command_error(self, rows: np.ndarray) -> tuple[float, np.ndarray] | None:
        """The tracking error: (max over the rows' periods of |sample - the encoders after LinuxCNC commanded it|
        m, the last period's (6,) m) for the sampler's rows (n, 13); the command of period k is the sample
        emitted STREAM_DELAY_PERIODS before. None when no row has a sample streamed since the enable."""
        idx_all = np.concatenate([self._idx_hist, rows[:, 12].astype(np.int64)])
        self._idx_hist = idx_all[-STREAM_DELAY_PERIODS:]
        if rows.shape[0] == 0 or idx_all.size < STREAM_DELAY_PERIODS + rows.shape[0]:
            return None
        src = idx_all[: rows.shape[0]]
        ok = src >= self._first_index
        if not self._machine_on or not np.any(ok):
            return None
        err = self._ring[src[ok] % self._ring.shape[0]] - rows[ok, 6:12] * 1e-3
        return float(np.max(np.abs(err))), err[-1]

    def _machine_cmd_last(self, first: np.ndarray) -> np.ndarray:
        last = getattr(self, "_last_cmd", None)
        return first if last is None else last

    def _watch_linuxcnc(self) -> None:
        """LinuxCNC's errors and state (every 20 ms, 40 at rest): a message, a machine that went off, an offset held at a
        soft limit become a FAULT naming it."""
        link = self._link
        if link is None:
            return
        try:
            lost = link.lost() or self._progress.stalled(time.monotonic(), link.rows_waiting())
        except Exception as exc:  # its HAL is not there any more
            lost = f"LinuxCNC's HAL does not answer ({exc})"
        if lost:
            self._declare_lost(link, lost)
            return
        if not self._nml_lock.acquire(blocking=False):
            return  # a service is switching LinuxCNC on or off: it reads the channels itself
        try:
            msg = link.poll_error()
            on = link.task_state() == link.lcnc.STATE_ON
            limited = link.eoffset_limited()
            fb = link.feedback()
        except HexapodError as exc:
            msg, on, limited, fb = str(exc), False, False, self._last_fb
        finally:
            self._nml_lock.release()
        with self._lock:
            drv = self._driver
            if drv is None:
                return
            why = ""
            if msg:
                why = f"LinuxCNC: {leg_names_in(msg)}"
                self.get_logger().error(why)
            if self._machine_on and not on:
                why = why or "LinuxCNC: the machine was switched off (E-stop or machine off outside the driver)"
                self._machine_on = False
            elif limited and self._machine_on:
                why = why or "LinuxCNC: a leg's stream was held at its soft limit (motion.eoffset-limited)"
            if why and drv.state != DriveState.DISABLED:
                if not on:
                    drv.controller_fault(why, fb)
                    self._ring[:] = fb
                else:
                    drv.stop(why)

    def _declare_lost(self, link: Any, what: str) -> None:
        """A part of LinuxCNC stopped: trip the stream guard (the legs stop in the servo thread, if it runs), FAULT
        naming the part, and leave LinuxCNC's HAL so that it can be restarted (enable connects again)."""
        why = f"LinuxCNC lost: {what}"
        try:
            link.trip()
            fb = link.feedback()
        except Exception:  # HAL's memory went with it: the last feedback read
            fb = self._last_fb
        with self._lock:
            if self._link is not link:
                return
            self._link = None
            self._lost = why
            self._machine_on = False
            self._rearm = 0
            self._held = False
            self._servo_clock.timing.clear()  # LinuxCNC's servo statistics end with it
            drv = self._driver
            if drv is not None:
                drv.controller_fault(why, fb)
                self._ring[:] = fb
        self.get_logger().error(f"FAULT: {why}; the driver left LinuxCNC's HAL (enable connects to a LinuxCNC "
                                "started again)")
        with self._nml_lock:
            link.close()

    def _publish_joint_state(self, t: float) -> None:
        """LinuxCNC's joint feedback: the drives' encoders of every js_every-th servo period, as the bridge read them
        from the sampler since the last call (stamped with their periods' times), m; velocity from the sample
        before; no effort. Nothing while LinuxCNC is not connected (no feedback to report)."""
        with self._lock:
            due = list(self._js_due) if self._link is not None else []
            self._js_due.clear()
        for t_fb, fb in due:
            prev, t_prev = getattr(self, "_js_prev", (fb, t_fb))
            vel = (fb - prev) / (t_fb - t_prev) if t_fb > t_prev else np.zeros(6)
            self._js_prev = (fb, t_fb)
            self._js_pub.publish(self._js_message(*split_seconds(t_fb), fb, vel, np.zeros(6)))

    def servo_statistics(self) -> tuple[float, float, float]:
        """(LinuxCNC's servo rate Hz as the stream saw it, p99 |sample time - when commanded| s, max)."""
        tim = np.abs(np.array(self._servo_clock.timing))
        per = np.array(self._periods)
        if tim.size < 10 or per.shape[0] < 10:
            return 0.0, 0.0, 0.0
        return float(per[:, 1].sum() / per[:, 0].sum()), float(np.percentile(tim, 99)), float(tim.max())


    HARDWARE_ID = "LinuxCNC (driver configuration)"

    def _extra_diagnostics(self) -> list[tuple[str, str]]:
        """LinuxCNC's own measure of its servo thread (timedelta): the shortest and longest period, the jitter."""
        with self._lock:
            link = self._link
            if link is None:
                return []
            try:
                lo, hi, jitter = link.servo_periods()
            except Exception:  # a configuration without timedelta (written by an older version): nothing to add
                return []
        return [("linuxcnc_servo_period_min_ms", f"{lo * 1e3:.3f}"), ("linuxcnc_servo_period_max_ms", f"{hi * 1e3:.3f}"),
                ("linuxcnc_servo_jitter_ms", f"{jitter * 1e3:.3f}"),
                ("linuxcnc_late_clock_readings", str(self._servo_clock.late_readings)),
                ("linuxcnc_clock_reanchorings", str(self._servo_clock.reanchorings)),
                ("linuxcnc_underruns_at_rest", str(self._rest_underruns))]


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(0.002)
    # Fast DDS's synchronous publication sends in the caller's thread and can block there (a slow reliable
    # reader); rclpy holds the GIL meanwhile, so it would hold the bridge too: this node publishes asynchronously
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    return run_node(lambda: autostart(JointDriverLinuxCnc()), "joint_driver_linuxcnc", args)


if __name__ == "__main__":
    raise SystemExit(main())

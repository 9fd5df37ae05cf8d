"""joint_driver_linuxcnc: the cell's six actuators driven by a running LinuxCNC (a lifecycle node).

The drivers' contract (nodes.joint_driver_node: topics, services, DriverState, the guard's seal) over the LinuxCNC
backend: the drive state machine (core.controller.drive: trajectory queue and its checks, REPLACE stops along the
path, homing, jog stream, watchdog) runs `stream_lead` ahead of LinuxCNC and streams one sample of the six drive
lengths per LinuxCNC servo period into LinuxCNC (core.controller.linuxcnc_stream, each wake-up of the bridge;
core.controller.linuxcnc_driver_config says how and why: streamer -> external offsets, identity kinematics).
Parameters: nodes.driver_tables.LINUXCNC_TABLE (`joint_driver_linuxcnc --help`); joint_driver_sim's own (its
simulated drives': `actuator.*`, servo_rate, batch periods, initial_lengths) are refused by name.
LinuxCNC commands each sample at its own time, and keeps what a controller keeps: machine on / E-stop, soft
limits, following errors, limit switches, amplifier faults. Each of those becomes a FAULT naming LinuxCNC's message.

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
from typing import Any

import numpy as np
import rclpy.utilities
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from std_srvs.srv import Trigger

from hexapod_ros.core.controller.drive import DriverParams, DriveState, DriveStateMachine
from hexapod_ros.core.controller.linuxcnc_config import SERVO_PERIOD
from hexapod_ros.core.controller.linuxcnc_stream import LinuxCncStream
from hexapod_ros.core.controller.simulated import simulated_bank
from hexapod_ros.core.controller.stream_follower import CommandFollower
from hexapod_ros.core.errors import ConfigurationError, HexapodError
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.sim.actuator import ActuatorParams
from hexapod_ros.core.stamps import split_seconds
from hexapod_ros.nodes.common import autostart, run_node
from hexapod_ros.nodes.driver_tables import LINUXCNC_TABLE, LIVE_DRIVER_PARAMS, SIMULATOR_ONLY_PARAMS
from hexapod_ros.nodes.held_off import HeldOffWatch
from hexapod_ros.nodes.joint_driver_node import JointDriverNode
from hexapod_ros.nodes.parameters import print_help_and_exit

REARM_TIMEOUT = 0.5  # s an enable waits for LinuxCNC's stream guard to open again
WATCH_PERIOD, WATCH_PERIOD_AT_REST = 0.02, 0.04  # s between looks at LinuxCNC's health (processes, errors, state)


def leg_names_in(message: str) -> str:
    """LinuxCNC's message with each 'joint N' named by its leg ('joint 0 (leg_1)')."""
    return re.sub(r"[Jj]oint (\d)", lambda m: f"{m.group(0)} ({LEG_NAMES[int(m.group(1))]})"
                  if int(m.group(1)) < 6 else m.group(0), message)


class JointDriverLinuxCnc(JointDriverNode):
    """The drivers' shell over the drive state machine streaming to LinuxCNC."""

    HARDWARE_ID = "LinuxCNC (driver configuration)"
    _max_rate_text = "1 / bridge_period"

    def __init__(self) -> None:
        super().__init__("joint_driver_linuxcnc", LINUXCNC_TABLE)
        # the simulated drives' own parameters are not this driver's: LinuxCNC's drives are tuned in its HAL and INI,
        # its servo runs at SERVO_PERIOD. Not declared, so that neither `ros2 param` nor a parameters file can set
        # them; one given at start-up is refused by name when the driver configures
        self._refused_params = [n for n in self._unknown_params
                                if n in SIMULATOR_ONLY_PARAMS or n.startswith("actuator.")]
        other = [n for n in self._unknown_params if n not in self._refused_params]
        if other:
            self.get_logger().warn(f"not parameters of joint_driver_linuxcnc (ignored): {', '.join(other)}")
        self._link: Any = None
        self._nml_lock = threading.Lock()  # LinuxCNC's command and status channels (services vs. the bridge)
        self._stream: LinuxCncStream | None = None
        self._lost = ""  # why the LinuxCNC under this driver was lost ('' while connected and whole)
        self._pub_thread: threading.Thread | None = None  # the topics' thread (_publish_loop)
        self._resting_now = False  # the bridge's wake-ups are rest_bridge_period apart
        self._warned: dict[str, float] = {}  # the stream's warnings, by kind: when each was last logged
        self._js_prev: tuple[np.ndarray, float] | None = None

    def _max_rate(self, values: dict[str, Any]) -> float:
        return 1.0 / float(values["bridge_period"])

    def _warn(self, kind: str, text: str) -> None:
        """The stream's warnings in the log, at most one a second of each kind."""
        now = time.monotonic()
        if now - self._warned.get(kind, -1e9) >= 1.0:
            self._warned[kind] = now
            self.get_logger().warn(text)

    # ---------------------------------------------------------------- lifecycle
    def _configure(self, values: dict[str, Any], cell: AsBuiltCell, path: str) -> tuple[DriveStateMachine, str]:
        from hexapod_ros.linuxcnc.connection import DriverLink

        lead, period, rest = values["stream_lead"], values["bridge_period"], values["rest_bridge_period"]
        if period > lead / 4:
            raise ConfigurationError(f"bridge_period must be in [0.001, stream_lead / 4] s, got {period}")
        if not period <= rest <= lead / 2:
            raise ConfigurationError(f"rest_bridge_period must be in [bridge_period, stream_lead / 2] = "
                                     f"[{period:g}, {lead / 2:g}] s, got {rest}")
        dparams = DriverParams(servo_rate=1.0 / SERVO_PERIOD, **{n: values[n] for n in LIVE_DRIVER_PARAMS})
        js_every = max(1, round(1.0 / (SERVO_PERIOD * float(values["joint_state_rate"]))))
        link = DriverLink(timeout=float(values["linuxcnc_timeout"]))
        start = link.feedback()
        # the machine behind LinuxCNC's simulated drives: the as-built cell's actuators, stepped on its drive commands
        machine = simulated_bank(cell, ActuatorParams(), start, SERVO_PERIOD, int(values["seed"]))
        driver = DriveStateMachine(cell, dparams, CommandFollower(start, machine))
        with self._lock:
            self._link = link
            self._stream = LinuxCncStream(start, machine, js_every, self._warn)
        return driver, (f"LinuxCNC driver stream (lead {lead * 1e3:.0f} ms), machine behind the drives "
                        f"'{cell.true.name}' ({path})")

    def _refuse_given(self) -> None:
        if self._refused_params:
            raise ConfigurationError(f"{', '.join(self._refused_params)}: parameters of joint_driver_sim's simulated "
                                     "drives, not of joint_driver_linuxcnc (LinuxCNC's drives are tuned in its "
                                     "HAL and INI; its servo period is the driver configuration's)")

    def _enable_on_activate(self) -> None:
        """enable_on_activate: LinuxCNC's machine on too (the enable service's work), not the state machine alone."""
        resp = self._enable(Trigger.Request(), Trigger.Response())
        if not resp.success:
            self.get_logger().error(f"enable_on_activate: {resp.message}")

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

    @property
    def _s(self) -> LinuxCncStream:
        """The stream (built at configure)."""
        assert self._stream is not None
        return self._stream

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
            if link is not None and drv.state in (DriveState.ENABLED, DriveState.HOMING) and self._s.machine_on:
                resp.success, resp.message = True, f"already {drv.state.name}"
                return resp
            if drv.state == DriveState.STOPPING:
                resp.success, resp.message = False, "stopping: wait until the stop completes, then enable"
                return resp
            self._s.machine_on = False  # the bridge writes nothing until LinuxCNC is on and re-anchored
        if link is None:
            link = self._reconnect(resp)
            if link is None:
                return resp
        try:
            end = time.monotonic() + float(self._param("stream_lead")) + 1.0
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
            self._s.begin(drv, link, base, counts)
            resp.success, resp.message = drv.enable()
        end = time.monotonic() + REARM_TIMEOUT
        while self._s.rearm and time.monotonic() < end:
            time.sleep(0.002)
        with self._lock:
            rearmed = self._s.rearm == 0 and self._link is link and not self._s.held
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
            link = DriverLink(timeout=float(self._param("linuxcnc_timeout")))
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
            self._s.reconnected()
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
            self._s.machine_on = False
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
        g = self._param
        periods = float(g("bridge_period")), float(g("rest_bridge_period"))
        lead_periods = round(float(g("stream_lead")) / SERVO_PERIOD)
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
            watch.tick(self._s.machine_on)
            with self._lock:
                drv = self._driver
                if drv is None:
                    break
                n = self._s.step(drv, self._link, now_s, lead_periods) if self._link is not None else 0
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
        g = self._param
        js_period = 1.0 / float(g("joint_state_rate"))
        rest_period = max(js_period, float(g("rest_bridge_period")))
        state_period = 1.0 / float(g("state_rate"))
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

    def _watch_linuxcnc(self) -> None:
        """LinuxCNC's errors and state (every 20 ms, 40 at rest): a message, a machine that went off, an offset held at a
        soft limit become a FAULT naming it."""
        link = self._link
        if link is None:
            return
        try:
            lost = link.lost() or self._s.progress.stalled(time.monotonic(), link.rows_waiting())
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
            msg, on, limited, fb = str(exc), False, False, self._s.last_fb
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
            if self._s.machine_on and not on:
                why = why or "LinuxCNC: the machine was switched off (E-stop or machine off outside the driver)"
                self._s.machine_on = False
            elif limited and self._s.machine_on:
                why = why or "LinuxCNC: a leg's stream was held at its soft limit (motion.eoffset-limited)"
            if why and drv.state != DriveState.DISABLED:
                if not on:
                    drv.controller_fault(why, fb)
                    self._s.hold_at(fb)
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
            fb = self._s.last_fb
        with self._lock:
            if self._link is not link:
                return
            self._link = None
            self._lost = why
            self._s.lost()  # nothing streamed; LinuxCNC's servo statistics end with it
            drv = self._driver
            if drv is not None:
                drv.controller_fault(why, fb)
                self._s.hold_at(fb)
        self.get_logger().error(f"FAULT: {why}; the driver left LinuxCNC's HAL (enable connects to a LinuxCNC "
                                "started again)")
        with self._nml_lock:
            link.close()

    def _publish_joint_state(self, t: float) -> None:
        """LinuxCNC's joint feedback: the drives' encoders of every js_every-th servo period, as the bridge read them
        from the sampler since the last call (stamped with their periods' times), m; velocity from the sample
        before; no effort. Nothing while LinuxCNC is not connected (no feedback to report)."""
        with self._lock:
            due = self._s.take_joint_states() if self._link is not None else []
        for t_fb, fb in due:
            prev, t_prev = self._js_prev or (fb, t_fb)
            vel = (fb - prev) / (t_fb - t_prev) if t_fb > t_prev else np.zeros(6)
            self._js_prev = (fb, t_fb)
            self._js_pub.publish(self._js_message(*split_seconds(t_fb), fb, vel, np.zeros(6)))

    def servo_statistics(self) -> tuple[float, float, float]:
        """(LinuxCNC's servo rate Hz as the stream saw it, p99 |sample time - when commanded| s, max)."""
        if self._stream is None:
            return 0.0, 0.0, 0.0
        tim = np.abs(np.array(self._stream.servo_clock.timing))
        per = np.array(self._periods)
        if tim.size < 10 or per.shape[0] < 10:
            return 0.0, 0.0, 0.0
        return float(per[:, 1].sum() / per[:, 0].sum()), float(np.percentile(tim, 99)), float(tim.max())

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
                ("linuxcnc_late_clock_readings", str(self._s.servo_clock.late_readings)),
                ("linuxcnc_clock_reanchorings", str(self._s.servo_clock.reanchorings)),
                ("linuxcnc_underruns_at_rest", str(self._s.rest_underruns))]


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(0.002)
    # Fast DDS's synchronous publication sends in the caller's thread and can block there (a slow reliable
    # reader); rclpy holds the GIL meanwhile, so it would hold the bridge too: this node publishes asynchronously
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    print_help_and_exit(LINUXCNC_TABLE, args)
    return run_node(lambda: autostart(JointDriverLinuxCnc()), "joint_driver_linuxcnc", args)


if __name__ == "__main__":
    raise SystemExit(main())

"""joint_driver_sim: the simulated cell's six actuators (a lifecycle node).

Simulates the as-built machine (config/as_built_sim.yaml): displaced joint centres, actuator
length errors, a 2.5 t platform, motor + screw dynamics, encoder quantisation and noise, hard
stops, under a servo loop on its own thread at `servo_rate` (1 kHz by default, never below 500 Hz).

Lifecycle: unconfigured -> configure (reads parameters, builds the cell) -> inactive -> activate
(starts the servo thread, drives DISABLED) -> active. `autostart: true` does both at start-up.
Deactivate stops the legs (controlled) and halts the servo thread.

Topics (SI):
  in  /hexapod/driver/trajectory   hexapod_interfaces/msg/LegTrajectorySegment: the motion, handed over
                                   ahead in segments (from workspace_guard), queued and interpolated on
                                   the driver's own clock (core.motion.leg_trajectory)
  in  /hexapod/driver/command      hexapod_interfaces/msg/LegSetpoint, leg_1..leg_6 lengths (m), header.stamp =
                                   the time the setpoint applies to (0 = on arrival): the jog stream
  Both inputs carry the workspace guard's seal (core.motion.seal): an unsealed, wrongly sealed or replayed
  command is refused, named and counted (DriverState.seal_refused); the driver executes only what the
  guard passed.
  out /hexapod/joint_states        sensor_msgs/JointState: encoder positions (m), velocities (m/s),
                                   motor forces (N) at `joint_state_rate`
  out /hexapod/driver/state        hexapod_interfaces/msg/DriverState (TRANSIENT_LOCAL)
  out /hexapod/sim/ground_truth    hexapod_interfaces/msg/GroundTruth (simulated instruments only)
  out /hexapod/cell_temperature    sensor_msgs/Temperature (deg C, as the message defines it), 1 Hz: the
                                   cell's sensor on the legs (the as-built thermal profile; without one 20)
  out /diagnostics
Services (std_srvs/Trigger): /hexapod/driver/enable, disable, stop, home.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy.utilities
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from hexapod_interfaces.msg import DriverState, GroundTruth, LegSetpoint, LegTrajectorySegment
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from hexapod_ros import names
from hexapod_ros.core.errors import ConfigurationError, HexapodError, WireLayoutError
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.motion.leg_trajectory import LegSegment
from hexapod_ros.core.motion.seal import CHANNEL_SEGMENT, CHANNEL_SETPOINT, Verifier, load_key, segment_content, setpoint_content
from hexapod_ros.core.sim.actuator import ActuatorParams
from hexapod_ros.core.sim.driver import DriverParams, DriveState, SimulatedDriver
from hexapod_ros.core.stamps import split_seconds
from hexapod_ros.nodes.common import (
    Lane,
    autostart,
    declare_base_frame_id,
    destroy_entities,
    lifecycle_label,
    run_node,
    service_qos,
)
from hexapod_ros.nodes.conversions import arrays_to_pose, set_stamp, stamp_s, stream_reader_qos
from hexapod_ros.nodes.wire import JointStateWire
from hexapod_ros.resources import config_dir

#: driver limits and drive gains settable at run time ("access to controller gains", as the paper's
#: retrofit asked): (description, lower, upper); refused while the legs move or a trajectory executes
LIVE_DRIVER_PARAMS = {
    "watchdog_timeout": ("s without a valid setpoint while moving -> stop + FAULT", 0.01, 2.0),
    "extrapolation_limit": ("s a late stream is extrapolated", 0.001, 1.0),
    "max_setpoint_jump": ("m from the desired position", 1e-5, 0.05),
    "stop_deceleration": ("m/s^2 per leg, controlled stop", 0.1, 20.0),
    "stop_jerk": ("m/s^3 per leg, controlled stop", 1.0, 1000.0),
    "home_velocity": ("m/s per leg, homing", 0.001, 0.5),
    "home_acceleration": ("m/s^2 per leg, homing", 0.01, 5.0),
    "home_jerk": ("m/s^3 per leg, homing", 0.1, 100.0),
}
LIVE_ACTUATOR_PARAMS = {
    "position_gain": ("1/s, position loop Kp", 1.0, 1000.0),
    "velocity_bandwidth": ("Hz, velocity loop (Kv = m 2 pi f)", 1.0, 500.0),
    "integral_corner": ("Hz, velocity loop integral corner (Ki = Kv 2 pi f); 0 = none", 0.0, 50.0),
    "max_force": ("N, drive current limit through the screw", 100.0, 50_000.0),
    "max_velocity": ("m/s, drive velocity limit", 0.001, 1.0),
}
#: read when the driver is configured; a change while it is configured is refused (clean up first)
CONFIGURE_PARAMS = ("as_built_file", "servo_rate", "joint_state_rate", "ground_truth_rate", "initial_lengths", "seed",
                    "actuator.moving_mass", "actuator.encoder_resolution", "actuator.encoder_noise", "batch_period",
                    "idle_batch_period")


def _ranged(name: str, spec: tuple[str, float, float]) -> ParameterDescriptor:
    text, lo, hi = spec
    return ParameterDescriptor(description=f"{text}; settable at run time while at rest", floating_point_range=[
        FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])
# periods simulated at once after a stalled tick: 1 s of machine time (about 60 ms of CPU). The
# machine does not pause while the simulator's process is descheduled; a 118 ms stall seen on a
# loaded 2-core machine, cut to 100 periods, made the plant jump and the planner abort at 8.6 mm.
# Only a longer stall makes time jump.
MAX_CATCH_UP = 1000
#: m: the ground truth is solved again when a real leg length has changed by this much since (at rest the rods
#: creep by thermal growth and settling, far below any instrument: an FK at every truth cost most of the idle
#: driver's work)
TRUTH_RESOLUTION = 1e-9


class JointDriverSim(LifecycleNode):
    """Thin ROS shell over hexapod_ros.core.sim.driver.SimulatedDriver."""

    def __init__(self, node_name: str = "joint_driver_sim") -> None:
        super().__init__(node_name)
        self._base_frame = declare_base_frame_id(self)
        dp, ap = DriverParams(), ActuatorParams()
        desc = ParameterDescriptor
        self.declare_parameter("as_built_file", "", desc(description="as-built cell YAML; '' = config/as_built_sim.yaml"))
        self.declare_parameter("autostart", True, desc(description="configure and activate at start-up"))
        self.declare_parameter("enable_on_activate", False, desc(description="enable the drives when activated"))
        self.declare_parameter("servo_rate", dp.servo_rate, desc(description="servo loop rate, Hz (>= 500)"))
        self.declare_parameter("joint_state_rate", 500.0, desc(description=f"/{names.JOINT_STATES} rate, Hz"))
        self.declare_parameter("ground_truth_rate", 100.0, desc(description=f"/{names.GROUND_TRUTH} rate, Hz"))
        for name, text in LIVE_DRIVER_PARAMS.items():  # settable at run time, at rest
            self.declare_parameter(name, float(getattr(dp, name)), _ranged(name, text))
        self.declare_parameter("initial_lengths", [0.0] * 6, desc(description="m, controller units; zeros = mid-stroke"))
        self.declare_parameter("seed", 0, desc(description="random seed of the encoder noise"))
        self.declare_parameter("realtime_priority", 0, desc(
            description="SCHED_FIFO priority of the servo thread (1..99; 0 = normal scheduling)"))
        for name in ("moving_mass", "encoder_resolution", "encoder_noise"):  # the machine's: fixed when configured
            self.declare_parameter(f"actuator.{name}", float(getattr(ap, name)), desc(description="SI, see core.sim.actuator"))
        for name, text in LIVE_ACTUATOR_PARAMS.items():  # the controller's gains and limits: at run time, at rest
            self.declare_parameter(f"actuator.{name}", float(getattr(ap, name)), _ranged(f"actuator.{name}", text))
        self.declare_parameter("batch_period", 0.01, desc(
            description="s of simulated servo periods stepped at once by the simulation thread (the servo and "
                        "plant still run at servo_rate in simulated time)"))
        self.declare_parameter("idle_batch_period", 0.04, desc(
            description="s between the simulation thread's wake-ups while nothing moves, no motion is queued and no jog "
                        "stream runs (>= batch_period, <= 0.05; the servo and plant still run at servo_rate in "
                        "simulated time): each wake-up of the thread costs more CPU than its work, at rest most of "
                        "the idle cell's"))
        self.declare_parameter("state_rate", 20.0, desc(description="Hz of /hexapod/driver/state while moving"))
        self.declare_parameter("idle_state_rate", 5.0, desc(description="Hz of /hexapod/driver/state at rest"))
        self.declare_parameter("seal_key_file", "", desc(
            description="the cell's secret (mode 0600) the guard seals commands with; '' = "
                        "$ROS_HOME/hexapod_ros/cell_seal[_<namespace>].key, drawn when absent", read_only=True))
        self.declare_parameter("command_topic", names.LEG_COMMAND, desc(read_only=True))
        self.declare_parameter("trajectory_topic", names.LEG_TRAJECTORY, desc(read_only=True))
        self.declare_parameter("joint_state_topic", names.JOINT_STATES, desc(read_only=True))

        self._lock = threading.Lock()
        self._driver: SimulatedDriver | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        #: (wake-up interval s, periods stepped[, the interval planned s]) of the last wake-ups
        self._periods: deque[tuple[float, ...]] = deque(maxlen=500)
        self._sim_periods = 0
        self._last_published: tuple[Any, ...] = ()
        self._lead_min = np.inf
        self._state_every = 1
        self._state_tick = 0
        self._js_every = 1
        self._truth_period = 0.01
        self._last_state: tuple[int, str] = (-1, "")
        self._truth_seed: tuple[np.ndarray, np.ndarray] | None = None
        self._truth_legs: np.ndarray | None = None
        self._truth_msg: GroundTruth | None = None
        self._base_points: list[Point] | None = None
        self._entities: list[Any] = []  # what on_configure created, destroyed again by on_cleanup
        self._lane: Lane | None = None
        self._verifier: Verifier | None = None
        self._seal_message = ""
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        """Gains and limits of a configured driver change at rest, checked and applied whole; what is read
        at configure is refused while configured; anything goes while unconfigured (read at configure)."""
        changes = {p.name: p.value for p in params}
        with self._lock:
            drv = self._driver
            if drv is None:
                return SetParametersResult(successful=True)
            fixed = sorted(n for n in changes if n in CONFIGURE_PARAMS)
            if fixed:
                return SetParametersResult(successful=False, reason=f"{', '.join(fixed)}: read when the driver is "
                                           "configured; deactivate and clean up, then configure again")
            dchanges = {n: float(v) for n, v in changes.items() if n in LIVE_DRIVER_PARAMS}
            achanges: dict[str, Any] = {n.removeprefix("actuator."): float(v) for n, v in changes.items()
                        if n.removeprefix("actuator.") in LIVE_ACTUATOR_PARAMS and n.startswith("actuator.")}
            if not dchanges and not achanges:
                return SetParametersResult(successful=True)
            try:
                why = drv.retune(replace(drv.params, **dchanges) if dchanges else None,
                                 replace(drv.bank.p, **achanges) if achanges else None)
            except HexapodError as exc:
                why = str(exc)
        if why:
            self.get_logger().warn(f"parameter change refused: {why}")
            return SetParametersResult(successful=False, reason=why)
        self.get_logger().info("retuned: " + ", ".join(f"{k} = {v:g}" for k, v in {**dchanges, **achanges}.items()))
        return SetParametersResult(successful=True)

    def _create_entities(self) -> None:
        """Publishers, subscriptions, services and timers (on_configure). Joint states and ground truth
        are lifecycle publishers: they publish only while active. The driver state (latched) and the
        diagnostics are plain publishers, because inactive drives have a state to show too."""
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._state_pub = self.create_publisher(DriverState, names.DRIVER_STATE, latched)
        self._js_pub = self.create_lifecycle_publisher(JointState, str(self.get_parameter("joint_state_topic").value), 50)
        try:
            self._js_wire: JointStateWire | None = JointStateWire(LEG_NAMES, self._base_frame)
        except WireLayoutError as exc:
            self.get_logger().warn(f"joint states as messages ({exc})")
            self._js_wire = None
        self._truth_pub = self.create_lifecycle_publisher(GroundTruth, names.GROUND_TRUTH, 20)
        self._diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self._temperature_pub = self.create_publisher(Temperature, names.CELL_TEMPERATURE, latched)
        self._entities = [self._state_pub, self._js_pub, self._truth_pub, self._diag_pub, self._temperature_pub]
        # the command stream has a lane of its own (node <driver>_stream): lifecycle,
        # parameter and drive services and the state timers never hold a setpoint back
        self._lane = Lane(f"{self.get_name()}_stream")
        self._lane.node.create_subscription(LegSetpoint, str(self.get_parameter("command_topic").value),
                                            self._on_command, stream_reader_qos())
        # trajectory segments: few and precious, reliable with a deep history (a segment lost is a motion stopped)
        self._lane.node.create_subscription(LegTrajectorySegment, str(self.get_parameter("trajectory_topic").value),
                                            self._on_segment, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        for name, fn in (("enable", self._enable), ("disable", self._disable), ("stop", self._stop), ("home", self._home)):
            self._entities.append(self.create_service(Trigger, names.driver_service(name), fn, qos_profile=service_qos()))
        # while the servo thread runs it publishes the driver state and the ground truth itself, in the
        # same wake-up as the joint states (each wake-up of a thread costs more than its work here: cold
        # caches); this timer only publishes the state while it does not run (inactive)
        self._entities.append(self.create_timer(1.0 / max(float(self.get_parameter("idle_state_rate").value), 0.1),
                                                self._idle_state_timer))
        self._entities.append(self.create_timer(1.0, self._publish_diagnostics))
        self._entities.append(self.create_timer(1.0, self._publish_temperature))
        self._publish_temperature()
        self._lane.start()

    def _destroy_entities(self) -> None:
        if self._lane is not None:
            self._lane.close()
            self._lane = None
        destroy_entities(self, self._entities)
        self._entities = []

    def lifecycle_label(self) -> str:
        """The lifecycle state ('unconfigured', 'inactive', 'active', 'finalized' or a transition)."""
        return lifecycle_label(self)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        g = self.get_parameter
        try:
            path = str(g("as_built_file").value) or str(config_dir() / "as_built_sim.yaml")
            cell = load_as_built(path, geometry_dir=config_dir())
            dparams = DriverParams(servo_rate=float(g("servo_rate").value),
                                   watchdog_timeout=float(g("watchdog_timeout").value),
                                   extrapolation_limit=float(g("extrapolation_limit").value),
                                   max_setpoint_jump=float(g("max_setpoint_jump").value),
                                   stop_deceleration=float(g("stop_deceleration").value),
                                   stop_jerk=float(g("stop_jerk").value), home_velocity=float(g("home_velocity").value),
                                   home_acceleration=float(g("home_acceleration").value),
                                   home_jerk=float(g("home_jerk").value))
            overrides: dict[str, Any] = {n: float(g(f"actuator.{n}").value) for n in (
                "moving_mass", "max_force", "max_velocity", "encoder_resolution", "encoder_noise", "position_gain",
                "velocity_bandwidth", "integral_corner")}
            aparams = replace(ActuatorParams(), **overrides)
            init = np.asarray(g("initial_lengths").value, dtype=np.float64)
            if init.shape != (6,):
                raise ConfigurationError(f"initial_lengths must have 6 values (m), got {init.tolist()}")
            start = None if np.all(init == 0) else init
            if start is not None and (np.any(start < cell.nominal.stroke_min) or np.any(start > cell.nominal.stroke_max)):
                raise ConfigurationError(f"initial_lengths {start.tolist()} m outside the stroke")
            for name in ("joint_state_rate", "ground_truth_rate"):
                v = float(g(name).value)
                if not (np.isfinite(v) and 1.0 <= v <= dparams.servo_rate):
                    raise ConfigurationError(f"{name} must be in [1, servo_rate] Hz, got {v}")
            driver = SimulatedDriver(cell, dparams, aparams, start, seed=int(g("seed").value))
            verifier = Verifier(load_key(str(g("seal_key_file").value), self.get_namespace()))
        except HexapodError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._driver = driver
            self._verifier = verifier
        self._js_every = max(1, round(dparams.servo_rate / float(g("joint_state_rate").value)))
        self._truth_period = 1.0 / float(g("ground_truth_rate").value)
        self._create_entities()
        self._publish_state("inactive")
        self.get_logger().info(f"configured: as-built cell '{cell.true.name}' ({path}), servo {dparams.servo_rate:.0f} Hz")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_activate(state)  # the lifecycle publishers (joint states, ground truth) start publishing
        self._running.set()
        self._thread = threading.Thread(target=self._servo_loop, name="servo", daemon=True)
        self._thread.start()
        if bool(self.get_parameter("enable_on_activate").value):
            with self._lock:
                assert self._driver is not None
                self._driver.enable()
        self.get_logger().info("active: servo loop running, drives " + self._driver_state_name())
        self._publish_state("active")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            if self._driver is not None:
                self._driver.stop()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            with self._lock:
                if self._driver is None or self._driver.state != DriveState.STOPPING:
                    break
            time.sleep(0.01)
        self._halt_thread()
        self._publish_state("inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._halt_thread()
        self._publish_state("unconfigured")
        with self._lock:
            self._driver = None
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._halt_thread()
        self._publish_state("finalized")
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def _halt_thread(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def destroy_node(self) -> None:
        self._halt_thread()
        if self._lane is not None:
            self._lane.close()
            self._lane = None
        super().destroy_node()

    # ---------------------------------------------------------------- servo thread
    def _servo_loop(self) -> None:
        """The simulated servo in batches: the thread wakes every `batch_period` (10-20 ms) on absolute
        deadlines and steps every servo period of simulated time that has become due since the last
        wake-up (10-20 at 1 kHz), each with the desired state of its own instant: the same physics as one
        period per wake-up, without a 1 kHz wall-clock thread. The simulated clock stays locked to the
        node clock: a late wake-up steps more periods, so OS jitter shows in the wake-up statistics
        (servo_period_jitter_*), not as a tracking error. Joint states are the encoder samples of every
        `servo_rate / joint_state_rate`-th period, stamped with that period's simulated time. The
        driver state and the ground truth go out from the same wake-up when they are due."""
        assert self._driver is not None
        self._set_realtime_priority()
        dt = self._driver.dt
        batch = min(max(float(self.get_parameter("batch_period").value), dt), 0.05)
        idle_batch = min(max(float(self.get_parameter("idle_batch_period").value), batch), 0.05)
        now_s = self._wall_clock()
        state_period = 1.0 / max(float(self.get_parameter("state_rate").value), 1.0)
        start = time.perf_counter()
        deadline = start
        last = start
        t_sim = now_s()  # time of the last simulated period
        next_state = next_truth = t_sim
        resting = False
        while self._running.is_set():
            planned = idle_batch if resting else batch
            deadline += planned
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # fell far behind: resynchronise the deadlines instead of bursting
                deadline = time.perf_counter()
            tick = time.perf_counter()
            t_now = now_s()
            steps = int((t_now - t_sim) / dt)  # whole periods of simulated time due (batch / dt, usually 10)
            if steps > MAX_CATCH_UP:  # a stall longer than the catch-up window: time jumps
                t_sim, steps = t_now - dt, 1
            samples = []
            with self._lock:
                drv = self._driver
                if drv is None:
                    break
                if steps > 0:
                    # the plant and the desired state share the simulated clock: one time per period
                    times = t_sim + dt * np.arange(1, steps + 1, dtype=np.float64)
                    meas, vel, force = drv.step_many(times)
                    first = self._sim_periods + 1
                    for j in range(-first % self._js_every, steps, self._js_every):  # periods with an encoder sample
                        samples.append((float(times[j]), meas[j], vel[j], force[j]))
                    t_sim = float(times[-1])
                    self._sim_periods += steps
                resting = self._resting(drv)
            self._periods.append((tick - last, steps, planned))
            last = tick
            for t_s, pos, vel, force in samples:
                try:  # stamped with the encoder sample's (simulated) time
                    self._js_pub.publish(self._js_message(*split_seconds(t_s), pos, vel, force))
                except Exception:  # the context is shutting down (Ctrl-C): end the loop quietly
                    if not rclpy.utilities.ok():
                        return
                    raise
            try:
                if t_now >= next_state:
                    next_state = max(next_state + state_period, t_now - state_period)
                    self._state_timer()
                if t_now >= next_truth:
                    next_truth = max(next_truth + self._truth_period, t_now - self._truth_period)
                    self._publish_truth(t_sim)
            except Exception:
                if not rclpy.utilities.ok():
                    return
                raise

    @staticmethod
    def _resting(drv: SimulatedDriver) -> bool:
        """Nothing moves or is about to: no leg moving, no trajectory queued, no homing or stop, no jog stream."""
        return not (drv.moving or drv.queue.active or drv.streaming or drv.state in (DriveState.HOMING,
                                                                                   DriveState.STOPPING))

    def _wall_clock(self) -> Any:
        """Seconds now on the node's clock, as a function: the system clock read directly when the node
        runs on it (rclpy's Clock.now costs about 50 us a call here after a sleep), else the node clock."""
        if not bool(self.get_parameter("use_sim_time").value):
            return time.time
        clock = self.get_clock()
        return lambda: clock.now().nanoseconds * 1e-9

    def _js_message(self, sec: int, nanosec: int, pos: np.ndarray, vel: np.ndarray, force: np.ndarray) -> Any:
        """One joint state (positions m, velocities m/s, efforts N of leg_1..leg_6), as the bytes of its
        serialisation when this rclpy's layout is the one nodes.wire knows (the same message, without
        rclpy's conversion), else as a message."""
        if self._js_wire is not None:
            return self._js_wire.write(sec, nanosec, pos, vel, force)
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.header.frame_id = self._base_frame
        msg.name = list(LEG_NAMES)
        msg.position, msg.velocity, msg.effort = pos.tolist(), vel.tolist(), force.tolist()
        return msg

    def _set_realtime_priority(self) -> None:
        """SCHED_FIFO for the servo thread when `realtime_priority` > 0 and the OS allows it (as
        ros2_control's thread_priority); otherwise say so and run at normal priority."""
        prio = int(self.get_parameter("realtime_priority").value)
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # 0 = this thread on Linux
            self.get_logger().info(f"servo thread at SCHED_FIFO priority {prio}")
        except (OSError, AttributeError) as exc:
            self.get_logger().warn(f"realtime_priority {prio} not granted ({exc}); servo thread at normal priority")

    def servo_statistics(self) -> tuple[float, float, float]:
        """(simulated servo rate Hz, p99 |wake-up period - batch period| s, max) over the last window:
        the rate counts simulated servo periods per second of wall time (servo_rate when the simulation
        keeps up); the jitter is that of the simulation thread's wake-ups."""
        per = np.array(self._periods)
        if per.shape[0] < 10 or self._driver is None:
            return 0.0, 0.0, 0.0
        dev = np.abs(per[:, 0] - per[:, 2])  # each wake-up against its own planned interval (batch or idle batch)
        return float(per[:, 1].sum() / per[:, 0].sum()), float(np.percentile(dev, 99)), float(dev.max())

    # ---------------------------------------------------------------- topics
    def _unsealed(self, channel: bytes, counter: int, seal: Any, content: bytes) -> bool:
        """True (refused, named, counted) unless the command carries the workspace guard's seal."""
        assert self._verifier is not None
        why = self._verifier.check(channel, int(counter), bytes(seal), content)
        if why:
            self._seal_message = why
            self.get_logger().error(why, throttle_duration_sec=1.0)
        return bool(why)

    def _on_command(self, msg: LegSetpoint) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        with self._lock:
            drv = self._driver
            if drv is None or self.lifecycle_label() != "active":
                return
            x = np.array(msg.position, dtype=np.float64)
            if self._unsealed(CHANNEL_SETPOINT, msg.seal_counter, msg.seal, setpoint_content(
                    msg.header.stamp.sec, msg.header.stamp.nanosec, x.tolist())):
                return
            stamp = stamp_s(msg.header.stamp)
            if stamp > 0.0:
                self._lead_min = min(self._lead_min, stamp - now)
            was = drv.state
            ok, why = drv.setpoint(stamp if stamp > 0 else now, x, arrival=now)
        if not ok and was == DriveState.ENABLED:
            self.get_logger().error(why)

    def _on_segment(self, msg: LegTrajectorySegment) -> None:
        """A trajectory segment from the guard: queued by the drive (core.motion.leg_trajectory), or refused
        with its reason (a refused segment of the executing trajectory stops the drive with a FAULT)."""
        traj = msg.trajectory
        now = self.get_clock().now().nanoseconds * 1e-9
        stamp = stamp_s(traj.header.stamp)
        names = list(traj.joint_names)
        why = ""
        if sorted(names) != sorted(LEG_NAMES) or len(names) != 6:
            why = f"joint_names must be leg_1..leg_6 once each, got {names}"
        pts = traj.points
        if not why and (not pts or any(len(pt.positions) != 6 or len(pt.velocities) != 6 for pt in pts)):
            why = "every point needs 6 positions and 6 velocities"
        if not why:  # the samples as they came (the seal covers them so), outside the servo's lock
            tf = np.array([stamp_s(pt.time_from_start) for pt in pts])
            x_in = np.array([pt.positions for pt in pts], dtype=np.float64)
            v_in = np.array([pt.velocities for pt in pts], dtype=np.float64)
            content = segment_content(msg.trajectory_id, msg.sequence, msg.mode, msg.last, traj.header.stamp.sec,
                                      traj.header.stamp.nanosec, names, tf, x_in, v_in)
        with self._lock:
            drv = self._driver
            if drv is None or self.lifecycle_label() != "active":
                return
            refused_seal = not why and self._unsealed(CHANNEL_SEGMENT, msg.seal_counter, msg.seal, content)
            if refused_seal:  # not the guard's: refused and counted, the motion in force goes on
                drv.queue.segments_refused += 1
                ok, why = False, ""
            elif why:
                why = f"trajectory {msg.trajectory_id} segment {msg.sequence} refused: {why}"
                running = drv.queue.active and drv.queue.trajectory_id == msg.trajectory_id
                drv.queue.segments_refused += 1
                drv.queue.message = why
                if running:
                    drv.stop(why)
                ok = False
            else:
                order = [names.index(n) for n in LEG_NAMES]
                x, v = x_in[:, order], v_in[:, order]
                seg = LegSegment(int(msg.trajectory_id), int(msg.sequence), stamp if stamp > 0 else now, tf, x, v,
                                 replace=msg.mode == LegTrajectorySegment.REPLACE, last=bool(msg.last))
                ok, why = drv.offer_segment(seg)
        if not ok and why:
            self.get_logger().error(why)
        self._publish_state()

    def _driver_state_name(self) -> str:
        return self._driver.state.name if self._driver is not None else "UNCONFIGURED"

    def _idle_state_timer(self) -> None:
        if self._thread is None:
            self._state_timer()

    def _state_timer(self) -> None:
        """Called at state_rate: publishes at state_rate while moving or executing, at idle_state_rate
        at rest, and on every change."""
        self._state_tick += 1
        with self._lock:
            drv = self._driver
            busy = drv is not None and (drv.moving or drv.queue.active or (drv.state != DriveState.ENABLED
                                        and drv.state != DriveState.DISABLED))
            label = self.lifecycle_label()
            key: tuple[Any, ...] = (label,) if drv is None else (
                label, drv.state, drv.fault, drv.queue.state, drv.queue.trajectory_id, drv.queue.message, drv.moving)
        every = max(1, round(float(self.get_parameter("state_rate").value)
                             / max(float(self.get_parameter("idle_state_rate").value), 0.1)))
        if busy or key != self._last_published or self._state_tick % every == 0:
            self._publish_state()

    def _publish_state(self, lifecycle: str = "") -> None:
        """The driver state; `lifecycle` names the state a transition callback is going to (rclpy's
        state machine still says 'configuring' while it runs)."""
        if not self._entities:
            return  # unconfigured: nothing to publish on
        st = DriverState()
        st.header.stamp = self.get_clock().now().to_msg()
        st.lifecycle_state = lifecycle or self.lifecycle_label()
        events: list[str] = []
        with self._lock:
            drv = self._driver
            if drv is None:
                st.state, st.state_name = DriverState.DISABLED, "DISABLED"
            else:
                st.state, st.state_name, st.fault = int(drv.state), drv.state.name, drv.fault
                st.moving = drv.moving
                st.tracking_error = drv.tracking_error.tolist()
                st.max_tracking_error = drv.max_tracking_error
                st.motor_force = drv.bank.force.tolist()
                st.at_hard_stop = [bool(v) for v in drv.bank.at_hard_stop]
                st.setpoints_accepted, st.setpoints_refused = drv.setpoints_accepted, drv.setpoints_refused
                st.position = drv.measured.tolist()
                q = drv.queue
                st.trajectory_state, st.trajectory_id = int(q.state), int(q.trajectory_id)
                st.trajectory_time = q.trajectory_time(drv.time)
                st.trajectory_queued_until = q.queued_until
                st.trajectory_offset = q.offset
                st.trajectory_max_tracking_error = q.max_tracking_error
                st.segments_accepted, st.segments_refused = q.segments_accepted, q.segments_refused
                st.trajectory_message = q.message
                if self._verifier is not None:
                    st.seal_refused, st.seal_message = self._verifier.refused, self._seal_message
                events, drv.events = drv.events, []
                self._last_published = (st.lifecycle_state, drv.state, drv.fault, q.state, q.trajectory_id, q.message,
                                        st.moving)
        for text in events:
            self.get_logger().warn(text)
        st.servo_rate, st.servo_period_jitter_p99, st.servo_period_jitter_max = self.servo_statistics()
        key = (st.state, st.fault)
        if key != self._last_state and st.fault:
            self.get_logger().error(f"FAULT: {st.fault}")
        self._last_state = key
        self._state_pub.publish(st)

    def _publish_truth(self, t_sim: float | None = None) -> None:
        """The true pose now, stamped with the simulated time of the servo period it belongs to (t_sim, s
        on the node's clock; None: the clock's now), as a tracker time-stamps its samples."""
        with self._lock:
            drv = self._driver
            if drv is None:
                return
            real = drv.real_lengths.copy()
            cell = drv.cell
        kin = cell.true_kin
        seed = self._truth_seed or (kin.home_position, kin.home_rotation)
        if (self._truth_legs is not None and np.max(np.abs(real - self._truth_legs)) < TRUTH_RESOLUTION
                and self._truth_msg is not None):
            msg = self._truth_msg  # the machine has not moved since (by a nanometre): the same truth, newly stamped
        else:
            fk = kin.forward(real, seed[0], seed[1], check_stroke=False)
            msg = GroundTruth()
            msg.header.frame_id = self._base_frame
            msg.leg_lengths = real.tolist()
            msg.commanded_equivalent = cell.actuator_errors.commanded_from_real(real).tolist()
            msg.valid = bool(fk.success[0])
            msg.base_joints = self._truth_base_points(cell)
            if msg.valid:
                p, r = fk.position[0], fk.rotation[0]
                arrays_to_pose(p, r, msg.platform_pose)
                b = p + cell.true.platform_joints @ r.T
                msg.platform_joints = [Point(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in b]
                # the statics change slowly with the pose: the legs' load is recomputed when the
                # platform has moved by 0.1 mm or 0.1 mrad since the last time
                last = self._truth_seed
                if last is None or np.max(np.abs(p - last[0])) > 1e-4 or np.max(np.abs(r - last[1])) > 1e-4:
                    with self._lock:
                        drv.update_load(p, r)
                    self._truth_seed = (p, r)
            self._truth_legs, self._truth_msg = real, msg
        if t_sim is None:
            msg.header.stamp = self.get_clock().now().to_msg()
        else:
            set_stamp(msg.header.stamp, t_sim)
        self._truth_pub.publish(msg)

    def _truth_base_points(self, cell: Any) -> list[Point]:
        if self._base_points is None:
            self._base_points = [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])) for a in cell.true.base_joints]
        return self._base_points

    # ---------------------------------------------------------------- services
    def _call(self, resp: Trigger.Response, what: str) -> Trigger.Response:
        with self._lock:
            drv = self._driver
            label = self.lifecycle_label()
            if drv is None or label != "active":
                resp.success, resp.message = False, f"{what}: driver is {label}, not active (lifecycle)"
                return resp
            resp.success, resp.message = getattr(drv, what)()
        self.get_logger().info(f"{what}: {resp.message}")
        self._publish_state()
        return resp

    def _enable(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        return self._call(resp, "enable")

    def _disable(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        return self._call(resp, "disable")

    def _stop(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        return self._call(resp, "stop")

    def _home(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        return self._call(resp, "home")

    def _publish_temperature(self) -> None:
        with self._lock:
            drv = self._driver
            if drv is None:
                return
            value = drv.cell_temperature()
        msg = Temperature(temperature=round(value, 3), variance=0.0)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self._base_frame
        self._temperature_pub.publish(msg)

    #: /diagnostics' hardware_id of this driver
    HARDWARE_ID = "simulated as-built cell"

    def _extra_diagnostics(self) -> list[tuple[str, str]]:
        """(key, value) pairs a driver adds to its diagnostics."""
        return []

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(name=f"hexapod/{self.get_name()}", hardware_id=self.HARDWARE_ID)
        rate, p99, jmax = self.servo_statistics()
        with self._lock:
            drv = self._driver
            state = drv.state if drv is not None else DriveState.DISABLED
            fault = drv.fault if drv is not None else ""
        status.level = DiagnosticStatus.ERROR if state == DriveState.FAULT else DiagnosticStatus.OK
        status.message = f"{state.name}" + (f": {fault}" if fault else "") + f" ({self.lifecycle_label()})"
        status.values = [KeyValue(key="servo_rate_hz", value=f"{rate:.1f}"),
                         KeyValue(key="servo_jitter_p99_ms", value=f"{p99 * 1e3:.3f}"),
                         KeyValue(key="servo_jitter_max_ms", value=f"{jmax * 1e3:.3f}"),
                         # the least time a command had left before its stamp when it arrived, since
                         # the last report (negative: the stream is late and the driver extrapolates)
                         KeyValue(key="command_lead_min_ms", value=f"{self._lead_min * 1e3:.1f}"),
                         *(KeyValue(key=k, value=v) for k, v in self._extra_diagnostics())]
        self._lead_min = np.inf
        arr.status = [status]
        self._diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    import sys

    # The simulation thread shares the GIL with the executor thread. It steps whole batches of servo
    # periods and catches up on a late wake-up, so Python's default switch interval (5 ms) costs at
    # most a late batch, never a tracking error; a shorter interval only costs CPU in thread switches.
    sys.setswitchinterval(0.002)
    return run_node(lambda: autostart(JointDriverSim()), "joint_driver_sim", args)


if __name__ == "__main__":
    raise SystemExit(main())

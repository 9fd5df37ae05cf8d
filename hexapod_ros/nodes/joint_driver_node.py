"""The joint drivers' ROS shell, one for both backends: joint_driver_sim (the simulated drives) and
joint_driver_linuxcnc (LinuxCNC's) are this node over the drive state machine (core.controller.drive), each with its
own backend, its own servo (or bridge) thread and its own parameter table (nodes.driver_tables); neither inherits
from the other.

The contract both keep (SI):
  in  /hexapod/driver/trajectory   hexapod_interfaces/msg/LegTrajectorySegment: the motion, handed over ahead in
                                   segments (from workspace_guard), queued and interpolated on the driver's clock
  in  /hexapod/driver/command      hexapod_interfaces/msg/LegSetpoint, leg_1..leg_6 lengths (m), header.stamp = the
                                   time the setpoint applies to (0 = on arrival): the jog stream
  Both inputs carry the workspace guard's seal (core.motion.seal): an unsealed, wrongly sealed or replayed command
  is refused, named and counted (DriverState.seal_refused); the driver executes only what the guard passed.
  out /hexapod/joint_states        sensor_msgs/JointState: encoder positions (m), velocities (m/s), forces (N)
  out /hexapod/driver/state        hexapod_interfaces/msg/DriverState (TRANSIENT_LOCAL)
  out /hexapod/sim/ground_truth    hexapod_interfaces/msg/GroundTruth (simulated instruments only)
  out /hexapod/cell_temperature    sensor_msgs/Temperature (deg C), 1 Hz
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
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from hexapod_interfaces.msg import DriverState, GroundTruth, LegSetpoint, LegTrajectorySegment
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from hexapod_ros import names
from hexapod_ros.core.controller.drive import DriveState, DriveStateMachine
from hexapod_ros.core.errors import ConfigurationError, HexapodError, WireLayoutError
from hexapod_ros.core.model.as_built import AsBuiltCell, load_as_built
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.motion.leg_trajectory import LegSegment
from hexapod_ros.core.motion.seal import CHANNEL_SEGMENT, CHANNEL_SETPOINT, Verifier, load_key, segment_content, setpoint_content
from hexapod_ros.core.parameters import ParamTable
from hexapod_ros.nodes.common import Lane, destroy_entities, lifecycle_label, service_qos
from hexapod_ros.nodes.conversions import arrays_to_pose, set_stamp, stamp_s, stream_reader_qos
from hexapod_ros.nodes.driver_tables import LIVE_DRIVER_PARAMS
from hexapod_ros.nodes.parameters import declare_table, on_set_parameters, read_base_frame_id, table_values
from hexapod_ros.nodes.wire import JointStateWire
from hexapod_ros.resources import config_dir

#: m: the ground truth is solved again when a real leg length has changed by this much since (at rest the rods
#: creep by thermal growth and settling, far below any instrument: an FK at every truth cost most of the idle
#: driver's work)
TRUTH_RESOLUTION = 1e-9


class JointDriverNode(LifecycleNode):
    """The shell both drivers share; a driver adds its table, `_configure` (its backend), `_servo_loop` and its
    statistics."""

    #: /diagnostics' hardware_id of this driver
    HARDWARE_ID = "joint driver"

    def __init__(self, node_name: str, table: ParamTable) -> None:
        super().__init__(node_name)
        self._table = table
        self._unknown_params = declare_table(self, table)  # given at start-up, not this driver's
        self._base_frame = read_base_frame_id(self)
        self._values: dict[str, Any] = {}  # the table's values read at the last configure
        self._lock = threading.Lock()
        self._driver: DriveStateMachine | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        #: (wake-up interval s, periods stepped[, the interval planned s]) of the last wake-ups
        self._periods: deque[tuple[float, ...]] = deque(maxlen=500)
        self._last_published: tuple[Any, ...] = ()
        self._lead_min = np.inf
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
        self.add_on_set_parameters_callback(on_set_parameters(table, lambda: self._driver is not None, self._apply_live))

    # ---------------------------------------------------------------- parameters
    def _gains_of(self, changes: dict[str, Any], drv: DriveStateMachine) -> object | None:
        """The backend's gains with the live `changes` (names as in the table) applied; None if none of them is the
        backend's. A backend without gains of its own takes none (its table has none)."""
        return None

    def _apply_live(self, live: dict[str, Any]) -> str:
        """Gains and limits of a configured driver at rest, checked and applied whole ('' done, else why not)."""
        with self._lock:
            drv = self._driver
            if drv is None:
                return ""
            dchanges = {n: float(v) for n, v in live.items() if n in LIVE_DRIVER_PARAMS}
            try:
                gains = self._gains_of({n: v for n, v in live.items() if n not in LIVE_DRIVER_PARAMS}, drv)
                why = drv.retune(replace(drv.params, **dchanges) if dchanges else None, gains)
            except HexapodError as exc:
                why = str(exc)
        if why:
            self.get_logger().warn(f"parameter change refused: {why}")
            return why
        self.get_logger().info("retuned: " + ", ".join(f"{k} = {float(v):g}" for k, v in live.items()))
        return ""

    def _param(self, name: str) -> Any:
        """A parameter's value as read (and checked) at the last configure."""
        return self._values[name]

    # ---------------------------------------------------------------- lifecycle
    def _configure(self, values: dict[str, Any], cell: AsBuiltCell, path: str) -> tuple[DriveStateMachine, str]:
        """Build the backend and the state machine from the table's `values` (checked) on `cell` (from `path`):
        (the state machine, the log line). HexapodError refuses the configuration with its message."""
        raise NotImplementedError

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._refuse_given()
            values = table_values(self, self._table)
            for name in ("joint_state_rate", "ground_truth_rate"):
                if values[name] > self._max_rate(values):
                    raise ConfigurationError(f"{name} must be at most {self._max_rate(values):g} Hz "
                                             f"({self._max_rate_text}), got {values[name]}")
            path = str(values["as_built_file"]) or str(config_dir() / "as_built_sim.yaml")
            self._values = values
            cell = load_as_built(path, geometry_dir=config_dir())
            driver, line = self._configure(values, cell, path)
            verifier = Verifier(load_key(str(values["seal_key_file"]), self.get_namespace()))
        except HexapodError as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._driver = driver
            self._verifier = verifier
        self._js_every = max(1, round(driver.params.servo_rate / float(values["joint_state_rate"])))
        self._truth_period = 1.0 / float(values["ground_truth_rate"])
        self._create_entities()
        self._publish_state("inactive")
        self.get_logger().info(f"configured: {line}")
        return TransitionCallbackReturn.SUCCESS

    #: what bounds the joint-state and ground-truth rates (for the refusal)
    _max_rate_text = "the servo rate"

    def _max_rate(self, values: dict[str, Any]) -> float:
        raise NotImplementedError

    def _servo_loop(self) -> None:
        raise NotImplementedError

    def _refuse_given(self) -> None:
        """Parameters given at start-up that this driver refuses (ConfigurationError naming them); none here."""

    def _enable_on_activate(self) -> None:
        """enable_on_activate: the state machine's enable (a backend with a controller to switch on does more)."""
        with self._lock:
            assert self._driver is not None
            self._driver.enable()

    def servo_statistics(self) -> tuple[float, float, float]:
        """(servo rate Hz, p99 jitter s, max jitter s) over the last window, as DriverState reports them."""
        raise NotImplementedError

    def _create_entities(self) -> None:
        """Publishers, subscriptions, services and timers (on_configure). Joint states and ground truth
        are lifecycle publishers: they publish only while active. The driver state (latched) and the
        diagnostics are plain publishers, because inactive drives have a state to show too."""
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._state_pub = self.create_publisher(DriverState, names.DRIVER_STATE, latched)
        self._js_pub = self.create_lifecycle_publisher(JointState, self._param("joint_state_topic"), 50)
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
        self._lane.node.create_subscription(LegSetpoint, self._param("command_topic"),
                                            self._on_command, stream_reader_qos())
        # trajectory segments: few and precious, reliable with a deep history (a segment lost is a motion stopped)
        self._lane.node.create_subscription(LegTrajectorySegment, self._param("trajectory_topic"),
                                            self._on_segment, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        for name, fn in (("enable", self._enable), ("disable", self._disable), ("stop", self._stop), ("home", self._home)):
            self._entities.append(self.create_service(Trigger, names.driver_service(name), fn, qos_profile=service_qos()))
        # while the servo thread runs it publishes the driver state and the ground truth itself, in the
        # same wake-up as the joint states (each wake-up of a thread costs more than its work here: cold
        # caches); this timer only publishes the state while it does not run (inactive)
        self._entities.append(self.create_timer(1.0 / max(self._param("idle_state_rate"), 0.1),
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

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_activate(state)  # the lifecycle publishers (joint states, ground truth) start publishing
        self._running.set()
        self._thread = threading.Thread(target=self._servo_loop, name="servo", daemon=True)
        self._thread.start()
        if self._param("enable_on_activate"):
            self._enable_on_activate()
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

    @staticmethod
    def _resting(drv: DriveStateMachine) -> bool:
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
        prio = self._param("realtime_priority")
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # 0 = this thread on Linux
            self.get_logger().info(f"servo thread at SCHED_FIFO priority {prio}")
        except (OSError, AttributeError) as exc:
            self.get_logger().warn(f"realtime_priority {prio} not granted ({exc}); servo thread at normal priority")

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
        every = max(1, round(self._param("state_rate")
                             / max(self._param("idle_state_rate"), 0.1)))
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



"""workspace_guard: every setpoint passes it; nothing outside the machine's real limits reaches the driver.

Services (SI units):
  /hexapod/guard/check_pose          hexapod_interfaces/srv/CheckPose
  /hexapod/guard/check_trajectory    hexapod_interfaces/srv/CheckTrajectory
  /hexapod/guard/furthest_reachable  hexapod_interfaces/srv/FurthestReachable
  /hexapod/guard/load_geometry       hexapod_interfaces/srv/LoadGeometry (limits follow the geometry)
  /hexapod/guard/reset               std_srvs/srv/Trigger (resume forwarding after a violation)
  /hexapod/guard/stop                std_srvs/srv/Trigger (STOP: end the motion in force; core.motion.arbiter)
Topics:
  in  /hexapod/planner/trajectory    hexapod_interfaces/msg/PoseTrajectorySegment: the planner's timed path,
                                     handed over ahead in segments; every sample is checked before any of
                                     the segment is forwarded, whole, as
  out /hexapod/driver/trajectory     hexapod_interfaces/msg/LegTrajectorySegment (actuator lengths, m, and
                                     velocities, m/s, from this node's model: J [v; w])
  in  /hexapod/planner/setpoint      geometry_msgs/PoseStamped: the jog / teleoperation stream (<= 50 Hz,
                                     stamped ahead), each setpoint checked, forwarded as
  out /hexapod/driver/command        hexapod_interfaces/msg/LegSetpoint (leg_1..leg_6 lengths, m), sealed, for
                                     valid setpoints of the motion in force
  in  /hexapod/driver/state          a stop the driver reports (whoever asked it) ends the motion in force
  out /hexapod/guard/safety_state    hexapod_interfaces/msg/SafetyState, TRANSIENT_LOCAL (latched)
  out /diagnostics                   diagnostic_msgs/DiagnosticArray
  out /hexapod/guard/envelope_markers visualization_msgs/MarkerArray, TRANSIENT_LOCAL (the envelope)

In line: the first invalid setpoint or segment stops forwarding; the state is published (latched) with
the reason, and nothing is forwarded again until /hexapod/guard/reset. One motion at a time
(core.motion.arbiter): a second setpoint stream, a trajectory while a stream moves, or anything of a
motion that STOP ended is refused without stopping the motion in force. Everything forwarded carries
the guard's seal (core.motion.seal): the driver executes nothing else. The geometry (model and rules) is
one immutable pair swapped in one assignment, so a sample is checked and converted with the same one,
and a new geometry is refused while a motion is in flight.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseStamped
from hexapod_interfaces.msg import DriverState, LegSetpoint, LegTrajectorySegment, PoseTrajectorySegment, SafetyState
from hexapod_interfaces.srv import CheckPose, CheckTrajectory, FurthestReachable, LoadGeometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import MarkerArray

from hexapod_ros import names
from hexapod_ros.core.errors import HexapodError, RequestError
from hexapod_ros.core.model.cell_model import CellModel
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.motion.arbiter import ArbiterLimits, MotionArbiter
from hexapod_ros.core.motion.guard import (
    GUARD_LIMIT_PARAMETERS,
    Guard,
    GuardLimits,
    Violation,
    guard_limits_from,
)
from hexapod_ros.core.motion.guard_stage import CheckedSetpoint, GuardStage
from hexapod_ros.core.motion.seal import CHANNEL_SEGMENT, CHANNEL_SETPOINT, Sealer, load_key, segment_content, setpoint_content
from hexapod_ros.nodes.common import (
    Lane,
    follow_cell_temperature,
    load_model,
    run_node,
    service_qos,
    set_geometry_parameter,
)
from hexapod_ros.nodes.conversions import arrays_to_pose, pose_to_arrays, set_stamp, stamp_s, stream_reader_qos
from hexapod_ros.nodes.markers import envelope_markers
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id
from hexapod_ros.nodes.tables import GUARD_TABLE


class WorkspaceGuard(Node):
    """Thin ROS shell over hexapod_ros.core.motion.guard."""

    def __init__(self) -> None:
        super().__init__("workspace_guard")
        unknown = declare_table(self, GUARD_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of workspace_guard (ignored): {', '.join(unknown)}")
        self._base_frame = read_base_frame_id(self)

        self._cell_temperature = follow_cell_temperature(self)  # a compensated model scales by it
        model = load_model(str(self.get_parameter("geometry_file").value), self._cell_temperature)
        self._pair = GuardStage(model, Guard(model.kin, self._limits_from({})))
        # held by a setpoint or segment from its check to its forwarding, and by a reload from its
        # "nothing in flight?" to its swap: a reload never slips between a check and its forward
        self._swap_lock = threading.Lock()
        self._motion_until = -np.inf  # node-clock time until which forwarded samples are due (a motion in flight)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._forwarding = True
        self._forwarded = 0
        self._refused = 0
        self._last_reason = ""
        self._last_violations = 0
        self._refused_pose = Pose()
        self._arbiter = MotionArbiter(ArbiterLimits(float(self.get_parameter("stream_gap").value),
                                                    float(self.get_parameter("stream_max_jump").value)))
        self._refused_trajectory = 0
        self._refusal_published = 0.0
        self._published_motion = ""
        self._driver_state = -1
        self._sealer = Sealer(load_key(str(self.get_parameter("seal_key_file").value), self.get_namespace()))

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._state_pub = self.create_publisher(SafetyState, names.SAFETY_STATE, latched)
        self._diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, 10)
        self._env_pub = self.create_publisher(MarkerArray, names.ENVELOPE_MARKERS, latched)
        # the setpoint stream has a lane of its own (node workspace_guard_stream): services and
        # timers on this node never hold a setpoint back
        self._lane = Lane("workspace_guard_stream")
        self._cmd_pub = self._lane.node.create_publisher(LegSetpoint, str(self.get_parameter("command_topic").value), 50)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._traj_pub = self._lane.node.create_publisher(LegTrajectorySegment, names.LEG_TRAJECTORY, reliable)
        self._lane.node.create_subscription(PoseTrajectorySegment, names.POSE_TRAJECTORY, self._on_segment,
                                            reliable)
        self._segments_forwarded = 0
        self._undelivered = 0  # checked segments no driver was subscribed to receive
        self._lane.node.create_subscription(PoseStamped, str(self.get_parameter("setpoint_topic").value),
                                            self._on_setpoint, stream_reader_qos())
        self._lead_min = np.inf
        self._callback_max = 0.0
        self.create_service(CheckPose, names.CHECK_POSE, self._check_pose, qos_profile=service_qos())
        self.create_service(CheckTrajectory, names.CHECK_TRAJECTORY, self._check_trajectory, qos_profile=service_qos())
        self.create_service(FurthestReachable, names.FURTHEST_REACHABLE, self._furthest, qos_profile=service_qos())
        self.create_service(LoadGeometry, names.GUARD_LOAD_GEOMETRY, self._load_geometry, qos_profile=service_qos())
        self.create_service(Trigger, names.GUARD_RESET, self._reset, qos_profile=service_qos())
        self.create_service(Trigger, names.GUARD_STOP, self._stop, qos_profile=service_qos())
        latched_in = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(DriverState, names.DRIVER_STATE, self._on_driver_state, latched_in)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.2, self._publish_motion)  # the motion in force as it starts and ends
        self._publish_state()
        self._publish_envelope()
        self._lane.start()
        self.get_logger().info(f"guarding with geometry '{self._model.kin.geometry.name}' ({self._model.path})")

    @property
    def _model(self) -> CellModel:
        return self._pair.model

    @property
    def _guard(self) -> Guard:
        return self._pair.guard

    def _in_motion(self) -> str:
        """Why the geometry cannot change now ('' when it can)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        if now < self._motion_until:
            return (f"a motion is in flight (forwarded samples due until {self._motion_until - now:.2f} s from now): "
                    "the geometry cannot change while moving")
        return ""

    # ---------------------------------------------------------------- configuration
    def _limits_from(self, overrides: dict[str, object]) -> GuardLimits:
        """The limits of the parameters in force, with `overrides` (a parameter change being judged)."""
        return guard_limits_from({name: overrides[name] if name in overrides else self.get_parameter(name).value
                                  for name in GUARD_LIMIT_PARAMETERS})

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        why = check_changes(GUARD_TABLE, changes)
        if why:
            self.get_logger().error(f"parameter change refused: {why}")
            return SetParametersResult(successful=False, reason=why)
        try:
            model = load_model(str(changes["geometry_file"]), self._cell_temperature) if "geometry_file" in changes \
                else self._model
            if "geometry_file" in changes or any(k in GUARD_LIMIT_PARAMETERS for k in changes):
                pair = GuardStage(model, Guard(model.kin, self._limits_from(changes)))
                with self._swap_lock:
                    busy = self._in_motion()
                    if busy:
                        raise RequestError(busy)
                    self._pair = pair
                self._publish_envelope()
        except HexapodError as exc:
            self.get_logger().error(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _load_geometry(self, req: LoadGeometry.Request, resp: LoadGeometry.Response) -> LoadGeometry.Response:
        """Through geometry_file (one way in: refused while a motion is in flight, the limits of the parameters
        in force on the new geometry's joint axes); the parameter then names the geometry in force."""
        ok, why = set_geometry_parameter(self, req.path)
        resp.success = ok
        resp.message = f"guard limits follow geometry '{self._model.kin.geometry.name}'" if ok else why
        resp.geometry_name = self._model.kin.geometry.name
        resp.geometry_file = str(self._model.path)
        return resp

    # ---------------------------------------------------------------- services
    def _check_pose(self, req: CheckPose.Request, resp: CheckPose.Response) -> CheckPose.Response:
        try:
            p, r = pose_to_arrays(req.pose)
        except RequestError as exc:
            resp.ok, resp.violations, resp.reasons, resp.margin = False, int(Violation.INVALID), [str(exc)], -np.inf
            return resp
        res = self._guard.check(p[None], r[None])
        resp.ok = bool(res.ok[0])
        resp.violations = int(res.violations[0])
        resp.margin = float(res.margin[0])
        resp.reasons = res.reasons(0)
        resp.leg_lengths = self._model.command(res.lengths[0]).tolist()
        resp.stroke_margin = res.stroke_margin[0].tolist()
        resp.base_joint_angle = res.base_angle[0].tolist()
        resp.platform_joint_angle = res.platform_angle[0].tolist()
        resp.joint_angle_margin = res.joint_angle_margin[0].tolist()
        resp.leg_clearance = float(res.leg_clearance[0])
        resp.closest_legs = [int(v) + 1 for v in res.closest_pair[0]]
        resp.min_singular_value = float(res.min_singular_value[0])
        resp.envelope_margin = float(res.envelope_margin[0])
        return resp

    def _check_trajectory(self, req: CheckTrajectory.Request, resp: CheckTrajectory.Response
                          ) -> CheckTrajectory.Response:
        resp.first_violation_index, resp.first_violation_time = -1, float("nan")
        try:
            if len(req.times) != len(req.poses) or len(req.poses) == 0:
                raise RequestError(f"times ({len(req.times)}) and poses ({len(req.poses)}) must be non-empty and "
                                   "of equal length")
            arrays = [pose_to_arrays(pz, f"poses[{k}]") for k, pz in enumerate(req.poses)]
            p = np.array([a[0] for a in arrays])
            r = np.array([a[1] for a in arrays])
            ok, t_bad, frac, k = self._guard.check_trajectory(np.asarray(req.times, dtype=np.float64), p, r)
        except HexapodError as exc:
            resp.ok, resp.violations, resp.message, resp.fraction_executable = False, int(Violation.INVALID), str(exc), 0.0
            return resp
        resp.ok, resp.fraction_executable = ok, frac
        if not ok:
            res = self._guard.check(p[k : k + 1], r[k : k + 1])
            resp.first_violation_index, resp.first_violation_time = k, t_bad
            resp.violations, resp.reasons = int(res.violations[0]), res.reasons(0)
            resp.message = f"sample {k} at t = {t_bad:.4f} s violates: " + "; ".join(resp.reasons)
        return resp

    def _furthest(self, req: FurthestReachable.Request, resp: FurthestReachable.Response
                  ) -> FurthestReachable.Response:
        try:
            p, r = pose_to_arrays(req.start, "start")
            d = np.array([req.direction.linear.x, req.direction.linear.y, req.direction.linear.z,
                          req.direction.angular.x, req.direction.angular.y, req.direction.angular.z])
            s, pe, re = self._guard.furthest_along(p, r, d, float(req.max_distance))
        except HexapodError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        resp.success = True
        resp.distance = float(s)
        arrays_to_pose(pe, re, resp.pose)
        resp.message = "start pose violates a limit" if s == 0.0 else ""
        return resp

    def _reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was = self._forwarding
        self._forwarding = True
        self._last_reason, self._last_violations = "", 0
        self._publish_state()
        self._publish_diagnostics()
        resp.success = True
        resp.message = "already forwarding" if was else "reset: forwarding setpoints again"
        self.get_logger().info(resp.message)
        return resp

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _stop(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        """STOP: the motion in force ends here (the driver's stop brings the legs to rest)."""
        with self._swap_lock:
            self._arbiter.stop(self._now(), "stop requested (hexapod/guard/stop)")
        self._publish_state()
        resp.success, resp.message = True, "stopped: the motion in force ends; nothing of it is forwarded again"
        self.get_logger().warn(resp.message)
        return resp

    def _on_driver_state(self, msg: DriverState) -> None:
        """A stop the driver reports (its stop service called by anyone, its watchdog, a fault) ends the
        motion in force as the guard's own STOP does."""
        if msg.trajectory_state in (DriverState.TRAJECTORY_DONE, DriverState.TRAJECTORY_ABORTED):
            with self._swap_lock:
                self._arbiter.trajectory_ended(int(msg.trajectory_id))
        state, was = int(msg.state), self._driver_state
        self._driver_state = state
        if was < 0 or state == was:
            return
        entering = state == DriverState.STOPPING or (
            state in (DriverState.FAULT, DriverState.DISABLED) and was != DriverState.STOPPING)
        if entering:
            why = msg.fault or msg.trajectory_message or msg.state_name
            with self._swap_lock:
                self._arbiter.stop(self._now(), f"the driver is {msg.state_name}: {why}")
            self._publish_state()

    def _publish_motion(self) -> None:
        if self._arbiter.motion(self._now()) != self._published_motion:
            self._publish_state()

    def _arbitration_refused(self, why: str, trajectory_id: int = 0) -> None:
        self._refused += 1
        if trajectory_id:
            self._refused_trajectory = trajectory_id
        self.get_logger().warn(why, throttle_duration_sec=1.0)
        now = time.monotonic()
        if trajectory_id or now - self._refusal_published > 0.2:  # a stray stream's 50 Hz: 5 states a second
            self._refusal_published = now
            self._publish_state()

    # ---------------------------------------------------------------- in-line guarding
    def destroy_node(self) -> None:
        self._lane.close()
        super().destroy_node()

    def _on_setpoint(self, msg: PoseStamped) -> None:
        t0 = time.monotonic()
        stamp = stamp_s(msg.header.stamp)
        if stamp > 0.0:
            self._lead_min = min(self._lead_min, stamp - self.get_clock().now().nanoseconds * 1e-9)
        try:
            with self._swap_lock:
                self._guard_setpoint(msg)
        finally:
            self._callback_max = max(self._callback_max, time.monotonic() - t0)

    def _guard_setpoint(self, msg: PoseStamped) -> None:
        pair = self._pair  # one geometry for the check and the conversion
        if not self._forwarding:
            self._refused += 1
            return
        try:
            p, r = pose_to_arrays(msg.pose, "setpoint.pose")
            checked = pair.setpoint(p, r)
        except RequestError as exc:
            checked = CheckedSetpoint(False, int(Violation.INVALID), str(exc), np.full(6, np.nan))
        if not checked.ok:
            self._forwarding = False
            self._refused += 1
            self._last_violations, self._last_reason = checked.violations, checked.reason
            self._refused_pose = msg.pose
            self.get_logger().error(f"setpoint refused, forwarding stopped until reset: {self._last_reason}")
            self._publish_state()
            self._publish_diagnostics()
            return
        cmd = checked.command
        now = self._now()
        stamp = stamp_s(msg.header.stamp)
        starts = not self._arbiter.stream_live(now)
        ok, why = self._arbiter.offer_setpoint(now, stamp if stamp > 0 else now, cmd)
        if not ok:
            self._arbitration_refused(why)
            return
        out = LegSetpoint()
        out.header = msg.header
        out.position = cmd.tolist()
        out.seal_counter, seal = self._sealer.seal(CHANNEL_SETPOINT, setpoint_content(
            msg.header.stamp.sec, msg.header.stamp.nanosec, out.position))
        out.seal = list(seal)
        self._cmd_pub.publish(out)
        self._forwarded += 1
        if starts:
            self._publish_state()
        self._motion_until = max(self._motion_until, max(stamp, now) + 0.5)

    def _on_segment(self, msg: PoseTrajectorySegment) -> None:
        """Check every sample of a trajectory segment; forward it whole in leg space, or refuse it whole
        and latch off with the reason (nothing of a refused segment reaches the driver)."""
        with self._swap_lock:
            self._guard_segment(msg)

    def _guard_segment(self, msg: PoseTrajectorySegment) -> None:
        t0 = time.monotonic()
        pair = self._pair
        n = len(msg.poses)
        name = f"trajectory {msg.trajectory_id} segment {msg.sequence}"
        if not self._forwarding:
            self._refused += max(n, 1)
            self.get_logger().warn(f"{name} not forwarded: forwarding is stopped ({self._last_reason})",
                                   throttle_duration_sec=1.0)
            return
        stamp = stamp_s(msg.header.stamp)
        tf = np.asarray(msg.time_from_start, dtype=np.float64)
        checked = pair.segment(
            name, tf, np.array([(q.position.x, q.position.y, q.position.z) for q in msg.poses]).reshape(-1, 3),
            np.array([(q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w)
                      for q in msg.poses]).reshape(-1, 4),
            np.array([(t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
                      for t in msg.twists]).reshape(-1, 6))
        if not checked.ok:
            self._forwarding = False
            self._refused += max(n, 1)
            self._last_violations, self._last_reason = checked.violations, checked.reason
            if checked.bad_pose is not None:
                arrays_to_pose(checked.bad_pose[0], checked.bad_pose[1], self._refused_pose)
            self.get_logger().error(f"trajectory segment refused, forwarding stopped until reset: {self._last_reason}")
            self._publish_state()
            self._publish_diagnostics()
            return
        cmd, cmd_rate = checked.commands, checked.command_rates
        ok, why = self._arbiter.offer_segment(self._now(), int(msg.trajectory_id), stamp + float(tf[-1]),
                                              msg.mode == PoseTrajectorySegment.REPLACE)
        if not ok:
            self._arbitration_refused(f"{name} not forwarded: {why}", int(msg.trajectory_id))
            return
        out = LegTrajectorySegment(trajectory_id=msg.trajectory_id, sequence=msg.sequence, mode=msg.mode, last=msg.last)
        out.trajectory.header = msg.header
        out.trajectory.joint_names = list(LEG_NAMES)
        pts = []
        for k in range(n):
            pts.append(JointTrajectoryPoint(positions=cmd[k].tolist(), velocities=cmd_rate[k].tolist(),
                                            time_from_start=set_stamp(Duration(), float(tf[k]))))
        out.trajectory.points = pts
        out.seal_counter, seal = self._sealer.seal(CHANNEL_SEGMENT, segment_content(
            out.trajectory_id, out.sequence, out.mode, out.last, msg.header.stamp.sec, msg.header.stamp.nanosec,
            LEG_NAMES, np.array([stamp_s(q.time_from_start) for q in pts]), cmd, cmd_rate))
        out.seal = list(seal)
        if not self._driver_connected():
            self._undelivered += 1
            self.get_logger().error(f"{name} not forwarded: no joint driver has subscribed to "
                                    f"{self._traj_pub.topic_name} within driver_connect_timeout")
            return
        self._traj_pub.publish(out)
        self._forwarded += n
        self._segments_forwarded += 1
        self._motion_until = max(self._motion_until, stamp + float(tf[-1]) + 0.5)
        self._callback_max = max(self._callback_max, time.monotonic() - t0)

    def _driver_connected(self) -> bool:
        """True once a driver's subscription has matched the trajectory publisher, waiting for it up to
        driver_connect_timeout: a volatile segment published before the match reaches nobody. The
        driver on another host is discovered seconds after this node starts (the client that saw its
        joint states proves nothing about this node's own match), and a goal sent in that window was
        lost whole (test_netns, 3 runs in 10)."""
        if self._traj_pub.get_subscription_count() > 0:
            return True
        t0 = time.monotonic()
        end = t0 + float(self.get_parameter("driver_connect_timeout").value)
        while self._traj_pub.get_subscription_count() == 0:
            if time.monotonic() >= end:
                return False
            time.sleep(0.005)
        self.get_logger().info(f"a joint driver subscribed to {self._traj_pub.topic_name} "
                               f"{time.monotonic() - t0:.2f} s after the segment came: forwarded")
        return True

    def _publish_state(self) -> None:
        st = SafetyState()
        st.header.stamp = self.get_clock().now().to_msg()
        st.header.frame_id = self._base_frame
        st.forwarding = self._forwarding
        st.violations = self._last_violations
        st.reason = self._last_reason
        st.refused_pose = self._refused_pose
        st.forwarded_count, st.refused_count = self._forwarded, self._refused
        arb = self._arbiter
        st.motion = self._published_motion = arb.motion(self._now())
        st.stops, st.stop_reason = arb.stops, arb.last_stop_reason
        st.motion_refused, st.last_refusal = arb.refused, arb.last_refusal
        st.refused_trajectory_id = self._refused_trajectory
        self._state_pub.publish(st)

    def _publish_envelope(self) -> None:
        self._env_pub.publish(envelope_markers(self._guard.limits.envelope, self._base_frame,
                                               self.get_clock().now().to_msg()))

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(name=f"hexapod/{self.get_name()}", hardware_id=self._model.kin.geometry.name)
        status.level = DiagnosticStatus.OK if self._forwarding else DiagnosticStatus.ERROR
        status.message = "forwarding setpoints" if self._forwarding else f"stopped: {self._last_reason}"
        status.values = [KeyValue(key="forwarded", value=str(self._forwarded)),
                         KeyValue(key="refused", value=str(self._refused)),
                         KeyValue(key="violations", value=str(self._last_violations)),
                         KeyValue(key="geometry_file", value=str(self._model.path)),
                         KeyValue(key="segments_forwarded", value=str(self._segments_forwarded)),
                         KeyValue(key="segments_undelivered", value=str(self._undelivered)),
                         # stream health since the last report: the least time a setpoint had left before
                         # its stamp when it arrived (the planner's lead minus the delay; near zero or
                         # negative, the driver is extrapolating) and the slowest in-line check
                         KeyValue(key="setpoint_lead_min_ms", value=f"{self._lead_min * 1e3:.1f}"),
                         KeyValue(key="check_time_max_ms", value=f"{self._callback_max * 1e3:.2f}")]
        self._lead_min, self._callback_max = np.inf, 0.0
        arr.status = [status]
        self._diag_pub.publish(arr)


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(GUARD_TABLE, args)
    return run_node(WorkspaceGuard, "workspace_guard", args)


if __name__ == "__main__":
    raise SystemExit(main())

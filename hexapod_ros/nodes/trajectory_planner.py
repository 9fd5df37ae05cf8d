"""trajectory_planner: Cartesian paths with jerk-limited timing, validated by the guard, streamed.

Action  /hexapod/planner/execute_path   hexapod_interfaces/action/ExecutePath
Service /hexapod/planner/set_frames     hexapod_interfaces/srv/SetFrames (refused while moving)
Service /hexapod/planner/load_geometry  hexapod_interfaces/srv/LoadGeometry (a calibrated one too; refused while moving)
Topics:
  out /hexapod/planner/setpoint   geometry_msgs/PoseStamped platform pose setpoints at `servo_rate`,
                                  header.stamp = the time each setpoint applies to
  in  /hexapod/joint_states       measured legs (tracking error, start pose, final pose)
  in  /hexapod/driver/state       the driver must be ENABLED
  in  /hexapod/guard/safety_state the guard's latched state (a stopped stream aborts the goal)

A goal is planned (core.trajectory), then checked whole by /hexapod/guard/check_trajectory before
any motion: refused with the guard's reason and the executable fraction. During the motion every
setpoint still passes the guard in line. One goal at a time (a second goal is rejected); cancel
slows the path's clock jerk-limited to rest, so the platform stops on the validated path. A
tracking error beyond the path tolerance stops the motion the same way and aborts the goal.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped
from hexapod_interfaces.action import ExecutePath
from hexapod_interfaces.msg import DriverState, SafetyState
from hexapod_interfaces.srv import CheckTrajectory, LoadGeometry, SetFrames
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.action.server import ActionServer, CancelResponse, GoalResponse, ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from hexapod_ros.core.frames import Frame, platform_to_tcp
from hexapod_ros.core.geometry import GeometryError
from hexapod_ros.core.orientation import matrix_to_quaternion, tt_to_matrix
from hexapod_ros.core.trajectory import MotionLimits, PathPlanner, PathType, PlanningError, TimedPath
from hexapod_ros.nodes.common import Model, exit_after_grace, load_model
from hexapod_ros.nodes.conversions import (
    RequestError,
    arrays_to_pose,
    joint_state_lengths,
    pose_to_arrays,
    stream_reader_qos,
)

PREFIX = "/hexapod/planner"
R = ExecutePath.Result
LIMIT_FIELDS = ("linear_velocity", "linear_acceleration", "linear_jerk", "angular_velocity", "angular_acceleration",
                "angular_jerk", "leg_velocity", "leg_acceleration")
GUARD_SAMPLES_MAX = 5000


def frame_from_param(values: list[float], name: str) -> Frame:
    """[x, y, z, phi, theta, sigma] (m, rad; T&T angles) -> Frame; ValueError naming the parameter."""
    v = [float(x) for x in values]
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be 6 finite values [x, y, z (m), phi, theta, sigma (rad)], got {v}")
    return Frame(np.array(v[:3]), tt_to_matrix(v[3], v[4], v[5]).reshape(3, 3))


def _stream_lists(path: TimedPath) -> tuple[list[list[float]], list[list[float]]]:
    """Platform positions and quaternions (x, y, z, w) of every sample as Python floats."""
    return path.platform_position.tolist(), matrix_to_quaternion(path.platform_rotation).tolist()


class _GapMeter:
    """Largest interval between consecutive publishes (stream health, logged per goal)."""

    def __init__(self) -> None:
        self.count, self.largest, self._last = 0, 0.0, math.nan

    def tick(self) -> None:
        now = time.perf_counter()
        if self.count:
            self.largest = max(self.largest, now - self._last)
        self._last = now
        self.count += 1


@dataclass
class _Run:
    """The executing goal's stream."""

    path: TimedPath
    t0: float  # clock time of sample 0 (s)
    stopping: bool = False
    stop_reason: tuple[int, str] | None = None
    max_error: float = 0.0
    last_error: np.ndarray | None = None
    handle: ServerGoalHandle | None = None
    current: TimedPath | None = None  # the path being streamed (the stop path after a stop)
    k: int = 0  # sample of `current` last published
    offset: float = 0.0  # time of current's sample 0 from the goal's start, s


class TrajectoryPlanner(Node):
    """Thin ROS shell over hexapod_ros.core.trajectory."""

    def __init__(self) -> None:
        super().__init__("trajectory_planner")
        d = MotionLimits()
        desc = ParameterDescriptor
        self.declare_parameter("geometry_file", "", desc(description="geometry YAML; '' = nominal MOOG FCS 5000E"))
        self.declare_parameter("servo_rate", 500.0, desc(description="setpoint stream rate, Hz"))
        for name in LIMIT_FIELDS:
            self.declare_parameter(name, float(getattr(d, name)), desc(description="default limit, SI"))
        self.declare_parameter("leg_jerk", d.leg_jerk, desc(description="m/s^3, point-to-point moves"))
        self.declare_parameter("blend_radius", 0.0, desc(description="m, default LINEAR corner blend"))
        self.declare_parameter("path_tolerance", 0.5e-3, desc(description="m, largest leg tracking error while moving"))
        self.declare_parameter("goal_tolerance", 0.1e-3, desc(description="m, largest leg error at the end"))
        self.declare_parameter("goal_time_tolerance", 0.5, desc(description="s after the planned end"))
        self.declare_parameter("work_frame", [0.0] * 6, desc(
            description="work frame in base: x, y, z (m), phi, theta, sigma (rad)"))
        self.declare_parameter("tool_frame", [0.0] * 6, desc(
            description="TCP / pivot in platform: x, y, z (m), phi, theta, sigma (rad)"))
        self.declare_parameter("require_guard", True, desc(description="refuse goals when the guard cannot check them"))
        self.declare_parameter("guard_timeout", 3.0, desc(description="s to wait for the guard's check"))
        self.declare_parameter("feedback_rate", 20.0, desc(description="Hz"))
        self.declare_parameter("stream_lead", 0.15, desc(
            description="s each setpoint is sent ahead of its time (the driver buffers and interpolates)"))
        self.declare_parameter("joint_state_timeout", 0.5, desc(description="s: older joint states = no driver"))

        g = self.get_parameter
        self._model: Model = load_model(str(g("geometry_file").value))
        self._work = frame_from_param(list(g("work_frame").value), "work_frame")
        self._tool = frame_from_param(list(g("tool_frame").value), "tool_frame")
        rate = float(g("servo_rate").value)
        if not (math.isfinite(rate) and 100.0 <= rate <= 2000.0):
            raise ValueError(f"servo_rate must be in [100, 2000] Hz, got {rate}")
        self._dt = 1.0 / rate
        self._planner = PathPlanner(self._model.kin, self._dt, self._tool)
        self._lock = threading.Lock()
        self._run: _Run | None = None
        self._busy = False
        self._legs: np.ndarray | None = None
        self._legs_time = -math.inf
        self._legs_stamp = 0.0
        self._driver_state: DriverState | None = None
        self._guard_state: SafetyState | None = None
        self._seed = (self._model.kin.home_position, self._model.kin.home_rotation)

        cb = ReentrantCallbackGroup()
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self.create_publisher(PoseStamped, f"{PREFIX}/setpoint", 50)
        # The high-rate inputs go to a second node on a single-threaded executor of its own: rclpy's
        # multi-threaded executor costs about 2 ms of CPU per message, too much for joint states.
        self.monitor = Node("trajectory_planner_monitor")
        self.monitor.create_subscription(JointState, "/hexapod/joint_states", self._on_joint_state, stream_reader_qos())
        self.monitor.create_subscription(DriverState, "/hexapod/driver/state", self._on_driver_state, latched)
        self.monitor.create_subscription(SafetyState, "/hexapod/guard/safety_state", self._on_guard_state, latched)
        self._guard_client = self.create_client(CheckTrajectory, "/hexapod/guard/check_trajectory", callback_group=cb)
        self.create_service(SetFrames, f"{PREFIX}/set_frames", self._set_frames, callback_group=cb)
        self.create_service(LoadGeometry, f"{PREFIX}/load_geometry", self._load_geometry, callback_group=cb)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0 / float(g("feedback_rate").value), self._feedback, callback_group=cb)
        self._action = ActionServer(self, ExecutePath, f"{PREFIX}/execute_path", execute_callback=self._execute,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel, callback_group=cb)
        self.get_logger().info(f"planning on '{self._model.kin.geometry.name}', streaming at {rate:.0f} Hz")

    # ---------------------------------------------------------------- inputs
    def _now(self) -> float:
        return float(self.get_clock().now().nanoseconds * 1e-9)

    def _on_joint_state(self, msg: JointState) -> None:
        try:  # real lengths from here on: the planner's kinematics work in them
            legs = self._model.real(joint_state_lengths(msg.name, msg.position))
        except RequestError:
            return
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self._legs, self._legs_time, self._legs_stamp = legs, self._now(), stamp
            run = self._run
            if run is None or run.stopping:
                return
            x = (stamp - run.t0) / self._dt  # planned legs at the measurement's instant, interpolated
            k = math.floor(x)
            if 0 <= k < run.path.times.size - 1:
                w = x - k
                err = (1.0 - w) * run.path.leg_lengths[k] + w * run.path.leg_lengths[k + 1] - legs
                run.last_error = err
                run.max_error = max(run.max_error, float(np.max(np.abs(err))))

    def _on_driver_state(self, msg: DriverState) -> None:
        self._driver_state = msg

    def _on_guard_state(self, msg: SafetyState) -> None:
        self._guard_state = msg

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        if self._busy and any(k in changes for k in ("work_frame", "tool_frame", "geometry_file", "servo_rate")):
            return SetParametersResult(successful=False, reason="a goal is executing: frames and geometry cannot change "
                                                                 "while moving")
        try:
            work = frame_from_param(list(changes["work_frame"]), "work_frame") if "work_frame" in changes else self._work
            tool = frame_from_param(list(changes["tool_frame"]), "tool_frame") if "tool_frame" in changes else self._tool
            model = load_model(str(changes["geometry_file"])) if "geometry_file" in changes else self._model
            if "servo_rate" in changes:
                raise ValueError("servo_rate is fixed at start-up")
            for name in (*LIMIT_FIELDS, "leg_jerk"):
                if name in changes:
                    MotionLimits(**{name: float(changes[name])})
        except (ValueError, GeometryError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._work, self._tool, self._model = work, tool, model
        self._planner = PathPlanner(model.kin, self._dt, tool)
        return SetParametersResult(successful=True)

    def _load_geometry(self, req: LoadGeometry.Request, resp: LoadGeometry.Response) -> LoadGeometry.Response:
        try:
            model = load_model(req.path)
        except GeometryError as exc:
            model, resp.success, resp.message = None, False, str(exc)
        with self._lock:  # a goal is accepted under the same lock
            if model is not None and self._busy:
                resp.success, resp.message = False, "a goal is executing: the geometry cannot change while moving"
            elif model is not None:
                self._model, self._planner = model, PathPlanner(model.kin, self._dt, self._tool)
                resp.success = True
                resp.message = (f"planning on '{model.kin.geometry.name}'"
                                + (" with its actuator corrections" if model.calibrated else ""))
        resp.geometry_name = self._model.kin.geometry.name
        resp.geometry_file = str(self._model.path)
        return resp

    def _set_frames(self, req: SetFrames.Request, resp: SetFrames.Response) -> SetFrames.Response:
        if self._busy:
            resp.success, resp.message = False, "a goal is executing: frames cannot change while moving"
            return resp
        try:
            wp, wr = pose_to_arrays(req.work_frame, "work_frame")
            tp, tr = pose_to_arrays(req.tool_frame, "tool_frame")
            self._work, self._tool = Frame(wp, wr), Frame(tp, tr)
        except (RequestError, ValueError) as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        self._planner = PathPlanner(self._model.kin, self._dt, self._tool)
        resp.success = True
        resp.message = (f"work frame at {(wp * 1e3).round(3).tolist()} mm, tool centre point at "
                        f"{(tp * 1e3).round(3).tolist()} mm in the platform frame")
        return resp

    # ---------------------------------------------------------------- action plumbing
    def _on_goal(self, goal: ExecutePath.Goal) -> GoalResponse:
        with self._lock:
            if self._busy:
                self.get_logger().warn("goal rejected: another goal is executing (one active goal at a time)")
                return GoalResponse.REJECT
            self._busy = True
        return GoalResponse.ACCEPT

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _finish(self, handle: ServerGoalHandle, code: int, text: str, **fields: object) -> ExecutePath.Result:
        res = ExecutePath.Result()
        res.error_code, res.error_string = code, text
        for k, v in fields.items():
            setattr(res, k, v)
        with self._lock:
            self._run = None
            self._busy = False
        if code == R.SUCCESSFUL:
            handle.succeed()
        elif code == R.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        if code in (R.SUCCESSFUL, R.CANCELED):
            self.get_logger().info(f"goal finished: code {code}: {text}")
        else:
            self.get_logger().error(f"goal finished: code {code}: {text}")
        return res

    # ---------------------------------------------------------------- goal parsing
    def _limits(self, goal: ExecutePath.Goal) -> MotionLimits:
        vals = {}
        for name in LIMIT_FIELDS:
            v = float(getattr(goal, f"max_{name}"))
            if not math.isfinite(v) or v < 0:
                raise PlanningError(f"max_{name} must be finite and >= 0 (0 = default), got {v!r}")
            vals[name] = v if v > 0 else float(self.get_parameter(name).value)
        vals["leg_jerk"] = float(self.get_parameter("leg_jerk").value)
        scale = float(goal.velocity_scaling)
        if not math.isfinite(scale) or scale < 0 or scale > 1:
            raise PlanningError(f"velocity_scaling must be in (0, 1] (0 = 1), got {scale!r}")
        return MotionLimits(**vals).scaled(scale) if 0 < scale < 1 else MotionLimits(**vals)

    def _waypoints(self, goal: ExecutePath.Goal, start_p: np.ndarray, start_r: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        n = len(goal.waypoints)
        if n == 0:
            raise PlanningError("waypoints: empty; give at least one TCP pose")
        pos = np.zeros((n, 3))
        rot = np.zeros((n, 3, 3))
        tt = list(goal.tt_angles)
        if tt and len(tt) != 3 * n:
            raise PlanningError(f"tt_angles: need 3 values (phi, theta, sigma; rad) per waypoint, got {len(tt)} for {n}")
        for k, w in enumerate(goal.waypoints):
            if tt:
                p = np.array([w.position.x, w.position.y, w.position.z])
                a = np.asarray(tt[3 * k : 3 * k + 3], dtype=np.float64)
                if not (np.all(np.isfinite(p)) and np.all(np.isfinite(a))):
                    raise PlanningError(f"waypoints[{k}]: position and tt_angles must be finite, got {p.tolist()}, "
                                        f"{a.tolist()}")
                r = tt_to_matrix(a[0], a[1], a[2]).reshape(3, 3)
            else:
                try:
                    p, r = pose_to_arrays(w, f"waypoints[{k}]")
                except RequestError as exc:
                    raise PlanningError(str(exc)) from None
            pos[k], rot[k] = p, r
        frame = (goal.frame or "base").strip().lower()
        if frame == "base":
            return pos, rot
        if frame == "work":
            return self._work.apply(pos, rot)
        if frame == "tool":
            return Frame(start_p, start_r).apply(pos, rot)
        raise ValueError(f"frame '{goal.frame}' unknown: use 'base', 'work' or 'tool'")

    # ---------------------------------------------------------------- execution
    def _execute(self, handle: ServerGoalHandle) -> ExecutePath.Result:
        goal: ExecutePath.Goal = handle.request
        try:
            return self._execute_goal(handle, goal)
        except Exception as exc:  # never leave the action server wedged
            self.get_logger().error(f"goal failed unexpectedly: {exc!r}")
            return self._finish(handle, R.INVALID_GOAL, f"internal error: {exc!r}")

    def _start_pose(self) -> tuple[np.ndarray, np.ndarray] | str:
        with self._lock:
            legs, age = self._legs, self._now() - self._legs_time
        if legs is None or age > float(self.get_parameter("joint_state_timeout").value):
            return "no recent /hexapod/joint_states: is joint_driver_sim (or the real driver) running?"
        fk = self._model.kin.forward(legs, self._seed[0], self._seed[1])
        if not fk.success[0]:
            return f"cannot solve the start pose from the measured legs: {fk.message(0)}"
        self._seed = (fk.position[0], fk.rotation[0])
        return fk.position[0], fk.rotation[0]

    def _execute_goal(self, handle: ServerGoalHandle, goal: ExecutePath.Goal) -> ExecutePath.Result:
        g = self.get_parameter
        end = time.monotonic() + 5.0  # just started: give discovery a moment before refusing
        while (self._driver_state is None or self._legs is None) and time.monotonic() < end:
            time.sleep(0.02)
        drv = self._driver_state
        if drv is None or drv.state != DriverState.ENABLED:
            why = "no /hexapod/driver/state" if drv is None else f"driver is {drv.state_name}" + (
                f" ({drv.fault})" if drv.fault else "")
            return self._finish(handle, R.DRIVER_FAULT, f"driver not ready: {why}; enable it first")
        start = self._start_pose()
        if isinstance(start, str):
            return self._finish(handle, R.DRIVER_FAULT, start)
        plat_p, plat_r = start
        tcp_p, tcp_r = platform_to_tcp(plat_p[None], plat_r[None], self._tool)
        try:
            limits = self._limits(goal)
            if goal.path_type not in tuple(int(v) for v in PathType):
                raise PlanningError(f"path_type {goal.path_type} unknown (0 point-to-point, 1 linear, 2 circular, 3 spline)")
            try:
                way_p, way_r = self._waypoints(goal, tcp_p[0], tcp_r[0])
            except ValueError as exc:
                if isinstance(exc, PlanningError):
                    raise
                return self._finish(handle, R.INVALID_FRAME, str(exc))
            blend = float(goal.blend_radius) if goal.blend_radius != 0 else float(g("blend_radius").value)
            t_plan = time.perf_counter()
            path = self._planner.plan(PathType(goal.path_type), tcp_p[0], tcp_r[0], way_p, way_r, limits, blend)
            t_plan = time.perf_counter() - t_plan
        except PlanningError as exc:
            return self._finish(handle, R.INVALID_GOAL, str(exc))
        self.get_logger().info(f"planned {PathType(goal.path_type).name}: {path.duration:.3f} s, "
                               f"{path.times.size} setpoints in {t_plan * 1e3:.1f} ms")
        # the guard checks the whole path before any motion
        verdict = self._guard_check(path)
        if verdict is not None:
            code, text, frac, bits = verdict
            return self._finish(handle, code, text, fraction_executable=frac, violations=bits,
                                planned_duration=path.duration)
        return self._stream(handle, goal, path)

    def _guard_check(self, path: TimedPath) -> tuple[int, str, float, int] | None:
        if not self._guard_client.wait_for_service(timeout_sec=float(self.get_parameter("guard_timeout").value)):
            if bool(self.get_parameter("require_guard").value):
                return R.UNREACHABLE, "workspace_guard is not available (/hexapod/guard/check_trajectory)", 0.0, 0
            self.get_logger().warn("workspace_guard not available: path not pre-validated (require_guard false)")
            return None
        n = path.times.size
        idx = np.unique(np.concatenate([np.linspace(0, n - 1, min(n, GUARD_SAMPLES_MAX)).round().astype(int), [n - 1]]))
        req = CheckTrajectory.Request()
        req.times = path.times[idx].tolist()
        req.poses = [arrays_to_pose(path.platform_position[k], path.platform_rotation[k], Pose()) for k in idx]
        fut = self._guard_client.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(float(self.get_parameter("guard_timeout").value)):
            return R.UNREACHABLE, "workspace_guard did not answer the path check in time", 0.0, 0
        resp = fut.result()
        if resp is None:
            return R.UNREACHABLE, "workspace_guard check failed", 0.0, 0
        if not resp.ok:
            return (R.UNREACHABLE, f"refused by workspace_guard before any motion: {resp.message}; "
                    f"{100 * resp.fraction_executable:.1f} % of the path is executable",
                    float(resp.fraction_executable), int(resp.violations))
        return None

    def _stream(self, handle: ServerGoalHandle, goal: ExecutePath.Goal, path: TimedPath) -> ExecutePath.Result:
        g = self.get_parameter
        path_tol = float(goal.path_tolerance) if goal.path_tolerance > 0 else float(g("path_tolerance").value)
        goal_tol = float(goal.goal_tolerance) if goal.goal_tolerance > 0 else float(g("goal_tolerance").value)
        time_tol = float(goal.goal_time_tolerance) if goal.goal_time_tolerance > 0 else float(g("goal_time_tolerance").value)
        dt = self._dt
        lead = min(max(float(g("stream_lead").value), 0.0), 0.5)
        # the first sample is stamped `lead` ahead too: the driver's buffer starts full, and no
        # setpoint of the stream arrives after its own time
        t0 = self._now() + lead + 0.005
        run = _Run(path, t0, handle=handle, current=path)
        with self._lock:
            self._run = run
        msg = PoseStamped()
        msg.header.frame_id = "hexapod_base"
        k_last = -1
        current = path  # the path being streamed (replaced by a stop path)
        base_t = t0
        outcome: tuple[int, str] | None = None
        hold_until = None
        last_stamp = -math.inf
        gaps = _GapMeter()
        pos_list, quat_list = _stream_lists(current)  # per-sample floats, computed once (vectorised)
        while True:
            now = self._now()
            k = int((now + lead - base_t) / dt)  # the sample due `lead` from now
            if k < 0:
                time.sleep(min(base_t - lead - now, dt))
                continue
            # abort / cancel / tolerance: switch to a controlled stop along the path
            if not run.stopping:
                reason = None
                if handle.is_cancel_requested:
                    reason = (R.CANCELED, "canceled: decelerated to rest along the path")
                elif run.max_error > path_tol:
                    reason = (R.PATH_TOLERANCE_VIOLATED, f"leg tracking error {run.max_error * 1e3:.3f} mm beyond the "
                              f"path tolerance {path_tol * 1e3:.3f} mm: stopped along the path")
                gs, ds = self._guard_state, self._driver_state
                if gs is not None and not gs.forwarding:
                    outcome = (R.GUARD_STOPPED, f"workspace_guard stopped the stream: {gs.reason}")
                    break
                if ds is not None and ds.state not in (DriverState.ENABLED,):
                    outcome = (R.DRIVER_FAULT, f"driver left ENABLED during the motion: {ds.state_name} {ds.fault}")
                    break
                if reason is not None and k < current.times.size:
                    # the stop starts at the first sample not yet sent: not at a sent one (the loop
                    # can wake before the next is due), and not past due ones (a late loop), which
                    # would leave a hole in the stream
                    t_here = current.times[min(k_last + 1 if k_last >= 0 else k, current.times.size - 1)]
                    stop = self._planner.stop_from(current, float(t_here))
                    base_t = base_t + t_here
                    # stop path starts at the current sample time; keep stamps monotonic
                    current, run.stopping, run.stop_reason = stop, True, reason
                    pos_list, quat_list = _stream_lists(current)
                    k_last = -1
                    k = max(int((self._now() + lead - base_t) / dt), 0)
            if k >= current.times.size:
                if run.stopping:
                    outcome = run.stop_reason
                    break
                if hold_until is None:
                    hold_until = base_t + current.times[-1] + time_tol
                with self._lock:
                    legs = self._legs
                final_err = float(np.max(np.abs(current.leg_lengths[-1] - legs))) if legs is not None else math.inf
                t_end = base_t + current.times[-1]  # the last sample was sent `lead` ahead of its time
                if now >= t_end and self._legs_stamp >= t_end and final_err <= goal_tol:
                    outcome = (R.SUCCESSFUL, f"reached the goal within {goal_tol * 1e3:.3f} mm "
                                             f"(largest leg error {final_err * 1e3:.4f} mm)")
                    break
                if now > hold_until:
                    outcome = (R.GOAL_TOLERANCE_VIOLATED, f"largest leg error {final_err * 1e3:.4f} mm after "
                               f"{time_tol:.2f} s beyond the planned end (tolerance {goal_tol * 1e3:.3f} mm)")
                    break
                k = current.times.size - 1
                due = [(k, max(now + lead, last_stamp + dt))]  # hold the final pose: fresh stamps, same pose
            else:
                # every sample due since the last publish (a late loop sends the missed ones at once:
                # the driver buffers them, the stream has no holes)
                due = [(kk, base_t + float(current.times[kk])) for kk in range(max(k_last + 1, 0), k + 1)]
            for kk, stamp in due:
                msg.header.stamp.sec = int(stamp)
                msg.header.stamp.nanosec = int((stamp - int(stamp)) * 1e9)
                px, py, pz = pos_list[kk]
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = px, py, pz
                qx, qy, qz, qw = quat_list[kk]
                msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = qx, qy, qz, qw
                self._pub.publish(msg)
                gaps.tick()
                last_stamp = stamp
            if due:
                k_last = k
                run.current, run.k, run.offset = current, k, base_t - t0
            # next sample's send time; while holding the final pose, one setpoint per period
            next_t = last_stamp + dt - lead if hold_until is not None else base_t + (k + 1) * dt - lead
            delay = next_t - self._now()
            if delay > 0:
                time.sleep(delay)
        assert outcome is not None
        code, text = outcome
        self.get_logger().info(f"stream: {gaps.count} setpoints, largest gap between two {gaps.largest * 1e3:.1f} ms")
        end = self._final_pose()
        return self._finish(handle, code, text,
                            fraction_executable=1.0, planned_duration=path.duration,
                            executed_duration=self._now() - t0, max_tracking_error=run.max_error,
                            final_leg_error=float(np.max(np.abs(current.leg_lengths[-1] - self._legs)))
                            if self._legs is not None else math.nan, final_pose=end)

    def _final_pose(self) -> Pose:
        pose = Pose()
        start = self._start_pose()
        if not isinstance(start, str):
            tp, tr = platform_to_tcp(start[0][None], start[1][None], self._tool)
            arrays_to_pose(tp[0], tr[0], pose)
        return pose

    def _feedback(self) -> None:
        """Timer at feedback_rate: progress, desired and actual pose, tracking error of the running goal."""
        run = self._run
        if run is None or run.handle is None or run.current is None:
            return
        path, k, handle = run.current, min(run.k, run.current.times.size - 1), run.handle
        fb = ExecutePath.Feedback()
        fb.progress = float(path.progress[k])
        fb.time_from_start = float(run.offset + path.times[k])
        fb.planned_duration = float(run.path.duration)
        arrays_to_pose(path.tcp_position[k], path.tcp_rotation[k], fb.desired_pose)
        with self._lock:
            legs = self._legs
            err = run.last_error
        if legs is not None:
            fk = self._model.kin.forward(legs, path.platform_position[k], path.platform_rotation[k])
            if fk.success[0]:
                tp, tr = platform_to_tcp(fk.position, fk.rotation, self._tool)
                arrays_to_pose(tp[0], tr[0], fb.actual_pose)
        if err is not None:
            fb.leg_tracking_error = err.tolist()
        fb.max_tracking_error = run.max_error
        handle.publish_feedback(fb)


def _spin_quietly(executor: SingleThreadedExecutor) -> None:
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def main(args: list[str] | None = None) -> int:
    import sys

    import rclpy
    import rclpy.utilities
    from rclpy.executors import ExternalShutdownException

    from hexapod_ros.nodes import startup_done

    startup_done()
    rclpy.init(args=args)
    try:
        node = TrajectoryPlanner()
    except (GeometryError, ValueError) as exc:
        print(f"trajectory_planner: {exc}", file=sys.stderr)
        rclpy.shutdown()
        return 2
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    monitor = SingleThreadedExecutor()
    monitor.add_node(node.monitor)
    thread = threading.Thread(target=_spin_quietly, args=(monitor,), name="monitor", daemon=True)
    thread.start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        exit_after_grace("trajectory_planner")
        # order matters: stop both executors and wait for the monitor thread before destroying the
        # nodes they spin (destroying a node under a spinning executor can crash the process)
        if rclpy.utilities.ok():
            rclpy.shutdown()
        monitor.shutdown(timeout_sec=2.0)
        thread.join(timeout=3.0)
        executor.shutdown(timeout_sec=2.0)
        node.monitor.destroy_node()
        node.destroy_node()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

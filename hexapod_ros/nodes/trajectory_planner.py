"""trajectory_planner: Cartesian paths with jerk-limited timing, validated by the guard, streamed.

Action  /hexapod/planner/execute_path   hexapod_interfaces/action/ExecutePath
Service /hexapod/planner/set_frames     hexapod_interfaces/srv/SetFrames (refused while moving)
Service /hexapod/planner/load_geometry  hexapod_interfaces/srv/LoadGeometry (a calibrated one too; refused while moving)
Topics:
  out /hexapod/planner/trajectory hexapod_interfaces/msg/PoseTrajectorySegment: the timed path (platform
                                  poses and twists sampled at `sample_rate`) in segments of
                                  `segment_duration`, each sent when it is `queue_ahead` from its time
  in  /hexapod/driver/state       the driver must be ENABLED; its measured legs (start and final pose),
                                  the executing trajectory's time, tracking error and end
  in  /hexapod/guard/safety_state the guard's latched state (a refused segment aborts the goal)

A goal is planned (core.motion.trajectory), then checked whole by /hexapod/guard/check_trajectory before
any motion: refused with the guard's reason and the executable fraction. The validated, timed path is
then handed over ahead of the clock in segments through the guard (which checks every sample again
and converts to leg space) to the driver, which queues them and interpolates on its own clock: a
stalled planner or guard costs nothing while the queue lasts. One goal at a time (a second goal is
rejected); cancel and a tracking error beyond the path tolerance send a stop segment that replaces
the queue `stop_lead` ahead: the path's clock slows jerk-limited to rest, on the validated path.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Pose, Twist
from hexapod_interfaces.action import ExecutePath
from hexapod_interfaces.msg import DriverState, PoseTrajectorySegment, SafetyState
from hexapod_interfaces.srv import CheckTrajectory, LoadGeometry, SetFrames
from rcl_interfaces.msg import SetParametersResult
from rclpy.action.server import ActionServer, CancelResponse, GoalResponse, ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hexapod_ros import names
from hexapod_ros.core.errors import ConfigurationError, HexapodError, PlanningError, RequestError
from hexapod_ros.core.model.cell_model import CellModel
from hexapod_ros.core.model.orientation import matrix_to_quaternion, tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid, platform_to_tcp, tcp_to_platform
from hexapod_ros.core.motion.supervision import ExecutionSupervisor, Outcome, Tolerances, judge_reached
from hexapod_ros.core.motion.trajectory import (
    MotionLimits,
    PathPlanner,
    PathType,
    TimedPath,
    is_zero_length,
    path_points,
    path_twists,
)
from hexapod_ros.nodes.common import (
    Lane,
    await_future,
    follow_cell_temperature,
    load_model,
    run_node,
    service_qos,
    set_geometry_parameter,
    sleep_on_node_clock,
    wait_until_matched,
)
from hexapod_ros.nodes.conversions import arrays_to_pose, driver_report, guard_report, pose_to_arrays, set_stamp
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id
from hexapod_ros.nodes.tables import LIMIT_FIELDS, PLANNER_TABLE

R = ExecutePath.Result
GUARD_SAMPLES_MAX = 5000


def frame_from_param(values: list[float], name: str) -> Rigid:
    """[x, y, z, phi, theta, sigma] (m, rad; T&T angles) -> Rigid; ConfigurationError naming the parameter."""
    v = [float(x) for x in values]
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        raise ConfigurationError(f"{name} must be 6 finite values [x, y, z (m), phi, theta, sigma (rad)], got {v}")
    return Rigid(tt_to_matrix(v[3], v[4], v[5]).reshape(3, 3), np.array(v[:3]))


@dataclass
class _Run:
    """The executing goal's trajectory."""

    path: TimedPath
    t0: float  # node-clock time of sample 0 (s)
    trajectory_id: int
    handle: ServerGoalHandle | None = None
    current: TimedPath | None = None  # the path whose samples the driver executes last (the stop path after a stop)
    offset: float = 0.0  # time of current's sample 0 from the goal's start, s
    supervisor: ExecutionSupervisor | None = None


class TrajectoryPlanner(Node):
    """Thin ROS shell over hexapod_ros.core.motion.trajectory."""

    def __init__(self) -> None:
        super().__init__("trajectory_planner")
        unknown = declare_table(self, PLANNER_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of trajectory_planner (ignored): {', '.join(unknown)}")
        self._base_frame = read_base_frame_id(self)

        g = self.get_parameter
        # The inputs go to a second node on an events executor of its own: rclpy's multi-threaded executor (which
        # the blocking action callback needs) costs milliseconds of CPU per message; the latched 1 Hz cell
        # temperature on it alone cost 5 % of a core at rest (issue 36 §4: 0.5 % with it on the lane)
        self.monitor = Lane("trajectory_planner_monitor")
        self._cell_temperature = follow_cell_temperature(self.monitor.node)  # a compensated model scales by it
        self._model: CellModel = load_model(str(g("geometry_file").value), self._cell_temperature)
        self._work = frame_from_param(list(g("work_frame").value), "work_frame")
        self._tool = frame_from_param(list(g("tool_frame").value), "tool_frame")
        rate = float(g("sample_rate").value)  # the table bounds it, and the timings, at start-up
        self._dt = 1.0 / rate
        self._planner = PathPlanner(self._model.kin, self._dt, self._tool)
        self._lock = threading.Lock()
        self._run: _Run | None = None
        self._busy = False
        self._goal_stops = 0  # the guard's STOP count when the goal in force was accepted
        self._driver_state: DriverState | None = None
        self._driver_state_time = -math.inf
        self._trajectory_counter = 0
        self._guard_state: SafetyState | None = None
        self._seed = (self._model.kin.home_position, self._model.kin.home_rotation)

        cb = ReentrantCallbackGroup()
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self.create_publisher(PoseTrajectorySegment, names.POSE_TRAJECTORY,
                                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.monitor.node.create_subscription(DriverState, names.DRIVER_STATE, self._on_driver_state, latched)
        self.monitor.node.create_subscription(SafetyState, names.SAFETY_STATE, self._on_guard_state, latched)
        self.monitor.start()
        self._guard_client = self.create_client(CheckTrajectory, names.CHECK_TRAJECTORY, callback_group=cb,
                                                qos_profile=service_qos())
        self.create_service(SetFrames, names.SET_FRAMES, self._set_frames, callback_group=cb, qos_profile=service_qos())
        self.create_service(LoadGeometry, names.PLANNER_LOAD_GEOMETRY, self._load_geometry, callback_group=cb,
                            qos_profile=service_qos())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # feedback is published by the executing goal's own loop at feedback_rate: no timer wakes the
        # node while idle (and cancelling a timer under rclpy's multi-threaded executor can kill its spin:
        # "failed to call timer: timer is canceled", seen here)
        self._action = ActionServer(self, ExecutePath, names.EXECUTE_PATH, execute_callback=self._execute,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel, callback_group=cb,
                                    goal_service_qos_profile=service_qos(), result_service_qos_profile=service_qos(),
                                    cancel_service_qos_profile=service_qos())
        self.get_logger().info(f"planning on '{self._model.kin.geometry.name}', trajectories sampled at {rate:.0f} Hz")

    # ---------------------------------------------------------------- inputs
    def destroy_node(self) -> None:
        self.monitor.close()
        super().destroy_node()

    def _now(self) -> float:
        return float(self.get_clock().now().nanoseconds * 1e-9)

    def _on_driver_state(self, msg: DriverState) -> None:
        self._driver_state, self._driver_state_time = msg, self._now()

    def _on_guard_state(self, msg: SafetyState) -> None:
        self._guard_state = msg

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        why = check_changes(PLANNER_TABLE, changes)
        if why:
            return SetParametersResult(successful=False, reason=why)
        if self._busy and any(k in changes for k in ("work_frame", "tool_frame", "geometry_file", "sample_rate")):
            return SetParametersResult(successful=False, reason="a goal is executing: frames and geometry cannot change "
                                                                 "while moving")
        try:
            work = frame_from_param(list(changes["work_frame"]), "work_frame") if "work_frame" in changes else self._work
            tool = frame_from_param(list(changes["tool_frame"]), "tool_frame") if "tool_frame" in changes else self._tool
            model = load_model(str(changes["geometry_file"]), self._cell_temperature) if "geometry_file" in changes \
                else self._model
            if "sample_rate" in changes:
                raise ConfigurationError("sample_rate is fixed at start-up")
            for name in (*LIMIT_FIELDS, "leg_jerk"):
                if name in changes:
                    MotionLimits(**{name: float(changes[name])})
        except HexapodError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:  # a goal is accepted under the same lock: never a swap under a goal being accepted
            if self._busy and any(k in changes for k in ("work_frame", "tool_frame", "geometry_file")):
                return SetParametersResult(successful=False, reason="a goal is executing: frames and geometry cannot "
                                                                     "change while moving")
            self._work, self._tool, self._model = work, tool, model
            self._planner = PathPlanner(model.kin, self._dt, tool)
        return SetParametersResult(successful=True)

    def _load_geometry(self, req: LoadGeometry.Request, resp: LoadGeometry.Response) -> LoadGeometry.Response:
        """Through geometry_file (one way in: refused while a goal executes); the parameter then names it."""
        ok, why = set_geometry_parameter(self, req.path)
        resp.success = ok
        resp.message = (f"planning on '{self._model.kin.geometry.name}'"
                        + (" with its actuator corrections" if self._model.is_calibrated else "")) if ok else why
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
            self._work, self._tool = Rigid(wr, wp), Rigid(tr, tp)
        except HexapodError as exc:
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
            gs = self._guard_state
            self._goal_stops = gs.stops if gs is not None else 0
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
            return self._work.apply_pose(pos, rot)
        if frame == "tool":
            return Rigid(start_r, start_p).apply_pose(pos, rot)
        raise RequestError(f"frame '{goal.frame}' unknown: use 'base', 'work' or 'tool'")

    # ---------------------------------------------------------------- execution
    def _execute(self, handle: ServerGoalHandle) -> ExecutePath.Result:
        goal: ExecutePath.Goal = handle.request
        try:
            return self._execute_goal(handle, goal)
        except Exception as exc:  # a bug: never leave the action server wedged, and show where it is
            import traceback

            self.get_logger().error(f"goal failed unexpectedly (a bug): {exc!r}\n{traceback.format_exc()}")
            return self._finish(handle, R.INVALID_GOAL, f"internal error: {exc!r}")

    def _measured_legs(self) -> np.ndarray | None:
        """Real leg lengths (6,) from the driver's latest state (encoders, through the model's corrections)."""
        ds, age = self._driver_state, self._now() - self._driver_state_time
        if ds is None or age > float(self.get_parameter("driver_state_timeout").value):
            return None
        return self._model.real(np.asarray(ds.position, dtype=np.float64))

    def _start_pose(self) -> tuple[np.ndarray, np.ndarray] | str:
        legs = self._measured_legs()
        if legs is None:
            return "no recent /hexapod/driver/state: is joint_driver_sim (or the real driver) running?"
        fk = self._model.kin.forward(legs, self._seed[0], self._seed[1])
        if not fk.success[0]:
            return f"cannot solve the start pose from the measured legs: {fk.message(0)}"
        self._seed = (fk.position[0], fk.rotation[0])
        return fk.position[0], fk.rotation[0]

    def _execute_goal(self, handle: ServerGoalHandle, goal: ExecutePath.Goal) -> ExecutePath.Result:
        g = self.get_parameter
        # just started, or the last driver state taken before this node's clock ran (time 0 under
        # use_sim_time until the first /clock): give discovery and the next state a moment before refusing
        end = time.monotonic() + 5.0
        while self._measured_legs() is None and time.monotonic() < end:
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
            except RequestError as exc:
                return self._finish(handle, R.INVALID_FRAME, str(exc))
            if is_zero_length(path_points(tcp_p[0], tcp_r[0], way_p, way_r)):
                return self._reached(handle, goal, way_p[-1], way_r[-1])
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
        gs = self._guard_state
        if gs is not None and gs.stops != self._goal_stops:
            return self._finish(handle, R.GUARD_STOPPED, f"STOP before the motion started: {gs.stop_reason}",
                                planned_duration=path.duration)
        # a segment published before the guard's subscription has matched reaches nobody (volatile)
        end = time.monotonic() + float(g("guard_connect_timeout").value)
        while self._pub.get_subscription_count() == 0:
            if time.monotonic() >= end:
                return self._finish(handle, R.UNREACHABLE, f"no workspace_guard has subscribed to {self._pub.topic_name} "
                                    "within guard_connect_timeout: nothing was sent",
                                    planned_duration=path.duration)
            time.sleep(0.01)
        return self._stream(handle, goal, path)

    def _reached(self, handle: ServerGoalHandle, goal: ExecutePath.Goal, tcp_p: np.ndarray,
                 tcp_r: np.ndarray) -> ExecutePath.Result:
        """A goal where the platform already stands: judged at once against the goal tolerance, nothing sent."""
        asked = float(goal.goal_tolerance)
        tolerance = asked if asked > 0 else float(self.get_parameter("goal_tolerance").value)
        legs = self._measured_legs()
        plat_p, plat_r = tcp_to_platform(tcp_p[None], tcp_r[None], self._tool)
        goal_legs = self._model.kin.leg_lengths(plat_p, plat_r)[0]
        verdict = judge_reached(np.full(6, np.nan) if legs is None else legs, goal_legs, tolerance)
        code = R.SUCCESSFUL if verdict.outcome == Outcome.SUCCESSFUL else R.GOAL_TOLERANCE_VIOLATED
        return self._finish(handle, code, verdict.text, planned_duration=0.0, executed_duration=0.0,
                            fraction_executable=1.0, final_leg_error=verdict.error if math.isfinite(verdict.error) else 0.0)

    def _guard_check(self, path: TimedPath) -> tuple[int, str, float, int] | None:
        if not wait_until_matched(self, self._guard_client, float(self.get_parameter("guard_timeout").value)):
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
        if not await_future(fut, float(self.get_parameter("guard_timeout").value)):
            return R.UNREACHABLE, "workspace_guard did not answer the path check in time", 0.0, 0
        resp = fut.result()
        if resp is None:
            return R.UNREACHABLE, "workspace_guard check failed", 0.0, 0
        if not resp.ok:
            return (R.UNREACHABLE, f"refused by workspace_guard before any motion: {resp.message}; "
                    f"{100 * resp.fraction_executable:.1f} % of the path is executable",
                    float(resp.fraction_executable), int(resp.violations))
        return None

    def _segment(self, path: TimedPath, twists: np.ndarray, lo: int, hi: int, t0: float, run: _Run, seq: int,
                 replace: bool, last: bool) -> PoseTrajectorySegment:
        """Samples lo..hi-1 of `path` (its times from t0 on the node clock) as one segment."""
        msg = PoseTrajectorySegment(trajectory_id=run.trajectory_id, sequence=seq, last=last,
                                    mode=PoseTrajectorySegment.REPLACE if replace else PoseTrajectorySegment.APPEND)
        start = t0 + float(path.times[lo])
        set_stamp(msg.header.stamp, start)
        msg.header.frame_id = self._base_frame
        msg.time_from_start = (path.times[lo:hi] - path.times[lo]).tolist()
        pos = path.platform_position[lo:hi].tolist()
        quat = matrix_to_quaternion(path.platform_rotation[lo:hi]).tolist()
        tw = twists[lo:hi].tolist()
        poses, twl = [], []
        for (px, py, pz), (qx, qy, qz, qw), (vx, vy, vz, wx, wy, wz) in zip(pos, quat, tw, strict=True):
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = px, py, pz
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = qx, qy, qz, qw
            t = Twist()
            t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = vx, vy, vz, wx, wy, wz
            poses.append(pose)
            twl.append(t)
        msg.poses, msg.twists = poses, twl
        return msg

    def _chunks(self, n: int) -> list[tuple[int, int]]:
        m = max(1, round(float(self.get_parameter("segment_duration").value) / self._dt))
        if n <= 1.5 * m:  # a short move goes as one segment
            return [(0, n)]
        out = [(k, min(k + m, n)) for k in range(0, n, m)]
        if out[-1][1] - out[-1][0] < m // 2 and len(out) > 1:  # no runt at the end
            out[-2] = (out[-2][0], n)
            out.pop()
        return out

    def _stream(self, handle: ServerGoalHandle, goal: ExecutePath.Goal, path: TimedPath) -> ExecutePath.Result:
        """Hand the validated path over ahead of the clock and carry out what the supervisor
        (core.motion.supervision) judges of the driver's and the guard's reports: stop along the path,
        or end."""
        g = self.get_parameter

        def tolerance(asked: float, name: str) -> float:
            return float(asked) if asked > 0 else float(g(name).value)

        tol = Tolerances(tolerance(goal.path_tolerance, "path_tolerance"), tolerance(goal.goal_tolerance, "goal_tolerance"),
                         tolerance(goal.goal_time_tolerance, "goal_time_tolerance"))
        ahead = float(g("queue_ahead").value)
        self._trajectory_counter += 1
        # unique over planner restarts: milliseconds since the epoch, times 256, plus a counter
        traj_id = (int(time.time() * 1e3) << 8) | (self._trajectory_counter & 0xFF)
        t0 = self._now() + float(g("start_delay").value)
        chunks = self._chunks(path.times.size)
        sup = ExecutionSupervisor(path.times, chunks, t0, traj_id, self._model.command(path.leg_lengths[-1]), tol,
                                  float(g("stop_lead").value), self._dt, self._goal_stops)
        run = _Run(path, t0, traj_id, handle=handle, current=path, supervisor=sup)
        twists = path_twists(path)
        with self._lock:
            self._run = run
        fb_period = 1.0 / max(float(g("feedback_rate").value), 0.1)
        next_fb = self._now()
        seq = 0
        while True:
            now = self._now()
            for j in sup.due(now, ahead):  # the driver's queue filled `queue_ahead` ahead of the clock
                lo, hi = chunks[j]
                self._pub.publish(self._segment(path, twists, lo, hi, t0, run, seq, False, j == len(chunks) - 1))
                seq += 1
            verdict = sup.observe(now, driver_report(self._driver_state), guard_report(self._guard_state),
                                  handle.is_cancel_requested)
            if verdict.stop_sample is not None:
                seq, stop_end = self._stop_along_path(run, twists, verdict.stop_sample, seq)
                sup.stopping_until(stop_end)
            if verdict.outcome is not None:
                break
            if now >= next_fb:
                self._feedback()
                next_fb = now + fb_period
            sleep_on_node_clock(self, 0.02)  # the node's clock: simulated time under use_sim_time
        outcome, text = verdict.outcome
        self.get_logger().info(f"trajectory {traj_id}: {seq} segments sent")
        legs = self._measured_legs()
        end = self._final_pose()
        return self._finish(handle, getattr(R, outcome.name), text,
                            fraction_executable=1.0, planned_duration=path.duration,
                            executed_duration=self._now() - t0, max_tracking_error=sup.max_error,
                            final_leg_error=float(np.max(np.abs(self._model.command(path.leg_lengths[-1])
                                                                - self._model.command(legs))))
                            if legs is not None else math.nan, final_pose=end)

    def _stop_along_path(self, run: _Run, twists: np.ndarray, k: int, seq: int) -> tuple[int, float]:
        """Replace the driver's queue, from sample k on, with a jerk-limited stop along the validated path.
        Returns the next segment sequence number and the node-clock time the stop ends."""
        path, t0 = run.path, run.t0
        stop = self._planner.stop_from(path, float(path.times[k]))
        stop_tw = path_twists(stop)
        stop_tw[0] = twists[k]  # the stop starts at the path's own velocity there
        parts = list(self._chunks(stop.times.size))
        for j, (lo, hi) in enumerate(parts):
            self._pub.publish(self._segment(stop, stop_tw, lo, hi, t0 + float(path.times[k]), run, seq,
                                            j == 0, j == len(parts) - 1))
            seq += 1
        run.current, run.offset = stop, float(path.times[k])
        return seq, float(t0 + path.times[k] + stop.duration)

    def _final_pose(self) -> Pose:
        pose = Pose()
        start = self._start_pose()
        if not isinstance(start, str):
            tp, tr = platform_to_tcp(start[0][None], start[1][None], self._tool)
            arrays_to_pose(tp[0], tr[0], pose)
        return pose

    def _feedback(self) -> None:
        """At feedback_rate while a goal executes: progress, desired and actual pose, tracking error."""
        run, ds = self._run, self._driver_state
        if run is None or run.handle is None or run.current is None:
            return
        path = run.current
        t_along = float(ds.trajectory_time) if ds is not None and ds.trajectory_id == run.trajectory_id else 0.0
        k = min(max(round((t_along - run.offset) / self._dt), 0), path.times.size - 1)
        fb = ExecutePath.Feedback()
        fb.progress = float(path.progress[k])
        fb.time_from_start = float(run.offset + path.times[k])
        fb.planned_duration = float(run.path.duration)
        arrays_to_pose(path.tcp_position[k], path.tcp_rotation[k], fb.desired_pose)
        legs = self._measured_legs()
        if legs is not None:
            fk = self._model.kin.forward(legs, path.platform_position[k], path.platform_rotation[k])
            if fk.success[0]:
                tp, tr = platform_to_tcp(fk.position, fk.rotation, self._tool)
                arrays_to_pose(tp[0], tr[0], fb.actual_pose)
        if ds is not None:
            fb.leg_tracking_error = list(ds.tracking_error)
        fb.max_tracking_error = run.supervisor.max_error if run.supervisor is not None else 0.0
        run.handle.publish_feedback(fb)


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(PLANNER_TABLE, args)
    # goals block their callback for a whole motion: a multi-threaded executor, and the monitor (joint
    # states, driver state) on its own so that it never waits behind them
    return run_node(TrajectoryPlanner, "trajectory_planner", args,
                    executor=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    raise SystemExit(main())

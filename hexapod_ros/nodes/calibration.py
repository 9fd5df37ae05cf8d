"""calibration: the paper's procedure (§3) as one service per step, every step recorded.

Services (std_srvs/Trigger; the answer's message is the step's summary, progress goes to
/hexapod/calibration/events as hexapod_interfaces/msg/CalibrationEvent):
  /hexapod/calibration/register_station  the tracker station from the three base nests
  /hexapod/calibration/base_joints       poses sweeping every leg's lower body (core.calibration.campaign),
                                         leg balls and platform reflectors measured at each (the
                                         reflectors give the indirect method its translated poses)
  /hexapod/calibration/platform_joints   platform rotations sweeping the upper rods; rod balls and
                                         platform reflectors measured at each
  /hexapod/calibration/actuators         all legs at 8, 50, 92 % of stroke; balls and reflectors
  /hexapod/calibration/accuracy_check    validation poses measured with the platform reflectors
  /hexapod/calibration/pose_test         the ISO 9283 pose test (core.performance.pose_test): P1..P5 of the
                                         largest test cube, `pose_test_cycles` cycles P1 P5 P4 P3 P2 (every
                                         second one the other way round with `pose_test_alternate`, not the
                                         standard's); then P1, P2, P4 approached from +x, +y, +z
                                         `pose_test_direction_cycles` times each (vAP); each approach followed
                                         by the tracker's continuous mode until `pose_test_stabilisation_window`
                                         after it (stabilisation, overshoot), each pose measured at rest with
                                         the platform reflectors; analysed offline by `hexapod performance`
  /hexapod/calibration/path_test         the ISO 9283 path test (core.performance.path_test): `path_test_paths`
                                         (linear, circle, corner) in the test cube's diagonal plane at
                                         `path_test_speeds` x `path_test_rated_speed`, `path_test_cycles`
                                         each, measured on the move by the tracker's continuous mode
                                         (/tracker/continuous); events path_started, path_waypoint, path_done
Each step drives the cell through /hexapod/planner/execute_path (so the guard checks everything),
waits `settle_time`, measures through /tracker/measure, and is re-runnable. A lost beam (after
`retries`), an unreachable pose or a tracker that does not answer ends the step with an error
event and a failed answer; the measurements already taken stay published (and recorded).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import Point, Pose
from hexapod_interfaces.action import ExecutePath
from hexapod_interfaces.msg import CalibrationEvent, SafetyState
from hexapod_interfaces.srv import Measure, RegisterStation
from rcl_interfaces.srv import GetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import SetBool, Trigger

from hexapod_ros import json_out, names
from hexapod_ros.core.calibration import campaign, design
from hexapod_ros.core.calibration.data import ALL_STEPS, REGISTER_STATION
from hexapod_ros.core.errors import HexapodError, StepFailed
from hexapod_ros.core.metrology.targets import load_layout, target_positions
from hexapod_ros.core.motion.guard import GUARD_LIMIT_PARAMETERS, Guard, guard_limits_from
from hexapod_ros.nodes.common import (
    Lane,
    follow_cell_temperature,
    load_model,
    make_action_client,
    run_node,
    service_qos,
    sleep_on_node_clock,
    wait_future,
    wait_until_matched,
)
from hexapod_ros.nodes.conversions import arrays_to_pose
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id
from hexapod_ros.nodes.tables import CALIBRATION_TABLE

#: s a step's first move waits for the workspace guard's state when the step started before it came
GUARD_STATE_WAIT = 5.0


def _checked(table: Any, changes: dict[str, Any]) -> Any:
    """A set-parameters result: each change checked against the table (the steps read them when they run)."""
    from rcl_interfaces.msg import SetParametersResult

    why = check_changes(table, changes)
    return SetParametersResult(successful=not why, reason=why)


class Calibration(Node):
    def __init__(self) -> None:
        super().__init__("calibration")
        unknown = declare_table(self, CALIBRATION_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of calibration (ignored): {', '.join(unknown)}")
        self._base_frame = read_base_frame_id(self)
        self.add_on_set_parameters_callback(
            lambda params: _checked(CALIBRATION_TABLE, {p.name: p.value for p in params}))
        # the latched inputs on a lane of their own (an events executor): on the multi-threaded executor the step
        # services need, a latched 1 Hz topic alone cost 5 % of a core at rest (issue 36 §4)
        self._monitor = Lane("calibration_monitor")
        self._cell_temperature = follow_cell_temperature(self._monitor.node)  # a compensated model scales by it
        self._model = load_model(str(self.get_parameter("geometry_file").value), self._cell_temperature)
        self._layout = load_layout(str(self.get_parameter("target_layout_file").value))
        self._measure_times: list[float] = []  # s per measurement request of the running step (technician's time)
        self._no_continuous = ""  # why the running step measured no stabilisation ('' = it did, or had none)
        self._run_id = str(self.get_parameter("run_id").value) or time.strftime("campaign-%Y%m%d-%H%M%S", time.gmtime())
        self._busy = threading.Lock()
        cb = ReentrantCallbackGroup()
        self._events = self.create_publisher(CalibrationEvent, names.CALIBRATION_EVENTS, 100)
        self._measure = self.create_client(Measure, names.TRACKER_MEASURE, callback_group=cb, qos_profile=service_qos())
        self._register = self.create_client(RegisterStation, names.TRACKER_REGISTER_STATION, callback_group=cb,
                                            qos_profile=service_qos())
        self._continuous = self.create_client(SetBool, names.TRACKER_CONTINUOUS, callback_group=cb, qos_profile=service_qos())
        self._guard_params = self.create_client(GetParameters, f"{self.get_parameter('guard_node').value}/get_parameters",
                                                callback_group=cb, qos_profile=service_qos())
        self._action = make_action_client(self, ExecutePath, names.EXECUTE_PATH, callback_group=cb)
        # STOP ends a step: the guard counts every STOP (its own, the driver's, whoever asked it); a step
        # whose count has moved since it started sends no further move
        self._guard_state: SafetyState | None = None
        self._step_guard: Guard | None = None  # the limits the running step planned with
        # the time model's record: where the platform was left, and the last step's seconds by kind
        self._at = (self._model.kin.home_position, self._model.kin.home_rotation)
        self._last_step_time: tuple[dict[str, Any], Any] | None = None
        # the guard's STOP count when the step started; None: the guard's state had not come yet (a node just
        # started: its latched state comes after discovery), taken at the step's first move instead
        self._step_stops: int | None = 0
        self._guard_seen = threading.Event()
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._monitor.node.create_subscription(SafetyState, names.SAFETY_STATE, self._on_guard_state, latched)
        self._monitor.start()
        for name in ALL_STEPS:
            self.create_service(Trigger, names.calibration_service(name), self._handler(name), callback_group=cb,
                                qos_profile=service_qos())
        self.get_logger().info(f"calibration ready (run {self._run_id})")

    def destroy_node(self) -> None:
        self._monitor.close()
        super().destroy_node()

    # ---------------------------------------------------------------- plumbing
    def _event(self, step: str, event: str, index: int = 0, total: int = 0, pose: tuple[Any, Any] | None = None,
               message: str = "") -> None:
        ev = CalibrationEvent(run_id=self._run_id, step=step, event=event, index=index, total=total, message=message)
        ev.header.stamp = self.get_clock().now().to_msg()
        ev.header.frame_id = self._base_frame
        if pose is not None:
            arrays_to_pose(pose[0], pose[1], ev.commanded_pose)
            # what the drives are commanded: actuator lengths (the model's corrections applied)
            real = self._model.kin.leg_lengths(pose[0][None], pose[1][None])[0]
            ev.commanded_legs = self._model.command(real).tolist()
        self._events.publish(ev)

    def _on_guard_state(self, msg: SafetyState) -> None:
        self._guard_state = msg
        self._guard_seen.set()

    def _stops(self) -> int | None:
        gs = self._guard_state
        return int(gs.stops) if gs is not None else None

    def _check_not_stopped(self) -> None:
        """Before each move: a STOP since the step started ends it. A step that started before the guard's state
        came takes the count of the first state as its start (a count of STOPs before the step, read as one in
        it, ended the first step of a calibration node just started: a false STOP)."""
        if self._step_stops is None:
            if not self._guard_seen.wait(GUARD_STATE_WAIT):
                raise StepFailed(f"no state from the workspace guard (/{names.SAFETY_STATE}) within "
                                 f"{GUARD_STATE_WAIT:g} s: a step moves only with the guard running")
            self._step_stops = self._stops()
        if self._stops() != self._step_stops:
            gs = self._guard_state
            raise StepFailed(f"STOP ({gs.stop_reason if gs is not None else 'stopped'}): the step ends here; start it "
                             "again to go on")

    def _planning_guard(self) -> Guard:
        """The guard the step plans with: the controller's model under the limits the guard node has now (read
        from its parameters through the same guard_limits_from it takes them with). Never a default: a step
        whose guard does not answer fails, saying so."""
        name = self._guard_params.srv_name
        if not wait_until_matched(self, self._guard_params, 10.0):
            raise StepFailed(f"the guard's limits: {name} not available (is workspace_guard running?)")
        resp = self._wait(self._guard_params.call_async(GetParameters.Request(names=list(GUARD_LIMIT_PARAMETERS))),
                          10.0, f"the guard's limits ({name})")
        if len(resp.values) != len(GUARD_LIMIT_PARAMETERS):
            raise StepFailed(f"the guard's limits: {name} answered {len(resp.values)} of "
                             f"{len(GUARD_LIMIT_PARAMETERS)} parameters")
        values = {n: parameter_value_to_python(v) for n, v in zip(GUARD_LIMIT_PARAMETERS, resp.values, strict=True)}
        try:
            self._step_guard = Guard(self._model.kin, guard_limits_from(values))
        except HexapodError as exc:
            raise StepFailed(f"the guard's limits: {exc}") from exc
        return self._step_guard

    @staticmethod
    def _wait(fut: Any, timeout: float, what: str) -> Any:
        return wait_future(fut, timeout, what, StepFailed)

    def _handler(self, step: str) -> Any:
        def handle(req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
            if not self._busy.acquire(blocking=False):
                resp.success, resp.message = False, "another calibration step is running"
                return resp
            try:
                self._step_stops = self._stops()
                self._step_guard = None  # read again by the step that plans (_planning_guard)
                self._event(step, "started")
                self._last_step_time = None
                self._measure_times = []
                self._no_continuous = ""
                summary = getattr(self, f"_step_{step}")(step)
                if self._no_continuous:
                    summary["stabilisation"] = self._no_continuous
                if self._last_step_time is not None:  # the step's tracker time in the campaigns' time model
                    summary["tracker_time_s"] = self._last_step_time[0]["tracker_time_s"]
                if self._measure_times:  # the time the measurements took (with an operator: the technician's)
                    summary["measure_time_s"] = round(sum(self._measure_times), 3)
                    summary["technician_time_model_s"] = self._time_model().technician_s_per_pose
                if step != REGISTER_STATION and bool(self.get_parameter("drift_check").value):
                    summary["drift"] = self._drift_check(step)
                self._event(step, "completed", message=json_out.dumps(summary))
                resp.success, resp.message = True, json_out.dumps(summary)
            except StepFailed as exc:
                self._event(step, "failed", message=str(exc))
                self.get_logger().error(f"{step} failed: {exc}")
                resp.success, resp.message = False, f"{step} failed: {exc}"
            finally:
                self._busy.release()
            return resp
        return handle

    def _move(self, p: np.ndarray, r: np.ndarray, path_type: int = ExecutePath.Goal.LINEAR,
              waypoints: np.ndarray | None = None, speed: float = 0.0) -> None:
        """Move to p, r (or along waypoints (W, 3) at rotation r with path_type) at the campaign's speed
        (or `speed`, m/s, the TCP's)."""
        self._check_not_stopped()
        if not self._action.wait_for_server(timeout_sec=10.0):
            raise StepFailed("trajectory_planner is not available (/hexapod/planner/execute_path)")
        goal = ExecutePath.Goal(path_type=path_type)
        pts = [p] if waypoints is None else list(waypoints)
        goal.waypoints = [arrays_to_pose(q, r, Pose()) for q in pts]
        goal.max_linear_velocity = speed or float(self.get_parameter("max_linear_velocity").value)
        goal.max_angular_velocity = float(self.get_parameter("max_angular_velocity").value)
        goal.max_leg_velocity = 0.2
        goal.path_tolerance = float(self.get_parameter("move_path_tolerance").value)
        timeout = float(self.get_parameter("move_timeout").value)
        handle = self._wait(self._action.send_goal_async(goal), 10.0, "planner goal")
        if not handle.accepted:
            raise StepFailed("the planner rejected the move (another goal is executing?)")
        res = self._wait(handle.get_result_async(), timeout, "move").result
        self._check_not_stopped()
        if res.error_code != ExecutePath.Result.SUCCESSFUL:
            raise StepFailed(f"move to ({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm failed "
                             f"(code {res.error_code}): {res.error_string}")

    def _expected(self, names: list[str], pose: tuple[Any, Any] | None) -> list[Point]:
        """Where each target should be in the base frame at the commanded pose (home when None: the nests do not
        depend on it), from the controller's model and the cell's target layout; NaN where the layout does not know
        the name. The operator is shown it to find the nest."""
        geo = self._model.kin.geometry
        p, r = (self._model.kin.home_position, self._model.kin.home_rotation) if pose is None else pose
        b = np.asarray(p) + np.asarray(geo.platform_joints) @ np.asarray(r).T
        pts, _unknown = target_positions(names, self._layout, np.asarray(geo.base_joints), b, np.asarray(p), np.asarray(r))
        return [Point(x=float(q[0]), y=float(q[1]), z=float(q[2])) for q in pts]

    def _measure_targets(self, names: list[str], repeats: int = 0, step: str = "", where: tuple[int, int, str] = (0, 0, ""),
                         pose: tuple[Any, Any] | None = None) -> list[Any]:
        """Measure the named targets (each averaged over `repeats` shots; 0: the `repeats` parameter). where: (pose
        index, of total, label) and pose (p, r): the request's context (an operator is shown it). Returns the valid
        measurements; a target the operator skipped is left out."""
        if not wait_until_matched(self, self._measure, self._tracker_wait()):  # a measurement is sent once: matched first
            raise StepFailed("the tracker is offline (/tracker/measure not available)")
        retries = int(self.get_parameter("retries").value)
        timeout = float(self.get_parameter("measure_timeout").value)
        got: dict[str, Any] = {}
        skipped: list[str] = []
        why: dict[str, str] = {}
        todo = list(names)
        for _attempt in range(retries + 1):
            req = Measure.Request(names=todo, repeats=repeats or int(self.get_parameter("repeats").value), step=step,
                                  index=where[0], total=where[1], label=where[2], expected=self._expected(todo, pose),
                                  timeout=timeout)
            resp = self._wait(self._measure.call_async(req), timeout + 15.0, "tracker")
            self._measure_times.append(float(resp.elapsed))
            if not resp.success:
                raise StepFailed(f"tracker: {resp.message}")
            for m in resp.measurements:
                if m.valid:
                    got[m.name] = m
                elif m.message.startswith("skipped"):
                    skipped.append(m.name)
                else:
                    why[m.name] = m.message or "lost beam"
            todo = [n for n in names if n not in got and n not in skipped]
            if not todo:
                return [got[n] for n in names if n in got]
        detail = "; ".join(f"{n}: {why.get(n, 'lost beam')}" for n in todo)
        raise StepFailed(f"no measurement of {todo} after {retries} retries ({detail})")

    def _drift_check(self, step: str) -> dict[str, Any]:
        """The base nests measured again at the end of a step: their distance from where the registration put them.
        Flagged (an event, the summary) when one moved more than registration_tolerance: the step's data is kept."""
        nests = [f"nest_{k + 1}" for k in range(len(self._layout.nests))]
        ms = self._measure_targets(nests, 0, step, (0, 0, "drift check: the base nests again"))
        by = {m.name: m for m in ms}
        drift = {}
        for k, n in enumerate(nests):
            m = by.get(n)
            if m is not None and m.registered:
                q = np.array([m.point_base.x, m.point_base.y, m.point_base.z])
                drift[n] = float(np.linalg.norm(q - self._layout.nests[k]))
        tol = float(self.get_parameter("registration_tolerance").value)
        worst = max(drift.values()) if drift else math.nan
        flagged = bool(drift) and worst > tol
        out = {"nests_mm": {n: round(d * 1e3, 4) for n, d in drift.items()}, "max_mm": round(worst * 1e3, 4),
               "tolerance_mm": tol * 1e3, "flagged": flagged}
        if flagged:
            msg = (f"drift check: nests moved up to {worst * 1e3:.3f} mm since the registration (tolerance "
                   f"{tol * 1e3:.3f} mm): the step's data is kept and flagged; `hexapod calibrate` leaves it out unless "
                   "--accept-drift")
            self.get_logger().warning(f"{step}: {msg}")
            self._event(step, "drift_flagged", message=json_out.dumps(out))
        return out

    def _visit(self, step: str, poses: campaign.CampaignPoses, repeats: int = 0, track: float = 0.0,
               approach: np.ndarray | None = None, via_home: bool = False) -> int:
        """Move to each pose, settle, measure the step's targets (`repeats` shots each; 0: the parameter);
        one event before and after each. track > 0: the tracker follows the approach in continuous mode
        from the move's start until `track` s after the pose is reached (its stabilisation), then
        measures at rest. approach (N, 3): each pose is reached from there (moved to first, not measured).
        via_home: each pose reached from home and the step ended there (a designed pose: the straight move from home
        is the one its design checked). Returns the number of measurements taken."""
        n, targets = len(poses.labels), campaign.STEP_TARGETS[step]
        home = (self._model.kin.home_position, self._model.kin.home_rotation)
        if self._step_guard is not None:  # the whole plan against the guard's limits, before the first motion
            bad = campaign.refused_poses(self._step_guard, poses, approach)
            if bad:
                raise StepFailed(f"{len(bad)} planned pose(s) outside the guard's limits, nothing moved: "
                                 f"{bad[0]}" + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""))
        settle = float(self.get_parameter("settle_time").value)
        for k, label in enumerate(poses.labels):
            p, r = poses.positions[k], poses.rotations[k]
            # with an approach: one goal, to the approach pose, stop, then straight into the pose
            via = None if approach is None else np.array([approach[k], p])
            if track > 0 and not self._continuous_probe(step):
                track = 0.0  # a tracker without continuous mode (T2SA, a stream adapter, an operator): at rest only
            if track > 0:
                try:
                    self._event(step, "approach_started", k + 1, n, (p, r), label)
                    self._move(p, r, waypoints=via)
                    self._event(step, "pose_reached", k + 1, n, (p, r), label)  # the 'attained pose' signal
                    sleep_on_node_clock(self, max(track, settle))
                finally:
                    self._continuous_off()
            else:
                if via_home:
                    self._move(*home)
                self._move(p, r, waypoints=via)
                self._event(step, "pose_reached", k + 1, n, (p, r), label)
                sleep_on_node_clock(self, settle)  # machine time
            t_measure = time.monotonic()
            self._measure_targets(targets, repeats, step, (k + 1, n, label), (p, r))
            self._event(step, "measured", k + 1, n, (p, r),
                        f"{label}: {len(targets)} targets, measured in {time.monotonic() - t_measure:.1f} s")
        if via_home and n:
            self._move(*home)
        self._last_step_time = design.step_time(
            design.PlannedStep(step, poses, tuple(targets), via_home), self._time_model(), self._at, home)
        self._at = self._last_step_time[1]
        return n * len(targets)

    def _sweep(self, step: str, poses: campaign.CampaignPoses) -> dict[str, Any]:
        share = float(self.get_parameter("sweep_share").value)
        try:
            poses = campaign.scaled(poses, share)
        except HexapodError as exc:
            raise StepFailed(str(exc)) from None
        measured = self._visit(step, poses)
        return {"step": step, "poses": len(poses.labels), "measurements": measured, "sweep_share": share}

    # ---------------------------------------------------------------- steps
    def _step_register_station(self, step: str) -> dict[str, Any]:
        if not wait_until_matched(self, self._register, self._tracker_wait()):
            raise StepFailed("the tracker is offline (/tracker/register_station not available)")
        timeout = float(self.get_parameter("measure_timeout").value)
        t0 = time.monotonic()
        resp = self._wait(self._register.call_async(RegisterStation.Request()), timeout + 20.0, "registration")
        self._measure_times.append(time.monotonic() - t0)
        if not resp.success:
            raise StepFailed(resp.message)
        tm = self._time_model()
        return {"step": step, "nests": list(resp.nests), "residuals_mm": [r * 1e3 for r in resp.residuals],
                "rms_mm": resp.rms * 1e3, "layout": self._layout.to_dict(),
                "tracker_time_s": len(resp.nests) * tm.repeats * tm.shot_s + tm.technician_s_per_pose}

    def _step_base_joints(self, step: str) -> dict[str, Any]:
        return self._sweep(step, campaign.base_joint_poses(self._planning_guard()))

    def _step_platform_joints(self, step: str) -> dict[str, Any]:
        return self._sweep(step, campaign.platform_joint_poses(self._planning_guard()))

    def _step_actuators(self, step: str) -> dict[str, Any]:
        poses = campaign.actuator_poses(self._planning_guard())
        self._visit(step, poses)
        return {"step": step, "levels": list(campaign.STROKE_LEVELS), "poses": len(poses.labels)}

    def _time_model(self) -> design.TimeModel:
        g = self.get_parameter
        try:
            return design.TimeModel(technician_s_per_pose=float(g("technician_time_per_pose").value),
                                    shot_s=float(g("tracker_shot_time").value), settle_s=float(g("settle_time").value),
                                    linear_velocity=float(g("max_linear_velocity").value),
                                    angular_velocity=float(g("max_angular_velocity").value),
                                    repeats=int(g("repeats").value))
        except HexapodError as exc:
            raise StepFailed(str(exc)) from None

    def _step_designed_poses(self, step: str) -> dict[str, Any]:
        """The designed campaign's identification: the poses core.calibration.design chooses within
        design_time_budget (within the guard's limits), each visited from home, the reflectors measured."""
        guard = self._planning_guard()
        try:
            planned = design.optimal_design(guard, float(self.get_parameter("design_time_budget").value),
                                            self._time_model(), validation=int(self.get_parameter("validation_poses").value),
                                            seed=int(self.get_parameter("design_seed").value),
                                            region=str(self.get_parameter("design_region").value))
        except HexapodError as exc:
            raise StepFailed(f"no design: {exc}") from None
        poses = planned.plan[0].poses
        measured = self._visit(step, poses, via_home=True)
        info = planned.summary()
        # identification_time_s: the design's own time (from home, what the budget bounds); the step's tracker_time_s
        # adds the move from wherever the previous step left the platform
        return {"step": step, "poses": len(poses.labels), "measurements": measured,
                **{k: info[k] for k in ("design", "budget_s", "identification_time_s", "d_criterion", "fingerprint",
                                        "indices", "candidates")}}

    def _step_accuracy_check(self, step: str) -> dict[str, Any]:
        poses = campaign.validation_poses(self._planning_guard(), int(self.get_parameter("validation_poses").value))
        self._visit(step, poses)
        return {"step": step, "poses": len(poses.labels)}

    def _step_pose_test(self, step: str) -> dict[str, Any]:
        from hexapod_ros.core.performance.pose_test import directional_poses, lead_in, pose_test_poses

        guard = self._planning_guard()
        try:
            cube, poses = pose_test_poses(guard, int(self.get_parameter("pose_test_cycles").value),
                                          bool(self.get_parameter("pose_test_alternate").value), self._test_rotation(guard))
        except HexapodError as exc:
            raise StepFailed(str(exc)) from None
        repeats = int(self.get_parameter("pose_test_repeats").value)
        start = lead_in(cube)
        self._move(start.positions[0], start.rotations[0])  # the first approach to P1 from P2, as every later one
        self._visit(step, poses, repeats, float(self.get_parameter("pose_test_stabilisation_window").value))
        dir_cycles = int(self.get_parameter("pose_test_direction_cycles").value)
        dir_cycles = len(poses.labels) // 5 if dir_cycles < 0 else dir_cycles
        try:
            plan = directional_poses(guard, cube, dir_cycles,
                                     float(self.get_parameter("pose_test_approach_distance").value))
        except HexapodError as exc:
            raise StepFailed(str(exc)) from None
        if plan.poses.labels:
            self._visit(step, plan.poses, repeats, approach=plan.approach)
        return {"step": step, "poses": len(poses.labels), "cycles": len(poses.labels) // 5,
                "vap_approaches": len(plan.poses.labels),
                "cube_centre_mm": (cube.centre * 1e3).tolist(), "cube_side_mm": cube.side * 1e3,
                "cube_tilt_deg": math.degrees(float(self.get_parameter("test_cube_tilt").value))}

    def _test_rotation(self, guard: Guard) -> np.ndarray:
        """The ISO tests' orientation (test_cube_tilt, test_cube_azimuth); RequestError when out of range."""
        from hexapod_ros.core.performance.pose_test import tilted_work_orientation

        g = self.get_parameter
        return tilted_work_orientation(guard, float(g("test_cube_tilt").value), float(g("test_cube_azimuth").value))


    def _tracker_wait(self) -> float:
        return max(0.1, float(self.get_parameter("tracker_wait").value))

    def _continuous_probe(self, step: str) -> bool:
        """Turn the tracker's continuous mode on for a stabilisation window: False (and the step's summary says why)
        when the source has none, so the step measures at rest only."""
        try:
            self._set_continuous(True)
            return True
        except StepFailed as exc:
            if "needs an active simulated tracker" not in str(exc):
                raise
            self._no_continuous = (f"not measured: the tracker has no continuous mode ({exc}); each pose measured at "
                                   "rest only")
            self.get_logger().warning(f"{step}: stabilisation {self._no_continuous}")
            return False

    def _set_continuous(self, on: bool) -> None:
        if not wait_until_matched(self, self._continuous, self._tracker_wait()):
            raise StepFailed("the tracker has no continuous mode (/tracker/continuous not available)")
        resp = self._wait(self._continuous.call_async(SetBool.Request(data=on)), 10.0, "tracker")
        if not resp.success:
            raise StepFailed(f"tracker: {resp.message}")

    def _continuous_off(self) -> None:
        """Stop the tracker's continuous mode; a failure is logged, never masks the step's own outcome."""
        try:
            self._set_continuous(False)
        except StepFailed as exc:
            self.get_logger().warning(f"could not stop the tracker's continuous mode: {exc}")

    def _step_path_test(self, step: str) -> dict[str, Any]:
        from hexapod_ros.core.performance.path_test import path_test_plan

        g = self.get_parameter
        rated = float(g("path_test_rated_speed").value)
        guard = self._planning_guard()
        try:
            cube, plan = path_test_plan(guard, tuple(str(n) for n in g("path_test_paths").value),
                                        tuple(float(v) for v in g("path_test_speeds").value),
                                        int(g("path_test_cycles").value), rated, self._test_rotation(guard))
        except HexapodError as exc:
            raise StepFailed(str(exc)) from None
        rot = cube.rotation
        preroll = float(g("path_test_preroll").value)
        n = len(plan)
        for k, (spec, speed, _cycle, label) in enumerate(plan):
            self._move(spec.start, rot)
            sleep_on_node_clock(self, float(g("settle_time").value))
            self._set_continuous(True)
            try:
                self._event(step, "path_started", k + 1, n, (spec.start, rot), label)
                for wp in spec.waypoints:
                    self._event(step, "path_waypoint", k + 1, n, (wp, rot), label)
                sleep_on_node_clock(self, preroll)
                self._move(spec.waypoints[-1], rot, spec.path_type, spec.waypoints, speed * rated)
                sleep_on_node_clock(self, preroll)
                self._event(step, "path_done", k + 1, n, (spec.waypoints[-1], rot), label)
            finally:
                self._continuous_off()
        return {"step": step, "traversals": n, "rated_speed_mm_s": rated * 1e3,
                "cube_centre_mm": (cube.centre * 1e3).tolist(), "cube_side_mm": cube.side * 1e3}


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(CALIBRATION_TABLE, args)
    # a step's service callback blocks for the whole step: a multi-threaded executor, so that a second
    # request is answered (refused) meanwhile
    return run_node(Calibration, "calibration", args, executor=lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    raise SystemExit(main())

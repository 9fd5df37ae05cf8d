"""operator_console: the cell in a browser, for monitoring, jogging and data acquisition (paper §4, Fig. 15).

Serves a web page (FastAPI + uvicorn, hexapod_ros/console_static/) on `host`:`port`
(127.0.0.1:8080 by default) and wires it to the live cell:

  in  hexapod/joint_states         the measured legs -> FK -> 3-D view, pose, strokes (own lane)
  in  hexapod/driver/state         state, fault, tracking errors, motor forces, servo rate and jitter
  in  hexapod/guard/safety_state   forwarding or stopped, and why
  in  hexapod/calibration/events   the campaign's progress
  in  tracker/measurements         the tracker: station, registration, last measurement
  out hexapod/planner/setpoint     the jog stream (through the guard), `jog_stream_rate`, stamped
                                   `jog_lead` ahead
  calls hexapod/driver/{enable,disable,stop,home}, hexapod/guard/{reset,check_pose,check_trajectory},
        hexapod/planner/execute_path (go-to), hexapod/calibration/<step>, and starts a `recorder`
        process into bags/<name> on request

The page gets a snapshot with each driver state, at most `update_rate` and at least every 0.25 s, over a
WebSocket (/ws); commands are POST /api/command
(JSON); GET /api/state, GET /api/csv?signals=..&seconds=.. (a time window of the signals). Access:
core.console.access (a token off loopback, `read_only`).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from action_msgs.srv import CancelGoal
from geometry_msgs.msg import Pose, PoseStamped
from hexapod_interfaces.action import ExecutePath
from hexapod_interfaces.msg import CalibrationEvent, DriverState, SafetyState, TrackerMeasurement
from hexapod_interfaces.srv import CheckPose, CheckTrajectory, OperatorAction
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from hexapod_ros import json_out, names
from hexapod_ros.core.calibration.data import CONSOLE_STEPS
from hexapod_ros.core.console import commands
from hexapod_ros.core.console.access import AccessPolicy, default_token_path, is_loopback, read_or_draw_token
from hexapod_ros.core.console.gate import CellActivity, MotionSlot, motion_running, ready_to_move, refuse_if_busy
from hexapod_ros.core.console.jog import JogProfile, jog_poses, jog_samples, resolve_axis
from hexapod_ros.core.console.jog_run import JogClock, JogRun
from hexapod_ros.core.console.recording import (
    Recording,
    check_record_request,
    recorder_argv,
    recording_topics,
    start_recording,
)
from hexapod_ros.core.console.settings import CONSOLE_TABLE, console_settings
from hexapod_ros.core.console.signals import SIGNALS, SignalStore
from hexapod_ros.core.console.snapshot import (
    RateCap,
    calibration_event,
    driver_summary,
    guard_summary,
    tracker_update,
)
from hexapod_ros.core.console.view import PlatformView
from hexapod_ros.core.errors import HexapodError, RequestError
from hexapod_ros.core.model.orientation import matrix_to_tt
from hexapod_ros.nodes.common import (
    Lane,
    follow_cell_temperature,
    load_model,
    make_action_client,
    run_node,
    service_qos,
    wait_until_matched,
)
from hexapod_ros.nodes.common import wait_future as common_wait
from hexapod_ros.nodes.console_web import ConsoleServer
from hexapod_ros.nodes.conversions import arrays_to_pose, joint_state_lengths, set_stamp, stamp_s, stream_reader_qos
from hexapod_ros.nodes.parameters import check_changes, declare_table, print_help_and_exit, read_base_frame_id
from hexapod_ros.nodes.trajectory_planner import frame_from_param

#: the paper's campaign's steps and a designed campaign's identification (its budget: the calibration node's
#: design_time_budget); the page gets them from the snapshot (calibration.steps)
CALIBRATION_STEPS = CONSOLE_STEPS
#: s: the page gets a snapshot at least this often, driver states or not
FLOOR_PERIOD = 0.25
#: commands that start a motion: one at a time (the console's motion slot, HTTP 409 for the others)
MOTION_COMMANDS = ("jog_step", "jog_start", "goto", "calibrate")
#: which topics a recording of each signal needs (the campaign's record keeps the state topics too)
SIGNAL_TOPICS = {
    "leg_lengths": [names.JOINT_STATES],
    "tracking_error": [names.DRIVER_STATE],
    "motor_force": [names.JOINT_STATES, names.DRIVER_STATE],
    "platform_pose": [names.JOINT_STATES, names.PLATFORM_POSE],
    "servo": [names.DRIVER_STATE],
}
ALWAYS_RECORDED = [names.SAFETY_STATE, names.CALIBRATION_EVENTS, names.TRACKER_MEASUREMENTS,
                   names.SETPOINT, names.POSE_TRAJECTORY]


def wait_future(future: Any, timeout: float, what: str) -> Any:
    return common_wait(future, timeout, what, RequestError, " (is the node running?)")


class OperatorConsole(Node):
    """Thin ROS shell: the page's commands to services, actions and the jog stream; the cell's topics to
    the page's snapshot (core.console)."""

    def __init__(self) -> None:
        super().__init__("operator_console")
        unknown = declare_table(self, CONSOLE_TABLE)
        if unknown:
            self.get_logger().warn(f"not parameters of operator_console (ignored): {', '.join(unknown)}")
        cfg = console_settings({s.name: self.get_parameter(s.name).value for s in CONSOLE_TABLE})
        self.base_frame = read_base_frame_id(self)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._cell_temperature = follow_cell_temperature(self)  # a compensated model scales by it
        self.model = load_model(cfg.geometry_file, self._cell_temperature)
        self.work = frame_from_param(cfg.work_frame, "work_frame")
        self.tool = frame_from_param(cfg.tool_frame, "tool_frame")
        self._token_file: Path | None = None
        token = os.environ.get("HEXAPOD_CONSOLE_TOKEN", "")
        if not token and not is_loopback(cfg.host):
            self._token_file = Path(cfg.token_file or default_token_path(self.get_name()))
            token = read_or_draw_token(self._token_file)
        self.access = AccessPolicy.make(cfg.host, token, cfg.read_only)
        self.update_rate, self.stream_rate, self.lead, self.bag_dir = cfg.update_rate, cfg.stream_rate, cfg.lead, cfg.bag_dir
        self.signals = SignalStore(cfg.signal_samples)
        self.view = PlatformView(self.model.kin, self.model.real)
        self._init_state()
        self._subscribe(cfg.full_rate_signals)
        self._make_clients()
        self.server = ConsoleServer(self, cfg.host, cfg.port)
        self.server.start()
        url = self.server.url
        # the token never goes to a log or the bus: only where it is kept (a 0600 file, or the environment)
        where = ("" if not self.access.needs_token else " (commands need the token: " + (
            f"in {self._token_file}, mode 0600)" if self._token_file is not None else "from HEXAPOD_CONSOLE_TOKEN)"))
        self.get_logger().info(f"operator console on {url}{where}")
        print(f"operator_console: serving on {url}", flush=True)

    def _on_set_parameters(self, params: list[Any]) -> Any:
        """The jog's parameters at run time, each checked against the table (the rest are read-only)."""
        from rcl_interfaces.msg import SetParametersResult

        why = check_changes(CONSOLE_TABLE, {p.name: p.value for p in params})
        return SetParametersResult(successful=not why, reason=why)

    def _init_state(self) -> None:
        """What the console keeps of the cell and of the operator's work."""
        self._lock = threading.Lock()
        self._legs: tuple[float, np.ndarray] | None = None  # (stamp s, actuator lengths (6,))
        self._legs_rx = 0
        self._driver: Any = None
        self._guard: Any = None
        self._events: deque[dict[str, Any]] = deque(maxlen=50)
        self._tracker: dict[str, Any] = {"measurements": 0}
        self._prompt: dict[str, Any] = {"active": False}  # the operator source's request (tracker_ingester)
        self._messages: deque[dict[str, Any]] = deque(maxlen=20)  # what the console said to the operator
        self._snapshot: dict[str, Any] = {}
        self._seq = 0
        self._jog: JogRun | None = None
        self._jog_clock = JogClock(lambda: float(self.get_clock().now().nanoseconds * 1e-9))
        self._goal: Any = None
        self._goal_state = ""
        self._calibration_running = ""
        self._cal_results: dict[str, dict[str, Any]] = {}  # the last answer of each step
        self._recording: Recording | None = None
        # one motion at a time, whatever the number of pages and requests: a motion command holds this
        # from its "nothing moves?" to the motion's start; a second one finds it held and is refused (409)
        self._motion_slot = MotionSlot()
        self._planner_busy = False  # any goal of the planner (this console's or another client's) running
        # the planner's action client exists only while a go-to runs: an action client receives the
        # feedback and status of every goal of the planner (another client's too), 20 Hz while anything moves
        self._planner: Any = None
        # A snapshot follows each driver state (20 Hz moving, 5 Hz at rest), made here and only while a
        # page is open, at most `update_rate` on average (a token bucket: the driver's jitter never holds
        # a state back, a faster driver has every other state skipped). The web server's loop makes one
        # when none came for `FLOOR_PERIOD` (no driver, a stalled one), and GET /api/state when the last
        # is older than a period. No ROS timer, no snapshot for a page nobody watches, and no held-back
        # state to deliver later: on this machine each thread wake-up costs about 0.25 ms of CPU.
        self._last_tick = 0.0
        self._rate_cap = RateCap(self.update_rate, time.monotonic())
        self._tick_lock = threading.Lock()  # snapshots come from the executor and from the web thread
        self._view_lock = threading.Lock()  # the forward kinematics' seed: the executor and the web thread
        self._pose_stamp = -1.0  # stamp of the legs whose pose is the last platform_pose sample

    def _subscribe(self, full_rate_signals: bool) -> None:
        """The cell's state topics, the planner's goal status, and the jog stream's publisher."""
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(DriverState, names.DRIVER_STATE, self._on_driver, latched)
        self.create_subscription(SafetyState, names.SAFETY_STATE, self._on_guard, latched)
        self.create_subscription(CalibrationEvent, names.CALIBRATION_EVENTS, self._on_event, 100)
        self.create_subscription(TrackerMeasurement, names.TRACKER_MEASUREMENTS, self._on_tracker, 100)
        self.create_subscription(String, names.TRACKER_OPERATOR_PROMPT, self._on_prompt, latched)
        self.setpoints = self.create_publisher(PoseStamped, names.SETPOINT, 10)
        self.create_subscription(GoalStatusArray, names.action_status(names.EXECUTE_PATH),
                                 self._on_planner_status, latched)
        # The page follows the driver's state (20 Hz: encoder legs, tracking errors, forces, servo
        # statistics in one message). The joint states (100 Hz) cost the console most of its CPU
        # (a Python callback per message): only `full_rate_signals` subscribes them, for the leg
        # lengths and forces at full rate in the plots and the CSV.
        self._lane: Lane | None = None
        if full_rate_signals:
            self._lane = Lane("operator_console_joint_states")
            self._lane.node.create_subscription(JointState, self.resolve_topic_name(names.JOINT_STATES),
                                                self._on_joint_state, stream_reader_qos(10))
            self._lane.start()

    def _make_clients(self) -> None:
        """The service clients, on a lane of their own: the web server's threads call them and wait on the futures."""
        self.cmd = Lane("operator_console_commands", self.get_namespace(), "single").start()
        n, q = self.cmd.node, service_qos()

        def client(kind: Any, name: str) -> Any:
            return n.create_client(kind, self.resolve_service_name(name), qos_profile=q)

        self._driver_cli = {c: client(Trigger, names.driver_service(c)) for c in names.DRIVER_SERVICES}
        self._reset_cli = client(Trigger, names.GUARD_RESET)
        self._check_pose = client(CheckPose, names.CHECK_POSE)
        self._check_traj = client(CheckTrajectory, names.CHECK_TRAJECTORY)
        self._guard_stop_cli = client(Trigger, names.GUARD_STOP)
        self._cancel_all_cli = client(CancelGoal, names.action_cancel(names.EXECUTE_PATH))
        self._cal_cli = {s: client(Trigger, names.calibration_service(s)) for s in CALIBRATION_STEPS}
        self._operator_cli = client(OperatorAction, names.TRACKER_OPERATOR_ACTION)

    # ------------------------------------------------------------------ topics
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            legs = joint_state_lengths(msg.name, msg.position)
        except HexapodError:
            return
        t = stamp_s(msg.header.stamp)
        with self._lock:
            self._legs = (t, legs)
            self._legs_rx += 1
        self.signals.append("leg_lengths", t, legs)
        if len(msg.effort) == 6:
            self.signals.append("motor_force", t, np.asarray(msg.effort, dtype=np.float64))

    def _on_driver(self, msg: DriverState) -> None:
        t = stamp_s(msg.header.stamp)
        legs = np.asarray(msg.position, dtype=np.float64)
        with self._lock:
            self._driver = msg
            if self._lane is None and np.all(legs > 0):
                self._legs = (t, legs)
        self.signals.append("tracking_error", t, np.asarray(msg.tracking_error, dtype=np.float64))
        self.signals.append("servo", t, np.array([msg.servo_rate, msg.servo_period_jitter_p99,
                                                  msg.servo_period_jitter_max]))
        if self._lane is None:
            self.signals.append("leg_lengths", t, legs)
            self.signals.append("motor_force", t, np.asarray(msg.motor_force, dtype=np.float64))
        with self._lock:
            newest = self._legs
        if newest is not None and newest[0] != self._pose_stamp:  # one platform_pose per measurement
            with self._view_lock:
                pose = self.view.pose(newest[1])
            if pose is not None:
                self._pose_stamp = newest[0]
                phi, theta, sigma = matrix_to_tt(pose[1][None])
                self.signals.append("platform_pose", newest[0],
                                    np.array([*pose[0], float(phi[0]), float(theta[0]), float(sigma[0])]))
        if self.server.queues and self._take_token():
            self.server.publish(json_out.dumps(self._tick()))

    def _take_token(self) -> bool:
        return self._rate_cap.take(time.monotonic())

    def refresh(self) -> float:
        """The web server's floor while a page is open: a snapshot if none was made for FLOOR_PERIOD s
        (published to the page). Returns the s until the next check."""
        wait = self._last_tick + FLOOR_PERIOD - time.monotonic()
        if wait <= 0.0:
            self.server.fan_out(json_out.dumps(self._tick()))
            return FLOOR_PERIOD
        return wait

    def _on_planner_status(self, msg: GoalStatusArray) -> None:
        live = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING, GoalStatus.STATUS_CANCELING)
        self._planner_busy = any(st.status in live for st in msg.status_list)

    def _on_guard(self, msg: SafetyState) -> None:
        with self._lock:
            self._guard = msg

    def _on_event(self, msg: CalibrationEvent) -> None:
        with self._lock:
            self._events.append(calibration_event(msg))

    def _on_tracker(self, msg: TrackerMeasurement) -> None:
        with self._lock:
            tracker_update(self._tracker, msg)

    def _on_prompt(self, msg: String) -> None:
        import json

        try:
            prompt = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        if isinstance(prompt, dict):
            with self._lock:
                self._prompt = prompt

    # ------------------------------------------------------------------ the page's snapshot
    def _tick(self) -> dict[str, Any]:
        with self._tick_lock:
            self._last_tick = time.monotonic()
            return self._make_snapshot()

    def _make_snapshot(self) -> dict[str, Any]:
        with self._lock:
            legs = self._legs
            drv, grd = self._driver, self._guard
            events = list(self._events)[-8:]
            tracker = {k: dict(v) if isinstance(v, dict) else v for k, v in self._tracker.items()}
            messages = list(self._messages)
        snap: dict[str, Any] = {"wall_time": time.time(), "base_frame": self.base_frame,
                                "geometry": self.model.kin.geometry.name, "calibrated": self.model.is_calibrated,
                                "read_only": self.access.read_only, "needs_token": self.access.needs_token}
        if legs is not None:
            t, lengths = legs
            with self._view_lock:
                view = self.view.snapshot(lengths)
            snap.update(view, stamp=t)
        if drv is not None:
            snap["driver"] = driver_summary(drv, time.time())
        if grd is not None:
            snap["guard"] = guard_summary(grd)
        jog = self._jog
        snap["jog"] = jog.status() if jog is not None else None
        snap["goal"] = self._goal_state
        snap["busy"] = self._motion_running()  # what a motion command would be refused for now ('' = none)
        with self._lock:
            results = dict(self._cal_results)
        snap["calibration"] = {"running": self._calibration_running, "events": events, "results": results,
                               "steps": list(CALIBRATION_STEPS)}
        snap["tracker"] = tracker
        with self._lock:
            snap["operator_prompt"] = self._prompt
        snap["messages"] = messages
        snap["recording"] = self._recording_status()
        snap["signals"] = {n: (lambda x: None if x is None else {"t": x[0], "v": x[1].tolist()})(self.signals.latest(n))
                           for n in SIGNALS}
        self._seq += 1
        snap["seq"] = self._seq
        with self._lock:
            self._snapshot = snap
        return snap

    def snapshot(self) -> dict[str, Any]:
        """The newest snapshot, made now if it is older than a period (no page open: nothing refreshes it)."""
        if (time.monotonic() - self._last_tick) * self.update_rate > 1.0:
            return self._tick()
        with self._lock:
            return dict(self._snapshot)

    def say(self, text: str, level: str = "info") -> None:
        with self._lock:
            self._messages.append({"t": time.time(), "level": level, "text": text})
        if level == "info":  # rclpy refuses one call site logging at two severities
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ commands
    def command(self, body: dict[str, Any], token: str | None) -> dict[str, Any]:
        """One command from the page: {"command": name, ...fields}. Returns {"ok", "message", ...};
        a refusal is a HexapodError naming the field."""
        name = body.get("command")
        if not isinstance(name, str):
            raise RequestError(f"command must be a string, got {name!r}")
        handlers = {"enable": self._driver_call, "disable": self._driver_call, "home": self._driver_call,
                    "stop": self._stop, "guard_reset": self._guard_reset, "jog_step": self._jog_step,
                    "jog_start": self._jog_start, "jog_hold": self._jog_hold, "jog_release": self._jog_release,
                    "check_pose": self._goto_check, "goto": self._goto, "calibrate": self._calibrate,
                    "record_start": self._record_start, "record_stop": self._record_stop,
                    "tracker_skip": self._tracker_action, "tracker_again": self._tracker_action,
                    "tracker_abort": self._tracker_action, "tracker_paste": self._tracker_action}
        if name not in handlers:
            raise RequestError(f"command: unknown '{name}' (known: {', '.join(handlers)})")
        if name != "stop":  # stop is allowed from anyone who can reach the page: it only ever stops
            self.access.check_command(name, token)
        if name in MOTION_COMMANDS:
            return self._motion_command(lambda: handlers[name](name, body))
        result: dict[str, Any] = handlers[name](name, body)
        return result

    def _tracker_action(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        """The operator source's actions (tracker_ingester /tracker/operator_action): skip or measure again a target,
        abort the request, paste (or drop, or pick) an export's text."""
        action = name.removeprefix("tracker_")
        target, text, unit = commands.tracker_action_fields(body, action)
        if not self._matched(self._operator_cli):
            raise RequestError(f"{name}: the tracker ingester's {names.TRACKER_OPERATOR_ACTION} is not available")
        req = OperatorAction.Request(action=action, target=target, text=text, default_unit=unit)
        resp = wait_future(self._operator_cli.call_async(req), 30.0, name)
        self.say(f"tracker {action}{' ' + target if target else ''}: {resp.message}",
                 "info" if resp.success else "warning")
        return {"ok": bool(resp.success), "message": resp.message}

    def _matched(self, cli: Any, timeout: float = 3.0) -> bool:
        """The service is there and matched both ways (the project's rule before a first call)."""
        return bool(wait_until_matched(self.cmd.node, cli, timeout))

    def _trigger(self, cli: Any, what: str, timeout: float = 5.0) -> Any:
        if not self._matched(cli):
            raise RequestError(f"{what}: the service is not available")
        return wait_future(cli.call_async(Trigger.Request()), timeout, what)

    def _driver_call(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        r = self._trigger(self._driver_cli[name], f"driver {name}")
        self.say(f"driver {name}: {r.message}", "info" if r.success else "warn")
        return {"ok": bool(r.success), "message": r.message}

    def _stop(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        """STOP every motion of the cell, whoever started it: the guard ends the motion in force (nothing
        of it is forwarded again, core.motion.arbiter), the driver stops the legs (controlled), every
        goal of the planner is cancelled (this console's or another client's), this console's jog ends;
        the calibration node ends its step when it sees the guard's STOP. Nothing moves again until the
        operator commands a new motion. Each part is tried whatever the others answer."""
        jog = self._jog
        if jog is not None:
            jog.abort("stopped by the operator")
        parts: list[str] = []
        ok = True
        # the driver first: it stops the legs (and the guard ends the motion on the driver's STOPPING too)
        for what, cli in (("driver", self._driver_cli["stop"]), ("guard", self._guard_stop_cli)):
            try:
                r = self._trigger(cli, f"{what} stop", 3.0)
                parts.append(f"{what}: {r.message}")
                ok = ok and bool(r.success)
            except HexapodError as exc:
                parts.append(f"{what}: {exc}")
                ok = False
        if self._cancel_all_cli.service_is_ready():
            # an empty request (zero goal id, zero stamp) cancels every goal of the action server
            self._cancel_all_cli.call_async(CancelGoal.Request())
            parts.append("planner: every goal cancelled")
        text = "; ".join(parts)
        self.say(f"STOP: {text}", "warn")
        return {"ok": ok, "message": text}

    def _guard_reset(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        r = self._trigger(self._reset_cli, "guard reset")
        self.say(f"guard reset: {r.message}")
        return {"ok": bool(r.success), "message": r.message}

    def current_pose(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            legs = self._legs
        if legs is None:
            raise RequestError("no joint states yet: the platform pose is unknown")
        pose = PlatformView(self.model.kin, self.model.real).pose(legs[1])
        if pose is None:
            raise RequestError("the measured legs have no forward kinematics solution")
        return pose

    def _activity(self) -> CellActivity:
        """What moves or may move the cell, for the motion gate (core.console.gate)."""
        with self._lock:
            drv, grd = self._driver, self._guard
        jog = self._jog
        return CellActivity(
            jog_active=jog is not None and jog.active, jog_ended_at=jog.ended_at if jog is not None else float("inf"),
            goal_running=self._goal is not None, calibration_step=self._calibration_running,
            planner_busy=self._planner_busy, guard_motion=grd.motion if grd is not None else "",
            guard_known=grd is not None, guard_forwarding=bool(grd.forwarding) if grd is not None else True,
            guard_reason=grd.reason if grd is not None else "",
            driver_state=drv.state_name if drv is not None else None,
            driver_moving=bool(drv.moving) if drv is not None else False,
            trajectory_active=drv is not None and drv.trajectory_state in (DriverState.TRAJECTORY_QUEUED,
                                                                           DriverState.TRAJECTORY_RUNNING))

    def _motion_running(self) -> str:
        return motion_running(self._activity(), time.monotonic())

    def _ready_to_move(self) -> None:
        ready_to_move(self._activity(), time.monotonic())

    def _motion_command(self, start: Any) -> dict[str, Any]:
        """Run `start` (it checks, plans and starts one motion) holding the motion slot: a second motion
        command meanwhile, from any page or request, is refused with BusyError (409)."""
        result: dict[str, Any] = self._motion_slot.run(start)
        return result

    def _plan_jog(self, frame: str, axis: str, distance: float) -> JogRun:
        p0, r0 = self.current_pose()
        ax = resolve_axis(frame, axis, r0, p0, self.work, self.tool)
        g = self.get_parameter
        prof = JogProfile(float(g("jog_angular_speed" if ax.angular else "jog_linear_speed").value),
                          float(g("jog_angular_acceleration" if ax.angular else "jog_linear_acceleration").value))
        s = jog_samples(distance, 0.5e-3)  # 0.5 mm (0.5 mrad) between checked poses
        pos, rot = jog_poses(ax, p0, r0, s)
        req = CheckTrajectory.Request()
        req.times = [float(abs(v)) / prof.speed for v in s]
        req.poses = [arrays_to_pose(pos[k], rot[k], Pose()) for k in range(len(s))]
        if not self._matched(self._check_traj):
            raise RequestError("the guard's check_trajectory service is not available: no jog without the guard")
        res = wait_future(self._check_traj.call_async(req), 5.0, "guard check_trajectory")
        if res.ok:
            limit, reason = abs(distance), ""
        else:
            k = int(res.first_violation_index)
            limit = float(abs(s[k - 1])) if k > 0 else 0.0
            reason = "; ".join(res.reasons) or res.message
        return JogRun(ax, p0, r0, prof, math.copysign(1.0, distance), limit, abs(distance), reason, f"{frame} {axis}",
                      "deg" if ax.angular else "mm", 180.0 / math.pi if ax.angular else 1e3, self._publish_setpoint,
                      self.say, self._jog_clock, self.stream_rate, self.lead)

    def _publish_setpoint(self, position: np.ndarray, rotation: np.ndarray, stamp: float) -> None:
        """One jog setpoint (the platform pose in the base frame), stamped `stamp` s on the node's clock."""
        msg = PoseStamped()
        set_stamp(msg.header.stamp, stamp)
        msg.header.frame_id = self.base_frame
        arrays_to_pose(position, rotation, msg.pose)
        self.setpoints.publish(msg)

    def _jog_step(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        frame, axis = commands.jog_frame_axis(body)
        distance = commands.jog_step_distance(body, axis)
        self._ready_to_move()
        run = self._plan_jog(frame, axis, distance)
        self._start_run(run, held=None)
        return {"ok": True, "message": run.describe_plan()}

    def _jog_start(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        frame, axis = commands.jog_frame_axis(body)
        direction = commands.jog_direction(body)
        self._ready_to_move()
        travel = float(self.get_parameter("jog_max_travel").value)
        run = self._plan_jog(frame, axis, direction * travel)
        self._start_run(run, held=time.monotonic())
        return {"ok": True, "message": run.describe_plan()}

    def _start_run(self, run: JogRun, held: float | None) -> None:
        if run.limit <= 0.0:
            self.say(f"jog {run.label}: refused at the start, the guard says: {run.reason}", "warn")
            raise RequestError(f"the guard refuses the first step of this jog: {run.reason}")
        self._jog = run
        run.start(held, float(self.get_parameter("jog_hold_timeout").value))

    def _jog_hold(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        jog = self._jog
        if jog is None or not jog.active:
            return {"ok": False, "message": "no jog running"}
        jog.hold()
        return {"ok": True, "message": ""}

    def _jog_release(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        jog = self._jog
        if jog is not None:
            jog.release()
        return {"ok": True, "message": "released"}

    def _goto_check(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        pos, rot = commands.goto_pose(body)
        if not self._matched(self._check_pose):
            raise RequestError("the guard's check_pose service is not available")
        req = CheckPose.Request()
        arrays_to_pose(pos, rot, req.pose)
        r = wait_future(self._check_pose.call_async(req), 5.0, "guard check_pose")
        msg = "the guard accepts this pose" if r.ok else "the guard refuses this pose: " + "; ".join(r.reasons)
        return {"ok": bool(r.ok), "message": msg, "margin_m": float(r.margin), "reasons": list(r.reasons)}

    def _goto(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        pos, rot = commands.goto_pose(body)
        self._ready_to_move()
        check = self._goto_check(name, body)
        if not check["ok"]:
            self.say(f"go-to refused: {check['message']}", "warn")
            return check
        planner = make_action_client(self.cmd.node, ExecutePath, self.resolve_topic_name(names.EXECUTE_PATH))
        if not planner.wait_for_server(timeout_sec=5.0):
            planner.destroy()
            raise RequestError("the planner's execute_path action is not available")
        self._planner = planner
        goal = ExecutePath.Goal()
        goal.path_type = ExecutePath.Goal.POINT_TO_POINT
        goal.frame = "base"
        goal.waypoints = [arrays_to_pose(pos, rot, Pose())]
        try:
            handle = wait_future(planner.send_goal_async(goal), 10.0, "planner goal")
        except HexapodError:
            self._drop_planner()
            raise
        if not handle.accepted:
            self._drop_planner()
            raise RequestError("the planner rejected the goal (another goal is executing?)")
        self._goal = handle
        self._goal_state = "executing"
        self.say(f"go-to ({', '.join(f'{v * 1e3:.1f}' for v in pos)}) mm accepted by the planner")

        def done(fut: Any) -> None:
            try:
                res = fut.result().result
                ok = res.error_code == 0
                self._goal_state = "done" if ok else f"failed: {res.error_string}"
                self.say(f"go-to {'reached' if ok else 'ended'}: {res.error_string or 'ok'}", "info" if ok else "warn")
            finally:
                self._goal = None
                self._drop_planner()
        handle.get_result_async().add_done_callback(done)
        return {"ok": True, "message": "go-to accepted"}

    def _drop_planner(self) -> None:
        planner, self._planner = self._planner, None
        if planner is not None:
            # destroyed from the command lane's own thread (the executor that may be handling it)
            self.cmd.executor.create_task(planner.destroy)

    def _calibrate(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        step = commands.calibration_step(body, CALIBRATION_STEPS)
        refuse_if_busy(self._activity(), time.monotonic())
        cli = self._cal_cli[str(step)]
        if not self._matched(cli):
            raise RequestError("the calibration node is not running (start it with the tracker: hexapod cell "
                               "--nodes ...,tracker_ingester,calibration)")
        self._calibration_running = str(step)
        fut = cli.call_async(Trigger.Request())

        def done(f: Any) -> None:
            self._calibration_running = ""
            try:
                r = f.result()
                with self._lock:
                    self._cal_results[str(step)] = {"ok": bool(r.success), "message": r.message, "t": time.time()}
                self.say(f"calibration {step}: {r.message}", "info" if r.success else "warn")
            except Exception as exc:  # the node went away
                self.say(f"calibration {step}: no answer ({exc})", "warn")
        fut.add_done_callback(done)
        self.say(f"calibration {step} started")
        return {"ok": True, "message": f"{step} started"}

    # ------------------------------------------------------------------ recording
    def _recording_status(self) -> dict[str, Any] | None:
        rec = self._recording
        if rec is None:
            return None
        return rec.status(self.resolve_topic_name, self.count_publishers)

    def _record_start(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        bag, sigs = check_record_request(body, list(SIGNALS))
        topics = recording_topics(sigs, SIGNAL_TOPICS, ALWAYS_RECORDED)
        exe = Path(sys.executable).parent / "recorder"
        argv = recorder_argv([str(exe)] if exe.exists() else [sys.executable, "-m", "hexapod_ros.nodes.recorder"],
                             bag, self.bag_dir, topics, self.get_namespace())
        self._recording = start_recording(bag, self.bag_dir, topics, argv, lambda a, log: subprocess.Popen(
            a, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ)), self._recording)
        path = self._recording.path
        self.say(f"recording {len(topics)} topics into {path}")
        return {"ok": True, "message": f"recording into {path}", "path": str(path)}

    def _record_stop(self, name: str, body: dict[str, Any]) -> dict[str, Any]:
        rec = self._recording
        if rec is None or not rec.running:
            return {"ok": False, "message": "not recording"}
        ok = rec.stop()
        self.say(f"recording stopped: {rec.path} (recorder exit {rec.proc.returncode})", "info" if ok else "warn")
        return {"ok": ok, "message": f"bag closed: {rec.path}", "path": str(rec.path)}

    # ------------------------------------------------------------------ CSV
    def csv(self, names: list[str], seconds: float) -> str:
        from hexapod_ros.core.console.signals import to_csv

        commands.csv_seconds(seconds)
        with self._lock:
            newest = self._legs[0] if self._legs is not None else time.time()
        t1 = max(newest, time.time())
        return to_csv(self.signals.window(names, t1 - seconds, t1 + 1.0))

    def destroy_node(self) -> None:
        jog = self._jog
        if jog is not None:
            jog.abort("console shutting down")
        rec = self._recording
        if rec is not None and rec.running:
            self._record_stop("record_stop", {})
        self.server.stop()
        if self._lane is not None:
            self._lane.close()
        self.cmd.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    print_help_and_exit(CONSOLE_TABLE, args)
    return run_node(OperatorConsole, "operator_console", args)


if __name__ == "__main__":
    raise SystemExit(main())

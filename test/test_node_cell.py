"""The simulated cell end to end over DDS: planner -> guard -> driver, as a plain rclpy client sees it, on
each joint driver: the one driver contract (issue 27), run on joint_driver_sim and on joint_driver_linuxcnc
(a LinuxCNC the cell starts; skipped where LinuxCNC is not installed). The same moves and tracking tolerance,
cancel and stop along the path, the watchdog when segments stop arriving, out-of-stroke refusal at the
driver, the seal, faults naming their leg, home and the lifecycle; LinuxCNC's own trips on top.

The nodes run as separate processes (hexapod_ros.cli.cell.Cell, config/cell.yaml) on this session's
isolated domain. Tests run in file order, once per driver; the last one kills the planner.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import CONFIG, VENV_BIN, wait_for
from hexapod_ros.cli.cell import CONTROLLERS, DRIVER_NODES, Cell
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_quaternion, quaternion_to_matrix

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

_CELL = yaml.safe_load((CONFIG / "cell.yaml").read_text())
_PLANNER = _CELL["/**/trajectory_planner"]["ros__parameters"]
LIMITS = {k: float(_PLANNER[k]) for k in ("linear_velocity", "linear_acceleration", "linear_jerk", "leg_velocity",
                                          "leg_acceleration")}
DT = 1.0 / float(_PLANNER["sample_rate"])  # trajectory sample period
WATCHDOG = float(_CELL["/**/joint_driver_sim"]["ros__parameters"]["watchdog_timeout"])
BASE = "hexapod_base"


class Client:
    """A plain rclpy node with a background executor: subscriptions record, calls wait on futures."""

    def __init__(self, driver: str = "joint_driver_sim") -> None:
        self.driver = driver  # the joint driver node's name
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from hexapod_interfaces.action import ExecutePath
        from hexapod_interfaces.msg import DriverState, GroundTruth, SafetyState
        from hexapod_interfaces.srv import SetFrames
        from lifecycle_msgs.srv import GetState
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger
        from visualization_msgs.msg import MarkerArray

        from hexapod_ros.nodes.common import make_action_client

        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f"cell_test_client_{os.getpid()}")
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        self.lock = threading.Lock()
        # the platform pose samples the planner handed over, as executed: a REPLACE segment drops the
        # queued samples from its first one on (recv time, sample time, p, R)
        self.setpoints: list[tuple[float, float, np.ndarray, np.ndarray]] = []
        self.replace_times: list[float] = []
        self.segments: list[Any] = []  # PoseTrajectorySegment as received
        self.leg_segments: list[Any] = []  # LegTrajectorySegment the guard forwarded to the driver
        self.joints: list[tuple[float, np.ndarray]] = []
        self.joints_stamped: list[tuple[float, float, np.ndarray]] = []  # receive time, stamp, legs
        self.latest: dict[str, Any] = {}
        from hexapod_interfaces.msg import LegTrajectorySegment, PoseTrajectorySegment

        self.node.create_subscription(PoseTrajectorySegment, "/hexapod/planner/trajectory", self._on_segment, deep)
        self.node.create_subscription(LegTrajectorySegment, "/hexapod/driver/trajectory",
                                      lambda m: self.leg_segments.append(m), deep)
        self.node.create_subscription(PoseStamped, "/hexapod/planner/setpoint", self._on_setpoint, deep)
        self.node.create_subscription(JointState, "/hexapod/joint_states", self._on_joints, deep)
        for name, typ, topic, qos in (("driver", DriverState, "/hexapod/driver/state", latched),
                                      ("guard", SafetyState, "/hexapod/guard/safety_state", latched),
                                      ("truth", GroundTruth, "/hexapod/sim/ground_truth", 10),
                                      ("markers", MarkerArray, "/hexapod/markers", 10),
                                      ("envelope", MarkerArray, "/hexapod/guard/envelope_markers", latched)):
            self.node.create_subscription(typ, topic, self._keeper(name), qos)
        self.trigger = {n: self.node.create_client(Trigger, f"/hexapod/driver/{n}") for n in ("enable", "stop", "home")}
        self.guard_reset = self.node.create_client(Trigger, "/hexapod/guard/reset")
        self.set_frames = self.node.create_client(SetFrames, "/hexapod/planner/set_frames")
        self.lifecycle = self.node.create_client(GetState, f"/{driver}/get_state")
        # the production client (nodes.common.make_action_client): rclpy's own drops a goal's answer taken
        # before its sequence number is registered (ros2/rclpy#1123), seen here as a first goal with no answer
        self.action = make_action_client(self.node, ExecutePath, "/hexapod/planner/execute_path")
        self._action_settled = False
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.spin_recoveries = 0
        self._closing = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        """The executor's loop (rclpy's Executor.spin), until close. A test that destroys one of this node's
        publishers from its own thread can catch the executor building its wait set with it: rclpy raises
        InvalidHandle ("destruction was requested") in this thread. rclpy's own spin then dies, and every answer
        after it is lost (seen once: six tests of a module failed on "no answer" after the guard-latch test
        destroyed its publisher). Here the executor goes on with the next wait set; each time is counted and
        printed, never silent."""
        from rclpy._rclpy_pybind11 import InvalidHandle

        while self.executor.context.ok() and not self._closing.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except InvalidHandle as exc:
                self.spin_recoveries += 1
                print(f"test client: the executor met an entity being destroyed ({exc}); it goes on (time "
                      f"{self.spin_recoveries})", file=sys.stderr)

    def _keeper(self, name: str) -> Any:
        def cb(msg: Any) -> None:
            self.latest[name] = msg
        return cb

    def _on_setpoint(self, msg: Any) -> None:
        p = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        o = msg.pose.orientation
        r = quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))
        with self.lock:
            self.setpoints.append((time.monotonic(), msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, p, r))

    def _on_segment(self, msg: Any) -> None:
        t0 = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        now = time.monotonic()
        rows = []
        for tf, pose in zip(msg.time_from_start, msg.poses, strict=True):
            p = np.array([pose.position.x, pose.position.y, pose.position.z])
            o = pose.orientation
            rows.append((now, t0 + tf, p, quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))))
        with self.lock:
            self.segments.append(msg)
            if msg.mode == msg.REPLACE:
                self.replace_times.append(t0)
                self.setpoints = [s for s in self.setpoints if s[1] < t0 - 1e-9]
            self.setpoints.extend(rows)

    def _on_joints(self, msg: Any) -> None:
        x = np.array(msg.position)
        t, st = time.monotonic(), msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self.lock:
            self.joints.append((t, x))
            self.joints_stamped.append((t, st, x))

    @staticmethod
    def wall_to_stamp(t_monotonic: float) -> float:
        """A time.monotonic() instant on the ROS (system) clock the stamps use."""
        return time.time() - (time.monotonic() - t_monotonic)

    @staticmethod
    def wait(fut: Any, timeout: float) -> Any:
        end = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > end:
                raise TimeoutError("no answer")
            time.sleep(0.005)
        return fut.result()

    def call(self, client: Any, req: Any, timeout: float = 10.0) -> Any:
        """Sent once, after the service is matched both ways (the production clients' rule)."""
        from hexapod_ros.nodes.common import wait_until_matched

        assert wait_until_matched(self.node, client, timeout), f"service {client.srv_name} not available"
        return self.wait(client.call_async(req), timeout)

    def send(self, goal: Any, feedback: list[Any] | None = None) -> Any:
        assert self.action.wait_for_server(timeout_sec=20.0)
        if not self._action_settled:
            # a goal sent right after discovery can lose its answer (the server not yet matched to
            # this client's response reader); a goal cannot simply be re-sent, so let discovery end
            time.sleep(1.0)
            self._action_settled = True
        cb = (lambda m: feedback.append(m.feedback)) if feedback is not None else None
        return self.wait(self.action.send_goal_async(goal, feedback_callback=cb), 10.0)

    def close(self) -> None:
        self._closing.set()
        self.executor.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=2.0)
        self.node.destroy_node()


@pytest.fixture(scope="module", params=CONTROLLERS)
def cell(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cell]:
    """The cell on each joint driver: every test of this module is the one driver contract, on both."""
    if request.param == "linuxcnc":
        from hexapod_ros.linuxcnc.process import available

        why = available()
        if why:
            pytest.skip(f"LinuxCNC: {why}")
    c = Cell(CONFIG / "cell.yaml", log_dir=tmp_path_factory.mktemp("cell"), controller=request.param)
    c.start()
    yield c
    codes = c.stop()
    logs = "\n".join(f"--- {p.name}\n{p.tail(30)}" for p in c.procs)
    for name, code in codes.items():
        if name == "trajectory_planner":
            continue  # killed by the last test
        assert code == 0, f"{name} exited {code}\n{logs}"


@pytest.fixture(scope="module")
def client(cell: Cell, rclpy_node: object) -> Iterator[Client]:
    c = Client(DRIVER_NODES[cell.controller])
    yield c
    c.close()


@pytest.fixture(scope="module")
def nominal_kin(kin: Kinematics) -> Kinematics:
    return kin


def _planner_side_only(client: Client) -> None:
    """The tests of the planner's and the guard's own behaviour run on the simulated driver only: the driver
    contract does not change what they check, and each costs the suite a cell's seconds."""
    if client.driver != "joint_driver_sim":
        pytest.skip("the planner's and the guard's own behaviour: run on joint_driver_sim")


def _ready(client: Client) -> None:
    from std_srvs.srv import Trigger

    assert wait_for(lambda: "driver" in client.latest and client.latest["driver"].lifecycle_state == "active", 20.0)
    r = client.call(client.guard_reset, Trigger.Request())
    assert r.success
    r = client.call(client.trigger["enable"], Trigger.Request())
    assert r.success, r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].moving, 10.0)
    assert wait_for(lambda: len(client.joints) > 10, 10.0)
    time.sleep(0.3)


def _current_pose(client: Client, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    with client.lock:
        legs = client.joints[-1][1]
    fk = kin.forward(legs)
    assert fk.success[0]
    return fk.position[0], fk.rotation[0]


def _goal(points: list[np.ndarray], path_type: int = 1, **fields: Any) -> Any:
    from geometry_msgs.msg import Pose
    from hexapod_interfaces.action import ExecutePath

    g = ExecutePath.Goal()
    g.path_type = path_type
    for p in points:
        w = Pose()
        w.position.x, w.position.y, w.position.z = (float(v) for v in p[:3])
        w.orientation.w = 1.0
        g.waypoints.append(w)
    for k, v in fields.items():
        setattr(g, k, v)
    return g


def _result(client: Client, handle: Any, timeout: float = 40.0) -> Any:
    return client.wait(handle.get_result_async(), timeout)


def _contiguous(samples: list[tuple[float, float, np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """Index runs of setpoints whose stamps are consecutive servo periods (planned samples, none missed)."""
    stamps = np.array([s[1] for s in samples])
    runs, start = [], 0
    for k in range(1, len(stamps) + 1):
        if k == len(stamps) or abs(stamps[k] - stamps[k - 1] - DT) > 1e-4:
            if k - start >= 4:
                runs.append(np.arange(start, k))
            start = k
    return runs


def test_linear_path_executes_within_limits_and_tracks(client: Client, nominal_kin: Kinematics) -> None:
    from hexapod_interfaces.action import ExecutePath

    _ready(client)
    p0, _ = _current_pose(client, nominal_kin)
    target = p0 + np.array([0.04, 0.02, -0.01])
    with client.lock:
        client.setpoints.clear()
    feedback: list[Any] = []
    goal = _goal([target], 1, tt_angles=[0.0, math.radians(2.0), 0.0])
    handle = client.send(goal, feedback)
    assert handle.accepted
    res = _result(client, handle).result
    assert res.error_code == ExecutePath.Result.SUCCESSFUL, res.error_string
    with client.lock:
        sps = list(client.setpoints)
    assert len(sps) >= 0.9 * res.planned_duration / DT, (len(sps), res.planned_duration)
    runs = _contiguous(sps)
    assert sum(len(r) for r in runs) >= 0.8 * len(sps), ([len(r) for r in runs], len(sps))
    pos = np.array([s[2] for s in sps])
    legs = nominal_kin.leg_lengths(pos, np.array([s[3] for s in sps]))  # leg space through the nominal IK
    for idx in runs:
        run, lr = pos[idx], legs[idx]
        v = np.linalg.norm(np.diff(run, axis=0), axis=1) / DT
        a = np.linalg.norm(np.diff(run, 2, axis=0), axis=1) / DT**2
        j = np.linalg.norm(np.diff(run, 3, axis=0), axis=1) / DT**3
        assert v.max() <= LIMITS["linear_velocity"] * 1.02, v.max()
        assert a.max() <= LIMITS["linear_acceleration"] * 1.02, a.max()
        assert j.max() <= LIMITS["linear_jerk"] * 1.02, j.max()
        assert np.abs(np.diff(lr, axis=0)).max() / DT <= LIMITS["leg_velocity"] * 1.02, np.abs(np.diff(lr, axis=0)).max()
        assert np.abs(np.diff(lr, 2, axis=0)).max() / DT**2 <= LIMITS["leg_acceleration"] * 1.02
    # the end: the commanded pose, tracked
    assert np.linalg.norm(sps[-1][2] - target) < 1e-6, sps[-1][2] - target
    assert res.max_tracking_error < 0.2e-3, res.max_tracking_error
    assert res.final_leg_error < 0.1e-3, res.final_leg_error
    assert feedback and feedback[-1].progress > 0.8, [f.progress for f in feedback[-3:]]
    assert feedback[-1].planned_duration == pytest.approx(res.planned_duration)
    # the pose the controller believes (FK of measured legs on the nominal model) is the commanded one ...
    fin = np.array([res.final_pose.position.x, res.final_pose.position.y, res.final_pose.position.z])
    assert np.linalg.norm(fin - target) < 0.05e-3, fin - target
    # ... but the real machine (as built) is elsewhere, by millimetres, as the paper measured
    assert wait_for(lambda: "truth" in client.latest and client.latest["truth"].valid, 5.0)
    t = client.latest["truth"].platform_pose.position
    true_p = np.array([t.x, t.y, t.z])
    assert 0.3e-3 < np.linalg.norm(true_p - target) < 10e-3, true_p - target


def test_ground_truth_differs_from_the_encoders_by_the_actuator_errors(client: Client) -> None:
    cellm = load_as_built(CONFIG / "as_built_sim.yaml")
    truth = client.latest["truth"]
    real = np.array(truth.leg_lengths)
    assert np.allclose(cellm.actuator_errors.commanded_from_real(real), truth.commanded_equivalent, atol=1e-12)
    with client.lock:
        enc = client.joints[-1][1]
    # at rest the encoders read the commanded equivalent of the real legs but for what the default machine
    # hides from them: the rods within half their lost motion and their friction band of the nuts, and
    # the legs' thermal growth (the cell's profile over the ten minutes this module runs, at most)
    assert cellm.lost_motion is not None and cellm.settling is not None and cellm.thermal is not None
    growth = float(cellm.thermal.growth(600.0)) * 1.7
    hidden = 0.5 * cellm.lost_motion.max() + cellm.settling.friction_band.max() + growth
    assert np.abs(enc - np.array(truth.commanded_equivalent)).max() < 5e-6 + hidden
    assert len(truth.base_joints) == 6 and len(truth.platform_joints) == 6


def test_unreachable_goal_is_refused_before_any_motion(client: Client, nominal_kin: Kinematics) -> None:
    _planner_side_only(client)
    from hexapod_interfaces.action import ExecutePath

    _ready(client)
    p0, _ = _current_pose(client, nominal_kin)
    accepted_before = client.latest["driver"].segments_accepted
    with client.lock:
        client.setpoints.clear()
        client.segments.clear()
    handle = client.send(_goal([p0 + np.array([0.0, 0.0, 0.40])]))
    res = _result(client, handle).result
    assert res.error_code == ExecutePath.Result.UNREACHABLE
    assert "stroke" in res.error_string and "before any motion" in res.error_string
    assert 0.0 < res.fraction_executable < 1.0
    assert res.violations & 4  # VIOLATION_STROKE_MAX
    time.sleep(0.3)
    assert not client.setpoints and not client.segments
    assert client.latest["driver"].segments_accepted == accepted_before  # the driver's own counter


@pytest.mark.parametrize(("fields", "code_name", "needle"), [
    ({"points": [[math.nan, 0.0, 1.17]]}, "INVALID_GOAL", "finite"),
    ({"points": []}, "INVALID_GOAL", "waypoints"),
    ({"max_linear_velocity": -1.0}, "INVALID_GOAL", "max_linear_velocity"),
    ({"frame": "flange"}, "INVALID_FRAME", "flange"),
    ({"tt_angles": [0.0, 0.1]}, "INVALID_GOAL", "tt_angles"),
    ({"path_type": 9}, "INVALID_GOAL", "path_type"),
    ({"path_type": 2}, "INVALID_GOAL", "pairs"),
])
def test_bad_goals_get_clear_results(client: Client, nominal_kin: Kinematics, fields: dict[str, Any], code_name: str,
                                     needle: str) -> None:
    _planner_side_only(client)
    from hexapod_interfaces.action import ExecutePath

    _ready(client)
    p0, _ = _current_pose(client, nominal_kin)
    f = dict(fields)
    pts = [np.asarray(p) for p in f.pop("points", [p0 + np.array([0.01, 0.0, 0.0])])]
    goal = _goal(pts, f.pop("path_type", 1), **f)
    handle = client.send(goal)
    assert handle.accepted
    res = _result(client, handle).result
    assert res.error_code == getattr(ExecutePath.Result, code_name), res.error_string
    assert needle in res.error_string, res.error_string
    assert client.latest["driver"].state_name == "ENABLED"  # the planner keeps serving


def test_a_goal_already_reached_succeeds_at_once_with_no_motion(client: Client, nominal_kin: Kinematics) -> None:
    """Issue 36 §2: a goal where the platform stands (the tool frame's origin: no relative motion; the base-frame pose
    the platform is at) is SUCCESSFUL at once after the goal-tolerance check, with zero duration and nothing sent
    to the guard or the driver, as ros2_control's trajectory controller answers a goal already reached; a goal a
    hair away (1 um) is a real move, executed."""
    _planner_side_only(client)
    from hexapod_interfaces.action import ExecutePath

    _ready(client)
    with client.lock:
        client.segments.clear()
    accepted = client.latest["driver"].segments_accepted
    t0 = time.monotonic()
    res = _result(client, client.send(_goal([np.zeros(3)], frame="tool"))).result
    took = time.monotonic() - t0
    assert res.error_code == ExecutePath.Result.SUCCESSFUL, res.error_string
    assert "already at the goal" in res.error_string and res.planned_duration == 0.0 and res.executed_duration == 0.0
    assert res.final_leg_error <= float(_PLANNER["goal_tolerance"])
    assert took < 2.0, took
    time.sleep(0.3)
    assert not client.segments and client.latest["driver"].segments_accepted == accepted  # nothing was sent
    p0, _ = _current_pose(client, nominal_kin)
    res = _result(client, client.send(_goal([p0 + np.array([1e-6, 0.0, 0.0])]))).result
    assert res.error_code == ExecutePath.Result.SUCCESSFUL and res.planned_duration > 0.0, res.error_string
    assert client.latest["driver"].segments_accepted > accepted


def test_cancel_decelerates_one_goal_at_a_time_frames_locked(client: Client, nominal_kin: Kinematics) -> None:
    from action_msgs.msg import GoalStatus
    from hexapod_interfaces.action import ExecutePath
    from hexapod_interfaces.srv import SetFrames

    _ready(client)
    p0, _ = _current_pose(client, nominal_kin)
    target = p0 + np.array([0.10, 0.0, 0.0])
    with client.lock:
        client.setpoints.clear()
        client.replace_times.clear()
    handle = client.send(_goal([target]))
    assert handle.accepted
    # well into the motion and into a segment (segments are 0.5 s): the driver's own trajectory clock
    assert wait_for(lambda: client.latest["driver"].trajectory_state == 2
                    and client.latest["driver"].trajectory_time > 0.8, 10.0), client.latest["driver"]
    second = client.send(_goal([p0]))
    assert not second.accepted  # one active goal at a time
    req = SetFrames.Request()
    req.work_frame.orientation.w = req.tool_frame.orientation.w = 1.0
    r = client.call(client.set_frames, req)
    assert not r.success and "moving" in r.message
    client.wait(handle.cancel_goal_async(), 10.0)
    wrapped = _result(client, handle)
    assert wrapped.status == GoalStatus.STATUS_CANCELED
    assert wrapped.result.error_code == ExecutePath.Result.CANCELED
    with client.lock:
        assert len(client.replace_times) == 1  # the stop replaced the queue, ahead of the clock
        t_rep = client.replace_times[0]
        stream = [x for x in client.setpoints]
    k_rep = next(k for k, x in enumerate(stream) if x[1] >= t_rep - 1e-9)
    # the stop started well before the path's end (2.4 s): the cancel follows the test's own second goal and
    # set_frames call, 0.7 s under a loaded suite (1.51 s seen once), so 2.0 s leaves the end 0.4 s away
    assert 0.2 < t_rep - stream[0][1] < 2.0
    after = np.array([x[2] for x in stream[k_rep - 5:]])
    stamps = np.array([x[1] for x in stream[k_rep - 5:]])
    assert np.all(np.abs(np.diff(stamps) - DT) < 1e-6)  # one continuous stream through the replace point
    v = np.linalg.norm(np.diff(after, axis=0), axis=1) / DT
    a = np.abs(np.diff(v)) / DT
    assert v[-1] < 1e-3 and v[:5].mean() > 0.02  # it was moving, then came to rest
    assert a.max() <= LIMITS["linear_acceleration"] * 1.05
    assert after[-1][0] < target[0] - 0.01  # stopped on the path, short of the goal
    assert np.abs(after[:, 1:] - p0[1:]).max() < 1e-6  # on the straight line
    # the legs did what the stream says: they end where its last sample is
    assert wait_for(lambda: client.latest["driver"].trajectory_state == 3, 5.0)
    legs_end = nominal_kin.leg_lengths(after[-1][None], stream[-1][3][None])[0]
    assert np.abs(np.array(client.latest["driver"].position) - legs_end).max() < 0.05e-3
    assert wait_for(lambda: not client.latest["driver"].moving, 5.0)
    assert client.latest["driver"].state_name == "ENABLED"
    r = client.call(client.set_frames, req)
    assert r.success, r.message


def _legs_setpoint(legs: np.ndarray, stamp: Any, seal_with: bytes | None) -> Any:
    from hexapod_interfaces.msg import LegSetpoint

    from hexapod_ros.core.motion.seal import CHANNEL_SETPOINT, Sealer, setpoint_content

    msg = LegSetpoint(position=legs.tolist())
    msg.header.stamp = stamp
    if seal_with is not None:  # sealed as the guard seals (the test holds the cell's secret)
        msg.seal_counter, mac = Sealer(seal_with).seal(CHANNEL_SETPOINT, setpoint_content(
            stamp.sec, stamp.nanosec, msg.position.tolist()))
        msg.seal = list(mac)
    return msg


def test_driver_refuses_setpoints_beyond_its_stroke_whatever_the_guard_said(client: Client) -> None:
    """A sealed setpoint (as if the guard had passed it) beyond the stroke: the driver's own limit faults."""
    from hexapod_interfaces.msg import LegSetpoint

    from hexapod_ros.core.motion.seal import load_key

    _ready(client)
    pub = client.node.create_publisher(LegSetpoint, "/hexapod/driver/command", 10)
    with client.lock:
        legs = client.joints[-1][1].copy()
    legs[2] = 1.70  # beyond the 1651 mm stroke
    key = load_key("", create=False)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 5.0)

    def faulted() -> bool:  # the driver reads commands best effort: repeat until one gets through
        pub.publish(_legs_setpoint(legs, client.node.get_clock().now().to_msg(), key))
        return bool(client.latest["driver"].state_name == "FAULT")

    assert wait_for(faulted, 5.0)
    fault = client.latest["driver"].fault
    assert "leg_3" in fault and "stroke" in fault
    client.node.destroy_publisher(pub)
    _ready(client)  # enable clears the fault


def test_driver_executes_only_what_the_guard_sealed(client: Client, nominal_kin: Kinematics) -> None:
    """Issue 25 §6: commands published straight to the driver, inside the stroke: a jog setpoint without a
    seal, with a wrong one, and a trajectory segment to a pose whose base joint is far outside its cone
    that no guard checked, unsealed. The driver refuses each, names why and counts it, and the legs
    do not move."""
    from builtin_interfaces.msg import Duration
    from hexapod_interfaces.msg import LegSetpoint, LegTrajectorySegment
    from trajectory_msgs.msg import JointTrajectoryPoint

    _ready(client)
    with client.lock:
        legs0 = client.joints[-1][1].copy()
    d0 = client.latest["driver"]
    refused0 = int(d0.seal_refused)
    # a leg-space move inside every leg's stroke that no guard checked: 5 mm on leg 1 alone
    target = legs0.copy()
    target[0] += 5e-3
    seg = LegTrajectorySegment(trajectory_id=4242, sequence=0, mode=LegTrajectorySegment.APPEND, last=True)
    seg.trajectory.header.stamp = client.node.get_clock().now().to_msg()
    seg.trajectory.joint_names = list(LEG_NAMES)
    n = 200
    u = np.linspace(0.0, 1.0, n)
    path = legs0 + (target - legs0) * (u * u * (3 - 2 * u))[:, None]
    seg.trajectory.points = [JointTrajectoryPoint(positions=path[k].tolist(), velocities=[0.0] * 6,
                                                  time_from_start=Duration(sec=int(k * 0.02),
                                                                           nanosec=int((k * 0.02 % 1) * 1e9)))
                             for k in range(n)]
    seg_pub = client.node.create_publisher(LegTrajectorySegment, "/hexapod/driver/trajectory", 10)
    cmd_pub = client.node.create_publisher(LegSetpoint, "/hexapod/driver/command", 10)
    assert wait_for(lambda: seg_pub.get_subscription_count() > 0 and cmd_pub.get_subscription_count() > 0, 5.0)
    seg_pub.publish(seg)
    stamp = client.node.get_clock().now().to_msg()
    bad = _legs_setpoint(legs0 + 0.5e-3, stamp, None)
    wrong = _legs_setpoint(legs0 + 0.5e-3, stamp, b"not the cell's secret, 32 bytes!")

    def counted() -> bool:
        cmd_pub.publish(bad)
        cmd_pub.publish(wrong)
        return int(client.latest["driver"].seal_refused) >= refused0 + 3

    assert wait_for(counted, 5.0)
    time.sleep(1.0)
    d = client.latest["driver"]
    assert d.trajectory_id != 4242 and d.state_name == "ENABLED" and not d.moving
    assert "seal" in d.seal_message
    with client.lock:
        legs1 = client.joints[-1][1].copy()
    assert np.abs(legs1 - legs0).max() < 20e-6  # encoder noise and settling only
    client.node.destroy_publisher(seg_pub)
    client.node.destroy_publisher(cmd_pub)


def test_markers_lifecycle_and_servo_rate(client: Client) -> None:
    from lifecycle_msgs.msg import State
    from lifecycle_msgs.srv import GetState
    from visualization_msgs.msg import Marker

    assert wait_for(lambda: "markers" in client.latest and "envelope" in client.latest, 10.0)
    legs = next(m for m in client.latest["markers"].markers if m.ns == "legs")
    assert len(legs.points) == 12 and len(legs.colors) == 12
    assert legs.header.frame_id == "hexapod_base"
    assert client.latest["envelope"].markers[-1].action == Marker.DELETE  # no envelope configured
    st = client.call(client.lifecycle, GetState.Request())
    assert st.current_state.id == State.PRIMARY_STATE_ACTIVE
    d = client.latest["driver"]
    assert d.servo_rate > 500.0


def _z_move(client: Client, kin: Kinematics, traj_id: int, rise: float = 0.02, duration: float = 1.6,
            start_in: float = 0.4, cut: int = 80) -> tuple[list[Any], np.ndarray]:
    """A rest-to-rest quintic rise in z from the current pose as two PoseTrajectorySegment (the test
    plays the planner); returns the segments and the platform positions (N, 3)."""
    from geometry_msgs.msg import Pose, Twist
    from hexapod_interfaces.msg import PoseTrajectorySegment

    p0, r0 = _current_pose(client, kin)
    tf = np.arange(0.0, duration + 1e-9, DT)
    u = tf / duration
    z = rise * (10 * u**3 - 15 * u**4 + 6 * u**5)
    zd = rise * (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
    pos = p0 + np.outer(z, [0.0, 0.0, 1.0])
    q0 = matrix_to_quaternion(r0)  # the orientation held
    start = client.node.get_clock().now().nanoseconds * 1e-9 + start_in
    segs = []
    for j, (lo, hi) in enumerate(((0, cut), (cut, tf.size))):
        m = PoseTrajectorySegment(trajectory_id=traj_id, sequence=j, last=j == 1)
        t0 = start + tf[lo]
        m.header.stamp.sec, m.header.stamp.nanosec = int(t0), int((t0 - int(t0)) * 1e9)
        m.header.frame_id = BASE
        m.time_from_start = (tf[lo:hi] - tf[lo]).tolist()
        for k in range(lo, hi):
            pose, tw = Pose(), Twist()
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in pos[k])
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in q0)
            tw.linear.z = float(zd[k])
            m.poses.append(pose)
            m.twists.append(tw)
        segs.append(m)
    return segs, pos


def _publisher(client: Client) -> Any:
    from hexapod_interfaces.msg import PoseTrajectorySegment
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    pub = client.node.create_publisher(PoseTrajectorySegment, "/hexapod/planner/trajectory",
                                       QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
    time.sleep(0.5)  # reliable: matched both ways before the first segment
    return pub


def test_a_segment_the_guard_refuses_mid_trajectory_never_reaches_the_driver(client: Client,
                                                                            nominal_kin: Kinematics) -> None:
    _planner_side_only(client)
    _ready(client)
    pub = _publisher(client)
    segs, _ = _z_move(client, nominal_kin, 9101, start_in=0.6)
    bad = segs[1]
    bad.poses[30].position.z += 0.40  # beyond the stroke, in the middle of the second segment
    with client.lock:
        client.leg_segments.clear()
    accepted = client.latest["driver"].segments_accepted
    pub.publish(segs[0])
    assert wait_for(lambda: client.latest["driver"].segments_accepted == accepted + 1, 5.0)
    pub.publish(bad)
    assert wait_for(lambda: not client.latest["guard"].forwarding, 5.0)
    g = client.latest["guard"]
    assert "trajectory 9101 segment 1" in g.reason and "sample 30" in g.reason and "stroke" in g.reason
    assert g.violations & 4
    # nothing of the refused segment reached the driver: it runs its queue dry and stops under control
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
    assert "queue ran dry" in client.latest["driver"].fault
    with client.lock:
        assert [(m.trajectory_id, m.sequence) for m in client.leg_segments] == [(9101, 0)]
    assert client.latest["driver"].segments_accepted == accepted + 1
    client.node.destroy_publisher(pub)


def test_a_segment_that_does_not_join_faults_the_driver_naming_the_leg(client: Client,
                                                                      nominal_kin: Kinematics) -> None:
    _ready(client)
    pub = _publisher(client)
    segs, _ = _z_move(client, nominal_kin, 9102)
    for pose in segs[1].poses:
        pose.position.x += 0.002  # 2 mm off where the first segment ends: every leg jumps
    refused = client.latest["driver"].segments_refused
    pub.publish(segs[0])
    pub.publish(segs[1])
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
    d = client.latest["driver"]
    assert "does not join segment 0" in d.fault and "leg_" in d.fault, d.fault
    assert d.segments_refused == refused + 1 and client.latest["guard"].forwarding  # the guard saw valid poses
    assert wait_for(lambda: not client.latest["driver"].moving, 5.0)
    client.node.destroy_publisher(pub)


def test_a_trajectory_handed_over_whole_is_executed_to_its_end(client: Client, nominal_kin: Kinematics) -> None:
    _ready(client)
    pub = _publisher(client)
    segs, pos = _z_move(client, nominal_kin, 9103)
    for m in segs:
        pub.publish(m)
    assert wait_for(lambda: client.latest["driver"].trajectory_id == 9103
                    and client.latest["driver"].trajectory_state == 3, 10.0)
    d = client.latest["driver"]
    assert d.state_name == "ENABLED" and d.trajectory_max_tracking_error < 0.02e-3
    _, r0 = _current_pose(client, nominal_kin)
    legs_end = nominal_kin.leg_lengths(pos[-1][None], r0[None])[0]
    assert np.abs(np.array(d.position) - legs_end).max() < 5e-6
    client.node.destroy_publisher(pub)


def test_the_jog_stream_goes_through_the_guard_and_stops_at_its_refusal(client: Client,
                                                                       nominal_kin: Kinematics) -> None:
    """Jogging streams setpoints (here 50 Hz, stamped 0.1 s ahead) through the guard: the legs follow
    them; a setpoint beyond the stroke latches the guard off and never reaches the driver."""
    from geometry_msgs.msg import PoseStamped

    _ready(client)
    pub = client.node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 50)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
    p0, r0 = _current_pose(client, nominal_kin)
    q0 = matrix_to_quaternion(r0)
    clock = client.node.get_clock()

    def send(p: np.ndarray, lead: float = 0.1) -> None:
        m = PoseStamped()
        t = clock.now().nanoseconds * 1e-9 + lead
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t - int(t)) * 1e9)
        m.header.frame_id = BASE
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (float(v) for v in q0)
        pub.publish(m)

    # the guard and the driver read the stream best effort: probe with the current pose until the
    # driver has taken one (its own counter)
    taken = client.latest["driver"].setpoints_accepted
    assert wait_for(lambda: (send(p0), client.latest["driver"].setpoints_accepted > taken)[1], 10.0, step=0.02)
    n = 75  # 1.5 s at 50 Hz: 10 mm in y, smooth
    for k in range(n + 10):
        u = min(k / n, 1.0)
        send(p0 + np.array([0.0, 0.010 * (10 * u**3 - 15 * u**4 + 6 * u**5), 0.0]))
        time.sleep(0.02)
    time.sleep(0.5)
    p1, _ = _current_pose(client, nominal_kin)
    assert np.abs(p1 - (p0 + np.array([0.0, 0.010, 0.0]))).max() < 0.05e-3
    accepted = client.latest["driver"].setpoints_accepted
    for _ in range(5):
        send(p1 + np.array([0.0, 0.0, 0.40]))  # beyond the stroke
        time.sleep(0.02)
    assert wait_for(lambda: not client.latest["guard"].forwarding, 5.0)
    assert "stroke" in client.latest["guard"].reason
    time.sleep(0.3)
    assert client.latest["driver"].setpoints_accepted == accepted  # the driver's own counter
    assert client.latest["driver"].state_name == "ENABLED"
    client.node.destroy_publisher(pub)


def test_the_planner_loads_a_calibrated_geometry_by_service(client: Client) -> None:
    _planner_side_only(client)
    from hexapod_interfaces.srv import LoadGeometry
    from rcl_interfaces.srv import GetParameters

    cli = client.node.create_client(LoadGeometry, "/hexapod/planner/load_geometry")
    params = client.node.create_client(GetParameters, "/trajectory_planner/get_parameters")

    def geometry_parameter() -> str:
        return str(client.call(params, GetParameters.Request(names=["geometry_file"])).values[0].string_value)

    try:
        bad = client.call(cli, LoadGeometry.Request(path=str(CONFIG / "no_such_file.yaml")))
        assert not bad.success and "cannot read" in bad.message and bad.geometry_name.startswith("MOOG")
        cal = Path(__file__).resolve().parent.parent / "bags" / "sample-campaign-calibrated.yaml"
        ok = client.call(cli, LoadGeometry.Request(path=str(cal)))
        assert ok.success and "actuator corrections" in ok.message and ok.geometry_file == str(cal.resolve())
        assert geometry_parameter() == str(cal)  # issue 28 §2: the parameter names the geometry in force
        back = client.call(cli, LoadGeometry.Request(path=""))
        assert back.success and "nominal" in back.geometry_name and geometry_parameter() == ""
    finally:
        client.node.destroy_client(cli)
        client.node.destroy_client(params)


@pytest.mark.parametrize("cause", ["path_tolerance", "goal_tolerance", "driver_stop", "guard_latch"])
def test_every_abort_path_of_the_planner_over_dds(client: Client, nominal_kin: Kinematics, cause: str) -> None:
    """Issue 12 §12: PATH_TOLERANCE_VIOLATED (a path tolerance no servo meets), GOAL_TOLERANCE_VIOLATED
    (a goal tolerance below the encoder's resolution), DRIVER_FAULT (the driver stopped mid-motion),
    GUARD_STOPPED (the guard latched off mid-motion by a refused jog setpoint); each result named, the
    legs at rest afterwards."""
    from geometry_msgs.msg import PoseStamped
    from hexapod_interfaces.action import ExecutePath
    from std_srvs.srv import Trigger

    if cause in ("goal_tolerance", "guard_latch"):  # the planner's and the guard's own judgement
        _planner_side_only(client)
    _ready(client)
    p0, _ = _current_pose(client, nominal_kin)
    fields: dict[str, Any] = {}
    if cause == "path_tolerance":
        fields["path_tolerance"] = 1e-9
    elif cause == "goal_tolerance":
        fields["goal_tolerance"], fields["goal_time_tolerance"] = 1e-12, 0.05
    handle = client.send(_goal([p0 + np.array([0.06, 0.0, 0.0])], **fields))
    assert handle.accepted
    if cause in ("driver_stop", "guard_latch"):
        assert wait_for(lambda: client.latest["driver"].trajectory_state == 2
                        and client.latest["driver"].trajectory_time > 0.5, 10.0)
        if cause == "driver_stop":
            assert client.call(client.trigger["stop"], Trigger.Request()).success
        else:
            pub = client.node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 10)
            assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
            refused = client.latest["guard"].refused_count
            end = time.monotonic() + 5.0
            while client.latest["guard"].forwarding and time.monotonic() < end:
                bad = PoseStamped()
                bad.pose.position.z, bad.pose.orientation.w = 1.7, 1.0  # beyond the stroke
                pub.publish(bad)
                time.sleep(0.05)
            client.node.destroy_publisher(pub)
            assert client.latest["guard"].refused_count > refused  # the guard's own counter says why
    res = _result(client, handle).result
    want = {"path_tolerance": ExecutePath.Result.PATH_TOLERANCE_VIOLATED,
            "goal_tolerance": ExecutePath.Result.GOAL_TOLERANCE_VIOLATED,
            "driver_stop": ExecutePath.Result.DRIVER_FAULT, "guard_latch": ExecutePath.Result.GUARD_STOPPED}[cause]
    assert res.error_code == want, (res.error_code, res.error_string)
    assert res.error_string
    assert wait_for(lambda: not client.latest["driver"].moving, 10.0)


@pytest.mark.parametrize("frame", ["tool", "work"])
def test_goals_in_the_tool_and_the_work_frame_reach_their_base_pose(client: Client, nominal_kin: Kinematics,
                                                                   frame: str) -> None:
    """Issue 12 §12: a tool-frame goal is relative to the TCP at the start; a work-frame goal is in the
    planner's work frame (set by set_frames at rest). The legs end at the IK of the base pose the test
    computes from the frames itself."""
    _planner_side_only(client)
    from hexapod_interfaces.action import ExecutePath
    from hexapod_interfaces.srv import SetFrames

    _ready(client)
    p0, r0 = _current_pose(client, nominal_kin)
    req = SetFrames.Request()
    req.tool_frame.orientation.w = 1.0
    req.work_frame.orientation.w = 1.0
    work_offset = np.array([0.01, -0.02, 1.1])
    if frame == "work":
        req.work_frame.position.x, req.work_frame.position.y, req.work_frame.position.z = (float(v) for v in work_offset)
    assert client.call(client.set_frames, req).success
    try:
        if frame == "tool":
            waypoint = np.array([0.02, 0.01, 0.0])  # in the tool frame, from the TCP at the start
            target = p0 + r0 @ waypoint
        else:
            target = p0 + np.array([0.015, 0.0, 0.01])
            waypoint = target - work_offset  # the work frame is a translation here
        goal = _goal([waypoint])
        goal.frame = frame
        goal.waypoints[0].orientation.x, goal.waypoints[0].orientation.y = 0.0, 0.0
        if frame == "tool":
            goal.waypoints[0].orientation.w = 1.0
        else:
            from hexapod_ros.core.model.orientation import matrix_to_quaternion

            q = matrix_to_quaternion(r0)
            (goal.waypoints[0].orientation.x, goal.waypoints[0].orientation.y, goal.waypoints[0].orientation.z,
             goal.waypoints[0].orientation.w) = (float(v) for v in q)
        handle = client.send(goal)
        res = _result(client, handle).result
        assert res.error_code == ExecutePath.Result.SUCCESSFUL, res.error_string
        assert wait_for(lambda: not client.latest["driver"].moving, 5.0)
        want = nominal_kin.leg_lengths(target[None], r0[None])[0]
        assert np.abs(np.array(client.latest["driver"].position) - want).max() < 0.02e-3
    finally:
        back = SetFrames.Request()
        back.work_frame.orientation.w = back.tool_frame.orientation.w = 1.0
        assert client.call(client.set_frames, back).success


def client_kin_home() -> np.ndarray:
    from hexapod_ros.core.model.geometry import load_geometry

    return Kinematics(load_geometry(CONFIG / "moog_5000e.yaml")).home_position


def test_a_calibration_step_measures_through_t2sa_against_the_emulator(cell: Cell, client: Client,
                                                                        tmp_path: Path) -> None:
    """Issue 37: the calibration node measures through the tracker ingester's T2SA client, on each driver, against
    `hexapod tracker-emulator --protocol t2sa` (SA's interface served from the cell's ground truth, with the tracker
    noise model). Oracle: the true reflector positions at each measured pose (the ground truth the test reads
    itself), within the tracker's noise."""
    import re

    from hexapod_interfaces.msg import CalibrationEvent, TrackerMeasurement
    from std_srvs.srv import Trigger

    from conftest import NodeProcess
    from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT
    from hexapod_ros.nodes.conversions import truth_arrays

    _ready(client)
    emu = NodeProcess([str(VENV_BIN / "hexapod"), "tracker-emulator", "--protocol", "t2sa", "--port", "0"],
                      tmp_path / "emulator.log")
    procs = [emu]
    got: list[Any] = []
    events: list[Any] = []
    subs = [client.node.create_subscription(TrackerMeasurement, "/tracker/measurements", got.append, 500),
            client.node.create_subscription(CalibrationEvent, "/hexapod/calibration/events", events.append, 100)]
    try:
        assert wait_for(lambda: re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()) is not None, 20.0), emu.log()
        port = re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()).group(1)  # type: ignore[union-attr]
        # as a T2SA client would check ?STAT: the emulator measures once it has the cell's ground truth (before,
        # ERR-338, which the registration reported as it should: a start-up race of this test on a slow machine)
        assert wait_for(lambda: "the instrument is ready" in emu.log(), 20.0), emu.log()
        procs.append(NodeProcess([str(VENV_BIN / "tracker_ingester"), "--ros-args", "-p", "source:=t2sa",
                                  "-p", f"t2sa_address:=127.0.0.1:{port}"], tmp_path / "ingester.log"))
        procs.append(NodeProcess([str(VENV_BIN / "calibration"), "--ros-args", "-p", "validation_poses:=2",
                                  "-p", "max_linear_velocity:=0.25"], tmp_path / "calibration.log"))
        reg = client.node.create_client(Trigger, "/hexapod/calibration/register_station")
        acc = client.node.create_client(Trigger, "/hexapod/calibration/accuracy_check")
        r = client.call(reg, Trigger.Request(), 60.0)
        assert r.success, r.message
        r = client.call(acc, Trigger.Request(), 120.0)
        assert r.success, (r.message, procs[-1].log()[-2000:])
        assert '"flagged": false' in r.message  # the drift check of the nests at the step's end
        assert wait_for(lambda: sum(1 for e in events if e.step == "accuracy_check" and e.event == "measured") == 2,
                        5.0)
        refl = [m for m in got if m.name.startswith("platform_reflector") and m.valid]
        assert len(refl) == 6 and all(m.source == "t2sa" and m.registered for m in refl)
        # at rest at the second pose now: its reflectors against the truth
        _a, _b, p, rot = truth_arrays(client.latest["truth"])
        true = p + DEFAULT_LAYOUT.reflectors @ rot.T
        meas = np.array([[m.point_base.x, m.point_base.y, m.point_base.z] for m in refl[-3:]])
        err = np.linalg.norm(meas - true, axis=1)
        # the tracker at about 3 m: 3 shots of a 15 um + 6 um/m transverse MPE, half of it one sigma, plus the
        # registration's own error: 0.1 mm bounds it; the nominal model's own error is millimetres (the wrong oracle
        # would be off by that much)
        assert np.all(err < 0.1e-3), err
        home = _goal([client_kin_home()])
        assert _result(client, client.send(home), 60.0).result.error_code == 0  # back home for the tests after it
    finally:
        for sub in subs:
            client.node.destroy_subscription(sub)
        for proc in reversed(procs):
            proc.stop()


def test_driver_home_stop_and_lifecycle_over_dds(client: Client, nominal_kin: Kinematics) -> None:
    """Issue 12 §12: home drives the legs to mid-stroke; stop during homing ends in a controlled stop;
    the lifecycle deactivate/activate transitions are reported in the driver state, and a deactivated
    driver refuses enable with the reason."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from std_srvs.srv import Trigger

    from hexapod_ros.nodes.common import service_qos

    _ready(client)
    g = nominal_kin.geometry
    mid = 0.5 * (g.stroke_min + g.stroke_max)
    p0, _ = _current_pose(client, nominal_kin)
    # away from mid-stroke first, so that homing has somewhere to go
    res = _result(client, client.send(_goal([p0 + np.array([0.0, 0.0, 0.03])]))).result
    assert res.error_code == 0, res.error_string
    r = client.call(client.trigger["home"], Trigger.Request())
    assert r.success and "homing" in r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].moving
                    and np.abs(np.array(client.latest["driver"].position) - mid).max() < 0.05e-3, 30.0), \
        client.latest["driver"]
    # stop in the middle of a homing move
    _result(client, client.send(_goal([p0 + np.array([0.0, 0.0, 0.03])])))
    assert client.call(client.trigger["home"], Trigger.Request()).success
    assert wait_for(lambda: client.latest["driver"].moving, 5.0)
    assert client.call(client.trigger["stop"], Trigger.Request()).success
    assert wait_for(lambda: not client.latest["driver"].moving, 10.0)
    assert client.latest["driver"].state_name in ("DISABLED", "FAULT", "ENABLED")
    assert np.abs(np.array(client.latest["driver"].position) - mid).max() > 1e-3  # stopped short of home
    # lifecycle: deactivate, enable refused, activate, enable again
    change = client.node.create_client(ChangeState, f"/{client.driver}/change_state", qos_profile=service_qos())
    r = client.call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE)))
    assert r.success
    assert wait_for(lambda: client.latest["driver"].lifecycle_state == "inactive", 5.0)
    r = client.call(client.trigger["enable"], Trigger.Request())
    assert not r.success and "not active" in r.message
    r = client.call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
    assert r.success
    assert wait_for(lambda: client.latest["driver"].lifecycle_state == "active", 5.0)
    _ready(client)
    client.node.destroy_client(change)


def test_linuxcnc_own_faults_reach_the_driver_named_and_enable_clears_them(cell: Cell, client: Client) -> None:
    """LinuxCNC's following-error trip, a limit switch and its E-stop (the simulated driver's faults: the tests
    above) become driver FAULTs that name LinuxCNC's cause and the leg; enable switches LinuxCNC on again."""
    from std_srvs.srv import Trigger

    if cell.controller != "linuxcnc":
        pytest.skip("LinuxCNC's own supervision (the simulated driver's faults are tested above)")
    from diagnostic_msgs.msg import DiagnosticArray

    lc = cell.linuxcnc
    diag: list[Any] = []
    sub = client.node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 10)
    _ready(client)
    # LinuxCNC's own measure of its servo thread, in the driver's diagnostics
    assert wait_for(lambda: any(st.name == "hexapod/joint_driver_linuxcnc" and any(
        kv.key == "linuxcnc_servo_jitter_ms" for kv in st.values) for a in list(diag) for st in a.status), 5.0)
    # (the subscription stays: destroying an entity while the client's executor waits on it ends that executor)
    assert sub is not None
    lc.hal.set_p("drv2-fb.in1", "2.0")  # leg_3's encoder jumps 2 mm: past FERROR (1 mm)
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
    fault = client.latest["driver"].fault
    assert "LinuxCNC" in fault and "following error" in fault and "joint 2 (leg_3)" in fault, fault
    lc.hal.set_p("drv2-fb.in1", "0.0")
    r = client.call(client.trigger["enable"], Trigger.Request())
    assert r.success, r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED", 5.0)
    top = lc.pin("drv4-limits.max")
    lc.hal.set_p("drv4-limits.max", str(lc.pin("joint.4.motor-pos-fb") - 1.0))  # leg_5 on its limit switch
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
    fault = client.latest["driver"].fault
    assert "LinuxCNC" in fault and "limit" in fault and "joint 4 (leg_5)" in fault, fault
    lc.hal.set_p("drv4-limits.max", str(top))
    r = client.call(client.trigger["enable"], Trigger.Request())
    assert r.success, r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED", 5.0)
    from hexapod_ros.linuxcnc.connection import DriverLink
    from hexapod_ros.linuxcnc.process import LinuxCncError

    with pytest.raises(LinuxCncError, match="another joint_driver_linuxcnc"):  # a second driver: never two streams
        DriverLink()
    lc.command.state(lc.lcnc.STATE_ESTOP)  # the E-stop chain opens on LinuxCNC's side
    lc.command.wait_complete()
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
    assert "LinuxCNC" in client.latest["driver"].fault, client.latest["driver"].fault
    r = client.call(client.trigger["enable"], Trigger.Request())
    assert r.success, r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].fault, 5.0)


def test_linuxcnc_servo_thread_stalls_mid_motion_leave_the_trajectory_smooth_and_timed(
        cell: Cell, client: Client, nominal_kin: Kinematics) -> None:
    """On a kernel without PREEMPT_RT LinuxCNC's servo thread is sometimes descheduled for milliseconds, then
    runs the late periods back to back. Here it is stopped for 6 ms (SIGSTOP to rtapi_app) every 0.12 s of a
    trajectory: the legs still track every sample within the contract's 20 µm (a driver clock that jumped with
    the stall would skip the trajectory by it: up to 0.28 mm at this speed), the trajectory ends where it
    should, and the driver's diagnostics count the late readings of LinuxCNC's clock (the stalls were seen)."""
    if cell.controller != "linuxcnc":
        pytest.skip("LinuxCNC's servo thread (the simulated driver has its own servo loop)")
    from diagnostic_msgs.msg import DiagnosticArray

    lc = cell.linuxcnc
    assert lc is not None and lc.proc is not None
    servo = lc.servo_pid()
    diag: list[Any] = []
    sub = client.node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 10)
    assert sub is not None  # kept: see the test above

    def late_readings() -> int:
        for a in reversed(list(diag)):
            for st in a.status:
                for kv in st.values:
                    if st.name == "hexapod/joint_driver_linuxcnc" and kv.key == "linuxcnc_late_clock_readings":
                        return int(kv.value)
        return -1

    _ready(client)
    assert wait_for(lambda: late_readings() >= 0, 5.0)
    late0 = late_readings()
    pub = _publisher(client)
    segs, pos = _z_move(client, nominal_kin, 9104, rise=0.03, duration=1.2)
    for m in segs:
        pub.publish(m)
    assert wait_for(lambda: client.latest["driver"].trajectory_id == 9104 and client.latest["driver"].moving, 5.0)
    stalls = 0
    while client.latest["driver"].moving and stalls < 12:
        os.kill(servo, signal.SIGSTOP)
        time.sleep(0.006)
        os.kill(servo, signal.SIGCONT)
        stalls += 1
        time.sleep(0.12)
    assert stalls >= 4, f"only {stalls} stalls in the motion"
    assert wait_for(lambda: client.latest["driver"].trajectory_id == 9104
                    and client.latest["driver"].trajectory_state == 3, 10.0)
    d = client.latest["driver"]
    assert d.state_name == "ENABLED", d.fault
    assert d.trajectory_max_tracking_error < 0.02e-3, f"{d.trajectory_max_tracking_error * 1e6:.1f} µm"
    _, r0 = _current_pose(client, nominal_kin)
    legs_end = nominal_kin.leg_lengths(pos[-1][None], r0[None])[0]
    assert np.abs(np.array(d.position) - legs_end).max() < 5e-6
    assert wait_for(lambda: late_readings() > late0, 5.0), f"{stalls} stalls, no late reading counted"
    print(f"{stalls} stalls of 6 ms: largest tracking error {d.trajectory_max_tracking_error * 1e6:.2f} µm, "
          f"{late_readings() - late0} late readings of LinuxCNC's clock")
    client.node.destroy_publisher(pub)


class DriveObserver:
    """LinuxCNC's sampler.1 (the drive commands every servo period and the period's number, issue 36), read by
    LinuxCNC's own `halsampler` in a process of its own: a HAL component in this process would be signalled by
    LinuxCNC's shutdown when the cell restarts it."""

    def __init__(self, cell: Cell) -> None:
        lc = cell.linuxcnc
        self._from = lc.pin("hxs-clock.out")  # the servo period now: what the FIFO held before is not observed
        self.t0 = time.monotonic()  # about when the first row observed was recorded
        self.proc = subprocess.Popen(["halsampler", "-c", "1"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, env=lc.env or None)
        self._rows: list[list[float]] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            f = line.split()
            if len(f) == 7:  # the six drive commands (mm), the servo period's number
                self._rows.append([float(v) for v in f])

    def rows(self) -> np.ndarray:
        """The drive commands (n, 6), m, one row per servo period since the observer started: the newest run of
        consecutive periods (a row dropped by a full FIFO is a gap)."""
        r = np.array(self._rows, dtype=np.float64).reshape(-1, 7)
        r = r[r[:, 6] >= self._from]
        if r.shape[0] == 0:
            return np.empty((0, 6))
        breaks = np.flatnonzero(np.abs(np.diff(r[:, 6]) - 1.0) > 0.5)
        first = int(breaks[-1]) + 1 if breaks.size else 0
        return r[first:, :6] * 1e-3

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(5)


def _from_home_moving(client: Client, kin: Kinematics, dx: float = 0.15) -> tuple[Any, np.ndarray]:
    """Home, then a LINEAR move of dx in x (legs at about 43 mm/s), returned once the legs have cruised 1 s."""
    from std_srvs.srv import Trigger

    _ready(client)
    assert client.call(client.trigger["home"], Trigger.Request()).success
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].moving,
                    30.0)
    time.sleep(0.3)
    p0, _ = _current_pose(client, kin)
    handle = client.send(_goal([p0 + np.array([dx, 0.0, 0.0])]))
    assert handle.accepted
    assert wait_for(lambda: client.latest["driver"].moving, 10.0)
    time.sleep(1.2)
    return handle, p0


def _first_fault_after(client: Client, t0: float, timeout: float = 5.0) -> float:
    """The time (monotonic) the driver state first said FAULT, polled every ms from t0."""
    end = t0 + timeout
    while time.monotonic() < end:
        if client.latest["driver"].state_name == "FAULT":
            return time.monotonic()
        time.sleep(0.001)
    raise AssertionError(f"no FAULT within {timeout} s: {client.latest['driver']}")


def _recovers(client: Client, cell: Cell, kin: Kinematics, restarted: int) -> None:
    """The cell has started LinuxCNC again (its `restarted` events reach that count); stop leaves the FAULT as it
    is; enable connects to the new LinuxCNC; a move reaches its goal."""
    from hexapod_interfaces.action import ExecutePath
    from std_srvs.srv import Trigger

    if restarted:
        assert wait_for(lambda: sum(e.startswith("restarted") for e in cell.linuxcnc_events) >= restarted, 60.0), \
            cell.linuxcnc_events
    r = client.call(client.trigger["stop"], Trigger.Request())
    assert r.success and client.latest["driver"].state_name == "FAULT"
    time.sleep(0.2)
    assert client.latest["driver"].state_name == "FAULT"  # a stop of a FAULT holds: never STOPPING for good
    r = client.call(client.trigger["enable"], Trigger.Request(), timeout=20.0)
    assert r.success, r.message
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].fault, 5.0)
    p0, _ = _current_pose(client, kin)
    res = _result(client, client.send(_goal([p0 + np.array([-0.01, 0.0, 0.0])])))
    assert res.result.error_code == ExecutePath.Result.SUCCESSFUL, res.result.error_string


@pytest.mark.parametrize("part", ["milltask", "rtapi_app"])
def test_a_linuxcnc_part_that_dies_mid_motion_is_a_fault_naming_it_and_the_cell_recovers(
        cell: Cell, client: Client, nominal_kin: Kinematics, part: str) -> None:
    """Issue 36 §1.1-1.2, injected: LinuxCNC's task controller or its realtime process killed (SIGKILL) while the
    legs move at about 43 mm/s. The driver declares a FAULT within 0.2 s that names the part; the goal fails
    with DRIVER_FAULT; with the task gone the stream guard stops the legs in the servo thread within the leg
    acceleration (the drive commands, period by period); the cell starts LinuxCNC again, and enable and a move
    work on it."""
    from hexapod_interfaces.action import ExecutePath

    if cell.controller != "linuxcnc":
        pytest.skip("LinuxCNC's own processes")
    handle, _ = _from_home_moving(client, nominal_kin)
    obs = DriveObserver(cell)
    restarted = sum(e.startswith("restarted") for e in cell.linuxcnc_events)
    pid = next(pid for pid, name in cell.linuxcnc.processes().items() if name == part)
    t_kill = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    t_fault = _first_fault_after(client, t_kill)
    fault = client.latest["driver"].fault
    res = _result(client, handle)
    time.sleep(0.6)  # the guard's stop (under 0.1 s at this speed) and the hold after it
    rows = obs.rows()
    obs.close()
    print(f"{part} killed: FAULT after {(t_fault - t_kill) * 1e3:.0f} ms: {fault}")
    assert t_fault - t_kill < 0.2
    assert "LinuxCNC lost" in fault and part in fault, fault
    assert res.result.error_code == ExecutePath.Result.DRIVER_FAULT, res.result.error_string
    if part == "milltask":  # the servo thread still runs: the guard's stop is in the drive commands
        v = np.diff(rows, axis=0) / 1e-3
        a = np.diff(v, axis=0) / 1e-3
        leg_a = LIMITS["leg_acceleration"]
        assert np.abs(a).max() <= leg_a, np.abs(a).max()
        assert np.abs(v[-50:]).max() < 1e-6  # at rest, held (until the cell stopped that LinuxCNC)
        vmax = np.abs(v).max()
        assert 0.02 < vmax < 0.06, vmax  # it was moving
        travel = float(np.abs(rows[-1] - rows[min(round((t_fault - obs.t0) / 1e-3), len(rows) - 1)]).max())
        print(f"{part}: {vmax * 1e3:.1f} mm/s, largest drive acceleration {np.abs(a).max():.3f} m/s^2, travel after "
              f"the FAULT {travel * 1e3:.2f} mm (v^2/2a at the guard's 0.45 m/s^2: {vmax**2 / 0.9 * 1e3:.2f} mm)")
        moving = np.flatnonzero(np.abs(v).max(axis=1) > 1e-4)
        assert moving[-1] - moving[0] < (vmax / leg_a + 0.3) / 1e-3 + 1500  # stopped within the decel, 1.5 s of cruise
    _recovers(client, cell, nominal_kin, restarted + 1)


def test_a_bridge_that_stalls_mid_motion_is_stopped_by_linuxcnc_within_the_leg_acceleration(
        cell: Cell, client: Client, nominal_kin: Kinematics) -> None:
    """Issue 36 §1.3, injected: the driver process stopped for 300 ms (SIGSTOP) while the legs move at about 43 mm/s,
    past its 100 ms stream lead. LinuxCNC's stream guard brings the legs to rest within the planner's leg
    acceleration (the largest acceleration of the drive commands from the cruise before the stall to rest, period
    by period: never a step of speed), the driver declares the underrun a FAULT, and enable and a move work
    again."""
    from hexapod_interfaces.action import ExecutePath

    if cell.controller != "linuxcnc":
        pytest.skip("LinuxCNC's stream (the simulated driver has no bridge)")
    handle, _ = _from_home_moving(client, nominal_kin)
    obs = DriveObserver(cell)
    time.sleep(0.2)
    driver = next(p for p in cell.procs if p.name == "joint_driver_linuxcnc")
    t0 = time.monotonic()
    os.kill(driver.proc.pid, signal.SIGSTOP)
    time.sleep(0.3)
    os.kill(driver.proc.pid, signal.SIGCONT)
    _first_fault_after(client, t0)
    fault = client.latest["driver"].fault
    res = _result(client, handle)
    time.sleep(0.5)
    rows = obs.rows()
    obs.close()
    v = np.diff(rows, axis=0) / 1e-3
    a = np.diff(v, axis=0) / 1e-3
    # the cruise before the stall: until 5 periods before the stop's deceleration shows (0.3 m/s^2)
    stop = int(np.flatnonzero(np.abs(a).max(axis=1) > 0.3)[0])
    cruise = np.abs(a[: max(stop - 5, 0)])
    print(f"bridge stalled 300 ms: {fault}; largest drive acceleration {np.abs(a).max():.3f} m/s^2, at cruise "
          f"before it {cruise.max():.4f} m/s^2 over {cruise.shape[0]} periods, speed {np.abs(v).max() * 1e3:.1f} mm/s")
    assert "stream underrun" in fault, fault
    assert res.result.error_code == ExecutePath.Result.DRIVER_FAULT, res.result.error_string
    assert np.abs(v).max() > 0.02  # it moved at speed when the bridge stalled
    assert np.abs(a).max() <= LIMITS["leg_acceleration"], np.abs(a).max()
    # at constant speed the stream's samples keep it (the nanometre counts: 0.007 m/s^2): a step of the samples'
    # clock (0.15-0.18 m/s^2 every few wake-ups before it slewed) adds to whatever the legs do, a stop included
    assert cruise.shape[0] >= 100 and cruise.max() < 0.03, (cruise.shape, cruise.max())
    assert np.abs(v[-200:]).max() < 1e-6
    _recovers(client, cell, nominal_kin, 0)


def test_a_linuxcnc_following_error_stays_the_faults_first_cause(cell: Cell, client: Client) -> None:
    """Issue 36 §1.4: a following error makes LinuxCNC switch the machine off; the driver saw the one, then the other
    (3 of 10 faults read 'the machine was switched off'). 20 times in a row: the fault's text starts with the
    following error; what followed is appended."""
    from std_srvs.srv import Trigger

    if cell.controller != "linuxcnc":
        pytest.skip("LinuxCNC's following error")
    lc = cell.linuxcnc
    _ready(client)
    for k in range(20):
        lc.hal.set_p("drv4-fb.in1", "2.0")  # leg_5's encoder jumps 2 mm: past FERROR (1 mm)
        assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", 5.0)
        time.sleep(0.1)  # LinuxCNC switches off after the trip: both reach the driver
        fault = client.latest["driver"].fault
        lc.hal.set_p("drv4-fb.in1", "0.0")
        assert fault.startswith("LinuxCNC: joint 4 (leg_5) following error"), f"run {k}: {fault}"
        r = client.call(client.trigger["enable"], Trigger.Request())
        assert r.success, r.message
        assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].fault,
                        5.0)


def test_killing_the_planner_mid_motion_stops_the_driver_when_its_queue_runs_dry(
        client: Client, cell: Cell, nominal_kin: Kinematics) -> None:
    """The driver executes what it was handed (validated by the guard) and no more: with the planner
    dead, the motion goes on to the end of the queue (at most queue_ahead + one segment ahead), then
    stops under control with a FAULT that says so."""
    from std_srvs.srv import Trigger

    _ready(client)
    # from mid-stroke (earlier tests leave the platform elsewhere), so that 0.30 m in x is within the stroke
    assert client.call(client.trigger["home"], Trigger.Request()).success
    assert wait_for(lambda: client.latest["driver"].state_name == "ENABLED" and not client.latest["driver"].moving,
                    30.0)
    p0, _ = _current_pose(client, nominal_kin)
    handle = client.send(_goal([p0 + np.array([0.30, 0.0, 0.0])]))  # about 6 s: longer than the queue
    assert handle.accepted
    if not wait_for(lambda: client.latest["driver"].moving, 10.0):
        res = client.wait(handle.get_result_async(), 10.0).result
        raise AssertionError(f"the legs never moved: {res.error_code} {res.error_string}; {client.latest['driver']}")
    time.sleep(0.8)
    planner = next(p for p in cell.procs if p.name == "trajectory_planner")
    planner.proc.send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    planner.proc.wait(5)
    ahead = float(_PLANNER["queue_ahead"]) + float(_PLANNER["segment_duration"])
    assert wait_for(lambda: client.latest["driver"].state_name == "FAULT", ahead + 5.0)
    assert "queue ran dry" in client.latest["driver"].fault
    time.sleep(0.5)
    with client.lock:
        js = [(st, x) for t, st, x in client.joints_stamped if t > t_kill - 0.2]
    stamps = np.array([st for st, _ in js])  # the driver's sample times, not our receive times
    pos = np.array([x for _, x in js])
    k_kill = int(np.searchsorted(stamps, client.wall_to_stamp(t_kill)))
    w = 5  # leg speed over 50 ms windows (5 samples at 100 Hz): well above the encoder noise
    speed = np.abs(pos[w:] - pos[:-w]).max(axis=1) / (stamps[w:] - stamps[:-w])
    moving = np.flatnonzero(speed > 1e-3)
    t_rest = stamps[moving[-1] + w] if moving.size else stamps[k_kill]
    drv = _CELL["/**/joint_driver_sim"]["ros__parameters"]
    v = LIMITS["leg_velocity"]
    t_bound = ahead + v / float(drv["stop_deceleration"]) + 0.1
    assert t_rest - stamps[k_kill] <= t_bound, f"legs still moving {t_rest - stamps[k_kill]:.3f} s after the kill"
    travel = np.abs(pos[-1] - pos[k_kill]).max()
    # at most: the queued (guard-checked) trajectory, then the stopping distance
    bound = v * ahead + v**2 / (2 * float(drv["stop_deceleration"]))
    assert travel < bound, f"{travel * 1e3:.2f} mm after the kill (bound {bound * 1e3:.1f} mm)"


def test_hexapod_cell_starts_reports_and_stops_on_ctrl_c(tmp_path: Any) -> None:
    """Ctrl-C as a terminal sends it: SIGINT to the whole process group (the cell and every node at once, and then
    the cell's own SIGINT to each node). Every node stops, exit 0, and no log holds a traceback (issue 36 §1.7:
    every node's log had a KeyboardInterrupt traceback from inside destroy_node)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str((int(os.environ["ROS_DOMAIN_ID"]) + 50) % 101)
    env["HEXAPOD_LOG_DIR"] = str(tmp_path)
    proc = subprocess.Popen([str(VENV_BIN / "hexapod"), "cell", "--enable", "--console"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env, text=True, cwd=tmp_path, start_new_session=True)
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)

    th = threading.Thread(target=read, daemon=True)
    th.start()
    ok = wait_for(lambda: any("driver: ENABLED" in ln for ln in lines), 40.0)
    os.killpg(proc.pid, signal.SIGINT)
    code = proc.wait(30)
    th.join(5)
    text = "".join(lines)
    assert ok, text
    assert code == 0, text
    assert "all nodes stopped" in text and "non-zero" not in text, text
    assert "servo" in text
    logs = sorted(tmp_path.glob("cell-*/*.log"))
    assert {p.stem for p in logs} >= {"kinematics_server", "workspace_guard", "joint_driver_sim", "trajectory_planner",
                                      "operator_console"}, logs
    for log in logs:
        text = log.read_text(errors="replace")
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, f"{log.name}:\n{text[-3000:]}"

"""workspace_guard over real DDS: services, in-line forwarding, latched safety state, reset."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from conftest import NodeProcess, node_from_config, wait_for

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Pose, PoseStamped, Twist  # noqa: E402
from hexapod_interfaces.msg import SafetyState  # noqa: E402
from hexapod_interfaces.srv import CheckPose, CheckTrajectory, FurthestReachable  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def guard_node(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NodeProcess]:
    yield from node_from_config(tmp_path_factory, "workspace_guard")


@pytest.fixture()
def client(rclpy_node: Any) -> Iterator[tuple[Any, SingleThreadedExecutor]]:
    node = rclpy.create_node(f"guard_test_client_{time.monotonic_ns()}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()


_CLIENTS: dict[tuple[str, str], Any] = {}  # one client per node and service, matched once


def call(client: tuple[Any, SingleThreadedExecutor], srv: Any, name: str, req: Any) -> Any:
    """As the production clients call: matched first; a query that gets no answer is asked again
    (counted by the session); reset and load_geometry are sent once."""
    from hexapod_ros.core.errors import ServiceUnanswered
    from hexapod_ros.nodes.common import call_service

    node, ex = client
    key = (node.get_fully_qualified_name(), name)
    if key not in _CLIENTS:
        _CLIENTS[key] = node.create_client(srv, name)
    cli = _CLIENTS[key]
    try:
        return call_service(node, ex, cli, req, 10.0, idempotent=not name.endswith(("/reset", "/load_geometry")),
                            wait=20.0)
    except ServiceUnanswered as exc:
        raise AssertionError(str(exc)) from None


def pose(z: float, x: float = 0.0) -> Pose:
    p = Pose()
    p.position.x, p.position.z = x, z
    return p


def test_check_pose_services(guard_node: NodeProcess, client: Any) -> None:
    ok = call(client, CheckPose, "/hexapod/guard/check_pose", CheckPose.Request(pose=pose(1.2)))
    assert ok.ok and ok.violations == 0 and ok.margin > 0 and len(ok.leg_lengths) == 6
    bad = call(client, CheckPose, "/hexapod/guard/check_pose", CheckPose.Request(pose=pose(1.6)))
    assert not bad.ok and bad.violations & CheckPose.Response.VIOLATION_STROKE_MAX and bad.margin < 0
    assert len(bad.reasons) == 6 and "stroke" in bad.reasons[0]
    far = call(client, CheckPose, "/hexapod/guard/check_pose", CheckPose.Request(pose=pose(1e300)))
    assert not far.ok and far.violations == CheckPose.Response.VIOLATION_INVALID and far.margin == -math.inf
    nan = pose(math.nan)
    inv = call(client, CheckPose, "/hexapod/guard/check_pose", CheckPose.Request(pose=nan))
    assert not inv.ok and inv.violations == CheckPose.Response.VIOLATION_INVALID and "finite" in inv.reasons[0]


def test_trajectory_and_furthest(guard_node: NodeProcess, client: Any) -> None:
    req = CheckTrajectory.Request(times=[0.1 * k for k in range(50)], poses=[pose(1.18 + 0.01 * k) for k in range(50)])
    res = call(client, CheckTrajectory, "/hexapod/guard/check_trajectory", req)
    assert not res.ok and res.first_violation_index == 29 and 0.5 < res.fraction_executable < 0.6
    assert res.first_violation_time == pytest.approx(2.9)
    res = call(client, CheckTrajectory, "/hexapod/guard/check_trajectory", CheckTrajectory.Request(times=[0.0], poses=[]))
    assert not res.ok and "equal length" in res.message
    fr = FurthestReachable.Request(start=pose(1.18), max_distance=1.0)
    fr.direction.linear.z = 2.0  # normalised by the guard
    out = call(client, FurthestReachable, "/hexapod/guard/furthest_reachable", fr)
    assert out.success and 0.28 < out.distance < 0.30 and abs(out.pose.position.z - 1.18 - out.distance) < 1e-9
    fr.direction.linear.z = 0.0
    out = call(client, FurthestReachable, "/hexapod/guard/furthest_reachable", fr)
    assert not out.success and "direction" in out.message
    assert guard_node.alive()


def test_in_line_forwarding_latch_and_reset(guard_node: NodeProcess, client: Any) -> None:
    node, ex = client
    from hexapod_interfaces.msg import LegSetpoint

    commands: list[LegSetpoint] = []
    diags: list[DiagnosticArray] = []
    node.create_subscription(LegSetpoint, "/hexapod/driver/command", commands.append, 100)
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    pub = node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 100)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    assert wait_for(lambda: pub.get_subscription_count() > 0 and node.count_publishers("/hexapod/driver/command") > 0, 20)

    def send(z: float, k: int) -> None:
        msg = PoseStamped(pose=pose(z))
        msg.header.stamp.sec = k
        pub.publish(msg)
        time.sleep(0.01)

    # the guard reads setpoints best effort: until its reader has matched this writer too, samples
    # can be lost. Probe until one comes back, then count exactly.
    end = time.monotonic() + 10
    while not commands and time.monotonic() < end:
        send(1.15, 0)
    time.sleep(0.2)
    commands.clear()

    def counters() -> tuple[int, int]:
        """(forwarded, refused) from the guard's own counters, in the next /diagnostics (1 Hz) after now:
        not "nothing arrived" on a best-effort reader, which cannot tell a refusal from a lost sample."""
        n0 = len(diags)
        assert wait_for(lambda: len(diags) > n0, 5.0)
        assert wait_for(lambda: len(diags) > n0 + 1, 5.0)  # one published wholly after this call
        kv = {v.key: v.value for st in diags[-1].status if st.name.endswith("guard") or "guard" in st.name
              for v in st.values}
        return int(kv["forwarded"]), int(kv["refused"])

    f0, r0 = counters()
    for k in range(10):  # one motion: 0.5 mm a setpoint (the arbiter refuses a leap as a second stream)
        send(1.15 + 0.0005 * k, k + 1)  # stamps 1..10 s (0 would mean "on arrival")
    assert wait_for(lambda: len(commands) >= 10, 10), len(commands)
    assert len(commands[0].position) == 6 and commands[-1].header.stamp.sec == 10
    send(1.7, 100)  # beyond the stroke: stops the stream
    for k in range(5):
        send(1.2, 200 + k)  # valid, but refused until reset
    f1, r1 = counters()
    assert (f1 - f0, r1 - r0) == (10, 6), (f1 - f0, r1 - r0)
    assert len(commands) == 10

    # a late subscriber still gets the latched state with the reason
    states: list[SafetyState] = []
    late = rclpy.create_node("late_listener")
    late.create_subscription(SafetyState, "/hexapod/guard/safety_state", states.append, LATCHED)
    end = time.monotonic() + 10
    while not states and time.monotonic() < end:
        rclpy.spin_once(late, timeout_sec=0.1)
    late.destroy_node()
    assert states and not states[-1].forwarding and "stroke" in states[-1].reason
    assert states[-1].refused_pose.position.z == pytest.approx(1.7) and states[-1].refused_count >= 1
    assert wait_for(lambda: any(s.level == DiagnosticStatus.ERROR for d in diags for s in d.status), 5)

    res = call(client, Trigger, "/hexapod/guard/reset", Trigger.Request())
    assert res.success and "forwarding" in res.message
    send(1.2, 300)
    assert wait_for(lambda: len(commands) == 11 and commands[-1].header.stamp.sec == 300, 10)
    assert guard_node.alive()


def test_hostile_geometry_files_are_refused_and_the_guard_keeps_its_limits(guard_node: NodeProcess, client: Any,
                                                                           tmp_path: Any) -> None:
    """Issue 12 §2: load_geometry and set_parameters with bad files answer with the reason; the guard
    keeps running with the geometry it had (a dead guard is a driver fault in a running cell)."""
    from hexapod_interfaces.srv import LoadGeometry
    from hostile_files import ENDLESS, rss_mb, write_hostile_geometries
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    rss0 = 0.0  # the node's memory once it answers (its first answer), the baseline
    for name, path in write_hostile_geometries(tmp_path / "hostile").items():
        t0 = time.monotonic()
        resp = call(client, LoadGeometry, "/hexapod/guard/load_geometry", LoadGeometry.Request(path=str(path)))
        assert not resp.success and resp.message, name
        # issue 25 §5: a one-line refusal; the files that never end, within a second of the call
        assert "\n" not in resp.message, (name, resp.message)
        assert name not in ENDLESS or time.monotonic() - t0 < 1.0, (name, time.monotonic() - t0)
        rss0 = rss0 or rss_mb(guard_node.proc.pid)
        prm = ParameterMsg(name="geometry_file",
                           value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(path)))
        res = call(client, SetParameters, "/workspace_guard/set_parameters", SetParameters.Request(parameters=[prm]))
        assert not res.results[0].successful and res.results[0].reason, name
    ok = call(client, CheckPose, "/hexapod/guard/check_pose", CheckPose.Request(pose=pose(1.2)))
    assert ok.ok, ok.reasons
    assert rss_mb(guard_node.proc.pid) - rss0 < 200.0  # no expansion, no endless read
    assert guard_node.proc.poll() is None


def test_a_reload_never_mixes_geometries_and_waits_for_the_stream_to_rest(guard_node: NodeProcess, client: Any,
                                                                         rclpy_node: Any) -> None:
    """Issue 12 §1: a constant pose streamed at 100 Hz while load_geometry alternates every 30 ms
    between the nominal and the calibrated geometry. Every forwarded command is the one geometry's
    conversion of the pose (checked against IK computed here for both), within that geometry's
    stroke, and no reload is accepted while setpoints flow; once the stream rests, one is."""
    from hexapod_interfaces.srv import LoadGeometry
    from hostile_files import CALIBRATED

    from conftest import CONFIG
    from hexapod_ros.core.model.calibrated_model import load_calibrated
    from hexapod_ros.core.model.kinematics import Kinematics

    node, ex = client
    srv_node = rclpy.create_node(f"guard_reload_client_{time.monotonic_ns()}")
    srv_ex = SingleThreadedExecutor()
    srv_ex.add_node(srv_node)
    srv_client = (srv_node, srv_ex)
    assert call(srv_client, Trigger, "/hexapod/guard/reset", Trigger.Request()).success
    nominal, cal = load_calibrated(CONFIG / "moog_5000e.yaml"), load_calibrated(CALIBRATED)
    z = 1.2
    expected = {}
    for name, m in (("nominal", nominal), ("calibrated", cal)):
        kin = Kinematics(m.geometry)
        real = np.linalg.norm(np.array([0.0, 0.0, z]) + m.geometry.platform_joints - m.geometry.base_joints, axis=1)
        np.testing.assert_allclose(real, kin.leg_lengths(np.array([[0.0, 0.0, z]]), np.eye(3)[None])[0], atol=1e-12)
        assert np.all((real > m.geometry.stroke_min) & (real < m.geometry.stroke_max))
        expected[name] = (m.actuators.command(real), m.geometry)
    assert np.max(np.abs(expected["nominal"][0] - expected["calibrated"][0])) > 1e-4  # the two differ visibly

    from hexapod_interfaces.msg import LegSetpoint

    commands: list[LegSetpoint] = []
    node.create_subscription(LegSetpoint, "/hexapod/driver/command", commands.append, 1000)
    pub = node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 100)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    assert wait_for(lambda: pub.get_subscription_count() > 0 and node.count_publishers("/hexapod/driver/command") > 0, 20)
    stop = threading.Event()

    def stream() -> None:
        k = 0
        while not stop.is_set():
            msg = PoseStamped(pose=pose(z))
            now = time.time()
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(now), int((now % 1) * 1e9)
            pub.publish(msg)
            k += 1
            time.sleep(0.01)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        assert wait_for(lambda: len(commands) > 0, 10)
        accepted, refused = 0, 0
        end = time.monotonic() + 4.0
        k = 0
        while time.monotonic() < end:
            path = CALIBRATED if k % 2 == 0 else CONFIG / "moog_5000e.yaml"
            resp = call(srv_client, LoadGeometry, "/hexapod/guard/load_geometry", LoadGeometry.Request(path=str(path)))
            if resp.success:
                accepted += 1
            else:
                refused += 1
                assert "in flight" in resp.message, resp.message
            k += 1
            time.sleep(0.03)
    finally:
        stop.set()
        streamer.join(5)
    time.sleep(0.3)
    assert accepted == 0 and refused > 50, (accepted, refused)
    n_cmd = len(commands)
    assert n_cmd > 200, n_cmd
    used = set()
    for c in commands:
        pos = np.array(c.position)
        which = [n for n, (cmd, _g) in expected.items() if np.max(np.abs(pos - cmd)) < 1e-9]
        assert len(which) == 1, f"command {pos.tolist()} is neither geometry's conversion of the pose"
        used.add(which[0])
    assert len(used) == 1, used
    # at rest (no setpoint due), a reload goes through; then back to the nominal geometry
    time.sleep(0.6)
    resp = call(srv_client, LoadGeometry, "/hexapod/guard/load_geometry", LoadGeometry.Request(path=str(CALIBRATED)))
    assert resp.success, resp.message
    from rcl_interfaces.srv import GetParameters  # issue 28 §2: the parameter names the geometry in force

    got = call(srv_client, GetParameters, "/workspace_guard/get_parameters", GetParameters.Request(names=["geometry_file"]))
    assert got.values[0].string_value == str(CALIBRATED), got
    back = call(srv_client, LoadGeometry, "/hexapod/guard/load_geometry",
                LoadGeometry.Request(path=str(CONFIG / "moog_5000e.yaml")))
    assert back.success, back.message
    srv_ex.shutdown()
    srv_node.destroy_node()


@pytest.mark.parametrize("tier", ["base_angle", "platform_angle", "clearance", "sigma_min"])
def test_every_tier_over_dds_near_its_threshold(guard_node: NodeProcess, client: Any, tmp_path: Any, kin: Any,
                                               tier: str) -> None:
    """Issue 12 §10 over DDS: the guard node set to the tier's limit (and, for leg interference, a
    geometry where it binds), answering CheckPose for poses bisected onto the threshold (within 1e-9)
    from both sides, judged by the plain-loop oracle: no false accept, no false reject."""
    from guard_oracle import threshold_case
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from hexapod_ros.core.model.geometry import save_geometry
    from hexapod_ros.core.model.orientation import matrix_to_quaternion

    case = threshold_case(kin, tier, {"base_angle": 11, "platform_angle": 12, "clearance": 13, "sigma_min": 14}[tier],
                          n_poses=2000, n_pairs=15)
    geom = ""
    if tier == "clearance":
        geom = str(tmp_path / "crossing.yaml")
        save_geometry(case["kin"].geometry, geom, unit="m")
    limits = {"base_joint_half_angle": math.radians(89.0), "platform_joint_half_angle": math.radians(89.0),
              "leg_diameter": 0.0, "min_singular_value": 0.0}
    limits[{"base_angle": "base_joint_half_angle", "platform_angle": "platform_joint_half_angle",
            "clearance": "leg_diameter", "sigma_min": "min_singular_value"}[tier]] = case["limit"]

    def set_params(values: dict[str, Any]) -> None:
        prms = [ParameterMsg(name=k, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v))
                for k, v in values.items() if k != "geometry_file"]
        if "geometry_file" in values:
            prms.append(ParameterMsg(name="geometry_file", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value=values["geometry_file"])))
        res = call(client, SetParameters, "/workspace_guard/set_parameters", SetParameters.Request(parameters=prms))
        assert all(r.successful for r in res.results), [r.reason for r in res.results]

    bit = {"base_angle": CheckPose.Response.VIOLATION_BASE_JOINT_ANGLE,
           "platform_angle": CheckPose.Response.VIOLATION_PLATFORM_JOINT_ANGLE,
           "clearance": CheckPose.Response.VIOLATION_LEG_INTERFERENCE,
           "sigma_min": CheckPose.Response.VIOLATION_SINGULARITY}[tier]
    time.sleep(0.6)  # nothing of an earlier test in flight: the geometry may change
    set_params({**limits, "geometry_file": geom})
    fa = fr = 0
    try:
        for inner, outer in case["pairs"]:
            for (p, r), outside in ((inner, False), (outer, True)):
                req = CheckPose.Request()
                req.pose.position.x, req.pose.position.y, req.pose.position.z = (float(v) for v in p)
                q = matrix_to_quaternion(r)
                (req.pose.orientation.x, req.pose.orientation.y, req.pose.orientation.z,
                 req.pose.orientation.w) = (float(v) for v in q)
                got = bool(call(client, CheckPose, "/hexapod/guard/check_pose", req).violations & bit)
                fa += int(outside and not got)
                fr += int(got and not outside)
    finally:
        set_params({"base_joint_half_angle": math.radians(40.0), "platform_joint_half_angle": math.radians(40.0),
                    "leg_diameter": 0.15, "min_singular_value": 0.05, "geometry_file": ""})
    print(f"{tier} over DDS: {len(case['pairs'])} threshold pairs, false accepts {fa}, false rejects {fr}")
    assert len(case["pairs"]) >= 10 and fa == 0 and fr == 0


def test_a_segment_waits_for_the_drivers_subscription_and_is_dropped_without_one(guard_node: NodeProcess,
                                                                                  client: Any) -> None:
    """A checked segment published by the guard before a driver's subscription has matched would reach
    nobody (the trajectory topic is volatile): the guard holds it until a driver subscribes (a driver on
    another host is discovered seconds late), and drops it, counted and without latching, when none does
    within driver_connect_timeout."""
    from hexapod_interfaces.msg import LegTrajectorySegment, PoseTrajectorySegment
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    node, ex = client
    diags: list[DiagnosticArray] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(PoseTrajectorySegment, "/hexapod/planner/trajectory", reliable)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    assert wait_for(lambda: pub.get_subscription_count() > 0, 20)
    assert node.count_subscribers("/hexapod/driver/trajectory") == 0

    def set_timeout(v: float) -> Any:
        prm = ParameterMsg(name="driver_connect_timeout",
                           value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v))
        return call(client, SetParameters, "/workspace_guard/set_parameters",
                    SetParameters.Request(parameters=[prm])).results[0]

    def segment(tid: int) -> PoseTrajectorySegment:
        msg = PoseTrajectorySegment(trajectory_id=tid, sequence=0, last=True)
        msg.poses = [pose(1.18), pose(1.1801)]
        for q in msg.poses:
            q.orientation.w = 1.0
        msg.twists = [Twist(), Twist()]
        msg.time_from_start = [0.0, 0.01]
        return msg

    def undelivered() -> int:
        n0 = len(diags)
        assert wait_for(lambda: len(diags) > n0 + 1, 5.0)
        kv = {v.key: v.value for st in diags[-1].status if "guard" in st.name for v in st.values}
        return int(kv["segments_undelivered"])

    bad = set_timeout(-1.0)
    assert not bad.successful and "driver_connect_timeout" in bad.reason
    assert set_timeout(0.5).successful
    try:
        u0 = undelivered()
        pub.publish(segment(7001))  # nobody ever subscribes: dropped after 0.5 s, counted, not latched
        assert wait_for(lambda: undelivered() == u0 + 1, 10)
        assert set_timeout(5.0).successful
        got: list[LegTrajectorySegment] = []
        pub.publish(segment(7002))  # a driver subscribes a second later: it still gets the segment
        time.sleep(1.0)
        drv = rclpy.create_node(f"late_driver_{time.monotonic_ns()}")
        drv.create_subscription(LegTrajectorySegment, "/hexapod/driver/trajectory", got.append, reliable)
        try:
            end = time.monotonic() + 15
            while not got and time.monotonic() < end:
                rclpy.spin_once(drv, timeout_sec=0.1)
        finally:
            drv.destroy_node()
        assert [m.trajectory_id for m in got] == [7002], [m.trajectory_id for m in got]
        assert len(got[0].trajectory.points) == 2
        assert undelivered() == u0 + 1
        states: list[SafetyState] = []
        late = rclpy.create_node(f"state_listener_{time.monotonic_ns()}")
        late.create_subscription(SafetyState, "/hexapod/guard/safety_state", states.append, LATCHED)
        end = time.monotonic() + 10
        while not states and time.monotonic() < end:
            rclpy.spin_once(late, timeout_sec=0.1)
        late.destroy_node()
        assert states and states[-1].forwarding, states[-1].reason if states else "no state"
    finally:
        set_timeout(5.0)
    assert guard_node.alive()

"""kinematics_server over real DDS: its own process, a plain rclpy client, good and bad requests."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG, DATA, NodeProcess, call_service, node_from_config, wait_for
from hexapod_ros.core.model.kinematics import FKStatus, Kinematics, pose_from_tt
from hexapod_ros.core.model.orientation import matrix_to_quaternion, quaternion_to_matrix, rotation_angle_between

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped  # noqa: E402
from hexapod_interfaces.srv import LoadGeometry, SolveFK, SolveIK  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NodeProcess]:
    yield from node_from_config(tmp_path_factory, "kinematics_server")


def call(node: Any, srv_type: Any, name: str, req: Any, timeout: float = 10.0) -> Any:
    cli = node.create_client(srv_type, name)
    try:
        return call_service(node, cli, req, timeout)
    finally:
        node.destroy_client(cli)


def ik_request(p: np.ndarray, r: np.ndarray) -> Any:
    req = SolveIK.Request()
    req.pose.position.x, req.pose.position.y, req.pose.position.z = (float(v) for v in p)
    q = matrix_to_quaternion(r)
    req.pose.orientation.x, req.pose.orientation.y, req.pose.orientation.z, req.pose.orientation.w = (float(v) for v in q)
    return req


def test_solve_ik_and_fk(server: NodeProcess, rclpy_node: Any, kin: Kinematics) -> None:
    p, r = pose_from_tt(0.04, -0.03, 1.22, 0.6, 0.12, -0.05)
    resp = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", ik_request(p[0], r[0]))
    assert resp.valid and resp.reachable and resp.message == ""
    np.testing.assert_allclose(resp.leg_lengths, kin.leg_lengths(p, r)[0], atol=1e-12)
    np.testing.assert_allclose(np.reshape(resp.jacobian, (6, 6)), kin.jacobian(p, r)[0], atol=1e-12)
    assert resp.jacobian_det_sign == kin.home_det_sign
    assert resp.condition_number > 1.0 and resp.min_singular_value > 0.0
    assert resp.tilt == pytest.approx(0.12, abs=1e-12) and resp.azimuth == pytest.approx(0.6, abs=1e-12)

    req = SolveFK.Request()
    req.leg_lengths = list(resp.leg_lengths)
    fk = call(rclpy_node, SolveFK, "/hexapod/kinematics/solve_fk", req)
    assert fk.success and fk.status == FKStatus.CONVERGED and fk.residual <= 1e-12 and fk.iterations >= 1
    got = np.array([fk.pose.position.x, fk.pose.position.y, fk.pose.position.z])
    assert np.max(np.abs(got - p[0])) < 1e-9
    q = [fk.pose.orientation.x, fk.pose.orientation.y, fk.pose.orientation.z, fk.pose.orientation.w]
    assert rotation_angle_between(quaternion_to_matrix(q), r[0]) < 1e-9


def test_bad_requests_answered_and_node_keeps_serving(server: NodeProcess, rclpy_node: Any) -> None:
    req = SolveIK.Request()
    req.pose.position.z = math.nan
    resp = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req)
    assert not resp.valid and "pose.position must be finite" in resp.message

    req = SolveIK.Request()
    req.pose.position.z = 1.2
    req.pose.orientation.w = 0.0  # zero quaternion
    resp = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req)
    assert not resp.valid and "unit quaternion" in resp.message

    req = SolveIK.Request()
    req.pose.position.z = 0.5  # unreachable: every leg below its min stroke
    resp = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req)
    assert resp.valid and not resp.reachable and len(resp.violations) == 6
    assert all(s == SolveIK.Response.STATUS_BELOW_MIN_STROKE for s in resp.leg_status)

    fk_req = SolveFK.Request()
    fk_req.leg_lengths = [1.4, 1.4, math.nan, 1.4, 1.4, 1.4]
    fk = call(rclpy_node, SolveFK, "/hexapod/kinematics/solve_fk", fk_req)
    assert not fk.success and fk.status == SolveFK.Response.STATUS_INVALID_INPUT and "leg_3" in fk.message

    fk_req.leg_lengths = [1.4, 1.4, 1.9, 1.4, 1.4, 1.4]
    fk = call(rclpy_node, SolveFK, "/hexapod/kinematics/solve_fk", fk_req)
    assert not fk.success and fk.status == SolveFK.Response.STATUS_OUTSIDE_STROKE and "leg_3" in fk.message

    fk_req.leg_lengths = [1.4] * 6
    fk_req.use_seed = True
    fk_req.seed.orientation.w = 0.0
    fk = call(rclpy_node, SolveFK, "/hexapod/kinematics/solve_fk", fk_req)
    assert not fk.success and "seed.orientation" in fk.message
    assert server.alive()

    req = SolveIK.Request()
    req.pose.position.z = 1.2
    assert call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req).reachable


def test_joint_states_to_platform_pose(server: NodeProcess, kin: Kinematics) -> None:
    """100 joint states in (any joint order, after a miswired one) -> 100 FK poses out."""
    import threading

    from rclpy.executors import SingleThreadedExecutor

    from hexapod_ros.core.model.orientation import tt_to_matrix

    node = rclpy.create_node("test_joint_state_stream")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    poses: list[PoseStamped] = []
    node.create_subscription(PoseStamped, "/hexapod/platform_pose", poses.append, 200)
    pub = node.create_publisher(JointState, "/hexapod/joint_states", 200)
    spinner.start()
    try:
        assert wait_for(lambda: pub.get_subscription_count() > 0 and node.count_publishers("/hexapod/platform_pose") > 0,
                        20.0)
        t = np.linspace(0.0, 1.0, 100)
        p = kin.home_position + np.column_stack([0.05 * np.sin(2 * np.pi * t), 0.02 * t, 0.03 * t])
        r = tt_to_matrix(0.3 + t, 0.05 * t, 0.02 * t)
        lengths = kin.leg_lengths(p, r)
        pub.publish(JointState(name=["a", "b"], position=[1.0, 2.0]))  # miswired: ignored, node stays up
        order = [5, 4, 3, 2, 1, 0]  # joint order in the message is free
        for k in range(len(t)):
            msg = JointState()
            msg.header.stamp.sec = 1000 + k
            msg.name = [f"leg_{i + 1}" for i in order]
            msg.position = [float(lengths[k, i]) for i in order]
            pub.publish(msg)
            time.sleep(0.005)
        assert wait_for(lambda: len(poses) >= 100, 10.0), f"received {len(poses)} poses\n{server.log()}"
        for msg in poses:
            k = msg.header.stamp.sec - 1000
            got = np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
            assert np.max(np.abs(got - p[k])) < 1e-9
            assert msg.header.frame_id == "hexapod_base"
        assert "ignored joint state" in server.log() and server.alive()
    finally:
        executor.shutdown(timeout_sec=2.0)
        spinner.join(5.0)
        node.destroy_node()


def set_param(node: Any, name: str, value: str) -> Any:
    prm = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
    return call(node, SetParameters, "/kinematics_server/set_parameters", SetParameters.Request(parameters=[prm]))


def test_load_geometry_at_run_time(server: NodeProcess, rclpy_node: Any, tmp_path: Path) -> None:
    from rcl_interfaces.srv import GetParameters

    bad = call(rclpy_node, LoadGeometry, "/hexapod/kinematics/load_geometry",
               LoadGeometry.Request(path=str(DATA / "table1_as_printed.yaml")))
    assert not bad.success and "cannot be assembled" in bad.message
    got = call(rclpy_node, GetParameters, "/kinematics_server/get_parameters", GetParameters.Request(names=["geometry_file"]))
    assert "table1_as_printed" not in got.values[0].string_value
    assert bad.geometry_name.startswith("MOOG FCS 5000E nominal")
    res = set_param(rclpy_node, "geometry_file", str(DATA / "table1_as_printed.yaml"))
    assert not res.results[0].successful and "cannot be assembled" in res.results[0].reason

    # a displaced geometry (leg_3 base joint 2 mm off) is accepted and used
    text = (CONFIG / "moog_5000e.yaml").read_text().replace("leg_3: [  643.382,  860.298, 0.0]",
                                                           "leg_3: [  645.382,  860.298, 0.0]")
    assert "645.382" in text
    moved = tmp_path / "moved.yaml"
    moved.write_text(text)
    ok = call(rclpy_node, LoadGeometry, "/hexapod/kinematics/load_geometry", LoadGeometry.Request(path=str(moved)))
    assert ok.success and ok.geometry_file == str(moved.resolve())
    # issue 28 §2: after the service, the parameter names the geometry in force (and a refused file changed nothing)
    got = call(rclpy_node, GetParameters, "/kinematics_server/get_parameters", GetParameters.Request(names=["geometry_file"]))
    assert got.values[0].string_value == str(moved), got
    req = SolveIK.Request()
    req.pose.position.z = 1.2
    l_moved = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req).leg_lengths
    assert set_param(rclpy_node, "geometry_file", "").results[0].successful  # back to nominal
    l_nom = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req).leg_lengths
    assert abs(l_moved[2] - l_nom[2]) > 1e-4 and abs(l_moved[0] - l_nom[0]) < 1e-12


def test_a_calibrated_geometry_applies_its_actuator_corrections(server: NodeProcess, rclpy_node: Any) -> None:
    """Leg lengths on the interface are actuator lengths: IK answers what to command, FK takes what
    the encoders say; the kinematics between them work on the real joint-centre distances."""
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    path = Path(__file__).resolve().parent.parent / "bags" / "sample-campaign-calibrated.yaml"
    cal = load_calibrated(path)
    kin_cal = Kinematics(cal.geometry)
    ok = call(rclpy_node, LoadGeometry, "/hexapod/kinematics/load_geometry", LoadGeometry.Request(path=str(path)))
    try:
        assert ok.success, ok.message
        p, r = pose_from_tt(0.03, 0.02, 1.20, 0.4, 0.08, 0.02)
        resp = call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", ik_request(p[0], r[0]))
        real = kin_cal.leg_lengths(p, r)[0]
        np.testing.assert_allclose(resp.leg_lengths, cal.actuators.command(real), atol=1e-12)
        assert np.max(np.abs(np.array(resp.leg_lengths) - real)) > 1e-3  # the corrections are millimetres
        req = SolveFK.Request()
        req.leg_lengths = list(resp.leg_lengths)
        fk = call(rclpy_node, SolveFK, "/hexapod/kinematics/solve_fk", req)
        got = np.array([fk.pose.position.x, fk.pose.position.y, fk.pose.position.z])
        assert fk.success and np.max(np.abs(got - p[0])) < 1e-9
    finally:
        assert set_param(rclpy_node, "geometry_file", "").results[0].successful


def test_hostile_geometry_files_are_refused_and_the_server_keeps_serving(server: NodeProcess, rclpy_node: Any,
                                                                         tmp_path: Path) -> None:
    """Issue 12 §2: a binary file, a word where a number stands, a list where a mapping stands... each
    answered with the reason (load_geometry and set_parameters alike); the old geometry stays."""
    from hostile_files import ENDLESS, rss_mb, write_hostile_geometries

    rss0 = 0.0  # the node's memory once it answers (its first answer), the baseline
    for name, path in write_hostile_geometries(tmp_path / "hostile").items():
        t0 = time.monotonic()
        resp = call(rclpy_node, LoadGeometry, "/hexapod/kinematics/load_geometry", LoadGeometry.Request(path=str(path)))
        assert not resp.success and resp.message, name
        # issue 25 §5: a one-line refusal; the files that never end, within a second of the call
        assert "\n" not in resp.message, (name, resp.message)
        assert name not in ENDLESS or time.monotonic() - t0 < 1.0, (name, time.monotonic() - t0)
        rss0 = rss0 or rss_mb(server.proc.pid)
        assert resp.geometry_name.startswith("MOOG FCS 5000E nominal"), name
        res = set_param(rclpy_node, "geometry_file", str(path))
        assert not res.results[0].successful and res.results[0].reason, name
    req = SolveIK.Request()
    req.pose.position.z = 1.2
    assert call(rclpy_node, SolveIK, "/hexapod/kinematics/solve_ik", req).reachable
    assert rss_mb(server.proc.pid) - rss0 < 200.0  # no expansion, no endless read
    assert server.proc.poll() is None


@pytest.mark.parametrize(("clients", "per_client"), [(4, 10), (4, 200)])
def test_a_burst_of_requests_is_answered_every_one(server: NodeProcess, rclpy_node: Any, kin: Kinematics, clients: int,
                                                   per_client: int) -> None:
    """Issue 12 §5: with rclpy's default service depth of 10 the eleventh waiting request was dropped.
    Every request of 4 clients sent at once gets its own answer (checked against IK of its own pose).
    The servers keep 1000 requests; the clients use the same deep QoS (service_qos): every client of a
    service receives every answer on the reply topic and keeps the ones addressed to it, so a client of
    depth 10 loses its own answers under the others' (measured here: 14 of 40 answered)."""
    from rclpy.executors import SingleThreadedExecutor

    from hexapod_ros.nodes.common import service_qos

    ex = SingleThreadedExecutor()
    nodes, pending = [], []
    try:
        for c in range(clients):
            node = rclpy.create_node(f"burst_client_{c}_{time.monotonic_ns()}")
            ex.add_node(node)
            nodes.append(node)
            cli = node.create_client(SolveIK, "/hexapod/kinematics/solve_ik", qos_profile=service_qos())
            assert cli.wait_for_service(timeout_sec=20.0)
            # the first answer after discovery can be lost on its way back (the server's reply writer
            # not yet matched with this client): one warm-up call per client, counted, not part of the burst
            warm = cli.call_async(SolveIK.Request())
            ex.spin_until_future_complete(warm, timeout_sec=5.0)
            pending.append((c, cli))
        futures = []
        for c, cli in pending:
            for k in range(per_client):
                p, r = pose_from_tt(0.001 * k, -0.001 * c, 1.2, 0.0, 0.0, 0.0)
                futures.append((p, r, cli.call_async(ik_request(p[0], r[0]))))
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and not all(f.done() for _, _, f in futures):
            ex.spin_once(timeout_sec=0.1)
        answered = [(p, r, f.result()) for p, r, f in futures if f.done()]
        lost = [k for k, (_, _, f) in enumerate(futures) if not f.done()]
        assert len(answered) == clients * per_client, f"{len(answered)} of {clients * per_client} answered; lost {lost}"
        for p, r, resp in answered:
            np.testing.assert_allclose(resp.leg_lengths, kin.leg_lengths(p, r)[0], atol=1e-12)
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()

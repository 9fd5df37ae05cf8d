"""joint_driver_sim and tracker_ingester as lifecycle nodes: nothing but the lifecycle and parameter
services before configure, entities from configure, data only while active, entities gone after
cleanup; autostart drives the same transitions from outside the constructor."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from conftest import CONFIG, call_service, wait_for
from hexapod_ros.cli.cell import Cell

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)


def _transition(node: Any, name: str, transition: int) -> bool:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    from hexapod_ros.nodes.common import service_qos

    cli = node.create_client(ChangeState, f"/{name}/change_state", qos_profile=service_qos())
    r = call_service(node, cli, ChangeState.Request(transition=Transition(id=transition)), 20.0, idempotent=False)
    node.destroy_client(cli)
    return bool(r.success)


def _label(node: Any, name: str) -> str:
    from lifecycle_msgs.srv import GetState

    from hexapod_ros.nodes.common import service_qos

    cli = node.create_client(GetState, f"/{name}/get_state", qos_profile=service_qos())
    r = call_service(node, cli, GetState.Request(), 10.0)
    node.destroy_client(cli)
    return str(r.current_state.label)


#: the two processes' nodes: each node and its lanes (a lane is a node of its own, named after its node:
#: joint_driver_sim_stream, tracker_ingester_measure, tracker_ingester_import)
PROCESSES = ("joint_driver_sim", "tracker_ingester")


def _services(node: Any, prefix: str) -> set[str]:
    """Services under `prefix` served by the two processes' nodes and lanes (a client of the same name, of
    this session's other tests, is not a server)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    missing = _rclpy.NodeNameNonExistentError

    names: set[str] = set()
    servers = {n for n, ns in node.get_node_names_and_namespaces() if ns == "/" and n.startswith(PROCESSES)}
    for server in servers:
        try:
            names |= {n for n, _ in node.get_service_names_and_types_by_node(server, "/") if n.startswith(prefix)}
        except missing:  # not (yet, or no longer) in the graph
            continue
    return names


def _received(node: Any, msgs: list[Any], seconds: float) -> int:
    import rclpy

    n0 = len(msgs)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
    return len(msgs) - n0


def test_the_driver_and_the_tracker_follow_their_lifecycle(tmp_path: Path, rclpy_node: Any) -> None:
    from hexapod_interfaces.msg import DriverState
    from hexapod_interfaces.srv import Measure
    from lifecycle_msgs.msg import Transition
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from hexapod_ros.nodes.common import service_qos

    off = ["-p", "autostart:=false"]
    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "lc", nodes=("joint_driver_sim", "tracker_ingester"),
              extra_args={"joint_driver_sim": off, "tracker_ingester": off}):
        node = rclpy_node
        joints: list[Any] = []
        states: list[Any] = []
        sub_js = node.create_subscription(JointState, "/hexapod/joint_states", joints.append, 100)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        sub_st = node.create_subscription(DriverState, "/hexapod/driver/state", states.append, latched)
        for name in ("joint_driver_sim", "tracker_ingester"):
            assert wait_for(lambda n=name: f"/{n}/change_state" in _services(node, f"/{n}/"), 30.0)
            assert _label(node, name) == "unconfigured"
        time.sleep(0.5)
        # unconfigured: none of the nodes' own services or topics
        assert not _services(node, "/hexapod/driver/") and not _services(node, "/tracker/")
        assert node.count_publishers("/hexapod/joint_states") == 0 and node.count_publishers("/hexapod/driver/state") == 0

        for name in ("joint_driver_sim", "tracker_ingester"):
            assert _transition(node, name, Transition.TRANSITION_CONFIGURE)
            assert _label(node, name) == "inactive"
        assert wait_for(lambda: {"/hexapod/driver/enable", "/hexapod/driver/home"} <= _services(node, "/hexapod/driver/")
                        and "/tracker/measure" in _services(node, "/tracker/"), 20.0)
        assert wait_for(lambda: (_received(node, states, 0.1), bool(states) and states[-1].lifecycle_state == "inactive")[1],
                        10.0)
        assert _received(node, joints, 1.0) == 0  # a lifecycle publisher is silent while inactive
        cli = node.create_client(Measure, "/tracker/measure", qos_profile=service_qos())
        r = call_service(node, cli, Measure.Request(names=["nest_1"]), 10.0)
        assert not r.success and "not active" in r.message, r.message

        for name in ("joint_driver_sim", "tracker_ingester"):
            assert _transition(node, name, Transition.TRANSITION_ACTIVATE)
            assert _label(node, name) == "active"
        assert _received(node, joints, 1.0) > 40  # 100 Hz once active
        assert wait_for(lambda: (_received(node, states, 0.1), states[-1].lifecycle_state == "active")[1], 10.0)
        r = call_service(node, cli, Measure.Request(names=["nest_1"]), 10.0)
        assert r.success, r.message

        assert _transition(node, "joint_driver_sim", Transition.TRANSITION_DEACTIVATE)
        _received(node, joints, 0.3)
        assert _received(node, joints, 1.0) == 0
        node.destroy_client(cli)
        for name in ("joint_driver_sim", "tracker_ingester"):
            if name == "tracker_ingester":
                assert _transition(node, name, Transition.TRANSITION_DEACTIVATE)
            assert _transition(node, name, Transition.TRANSITION_CLEANUP)
            assert _label(node, name) == "unconfigured"
        assert wait_for(lambda: not _services(node, "/hexapod/driver/") and not _services(node, "/tracker/"), 20.0), \
            (_services(node, "/hexapod/driver/"), _services(node, "/tracker/"))
        # and again: a cleaned-up node configures anew
        assert _transition(node, "joint_driver_sim", Transition.TRANSITION_CONFIGURE)
        assert _transition(node, "joint_driver_sim", Transition.TRANSITION_ACTIVATE)
        assert _received(node, joints, 1.0) > 40
        node.destroy_subscription(sub_js)
        node.destroy_subscription(sub_st)


def test_the_driver_takes_new_gains_and_limits_at_rest_and_refuses_them_while_moving(tmp_path: Path,
                                                                                      rclpy_node: Any) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters
    from std_srvs.srv import Trigger

    from hexapod_ros.nodes.common import service_qos

    def value(v: float) -> ParameterValue:
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(v))

    def set_param(name: str, v: float) -> Any:
        req = SetParameters.Request(parameters=[Parameter(name=name, value=value(v))])
        return call_service(node, setp, req, 10.0).results[0]

    off_mid = "[1.40, 1.38, 1.42, 1.39, 1.41, 1.40]"
    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "gains", nodes=("joint_driver_sim",),
              extra_args={"joint_driver_sim": ["-p", f"initial_lengths:={off_mid}"]}):
        node = rclpy_node
        setp = node.create_client(SetParameters, "/joint_driver_sim/set_parameters", qos_profile=service_qos())
        getp = node.create_client(GetParameters, "/joint_driver_sim/get_parameters", qos_profile=service_qos())
        trig = {n: node.create_client(Trigger, f"/hexapod/driver/{n}", qos_profile=service_qos()) for n in ("enable", "home")}
        assert call_service(node, trig["enable"], Trigger.Request(), 20.0).success
        r = set_param("actuator.position_gain", 60.0)
        assert r.successful, r.reason
        got = call_service(node, getp, GetParameters.Request(names=["actuator.position_gain"]), 10.0)
        assert got.values[0].double_value == 60.0
        assert not set_param("actuator.position_gain", 5000.0).successful  # outside its range [1, 1000] 1/s
        r = set_param("servo_rate", 2000.0)
        assert not r.successful and "configure" in r.reason, r.reason
        assert set_param("stop_deceleration", 1.5).successful
        home = call_service(node, trig["home"], Trigger.Request(), 10.0, idempotent=False)
        assert home.success, home.message
        time.sleep(0.2)  # homing 20 mm at 0.05 m/s: the legs move for about half a second
        r = set_param("actuator.velocity_bandwidth", 40.0)
        assert not r.successful and "move" in r.reason, r.reason
        assert wait_for(lambda: set_param("actuator.velocity_bandwidth", 40.0).successful, 10.0)  # at rest again
        for c in (setp, getp, *trig.values()):
            node.destroy_client(c)


def test_ctrl_c_while_a_node_is_being_built_is_a_clean_exit(tmp_path: Path) -> None:
    """`hexapod cell` stopped while a slow node is still in its constructor or configure (seen once under the
    whole suite's load: workspace_guard exited 1 with a KeyboardInterrupt traceback): the node says so and
    exits 0. The real signal, into run_node's real start-up, with a factory that takes its time."""
    import signal
    import subprocess
    import sys

    from conftest import node_env

    script = ("import time\nfrom hexapod_ros.nodes.common import run_node\n"
              "def build():\n    print('building', flush=True)\n    time.sleep(60)\n"
              "raise SystemExit(run_node(build, 'probe_node'))\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=node_env(), cwd=tmp_path)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "building"
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "probe_node: interrupted while starting" in err and "Traceback" not in err, err

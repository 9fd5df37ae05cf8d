"""Each driver declares its own parameters (issue 38 §1): joint_driver_linuxcnc takes none of the simulated drives'
(`actuator.*`, servo_rate, batch_period, ...): given at start-up they are refused by name when it configures, set at
run time they are refused as undeclared, never a traceback; joint_driver_sim keeps them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from conftest import VENV_BIN, NodeProcess, call_service, wait_for

pytestmark = pytest.mark.node


def _set(node: Any, target: str, name: str, value: float) -> Any:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    cli = node.create_client(SetParameters, f"/{target}/set_parameters")
    req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    return call_service(node, cli, req, timeout=20.0, idempotent=False).results[0]


def test_the_linuxcnc_driver_refuses_the_simulated_drives_parameters_by_name(tmp_path: Path, rclpy_node: Any) -> None:
    proc = NodeProcess([str(VENV_BIN / "joint_driver_linuxcnc"), "--ros-args", "-p", "actuator.position_gain:=50.0",
                        "-p", "servo_rate:=2000.0"], tmp_path / "lcnc.log")
    try:  # given at start-up: the configuration is refused naming them (autostart: the node then exits, saying so)
        assert wait_for(lambda: not proc.alive(), 30.0), proc.log()
        log = proc.log()
        assert "actuator.position_gain, servo_rate: parameters of joint_driver_sim's simulated drives" in log, log
        assert "Traceback" not in log and proc.proc.returncode != 0
    finally:
        proc.stop()
    proc = NodeProcess([str(VENV_BIN / "joint_driver_linuxcnc"), "--ros-args", "-p", "autostart:=false"],
                       tmp_path / "lcnc2.log")
    try:  # set at run time: not a parameter of this node
        r = _set(rclpy_node, "joint_driver_linuxcnc", "actuator.velocity_bandwidth", 80.0)
        assert not r.successful and "undeclared" in r.reason.lower(), r  # rclpy says so (it names none)
        r = _set(rclpy_node, "joint_driver_linuxcnc", "batch_period", 0.02)
        assert not r.successful and "undeclared" in r.reason.lower(), r  # rclpy says so (it names none)
        assert proc.alive()  # still serving
    finally:
        proc.stop()
        assert "Traceback" not in proc.log(), proc.log()


def test_the_simulated_driver_keeps_its_drives_parameters(tmp_path: Path, rclpy_node: Any) -> None:
    proc = NodeProcess([str(VENV_BIN / "joint_driver_sim"), "--ros-args"], tmp_path / "sim.log")
    try:
        assert wait_for(lambda: "configured" in proc.log() or "active" in proc.log(), 30.0), proc.log()
        r = _set(rclpy_node, "joint_driver_sim", "actuator.position_gain", 60.0)
        assert r.successful, r.reason
        r = _set(rclpy_node, "joint_driver_sim", "actuator.position_gain", 1e9)  # out of its range: refused
        assert not r.successful
    finally:
        proc.stop()


@pytest.mark.parametrize("node,args,message", [
    ("joint_driver_sim", ["-p", "batch_period:=0.5"], "batch_period must be in [0.001, 0.05] s, got 0.5"),
    ("joint_driver_sim", ["-p", "seed:=many"], "seed must be of type int, got 'many'"),
    ("joint_driver_linuxcnc", ["-p", "stream_lead:=5.0"], "stream_lead must be in [0.02, 1] s, got 5.0"),
], ids=["sim-bounds", "sim-type", "linuxcnc-bounds"])
def test_a_value_given_at_start_up_out_of_its_bounds_is_refused_by_name(tmp_path: Path, node: str, args: list[str],
                                                                       message: str) -> None:
    """From the driver's table: the node exits 2 with the parameter, its bounds and the value, no traceback."""
    proc = NodeProcess([str(VENV_BIN / node), "--ros-args", *args], tmp_path / f"{node}.log")
    try:
        assert wait_for(lambda: not proc.alive(), 30.0), proc.log()
        assert message in proc.log() and "Traceback" not in proc.log(), proc.log()
        assert proc.proc.returncode == 2
    finally:
        proc.stop()


def test_a_live_gain_out_of_its_bounds_or_a_configure_parameter_is_refused_at_run_time(tmp_path: Path,
                                                                                     rclpy_node: Any) -> None:
    proc = NodeProcess([str(VENV_BIN / "joint_driver_sim"), "--ros-args"], tmp_path / "sim.log")
    try:
        assert wait_for(lambda: "configured" in proc.log(), 30.0), proc.log()
        r = _set(rclpy_node, "joint_driver_sim", "stop_jerk", 5000.0)  # live, beyond [1, 1000]
        assert not r.successful
        r = _set(rclpy_node, "joint_driver_sim", "ground_truth_rate", 50.0)  # read at configure
        assert not r.successful and "ground_truth_rate: read when joint_driver_sim is configured" in r.reason, r
        r = _set(rclpy_node, "joint_driver_sim", "stop_jerk", 50.0)  # live, within: applied at rest
        assert r.successful, r.reason
        assert wait_for(lambda: "retuned: stop_jerk = 50" in proc.log(), 5.0), proc.log()
    finally:
        proc.stop()
        assert "Traceback" not in proc.log(), proc.log()

"""The cell spread over two hosts, as a controller PC and a shop-floor PC would run it.

The test builds two Linux network namespaces joined by a veth pair with addresses on that link only
(nothing leaves the machine), runs `hexapod cell --nodes joint_driver_sim` in one ("the shop-floor
PC") and `hexapod cell --nodes kinematics_server,workspace_guard,trajectory_planner` in the other
("the controller PC"), both with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET and Fast DDS on UDP only (no
shared memory between them), and moves the platform from a client on the controller side. The veth
counters show that the traffic crossed the link. Needs root (CI runs as root); skipped otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import CONFIG, VENV_BIN

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

CLIENT = r'''
import json, sys, time
import rclpy
from geometry_msgs.msg import Pose
from hexapod_interfaces.action import ExecutePath
from hexapod_ros.nodes.common import make_action_client
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from hexapod_ros.nodes.common import call_service, service_qos
from rclpy.executors import SingleThreadedExecutor

rclpy.init()
node = rclpy.create_node("netns_client")
ex = SingleThreadedExecutor()
ex.add_node(node)
legs = []
node.create_subscription(JointState, "/hexapod/joint_states", lambda m: legs.append(list(m.position)), 50)
end = time.monotonic() + 60.0
while not legs and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.1)
out = {"joint_states_before": len(legs)}
if legs:
    cli = node.create_client(Trigger, "/hexapod/driver/enable", qos_profile=service_qos())
    r = call_service(node, ex, cli, Trigger.Request(), 30.0, idempotent=True)
    out["enable"] = [bool(r.success), r.message]
    act = make_action_client(node, ExecutePath, "/hexapod/planner/execute_path")
    out["planner"] = bool(act.wait_for_server(timeout_sec=60.0))
    start = list(legs[-1])
    goal = ExecutePath.Goal(path_type=ExecutePath.Goal.LINEAR, frame="tool")
    w = Pose()
    w.position.z, w.orientation.w = float(sys.argv[1]), 1.0
    goal.waypoints = [w]
    fut = act.send_goal_async(goal)
    ex.spin_until_future_complete(fut, timeout_sec=30.0)
    handle = fut.result()
    out["accepted"] = bool(handle is not None and handle.accepted)
    if out["accepted"]:
        res = handle.get_result_async()
        ex.spin_until_future_complete(res, timeout_sec=90.0)
        if res.done():
            out["error_code"], out["error_string"] = int(res.result().result.error_code), res.result().result.error_string
    t = time.monotonic() + 1.0
    while time.monotonic() < t:
        ex.spin_once(timeout_sec=0.05)
    out["travel_m"] = max(abs(a - b) for a, b in zip(legs[-1], start))
print(json.dumps(out), flush=True)
'''


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def _veth_bytes(ns: str, dev: str) -> int:
    out = subprocess.run(["ip", "-n", ns, "-s", "-j", "link", "show", dev], check=True, capture_output=True,
                         text=True).stdout
    stats = json.loads(out)[0]["stats64"]
    return int(stats["rx"]["bytes"]) + int(stats["tx"]["bytes"])


@pytest.fixture
def two_hosts() -> Iterator[tuple[str, str]]:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = f"{os.getpid() % 100000}"
    ctl, drv = f"hx_ctl_{tag}", f"hx_drv_{tag}"
    sub = 4 * (os.getpid() % 60)  # a /30 of 10.231.0.0/24 of our own
    try:
        _ip("netns", "add", ctl)
        _ip("netns", "add", drv)
        _ip("link", "add", f"hxc{tag}", "type", "veth", "peer", "name", f"hxd{tag}")
        for ns, dev, host in ((ctl, f"hxc{tag}", 1), (drv, f"hxd{tag}", 2)):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"10.231.0.{sub + host}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up", "multicast", "on")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast on the link
        yield ctl, drv
    finally:
        for ns in (ctl, drv):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # removes the veth with it


def test_the_cell_moves_with_the_driver_on_another_host(two_hosts: tuple[str, str], tmp_path: Path) -> None:
    ctl, drv = two_hosts
    tag = ctl.rsplit("_", 1)[1]
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 100), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4", PYTHONUNBUFFERED="1")
    hexapod = str(VENV_BIN / "hexapod")
    logs = {name: open(tmp_path / f"{name}.log", "wb") for name in ("driver_host", "controller_host")}
    procs = [
        subprocess.Popen(["ip", "netns", "exec", drv, hexapod, "cell", "--config", str(CONFIG / "cell.yaml"),
                          "--nodes", "joint_driver_sim"], env=env, stdout=logs["driver_host"],
                         stderr=subprocess.STDOUT, start_new_session=True),
        subprocess.Popen(["ip", "netns", "exec", ctl, hexapod, "cell", "--config", str(CONFIG / "cell.yaml"),
                          "--nodes", "kinematics_server,workspace_guard,trajectory_planner"], env=env,
                         stdout=logs["controller_host"], stderr=subprocess.STDOUT, start_new_session=True),
    ]
    before = _veth_bytes(ctl, f"hxc{tag}")
    try:
        res = subprocess.run(["ip", "netns", "exec", ctl, sys.executable, "-c", CLIENT, "0.02"], env=env,
                             capture_output=True, text=True, timeout=240)
        tails = "\n".join(f"--- {n}\n" + (tmp_path / f"{n}.log").read_text(errors="replace")[-2000:] for n in logs)
        assert res.returncode == 0 and res.stdout.strip(), res.stderr[-3000:] + tails
        out = json.loads(res.stdout.strip().splitlines()[-1])
        assert out["joint_states_before"] > 0, f"no joint states from the driver's host: {out}\n{tails}"
        assert out["enable"][0] and out["planner"] and out["accepted"], f"{out}\n{tails}"
        assert out.get("error_code") == 0, f"{out}\n{tails}"
        assert out["travel_m"] > 0.005, out  # the legs moved (20 mm of TCP travel along z)
        crossed = _veth_bytes(ctl, f"hxc{tag}") - before
        print(f"{crossed} bytes crossed the link; client: {out}")
        assert crossed > 100_000, f"only {crossed} bytes crossed the link"
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                # the cell and its node processes are one process group: a cell killed alone left its
                # nodes running (a workspace_guard was found an hour later)
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            try:
                os.killpg(p.pid, signal.SIGKILL)  # whatever of the group outlived its cell
            except ProcessLookupError:
                pass
        for f in logs.values():
            f.close()
    time.sleep(0.1)


LISTENER = r'''
import json, sys, time
import rclpy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("netns_listener")
legs = []
node.create_subscription(JointState, "/hexapod/joint_states", lambda m: legs.append(1), 50)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({"joint_states": len(legs), "nodes": sorted(node.get_node_names())}), flush=True)
'''


def test_a_cell_started_with_no_range_set_cannot_be_discovered_from_another_host(two_hosts: tuple[str, str],
                                                                                 tmp_path: Path) -> None:
    """Issue 25 §6: `hexapod cell` with ROS_AUTOMATIC_DISCOVERY_RANGE unset scopes discovery to its own
    machine (LOCALHOST) and says so: a listener on the other side of the link, on the same domain with
    SUBNET, finds neither its nodes nor its joint states (the test above is the positive control: the
    same link carries a whole cell with SUBNET set)."""
    ctl, drv = two_hosts
    base = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    base.update(ROS_DOMAIN_ID=str(100 + os.getpid() % 100), FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
                PYTHONUNBUFFERED="1")
    log = open(tmp_path / "driver_host.log", "wb")
    cell = subprocess.Popen(["ip", "netns", "exec", drv, str(VENV_BIN / "hexapod"), "cell", "--config",
                             str(CONFIG / "cell.yaml"), "--nodes", "joint_driver_sim"], env=base, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        time.sleep(3.0)
        res = subprocess.run(["ip", "netns", "exec", ctl, sys.executable, "-c", LISTENER, "15"],
                             env=dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET"), capture_output=True, text=True,
                             timeout=120)
        text = (tmp_path / "driver_host.log").read_text(errors="replace")
        assert res.returncode == 0, res.stderr[-2000:]
        out = json.loads(res.stdout.strip().splitlines()[-1])
        assert "DDS discovery on this machine only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)" in text, text[-2000:]
        assert out["joint_states"] == 0 and "joint_driver_sim" not in out["nodes"], (out, text[-2000:])
        # on its own host the cell is there (the listener would have heard it)
        local = subprocess.run(["ip", "netns", "exec", drv, sys.executable, "-c", LISTENER, "5"],
                               env=dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"), capture_output=True,
                               text=True, timeout=120)
        here = json.loads(local.stdout.strip().splitlines()[-1])
        assert here["joint_states"] > 0 and "joint_driver_sim" in here["nodes"], (here, local.stderr[-2000:])
    finally:
        cell.send_signal(signal.SIGINT)
        try:
            cell.wait(15)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(cell.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        log.close()

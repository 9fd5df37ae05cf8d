"""Two cells on one DDS domain, each in its own namespace: each moves its own platform, neither hears
the other, and each stamps its own base frame id (parameter `base_frame_id`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG, call_service, wait_for
from hexapod_ros.cli.cell import CELL_NODES, Cell, normalise_namespace
from hexapod_ros.core.errors import ConfigurationError

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

FRAMES = {"cell_a": "hexapod_base", "cell_b": "cell_b/hexapod_base"}


def _frame_args(frame: str) -> dict[str, list[str]]:
    return {name: ["-p", f"base_frame_id:={frame}"] for name in CELL_NODES}


class Listener:
    """Joint states of both namespaces and of the root one, with their frame ids."""

    def __init__(self, node: Any) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.node = node
        self.legs: dict[str, list[np.ndarray]] = {"cell_a": [], "cell_b": [], "root": []}
        self.frames: dict[str, set[str]] = {k: set() for k in self.legs}
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.subs = [node.create_subscription(JointState, topic, self._keep(key), qos)
                     for key, topic in (("cell_a", "/cell_a/hexapod/joint_states"),
                                        ("cell_b", "/cell_b/hexapod/joint_states"),
                                        ("root", "/hexapod/joint_states"))]

    def _keep(self, key: str) -> Any:
        def cb(msg: Any) -> None:
            self.legs[key].append(np.array(msg.position))
            self.frames[key].add(msg.header.frame_id)
        return cb

    def spin(self, seconds: float) -> None:
        import rclpy

        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def span(self, key: str, since: int) -> float:
        """Largest travel of any leg over the samples from index `since` (m)."""
        x = np.array(self.legs[key][since:])
        return float(np.max(x.max(axis=0) - x.min(axis=0))) if len(x) else float("nan")


def _move(node: Any, ns: str, dz: float) -> Any:
    """A 20 mm move of the TCP along the tool z axis, through that cell's planner."""
    import rclpy
    from geometry_msgs.msg import Pose
    from hexapod_interfaces.action import ExecutePath

    from hexapod_ros.nodes.common import make_action_client

    client = make_action_client(node, ExecutePath, f"/{ns}/hexapod/planner/execute_path")
    assert client.wait_for_server(timeout_sec=30.0), f"no planner action server in /{ns}"
    goal = ExecutePath.Goal(path_type=ExecutePath.Goal.LINEAR, frame="tool")
    w = Pose()
    w.position.z, w.orientation.w = dz, 1.0
    goal.waypoints = [w]
    fut = client.send_goal_async(goal)
    rclpy.spin_until_future_complete(node, fut, timeout_sec=20.0)
    handle = fut.result()
    assert handle is not None and handle.accepted, f"/{ns}: goal not accepted"
    res = handle.get_result_async()
    rclpy.spin_until_future_complete(node, res, timeout_sec=60.0)
    client.destroy()
    assert res.done(), f"/{ns}: no result within 60 s"
    return res.result().result


def test_a_namespace_that_is_not_one_is_refused() -> None:
    assert normalise_namespace("") == "/" and normalise_namespace("/cell_a/") == "/cell_a"
    with pytest.raises(ConfigurationError, match="namespace"):
        normalise_namespace("cell a")


def test_two_cells_in_two_namespaces_each_move_their_own_platform(tmp_path: Path, rclpy_node: Any) -> None:
    from std_srvs.srv import Trigger

    from hexapod_ros.nodes.common import service_qos

    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "a", namespace="cell_a", extra_args=_frame_args(FRAMES["cell_a"])), \
            Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "b", namespace="cell_b",
                 extra_args=_frame_args(FRAMES["cell_b"])):
        listen = Listener(rclpy_node)
        assert wait_for(lambda: (listen.spin(0.1), all(listen.legs[k] for k in ("cell_a", "cell_b")))[1], 60.0), \
            "no joint states from one of the cells"
        for ns in FRAMES:
            cli = rclpy_node.create_client(Trigger, f"/{ns}/hexapod/driver/enable", qos_profile=service_qos())
            r = call_service(rclpy_node, cli, Trigger.Request(), 20.0)
            assert r.success, f"/{ns}: {r.message}"
        # nothing of either cell is in the root namespace
        wanted = {f"/{ns}/hexapod/{t}" for ns in FRAMES for t in ("platform_pose", "guard/safety_state", "joint_states")}
        assert wait_for(lambda: wanted <= {n for n, _ in rclpy_node.get_topic_names_and_types()}, 30.0), \
            sorted(wanted - {n for n, _ in rclpy_node.get_topic_names_and_types()})
        names = {n for n, _ in rclpy_node.get_topic_names_and_types()}
        root = [n for n in names if n.startswith(("/hexapod/", "/tracker/")) and rclpy_node.count_publishers(n)]
        assert not root, f"published in the root namespace: {root}"
        for mover, other in (("cell_a", "cell_b"), ("cell_b", "cell_a")):
            start = {k: len(listen.legs[k]) for k in listen.legs}
            result = _move(rclpy_node, mover, 0.02)
            assert result.error_code == 0, f"/{mover}: {result.error_string}"
            listen.spin(0.5)
            assert listen.span(mover, start[mover]) > 0.005, f"/{mover} did not move its legs"
            assert listen.span(other, start[other]) < 1e-5, f"/{other} moved while /{mover} was commanded"
        assert listen.frames["cell_a"] == {FRAMES["cell_a"]} and listen.frames["cell_b"] == {FRAMES["cell_b"]}
        assert not listen.legs["root"]
        for s in listen.subs:
            rclpy_node.destroy_subscription(s)

"""One clock: the cell under use_sim_time runs on a /clock source. The simulated clock starts at
1000 s, far from the wall clock (about 1.8e9 s): a node that stamped or paced with the wall clock
would hand the driver segments 57 years ahead of its time, and the move would never happen."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG, call_service, wait_for
from hexapod_ros.cli.cell import CELL_NODES, Cell

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

EPOCH = 1000.0  # s, the simulated clock's start
RATE = 0.5  # simulated seconds per wall second: the cell runs at half speed


class SimClock:
    """/clock at 200 Hz, advancing at RATE simulated seconds per wall second from EPOCH, on its own node
    and thread."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.node = rclpy.create_node("sim_clock_source")
        self.pub = self.node.create_publisher(Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.msg = Clock()
        self.stop = threading.Event()
        self.t0 = time.monotonic()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def now(self) -> float:
        return EPOCH + RATE * (time.monotonic() - self.t0)

    def _run(self) -> None:
        while not self.stop.is_set():
            t = self.now()
            self.msg.clock.sec, self.msg.clock.nanosec = int(t), int((t - int(t)) * 1e9)
            self.pub.publish(self.msg)
            time.sleep(0.005)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.node.destroy_node()


def test_a_move_on_a_simulated_clock(tmp_path: Path, rclpy_node: Any) -> None:
    import rclpy
    from geometry_msgs.msg import Pose
    from hexapod_interfaces.action import ExecutePath
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from hexapod_ros.nodes.common import make_action_client, service_qos

    clock = SimClock()
    sim = {name: ["-p", "use_sim_time:=true"] for name in CELL_NODES}
    try:
        with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "sim", extra_args=sim):
            node = rclpy_node
            stamps: list[float] = []
            legs: list[np.ndarray] = []

            def on_js(m: Any) -> None:
                stamps.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
                legs.append(np.array(m.position))

            sub = node.create_subscription(JointState, "/hexapod/joint_states", on_js, 100)
            assert wait_for(lambda: (rclpy.spin_once(node, timeout_sec=0.05), len(stamps) > 20)[1], 60.0)
            # the joint states carry the simulated time, not the wall time
            assert abs(stamps[-1] - clock.now()) < 1.0, (stamps[-1], clock.now())
            enable = node.create_client(Trigger, "/hexapod/driver/enable", qos_profile=service_qos())
            assert call_service(node, enable, Trigger.Request(), 20.0).success
            act = make_action_client(node, ExecutePath, "/hexapod/planner/execute_path")
            assert act.wait_for_server(timeout_sec=30.0)
            goal = ExecutePath.Goal(path_type=ExecutePath.Goal.LINEAR, frame="tool")
            w = Pose()
            w.position.z, w.orientation.w = 0.02, 1.0
            goal.waypoints = [w]
            start = legs[-1].copy()
            fut = act.send_goal_async(goal)
            rclpy.spin_until_future_complete(node, fut, timeout_sec=20.0)
            assert fut.result() is not None and fut.result().accepted
            wall = time.monotonic()
            res = fut.result().get_result_async()
            rclpy.spin_until_future_complete(node, res, timeout_sec=60.0)
            wall = time.monotonic() - wall
            assert res.done()
            result = res.result().result
            logs = "\n".join(f"--- {n}\n" + (tmp_path / "sim" / f"{n}.log").read_text(errors="replace")[-1500:]
                              for n in ("trajectory_planner", "workspace_guard", "joint_driver_sim"))
            assert result.error_code == 0, f"{result.error_code}: {result.error_string}\n{logs}"
            # the planner measured the motion on the simulated clock: its planned duration plus the start
            # delay and the end's settling, while the wall clock saw twice that
            planned = result.planned_duration
            assert planned < result.executed_duration < planned + 1.5, (planned, result.executed_duration)
            assert wall > 1.6 * planned, (wall, planned)
            # and the joint states advanced at the simulated rate
            assert abs(stamps[-1] - clock.now()) < 1.0
            assert np.max(np.abs(legs[-1] - start)) > 0.005  # the legs moved
            assert stamps[-1] < EPOCH + 1000.0
            node.destroy_subscription(sub)
            node.destroy_client(enable)
            act.destroy()
    finally:
        clock.close()

"""Benchmarks of the simulated cell (issue 4): servo loop, planning, latency, tracking. Prints JSON.

  servo:     joint_driver_sim's servo loop rate and period jitter, alone and with the whole cell
             executing a path (target >= 500 Hz, p99 jitter <= 2 ms)
  planning:  a 10-segment path (LINEAR with blends, SPLINE), core planner, median of runs (<= 50 ms)
  latency:   setpoint -> joint state: a 0.05 mm step published on /hexapod/planner/setpoint, through
             workspace_guard and joint_driver_sim, until the measured legs show half of it; the
             transport part alone (setpoint -> /hexapod/driver/command); next to a bare rclpy
             publisher/subscriber pair in the same run
  tracking:  steady-velocity leg tracking error, simulated driver alone (50 mm/s legs) and in the
             live cell (a 150 mm LINEAR move, error measured by the planner at each joint state)
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hexapod_ros.cli.cell import Cell  # noqa: E402
from hexapod_ros.core.controller.simulated import SimulatedDriver  # noqa: E402
from hexapod_ros.core.model.as_built import load_as_built  # noqa: E402
from hexapod_ros.core.model.orientation import tt_to_matrix  # noqa: E402
from hexapod_ros.core.motion.trajectory import MotionLimits, PathPlanner, PathType  # noqa: E402

CONFIG = ROOT / "config"


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def bench_planning() -> dict[str, Any]:
    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    kin = cell.nominal_kin
    rng = np.random.default_rng(4)
    wp = kin.home_position + rng.uniform(-0.08, 0.08, (10, 3))
    wr = tt_to_matrix(rng.uniform(-np.pi, np.pi, 10), np.radians(rng.uniform(0, 5, 10)), np.radians(rng.uniform(-3, 3, 10)))
    out: dict[str, Any] = {}
    for rate in (250.0, 1000.0):
        planner = PathPlanner(kin, 1.0 / rate)
        for name, ptype, blend in (("linear_blend_10mm", PathType.LINEAR, 0.01), ("spline", PathType.SPLINE, 0.0),
                                   ("linear_stop_at_waypoints", PathType.LINEAR, 0.0)):
            times = []
            for _ in range(7):
                t = time.perf_counter()
                path = planner.plan(ptype, kin.home_position, kin.home_rotation, wp, wr, MotionLimits(), blend)
                times.append(time.perf_counter() - t)
            out[f"{name}_{rate:.0f}Hz"] = {"median_ms": 1e3 * float(np.median(times)), "path_s": path.duration,
                                           "setpoints": int(path.times.size), "slowdown": path.slowdown}
    return out


def bench_tracking_core() -> dict[str, Any]:
    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    drv = SimulatedDriver(cell, seed=3)
    drv.enable()
    x0 = drv.x_d.copy()
    direction = np.array([1.0, -0.5, 0.3, 0.8, -1.0, 0.2])
    speed, t_acc = 0.05, 0.3
    errs = []
    n = 4000
    t0 = time.perf_counter()
    for k in range(n):
        t = (k + 1) * drv.dt
        s = speed * t**2 / (2 * t_acc) if t < t_acc else speed * (t_acc / 2 + t - t_acc)
        drv.setpoint(t, x0 + direction * s)
        drv.step(t)
        errs.append(drv.tracking_error.copy())
    step_us = (time.perf_counter() - t0) / n * 1e6
    e = np.abs(np.array(errs)[1000:])
    return {"leg_speed_m_s": speed, "steady_max_mm": 1e3 * float(e.max()), "steady_rms_mm": 1e3 * float(np.sqrt((e**2).mean())),
            "servo_step_us": step_us, "encoder_resolution_um": 0.5, "encoder_noise_um": 0.2}


class Probe:
    """Client node on its own executor thread."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f"bench_cell_{os.getpid()}")
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.ex.spin()
        except Exception:  # the context was shut down
            pass

    def close(self) -> None:
        import rclpy.utilities

        rclpy.utilities.try_shutdown()  # wakes the spinning thread first
        self.thread.join(timeout=3.0)
        self.ex.shutdown(timeout_sec=2.0)
        self.node.destroy_node()


def bench_bare_pubsub(probe: Probe, n: int = 400) -> dict[str, float]:
    """A bare rclpy PoseStamped publisher/subscriber pair between two processes (the baseline)."""
    import subprocess

    from geometry_msgs.msg import PoseStamped

    echo = subprocess.Popen([sys.executable, "-c", ECHO], env=dict(os.environ))
    lat: list[float] = []
    probe.node.create_subscription(PoseStamped, "/bench/echo_back", lambda m: lat.append(
        time.perf_counter() - float(m.header.frame_id)), 50)
    pub = probe.node.create_publisher(PoseStamped, "/bench/echo", 50)
    end = time.monotonic() + 20
    while (pub.get_subscription_count() == 0 or probe.node.count_publishers("/bench/echo_back") == 0) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)
    msg = PoseStamped()
    for _ in range(n):
        msg.header.frame_id = repr(time.perf_counter())
        pub.publish(msg)
        time.sleep(0.004)
    time.sleep(0.5)
    echo.terminate()
    echo.wait(5)
    one_way = np.array(lat) / 2 * 1e3
    return {"samples": int(one_way.size), "one_way_p50_ms": float(np.percentile(one_way, 50)),
            "one_way_p99_ms": float(np.percentile(one_way, 99))}


ECHO = """
import rclpy, time
from geometry_msgs.msg import PoseStamped
rclpy.init()
n = rclpy.create_node('bench_echo')
pub = n.create_publisher(PoseStamped, '/bench/echo_back', 50)
n.create_subscription(PoseStamped, '/bench/echo', lambda m: pub.publish(m), 50)
try:
    rclpy.spin(n)
except BaseException:
    pass
"""


def _joint_state_rate() -> float:
    import yaml

    cfg = yaml.safe_load((CONFIG / "cell.yaml").read_text())
    return float(cfg["/**/joint_driver_sim"]["ros__parameters"]["joint_state_rate"])


def bench_latency(probe: Probe, steps: int = 40) -> dict[str, Any]:
    """Setpoint steps through the guard into the driver (guard and driver running, driver enabled)."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from hexapod_ros.core.model.kinematics import Kinematics

    kin = Kinematics(load_as_built(CONFIG / "as_built_sim.yaml").nominal)
    joints: list[tuple[float, np.ndarray]] = []
    cmds: list[tuple[float, float]] = []
    lock = threading.Lock()

    def on_js(m: Any) -> None:
        with lock:
            joints.append((time.perf_counter(), np.array(m.position)))

    def on_cmd(m: Any) -> None:
        with lock:
            cmds.append((time.perf_counter(), float(m.position[0])))

    probe.node.create_subscription(JointState, "/hexapod/joint_states", on_js, 100)
    probe.node.create_subscription(JointState, "/hexapod/driver/command", on_cmd, 100)
    pub = probe.node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 50)
    enable = probe.node.create_client(Trigger, "/hexapod/driver/enable")
    assert enable.wait_for_service(timeout_sec=30)
    fut = enable.call_async(Trigger.Request())
    while not fut.done():
        time.sleep(0.01)
    time.sleep(1.0)
    with lock:
        legs0 = joints[-1][1]
    fk = kin.forward(legs0)
    p0, r0 = fk.position[0], fk.rotation[0]
    step = 0.05e-3
    msg = PoseStamped()
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = 0.0, 0.0, 0.0, 1.0
    q = np.array([0.0, 0.0, 0.0, 1.0])
    from hexapod_ros.core.model.orientation import matrix_to_quaternion

    q = matrix_to_quaternion(r0)
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = (float(v) for v in q)
    z = p0[2]
    response, transport = [], []
    for k in range(steps):
        z += step if k % 2 == 0 else -step
        legs_target = kin.leg_lengths(np.array([[p0[0], p0[1], z]]), r0[None])[0]
        with lock:
            start_legs = joints[-1][1].copy()
            n_cmd = len(cmds)
        now = time.time()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(now), int((now - int(now)) * 1e9)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(p0[0]), float(p0[1]), float(z)
        t_pub = time.perf_counter()
        pub.publish(msg)
        half = 0.5 * (legs_target - start_legs)
        i = int(np.argmax(np.abs(half)))
        t_half = None
        end = t_pub + 0.5
        while time.perf_counter() < end and t_half is None:
            time.sleep(0.0005)
            with lock:
                for t, x in joints[-20:]:
                    if t > t_pub and (x[i] - start_legs[i]) * np.sign(half[i]) >= abs(half[i]):
                        t_half = t
                        break
        with lock:
            arrived = [t for t, _ in cmds[n_cmd:] if t > t_pub]
        if t_half is not None:
            response.append(t_half - t_pub)
        if arrived:
            transport.append(arrived[0] - t_pub)
        time.sleep(0.15)
    r = np.array(response) * 1e3
    tr = np.array(transport) * 1e3
    return {"steps": steps, "step_mm": step * 1e3,
            "to_half_response_p50_ms": float(np.percentile(r, 50)) if r.size else None,
            "to_half_response_p99_ms": float(np.percentile(r, 99)) if r.size else None,
            "transport_to_driver_input_p50_ms": float(np.percentile(tr, 50)) if tr.size else None,
            "transport_to_driver_input_p99_ms": float(np.percentile(tr, 99)) if tr.size else None,
            "note": "response includes the guard hop, the driver's servo (position loop 150 1/s) and the joint "
                    f"state period ({1e3 / _joint_state_rate():.0f} ms, config/cell.yaml)"}


def driver_stats(probe: Probe, seconds: float) -> dict[str, float]:
    from hexapod_interfaces.msg import DriverState
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latest: dict[str, Any] = {}
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = probe.node.create_subscription(DriverState, "/hexapod/driver/state", lambda m: latest.__setitem__("d", m), qos)
    time.sleep(seconds)
    probe.node.destroy_subscription(sub)
    d = latest["d"]
    return {"servo_rate_hz": d.servo_rate, "period_jitter_p99_ms": d.servo_period_jitter_p99 * 1e3,
            "period_jitter_max_ms": d.servo_period_jitter_max * 1e3, "window_periods": 2000}


def bench_live(probe: Probe, tmp: Path) -> dict[str, Any]:
    """The whole cell: servo statistics while a 150 mm path executes, and its tracking error."""
    from geometry_msgs.msg import Pose
    from hexapod_interfaces.action import ExecutePath
    from rclpy.action import ActionClient
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from hexapod_ros.core.model.kinematics import Kinematics

    kin = Kinematics(load_as_built(CONFIG / "as_built_sim.yaml").nominal)
    legs: list[np.ndarray] = []
    probe.node.create_subscription(JointState, "/hexapod/joint_states", lambda m: legs.append(np.array(m.position)), 10)
    with Cell(CONFIG / "cell.yaml", log_dir=tmp / "live"):
        enable = probe.node.create_client(Trigger, "/hexapod/driver/enable")
        assert enable.wait_for_service(timeout_sec=30)
        f = enable.call_async(Trigger.Request())
        while not f.done():
            time.sleep(0.01)
        ac = ActionClient(probe.node, ExecutePath, "/hexapod/planner/execute_path")
        assert ac.wait_for_server(timeout_sec=30)
        time.sleep(2.0)
        p0 = kin.forward(legs[-1]).position[0]
        results = []
        for dx in (0.15, -0.15):
            g = ExecutePath.Goal()
            g.path_type = ExecutePath.Goal.LINEAR
            w = Pose()
            w.position.x, w.position.y, w.position.z = float(p0[0] + (dx if dx > 0 else 0.0)), float(p0[1]), float(p0[2])
            w.orientation.w = 1.0
            g.waypoints = [w]
            fut = ac.send_goal_async(g)
            while not fut.done():
                time.sleep(0.01)
            rf = fut.result().get_result_async()
            stats_during = driver_stats(probe, 2.0)
            while not rf.done():
                time.sleep(0.01)
            res = rf.result().result
            results.append({"error_code": res.error_code, "planned_s": res.planned_duration,
                            "max_tracking_error_mm": res.max_tracking_error * 1e3,
                            "final_leg_error_mm": res.final_leg_error * 1e3, "servo_during_motion": stats_during})
            time.sleep(0.5)
    return {"moves": results, "tcp_speed_m_s": 0.05}


def main() -> int:
    import tempfile

    out: dict[str, Any] = {}
    say("bench_cell: planning")
    out["planning_10_segments"] = bench_planning()
    say("bench_cell: tracking (core)")
    out["tracking_steady_velocity_core"] = bench_tracking_core()
    probe = Probe()
    try:
        with tempfile.TemporaryDirectory() as tmpd:
            tmp = Path(tmpd)
            say("bench_cell: bare rclpy pub/sub baseline")
            out["bare_rclpy_pubsub"] = bench_bare_pubsub(probe)
            say("bench_cell: driver alone")
            with Cell(CONFIG / "cell.yaml", log_dir=tmp / "alone", nodes=("joint_driver_sim",)):
                time.sleep(4.0)
                out["servo_driver_alone"] = driver_stats(probe, 3.0)
            say("bench_cell: setpoint -> joint state latency (guard + driver)")
            with Cell(CONFIG / "cell.yaml", log_dir=tmp / "lat", nodes=("workspace_guard", "joint_driver_sim")):
                time.sleep(3.0)
                out["setpoint_to_joint_state"] = bench_latency(probe)
            say("bench_cell: whole cell executing paths")
            out["live_cell"] = bench_live(probe, tmp)
    finally:
        probe.close()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

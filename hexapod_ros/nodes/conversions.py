"""Conversions between ROS messages and the core's numpy arrays (SI units both sides)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.model.orientation import quaternion_to_matrix
from hexapod_ros.core.motion.supervision import DriverReport, GuardReport
from hexapod_ros.core.stamps import join_seconds, split_seconds
from hexapod_ros.core.types import FloatArray


def stream_reader_qos(depth: int = 50) -> Any:
    """QoS of the consumers of a high-rate, time-stamped stream (setpoints, commands, joint states
    for monitoring): best effort, keep last `depth`.

    The publishers stay reliable, so the recorder and any default (reliable) subscriber still get
    every sample. A best-effort reader never waits for a repair: under a reliable reader, one sample
    lost in a loaded transport holds every later one back until the writer's next heartbeat
    (head-of-line blocking), and the stream arrives as a stale burst after a pause. For a stream
    whose samples carry their own time and lead the motion, a missing sample costs one wider
    interpolation interval; a late burst costs the watchdog."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)

#: A request quaternion whose norm is further than this from 1 is refused, not normalised.
QUATERNION_NORM_TOLERANCE = 1e-3



def pose_to_arrays(pose: Any, field: str = "pose") -> tuple[FloatArray, FloatArray]:
    """geometry_msgs/Pose -> position (3,), rotation (3, 3). Raises RequestError naming the field."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=np.float64)
    if not np.all(np.isfinite(p)):
        raise RequestError(f"{field}.position must be finite (m), got {p.tolist()}")
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise RequestError(f"{field}.orientation must be finite, got (x, y, z, w) = {q.tolist()}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise RequestError(
            f"{field}.orientation must be a unit quaternion, got norm {norm:.6g} for (x, y, z, w) = {q.tolist()}"
        )
    return p, quaternion_to_matrix(q / norm)


def _quaternion_one(r: FloatArray) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0, of one rotation matrix (3, 3): Shepperd's method in scalar arithmetic (the
    same branches as orientation.matrix_to_quaternion, without its array overhead)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = r.tolist()
    tr = m00 + m11 + m22
    big = max(tr, m00, m11, m22)
    if big == tr:
        s = math.sqrt(max(1.0 + tr, 1e-300)) * 2.0
        x, y, z, w = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif big == m00:
        s = math.sqrt(max(1.0 + 2.0 * m00 - tr, 1e-300)) * 2.0
        x, y, z, w = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif big == m11:
        s = math.sqrt(max(1.0 + 2.0 * m11 - tr, 1e-300)) * 2.0
        x, y, z, w = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = math.sqrt(max(1.0 + 2.0 * m22 - tr, 1e-300)) * 2.0
        x, y, z, w = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


def quaternion_of(rotation: FloatArray) -> tuple[float, float, float, float]:
    """(x, y, z, w), w >= 0, of one rotation matrix (3, 3)."""
    return _quaternion_one(np.asarray(rotation, dtype=np.float64).reshape(3, 3))


def arrays_to_pose(position: FloatArray, rotation: FloatArray, pose: Any) -> Any:
    """Fill geometry_msgs/Pose `pose` from position (3,) and rotation (3, 3); returns it."""
    q = _quaternion_one(np.asarray(rotation, dtype=np.float64).reshape(3, 3))
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in q)
    return pose


def leg_lengths_from_request(values: Any, field: str = "leg_lengths") -> FloatArray:
    """float64[6] request field -> (6,) array; RequestError on NaN/inf/non-positive."""
    arr = np.asarray(list(values), dtype=np.float64)
    if arr.shape != (6,):
        raise RequestError(f"{field} must have 6 values (m), got {arr.size}")
    bad = [f"{LEG_NAMES[i]}={arr[i]!r}" for i in range(6) if not (math.isfinite(arr[i]) and arr[i] > 0.0)]
    if bad:
        raise RequestError(f"{field} must be finite positive lengths in m; bad: {', '.join(bad)}")
    return arr


def joint_state_lengths(names: Any, positions: Any) -> FloatArray:
    """sensor_msgs/JointState name/position -> leg lengths (6,) in leg_1..leg_6 order.

    Joint order in the message is free; every leg_i must be present exactly once. Other joints are
    an error too (this topic carries the six legs only), so a miswired publisher is noticed.
    """
    names = list(names)
    pos = list(positions)
    if len(names) != len(pos):
        raise RequestError(f"joint_states: {len(names)} names but {len(pos)} positions")
    unknown = [n for n in names if n not in LEG_NAMES]
    if unknown:
        raise RequestError(f"joint_states: unknown joint names {unknown} (expected {list(LEG_NAMES)})")
    if len(set(names)) != len(names):
        raise RequestError(f"joint_states: duplicate joint names in {names}")
    missing = [n for n in LEG_NAMES if n not in names]
    if missing:
        raise RequestError(f"joint_states: missing joints {missing}")
    out = np.array([pos[names.index(n)] for n in LEG_NAMES], dtype=np.float64)
    return leg_lengths_from_request(out, "joint_states.position")


def driver_report(msg: Any) -> DriverReport | None:
    """hexapod_interfaces/DriverState -> core.motion.supervision.DriverReport (None stays None)."""
    if msg is None:
        return None
    from hexapod_interfaces.msg import DriverState

    return DriverReport(
        enabled=msg.state == DriverState.ENABLED, state_name=str(msg.state_name), fault=str(msg.fault),
        trajectory_id=int(msg.trajectory_id), trajectory_done=msg.trajectory_state == DriverState.TRAJECTORY_DONE,
        trajectory_aborted=msg.trajectory_state == DriverState.TRAJECTORY_ABORTED,
        trajectory_message=str(msg.trajectory_message), trajectory_offset=float(msg.trajectory_offset),
        max_tracking_error=float(msg.trajectory_max_tracking_error), position=np.asarray(msg.position, dtype=np.float64),
        stamp=stamp_s(msg.header.stamp))


def guard_report(msg: Any) -> GuardReport | None:
    """hexapod_interfaces/SafetyState -> core.motion.supervision.GuardReport (None stays None)."""
    if msg is None:
        return None
    return GuardReport(forwarding=bool(msg.forwarding), reason=str(msg.reason),
                       refused_trajectory_id=int(msg.refused_trajectory_id), last_refusal=str(msg.last_refusal),
                       stops=int(msg.stops), stop_reason=str(msg.stop_reason))


def truth_arrays(msg: Any) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A GroundTruth message as arrays: true A_i (6, 3), B_i (6, 3) in the base frame, platform position (3,) and
    rotation (3, 3)."""
    a = np.array([[q.x, q.y, q.z] for q in msg.base_joints], dtype=np.float64).reshape(-1, 3)
    b = np.array([[q.x, q.y, q.z] for q in msg.platform_joints], dtype=np.float64).reshape(-1, 3)
    p, r = pose_to_arrays(msg.platform_pose, "ground_truth.platform_pose")
    return a, b, p, r


def stamp_s(stamp: Any) -> float:
    """Seconds of a builtin_interfaces Time or Duration (core.stamps.join_seconds)."""
    return join_seconds(stamp.sec, stamp.nanosec)


def set_stamp(stamp: Any, t: float) -> Any:
    """Set a Time or Duration to `t` s (core.stamps.split_seconds: floor, the nanoseconds clamped); returns it."""
    stamp.sec, stamp.nanosec = split_seconds(t)
    return stamp

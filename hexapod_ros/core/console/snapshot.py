"""The page's snapshot of the cell, without ROS: the parts made from the cell's latched states (read by attribute:
hexapod_interfaces' DriverState, SafetyState, CalibrationEvent and TrackerMeasurement, or anything with their fields),
and the cap on how many snapshots a second a page gets."""

from __future__ import annotations

from typing import Any

from hexapod_ros.core.stamps import join_seconds


def _t(stamp: Any) -> float:
    return join_seconds(stamp.sec, stamp.nanosec)


def driver_summary(drv: Any, wall_now: float) -> dict[str, Any]:
    """The driver's state for the page (SI; `age_s`: how old the state is at `wall_now`, s since 1970)."""
    return {
        "state": drv.state_name, "fault": drv.fault, "lifecycle": drv.lifecycle_state, "moving": bool(drv.moving),
        "tracking_error_m": [float(x) for x in drv.tracking_error],
        "max_tracking_error_m": float(drv.max_tracking_error),
        "motor_force_n": [float(x) for x in drv.motor_force], "at_hard_stop": [bool(x) for x in drv.at_hard_stop],
        "servo_rate_hz": drv.servo_rate, "jitter_p99_s": drv.servo_period_jitter_p99,
        "jitter_max_s": drv.servo_period_jitter_max, "trajectory_state": int(drv.trajectory_state),
        "trajectory_message": drv.trajectory_message, "setpoints_accepted": int(drv.setpoints_accepted),
        "age_s": wall_now - _t(drv.header.stamp)}


def guard_summary(grd: Any) -> dict[str, Any]:
    return {"forwarding": bool(grd.forwarding), "reason": grd.reason, "violations": int(grd.violations),
            "forwarded": int(grd.forwarded_count), "refused": int(grd.refused_count)}


def calibration_event(msg: Any) -> dict[str, Any]:
    return {"t": _t(msg.header.stamp), "step": msg.step, "event": msg.event, "index": int(msg.index),
            "total": int(msg.total), "message": msg.message}


def tracker_update(tracker: dict[str, Any], msg: Any) -> None:
    """The tracker's part of the snapshot after one more measurement `msg` (in place)."""
    tracker["measurements"] = int(tracker.get("measurements", 0)) + 1
    tracker["station"], tracker["source"], tracker["registered"] = msg.station, msg.source, bool(msg.registered)
    tracker["last"] = {"name": msg.name, "t": _t(msg.header.stamp), "valid": bool(msg.valid), "message": msg.message,
                       "point_base_m": [msg.point_base.x, msg.point_base.y, msg.point_base.z]
                       if msg.registered else None}


class RateCap:
    """At most `rate` snapshots a second on average, in bursts of at most `capacity` (a token bucket: the driver's
    jitter never holds a state back, a faster driver has every other state skipped)."""

    def __init__(self, rate: float, now: float, capacity: float = 2.0) -> None:
        self.rate, self.capacity = rate, capacity
        self.tokens, self.time = capacity, now

    def take(self, now: float) -> bool:
        self.tokens = min(self.capacity, self.tokens + (now - self.time) * self.rate)
        self.time = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True

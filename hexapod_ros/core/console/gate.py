"""The console's motion gate: one motion of the cell at a time, whoever started it, and a motion only when the cell
can move. Without ROS: the console hands in what it knows of the cell (`CellActivity`, from the driver's and the
guard's latched states and its own jogs, go-tos and calibration steps)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from hexapod_ros.core.errors import BusyError, RequestError

T = TypeVar("T")

#: s the guard may still report this console's own jog stream after it ended (the stream's lead)
OWN_STREAM_GRACE = 1.0


@dataclass(frozen=True)
class CellActivity:
    """What moves or may move the cell now, as the console sees it."""

    jog_active: bool = False
    jog_ended_at: float = float("inf")  # monotonic s the console's last jog ended (inf: none ended)
    goal_running: bool = False  # this console's go-to
    calibration_step: str = ""  # the calibration step this console started, while it runs
    planner_busy: bool = False  # any goal of the planner (this console's or another client's)
    guard_motion: str = ""  # the motion the guard forwards ('' none, 'stream', 'trajectory ...')
    guard_known: bool = False
    guard_forwarding: bool = True
    guard_reason: str = ""
    driver_state: str | None = None  # None: no driver state yet
    driver_moving: bool = False
    trajectory_active: bool = False  # the driver's trajectory queued or running


def motion_running(a: CellActivity, now: float) -> str:
    """What is moving the cell ('' when nothing): this console's jog or go-to, a calibration step, any goal of the
    planner, a setpoint stream or trajectory the guard forwards, moving legs. `now`: monotonic s."""
    if a.jog_active:
        return "a jog is running"
    if a.goal_running:
        return "a go-to is running"
    if a.calibration_step:
        return f"the calibration step '{a.calibration_step}' is running"
    if a.planner_busy:
        return "the planner is executing a goal"
    own_stream_just_ended = now < a.jog_ended_at + OWN_STREAM_GRACE
    if a.guard_motion and not (a.guard_motion == "stream" and own_stream_just_ended):
        return f"the guard is forwarding a motion ({a.guard_motion})"
    if a.trajectory_active:
        return "a trajectory is executing"
    if a.driver_state is not None and (a.driver_moving or a.driver_state in ("HOMING", "STOPPING")):
        return f"the legs are moving (driver {a.driver_state})"
    return ""


def refuse_if_busy(a: CellActivity, now: float) -> None:
    """BusyError (HTTP 409) naming what moves the cell, if anything does."""
    busy = motion_running(a, now)
    if busy:
        raise BusyError(f"{busy}: one motion at a time (wait for it or STOP it)")


def ready_to_move(a: CellActivity, now: float) -> None:
    """BusyError when a motion runs; RequestError when the cell cannot move now (drives not ENABLED, guard stopped)."""
    refuse_if_busy(a, now)
    if a.driver_state != "ENABLED":
        raise RequestError(f"the driver must be ENABLED to move (it is {a.driver_state or 'unknown'})")
    if a.guard_known and not a.guard_forwarding:
        raise RequestError(f"the guard is stopped ({a.guard_reason}): reset it first")


class MotionSlot:
    """One motion command at a time: `run(start)` holds the slot while `start` checks, plans and starts one motion;
    a second command meanwhile, from any page or request, is refused with BusyError (409)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()

    def run(self, start: Callable[[], T]) -> T:
        if not self._lock.acquire(blocking=False):
            raise BusyError("another motion command is being started: one motion at a time")
        try:
            return start()
        finally:
            self._lock.release()

"""Supervising one trajectory's execution, without ROS: what the planner does while the driver runs it.

The planner hands a validated path to the guard in segments, ahead of the clock, and watches the driver
and the guard report on it. `ExecutionSupervisor` holds that judgement: which segments are due, when the
motion must stop along its path (a cancel, a tracking error beyond the path tolerance), and how it ended
(reached within the goal tolerance, refused or stopped by the guard, left by the driver, not reported).
The node (nodes/trajectory_planner) feeds it the newest reports and carries out what it answers.

Times are the node clock's, s; lengths are actuator lengths, m.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.types import FloatArray


class Outcome(enum.Enum):
    """How an execution ended; the names are ExecutePath.Result's codes (a test checks them)."""

    SUCCESSFUL = "SUCCESSFUL"
    PATH_TOLERANCE_VIOLATED = "PATH_TOLERANCE_VIOLATED"
    GOAL_TOLERANCE_VIOLATED = "GOAL_TOLERANCE_VIOLATED"
    GUARD_STOPPED = "GUARD_STOPPED"
    DRIVER_FAULT = "DRIVER_FAULT"
    CANCELED = "CANCELED"


@dataclass(frozen=True)
class DriverReport:
    """The joint driver's newest state, as far as the supervision needs it."""

    enabled: bool
    state_name: str
    fault: str
    trajectory_id: int  # the trajectory the driver reports on (0: none)
    trajectory_done: bool
    trajectory_aborted: bool
    trajectory_message: str
    trajectory_offset: float  # s the driver runs the trajectory late by
    max_tracking_error: float  # m, the largest leg tracking error of that trajectory so far
    position: FloatArray  # (6,) actuator lengths, m
    stamp: float  # s, node clock


@dataclass(frozen=True)
class GuardReport:
    """The workspace guard's newest state."""

    forwarding: bool
    reason: str  # why forwarding stopped
    refused_trajectory_id: int
    last_refusal: str
    stops: int  # STOPs so far
    stop_reason: str


@dataclass(frozen=True)
class Tolerances:
    path: float  # m of leg tracking error that stops the motion along its path
    goal: float  # m of final leg error within which the goal is reached
    goal_time: float  # s after the planned end the goal may take to settle


@dataclass
class Verdict:
    """What the node does after one look: stop along the path from sample `stop_sample` (None: no stop
    now), and the outcome when the execution ended (None: still running)."""

    stop_sample: int | None = None
    outcome: tuple[Outcome, str] | None = None


@dataclass
class ExecutionSupervisor:
    """One execution of a sampled path (sample k at node-clock time t0 + times[k]) by trajectory `trajectory_id`.

    Call `due(now, ahead)` for the segments to hand over, `observe(...)` with the newest reports, and
    `stopping_until(t)` once the stop `observe` asked for has been sent."""

    times: FloatArray  # (N,) s from the path's start
    chunks: list[tuple[int, int]]  # the segments' sample ranges [lo, hi)
    t0: float
    trajectory_id: int
    final_legs: FloatArray  # (6,) the path's last actuator lengths, m
    tolerances: Tolerances
    stop_lead: float  # s ahead of the driver's clock a stop starts (time for it to arrive)
    dt: float  # s between samples
    guard_stops: int  # the guard's STOP count when the goal was accepted: a STOP since ends it
    report_grace: float = 5.0  # s past the planned end (and its tolerance) without the driver reporting the end
    max_error: float = 0.0
    stopping: bool = False
    stop_reason: tuple[Outcome, str] | None = None
    _next: int = 0
    _t_end: float = field(init=False)
    _hold_until: float = field(init=False)
    _ended_at: float | None = None

    def __post_init__(self) -> None:
        self._t_end = self.t0 + float(self.times[-1])
        self._hold_until = self._t_end + self.tolerances.goal_time

    @property
    def t_end(self) -> float:
        """Node-clock time the motion is planned to end (the stop's end after a stop)."""
        return self._t_end

    def due(self, now: float, ahead: float) -> list[int]:
        """Indices into `chunks` to hand over now: each segment `ahead` s before its first sample is due
        (none once stopping: the stop replaced the rest)."""
        out = []
        while (not self.stopping and self._next < len(self.chunks)
               and self.t0 + float(self.times[self.chunks[self._next][0]]) - now < ahead):
            out.append(self._next)
            self._next += 1
        return out

    def observe(self, now: float, ds: DriverReport | None, gs: GuardReport | None, cancel_requested: bool) -> Verdict:
        """Judge the newest reports at node-clock time `now`."""
        mine = ds is not None and ds.trajectory_id == self.trajectory_id
        if ds is not None and mine:
            self.max_error = max(self.max_error, ds.max_tracking_error)
        if gs is not None and gs.refused_trajectory_id == self.trajectory_id:
            return Verdict(outcome=(Outcome.GUARD_STOPPED, f"workspace_guard refused the trajectory: {gs.last_refusal}"))
        if gs is not None and not gs.forwarding:
            return Verdict(outcome=(Outcome.GUARD_STOPPED, f"workspace_guard stopped the trajectory: {gs.reason}"))
        if ds is not None and (not ds.enabled or (mine and ds.trajectory_aborted)):
            why = ds.fault or ds.trajectory_message
            return Verdict(outcome=(Outcome.DRIVER_FAULT, f"driver left the trajectory: {ds.state_name}"
                                    + (f": {why}" if why else "")))
        if gs is not None and gs.stops != self.guard_stops:
            return Verdict(outcome=(Outcome.GUARD_STOPPED, f"STOP: {gs.stop_reason}"))
        verdict = Verdict()
        offset = ds.trajectory_offset if ds is not None and mine else 0.0
        if not self.stopping:
            reason = None
            if cancel_requested:
                reason = (Outcome.CANCELED, "canceled: decelerated to rest along the path")
            elif self.max_error > self.tolerances.path:
                reason = (Outcome.PATH_TOLERANCE_VIOLATED, f"leg tracking error {self.max_error * 1e3:.3f} mm beyond "
                          f"the path tolerance {self.tolerances.path * 1e3:.3f} mm: stopped along the path")
            if reason is not None:  # a look that asks for a stop ends there: the next one judges the end
                self.stopping, self.stop_reason = True, reason
                return Verdict(stop_sample=self.stop_sample(now + self.stop_lead - offset))
        if ds is not None and mine and ds.trajectory_done:
            self._ended_at = self._ended_at or now
            verdict.outcome = self._judge_end(ds, now, max(self._hold_until, self._ended_at + self.tolerances.goal_time))
        elif now > self._t_end + offset + self.tolerances.goal_time + self.report_grace:
            verdict.outcome = (Outcome.DRIVER_FAULT, "the driver did not report the end of the trajectory "
                               f"{now - self._t_end:.1f} s after its planned end" + (
                                   "" if mine else " (it never reported this trajectory: see the guard's log and "
                                   "its segments_undelivered diagnostic)"))
        return verdict

    def stop_sample(self, t_stop: float) -> int | None:
        """The first sample at or after node-clock time t_stop, where a stop along the path starts (None: the
        path ends first, nothing to replace)."""
        k = math.ceil((t_stop - self.t0) / self.dt)
        if k >= self.times.size - 1:
            return None
        return max(k, 0)

    def stopping_until(self, t_stop_end: float | None) -> None:
        """The stop was sent: the motion now ends at t_stop_end (None: it ends as planned)."""
        if t_stop_end is not None:
            self._t_end = t_stop_end

    def _judge_end(self, ds: DriverReport, now: float, give_up: float) -> tuple[Outcome, str] | None:
        """The driver reports the trajectory done: a stop's reason, success within the goal tolerance,
        the goal tolerance violated once `give_up` has passed, or None (still settling)."""
        if self.stopping:
            assert self.stop_reason is not None
            return self.stop_reason
        tol = self.tolerances
        final_err = float(np.max(np.abs(self.final_legs - np.asarray(ds.position))))
        if ds.stamp >= self._t_end + ds.trajectory_offset and final_err <= tol.goal:
            return (Outcome.SUCCESSFUL, f"reached the goal within {tol.goal * 1e3:.3f} mm "
                                        f"(largest leg error {final_err * 1e3:.4f} mm)")
        if now > give_up:
            return (Outcome.GOAL_TOLERANCE_VIOLATED, f"largest leg error {final_err * 1e3:.4f} mm after "
                    f"{tol.goal_time:.2f} s beyond the planned end (tolerance {tol.goal * 1e3:.3f} mm)")
        return None


@dataclass(frozen=True)
class ReachedVerdict:
    """A goal whose path has no length (every waypoint is where the platform stands): judged at once, as
    ros2_control's trajectory controller does an already-reached goal: SUCCESSFUL with zero duration when the
    measured legs are within the goal tolerance of the goal's legs, else GOAL_TOLERANCE_VIOLATED."""

    outcome: Outcome
    error: float  # m, the largest leg error
    text: str


def judge_reached(measured: FloatArray, goal: FloatArray, goal_tolerance: float) -> ReachedVerdict:
    """The verdict on a goal already reached: measured and goal leg lengths (6,), m."""
    err = float(np.max(np.abs(np.asarray(goal, dtype=np.float64) - np.asarray(measured, dtype=np.float64))))
    if not math.isfinite(err):
        return ReachedVerdict(Outcome.GOAL_TOLERANCE_VIOLATED, err, "the goal's or the measured legs are not finite")
    if err <= goal_tolerance:
        return ReachedVerdict(Outcome.SUCCESSFUL, err, f"already at the goal: no motion (largest leg error "
                              f"{err * 1e3:.4f} mm, goal tolerance {goal_tolerance * 1e3:.4f} mm)")
    return ReachedVerdict(Outcome.GOAL_TOLERANCE_VIOLATED, err, f"the goal is where the platform stands, but its legs "
                          f"are {err * 1e3:.4f} mm from the measured ones (goal tolerance {goal_tolerance * 1e3:.4f} mm)")

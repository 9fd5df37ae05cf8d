"""Issue 28 §4: the planner's supervision of an executing trajectory, in core (core.motion.supervision),
tested without DDS against a plain-loop driver and guard."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.motion.supervision import (
    DriverReport,
    ExecutionSupervisor,
    GuardReport,
    Outcome,
    Tolerances,
)

DT = 0.01
N = 201  # 2 s of samples
TIMES = np.arange(N) * DT
CHUNKS = [(lo, min(lo + 50, N)) for lo in range(0, N, 50)]
FINAL = np.full(6, 1.4)
TOL = Tolerances(path=1e-3, goal=1e-5, goal_time=0.5)
T0 = 100.0
ID = 4242
GUARD = GuardReport(forwarding=True, reason="", refused_trajectory_id=0, last_refusal="", stops=3, stop_reason="")


def _sup() -> ExecutionSupervisor:
    return ExecutionSupervisor(TIMES, CHUNKS, T0, ID, FINAL, TOL, stop_lead=0.1, dt=DT, guard_stops=3)


def _driver(now: float, *, error: float = 0.0, done: bool = False, leg_error: float = 0.0, tid: int = ID,
            enabled: bool = True, aborted: bool = False, offset: float = 0.0) -> DriverReport:
    return DriverReport(enabled=enabled, state_name="ENABLED" if enabled else "FAULT", fault="" if enabled else "e-stop",
                        trajectory_id=tid, trajectory_done=done, trajectory_aborted=aborted, trajectory_message="",
                        trajectory_offset=offset, max_tracking_error=error, position=FINAL + leg_error, stamp=now)


def _run(sup: ExecutionSupervisor, driver: object, guard: object = lambda now: GUARD, cancel_at: float = math.inf,
         until: float = T0 + 20.0) -> tuple[tuple[Outcome, str], list[tuple[float, int]], float]:
    """A plain loop at 50 Hz: the supervisor's outcome, the stops it asked for (when, from which sample),
    and when it ended."""
    stops: list[tuple[float, int]] = []
    for j in range(int((until - T0 + 0.5) / 0.02)):
        now = T0 - 0.5 + 0.02 * j
        v = sup.observe(now, driver(now), guard(now), now >= cancel_at)  # type: ignore[operator]
        if v.stop_sample is not None:
            stops.append((now, v.stop_sample))
            sup.stopping_until(T0 + TIMES[v.stop_sample] + 0.3)  # a 0.3 s stop
        if v.outcome is not None:
            return v.outcome, stops, now
    raise AssertionError("no outcome")


def test_segments_are_handed_over_ahead_of_their_first_sample_and_never_after_a_stop() -> None:
    sup = _sup()
    ahead = 0.6
    sent: list[int] = []
    for now in np.arange(T0 - 1.0, T0 + 1.0, 0.02):
        got = sup.due(float(now), ahead)
        # the plain rule: chunk j goes once its first sample is less than `ahead` s away
        assert all(T0 + TIMES[CHUNKS[j][0]] - now < ahead for j in got)
        sent += got
        assert sent == list(range(len(sent)))
        if len(sent) == 2:
            sup.stopping = True
    assert sent == [0, 1]


def test_the_goal_is_reached_once_the_driver_ends_within_the_goal_tolerance() -> None:
    end = T0 + TIMES[-1]
    outcome, stops, at = _run(_sup(), lambda now: _driver(now, done=now >= end, leg_error=2e-6))
    assert outcome[0] is Outcome.SUCCESSFUL and not stops and end <= at < end + 0.025  # the first look at the end


def test_a_goal_not_settled_is_a_goal_tolerance_violation_only_after_its_time_tolerance() -> None:
    end = T0 + TIMES[-1]
    outcome, _, at = _run(_sup(), lambda now: _driver(now, done=now >= end, leg_error=5e-5))
    assert outcome[0] is Outcome.GOAL_TOLERANCE_VIOLATED
    assert end + TOL.goal_time < at < end + TOL.goal_time + 0.025  # the first look after the time tolerance


@pytest.mark.parametrize(("share", "reached"), [(0.999, True), (0.5, True), (1.001, False), (4.0, False)])
def test_the_goal_tolerance_holds_at_its_boundary(share: float, reached: bool) -> None:
    """Issue 36 §3 (the goal tolerance x4 or x0.25 passed every test): a final leg error a hair inside the tolerance
    is SUCCESSFUL at the end, a hair outside it a GOAL_TOLERANCE_VIOLATED once the time tolerance has passed."""
    end = T0 + TIMES[-1]
    outcome, _, at = _run(_sup(), lambda now: _driver(now, done=now >= end, leg_error=share * TOL.goal))
    if reached:
        assert outcome[0] is Outcome.SUCCESSFUL and at < end + 0.025, outcome
    else:
        assert outcome[0] is Outcome.GOAL_TOLERANCE_VIOLATED and at > end + TOL.goal_time, outcome
        assert f"{share * TOL.goal * 1e3:.4f} mm" in outcome[1]


def test_a_driver_that_reports_the_end_early_is_not_a_success_before_the_planned_end() -> None:
    """Issue 36 §3 (success declared before the planned end passed every test): the driver says the trajectory is done
    0.3 s early, its legs already on the final lengths; the goal is reached at the planned end, not before (as
    ros2_control: the trajectory's time is part of the goal). Running late by an offset moves that end with it."""
    end = T0 + TIMES[-1]
    outcome, _, at = _run(_sup(), lambda now: _driver(now, done=now >= end - 0.3))
    assert outcome[0] is Outcome.SUCCESSFUL and end <= at < end + 0.025, (outcome, at - end)
    late = 0.2
    outcome, _, at = _run(_sup(), lambda now: _driver(now, done=now >= end - 0.3, offset=late))
    assert outcome[0] is Outcome.SUCCESSFUL and end + late <= at < end + late + 0.025, (outcome, at - end)


def test_a_tracking_error_beyond_the_path_tolerance_stops_along_the_path_at_the_stop_lead() -> None:
    sup = _sup()
    t_err = T0 + 0.77
    late = 0.05  # the driver runs 50 ms late: the stop starts that much earlier along the path
    outcome, stops, at = _run(sup, lambda now: _driver(now, error=2e-3 if now >= t_err else 0.0,
                                                       done=now >= sup.t_end + late, offset=late))
    assert outcome[0] is Outcome.PATH_TOLERANCE_VIOLATED and "beyond the path tolerance" in outcome[1]
    assert len(stops) == 1
    (looked, k), = stops
    assert t_err <= looked < t_err + 0.02  # the first look that saw the error
    assert k == math.ceil((looked + 0.1 - late - T0) / DT)  # the stop lead ahead of the driver's own clock
    assert at >= T0 + TIMES[k] + 0.3 + late  # ended once the driver finished the stop


def test_a_cancel_decelerates_along_the_path_and_ends_canceled() -> None:
    sup = _sup()
    outcome, stops, _ = _run(sup, lambda now: _driver(now, done=now >= sup.t_end), cancel_at=T0 + 0.5)
    assert outcome[0] is Outcome.CANCELED and len(stops) == 1
    (looked, k), = stops
    assert T0 + 0.5 <= looked < T0 + 0.52 and k == math.ceil((looked + 0.1 - T0) / DT)


def test_a_stop_asked_for_after_the_last_sample_replaces_nothing() -> None:
    sup = _sup()
    assert sup.stop_sample(T0 + TIMES[-1]) is None and sup.stop_sample(T0 - 5.0) == 0


def test_the_guard_and_the_driver_end_it_with_their_reasons() -> None:
    cases = {
        "refused": (lambda now: replace(GUARD, refused_trajectory_id=ID, last_refusal="sample 3"), _driver,
                    Outcome.GUARD_STOPPED, "refused the trajectory: sample 3"),
        "latched": (lambda now: replace(GUARD, forwarding=now < T0 + 0.3, reason="cone"), _driver,
                    Outcome.GUARD_STOPPED, "stopped the trajectory: cone"),
        "stop": (lambda now: replace(GUARD, stops=4 if now > T0 else 3, stop_reason="operator"), _driver,
                 Outcome.GUARD_STOPPED, "STOP: operator"),
        "fault": (lambda now: GUARD, lambda now: _driver(now, enabled=now < T0 + 0.4), Outcome.DRIVER_FAULT,
                  "FAULT: e-stop"),
        "aborted": (lambda now: GUARD, lambda now: _driver(now, aborted=now > T0 + 0.2), Outcome.DRIVER_FAULT,
                    "left the trajectory"),
        "another trajectory aborted": (lambda now: GUARD, lambda now: _driver(now, tid=7, aborted=True),
                                       Outcome.DRIVER_FAULT, "never reported this trajectory"),
    }
    for name, (guard, driver, code, words) in cases.items():
        outcome, _, _ = _run(_sup(), driver, guard)
        assert outcome[0] is code and words in outcome[1], (name, outcome)


def test_a_driver_that_never_reports_the_end_is_a_fault_after_the_grace() -> None:
    end = T0 + TIMES[-1]
    outcome, _, at = _run(_sup(), lambda now: _driver(now, tid=0))
    assert outcome[0] is Outcome.DRIVER_FAULT and "never reported this trajectory" in outcome[1]
    assert end + TOL.goal_time + 5.0 < at < end + TOL.goal_time + 5.05


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 2e-3), min_size=1, max_size=30))
def test_the_path_tolerance_is_violated_exactly_when_a_reported_error_exceeds_it(errors: list[float]) -> None:
    """Errors reported at each look of the first 0.6 s; the outcome's class against the plain rule."""
    sup = _sup()
    end = T0 + TIMES[-1]

    def driver(now: float) -> DriverReport:
        k = int((now - (T0 - 0.5)) / 0.02)
        err = max(errors[: min(k + 1, len(errors))])
        return _driver(now, error=err, done=now >= min(sup.t_end, end))

    outcome, stops, _ = _run(sup, driver)
    beyond = max(errors) > TOL.path
    assert (outcome[0] is Outcome.PATH_TOLERANCE_VIOLATED) == beyond
    assert (outcome[0] is Outcome.SUCCESSFUL) == (not beyond)
    assert len(stops) == int(beyond)


def test_the_outcomes_are_the_actions_result_codes() -> None:
    text = (Path(__file__).resolve().parent.parent / "msg_defs" / "action" / "ExecutePath.action").read_text()
    codes = set(re.findall(r"^int32 ([A-Z_]+) = -?\d+", text, re.M))
    assert {o.name for o in Outcome} <= codes, {o.name for o in Outcome} - codes


def test_a_goal_already_reached_is_judged_against_the_goal_tolerance_at_its_boundary() -> None:
    """Issue 36 §2: the verdict on a goal where the platform stands. The oracle is the tolerance itself: a leg error
    at it succeeds, a hair above fails; not-finite legs never succeed."""
    from hexapod_ros.core.motion.supervision import judge_reached

    measured = np.full(6, 1.397)
    tol = 1e-4
    for leg in range(6):
        at = measured.copy()
        at[leg] += tol
        v = judge_reached(measured, at, tol)
        assert v.outcome == Outcome.SUCCESSFUL and v.error == pytest.approx(tol) and "already at the goal" in v.text
        over = measured.copy()
        over[leg] -= tol * (1 + 1e-9) + 1e-15
        v = judge_reached(measured, over, tol)
        assert v.outcome == Outcome.GOAL_TOLERANCE_VIOLATED and v.error > tol and "mm" in v.text
    assert judge_reached(measured, measured, 0.0).outcome == Outcome.SUCCESSFUL
    bad = measured.copy()
    bad[2] = math.nan
    assert judge_reached(measured, bad, tol).outcome == Outcome.GOAL_TOLERANCE_VIOLATED
    assert judge_reached(np.full(6, math.nan), measured, 1.0).outcome == Outcome.GOAL_TOLERANCE_VIOLATED

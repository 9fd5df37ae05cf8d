"""The console's logic without DDS (issue 38 §2): the motion gate, a jog streamed on a fake clock, recording with a
fake recorder, and the commands' fields."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hexapod_ros.core.console import commands
from hexapod_ros.core.console.gate import CellActivity, MotionSlot, motion_running, ready_to_move, refuse_if_busy
from hexapod_ros.core.console.jog import JogAxis, JogProfile
from hexapod_ros.core.console.jog_run import JogClock, JogRun
from hexapod_ros.core.console.recording import (
    check_record_request,
    recorder_argv,
    recording_topics,
    start_recording,
)
from hexapod_ros.core.errors import BusyError, RequestError

AT_REST = CellActivity(driver_state="ENABLED", guard_known=True)


@pytest.mark.parametrize(("change", "words"), [
    ({"jog_active": True}, "a jog is running"),
    ({"goal_running": True}, "a go-to is running"),
    ({"calibration_step": "sweep_x"}, "the calibration step 'sweep_x' is running"),
    ({"planner_busy": True}, "the planner is executing a goal"),
    ({"guard_motion": "trajectory 7"}, "the guard is forwarding a motion (trajectory 7)"),
    ({"trajectory_active": True}, "a trajectory is executing"),
    ({"driver_moving": True}, "the legs are moving (driver ENABLED)"),
    ({"driver_state": "HOMING"}, "the legs are moving (driver HOMING)"),
    ({"driver_state": "STOPPING"}, "the legs are moving (driver STOPPING)"),
])
def test_anything_that_moves_the_cell_closes_the_gate_and_is_named(change: dict[str, Any], words: str) -> None:
    from dataclasses import replace

    busy = replace(AT_REST, **change)
    assert motion_running(busy, 100.0) == words
    with pytest.raises(BusyError, match="one motion at a time"):
        refuse_if_busy(busy, 100.0)
    with pytest.raises(BusyError):
        ready_to_move(busy, 100.0)
    assert motion_running(AT_REST, 100.0) == ""
    ready_to_move(AT_REST, 100.0)


def test_the_guard_reporting_the_consoles_own_ended_stream_is_not_a_motion_for_a_second_only() -> None:
    from dataclasses import replace

    ended = replace(AT_REST, guard_motion="stream", jog_ended_at=50.0)
    assert motion_running(ended, 50.9) == ""  # the guard's report of our own stream, within its lead
    assert motion_running(ended, 51.1) == "the guard is forwarding a motion (stream)"  # someone else's, after
    assert motion_running(replace(ended, guard_motion="trajectory 3"), 50.5) != ""  # never for another motion


def test_the_cell_must_be_enabled_and_the_guard_forwarding_to_move() -> None:
    from dataclasses import replace

    for state in (None, "DISABLED", "FAULT"):
        with pytest.raises(RequestError, match=f"the driver must be ENABLED to move \\(it is {state or 'unknown'}\\)"):
            ready_to_move(replace(AT_REST, driver_state=state), 0.0)
    with pytest.raises(RequestError, match=r"the guard is stopped \(STOP\): reset it first"):
        ready_to_move(replace(AT_REST, guard_forwarding=False, guard_reason="STOP"), 0.0)


def test_the_motion_slot_lets_exactly_one_of_simultaneous_commands_start() -> None:
    slot = MotionSlot()
    started, refused = [], []
    inside = threading.Event()
    go = threading.Event()

    def first() -> str:
        inside.set()
        go.wait(5.0)
        started.append(1)
        return "first"

    t = threading.Thread(target=lambda: slot.run(first))
    t.start()
    assert inside.wait(5.0)
    for _ in range(5):
        try:
            slot.run(lambda: started.append(2))
        except BusyError as exc:
            refused.append(str(exc))
    go.set()
    t.join(5.0)
    assert started == [1] and len(refused) == 5
    assert slot.run(lambda: "again") == "again"  # free once the first has started


class FakeTime:
    """A monotonic clock the jog's sleep advances (late wake-ups injected by `late`)."""

    def __init__(self, late: dict[int, float] | None = None) -> None:
        self.t = 1000.0
        self.calls = 0
        self.late = late or {}

    def monotonic(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.calls += 1
        self.t += s + self.late.get(self.calls, 0.0)


def _jog(limit: float, asked: float, clock: FakeTime, sent: list[tuple[np.ndarray, float]], said: list[str],
         reason: str = "") -> JogRun:
    axis = JogAxis(False, np.array([1.0, 0.0, 0.0]), np.zeros(3))
    return JogRun(axis, np.array([0.0, 0.0, 1.2]), np.eye(3), JogProfile(0.01, 0.05), 1.0, limit, asked, reason,
                  "base x", "mm", 1e3, lambda p, r, t: sent.append((p.copy(), t)),
                  lambda text, level: said.append(f"{level}: {text}"), JogClock(lambda: 500.0 + clock.t - 1000.0,
                                                                               clock.monotonic, clock.sleep), 50.0, 0.1)


def test_a_step_jog_streams_its_profile_on_a_fixed_grid_stamped_a_lead_ahead_and_stops_at_its_distance() -> None:
    clock, sent, said = FakeTime(), [], []
    run = _jog(0.005, 0.005, clock, sent, said)
    run.start(None, 0.4, thread=False)
    x = np.array([p[0] for p, _ in sent])
    t = np.array([t for _, t in sent])
    assert np.allclose(np.diff(t), 0.02)  # 50 Hz grid
    assert t[0] == pytest.approx(500.0 + 0.1 + 0.02)  # stamped the lead ahead of the node clock
    assert x[-1] == pytest.approx(0.005, abs=1e-12) and np.all(np.diff(x) >= 0)
    v = np.diff(x) / 0.02
    assert v.max() <= 0.01 * (1 + 1e-9)  # within the jog speed (the profile's own bounds: test_console_core)
    assert run.outcome == "done: 5.00 mm" and said == ["info: jog base x: done: 5.00 mm"] and not run.active


def test_a_late_wake_up_advances_through_the_samples_it_missed_and_the_stream_stays_one_motion() -> None:
    clock, sent, said = FakeTime(late={10: 0.118}), [], []  # a 118 ms stall (a busy machine)
    run = _jog(0.005, 0.005, clock, sent, said)
    run.start(None, 0.4, thread=False)
    t = np.array([t for _, t in sent])
    x = np.array([p[0] for p, _ in sent])
    gaps = np.round(np.diff(t) / 0.02).astype(int)
    assert set(gaps) == {1, 6}  # one gap of the missed samples, stamped where they belong
    # position against stamp: the same profile as without the stall (the stamps carry the time)
    ref_sent: list[tuple[np.ndarray, float]] = []
    _jog(0.005, 0.005, FakeTime(), ref_sent, []).start(None, 0.4, thread=False)
    ref = {round(tt, 6): p[0] for p, tt in ref_sent}
    common = [(ref[round(tt, 6)], xx) for tt, xx in zip(t, x, strict=True) if round(tt, 6) in ref]
    assert len(common) >= len(t) - 1 and max(abs(a - b) for a, b in common) < 1e-12


def test_a_held_jog_stops_on_release_or_when_the_holds_stop_coming_and_a_boundary_is_said() -> None:
    clock, sent, said = FakeTime(), [], []
    run = _jog(0.3, 0.3, clock, sent, said)
    run.start(clock.t, 0.4, thread=False)  # nobody holds again: the dead man ends it after 0.4 s
    assert run.released_s is not None and 0.0 < run.released_s < 0.01
    assert run.s < 0.3 and run.outcome.startswith("done")
    clock, sent, said = FakeTime(), [], []
    run = _jog(0.002, 0.3, clock, sent, said, reason="leg_3 at its stroke")
    run.start(None, 0.4, thread=False)
    assert run.s == pytest.approx(0.002) and "stopped at the workspace boundary after 2.00 mm: leg_3" in run.outcome
    assert said[-1].startswith("warn: ")


def test_an_aborted_jog_publishes_nothing_more() -> None:
    clock, sent, said = FakeTime(), [], []
    run = _jog(0.3, 0.3, clock, sent, said)
    original = clock.sleep

    def sleep_then_abort(s: float) -> None:
        original(s)
        if clock.calls == 5:
            run.abort("stopped by the operator")

    run.clock.sleep = sleep_then_abort
    run.start(None, 0.4, thread=False)
    assert len(sent) == 5 and run.outcome == "aborted: stopped by the operator" and not run.active


class FakeRecorder:
    def __init__(self) -> None:
        self.returncode: int | None = None
        self.signals: list[int] = []

    def poll(self) -> int | None:
        return self.returncode

    def send_signal(self, sig: int) -> None:
        self.signals.append(sig)
        self.returncode = 0

    def wait(self, timeout: float) -> int:
        return 0

    def terminate(self) -> None:
        self.returncode = -15


def test_a_recording_takes_the_chosen_signals_topics_and_reports_what_it_subscribed(tmp_path: Path) -> None:
    import signal

    topics = recording_topics(["leg_lengths", "motor_force"], {"leg_lengths": ["js"], "motor_force": ["js", "ds"]},
                              ["safety"])
    assert topics == ["js", "ds", "safety"]
    argv = recorder_argv(["recorder"], "run1", tmp_path, topics, "/cell_a")
    assert argv == ["recorder", "--ros-args", "-p", "run_id:=run1", "-p", f"bag_dir:={tmp_path}", "-p",
                    "topics:=[js, ds, safety]", "-r", "__ns:=/cell_a"]
    fake = FakeRecorder()
    spawned: list[list[str]] = []

    def spawn(a: list[str], log: Any) -> FakeRecorder:
        spawned.append(a)
        log.write(b"[INFO] recording /cell_a/js [sensor_msgs/msg/JointState]\n")
        log.flush()
        return fake

    rec = start_recording("run1", tmp_path, topics, argv, spawn, None, clock=lambda: 7.0)
    assert spawned == [argv]
    st = rec.status(lambda t: f"/cell_a/{t}", lambda n: 0 if n.endswith("safety") else 1)
    assert st["state"] == "recording" and st["recording_topics"] == ["/cell_a/js"]
    assert st["absent_topics"] == ["/cell_a/safety"] and not st["complete"]  # ds has a publisher, not yet recorded
    with pytest.raises(RequestError, match="already recording"):
        start_recording("run2", tmp_path, topics, argv, spawn, rec)
    assert rec.stop() and fake.signals == [signal.SIGINT]
    assert rec.status(lambda t: t, lambda n: 1)["state"] == "stopped"
    (tmp_path / "run1").mkdir()
    with pytest.raises(RequestError, match="a bag named 'run1' exists"):
        start_recording("run1", tmp_path, topics, argv, spawn, rec)


@pytest.mark.parametrize(("body", "words"), [
    ({"name": "../etc"}, "plain bag name"), ({"name": "x", "signals": ["nope"]}, "unknown 'nope'"),
    ({"name": "x", "signals": "leg_lengths"}, "signals must be a list"),
])
def test_a_bad_record_request_is_refused_naming_the_field(body: dict[str, Any], words: str) -> None:
    with pytest.raises(RequestError, match=words):
        check_record_request(body, ["leg_lengths"])


@pytest.mark.parametrize(("check", "body", "words"), [
    (lambda b: commands.jog_step_distance(b, "y"), {"distance": "abc"}, "distance must be a finite number"),
    (lambda b: commands.jog_step_distance(b, "y"), {"distance": 0.0501}, "at most 0.05"),
    (lambda b: commands.jog_step_distance(b, "rz"), {"distance": 0.2}, "at most 0.174533"),
    (lambda b: commands.jog_step_distance(b, "y"), {"distance": True}, "finite number"),
    (commands.jog_direction, {"direction": 2}, "direction must be 1 or -1"),
    (commands.jog_direction, {"direction": True}, "direction must be 1 or -1"),
    (commands.goto_pose, {"position_m": [0, 0]}, "position_m and tt_rad must be 3 numbers"),
    (commands.goto_pose, {"position_m": [0, 0, float("nan")]}, "position_m must be a finite number"),
    (lambda b: commands.calibration_step(b, ["sweep_x"]), {"step": "everything"}, "step must be one of sweep_x"),
    (lambda b: commands.tracker_action_fields(b, "paste"), {"text": "  "}, "text: empty"),
    (lambda b: commands.tracker_action_fields(b, "skip"), {"target": 3}, "target must be a string"),
    (lambda b: commands.csv_seconds(b["s"]), {"s": 0.0}, r"seconds must be in \(0, 7200\]"),
])
def test_a_bad_command_field_is_refused_naming_it(check: Any, body: dict[str, Any], words: str) -> None:
    with pytest.raises(RequestError, match=words):
        check(body)


def test_good_command_fields_pass_through() -> None:
    assert commands.jog_step_distance({"distance": -0.05}, "x") == -0.05
    pos, rot = commands.goto_pose({"position_m": [0.0, 0.01, 1.2], "tt_rad": [0.0, 0.0, 0.1]})
    assert np.allclose(pos, [0.0, 0.01, 1.2]) and rot.shape == (3, 3)
    assert commands.jog_frame_axis({"axis": "rz"}) == ("base", "rz")
    assert time.monotonic() > 0


def test_the_rate_cap_allows_update_rate_on_average_in_bursts_of_two() -> None:
    from hexapod_ros.core.console.snapshot import RateCap

    cap = RateCap(20.0, 0.0)
    taken = sum(cap.take(k * 0.01) for k in range(1, 1001))  # a 100 Hz driver for 10 s
    assert 200 <= taken <= 202  # 20 Hz, plus the bucket's two at the start
    cap = RateCap(20.0, 0.0)
    assert cap.take(0.0) and cap.take(0.0) and not cap.take(0.0)  # a burst of two, then wait


def test_the_driver_and_guard_summaries_carry_the_fields_in_si() -> None:
    from types import SimpleNamespace as NS

    from hexapod_ros.core.console.snapshot import driver_summary, guard_summary

    drv = NS(state_name="ENABLED", fault="", lifecycle_state="active", moving=False, tracking_error=[1e-6] * 6,
             max_tracking_error=2e-6, motor_force=[100.0] * 6, at_hard_stop=[False] * 6, servo_rate=1000.0,
             servo_period_jitter_p99=1e-4, servo_period_jitter_max=2e-4, trajectory_state=0, trajectory_message="",
             setpoints_accepted=3, header=NS(stamp=NS(sec=100, nanosec=500_000_000)))
    d = driver_summary(drv, 101.0)
    assert d["age_s"] == pytest.approx(0.5) and d["tracking_error_m"] == [1e-6] * 6 and d["state"] == "ENABLED"
    g = guard_summary(NS(forwarding=True, reason="", violations=0, forwarded_count=5, refused_count=1))
    assert g == {"forwarding": True, "reason": "", "violations": 0, "forwarded": 5, "refused": 1}

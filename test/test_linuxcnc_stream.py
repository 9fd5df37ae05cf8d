"""The LinuxCNC backend's bridge (core.controller.linuxcnc_stream) over a fake LinuxCNC, without LinuxCNC or ROS.

The fake is written from what the driver configuration builds (core.controller.linuxcnc_driver_config): each servo
period the streamer emits the next sample of the FIFO (or, empty, counts an underrun and the stream guard latches
and holds), motion's external-offset planner lags a ramp by v|v| / 2a (follower_lead) and commands the sample
STREAM_DELAY_PERIODS after it was emitted, the drives follow, and the sampler records (commands mm, encoders mm,
the index emitted) every period. Time is the fake's: the bridge wakes every 5 ms of it."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from conftest import CONFIG
from hexapod_ros.core.controller.drive import DriverParams, DriveState, DriveStateMachine
from hexapod_ros.core.controller.linuxcnc_config import SERVO_PERIOD
from hexapod_ros.core.controller.linuxcnc_driver_config import EOFFSET_SCALE_MM, STREAM_DELAY_PERIODS, follower_lead
from hexapod_ros.core.controller.linuxcnc_stream import LinuxCncStream
from hexapod_ros.core.controller.stream_follower import CommandFollower
from hexapod_ros.core.model.as_built import AsBuiltCell, load_as_built

LEAD = 100  # servo periods of stream lead (0.1 s, the cell's)
WAKE = 5  # servo periods between the bridge's wake-ups (bridge_period 5 ms)
COUNT_M = EOFFSET_SCALE_MM * 1e-3  # m per eoffset count


class FakeLinuxCnc:
    """LinuxCNC's stream as the driver configuration builds it, period by period (see the module text)."""

    def __init__(self, start: np.ndarray, encoder_offset: np.ndarray | None = None, encoder_lag: int = 0) -> None:
        self.t = 0.0
        self.written = 0
        self.fifo: deque[tuple[int, np.ndarray]] = deque()
        self.base = start.copy()
        self.emitted: deque[tuple[int, np.ndarray]] = deque([(-1, start.copy())] * STREAM_DELAY_PERIODS)
        self.cmd = start.copy()
        self.prev_p = start.copy()
        self.encoder_offset = np.zeros(6) if encoder_offset is None else encoder_offset
        self.enc_hist: deque[np.ndarray] = deque([start.copy()] * (encoder_lag + 1), maxlen=encoder_lag + 1)
        self.rows: list[np.ndarray] = []
        self.n_underruns = 0
        self.latched = False
        self.resetting = False
        self.held_at: np.ndarray | None = None
        self.last_index = -1

    # the HAL side, one servo period at a time
    def servo(self, n: int) -> None:
        for _ in range(n):
            self.t += SERVO_PERIOD
            if self.fifo:
                idx, counts = self.fifo.popleft()
                p = self.base + counts * COUNT_M
                self.last_index = idx
            else:
                self.n_underruns += 1
                if not self.resetting:
                    self.latched = True
                idx, p = self.last_index, self.prev_p
            v = (p - self.prev_p) / SERVO_PERIOD
            self.prev_p = p
            self.emitted.append((idx, p - follower_lead(v)))  # the offset planner's lag behind a ramp
            _, commanded = self.emitted.popleft()
            if self.latched:  # the stream guard holds where it stopped (the test's stops are from rest)
                if self.held_at is None:
                    self.held_at = self.cmd.copy()
                commanded = self.held_at
            else:
                self.held_at = None
            self.cmd = commanded
            self.enc_hist.append(commanded + self.encoder_offset)
            enc = self.enc_hist[0]
            self.rows.append(np.concatenate([self.cmd * 1e3, enc * 1e3, [idx]]))

    # the StreamLink the bridge uses
    def read_samples(self) -> np.ndarray:
        rows = np.array(self.rows).reshape(-1, 13)
        self.rows = []
        return rows

    def fifo_depth(self) -> int:
        return len(self.fifo)

    def feedback(self) -> np.ndarray:
        return self.enc_hist[-1].copy()

    def write(self, counts: np.ndarray, first_index: int) -> int:
        assert first_index == self.written
        for k, c in enumerate(counts):
            self.fifo.append((first_index + k, np.asarray(c, dtype=np.int64)))
        self.written += counts.shape[0]
        return int(counts.shape[0])

    def underruns(self) -> int:
        return self.n_underruns

    def stall_latched(self) -> bool:
        return self.latched

    def rearm_begin(self) -> None:
        self.resetting, self.latched = True, False

    def rearm_end(self) -> None:
        self.resetting = False


@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    return load_as_built(CONFIG / "as_built_sim.yaml")


def _bridge(cell: AsBuiltCell, offset: float = 0.01, **fake: object
            ) -> tuple[FakeLinuxCnc, DriveStateMachine, LinuxCncStream, list[str]]:
    """The fake LinuxCNC and the bridge's stream, enabled `offset` m above mid-stroke on every leg."""
    start = cell.nominal.stroke_mid + offset
    lc = FakeLinuxCnc(start, **fake)  # type: ignore[arg-type]
    drv = DriveStateMachine(cell, DriverParams(servo_rate=1.0 / SERVO_PERIOD), CommandFollower(start))
    warnings: list[str] = []
    stream = LinuxCncStream(start, None, 10, lambda kind, text: warnings.append(f"{kind}: {text}"),
                            monotonic=lambda: lc.t)
    stream.begin(drv, lc, start, np.zeros(6, dtype=np.int64))
    assert drv.enable()[0]
    return lc, drv, stream, warnings


def _run(lc: FakeLinuxCnc, drv: DriveStateMachine, stream: LinuxCncStream, seconds: float,
         depths: list[int] | None = None) -> None:
    for _ in range(round(seconds / (WAKE * SERVO_PERIOD))):
        lc.servo(WAKE)
        stream.step(drv, lc, lambda: lc.t, LEAD)
        if depths is not None:
            depths.append(lc.fifo_depth())


def test_homing_through_the_fake_linuxcnc_is_streamed_a_lead_ahead_and_tracked_to_the_micrometre(
        cell: AsBuiltCell) -> None:
    lc, drv, stream, warnings = _bridge(cell)
    _run(lc, drv, stream, 0.1)  # the FIFO was empty until the first wake-up after enable: the guard had latched
    assert stream.rearm == 0 and not stream.held and not lc.latched  # re-armed: it follows the stream again
    before = lc.n_underruns
    assert drv.home()[0]
    depths: list[int] = []
    cmds = []
    for _ in range(60):  # 6 s: the 10 mm homing move at 50 mm/s and its ramps
        _run(lc, drv, stream, 0.1, depths)
        cmds.append(lc.cmd.copy())
    assert drv.state == DriveState.ENABLED and drv.fault == ""
    assert np.abs(lc.cmd - cell.nominal.stroke_mid).max() < 1e-6  # LinuxCNC commanded mid-stroke
    assert lc.n_underruns == before and not warnings
    # the FIFO holds the stream lead, less at most one wake-up's consumption
    assert min(depths) >= LEAD - WAKE - 1 and max(depths) <= LEAD
    # each sample against the encoders after LinuxCNC commanded it: the fake follows exactly (its lag modelled as
    # the stream leads it), so what is left is the lead's rounding to a nanometre count
    assert drv.max_tracking_error < 1e-6, drv.max_tracking_error
    legs = np.array(cmds)[:, 0]
    assert np.all(np.diff(legs) <= 1e-12)  # straight down to mid-stroke, never back
    # the state machine's clock is the time LinuxCNC commands each sample: the newest written is due LEAD + delay
    due = lc.t + (lc.fifo_depth() + STREAM_DELAY_PERIODS - 0.5) * SERVO_PERIOD
    assert abs(drv.time - due) < 1.5 * SERVO_PERIOD, (drv.time, due)


def test_the_tracking_error_is_the_sample_against_the_encoder_of_its_own_period(cell: AsBuiltCell) -> None:
    """An encoder reading 5 µm long on leg_3 is a -5 µm error there and nothing elsewhere; an encoder one period
    late during the homing ramp is an error of one period's travel (50 µm at 50 mm/s): the alignment of sample and
    encoder is the servo period, not about it."""
    offset = np.zeros(6)
    offset[2] = 5e-6
    lc, drv, stream, _ = _bridge(cell, encoder_offset=offset)
    _run(lc, drv, stream, 0.3)
    assert drv.tracking_error[2] == pytest.approx(-5e-6, abs=2e-9)
    assert np.abs(np.delete(drv.tracking_error, 2)).max() < 2e-9
    lc, drv, stream, _ = _bridge(cell, offset=0.04, encoder_lag=1)
    _run(lc, drv, stream, 0.1)
    assert drv.home()[0]
    _run(lc, drv, stream, 0.5)  # at cruise: 0.05 m/s on the fastest leg (the stream 0.1 s ahead of the encoders)
    speed = np.abs(drv.v_d).max()
    assert speed == pytest.approx(0.05, rel=0.01)
    assert np.abs(drv.tracking_error).max() == pytest.approx(speed * SERVO_PERIOD, rel=0.05)


def test_a_stream_that_runs_dry_is_a_fault_while_moving_and_a_warning_at_rest(cell: AsBuiltCell) -> None:
    lc, drv, stream, warnings = _bridge(cell)
    _run(lc, drv, stream, 0.1)
    lc.servo(150)  # the bridge held off 150 ms > the 100 ms lead, at rest
    _run(lc, drv, stream, 0.1)
    assert drv.state == DriveState.ENABLED and stream.rest_underruns == 1
    assert any(w.startswith("rest-underrun: stream underrun at rest") for w in warnings), warnings
    assert stream.rearm == 0 and not stream.held and not lc.latched  # re-armed: it follows the stream again
    assert drv.home()[0]
    _run(lc, drv, stream, 0.5)
    lc.servo(150)  # the same while homing
    _run(lc, drv, stream, 0.05)
    assert drv.state == DriveState.FAULT and "stream underrun" in drv.fault and "servo period(s)" in drv.fault
    assert stream.held
    held = lc.cmd.copy()
    _run(lc, drv, stream, 0.3)
    assert np.abs(lc.cmd - held).max() == 0.0  # the guard holds; nothing moves after the FAULT
    # a held stop is not a tracking error of the stream
    assert drv.max_tracking_error < 1e-6


def test_the_joint_states_are_every_tenth_periods_encoders_stamped_with_their_periods(cell: AsBuiltCell) -> None:
    lc, drv, stream, _ = _bridge(cell)
    _run(lc, drv, stream, 0.1)
    stream.take_joint_states()
    assert drv.home()[0]
    t_before = lc.t
    encs = {}  # the fake's encoders after each period, by the period's time
    for _ in range(40):
        for _ in range(WAKE):
            lc.servo(1)
            encs[round(lc.t, 6)] = lc.enc_hist[-1].copy()
        stream.step(drv, lc, lambda: lc.t, LEAD)
    due = stream.take_joint_states()
    assert len(due) == 20  # 200 periods, one in ten
    stamps = np.array([t for t, _ in due])
    assert np.allclose(np.diff(stamps), 10 * SERVO_PERIOD, atol=1e-9) and stamps[0] > t_before
    # each is the encoders of the period it is stamped with, and they move (homing)
    assert all(np.abs(enc - encs[round(t, 6)]).max() == 0.0 for t, enc in due)
    assert np.abs(due[-1][1] - due[0][1]).max() > 1e-4

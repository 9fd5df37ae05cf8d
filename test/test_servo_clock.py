"""core.controller.servo_clock: the driver's reading of LinuxCNC's servo clock (issue 27's timing), against
a simulated servo thread that is descheduled and catches up, as LinuxCNC's does on a kernel without
PREEMPT_RT (the node test stalls the real one: test_node_cell.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.controller.servo_clock import ServoClock

P = 1e-3  # s: the servo period
WAKE = 5e-3  # s: the bridge's wake-up period


def consumed_at(t: np.ndarray, stalls: list[tuple[float, float]]) -> np.ndarray:
    """Periods a servo thread started at 0 has run by time t (s, shape (N,)): one per period, except that each
    (start, length) stall holds it, after which it runs the late periods back to back (10 per period) until it
    is on time again. A plain loop over 0.1 ms steps: the oracle."""
    out = np.empty(t.size)
    done, clock = 0.0, 0.0
    for j, tj in enumerate(t):
        while clock < tj:
            clock += 1e-4
            held = any(s <= clock < s + length for s, length in stalls)
            if not held:  # on time it keeps up with the clock; late, it runs up to 10 periods per period
                done = min(clock / P, done + 10.0 * 1e-4 / P)
        out[j] = np.floor(done + 1e-9)
    return out


def readings(t: np.ndarray, consumed: np.ndarray) -> np.ndarray:
    """The anchor each reading gives (the node's formula without the constant stream delay)."""
    return t - consumed * P


def test_a_stall_while_moving_never_moves_the_anchor_and_is_counted() -> None:
    t = np.arange(1, 400) * WAKE
    est = readings(t, consumed_at(t, [(0.5003, 0.006), (1.2001, 0.012)]))
    clock = ServoClock(P)
    anchors = np.array([clock.reading(e, True, at_rest=False) for e in est])
    assert clock.late_readings >= 2  # the stalls were seen: readings more than 3 periods off
    assert clock.reanchorings == 0
    # the anchor moves at most by the smoothing of the readings within the tolerance: far less than a period
    assert np.ptp(anchors[5:]) < 0.3 * P, np.ptp(anchors[5:])
    assert max(clock.timing) > 3 * P  # the late readings are the timing error it reports


def test_a_persistent_offset_re_anchors_only_at_rest_and_only_once_it_persists() -> None:
    clock = ServoClock(P, persist=20)
    for k in range(50):
        clock.reading(0.0 + 1e-5 * (k % 3), True, at_rest=False)
    a0 = clock.anchor
    assert a0 is not None and abs(a0) < 1e-4
    for _ in range(100):  # LinuxCNC lost 7 periods for good, while the legs move: held
        assert clock.reading(7e-3, True, at_rest=False) == a0
    assert clock.reanchorings == 0 and clock.late_readings == 100
    assert clock.reading(7e-3, True, at_rest=True) == 7e-3  # at rest, after it persisted: followed
    assert clock.reanchorings == 1
    for k in range(19):  # an offset that appears at rest: not before it has persisted over 20 readings
        assert clock.reading(12e-3, True, at_rest=True) == 7e-3, k
    assert clock.reading(12e-3, True, at_rest=True) == 12e-3
    assert clock.reanchorings == 2


def test_an_offset_that_does_not_agree_with_itself_is_never_followed() -> None:
    clock = ServoClock(P, persist=20)
    clock.reading(0.0, True, at_rest=True)
    for k in range(200):  # 4 ms, then 6 ms: off, but not one offset
        assert clock.reading(4e-3 + 2e-3 * (k % 2), True, at_rest=True) == 0.0
    assert clock.reanchorings == 0


def test_clean_readings_within_the_tolerance_are_followed_smoothly_and_unclean_ones_are_not() -> None:
    rng = np.random.default_rng(5)
    clock = ServoClock(P)
    clock.reading(0.0, True, at_rest=False)
    for _ in range(600):  # the true anchor is 1 ms later; each reading is within half a period of it
        clock.reading(1e-3 + rng.uniform(-0.5, 0.5) * P, True, at_rest=False)
    assert clock.anchor is not None and abs(clock.anchor - 1e-3) < 0.1 * P
    a = clock.anchor
    for _ in range(50):
        clock.reading(a + 2e-3, False, at_rest=False)  # read while descheduled: says nothing
    assert clock.anchor == a


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(min_value=3.01e-3, max_value=0.5), min_size=1, max_size=40),
       st.lists(st.booleans(), min_size=1, max_size=40))
def test_while_moving_no_reading_beyond_the_tolerance_moves_the_anchor(offsets: list[float], signs: list[bool]) -> None:
    clock = ServoClock(P)
    clock.reading(0.0, True, at_rest=False)
    for k, off in enumerate(offsets):
        s = 1.0 if signs[k % len(signs)] else -1.0
        assert clock.reading(s * off, True, at_rest=False) == 0.0
    assert clock.late_readings == len(offsets) and clock.reanchorings == 0


def _slewed_by_a_plain_loop(clock: ServoClock, first: int, n: int, previous: float) -> np.ndarray:
    """The oracle: each sample placed a period after the one before, plus the share slew_gain of its offset from
    the anchor, at most max_slew."""
    assert clock.anchor is not None
    out, t = [], previous
    for k in range(first, first + n):
        off = clock.anchor + k * clock.period - (t + clock.period)
        t = t + clock.period + max(-clock.max_slew, min(clock.max_slew, clock.slew_gain * off))
        out.append(t)
    return np.array(out)


@settings(max_examples=80, deadline=None)
@given(st.floats(min_value=-3e-3, max_value=3e-3), st.integers(min_value=1, max_value=400),
       st.integers(min_value=0, max_value=10**6))
def test_while_moving_the_samples_clock_slews_to_the_anchor_as_a_plain_loop_does(
        offset: float, n: int, first: int) -> None:
    clock = ServoClock(P)
    clock.reading(0.0, True, at_rest=True)
    previous = (first - 1) * P - offset  # the last sample placed `offset` s off the anchor's time for it
    got = clock.sample_times(first, n, previous)
    want = _slewed_by_a_plain_loop(clock, first, n, previous)
    assert np.allclose(got, want, rtol=0.0, atol=1e-10), np.abs(got - want).max()  # times up to 1000 s: round-off
    spacing = np.diff(np.concatenate([[previous], got]))
    assert np.all(np.abs(spacing - P) <= clock.max_slew + 1e-10)  # never a step of the clock


def test_a_step_of_the_anchor_while_moving_changes_the_speed_by_at_most_max_slew_and_is_taken_out() -> None:
    """The legs at 50 mm/s on the samples' times: the anchor moved by a smoothed reading of 3 periods off (the
    largest the tolerance lets through, gain x 3 ms = 60 us). Placed on the anchor at once, the samples stepped
    the leg by 3 um (an acceleration of 3 m/s^2 for one period); slewed, the largest acceleration is
    v x max_slew / T^2 and the offset is taken out."""
    clock = ServoClock(P)
    clock.reading(0.0, True, at_rest=True)
    times = list(clock.sample_times(0, 100, None))
    clock.reading(3e-3, True, at_rest=False)  # the anchor moves by gain x 3 ms
    assert clock.anchor is not None and abs(clock.anchor - 6e-5) < 1e-12
    k = 100
    for _ in range(300):  # wake-ups of 5 samples
        times += list(clock.sample_times(k, 5, times[-1]))
        k += 5
    t = np.array(times)
    x = 0.05 * t  # a leg at 50 mm/s on the samples' clock
    acc = np.abs(np.diff(x, 2)) / P**2
    assert acc.max() <= 0.05 * clock.max_slew / P**2 * 1.000001, acc.max()
    assert abs(t[-1] - (clock.anchor + (k - 1) * P)) < 1e-6  # converged to the anchor: 60 us taken out
    stepped = np.concatenate([np.arange(100) * P, clock.anchor + np.arange(100, k) * P])
    assert np.abs(np.diff(0.05 * stepped, 2)).max() / P**2 > 2.9  # what placing on the anchor did


def test_the_timing_statistics_are_the_readings_while_moving() -> None:
    """At rest the samples' timing moves nothing (and the bridge reads the clock eight times less often): a hold-off
    there must not fill the statistics the driver reports for the motions after it."""
    clock = ServoClock(P)
    clock.reading(0.0, True, at_rest=True)
    for _ in range(50):
        clock.reading(0.2e-3, True, at_rest=True)
        clock.reading(0.06, True, at_rest=True)  # a stall at rest: 60 ms off
    assert len(clock.timing) == 0
    clock.reading(0.3e-3, True, at_rest=False)
    clock.reading(0.05, True, at_rest=False)
    assert len(clock.timing) == 2 and max(clock.timing) > 0.04

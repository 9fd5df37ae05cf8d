"""The driver's motion buffer (core.motion.leg_trajectory) and the batched simulated servo, against independent
oracles: closed-form trajectories, the period-by-period stepping, the numpy twins of the compiled kernels."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIG
from hexapod_ros.core.controller.simulated import DriveState, SimulatedDriver
from hexapod_ros.core.model.as_built import AsBuiltCell, load_as_built
from hexapod_ros.core.motion.leg_trajectory import LegSegment, QueueLimits, TrajectoryQueue, TrajectoryState
from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams

DIRECTION = np.array([1.0, -0.5, 0.3, 0.8, -1.0, 0.2])


@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    return load_as_built(CONFIG / "as_built_sim.yaml")


def quintic(t: np.ndarray, duration: float, distance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form rest-to-rest quintic s(t), s'(t), s''(t) (the oracle of the interpolation)."""
    s = np.clip(t / duration, 0.0, 1.0)
    return (distance * (10 * s**3 - 15 * s**4 + 6 * s**5), distance * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration,
            distance * (60 * s - 180 * s**2 + 120 * s**3) / duration**2)


def segments(x0: np.ndarray, start: float, duration: float = 2.0, distance: float = 0.05, dt: float = 0.01,
             cut: int = 100, traj_id: int = 7) -> list[LegSegment]:
    tf = np.arange(0.0, duration + 1e-9, dt)
    pos, vel, _ = quintic(tf, duration, distance)
    bounds = [(0, cut), (cut, tf.size)]
    return [LegSegment(traj_id, j, start + tf[lo], tf[lo:hi] - tf[lo], x0 + pos[lo:hi, None] * DIRECTION,
                       vel[lo:hi, None] * DIRECTION, last=j == len(bounds) - 1) for j, (lo, hi) in enumerate(bounds)]


def test_hermite_interpolation_of_the_segments_follows_the_closed_form() -> None:
    q = TrajectoryQueue()
    x0 = np.full(6, 1.4)
    for seg in segments(x0, 1.0):
        ok, why = q.offer(seg, 0.0, x0, True)
        assert ok, why
    t = np.linspace(0.5, 3.5, 3001)
    xs = np.array([q.desired(float(tt)).x for tt in t])
    pos, vel, acc = quintic(t - 1.0, 2.0, 0.05)
    assert np.abs(xs - (x0 + pos[:, None] * DIRECTION)).max() < 1e-7  # cubic Hermite at 10 ms: < 0.1 um
    q2 = TrajectoryQueue()
    for seg in segments(x0, 1.0):
        q2.offer(seg, 0.0, x0, True)
    m, xb, vb, ab = q2.desired_many(t)
    assert m == int(np.searchsorted(t, 3.0))  # everything before the queue's end, at once
    assert np.abs(xb - xs[:m]).max() < 1e-15
    assert np.abs(vb - vel[:m, None] * DIRECTION).max() < 2e-5
    assert np.abs(ab - acc[:m, None] * DIRECTION).max() < 0.01
    assert q.desired(3.2).state == TrajectoryState.DONE


@pytest.mark.parametrize(("change", "needle"), [
    (lambda s: LegSegment(s.trajectory_id, s.sequence, s.start, s.time_from_start, s.positions + 1e-4 * (
        np.arange(s.positions.shape[0])[:, None] == 3) * np.eye(6)[2], s.velocities), "leg_3 jumps between samples"),
    (lambda s: LegSegment(s.trajectory_id, s.sequence, s.start, s.time_from_start, s.positions,
                          s.velocities + 0.3 * np.eye(6)[4] * (np.arange(s.positions.shape[0])[:, None] == 5)),
     "leg_5 jumps"),
    (lambda s: LegSegment(s.trajectory_id, s.sequence, s.start, s.time_from_start, s.positions,
                          s.velocities * 20), "velocity"),
    (lambda s: LegSegment(s.trajectory_id, s.sequence, s.start, s.time_from_start, s.positions * np.nan,
                          s.velocities), "non-finite"),
    (lambda s: LegSegment(s.trajectory_id, s.sequence, s.start, s.time_from_start[::-1].copy(), s.positions,
                          s.velocities), "not increasing"),
])
def test_a_bad_first_segment_is_refused_with_the_leg_named(change, needle: str) -> None:  # type: ignore[no-untyped-def]
    q = TrajectoryQueue()
    x0 = np.full(6, 1.4)
    seg = change(segments(x0, 1.0)[0])
    ok, why = q.offer(seg, 0.0, x0, True)
    assert not ok and needle in why, why
    assert q.state == TrajectoryState.NONE  # nothing queued


def test_joins_replace_late_start_and_dry_queue() -> None:
    x0 = np.full(6, 1.4)
    segs = segments(x0, 1.0)
    # a second segment that does not join the first: refused, and the running trajectory aborted
    q = TrajectoryQueue()
    assert q.offer(segs[0], 0.0, x0, True)[0]
    bad = LegSegment(7, 1, segs[1].start, segs[1].time_from_start, segs[1].positions + 2e-3, segs[1].velocities)
    ok, why = q.offer(bad, 0.5, x0, True)
    assert not ok and "does not join segment 0" in why and q.state == TrajectoryState.ABORTED
    # out of order
    q = TrajectoryQueue()
    q.offer(segs[0], 0.0, x0, True)
    ok, why = q.offer(LegSegment(7, 5, segs[1].start, segs[1].time_from_start, segs[1].positions, segs[1].velocities),
                      0.5, x0, True)
    assert not ok and "segment 1 expected" in why
    # a first segment that arrives late is shifted, not jumped into
    q = TrajectoryQueue()
    ok, _ = q.offer(segs[0], 1.25, x0, True)
    assert ok and q.offset == pytest.approx(0.25)
    assert np.abs(q.desired(1.26).x - x0).max() < 1e-6  # starts from rest at x0, a quarter second late
    # the queue running dry before the last segment: reported
    q = TrajectoryQueue()
    q.offer(segs[0], 0.0, x0, True)
    d = q.desired(1.0 + segs[0].time_from_start[-1] + 0.01)
    assert d.dry and np.abs(d.v).max() > 0.01
    # REPLACE in the future joins exactly; in the past it is refused
    q = TrajectoryQueue(QueueLimits())
    for s in segs:
        q.offer(s, 0.0, x0, True)
    k = 120
    rep = LegSegment(7, 2, segs[1].start + segs[1].time_from_start[k - 100], np.array([0.0, 0.01]),
                     segs[1].positions[k - 100 : k - 98], segs[1].velocities[k - 100 : k - 98], replace=True, last=True)
    ok, why = q.offer(rep, 1.5, x0, True)
    assert ok, why
    assert q.queued_until == pytest.approx(segs[1].start - 1.0 + segs[1].time_from_start[k - 99])
    late = LegSegment(7, 3, 1.2, np.array([0.0]), segs[0].positions[20:21], segs[0].velocities[20:21], replace=True)
    ok, why = q.offer(late, 1.5, x0, True)
    assert not ok and "already past" in why


def test_batched_servo_is_identical_to_period_by_period_stepping(cell: AsBuiltCell) -> None:
    results = []
    for batched in (False, True):
        drv = SimulatedDriver(cell, seed=3)
        drv.enable()
        for seg in segments(drv.x_d.copy(), 0.5):
            ok, why = drv.offer_segment(seg)
            assert ok, why
        times = np.arange(1, 3501) * 1e-3
        if batched:
            meas = np.vstack([drv.step_many(times[b : b + 10])[0] for b in range(0, times.size, 10)])
        else:
            meas = []
            for t in times:
                drv.step(float(t))
                meas.append(drv.measured.copy())
            meas = np.array(meas)
        results.append((meas, drv.queue.max_tracking_error, drv.tracking_error.copy(), drv.state, drv.queue.state))
    (a, ea, ta, sa, qa), (b, eb, tb, sb, qb) = results
    assert np.array_equal(a, b) and ea == eb and np.array_equal(ta, tb) and sa == sb and qa == qb
    assert qa == TrajectoryState.DONE and sa == DriveState.ENABLED
    assert ea < 0.02e-3  # the trajectory handed over ahead is tracked to a few micrometres


def test_a_queue_that_runs_dry_stops_under_control_with_a_fault(cell: AsBuiltCell) -> None:
    drv = SimulatedDriver(cell, seed=4)
    drv.enable()
    first = segments(drv.x_d.copy(), 0.2)[0]  # the second segment never comes
    assert drv.offer_segment(first)[0]
    t = np.arange(1, 3001) * 1e-3
    speed = []
    for b in range(0, t.size, 10):
        drv.step_many(t[b : b + 10])
        speed.append(np.abs(drv.v_d).max())
    assert drv.state == DriveState.FAULT and "queue ran dry" in drv.fault
    speed = np.array(speed)
    assert speed.max() > 0.01 and speed[-1] == 0.0
    assert np.abs(drv.bank.v).max() < 2e-3  # the real legs at rest too
    ok, why = drv.offer_segment(segments(drv.x_d.copy(), 4.0)[1])  # a late segment is not followed
    assert not ok and "FAULT" in why


def test_a_discontinuous_segment_faults_the_drive_naming_the_leg(cell: AsBuiltCell) -> None:
    drv = SimulatedDriver(cell, seed=5)
    drv.enable()
    segs = segments(drv.x_d.copy(), 0.2)
    assert drv.offer_segment(segs[0])[0]
    drv.step_many(np.arange(1, 501) * 1e-3)
    bad = LegSegment(7, 1, segs[1].start, segs[1].time_from_start, segs[1].positions + 1e-3 * np.eye(6)[1],
                     segs[1].velocities)
    ok, why = drv.offer_segment(bad)
    assert not ok and "leg_2" in why and "does not join" in why
    drv.step_many(np.arange(501, 2001) * 1e-3)
    assert drv.state == DriveState.FAULT and "leg_2" in drv.fault


def test_the_jog_stream_and_a_trajectory_exclude_each_other(cell: AsBuiltCell) -> None:
    drv = SimulatedDriver(cell, seed=6)
    drv.enable()
    assert drv.offer_segment(segments(drv.x_d.copy(), 0.5)[0])[0]
    ok, why = drv.setpoint(0.1, drv.x_d)
    assert not ok and "trajectory 7 is executing" in why
    drv2 = SimulatedDriver(cell, seed=6)
    drv2.enable()
    assert drv2.setpoint(0.05, drv2.x_d.copy(), arrival=0.0)[0]
    ok, why = drv2.offer_segment(segments(drv2.x_d.copy(), 0.5)[0])
    assert not ok and "jog stream is active" in why


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans(), st.sampled_from([0.0, 0.2e-3]), st.sampled_from([0.0, 0.3e-3]))
def test_the_compiled_actuator_period_is_its_numpy_twin(seed: int, servo_on: bool, periodic: float,
                                                        play: float) -> None:
    import dataclasses

    rng = np.random.default_rng(seed)
    cellm = load_as_built(CONFIG / "as_built_sim.yaml")
    errors = dataclasses.replace(cellm.actuator_errors, amplitude=np.full(6, periodic),
                                 phase=np.linspace(0.0, 5.0, 6))  # with a lead screw's periodic error too
    banks = []
    for _ in range(2):
        r = np.random.default_rng(seed)
        banks.append(ActuatorBank(ActuatorParams(), errors, cellm.hard_stop_min, cellm.hard_stop_max,
                                  np.full(6, 1.4), 1e-3, r, np.full(6, play)))
    x_d = banks[0].measured + rng.uniform(-1e-3, 1e-3, 6)
    v_d, a_d, load = rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.5, 0.5, 6), rng.uniform(3e3, 6e3, 6)
    for _ in range(50):
        banks[0].step(x_d, v_d, a_d, load, servo_on)
        banks[1].step_reference(x_d, v_d, a_d, load, servo_on)
    for name in ("x", "v", "force", "integral", "measured", "measured_velocity", "rod"):
        assert np.allclose(getattr(banks[0], name), getattr(banks[1], name), rtol=1e-12, atol=1e-12), name


def test_a_trajectory_after_a_jog_ends_where_it_ends_not_back_at_the_jog(cell: AsBuiltCell) -> None:
    """Found by the operator console's browser test: after a jog stream had ended (at rest, its last
    setpoints still held by the driver), a trajectory ran to its end and the driver then went back to
    the jog's last setpoint, a step of the whole trajectory's length. The trajectory takes over the
    stream: at its end the driver holds the trajectory's end."""
    drv = SimulatedDriver(cell, seed=8)
    drv.enable()
    x0 = drv.x_d.copy()
    t = 0.0
    for k in range(60):  # a 0.4 mm jog at 50 Hz, then held
        t = (k + 1) * 0.02
        assert drv.setpoint(t, x0 + 1e-5 * min(k, 40) * DIRECTION, arrival=t)[0]
        drv.step_many(np.arange(1, 21) * 1e-3 + t - 0.02)
    drv.step_many(np.arange(1, 1001) * 1e-3 + t)  # a second at rest after the stream's last setpoint
    x1 = drv.x_d.copy()
    for seg in segments(x1, t + 1.2):
        ok, why = drv.offer_segment(seg)
        assert ok, why
    drv.step_many(np.arange(1, 4001) * 1e-3 + t + 1.0)
    assert drv.queue.state == TrajectoryState.DONE and drv.state == DriveState.ENABLED
    end = x1 + 0.05 * DIRECTION
    assert np.abs(drv.x_d - end).max() < 1e-9, (drv.x_d - end) * 1e3
    assert np.abs(drv.measured - end).max() < 20e-6

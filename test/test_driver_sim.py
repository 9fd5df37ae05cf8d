"""The simulated driver and actuators: tracking, as-built errors, stops, watchdog, refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG
from hexapod_ros.core.controller.simulated import DriverParams, DriveState, SimulatedDriver
from hexapod_ros.core.errors import ConfigurationError, GeometryError
from hexapod_ros.core.model.as_built import ActuatorErrors, AsBuiltCell, load_as_built
from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams


@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    return load_as_built(CONFIG / "as_built_sim.yaml")


def _ramp(driver: SimulatedDriver, direction: np.ndarray, speed: float, seconds: float, t_start: float = 0.0
          ) -> tuple[np.ndarray, np.ndarray]:
    """Stream a smooth start then constant leg velocity; returns (times, tracking errors)."""
    x0 = driver.x_d.copy()
    n = round(seconds / driver.dt)
    errs = np.zeros((n, 6))
    times = np.zeros(n)
    t_acc = 0.3
    for k in range(n):
        t = t_start + (k + 1) * driver.dt
        tau = t - t_start
        s = speed * tau**2 / (2 * t_acc) if tau < t_acc else speed * (t_acc / 2 + tau - t_acc)
        ok, why = driver.setpoint(t, x0 + direction * s, arrival=t)
        assert ok, why
        driver.step(t)
        errs[k], times[k] = driver.tracking_error, t
    return times, errs


def test_as_built_file_has_the_papers_magnitudes(cell: AsBuiltCell) -> None:
    da = np.linalg.norm(cell.base_joint_errors, axis=1) * 1e3
    db = np.linalg.norm(cell.platform_joint_errors, axis=1) * 1e3
    both = np.concatenate([da, db])
    assert 0.4 <= both.min() and both.max() <= 2.4  # Tables 2-3: 0.43 .. 2.35 mm
    lengths = np.linspace(1.1834, 1.6103, 3)
    rel = np.abs(cell.actuator_errors.real_from_commanded(lengths[:, None] * np.ones(6)) - lengths[:, None]) / lengths[:, None]
    assert 0.0005 <= rel.max() <= 0.01  # Table 4: 0.1 .. 0.9 % of length
    # leg 5 as Table 4: -10.7 mm at 1183.64 mm
    assert cell.actuator_errors.real_from_commanded(np.full(6, 1.18364))[4] - 1.18364 == pytest.approx(-0.0107, abs=1e-4)


def test_steady_velocity_tracking_error_is_below_50_microns(cell: AsBuiltCell) -> None:
    drv = SimulatedDriver(cell, seed=1)
    assert drv.enable()[0]
    direction = np.array([1.0, -0.5, 0.3, 0.8, -1.0, 0.2])
    _, errs = _ramp(drv, direction, 0.05, 2.5)
    steady = errs[1000:]  # after the acceleration and the servo's settling
    assert np.abs(steady).max() < 0.05e-3
    assert np.sqrt((steady**2).mean()) < 0.01e-3


def test_commanded_lengths_are_not_the_real_ones(cell: AsBuiltCell) -> None:
    """The encoder follows the command; the real legs differ by the actuator error (Table 4)."""
    drv = SimulatedDriver(cell, seed=2)
    drv.enable()
    for k in range(300):
        drv.step((k + 1) * drv.dt)
    cmd = drv.measured
    real = drv.real_lengths
    expected = cell.actuator_errors.real_from_commanded(cmd)
    assert np.abs(real - expected).max() < 3e-6  # encoder resolution and noise
    assert np.abs(real - cmd).max() > 1e-3  # millimetres, as on the real machine


def test_lost_stream_stops_under_control_then_faults_at_the_watchdog(cell: AsBuiltCell) -> None:
    params = DriverParams()
    drv = SimulatedDriver(cell, params, seed=3)
    drv.enable()
    times, _ = _ramp(drv, np.array([1.0, 1, 1, 1, 1, 1]), 0.05, 1.0)
    t_last = times[-1]
    v = []
    states = []
    t = t_last
    for _ in range(400):
        t += drv.dt
        drv.step(t)
        v.append(drv.v_d.copy())
        states.append(drv.state)
    v = np.array(v)
    speed = np.abs(v).max(axis=1)
    t_rel = np.arange(1, 401) * drv.dt
    # extrapolated until the stream is late by extrapolation_limit, then decelerated to rest
    assert speed[int(0.8 * params.extrapolation_limit / drv.dt)] == pytest.approx(0.05, rel=1e-6)
    stopped_at = t_rel[np.argmax(speed < 1e-9)]
    assert stopped_at < params.watchdog_timeout
    decel = np.abs(np.diff(v, axis=0)).max() / drv.dt
    assert decel <= params.stop_deceleration * 1.01
    assert states[-1] == DriveState.FAULT and "watchdog" in drv.fault
    fault_at = t_rel[states.index(DriveState.FAULT)]
    assert stopped_at <= fault_at <= params.watchdog_timeout  # at rest and faulted within the watchdog time
    # a stream that resumes is not followed: the drive stays in FAULT until enabled again
    ok, why = drv.setpoint(t + drv.dt, drv.x_d)
    assert not ok and "FAULT" in why
    # the real legs have come to rest too
    assert np.abs(drv.bank.v).max() < 2e-3
    ok, msg = drv.enable()
    assert ok and "fault cleared" in msg and drv.state == DriveState.ENABLED


@pytest.mark.parametrize("speed", [0.0, 2e-5, 0.9e-4])
def test_a_stream_that_ends_below_the_moving_velocity_holds_it_does_not_creep(cell: AsBuiltCell, speed: float) -> None:
    """A stream whose last segment is slower than moving_velocity ends without the watchdog: the driver
    extrapolates it extrapolation_limit at most, then holds (no motion without a setpoint)."""
    params = DriverParams()
    assert speed < params.moving_velocity
    drv = SimulatedDriver(cell, params, seed=5)
    drv.enable()
    x0 = drv.x_d.copy()
    t = 0.0
    for _ in range(200):  # 0.2 s of a slow steady stream
        t += drv.dt
        assert drv.setpoint(t, x0 + speed * t, arrival=t)[0]
        drv.step(t)
    t_last, x_last = t, x0 + speed * t
    for _ in range(3000):  # 3 s with no setpoint
        t += drv.dt
        drv.step(t)
    # oracle: the last setpoint carried on at its speed for extrapolation_limit, no further
    assert np.abs(drv.x_d - x_last).max() <= speed * params.extrapolation_limit + 1e-12
    assert np.abs(drv.v_d).max() == 0.0 and drv.state == DriveState.ENABLED and not drv.moving
    assert t - t_last > 10 * params.extrapolation_limit


def test_setpoints_beyond_the_stroke_or_jumping_are_refused_with_a_fault(cell: AsBuiltCell) -> None:
    drv = SimulatedDriver(cell, seed=4)
    drv.enable()
    x = drv.x_d.copy()
    x[2] = cell.nominal.stroke_max[2] + 1e-3
    ok, why = drv.setpoint(0.001, x)
    assert not ok and "leg_3" in why and "stroke" in why
    for k in range(200):
        drv.step((k + 1) * drv.dt)
    assert drv.state == DriveState.FAULT and "leg_3" in drv.fault
    drv.enable()
    x = drv.x_d.copy()
    x[0] += 0.01
    ok, why = drv.setpoint(1.0, x)
    assert not ok and "jumps" in why and "leg_1" in why
    drv2 = SimulatedDriver(cell, seed=5)
    drv2.enable()
    ok, why = drv2.setpoint(0.001, np.full(6, np.nan))
    assert not ok and "finite" in why
    ok, why = SimulatedDriver(cell).setpoint(0.001, np.full(6, 1.4))
    assert not ok and "DISABLED" in why


def test_home_disable_and_stop(cell: AsBuiltCell) -> None:
    start = cell.nominal.stroke_mid + np.array([0.02, -0.01, 0.0, 0.01, 0.0, -0.02])
    drv = SimulatedDriver(cell, initial_lengths=start, seed=6)
    assert not drv.home()[0]  # needs ENABLED
    drv.enable()
    ok, msg = drv.home()
    assert ok and "homing" in msg
    t = 0.0
    while drv.state == DriveState.HOMING and t < 10:
        t += drv.dt
        drv.step(t)
        if 0.5 < t < 0.6:
            ok, why = drv.disable()
            assert not ok and "moving" in why
    assert drv.state == DriveState.ENABLED
    assert np.abs(drv.measured - cell.nominal.stroke_mid).max() < 5e-6
    assert drv.disable()[0] and drv.state == DriveState.DISABLED


def test_hard_stop_stops_the_leg_dead() -> None:
    err = ActuatorErrors(np.zeros(6), np.zeros(6))
    bank = ActuatorBank(ActuatorParams(), err, np.full(6, 1.14), np.full(6, 1.654), np.full(6, 1.65), 0.001)
    for _ in range(300):
        bank.step(np.full(6, 1.70), np.zeros(6), np.zeros(6), np.zeros(6), True)
        if bank.at_hard_stop.any():
            break
    assert bank.at_hard_stop.all() and np.all(bank.x == 1.654) and np.all(bank.v == 0)


def test_bad_as_built_files_are_refused(tmp_path: Path) -> None:
    text = (CONFIG / "as_built_sim.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("units: {length: mm}", "units: {length: furlong}"))
    with pytest.raises(GeometryError, match=r"units\.length"):
        load_as_built(bad, CONFIG / "moog_5000e.yaml")
    bad.write_text(text.replace("  leg_3: [ 0.30,  0.25,  0.18]", "  leg_3: [0.3, .nan, 0.18]"))
    with pytest.raises(GeometryError, match=r"base_joint_errors\.leg_3"):
        load_as_built(bad, CONFIG / "moog_5000e.yaml")
    bad.write_text(text.replace("    leg_2: -0.0020", "    leg_2: 0.2"))
    with pytest.raises(GeometryError, match="gain"):
        load_as_built(bad, CONFIG / "moog_5000e.yaml")
    with pytest.raises(ConfigurationError, match="servo_rate"):
        DriverParams(servo_rate=200.0)


def test_gains_retuned_at_rest_are_bumpless_and_refused_while_moving(cell: AsBuiltCell) -> None:
    """The paper's retrofit asked for access to the controller gains. At rest the integral term holds
    the 2.5 t platform; a new integral gain must not change the force it holds (the integral state is
    rescaled), and a changed gain must change how the legs track. While moving, refused."""
    from dataclasses import replace

    drv = SimulatedDriver(cell, seed=3)
    assert drv.enable()[0]
    t = 0.0
    for _ in range(3000):  # settle at rest: the integral carries the load
        t += drv.dt
        drv.step(t)
    held = []
    for _ in range(200):  # the force held, averaged over the encoder noise (about 100 N a period)
        t += drv.dt
        drv.step(t)
        held.append(drv.bank.force.copy())
    force = np.mean(held, axis=0)
    assert np.abs(force).min() > 1000.0  # the legs hold a 2.5 t platform
    assert drv.retune(actuator=replace(drv.bank.p, integral_corner=4.0, position_gain=60.0)) == ""
    after = []
    for _ in range(20):
        t += drv.dt
        drv.step(t)
        after.append(drv.bank.force.copy())
    # the force held is the same right after the change (the old integral state with the halved Ki
    # would drop the integral force, which is nearly all of it, by half for these first periods)
    assert np.abs(np.mean(after, axis=0) - force).max() < 0.03 * np.abs(force).min()
    for _ in range(500):
        t += drv.dt
        drv.step(t)
    assert np.abs(drv.measured - drv.x_d).max() < 5e-6  # still holding
    # the retuned position loop answers a 0.5 mm step with its own time constant, 1/Kp
    def rise_time(d: SimulatedDriver, t0: float) -> float:
        target = d.x_d + 0.5e-3
        ok, why = d.setpoint(t0 + d.dt, target, arrival=t0)
        assert ok, why
        start = d.measured.copy()
        for k in range(1, 400):
            d.setpoint(t0 + k * d.dt, target, arrival=t0 + k * d.dt)
            d.step(t0 + k * d.dt)
            if np.all(d.measured - start > 0.63 * 0.5e-3):
                return k * d.dt
        return float("inf")

    ref = SimulatedDriver(cell, seed=3)
    ref.enable()
    for k in range(1, 3000):
        ref.step(k * ref.dt)
    fast, slow = rise_time(ref, 3.0), rise_time(drv, t)
    assert slow > 1.8 * fast, (fast, slow)  # Kp 150 -> 60 1/s: 2.5 times slower in theory
    t += 0.4
    drv.setpoint(t, drv.x_d + 1e-3, arrival=t)  # a new target: the legs move
    drv.step(t + drv.dt)
    assert "refused while" in drv.retune(actuator=replace(drv.bank.p, position_gain=150.0))  # moving
    assert "servo_rate" in SimulatedDriver(cell).retune(params=replace(DriverParams(), servo_rate=2000.0))
    with pytest.raises(ConfigurationError, match="moving_mass"):
        SimulatedDriver(cell).bank.set_params(replace(ActuatorParams(), moving_mass=100.0))


def test_enable_without_an_integral_term_holds_the_platform_with_a_finite_static_error(cell: AsBuiltCell) -> None:
    """integral_corner 0 ('none') is a valid drive: enable presets no holding force (there is no integrator to
    preset; it was load / 0 = inf), the position loop takes the 2.5 t platform's load with a static error of
    load / (Kp Kv), and the legs stay put. With the integrator, the preset holds the load with no error."""
    from dataclasses import replace

    for corner in (0.0, 8.0):
        drv = SimulatedDriver(cell, actuator=replace(ActuatorParams(), integral_corner=corner), seed=9)
        assert drv.enable()[0]
        assert np.all(np.isfinite(drv.bank.integral))
        x0 = drv.measured.copy()
        drv.step_many(1e-3 * np.arange(1, 2001))
        sag = np.abs(drv.measured - x0).max()
        p = drv.bank.p
        static = float(np.max(np.abs(drv.load))) / (p.position_gain * p.velocity_gain)  # P over the velocity loop
        assert np.all(np.isfinite(drv.measured)) and drv.state == DriveState.ENABLED
        if corner == 0.0:
            assert 0.3 * static < sag < 3.0 * static, (sag, static)
        else:
            assert sag < 5e-6, sag  # encoder quantisation and noise only

"""Errors of the as-built machine that the fitted model does not contain (issue 16): a lead screw's
periodic error. The calibration's model is real = offset + (1 + gain) x commanded; a machine whose
legs also carry amplitude x sin(2 pi c / period + phase) must make the actuator residual check fire,
name the legs and say what the model cannot follow, while the fit still stands and the validation RMS
shows what the misfit costs.

Oracles: the inverse of the length map is checked by composition (and the compiled encoder against the
numpy one); the residual check against the simulated error's own size (a sinusoid of amplitude A
sampled over many periods has an RMS near A / sqrt(2), which a straight line cannot remove).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from conftest import CONFIG, ideal_cell
from hexapod_ros.core.calibration.direct import ACTUATOR_RESIDUAL_LIMIT
from hexapod_ros.core.calibration.pipeline import CalibrationOutcome, run_calibration
from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.kernels import encoder_length
from hexapod_ros.core.model.as_built import STEEL_EXPANSION, ActuatorErrors, AsBuiltCell, ThermalDrift, load_as_built
from hexapod_ros.core.sim.campaign import simulate_campaign

AMPLITUDE = 0.1e-3  # m: far above a ground C5 screw's few um, so that the check has something to find
PERIOD = 0.010  # m: the screw lead of the simulated legs (core.sim.actuator.ActuatorParams.screw_lead)


def _with_periodic(cell: AsBuiltCell, amplitude: float) -> AsBuiltCell:
    e = cell.actuator_errors
    errors = ActuatorErrors(e.offset, e.gain, np.full(6, amplitude), np.full(6, PERIOD),
                            np.radians([0.0, 50.0, 100.0, 150.0, 200.0, 250.0]))
    return dataclasses.replace(cell, actuator_errors=errors)


@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    """The default machine without its lost motion, settling and drift: one error at a time below."""
    return ideal_cell()


@pytest.fixture(scope="module")
def outcomes(cell: AsBuiltCell) -> tuple[CalibrationOutcome, CalibrationOutcome]:
    """The same campaign (same tracker noise draws) on the machine without and with the periodic error."""
    plain = run_calibration(simulate_campaign(cell, np.random.default_rng(16)), cell.nominal)
    screw = _with_periodic(cell, AMPLITUDE)
    return plain, run_calibration(simulate_campaign(screw, np.random.default_rng(16)), screw.nominal)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 0.4e-3), st.floats(0.004, 0.02), st.floats(-np.pi, np.pi), st.floats(0.9, 1.8),
       st.floats(-0.005, 0.005))
def test_the_length_map_and_its_inverse_compose_to_the_identity(amp: float, period: float, phase: float,
                                                                 commanded: float, gain: float) -> None:
    assume(2 * np.pi * amp / period < 0.5)  # the as-built file refuses a map that does not grow with the command
    e = ActuatorErrors(np.full(6, 2e-3), np.full(6, gain), np.full(6, amp), np.full(6, period), np.full(6, phase))
    c = np.full(6, commanded)
    real = e.real_from_commanded(c)
    # the oracle: the formula written out, not the class's own code
    assert np.allclose(real, 2e-3 + (1 + gain) * c + amp * np.sin(2 * np.pi * c / period + phase), atol=1e-15)
    assert np.abs(e.commanded_from_real(real) - c).max() < 1e-12
    lmap = np.ascontiguousarray(e.length_map)
    assert abs(encoder_length(float(real[0]), lmap, 0) - commanded) < 1e-12  # the compiled encoder agrees


def test_the_check_stays_quiet_on_a_machine_the_model_describes(outcomes: tuple[CalibrationOutcome,
                                                                              CalibrationOutcome]) -> None:
    plain, _ = outcomes
    assert plain.direct is not None
    assert plain.direct.actuators.residual_rms.max() < 0.5 * ACTUATOR_RESIDUAL_LIMIT
    assert not [w for w in plain.warnings if "do not follow" in w], plain.warnings


def test_a_periodic_screw_error_fires_the_residual_check_and_the_validation_shows_its_cost(
        outcomes: tuple[CalibrationOutcome, CalibrationOutcome]) -> None:
    plain, screw = outcomes
    assert screw.direct is not None, screw.errors  # the fit stands: it is not refused
    rms = screw.direct.actuators.residual_rms
    # a line through a sinusoid sampled at 23 lengths across the stroke leaves about A / sqrt(2)
    assert np.all(rms > 0.5 * AMPLITUDE / np.sqrt(2)) and np.all(rms < 1.5 * AMPLITUDE), rms * 1e3
    over = [f"leg_{i + 1}" for i in np.flatnonzero(rms > ACTUATOR_RESIDUAL_LIMIT)]
    assert over, rms * 1e3
    text = next(w for w in screw.warnings if "do not follow offset + gain" in w)
    assert all(f"{leg} residual" in text for leg in over) and "periodic" in text and "validation RMS" in text
    # what it costs: the validated accuracy of the same campaign on the same machine without the error
    # is at the tracker's noise; with it the position RMS grows by a good share of the amplitude
    a0, a1 = plain.models["direct"].accuracy, screw.models["direct"].accuracy
    assert a0 is not None and a1 is not None
    assert a0.position_rms < 0.04e-3
    assert a1.position_rms > a0.position_rms + 0.2 * AMPLITUDE, (a0.position_rms * 1e3, a1.position_rms * 1e3)


def test_the_as_built_file_takes_a_periodic_error_and_refuses_one_that_does_not_grow(tmp_path: Path) -> None:
    base = yaml.safe_load((CONFIG / "as_built_sim.yaml").read_text())
    base["nominal_geometry"] = str(CONFIG / "moog_5000e.yaml")
    good = dict(base, lead_screw_periodic_error={"amplitude": 0.004, "period": 10.0,
                                                 "phase_deg": {f"leg_{i}": 30.0 * i for i in range(1, 7)}})
    (tmp_path / "good.yaml").write_text(yaml.safe_dump(good))
    e = load_as_built(tmp_path / "good.yaml").actuator_errors
    assert np.allclose(e.amplitude, 4e-6) and np.allclose(e.period, 0.010)
    assert np.allclose(np.degrees(e.phase), [30, 60, 90, 120, 150, 180])
    plain = load_as_built(CONFIG / "as_built_sim.yaml").actuator_errors
    assert not np.any(plain.amplitude)  # a file without the key: a machine without the error
    for bad, field in (({"amplitude": 0.9, "period": 10.0}, "2 pi amplitude / period"),
                       ({"amplitude": -0.01, "period": 10.0}, "amplitude >= 0"),
                       ({"amplitude": 0.01}, "needs amplitude and period"),
                       ({"amplitude": 0.01, "period": 10.0, "pitch": 3}, "unknown keys ['pitch']"),
                       ({"amplitude": "x", "period": 10.0}, "lead_screw_periodic_error.amplitude")):
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(dict(base, lead_screw_periodic_error=bad)))
        with pytest.raises(GeometryError, match=field.replace("(", r"\(").replace("[", r"\[")):
            load_as_built(tmp_path / "bad.yaml")


# ---------------------------------------------------------------- thermal growth of the legs
CAMPAIGN_SECONDS = 31 * 45.0  # the default simulated campaign: 31 poses at 45 s each


def _with_thermal(cell: AsBuiltCell, profile: list[list[float]]) -> AsBuiltCell:
    prof = np.asarray(profile, dtype=np.float64)
    return dataclasses.replace(cell, thermal=ThermalDrift(STEEL_EXPANSION, 20.0, prof[:, 0], prof[:, 1]))


def test_a_steady_warmer_cell_is_a_gain_the_calibration_takes_up(cell: AsBuiltCell) -> None:
    """At a constant 2 K above the reference every leg is 23.4 ppm longer: a gain change, which the
    fit absorbs (physics as the oracle: expansion x 2 K x (1 + gain)); the validation at that
    temperature is as good as without drift."""
    plain = run_calibration(simulate_campaign(cell, np.random.default_rng(16)), cell.nominal)
    warm_cell = _with_thermal(cell, [[0.0, 22.0]])
    warm = run_calibration(simulate_campaign(warm_cell, np.random.default_rng(16)), cell.nominal)
    assert plain.direct is not None and warm.direct is not None
    shift = warm.direct.model.actuators.gain - plain.direct.model.actuators.gain
    expected = STEEL_EXPANSION * 2.0 * (1.0 + cell.actuator_errors.gain)
    assert np.abs(shift - expected).max() < 1.5e-6, (shift * 1e6, expected * 1e6)
    a0, a1 = plain.models["direct"].accuracy, warm.models["direct"].accuracy
    assert a0 is not None and a1 is not None and abs(a1.position_rms - a0.position_rms) < 2e-6


def test_a_temperature_drift_during_the_campaign_degrades_the_validation_and_the_residual_check_misses_it(
        cell: AsBuiltCell) -> None:
    rms = []
    for rise in (0.0, 1.0, 2.0):
        c = _with_thermal(cell, [[0.0, 20.0], [CAMPAIGN_SECONDS, 20.0 + rise]])
        out = run_calibration(simulate_campaign(c, np.random.default_rng(16)), cell.nominal)
        acc = out.models["direct"].accuracy
        assert acc is not None and out.direct is not None
        rms.append(acc.position_rms)
        assert out.direct.actuators.residual_rms.max() < ACTUATOR_RESIDUAL_LIMIT  # not seen by the check
    assert rms[0] < rms[1] < rms[2], np.array(rms) * 1e3
    assert rms[0] < 0.02e-3 < rms[2], np.array(rms) * 1e3  # 2 K over the run: past the aerospace 0.02 mm


def test_the_simulated_driver_grows_its_legs_with_the_profile(cell: AsBuiltCell) -> None:
    from hexapod_ros.core.controller.simulated import SimulatedDriver

    drv = SimulatedDriver(_with_thermal(cell, [[0.0, 20.0], [0.5, 30.0]]), seed=3)  # 10 K in 0.5 s
    cold = drv.bank.x.copy()
    assert np.allclose(drv.real_lengths, cold, rtol=0, atol=1e-12)  # t = 0: at the reference
    drv.step_many(np.arange(0, 501) * 1e-3)  # from the first period (the profile's 0); drives off: the nuts stay
    assert np.allclose(drv.bank.x, cold, atol=1e-9)
    assert np.allclose(drv.real_lengths, cold * (1.0 + STEEL_EXPANSION * 10.0), rtol=0, atol=1e-9)
    enc = drv.bank.measured.copy()
    assert np.abs(enc - cell.actuator_errors.commanded_from_real(cold)).max() < 2e-6  # the encoders do not see it


def test_the_as_built_file_takes_a_thermal_profile_and_refuses_a_bad_one(tmp_path: Path) -> None:
    base = yaml.safe_load((CONFIG / "as_built_sim.yaml").read_text())
    base["nominal_geometry"] = str(CONFIG / "moog_5000e.yaml")
    good = dict(base, thermal={"reference_c": 20.0, "profile_c": [[0, 20.0], [3600, 21.5]]})
    (tmp_path / "good.yaml").write_text(yaml.safe_dump(good))
    th = load_as_built(tmp_path / "good.yaml").thermal
    assert th is not None and th.expansion == STEEL_EXPANSION  # steel by default
    assert abs(float(th.growth(1800.0)) - STEEL_EXPANSION * 0.75) < 1e-15  # linear between the points
    assert abs(float(th.growth(9999.0)) - STEEL_EXPANSION * 1.5) < 1e-15  # held after the last
    without = {k: v for k, v in base.items() if k != "thermal"}
    (tmp_path / "without.yaml").write_text(yaml.safe_dump(without))
    assert load_as_built(tmp_path / "without.yaml").thermal is None  # a file without the key: no drift
    for bad, field in (({"profile_c": [[10, 20.0], [5, 21.0]]}, "times must start at 0 or later and increase"),
                       ({"profile_c": [[0, 20.0, 1.0]]}, "thermal.profile_c: expected"),
                       ({"profile_c": [[0, 90.0]]}, "more than 30 K"),
                       ({"profile_c": [[0, 20.0]], "expansion_per_kelvin": -1.0}, "expansion_per_kelvin"),
                       ({"reference_c": 20.0}, "needs profile_c"),
                       ({"profile_c": [[0, 20.0]], "drift": 1}, "unknown keys \\['drift'\\]")):
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(dict(base, thermal=bad)))
        with pytest.raises(GeometryError, match=field):
            load_as_built(tmp_path / "bad.yaml")


# ---------------------------------------------------------------- lost motion in the actuators
def test_a_length_reached_from_above_and_from_below_differs_by_the_lost_motion(cell: AsBuiltCell) -> None:
    """The servo closes on the nut's encoder; the rod, which carries the joint, lags it by the dead
    band. Oracle: the play operator's defining property (the two approaches differ by exactly the
    lost motion), not the code's formula; the encoder reads the same length both times."""
    from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams

    play = np.array([0.0, 0.01, 0.02, 0.03, 0.05, 0.08]) * 1e-3
    bank = ActuatorBank(ActuatorParams(encoder_noise=0.0), cell.actuator_errors, cell.hard_stop_min,
                        cell.hard_stop_max, np.full(6, 1.40), 1e-3, np.random.default_rng(1), play)
    load = np.full(6, 4000.0)
    target = bank.measured.copy()

    def go(x_end: np.ndarray, seconds: float = 1.5) -> None:
        x0 = bank.measured.copy()
        n = int(seconds / 1e-3)
        s = np.clip(np.arange(1, n + 1) / (0.5 * n), 0.0, 1.0)[:, None]
        xd = np.ascontiguousarray(x0 + (x_end - x0) * (3 * s**2 - 2 * s**3))  # smooth, then held
        bank.steps(xd, np.zeros_like(xd), np.zeros_like(xd), load, True)

    go(target + 1e-3)
    go(target)
    from_above, enc_above = bank.rod.copy(), bank.measured.copy()
    go(target - 1e-3)
    go(target)
    from_below, enc_below = bank.rod.copy(), bank.measured.copy()
    assert np.abs(enc_above - enc_below).max() < 2e-6  # the servo put the nut at the same count
    # real = offset + (1 + gain) x commanded: the difference is the dead band, to the encoder's count
    assert np.allclose(from_above - from_below, play, atol=2.5e-6), (from_above - from_below) * 1e3


def test_lost_motion_costs_the_calibration_what_its_size_says(cell: AsBuiltCell) -> None:
    """Each pose of the campaign is reached from the previous one: a leg's rod sits half the lost
    motion short or long of its nut, by the direction it came from, which the length model cannot
    follow. The validation RMS grows with it (0.012 mm without, 0.044 mm with 0.05 mm here)."""
    rms = []
    for b in (0.0, 0.02e-3, 0.05e-3):
        c = dataclasses.replace(cell, lost_motion=np.full(6, b))
        acc = run_calibration(simulate_campaign(c, np.random.default_rng(16)), c.nominal).models["direct"].accuracy
        assert acc is not None
        rms.append(acc.position_rms)
    assert rms[0] < rms[1] < rms[2], np.array(rms) * 1e3
    assert rms[2] > rms[0] + 0.3 * 0.05e-3, np.array(rms) * 1e3


def test_the_as_built_file_takes_lost_motion_and_refuses_a_bad_one(tmp_path: Path) -> None:
    base = yaml.safe_load((CONFIG / "as_built_sim.yaml").read_text())
    base["nominal_geometry"] = str(CONFIG / "moog_5000e.yaml")
    (tmp_path / "good.yaml").write_text(yaml.safe_dump(dict(base, lost_motion=0.02)))
    lm = load_as_built(tmp_path / "good.yaml").lost_motion
    assert lm is not None and np.allclose(lm, 2e-5)
    without = {k: v for k, v in base.items() if k != "lost_motion"}
    (tmp_path / "without.yaml").write_text(yaml.safe_dump(without))
    assert load_as_built(tmp_path / "without.yaml").lost_motion is None  # a file without the key: none
    for bad in (-0.01, 5.0, "wide"):
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(dict(base, lost_motion=bad)))
        with pytest.raises(GeometryError, match="lost_motion"):
            load_as_built(tmp_path / "bad.yaml")

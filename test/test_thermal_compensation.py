"""A temperature-compensated calibration (issue 16): the campaign records the cell's temperature at each
pose, the calibration refers every pose's lengths to 20 deg C, the model carries the compensation, and
the controller scales its legs by the measured temperature.

Oracles: the same campaign on the same machine at a steady reference temperature (what the drift must
not cost), and the legs' growth written here from its definition (1 + e (T - T_ref)).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG
from hexapod_ros.core.calibration.data import CampaignData
from hexapod_ros.core.calibration.pipeline import run_calibration
from hexapod_ros.core.calibration.thermal import compensation_for, refer_to_reference
from hexapod_ros.core.errors import CalibrationError, GeometryError
from hexapod_ros.core.model.as_built import STEEL_EXPANSION, AsBuiltCell, ThermalDrift, load_as_built
from hexapod_ros.core.model.calibrated_model import ThermalCompensation, load_calibrated, save_calibrated
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.performance.pose_test import pose_test_characteristics, pose_test_poses
from hexapod_ros.core.sim.campaign import simulate_campaign
from hexapod_ros.nodes.common import CellTemperature, load_model

CAMPAIGN_S = 31 * 45.0  # the default campaign's 31 poses, 45 s apart


def _drifting(rise: float, after: float = 2.0) -> AsBuiltCell:
    """The default machine with its cell `rise` K warmer at the campaign's end, `after` K more an hour later."""
    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    profile = ThermalDrift(STEEL_EXPANSION, 20.0, np.array([0.0, CAMPAIGN_S, CAMPAIGN_S + 3600.0]),
                           np.array([20.0, 20.0 + rise, 20.0 + rise + after]))
    return dataclasses.replace(cell, thermal=profile)


@pytest.fixture(scope="module")
def campaigns() -> dict[float, CampaignData]:
    return {rise: simulate_campaign(_drifting(rise), np.random.default_rng(16)) for rise in (0.0, 2.0)}


def test_the_compensated_calibration_is_as_good_as_one_without_drift(campaigns: dict[float, CampaignData]) -> None:
    steady = run_calibration(campaigns[0.0], _drifting(0.0).nominal, thermal=ThermalCompensation(STEEL_EXPANSION))
    drifted = campaigns[2.0]
    assert all(np.isfinite(p.temperature_c) for p in drifted.poses)
    assert drifted.poses[-1].temperature_c - drifted.poses[0].temperature_c > 1.9
    plain = run_calibration(drifted, _drifting(2.0).nominal)
    comp = run_calibration(drifted, _drifting(2.0).nominal, thermal=compensation_for(drifted))
    for method in ("direct", "indirect_48"):
        rms_steady = steady.models[method].accuracy.position_rms
        rms_plain = plain.models[method].accuracy.position_rms
        rms_comp = comp.models[method].accuracy.position_rms
        # 2 K during the campaign doubles the validation RMS (README); compensated, the drift costs nothing
        assert rms_plain > 1.7 * rms_steady, (method, rms_plain, rms_steady)
        assert abs(rms_comp - rms_steady) < 0.1 * rms_steady, (method, rms_comp, rms_steady)
        assert comp.models[method].model.thermal == ThermalCompensation(STEEL_EXPANSION, 20.0)
        assert plain.models[method].model.thermal is None
    info = comp.model("indirect_48").info["temperature_compensation"]
    assert info["min_c"] == pytest.approx(20.0, abs=0.05) and info["max_c"] > 21.9


def test_the_controller_holds_the_calibration_as_the_cell_warms(campaigns: dict[float, CampaignData]) -> None:
    """The pose test after the campaign, the cell still warming (2.35 K over the reference by its end): with
    the compensated model the controller scales its legs by the sensor's reading, and AP stays at the
    calibration's level."""
    cell = _drifting(2.0)
    data = campaigns[2.0]
    _, poses = pose_test_poses(Guard(Kinematics(cell.nominal)), 3)
    worst = {}
    for name, thermal in (("plain", None), ("compensated", compensation_for(data))):
        model = run_calibration(data, cell.nominal, thermal=thermal).model("indirect_48")
        run = simulate_campaign(cell, np.random.default_rng(5), extra_steps={"pose_test": poses}, controller=model)
        assert run.of_step("pose_test")[-1].temperature_c > 22.2
        res = pose_test_characteristics(run, model)
        worst[name] = max(c.ap_p for c in res.characteristics.values() if c is not None)
    # uncompensated: 2-4 K on 1.4 m legs is tens of micrometres; compensated: the validation level
    assert worst["plain"] > 0.025e-3, worst
    assert worst["compensated"] < 0.012e-3, worst


def test_a_compensated_model_file_round_trips_and_scales_in_the_nodes_model(tmp_path: Path,
                                                                             campaigns: dict[float, CampaignData]
                                                                             ) -> None:
    model = run_calibration(campaigns[2.0], _drifting(2.0).nominal,
                            thermal=ThermalCompensation(STEEL_EXPANSION)).model("direct")
    path = tmp_path / "model.yaml"
    save_calibrated(model, path)
    again = load_calibrated(path)
    assert again.thermal == ThermalCompensation(STEEL_EXPANSION, 20.0)
    reading = CellTemperature()
    node_model = load_model(str(path), reading)
    real = np.array([1.40, 1.38, 1.41, 1.39, 1.42, 1.40])
    at_ref = node_model.command(real)
    assert np.allclose(at_ref, model.actuators.command(real), atol=1e-12)  # no reading yet: as calibrated
    reading.value = 25.0
    warm = node_model.command(real)
    # at 25 deg C the legs are 5 x 11.7 um/m longer for the same command: the controller commands less
    assert np.allclose(model.actuators.real(warm) * (1 + STEEL_EXPANSION * 5.0), real, atol=1e-12)
    assert np.allclose(node_model.real(warm), real, atol=1e-12)
    assert np.allclose(again.command_at(real, 25.0), warm, atol=1e-12)


def test_missing_temperatures_and_bad_sections_are_refused(tmp_path: Path,
                                                           campaigns: dict[float, CampaignData]) -> None:
    data = campaigns[2.0]
    holed = dataclasses.replace(data, poses=[dataclasses.replace(p, temperature_c=float("nan")) if k == 3 else p
                                             for k, p in enumerate(data.poses)])
    assert compensation_for(holed) is None  # auto: not every pose has one
    with pytest.raises(CalibrationError, match="no cell temperature"):
        refer_to_reference(holed, compensation_for(holed, "on") or ThermalCompensation(STEEL_EXPANSION))
    with pytest.raises(CalibrationError, match="mode must be one of"):
        compensation_for(data, "maybe")
    with pytest.raises(CalibrationError, match="expansion_per_kelvin"):
        compensation_for(data, "on", -1.0)
    model = run_calibration(data, _drifting(2.0).nominal, thermal=ThermalCompensation(STEEL_EXPANSION)).model("direct")
    path = tmp_path / "model.yaml"
    save_calibrated(model, path)
    text = path.read_text()
    for old, new, match in (("expansion_per_kelvin: 1.17e-05", "expansion_per_kelvin: 0.5",
                             r"thermal_compensation\.expansion_per_kelvin"),
                            ("reference_c: 20.0", "reference_c: warm", r"thermal_compensation\.reference_c")):
        assert old in text
        path.write_text(text.replace(old, new))
        with pytest.raises(GeometryError, match=match):
            load_calibrated(path)


def test_the_drift_characteristic_shows_the_warming_cell_and_the_compensation_removes_it(
        campaigns: dict[float, CampaignData]) -> None:
    """ISO 9283 §7.6 on a 10-cycle pose test while the cell warms by about 1.25 K (a campaign at 20 deg C,
    then 2 K an hour). Oracle: the legs' growth between the first and the last two cycles, delta L =
    e dT L, moves the platform by J^-1 delta L (the nominal model's Jacobian at the pose), which is
    what the uncalibrated-for-temperature model's AP drifts by; compensated, the drift is the noise's."""
    from hexapod_ros.core.performance.iso9283 import pose_drift
    from hexapod_ros.core.performance.pose_test import POSES

    cell = _drifting(0.0, after=2.0)
    data = campaigns[0.0]  # measured at 20 deg C
    _, poses = pose_test_poses(Guard(Kinematics(cell.nominal)), 10)
    kin = Kinematics(cell.nominal)
    drift: dict[str, dict[str, float]] = {}
    for name, thermal in (("plain", None), ("compensated", ThermalCompensation(STEEL_EXPANSION))):
        model = run_calibration(data, cell.nominal, thermal=thermal).model("indirect_48")
        run = simulate_campaign(cell, np.random.default_rng(5), extra_steps={"pose_test": poses}, controller=model)
        res = pose_test_characteristics(run, model)
        temps = {n: np.array([p.temperature_c for p in run.of_step("pose_test") if p.label.startswith(n + " ")])
                 for n in POSES}
        drift[name] = {}
        for n in POSES:
            d = pose_drift(res.commanded[n], res.attained[n], 2)
            drift[name][n] = d.d_ap
            if name == "plain":
                t = temps[n]
                d_t = t[-2:].mean() - t[:2].mean()
                assert 0.8 < d_t < 1.3
                i = POSES.index(n)
                p, r = poses.positions[i], poses.rotations[i]
                legs = kin.leg_lengths(p[None], r[None])[0]
                shift = np.linalg.solve(kin.jacobian(p, r)[0], STEEL_EXPANSION * d_t * legs)[:3]
                assert 0.5 * np.linalg.norm(shift) < d.d_ap < 1.3 * np.linalg.norm(shift) + 2e-6, \
                    (n, d.d_ap * 1e3, np.linalg.norm(shift) * 1e3)
    assert min(drift["plain"].values()) > 8e-6  # about 1 K on 1.4 m legs: 16 um along the legs
    assert max(drift["compensated"].values()) < 3e-6, drift["compensated"]

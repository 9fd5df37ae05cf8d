"""A temperature-compensated calibration: every pose's actuator lengths referred to the reference
temperature before the fit, so that the fitted model holds there (and the controller scales it by the
cell's measured temperature, core.model.calibrated_model.ThermalCompensation).

A leg at cell temperature T is (offset + (1 + gain) * commanded) * (1 + e (T - T_ref)): the same as the
model at T_ref commanded commanded * (1 + e (T - T_ref)), up to offset * e (T - T_ref) (a few mm x 1e-5:
below 0.1 um). So the campaign's commanded lengths are scaled by each pose's factor, and every method of
the calibration then fits the model at the reference temperature, unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hexapod_ros.core.calibration.data import CampaignData
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.model.as_built import STEEL_EXPANSION, expansion_problem
from hexapod_ros.core.model.calibrated_model import REFERENCE_TEMPERATURE_C, ThermalCompensation


def has_temperatures(data: CampaignData) -> bool:
    """Whether every measured pose has the cell's temperature."""
    return bool(data.poses) and all(np.isfinite(p.temperature_c) for p in data.poses)


def refer_to_reference(data: CampaignData, thermal: ThermalCompensation) -> CampaignData:
    """The campaign with each pose's commanded lengths as the model at the reference temperature sees
    them; CalibrationError when a pose has no temperature (nothing is guessed)."""
    missing = [p.label for p in data.poses if not np.isfinite(p.temperature_c)]
    if missing:
        raise CalibrationError(f"temperature compensation: {len(missing)} poses have no cell temperature recorded "
                               f"(first: {missing[0]}); record /hexapod/cell_temperature or calibrate without it")
    poses = [dataclasses.replace(p, commanded_legs=np.asarray(p.commanded_legs) * thermal.factor(p.temperature_c))
             for p in data.poses]
    return dataclasses.replace(data, poses=poses)


def temperature_summary(data: CampaignData, thermal: ThermalCompensation) -> dict[str, float]:
    """The temperatures the campaign was measured at, for the model's provenance (deg C, 1/K)."""
    temps = np.array([p.temperature_c for p in data.poses])
    return {"min_c": round(float(temps.min()), 3), "max_c": round(float(temps.max()), 3),
            "reference_c": thermal.reference_c, "expansion_per_kelvin": thermal.expansion}


COMPENSATION_MODES = ("auto", "on", "off")


def compensation_for(data: CampaignData, mode: str = "auto", expansion: float = STEEL_EXPANSION
                     ) -> ThermalCompensation | None:
    """The thermal compensation a calibration of `data` fits: 'on' (CalibrationError without a
    temperature for every pose), 'off', or 'auto' (on when every pose has one). Lengths at 20 deg C."""
    if mode not in COMPENSATION_MODES:
        raise CalibrationError(f"temperature compensation: mode must be one of {list(COMPENSATION_MODES)}, got {mode!r}")
    if problem := expansion_problem(expansion, "expansion_per_kelvin"):
        raise CalibrationError(problem)
    if mode == "off" or (mode == "auto" and not has_temperatures(data)):
        return None
    return ThermalCompensation(float(expansion), REFERENCE_TEMPERATURE_C)

"""The offline analysis of a campaign: direct method, indirect methods, their comparison, the
accuracy check of every model on the validation poses, and (for a simulated cell) the truth.

Methods:
  direct        the paper's §3.1-3.3 (core.calibration.direct)
  indirect_42   closure identification of A_i, B_i and length offsets (the classic 42 parameters)
  indirect_48   the same with the actuator gains (real = offset + (1 + gain) commanded)
The validation poses (the accuracy-check step) are never used for identification; the `best`
model is the one with the least validation position RMS, and the report says it was chosen on them.
Everything here is SI; `summary()` gives the human-edge numbers (mm, degrees, %).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import ACCURACY_CHECK, SWEEP_STEPS, CampaignData
from hexapod_ros.core.calibration.direct import IDENTIFICATION_STEPS, DirectResult, direct_calibration
from hexapod_ros.core.calibration.indirect import indirect_calibration, nominal_in_reflector_frame
from hexapod_ros.core.calibration.reflectors import ReflectorFrame, reflector_frame, validation_frame
from hexapod_ros.core.calibration.result import ModelResult, make_model
from hexapod_ros.core.calibration.thermal import refer_to_reference, temperature_summary
from hexapod_ros.core.calibration.truth import truth_comparison
from hexapod_ros.core.calibration.validation import AccuracyCheck, accuracy_check
from hexapod_ros.core.errors import CalibrationError, ConfigurationError, HexapodError
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, TargetLayout
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel, ThermalCompensation
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray

METHODS = ("direct", "indirect_42", "indirect_48")


@dataclass
class CalibrationOutcome:
    data: CampaignData
    nominal: HexapodGeometry
    direct: DirectResult | None
    models: dict[str, ModelResult]
    before: AccuracyCheck | None
    errors: dict[str, str]
    validation_frame: ReflectorFrame | None
    best: str | None
    truth: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)

    def model(self, method: str | None = None) -> CalibratedModel:
        m = method or self.best
        if m is None or m not in self.models:
            raise CalibrationError(f"no calibrated model '{m}' (available: {sorted(self.models)}; errors: {self.errors})")
        return self.models[m].model


def _frame_or_none(ident: list[Any], errors: dict[str, str]) -> ReflectorFrame | None:
    try:
        return reflector_frame(ident)
    except CalibrationError as exc:
        errors["reflectors"] = str(exc)
        return None


def run_calibration(data: CampaignData, nominal: HexapodGeometry, reflectors_nominal: FloatArray | None = None,
                    info: dict[str, Any] | None = None, truth: AsBuiltCell | None = None,
                    actuator_fit: str = "all", thermal: ThermalCompensation | None = None) -> CalibrationOutcome:
    """Every method on the campaign; a method that cannot run is named in `errors`, the others stand.
    thermal: fit a temperature-compensated model (each pose's lengths referred to thermal.reference_c by
    its recorded cell temperature, core.calibration.thermal); CalibrationError when a pose has none."""
    info = dict(info or {})
    if thermal is not None:
        data = refer_to_reference(data, thermal)
        info["temperature_compensation"] = temperature_summary(data, thermal)
    errors: dict[str, str] = {}
    models: dict[str, ModelResult] = {}
    if reflectors_nominal is None:  # the run's own layout when the bag recorded it
        try:
            reflectors_nominal = (TargetLayout.from_dict(data.layout, "the bag's target layout").reflectors
                                  if data.layout is not None else DEFAULT_LAYOUT.reflectors)
        except ConfigurationError as exc:
            raise CalibrationError(str(exc)) from None
    refl_nom = reflectors_nominal
    direct: DirectResult | None = None
    notes: list[str] = []
    if data.of_step(*SWEEP_STEPS):
        try:
            direct = direct_calibration(data, nominal, info, actuator_fit)
        except CalibrationError as exc:
            errors["direct"] = str(exc)
    else:  # a designed campaign: the reflectors only, the closure's data
        notes.append("direct method not run: the campaign has none of its sweeps (a designed campaign measures the "
                     "platform reflectors only; the indirect methods identify the model)")
    ident = data.of_step(*IDENTIFICATION_STEPS)
    # the reflector frame F: the direct method's, or (a designed campaign measures only the reflectors) its own
    frame = direct.frame if direct is not None else _frame_or_none(ident, errors)
    val_frame = validation_frame(data, frame.reference) if frame is not None else None
    val = data.of_step(ACCURACY_CHECK)
    if direct is not None:
        acc = accuracy_check(val, val_frame, direct.t_b, direct.t_p, direct.model.geometry, direct.model.actuators,
                             direct.model.reflectors) if val_frame and val_frame.poses else None
        models["direct"] = ModelResult("direct", direct.model, direct.t_b, direct.t_p, acc, direct.base_cov,
                                       direct.platform_cov, np.array([f.centre for f in direct.base_fits]),
                                       np.array([f.centre for f in direct.platform_fits]))
    if frame is not None:
        b0 = nominal_in_reflector_frame(nominal.platform_joints, refl_nom, frame)
        for method, gains in (("indirect_42", False), ("indirect_48", True)):
            try:
                ind = indirect_calibration(ident, frame, nominal.base_joints, b0, gains=gains)
                meta = {**info, "method": f"indirect ({ind.parameters_per_leg * 6} parameters: A_i, B_i, length "
                        f"offsets{', gains' if gains else ''}; closure least squares on the reflector poses)"}
                model, t_b, t_p = make_model(f"{nominal.name} (calibrated, {method})", nominal, ind.base_joints,
                                             ind.platform_joints, frame.reference, ind.correction, meta)
                ca, cb = ind.joint_covariances()
                acc = accuracy_check(val, val_frame, t_b, t_p, model.geometry, model.actuators, model.reflectors) \
                    if val_frame and val_frame.poses else None
                models[method] = ModelResult(method, model, t_b, t_p, acc,
                                             [t_b.rotation @ c @ t_b.rotation.T for c in ca],
                                             [t_p.rotation @ c @ t_p.rotation.T for c in cb],
                                             ind.base_joints, ind.platform_joints, ind)
            except (HexapodError, np.linalg.LinAlgError) as exc:
                errors[method] = str(exc)
    before = None
    ref = models.get("direct") or models.get("indirect_48") or models.get("indirect_42")
    if ref is not None and val_frame is not None and val_frame.poses:
        before = accuracy_check(val, val_frame, ref.t_b, ref.t_p, nominal, ActuatorCorrection.none(),
                                ref.model.reflectors)
    for r in models.values():
        r.model.thermal = thermal
    scored = {m: r.accuracy.position_rms for m, r in models.items() if r.accuracy is not None and r.accuracy.labels}
    best = min(scored, key=lambda m: scored[m]) if scored else ("direct" if "direct" in models else None)
    if not val:
        errors[ACCURACY_CHECK] = "no validation pose measured (accuracy_check step missing): models are not validated"
    out = CalibrationOutcome(data, nominal, direct, models, before, errors, val_frame, best,
                             warnings=list(data.warnings) + (direct.warnings if direct else []) + notes)
    if truth is not None and frame is not None:
        out.truth = truth_comparison(frame, models, truth)
    return out



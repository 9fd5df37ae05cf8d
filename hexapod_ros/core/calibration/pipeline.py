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
from numpy.typing import NDArray

from hexapod_ros.core.calibration.data import CampaignData
from hexapod_ros.core.calibration.direct import (
    IDENTIFICATION_STEPS,
    AccuracyCheck,
    DirectResult,
    ReflectorFrame,
    accuracy_check,
    direct_calibration,
    joint_error_table,
    make_model,
)
from hexapod_ros.core.calibration.indirect import IndirectResult, indirect_calibration, nominal_in_reflector_frame
from hexapod_ros.core.errors import CalibrationError, HexapodError
from hexapod_ros.core.metrology.frame_fit import Rigid, fit_rigid, fit_rigid_batch
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, REFLECTORS
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import HexapodGeometry

FloatArray = NDArray[np.float64]
METHODS = ("direct", "indirect_42", "indirect_48")


@dataclass
class ModelResult:
    method: str
    model: CalibratedModel
    t_b: Rigid
    t_p: Rigid
    accuracy: AccuracyCheck | None
    base_cov: list[FloatArray]  # calibrated base frame
    platform_cov: list[FloatArray]  # calibrated platform frame
    a_nest: FloatArray  # (6, 3) nest frame
    b_f: FloatArray  # (6, 3) reflector frame
    indirect: IndirectResult | None = None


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


def validation_frame(data: CampaignData, reference: FloatArray) -> ReflectorFrame:
    """F -> base transforms of the validation poses, with the identification's reflector coordinates."""
    val = [p for p in data.of_step("accuracy_check") if p.has(REFLECTORS)]
    if not val:
        return ReflectorFrame(reference, {}, float("nan"))
    meas = np.array([[p.points[n] for n in REFLECTORS] for p in val])
    rot, tr = fit_rigid_batch(reference, meas)
    pred = np.einsum("nij,kj->nki", rot, reference) + tr[:, None, :]
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    return ReflectorFrame(reference, {id(p): Rigid(rot[k], tr[k]) for k, p in enumerate(val)}, rms)


def run_calibration(data: CampaignData, nominal: HexapodGeometry, reflectors_nominal: FloatArray | None = None,
                    info: dict[str, Any] | None = None, truth: AsBuiltCell | None = None,
                    actuator_fit: str = "all") -> CalibrationOutcome:
    """Every method on the campaign; a method that cannot run is named in `errors`, the others stand."""
    info = dict(info or {})
    errors: dict[str, str] = {}
    models: dict[str, ModelResult] = {}
    refl_nom = DEFAULT_LAYOUT.reflectors if reflectors_nominal is None else reflectors_nominal
    direct: DirectResult | None = None
    try:
        direct = direct_calibration(data, nominal, info, actuator_fit)
    except CalibrationError as exc:
        errors["direct"] = str(exc)
    val_frame = validation_frame(data, direct.frame.reference) if direct is not None else None
    val = data.of_step("accuracy_check")
    if direct is not None:
        acc = accuracy_check(val, val_frame, direct.t_b, direct.t_p, direct.model.geometry, direct.model.actuators,
                             direct.model.reflectors) if val_frame and val_frame.poses else None
        models["direct"] = ModelResult("direct", direct.model, direct.t_b, direct.t_p, acc, direct.base_cov,
                                       direct.platform_cov, np.array([f.centre for f in direct.base_fits]),
                                       np.array([f.centre for f in direct.platform_fits]))
        ident = data.of_step(*IDENTIFICATION_STEPS)
        b0 = nominal_in_reflector_frame(nominal.platform_joints, refl_nom, direct.frame)
        for method, gains in (("indirect_42", False), ("indirect_48", True)):
            try:
                ind = indirect_calibration(ident, direct.frame, nominal.base_joints, b0, gains=gains)
                meta = {**info, "method": f"indirect ({ind.parameters_per_leg * 6} parameters: A_i, B_i, length "
                        f"offsets{', gains' if gains else ''}; closure least squares on the reflector poses)"}
                model, t_b, t_p = make_model(f"{nominal.name} (calibrated, {method})", nominal, ind.base_joints,
                                             ind.platform_joints, direct.frame.reference, ind.correction, meta)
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
    if direct is not None and val_frame is not None and val_frame.poses:
        before = accuracy_check(val, val_frame, direct.t_b, direct.t_p, nominal, ActuatorCorrection.none(),
                                direct.model.reflectors)
    scored = {m: r.accuracy.position_rms for m, r in models.items() if r.accuracy is not None and r.accuracy.labels}
    best = min(scored, key=lambda m: scored[m]) if scored else ("direct" if "direct" in models else None)
    if not val:
        errors["accuracy_check"] = "no validation pose measured (accuracy_check step missing): models are not validated"
    out = CalibrationOutcome(data, nominal, direct, models, before, errors, val_frame, best,
                             warnings=list(data.warnings) + (direct.warnings if direct else []))
    if truth is not None and direct is not None:
        out.truth = truth_comparison(out, truth)
    return out


def _along_across(err: FloatArray, axis: FloatArray) -> tuple[float, float]:
    al = float(err @ axis)
    return al, float(np.linalg.norm(err - al * axis))


def truth_comparison(out: CalibrationOutcome, cell: AsBuiltCell) -> dict[str, Any]:
    """Recovered joint centres against the simulator's truth, along and across each leg (at home),
    with the reported uncertainty: the largest |error| / sigma over the covariance's principal axes."""
    assert out.direct is not None
    frame = out.direct.frame
    t_fp = fit_rigid(DEFAULT_LAYOUT.reflectors, frame.reference)  # true platform -> F
    home = cell.true.level_assembly
    legs = cell.true.platform_joints + home - cell.true.base_joints
    u_nest = legs / np.linalg.norm(legs, axis=1, keepdims=True)
    u_f = (t_fp.rotation @ u_nest.T).T
    res: dict[str, Any] = {"as_built": cell.source}
    for method, r in out.models.items():
        rows = []
        for kind, est, true, axes, covs, rot in (
                ("A", r.a_nest, cell.true.base_joints, u_nest, r.base_cov, r.t_b.rotation),
                ("B", r.b_f, t_fp.apply(cell.true.platform_joints), u_f, r.platform_cov, r.t_p.rotation)):
            for i in range(6):
                e = est[i] - true[i]
                al, ac = _along_across(e, axes[i])
                cov = rot.T @ covs[i] @ rot  # back into the frame of `est`
                w, v = np.linalg.eigh(cov)
                z = np.abs(v.T @ e) / np.sqrt(np.maximum(w, 1e-30))
                rows.append({"joint": f"{kind}{i + 1}", "error_mm": (e * 1e3).tolist(), "along_leg_mm": al * 1e3,
                             "across_leg_mm": ac * 1e3,
                             "sigma_along_mm": float(np.sqrt(max(axes[i] @ cov @ axes[i], 0.0)) * 1e3),
                             "max_sigma_ratio": float(z.max())})
        true_act = cell.actuator_errors
        res[method] = {"joints": rows,
                       "across_leg_max_mm": max(x["across_leg_mm"] for x in rows),
                       "along_leg_max_mm": max(abs(x["along_leg_mm"]) for x in rows),
                       "all_within_3_sigma": all(x["max_sigma_ratio"] <= 3.0 for x in rows),
                       "offset_error_mm": ((r.model.actuators.offset - true_act.offset) * 1e3).tolist(),
                       "gain_error_ppm": ((r.model.actuators.gain - true_act.gain) * 1e6).tolist()}
    return res


def joint_tables(r: ModelResult, nominal: HexapodGeometry) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    return (joint_error_table(r.model.geometry.base_joints, nominal.base_joints, r.base_cov),
            joint_error_table(r.model.geometry.platform_joints, nominal.platform_joints, r.platform_cov))


def commanded_vs_measured(data: CampaignData, model: CalibratedModel, step: str = "accuracy_check") -> AccuracyCheck:
    """At each pose of `step` with every reflector measured: the platform pose measured with the
    reflectors (nest frame -> the model's base frame, the model's reflector coordinates) minus the
    commanded pose, both in the model's frames. With the model loaded in the controller, this is
    the cell's accuracy; with the nominal model commanding, its accuracy before calibration."""
    refl = model.reflectors
    use = [p for p in data.of_step(step) if p.has(REFLECTORS[: len(refl)])]
    if len(refl) < 3:
        raise CalibrationError("the model has no reflector coordinates (metrology.reflectors_mm): it cannot "
                               "measure platform poses")
    if not use:
        raise CalibrationError(f"no pose of step '{step}' has the platform reflectors measured")
    meas = np.array([[model.base_frame.apply(p.points[n]) for n in REFLECTORS[: len(refl)]] for p in use])
    rot, tr = fit_rigid_batch(refl, meas)
    pc = np.array([p.commanded_position for p in use])
    rc = np.array([p.commanded_rotation for p in use])
    from hexapod_ros.core.model.orientation import matrix_to_rotation_vector

    ang = np.linalg.norm(matrix_to_rotation_vector(np.einsum("nji,njk->nik", rc, rot)), axis=1)
    pred = np.einsum("nij,kj->nki", rc, refl) + pc[:, None, :]
    return AccuracyCheck([p.label for p in use], tr - pc, ang, meas - pred)

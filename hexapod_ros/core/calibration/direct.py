"""The paper's direct calibration (§3.1-3.3) on a recorded campaign.

1. Platform pose at every pose where the three platform reflectors were measured
   (core.calibration.reflectors: the reflector frame F, the paper's R_P).
2. Base joint centres A_i: sphere fit of leg i's tooling ball over every pose it was measured at
   (base frame of the nests).
3. Platform joint centres B_i: sphere fit of rod ball i, each point brought into F by its pose.
4. Frames: the calibrated base frame from the A_i and the platform frame from the B_i, as the
   paper defines them (core.metrology.frame_fit.paper_frame); Tables 2 and 3 against nominal.
5. Actuators: at each pose with reflectors, the real length |B_i - A_i| against the commanded one:
   offset and gain per leg by least squares, residuals checked; Table 4 at the actuator-step poses.
The model is built in core.calibration.result and validated in core.calibration.validation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import ACTUATORS, DESIGNED_STEP, SWEEP_STEPS, CampaignData, PoseData
from hexapod_ros.core.calibration.reflectors import ReflectorFrame, reflector_frame
from hexapod_ros.core.calibration.result import joint_error_table, make_model, real_lengths
from hexapod_ros.core.errors import CalibrationError, SphereFitError
from hexapod_ros.core.metrology.sphere_fit import SphereFit, fit_sphere
from hexapod_ros.core.metrology.targets import LEG_BALLS, ROD_BALLS
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.types import FloatArray

IDENTIFICATION_STEPS = (*SWEEP_STEPS, DESIGNED_STEP)
#: a leg whose actuator residual RMS exceeds this (m) does not follow the length model: the fit stands
#: (its validation RMS says what the misfit costs) and the calibration warns, naming the legs. 0.05 mm
#: is 3.7 times the largest leg residual of the default simulated campaign on a machine the model
#: describes (0.0135 mm: the tracker's noise through the sphere fits); at the former 0.1 mm a lead
#: screw's periodic error of 0.1 mm amplitude went unflagged while it took the validation RMS from
#: 0.012 to 0.105 mm (test/test_errors_outside_model.py, README "Errors outside the model")
ACTUATOR_RESIDUAL_LIMIT = 0.05e-3



def _joint_fit(points: list[FloatArray], covariances: list[FloatArray], what: str) -> SphereFit:
    try:
        return fit_sphere(np.array(points).reshape(-1, 3), np.array(covariances).reshape(-1, 3, 3), what=what)
    except SphereFitError as exc:
        raise CalibrationError(str(exc)) from None


def fit_base_joints(poses: list[PoseData]) -> list[SphereFit]:
    """A_i: leg ball i over every pose it was measured at (base frame of the nests)."""
    return [_joint_fit([p.points[name] for p in poses if name in p.points],
                       [p.covariances[name] for p in poses if name in p.points], f"base joint A_{i + 1} ({name})")
            for i, name in enumerate(LEG_BALLS)]


def fit_platform_joints(poses: list[PoseData], frame: ReflectorFrame) -> list[SphereFit]:
    """B_i: rod ball i brought into the reflector frame F by each pose's measured transform."""
    fits = []
    for i, name in enumerate(ROD_BALLS):
        inv = [(frame.pose(p).inverse(), p) for p in frame.measured(poses) if name in p.points]
        fits.append(_joint_fit([t.apply(p.points[name]) for t, p in inv],
                               [t.rotation @ p.covariances[name] @ t.rotation.T for t, p in inv],
                               f"platform joint B_{i + 1} ({name}, reflector frame)"))
    return fits


@dataclass
class ActuatorFit:
    correction: ActuatorCorrection
    residual_rms: FloatArray  # (6,) m
    offset_sigma: FloatArray  # (6,) m
    gain_sigma: FloatArray  # (6,)
    table: list[dict[str, Any]]  # Table 4: per actuator-step pose, per leg error mm and %
    poses: int
    residuals: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))  # (n, 6) m, real - fitted
    warning: str = ""  # the legs over ACTUATOR_RESIDUAL_LIMIT, and what that means ("" when none)


def fit_actuators(real: FloatArray, cmd: FloatArray, labels: list[str], table_rows: list[bool]) -> ActuatorFit:
    """offset + (1 + gain) * commanded = real, least squares per leg (step 5)."""
    n = real.shape[0]
    if n < 3:
        raise CalibrationError(f"actuator lengths: {n} poses with the platform measured; at least 3 are needed "
                               "(the actuator step's 8/50/92 % levels)")
    off, gain, rms, s_off, s_gain = (np.zeros(6) for _ in range(5))
    residuals = np.zeros((n, 6))
    problems = []
    for i in range(6):
        a = np.column_stack([np.ones(n), cmd[:, i]])
        y = real[:, i] - cmd[:, i]
        sol, *_ = np.linalg.lstsq(a, y, rcond=None)
        res = y - a @ sol
        residuals[:, i] = res
        off[i], gain[i] = sol
        rms[i] = float(np.sqrt(np.mean(res**2)))
        var = float(res @ res) / (n - 2) if n > 2 else 0.0
        cov = np.linalg.inv(a.T @ a) * var
        s_off[i], s_gain[i] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        if rms[i] > ACTUATOR_RESIDUAL_LIMIT:
            problems.append(f"{LEG_NAMES[i]} residual {rms[i] * 1e3:.3f} mm")
    warning = ""
    if problems:
        worst = int(np.argmax(rms))
        order = np.argsort(cmd[:, worst])
        warning = ("actuator lengths do not follow offset + gain x length: " + "; ".join(problems)
                   + f" (limit {ACTUATOR_RESIDUAL_LIMIT * 1e3:.3f} mm; {LEG_NAMES[worst]}'s residual swings "
                   f"{np.ptp(residuals[:, worst]) * 1e3:.3f} mm over {n} poses from "
                   f"{cmd[order[0], worst] * 1e3:.1f} to {cmd[order[-1], worst] * 1e3:.1f} mm): the model cannot "
                   "follow an error that is not linear in the length (a lead screw's periodic error, joint "
                   "play, thermal growth during the run); the validation RMS says what it costs")
    table = []
    for k in np.flatnonzero(table_rows):
        err = real[k] - cmd[k]
        table.append({"pose": labels[k], "commanded_mm": (cmd[k] * 1e3).tolist(), "error_mm": (err * 1e3).tolist(),
                      "error_percent": (100.0 * err / cmd[k]).tolist()})
    return ActuatorFit(ActuatorCorrection(off, gain), rms, s_off, s_gain, table, n, residuals, warning)


@dataclass
class DirectResult:
    model: CalibratedModel
    base_fits: list[SphereFit]
    platform_fits: list[SphereFit]
    frame: ReflectorFrame
    t_b: Rigid
    t_p: Rigid
    actuators: ActuatorFit
    table2: list[dict[str, Any]]
    table3: list[dict[str, Any]]
    base_cov: list[FloatArray]  # (3, 3) per A_i in the calibrated base frame
    platform_cov: list[FloatArray]  # (3, 3) per B_i in the calibrated platform frame
    warnings: list[str] = field(default_factory=list)


ACTUATOR_FITS = ("all", "levels")


def direct_calibration(data: CampaignData, nominal: HexapodGeometry, info: dict[str, Any] | None = None,
                       actuator_fit: str = "all") -> DirectResult:
    """Steps 1-5 on the identification poses (never the accuracy check's).

    actuator_fit: "all" fits offset and gain on every identification pose with the platform
    measured (23 in a full campaign: the real lengths then span the stroke more densely; in
    simulation the gains come out twice as close to the truth); "levels" on the actuator step's
    8/50/92 % poses only, as the paper does (3 poses, 1 degree of freedom left for the check)."""
    if actuator_fit not in ACTUATOR_FITS:
        raise CalibrationError(f"actuator_fit must be one of {ACTUATOR_FITS}, got '{actuator_fit}'")
    ident = data.of_step(*IDENTIFICATION_STEPS)
    if not ident:
        raise CalibrationError("the bag holds no measured pose of the identification steps "
                               f"({', '.join(IDENTIFICATION_STEPS)})")
    frame = reflector_frame(ident)
    base = fit_base_joints(ident)
    plat = fit_platform_joints(ident, frame)
    a = np.array([f.centre for f in base])
    b = np.array([f.centre for f in plat])
    real, cmd, use = real_lengths(a, b, ident if actuator_fit == "all" else data.of_step(ACTUATORS), frame)
    act = fit_actuators(real, cmd, [p.label for p in use], [p.step == ACTUATORS for p in use])
    meta = {"method": "direct (paper §3.1-3.3: sphere fits, paper frames, actuator offset and gain)",
            "actuator_fit": actuator_fit, **(info or {})}
    model, t_b, t_p = make_model(f"{nominal.name} (calibrated, direct)", nominal, a, b, frame.reference,
                                 act.correction, meta)
    base_cov = [t_b.rotation @ f.covariance @ t_b.rotation.T for f in base]
    plat_cov = [t_p.rotation @ f.covariance @ t_p.rotation.T for f in plat]
    warnings = [f.warning for f in base + plat if f.warning] + ([act.warning] if act.warning else [])
    return DirectResult(model, base, plat, frame, t_b, t_p, act,
                        joint_error_table(model.geometry.base_joints, nominal.base_joints, base_cov),
                        joint_error_table(model.geometry.platform_joints, nominal.platform_joints, plat_cov),
                        base_cov, plat_cov, warnings)

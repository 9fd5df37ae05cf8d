"""The accuracy of a model at the validation poses (the paper's Table 5), never used to identify it:
the platform pose measured with the reflectors against the pose the model predicts from the
commanded lengths, and the commanded-against-measured check of a model loaded in the controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import ACCURACY_CHECK, CampaignData, PoseData
from hexapod_ros.core.calibration.reflectors import ReflectorFrame
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.metrology.targets import REFLECTORS
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_rotation_vector
from hexapod_ros.core.model.rigid import Rigid, fit_rigid_batch
from hexapod_ros.core.types import FloatArray


@dataclass
class AccuracyCheck:
    """Pose errors at validation poses: measured (reflectors) minus predicted by a model, in the
    calibrated frames. Position of the platform origin P in mm, orientation error angle in deg."""

    labels: list[str]
    position_error: FloatArray  # (N, 3) m
    orientation_error: FloatArray  # (N,) rad
    reflector_error: FloatArray  # (N, J, 3) m

    @property
    def position_rms(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.position_error**2, axis=1)))) if len(self.labels) else float("nan")

    def summary(self) -> dict[str, Any]:
        norms = np.linalg.norm(self.position_error, axis=1)
        refl = np.linalg.norm(self.reflector_error, axis=2) if self.reflector_error.size else np.zeros((0, 0))
        horiz = float(np.sqrt(np.mean(np.sum(self.position_error[:, :2] ** 2, axis=1)))) if norms.size else float("nan")
        return {"poses": len(self.labels), "position_rms_mm": self.position_rms * 1e3,
                "horizontal_rms_mm": horiz * 1e3,  # x, y only, as the paper's Table 5
                "position_max_mm": float(norms.max() * 1e3) if norms.size else float("nan"),
                "orientation_rms_deg": float(np.degrees(np.sqrt(np.mean(self.orientation_error**2))))
                if norms.size else float("nan"),
                "reflector_rms_mm": float(np.sqrt(np.mean(refl**2)) * 1e3) if refl.size else float("nan"),
                "per_pose": [{"pose": lab, "position_error_mm": (self.position_error[k] * 1e3).tolist(),
                              "orientation_error_deg": float(np.degrees(self.orientation_error[k]))}
                             for k, lab in enumerate(self.labels)]}


def measured_poses(poses: list[PoseData], frame: ReflectorFrame, t_b: Rigid, t_p: Rigid) -> tuple[FloatArray, FloatArray]:
    """Platform poses (N, 3), (N, 3, 3) in the calibrated frames: T_b o T_k o T_p^-1."""
    inv_p = t_p.inverse()
    ts = [t_b.compose(frame.pose(p)).compose(inv_p) for p in poses]
    return np.array([t.translation for t in ts]).reshape(-1, 3), np.array([t.rotation for t in ts]).reshape(-1, 3, 3)


def accuracy_check(poses: list[PoseData], frame: ReflectorFrame, t_b: Rigid, t_p: Rigid, geometry: HexapodGeometry,
                   actuators: ActuatorCorrection, reflectors_cal: FloatArray) -> AccuracyCheck:
    """The pose each model predicts from the commanded lengths (FK at the real lengths the model
    expects) against the pose measured with the reflectors, at poses with all reflectors."""
    use = frame.measured(poses)
    if not use:
        return AccuracyCheck([], np.zeros((0, 3)), np.zeros(0), np.zeros((0, 0, 3)))
    pm, rm = measured_poses(use, frame, t_b, t_p)
    cmd = np.array([p.commanded_legs for p in use])
    kin = Kinematics(geometry)
    seed_p = np.array([p.commanded_position for p in use])
    seed_r = np.array([p.commanded_rotation for p in use])
    fk = kin.forward(actuators.real(cmd), seed_p, seed_r, check_stroke=False)
    if not np.all(fk.success):
        raise CalibrationError(f"forward kinematics failed at validation poses {np.flatnonzero(~fk.success).tolist()}")
    dp = pm - fk.position
    dr = np.einsum("nji,njk->nik", fk.rotation, rm)  # predicted^T measured
    ang = np.linalg.norm(matrix_to_rotation_vector(dr), axis=1)
    refl_meas = rm @ reflectors_cal.T  # (N, 3, J)
    refl_meas = np.swapaxes(refl_meas, 1, 2) + pm[:, None, :]
    refl_pred = np.swapaxes(fk.rotation @ reflectors_cal.T, 1, 2) + fk.position[:, None, :]
    return AccuracyCheck([p.label for p in use], dp, ang, refl_meas - refl_pred)


def commanded_vs_measured(data: CampaignData, model: CalibratedModel, step: str = ACCURACY_CHECK) -> AccuracyCheck:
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
    ang = np.linalg.norm(matrix_to_rotation_vector(np.einsum("nji,njk->nik", rc, rot)), axis=1)
    pred = np.einsum("nij,kj->nki", rc, refl) + pc[:, None, :]
    return AccuracyCheck([p.label for p in use], tr - pc, ang, meas - pred)

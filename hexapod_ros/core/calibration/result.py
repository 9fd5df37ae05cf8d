"""What every method ends with: the calibrated model in the paper's frames built from fitted joint
centres (§3.1), the real leg lengths a fit gives, the joint error tables (Tables 2 and 3), and
one method's result with its frames, covariances and validation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import PoseData
from hexapod_ros.core.calibration.indirect import IndirectResult
from hexapod_ros.core.calibration.reflectors import ReflectorFrame
from hexapod_ros.core.calibration.validation import AccuracyCheck
from hexapod_ros.core.metrology.frame_fit import paper_frame
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import HexapodGeometry, make_geometry
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.types import FloatArray


def real_lengths(a: FloatArray, b_f: FloatArray, poses: list[PoseData], frame: ReflectorFrame
                 ) -> tuple[FloatArray, FloatArray, list[PoseData]]:
    """Real |B_i - A_i| (N, 6) and commanded lengths (N, 6) at the poses with a reflector pose."""
    use = frame.measured(poses)
    real = np.array([np.linalg.norm(frame.pose(p).apply(b_f) - a, axis=1) for p in use]).reshape(-1, 6)
    cmd = np.array([p.commanded_legs for p in use]).reshape(-1, 6)
    return real, cmd, use


def make_model(name: str, nominal: HexapodGeometry, a_nest: FloatArray, b_f: FloatArray, reflectors_f: FloatArray,
               actuators: ActuatorCorrection, info: dict[str, Any]) -> tuple[CalibratedModel, Rigid, Rigid]:
    """Calibrated model in the paper's frames from A_i (nest frame) and B_i, reflectors (F frame).
    Returns the model, T_b (nest -> calibrated base) and T_p (F -> calibrated platform)."""
    t_b = paper_frame(a_nest, nominal.base_joints)
    t_p = paper_frame(b_f, nominal.platform_joints)
    # the stroke in real lengths: the actuators' own limits (the nominal stroke) through the corrections,
    # so that a check on real lengths is the check the drive makes on its own lengths
    geom = make_geometry(name, t_b.apply(a_nest), t_p.apply(b_f), actuators.real(nominal.stroke_min),
                         actuators.real(nominal.stroke_max), source=str(info.get("bag", "")))
    return CalibratedModel(geom, actuators, t_b, t_p.apply(reflectors_f), info), t_b, t_p


def joint_error_table(measured: FloatArray, nominal: FloatArray, cov: list[FloatArray]) -> list[dict[str, Any]]:
    """Tables 2/3: x, y, z errors and norm (mm), with the 1-sigma of each component (mm)."""
    rows = []
    for i in range(6):
        e = (measured[i] - nominal[i]) * 1e3
        rows.append({"joint": i + 1, "error_mm": e.tolist(), "norm_mm": float(np.linalg.norm(e)),
                     "sigma_mm": (np.sqrt(np.maximum(np.diag(cov[i]), 0.0)) * 1e3).tolist()})
    return rows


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


def joint_tables(r: ModelResult, nominal: HexapodGeometry) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    return (joint_error_table(r.model.geometry.base_joints, nominal.base_joints, r.base_cov),
            joint_error_table(r.model.geometry.platform_joints, nominal.platform_joints, r.platform_cov))

"""Indirect (model-based) calibration: least-squares identification of the joint centres and the
actuator length parameters from measured platform poses, the method the paper did not compare.

Closure residual of leg i at pose k (platform pose T_k = (R_k, p_k) measured with the reflectors,
frame F -> nest base frame; c_ik the commanded length):

    r_ik = |p_k + R_k B_i - A_i| - (1 + g_i) c_ik - o_i

Parameters: A_i (nest frame), B_i (reflector frame F) and the length offset o_i: the 42 of the
classic identification; with `gains` also g_i (48). Because both frames are fixed by external
references (nests, reflectors), none of them is a frame gauge: all are identifiable given poses
that vary each leg's direction. The problem separates by leg; Gauss-Newton per leg from the nominal
geometry (B_i brought into F through the reflectors' nominal positions on the platform).

Reported with it: the identification Jacobian's rank and condition number, the observability
indices O1-O5 of its singular values (Borm & Menq O1, Driels & Pathre O2, Nahvi O3, Nahvi &
Hollerbach O4, Sun & Hollerbach O5), and the parameter covariance s^2 (J^T J)^-1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.data import PoseData
from hexapod_ros.core.calibration.reflectors import ReflectorFrame
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection
from hexapod_ros.core.model.rigid import Rigid, fit_rigid
from hexapod_ros.core.types import FloatArray


@dataclass(frozen=True)
class Observability:
    singular_values: FloatArray  # descending
    rank: int
    parameters: int
    equations: int
    condition_number: float
    o1: float
    o2: float
    o3: float
    o4: float
    o5: float

    def to_report(self) -> dict[str, Any]:
        return {"rank": self.rank, "parameters": self.parameters, "equations": self.equations,
                "condition_number": self.condition_number, "O1": self.o1, "O2": self.o2, "O3": self.o3,
                "O4": self.o4, "O5": self.o5, "singular_values": self.singular_values.tolist()}


def observability(jac: FloatArray) -> Observability:
    """Indices of an identification Jacobian (n equations x m parameters)."""
    n, m = jac.shape
    s = np.linalg.svd(jac, compute_uv=False)
    tol = s[0] * max(n, m) * np.finfo(float).eps
    rank = int(np.sum(s > tol))
    smin, smax = float(s[-1]), float(s[0])
    o1 = float(np.exp(np.mean(np.log(np.maximum(s, 1e-300))))) / np.sqrt(n)
    cond = smax / smin if smin > 0 else np.inf
    o5 = float(1.0 / np.sum(1.0 / np.maximum(s, 1e-300)))
    return Observability(np.asarray(s, dtype=np.float64), rank, m, n, cond, o1, smin / smax, smin, smin**2 / smax, o5)


@dataclass
class IndirectResult:
    base_joints: FloatArray  # (6, 3) nest frame
    platform_joints: FloatArray  # (6, 3) reflector frame F
    correction: ActuatorCorrection
    covariance: FloatArray  # (P, P) of the parameters, per leg blocks [A, B, o(, g)]
    parameters_per_leg: int
    observability: Observability
    leg_observability: list[Observability]
    residual_rms: float  # m
    iterations: int
    poses: int

    def joint_covariances(self) -> tuple[list[FloatArray], list[FloatArray]]:
        q = self.parameters_per_leg
        a = [self.covariance[i * q: i * q + 3, i * q: i * q + 3] for i in range(6)]
        b = [self.covariance[i * q + 3: i * q + 6, i * q + 3: i * q + 6] for i in range(6)]
        return a, b


def _leg_residual(theta: FloatArray, rot: FloatArray, pos: FloatArray, cmd: FloatArray, gains: bool
                  ) -> tuple[FloatArray, FloatArray]:
    a, b, o = theta[:3], theta[3:6], theta[6]
    g = theta[7] if gains else 0.0
    d = pos + rot @ b - a  # (N, 3)
    rho = np.linalg.norm(d, axis=1)
    u = d / rho[:, None]
    res = rho - (1.0 + g) * cmd - o
    cols = [-u, np.einsum("nj,nji->ni", u, rot), -np.ones((len(cmd), 1))]
    if gains:
        cols.append(-cmd[:, None])
    return res, np.hstack(cols)


def indirect_calibration(poses: list[PoseData], frame: ReflectorFrame, a0: FloatArray, b0_f: FloatArray,
                         gains: bool = True, max_iterations: int = 30, tolerance: float = 1e-12) -> IndirectResult:
    """Identify A_i, B_i, o_i (and g_i) from the poses with a reflector pose (Gauss-Newton per leg)."""
    use = frame.measured(poses)
    q = 8 if gains else 7
    if 6 * len(use) < 6 * q or len(use) < q:
        raise CalibrationError(f"indirect calibration: {len(use)} poses with the platform measured, at least {q} "
                               f"are needed for {q} parameters per leg")
    rot = np.array([frame.pose(p).rotation for p in use])
    pos = np.array([frame.pose(p).translation for p in use])
    cmd = np.array([p.commanded_legs for p in use])
    thetas, blocks, residuals, legs_obs = [], [], [], []
    it_max = 0
    for i in range(6):
        theta = np.concatenate([a0[i], b0_f[i], [0.0], [0.0] if gains else []])
        for it in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
            res, jac = _leg_residual(theta, rot, pos, cmd[:, i], gains)
            step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
            theta = theta + step
            if np.max(np.abs(step)) < tolerance:
                break
        it_max = max(it_max, it)
        res, jac = _leg_residual(theta, rot, pos, cmd[:, i], gains)
        thetas.append(theta)
        blocks.append(jac)
        residuals.append(res)
        legs_obs.append(observability(jac))
    n = len(use)
    full = np.zeros((6 * n, 6 * q))
    for i, jac in enumerate(blocks):
        full[i * n:(i + 1) * n, i * q:(i + 1) * q] = jac
    res_all = np.concatenate(residuals)
    dof = full.shape[0] - full.shape[1]
    s2 = float(res_all @ res_all) / dof if dof > 0 else np.inf
    cov = np.zeros((6 * q, 6 * q))
    for i, jac in enumerate(blocks):
        cov[i * q:(i + 1) * q, i * q:(i + 1) * q] = np.linalg.pinv(jac.T @ jac) * s2
    th = np.array(thetas)
    corr = ActuatorCorrection(th[:, 6].copy(), th[:, 7].copy() if gains else np.zeros(6))
    return IndirectResult(th[:, :3].copy(), th[:, 3:6].copy(), corr, cov, q, observability(full), legs_obs,
                          float(np.sqrt(np.mean(res_all**2))), it_max, n)


def nominal_in_reflector_frame(platform_nominal: FloatArray, reflectors_nominal: FloatArray, frame: ReflectorFrame
                               ) -> FloatArray:
    """The nominal B_i (platform frame) brought into F through the reflectors' nominal (CAD) positions."""
    t: Rigid = fit_rigid(reflectors_nominal, frame.reference)  # nominal platform -> F
    return t.apply(platform_nominal)

"""The paper's direct calibration (§3.1-3.3) on a recorded campaign, and the accuracy check.

1. Platform pose at every pose where the three platform reflectors were measured: the reflectors
   define a frame F on the platform (the paper's R_P); their coordinates in F are the
   generalised-Procrustes mean over all such poses, and each pose's transform F -> base is the
   Kabsch fit of those coordinates to the measured reflectors.
2. Base joint centres A_i: sphere fit of leg i's tooling ball over every pose it was measured at
   (base frame of the nests).
3. Platform joint centres B_i: sphere fit of rod ball i, each point brought into F by its pose.
4. Frames: the calibrated base frame from the A_i and the platform frame from the B_i, as the
   paper defines them (core.metrology.frame_fit.paper_frame); Tables 2 and 3 against nominal.
5. Actuators: at each pose with reflectors, the real length |B_i - A_i| against the commanded one:
   offset and gain per leg by least squares, residuals checked; Table 4 at the actuator-step poses.
6. Accuracy (Table 5 style): at the validation poses (never used above) the pose measured with the
   reflectors against the pose each model predicts from the commanded lengths.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.calibration.data import CampaignData, PoseData
from hexapod_ros.core.errors import CalibrationError, SphereFitError
from hexapod_ros.core.metrology.frame_fit import Rigid, fit_rigid_batch, paper_frame
from hexapod_ros.core.metrology.sphere_fit import SphereFit, fit_sphere
from hexapod_ros.core.metrology.targets import LEG_BALLS, REFLECTORS, ROD_BALLS
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry, make_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_rotation_vector

FloatArray = NDArray[np.float64]
IDENTIFICATION_STEPS = ("base_joints", "platform_joints", "actuators")
#: the actuator fit refuses a leg whose residual RMS exceeds this (m): the length model does not hold
ACTUATOR_RESIDUAL_LIMIT = 0.1e-3



@dataclass
class ReflectorFrame:
    reference: FloatArray  # (J, 3) reflector coordinates in F, m
    poses: dict[int, Rigid]  # id(pose) -> F -> base (nest frame)
    rms: float  # m, RMS reflector residual of the per-pose fits


def reflector_frame(poses: list[PoseData], names: list[str] = REFLECTORS, iterations: int = 4) -> ReflectorFrame:
    """The platform frame F of the reflectors and each pose's F -> base transform (step 1)."""
    use = [p for p in poses if p.has(names)]
    if not use:
        raise CalibrationError(f"no pose has all of {names} measured: the platform pose is unknown")
    meas = np.array([[p.points[n] for n in names] for p in use])  # (N, J, 3)
    first = meas[0]
    c = first.mean(axis=0)
    x = first[0] - c
    _, _, vt = np.linalg.svd(first - c)
    z = vt[2] if vt[2][2] >= 0 else -vt[2]
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    frame0 = np.array([x, np.cross(z, x), z])  # rows: F axes in base
    ref = (first - c) @ frame0.T
    for _ in range(iterations):
        rot, tr = fit_rigid_batch(ref, meas)
        local = np.einsum("nji,nkj->nki", rot, meas - tr[:, None, :])  # R^T (x - t)
        ref = local.mean(axis=0)
        ref -= ref.mean(axis=0)
    rot, tr = fit_rigid_batch(ref, meas)
    pred = np.einsum("nij,kj->nki", rot, ref) + tr[:, None, :]
    rms = float(np.sqrt(np.mean(np.sum((pred - meas) ** 2, axis=2))))
    return ReflectorFrame(ref, {id(p): Rigid(rot[k], tr[k]) for k, p in enumerate(use)}, rms)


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
        inv = [(frame.poses[id(p)].inverse(), p) for p in poses if id(p) in frame.poses and name in p.points]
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


def real_lengths(a: FloatArray, b_f: FloatArray, poses: list[PoseData], frame: ReflectorFrame
                 ) -> tuple[FloatArray, FloatArray, list[PoseData]]:
    """Real |B_i - A_i| (N, 6) and commanded lengths (N, 6) at the poses with a reflector pose."""
    use = [p for p in poses if id(p) in frame.poses]
    real = np.array([np.linalg.norm(frame.poses[id(p)].apply(b_f) - a, axis=1) for p in use]).reshape(-1, 6)
    cmd = np.array([p.commanded_legs for p in use]).reshape(-1, 6)
    return real, cmd, use


def fit_actuators(real: FloatArray, cmd: FloatArray, labels: list[str], table_rows: list[bool]) -> ActuatorFit:
    """offset + (1 + gain) * commanded = real, least squares per leg (step 5)."""
    n = real.shape[0]
    if n < 3:
        raise CalibrationError(f"actuator lengths: {n} poses with the platform measured; at least 3 are needed "
                               "(the actuator step's 8/50/92 % levels)")
    off, gain, rms, s_off, s_gain = (np.zeros(6) for _ in range(5))
    problems = []
    for i in range(6):
        a = np.column_stack([np.ones(n), cmd[:, i]])
        y = real[:, i] - cmd[:, i]
        sol, *_ = np.linalg.lstsq(a, y, rcond=None)
        res = y - a @ sol
        off[i], gain[i] = sol
        rms[i] = float(np.sqrt(np.mean(res**2)))
        var = float(res @ res) / (n - 2) if n > 2 else 0.0
        cov = np.linalg.inv(a.T @ a) * var
        s_off[i], s_gain[i] = np.sqrt(np.maximum(np.diag(cov), 0.0))
        if rms[i] > ACTUATOR_RESIDUAL_LIMIT:
            problems.append(f"{LEG_NAMES[i]} residual {rms[i] * 1e3:.3f} mm")
    if problems:
        raise CalibrationError("actuator lengths do not follow offset + gain x length: " + "; ".join(problems)
                               + f" (limit {ACTUATOR_RESIDUAL_LIMIT * 1e3:.3f} mm)")
    table = []
    for k in np.flatnonzero(table_rows):
        err = real[k] - cmd[k]
        table.append({"pose": labels[k], "commanded_mm": (cmd[k] * 1e3).tolist(), "error_mm": (err * 1e3).tolist(),
                      "error_percent": (100.0 * err / cmd[k]).tolist()})
    return ActuatorFit(ActuatorCorrection(off, gain), rms, s_off, s_gain, table, n)


def joint_error_table(measured: FloatArray, nominal: FloatArray, cov: list[FloatArray]) -> list[dict[str, Any]]:
    """Tables 2/3: x, y, z errors and norm (mm), with the 1-sigma of each component (mm)."""
    rows = []
    for i in range(6):
        e = (measured[i] - nominal[i]) * 1e3
        rows.append({"joint": i + 1, "error_mm": e.tolist(), "norm_mm": float(np.linalg.norm(e)),
                     "sigma_mm": (np.sqrt(np.maximum(np.diag(cov[i]), 0.0)) * 1e3).tolist()})
    return rows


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
    ts = [t_b.compose(frame.poses[id(p)]).compose(inv_p) for p in poses]
    return np.array([t.translation for t in ts]).reshape(-1, 3), np.array([t.rotation for t in ts]).reshape(-1, 3, 3)


def accuracy_check(poses: list[PoseData], frame: ReflectorFrame, t_b: Rigid, t_p: Rigid, geometry: HexapodGeometry,
                   actuators: ActuatorCorrection, reflectors_cal: FloatArray) -> AccuracyCheck:
    """The pose each model predicts from the commanded lengths (FK at the real lengths the model
    expects) against the pose measured with the reflectors, at poses with all reflectors."""
    use = [p for p in poses if id(p) in frame.poses]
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
    real, cmd, use = real_lengths(a, b, ident if actuator_fit == "all" else data.of_step("actuators"), frame)
    act = fit_actuators(real, cmd, [p.label for p in use], [p.step == "actuators" for p in use])
    meta = {"method": "direct (paper §3.1-3.3: sphere fits, paper frames, actuator offset and gain)",
            "actuator_fit": actuator_fit, **(info or {})}
    model, t_b, t_p = make_model(f"{nominal.name} (calibrated, direct)", nominal, a, b, frame.reference,
                                 act.correction, meta)
    base_cov = [t_b.rotation @ f.covariance @ t_b.rotation.T for f in base]
    plat_cov = [t_p.rotation @ f.covariance @ t_p.rotation.T for f in plat]
    warnings = [f.warning for f in base + plat if f.warning]
    return DirectResult(model, base, plat, frame, t_b, t_p, act,
                        joint_error_table(model.geometry.base_joints, nominal.base_joints, base_cov),
                        joint_error_table(model.geometry.platform_joints, nominal.platform_joints, plat_cov),
                        base_cov, plat_cov, warnings)

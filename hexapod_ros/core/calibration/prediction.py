"""Predicted accuracy of the closure identification (core.calibration.indirect, 48 parameters), before and after
the campaign, and its honesty on held-out poses.

Two propagations of the tracker's error model (core.metrology.tracker) to the calibrated model's position error:
  linear       the reflector points' covariance through the fitted platform pose (the linearised Kabsch fit), the
               closure residuals (shared by the six legs of a pose: their correlation is kept) and the per-leg
               least-squares estimator, to the parameters' covariance Cov(theta) (48 x 48); then through the
               forward kinematics at the commanded lengths to the position error of a platform point anywhere
               in the workspace: dx = -J^-1 G dtheta.
  Monte Carlo  GUM Supplement 1: the tracker's measurements simulated (its own polar error model), the production
               chain run on each draw (core.calibration.reflectors.reflector_frame, then indirect_calibration),
               the parameters' errors against the truth carried to the same points. It checks the linearisation
               (tests: the two agree within the Monte Carlo's sampling error) and includes what the linear one
               leaves out (the reflector frame's own estimate, the estimator's non-linearity).
Before the campaign (`hexapod campaign --predict-only`) the truth is the nominal model at the designed poses.
After it, the fitted model at the measured poses, with the recorded points' covariances; the covariance is scaled
by the identification's Birge ratio (the residuals' chi^2 per degree of freedom against what the tracker model
expects, when above 1): errors the model does not describe (lost motion, settling, drift) show in the residuals
and widen the prediction. On the validation poses each measured position error is compared with its predicted 95 %
bound (the model's error and the validation measurement's own); the share inside is the prediction's coverage.

All SI: m, rad. The 95 % bound of a position error is the 95th percentile of the norm of its (3-D Gaussian) error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.campaign import CampaignPoses
from hexapod_ros.core.calibration.data import ACCURACY_CHECK, DESIGNED_STEP, PoseData
from hexapod_ros.core.calibration.design import (
    N_PARAMETERS,
    ClosureModel,
    MeasurementModel,
    identification_rows,
    pose_covariance,
    pose_covariance_from,
    residual_sensitivity,
    skew,
)
from hexapod_ros.core.calibration.indirect import indirect_calibration, nominal_in_reflector_frame
from hexapod_ros.core.calibration.reflectors import reflector_frame
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.metrology.targets import REFLECTORS
from hexapod_ros.core.metrology.tracker import measure
from hexapod_ros.core.model.rigid import Rigid, fit_rigid
from hexapod_ros.core.types import FloatArray

#: standard normal draws for the percentiles of a position error's norm (fixed: the same bound every run)
_NORMALS = np.random.default_rng(95).standard_normal((4000, 3))


def parameter_covariance(model: ClosureModel, positions: FloatArray, rotations: FloatArray,
                         pose_cov: FloatArray) -> FloatArray:
    """Cov(theta) (48, 48), legs' blocks [A_i, B_i, o_i, g_i] in order, of the per-leg least-squares closure fit at
    the poses, from the measured poses' covariances (N, 6, 6): theta_i = L_i r_i with L_i = (G_i^T G_i)^-1 G_i^T,
    r_ik = h_ik . dT_k, the six legs of a pose sharing dT_k."""
    rows = identification_rows(model, positions, rotations)  # (N, 6, 8)
    h = residual_sensitivity(model, positions, rotations)  # (N, 6, 6)
    _n, _, q = rows.shape
    lmat = np.stack([np.linalg.pinv(rows[:, i, :]) for i in range(6)])  # (6, 8, N)
    # Cov(r_ik, r_jk) = h_ik^T C_k h_jk: (N, 6, 6) per pose
    rc = np.einsum("nia,nab,njb->nij", h, pose_cov, h)
    cov = np.einsum("iak,kij,jbk->iajb", lmat, rc, lmat)  # (6, 8, 6, 8)
    return np.asarray(cov.reshape(6 * q, 6 * q))


def point_sensitivity(model: ClosureModel, positions: FloatArray, rotations: FloatArray,
                      point: FloatArray | None = None) -> FloatArray:
    """S (M, 3, 48): a platform point's position error (base frame) per parameter error at poses reached by
    commanding the lengths the model gives there: dx = -J^-1 G dtheta, dp_point = [I, -[R c]x] dx."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    rows = identification_rows(model, p, r)  # (M, 6, 8)
    jinv = np.linalg.inv(residual_sensitivity(model, p, r))  # (M, 6, 6)
    c = np.zeros(3) if point is None else np.asarray(point, dtype=np.float64)
    rc = r @ c
    to_point = np.concatenate([np.broadcast_to(np.eye(3), (p.shape[0], 3, 3)), -skew(rc)], axis=-1)  # (M, 3, 6)
    k = -np.einsum("mab,mbi->mai", to_point, jinv)  # (M, 3, 6): per leg's closure error
    return np.asarray(np.einsum("mai,miq->maiq", k, rows).reshape(p.shape[0], 3, 6 * rows.shape[2]))


def position_covariance(sens: FloatArray, cov_theta: FloatArray) -> FloatArray:
    """(M, 3, 3) position error covariances S Cov S^T."""
    return np.asarray(np.einsum("mai,ij,mbj->mab", sens, cov_theta, sens))


def norm_percentile(cov: FloatArray, q: float = 95.0) -> FloatArray:
    """The q-th percentile (M,) of |e| for e ~ N(0, cov) (M, 3, 3), from fixed standard normal draws."""
    c = np.asarray(cov).reshape(-1, 3, 3)
    w, v = np.linalg.eigh(c)
    a = v * np.sqrt(np.maximum(w, 0.0))[:, None, :]  # (M, 3, 3): e = A z
    norms = np.linalg.norm(np.einsum("mij,sj->msi", a, _NORMALS), axis=2)
    return np.asarray(np.percentile(norms, q, axis=1))


def monte_carlo_errors(truth: ClosureModel, positions: FloatArray, rotations: FloatArray, mm: MeasurementModel,
                       at_positions: FloatArray, at_rotations: FloatArray, draws: int, rng: np.random.Generator,
                       nominal: ClosureModel | None = None) -> FloatArray:
    """Position errors (draws, M, 3) of the platform origin at poses `at` of the models the production chain
    identifies from `draws` simulated campaigns at the poses (truth: `truth`; the tracker at mm.station_position,
    its polar error model, mm.repeats shots averaged; the fit started from `nominal`, default the truth)."""
    start = nominal or truth
    station = Rigid(np.eye(3), np.asarray(mm.station_position, dtype=np.float64))
    p = np.asarray(positions).reshape(-1, 3)
    r = np.asarray(rotations).reshape(-1, 3, 3)
    n = p.shape[0]
    refl = mm.layout.reflectors
    true_pts = p[:, None, :] + np.einsum("nij,kj->nki", r, refl)  # (N, J, 3)
    cmd = truth.commanded(p, r)
    sens = point_sensitivity(truth, at_positions, at_rotations)
    theta_true = np.concatenate([truth.base_joints, truth.platform_joints, truth.offset[:, None],
                                 truth.gain[:, None]], axis=1).reshape(-1)
    out = np.empty((draws, sens.shape[0], 3))
    j = refl.shape[0]
    for d in range(draws):
        shots, _cov, _lost = measure(np.repeat(true_pts.reshape(-1, 3), mm.repeats, axis=0), station, mm.tracker, rng)
        meas = station.apply(np.nanmean(shots.reshape(n * j, mm.repeats, 3), axis=1)).reshape(n, j, 3)
        poses = []
        for k in range(n):
            pd = PoseData(DESIGNED_STEP, k + 1, f"pose {k + 1}", p[k], r[k], cmd[k])
            for jj, name in enumerate(REFLECTORS[:j]):
                pd.points[name] = meas[k, jj]
                pd.covariances[name] = mm.point_covariance(meas[k, jj])
            poses.append(pd)
        frame = reflector_frame(poses, REFLECTORS[:j])
        b0 = nominal_in_reflector_frame(start.platform_joints, refl, frame)
        ind = indirect_calibration(poses, frame, start.base_joints, b0, gains=True)
        to_platform = fit_rigid(frame.reference, refl)  # F of this draw -> the platform frame
        theta = np.concatenate([ind.base_joints, to_platform.apply(ind.platform_joints), ind.correction.offset[:, None],
                                ind.correction.gain[:, None]], axis=1).reshape(-1)
        # the draw's B_i are in the platform frame now, as the truth's: both describe the same platform origin
        out[d] = np.einsum("mai,i->ma", sens, theta - theta_true)
    return out


@dataclass
class Prediction:
    """The predicted position error of the calibrated model over a set of poses (its map) and summaries."""

    positions: FloatArray  # (M, 3) the poses of the map, m
    rotations: FloatArray  # (M, 3, 3)
    bound95: FloatArray  # (M,) m: the 95th percentile of the position error's norm at each pose
    rms: FloatArray  # (M,) m: sqrt(trace(cov)) at each pose
    method: str = "indirect_48"
    source: str = "linear"  # linear | monte carlo
    scale: float = 1.0  # the covariance's scale (the Birge ratio after a campaign)
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {"method": self.method, "propagation": self.source, "poses": int(self.bound95.size),
                "position_error_95_mm": float(np.max(self.bound95) * 1e3) if self.bound95.size else float("nan"),
                "position_error_95_median_mm": float(np.median(self.bound95) * 1e3) if self.bound95.size else
                float("nan"),
                "position_rms_mm": float(np.sqrt(np.mean(self.rms**2)) * 1e3) if self.rms.size else float("nan"),
                "covariance_scale": self.scale, **self.extra}


def map_poses(guard: Any, spacing: float = 0.04, z: float | None = None) -> CampaignPoses:
    """The map's poses: a square grid (spacing m) over the constant-orientation workspace at home height (level),
    the cells the guard passes."""
    kin = guard.kin
    h = kin.home_position
    zz = h[2] if z is None else z
    xs = np.arange(-0.6, 0.6 + 1e-9, spacing)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    p = np.stack([gx.ravel() + h[0], gy.ravel() + h[1], np.full(gx.size, zz)], axis=1)
    r = np.repeat(kin.home_rotation[None], p.shape[0], 0)
    ok = guard.check_batch(p, r).ok
    return CampaignPoses(p[ok], r[ok], [f"map {k}" for k in np.flatnonzero(ok)])


def predict_before(model: ClosureModel, design_poses: CampaignPoses, mm: MeasurementModel, at: CampaignPoses,
                   ) -> Prediction:
    """The linear prediction before the campaign: the design's poses measured as the tracker model says."""
    pose_cov = pose_covariance(design_poses.positions, design_poses.rotations, mm)
    cov = parameter_covariance(model, design_poses.positions, design_poses.rotations, pose_cov)
    pc = position_covariance(point_sensitivity(model, at.positions, at.rotations), cov)
    return Prediction(at.positions, at.rotations, norm_percentile(pc), np.sqrt(np.trace(pc, axis1=1, axis2=2)))


def predict_monte_carlo(model: ClosureModel, design_poses: CampaignPoses, mm: MeasurementModel, at: CampaignPoses,
                        draws: int = 200, seed: int = 1) -> tuple[Prediction, FloatArray]:
    """The Monte Carlo prediction (GUM S1) at the same poses, with its draws (draws, M, 3)."""
    err = monte_carlo_errors(model, design_poses.positions, design_poses.rotations, mm, at.positions, at.rotations,
                             draws, np.random.default_rng(seed))
    norms = np.linalg.norm(err, axis=2)
    rms = np.sqrt(np.mean(np.sum(err**2, axis=2), axis=0))
    return Prediction(at.positions, at.rotations, np.percentile(norms, 95.0, axis=0), rms, source="monte carlo",
                      extra={"draws": draws}), err


@dataclass
class AfterCampaign:
    """The prediction of a fitted closure model from its campaign, and its coverage on the validation poses."""

    prediction: Prediction
    validation_bound95: FloatArray  # (V,) m: model error and validation measurement, 95 % bound of the norm
    validation_error: FloatArray  # (V,) m: the measured position error's norm
    birge_ratio: float
    #: (48, 48): the identified parameters' covariance the prediction propagates (m, m/m), scaled by max(1, Birge)^2
    parameter_covariance: FloatArray = field(default_factory=lambda: np.zeros((N_PARAMETERS, N_PARAMETERS)))

    @property
    def coverage(self) -> float:
        return float(np.mean(self.validation_error <= self.validation_bound95)) if self.validation_error.size \
            else float("nan")

    def summary(self) -> dict[str, Any]:
        inside = int(np.sum(self.validation_error <= self.validation_bound95))
        return {**self.prediction.summary(),
                "validation": {"poses": int(self.validation_error.size), "inside_95": inside,
                               "coverage": self.coverage,
                               "per_pose": [{"error_mm": float(e * 1e3), "bound_95_mm": float(b * 1e3)}
                                            for e, b in zip(self.validation_error, self.validation_bound95,
                                                            strict=True)]},
                "birge_ratio": self.birge_ratio}


def _measured(poses: list[PoseData], names: list[str]) -> tuple[FloatArray, FloatArray]:
    pts = np.array([[p.points[n] for n in names] for p in poses])
    cov = np.array([[p.covariances[n] for n in names] for p in poses])
    return pts, cov


def predict_after(outcome: Any, at: CampaignPoses | None = None, method: str = "indirect_48") -> AfterCampaign:
    """The fitted closure model's predicted accuracy from its own campaign (outcome: a CalibrationOutcome), in the
    calibrated frames; `at` poses in the nominal base frame (None: the validation poses only)."""
    res = outcome.models.get(method)
    if res is None or res.indirect is None:
        raise CalibrationError(f"no {method} model to predict the accuracy of ({outcome.errors.get(method, '')})")
    from hexapod_ros.core.calibration.direct import IDENTIFICATION_STEPS

    ind = res.indirect
    frame = outcome.validation_frame
    ident_all = outcome.data.of_step(*IDENTIFICATION_STEPS)
    t_p = res.t_p  # F -> calibrated platform
    refl_f = t_p.inverse().apply(res.model.reflectors)  # the reflectors in F
    id_frame = reflector_frame(ident_all)  # the frame the identification used (the same poses, the same fit)
    use = id_frame.measured(ident_all)
    names = REFLECTORS[: refl_f.shape[0]]
    model = ClosureModel(ind.base_joints, ind.platform_joints, ind.correction.offset, ind.correction.gain)
    tk = [id_frame.pose(p) for p in use]
    p = np.array([t.translation for t in tk])
    r = np.array([t.rotation for t in tk])
    pts, covs = _measured(use, names)
    pose_cov = pose_covariance_from(pts, covs, r, id_frame.reference)
    cov = parameter_covariance(model, p, r, pose_cov)
    # the Birge ratio: the fit's residuals against the variances the tracker model gives them
    h = residual_sensitivity(model, p, r)
    var = np.einsum("nka,nab,nkb->nk", h, pose_cov, h)
    _u, _, rho = model.legs(p, r)
    cmd = np.array([q.commanded_legs for q in use])
    resid = rho - (1.0 + model.gain) * cmd - model.offset
    dof = resid.size - N_PARAMETERS
    chi2 = float(np.sum(resid**2 / var))
    birge = float(np.sqrt(chi2 / dof)) if dof > 0 else 1.0
    scale = max(1.0, birge) ** 2
    cov = cov * scale
    # what the residuals hold beyond the measurement's noise is an error the model does not describe; it is in
    # every leg at every pose, the validation's and the map's too: a leg-length variance of its own
    excess = max(0.0, float(np.sum(resid**2)) / dof - float(np.mean(var))) if dof > 0 else 0.0
    c_f = t_p.inverse().apply(np.zeros(3))  # the calibrated platform origin P in F
    # validation: the model's error at the commanded poses and the validation measurement's own
    val = frame.measured(outcome.data.of_step(ACCURACY_CHECK)) if frame is not None else []
    vb = np.zeros(0)
    ve = np.zeros(0)
    if val and res.accuracy is not None and res.accuracy.labels:
        tv = [frame.pose(q) for q in val]
        pv = np.array([t.translation for t in tv])
        rv = np.array([t.rotation for t in tv])
        cm = position_covariance(point_sensitivity(model, pv, rv, c_f), cov) + _leg_noise(model, pv, rv, c_f, excess)
        vpts, vcovs = _measured(val, names)
        vpose = pose_covariance_from(vpts, vcovs, rv, frame.reference)
        to_point = np.concatenate([np.broadcast_to(np.eye(3), (len(val), 3, 3)), -skew(rv @ c_f)], axis=-1)
        cmeas = np.einsum("mab,mbc,mdc->mad", to_point, vpose, to_point)
        vb = norm_percentile(cm + cmeas)
        ve = np.linalg.norm(res.accuracy.position_error, axis=1)
    if at is None:
        at = CampaignPoses(np.zeros((0, 3)), np.zeros((0, 3, 3)), [])
    # the map's poses (nominal base frame, platform frame) in the nest/F frames of the fit: by the calibrated frames
    t_b = res.t_b  # nest -> calibrated base
    pm = t_b.inverse().apply(at.positions) if at.positions.size else at.positions
    rm = (t_b.rotation.T @ at.rotations @ t_p.rotation) if at.positions.size else at.rotations
    if at.positions.size:
        pm = pm - np.einsum("nij,j->ni", rm, c_f)  # the platform frame's origin at the map pose -> F's origin
        pc = position_covariance(point_sensitivity(model, pm, rm, c_f), cov) + _leg_noise(model, pm, rm, c_f, excess)
        pred = Prediction(at.positions, at.rotations, norm_percentile(pc), np.sqrt(np.trace(pc, axis1=1, axis2=2)),
                          method, "linear", scale, {"unmodelled_leg_error_mm": float(np.sqrt(excess) * 1e3)})
    else:
        pred = Prediction(at.positions, at.rotations, np.zeros(0), np.zeros(0), method, "linear", scale)
    return AfterCampaign(pred, vb, ve, birge, cov)


def _leg_noise(model: ClosureModel, p: FloatArray, r: FloatArray, c: FloatArray, variance: float) -> FloatArray:
    """(M, 3, 3): the position covariance of a platform point from an independent leg-length error of `variance`
    m^2 in each leg (dx = J^-1 dl)."""
    jinv = np.linalg.inv(residual_sensitivity(model, p, r))
    to_point = np.concatenate([np.broadcast_to(np.eye(3), (p.shape[0], 3, 3)), -skew(r @ c)], axis=-1)
    k = np.einsum("mab,mbi->mai", to_point, jinv)
    return np.asarray(variance * np.einsum("mai,mbi->mab", k, k))

"""Designed calibration campaigns: poses chosen for what they tell the identification, within a tracker-time budget.

The paper's campaign fixes its poses in advance (sweeps to the workspace's edge at one height, tilts, the 8/50/92 %
stroke levels). A designed campaign chooses them instead, from candidates the guard passes, for the identification
of the closure model (core.calibration.indirect: A_i, B_i, length offset o_i and gain g_i per leg, 48 parameters),
measuring only the three platform reflectors at each pose.

Criterion: the predicted position error (I-optimality), reached from the D-optimal set.
  - D-optimality, log det M with M = sum_k g_k g_k^T / var_k (per leg: the problem separates, M is block-diagonal
    over the legs), minimises the volume of the parameters' confidence ellipsoid; it is invariant under a change
    of the parameters' units or frame (O1, the geometric mean of the singular values, is its root), and the
    determinant lemma makes an exchange of one pose a rank-one update (Fedorov's exchange algorithm). It starts
    the search (a greedy set, then exchanges).
  - What the user gets, though, is the position error where the cell is used: the I-criterion
    sum_i tr(M_i^-1 W_i), the mean squared position error of the platform origin that the parameters' errors
    leave over the use poses (the accuracy check's region: translations within 60 % of the sweeps, tilts to 4 deg),
    W_i = mean |K_i|^2 g_i g_i^T with K the forward kinematics' sensitivity to leg i's closure error. The exchange
    then minimises it (each swap by Sherman-Morrison). On the default simulated machine this took the validation
    RMS at half the paper's tracker time from 11.8 um (D) to 9.9 um (I), the paper's whole campaign giving
    10.3 um (benchmarks/bench_campaign_design.py).
The weights var_k are each leg's closure-residual variance at the pose: the tracker's error model (range and
transverse, at the pose's distance from the station) through the platform pose fitted to the reflectors.

Candidates: the direct method's sweep arcs (the paper's base- and platform-joint sweeps and stroke levels) and
poses on rays from home in random twist directions, at the edge of what the guard passes (less a margin) and half
way: every candidate is reached from home along the ray the guard checked, and a designed campaign visits each pose
from home (home -> pose -> home), so no move leaves the checked region.

The time model (TimeModel) is the same for every design: moves at the campaign's speeds, settling, tracker shots
(targets x repeats), and the technician's time per pose on a real cell (about 45 s).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.campaign import (
    STEP_TARGETS,
    CampaignPoses,
    actuator_poses,
    base_joint_poses,
    platform_joint_poses,
    scaled,
    validation_poses,
    workspace_poses,
)
from hexapod_ros.core.calibration.data import (
    ACCURACY_CHECK,
    ACTUATORS,
    BASE_JOINTS,
    DESIGNED_STEP,
    PLATFORM_JOINTS,
    REGISTER_STATION,
)
from hexapod_ros.core.calibration.direct import IDENTIFICATION_STEPS
from hexapod_ros.core.calibration.indirect import Observability, observability
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, REFLECTORS, TargetLayout
from hexapod_ros.core.metrology.tracker import TrackerErrorModel
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_rotation_vector, rotation_vector_to_matrix
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.types import BoolArray, FloatArray

DESIGNS = ("paper", "optimal")
#: D: the log-determinant of the identification's information; I: the predicted position error over the use poses
CRITERIA = ("I", "D")
#: where the I-criterion averages the predicted error (the region the cell is used in): the accuracy check's (60 % of
#: the sweeps, tilts to 4 deg), or the whole workspace the guard passes; or the user's own poses (design_region_poses)
REGIONS = ("workspace", "accuracy-check")
#: the region by default: a cell is calibrated for its whole working range
DEFAULT_REGION = "workspace"


def region_poses(guard: Guard, region: str | CampaignPoses, seed: int = 30, n: int = 200) -> CampaignPoses:
    """The poses (n of the named region, drawn with `seed`; a pose file's, campaign.read_pose_file; or the given
    ones) the I-criterion averages over."""
    if isinstance(region, str) and region not in REGIONS:
        from pathlib import Path

        from hexapod_ros.core.calibration.campaign import read_pose_file

        if not Path(region).is_file():
            raise ConfigurationError(f"design region must be one of {', '.join(REGIONS)} or a file of poses; there is "
                                     f"no file {region!r}")
        region = read_pose_file(region)
    if isinstance(region, CampaignPoses):
        if len(region.labels) < 1:
            raise ConfigurationError("the design region's pose list is empty")
        bad = np.flatnonzero(~guard.check_batch(region.positions, region.rotations).ok)
        if bad.size:
            raise ConfigurationError(f"{bad.size} of the design region's {len(region.labels)} poses are outside the "
                                     f"guard's limits (the first: {region.labels[int(bad[0])]})")
        return region
    if region == "workspace":
        return workspace_poses(guard, n, seed=seed + 2)
    if region == "accuracy-check":
        return validation_poses(guard, n, seed=seed + 1)
    raise ConfigurationError(f"design region must be one of {', '.join(REGIONS)} or a file of poses, got {region!r}")
#: the identification's parameters per leg: A_i (3), B_i (3), length offset, gain
PARAMETERS_PER_LEG = 8
#: the closure model's parameters: six legs of PARAMETERS_PER_LEG
N_PARAMETERS = 6 * PARAMETERS_PER_LEG
#: the fewest poses a designed campaign measures: 8 parameters per leg and one degree of freedom left per leg for
#: the residual's variance (the identification's s^2)
MIN_DESIGN_POSES = 9
#: where the tracker stands when nothing else is said (m, base frame): the simulated cell's station
DEFAULT_STATION_POSITION = np.array([3.2, -1.6, 1.3])


@dataclass(frozen=True)
class TimeModel:
    """Seconds of tracker work a campaign costs, the same model for every design."""

    technician_s_per_pose: float = 45.0  # the technician's work at a pose of a real cell (targets, beam, checks)
    shot_s: float = 1.0  # one tracker shot of one target (the tracker's own averaging)
    settle_s: float = 0.3  # s after a move before measuring (the calibration node's settle_time)
    linear_velocity: float = 0.15  # m/s of the campaign moves (the calibration node's max_linear_velocity)
    angular_velocity: float = 0.3  # rad/s (max_angular_velocity)
    ramp_s: float = 1.0  # s each move adds to start and stop (jerk-limited acceleration and deceleration)
    registration_targets: int = 3  # the station's registration on the nests
    repeats: int = 3  # shots per target (the calibration node's repeats)

    def __post_init__(self) -> None:
        for name in ("technician_s_per_pose", "shot_s", "settle_s", "ramp_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigurationError(f"time model: {name} must be finite and >= 0 s, got {v!r}")
        for name in ("linear_velocity", "angular_velocity"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigurationError(f"time model: {name} must be finite and > 0, got {v!r}")
        if self.repeats < 1:
            raise ConfigurationError(f"time model: repeats must be >= 1, got {self.repeats}")

    def move_s(self, p0: FloatArray, r0: FloatArray, p1: FloatArray, r1: FloatArray) -> FloatArray:
        """Seconds of the moves (N,) from poses p0 (N, 3), r0 (N, 3, 3) to p1, r1 (a straight move: the slower of
        its translation and its rotation, plus the ramps; 0 when it does not move)."""
        d = np.linalg.norm(np.asarray(p1) - np.asarray(p0), axis=-1)
        a = np.linalg.norm(matrix_to_rotation_vector(np.swapaxes(np.asarray(r0), -1, -2) @ np.asarray(r1)), axis=-1)
        t = np.maximum(d / self.linear_velocity, a / self.angular_velocity)
        return np.where(t > 1e-9, t + self.ramp_s, 0.0)

    def pose_s(self, targets: int, repeats: int | None = None) -> float:
        """Seconds at one pose: settling, the shots, the technician."""
        return self.settle_s + targets * (repeats or self.repeats) * self.shot_s + self.technician_s_per_pose

    def to_dict(self) -> dict[str, float]:
        return {"technician_s_per_pose": self.technician_s_per_pose, "shot_s": self.shot_s, "settle_s": self.settle_s,
                "linear_velocity_m_s": self.linear_velocity, "angular_velocity_rad_s": self.angular_velocity,
                "ramp_s": self.ramp_s, "repeats": self.repeats}


@dataclass(frozen=True)
class PlannedStep:
    """One step of a campaign's plan: its poses, what is measured there, and how they are reached."""

    name: str
    poses: CampaignPoses
    targets: tuple[str, ...]
    via_home: bool = False  # each pose reached from home and left back to it (a designed pose's checked ray)

    def __post_init__(self) -> None:
        if self.name not in STEP_TARGETS:
            raise ConfigurationError(f"campaign step {self.name!r} is not one of {sorted(STEP_TARGETS)}")

    @property
    def identification(self) -> bool:
        return self.name in IDENTIFICATION


IDENTIFICATION = IDENTIFICATION_STEPS


def step_time(step: PlannedStep, tm: TimeModel, start: tuple[FloatArray, FloatArray],
              home: tuple[FloatArray, FloatArray]) -> tuple[dict[str, float], tuple[FloatArray, FloatArray]]:
    """The step's seconds by kind (moves, settle, shots, technician, total) and the pose it ends at."""
    ps, rs = step.poses.positions, step.poses.rotations
    n = len(step.poses.labels)
    if n == 0:
        return {"poses": 0, "moves_s": 0.0, "settle_s": 0.0, "shots_s": 0.0, "technician_s": 0.0,
                "tracker_time_s": 0.0}, start
    end = (ps[-1], rs[-1])
    if step.via_home:
        end = home
        hp, hr = np.repeat(home[0][None], n, 0), np.repeat(home[1][None], n, 0)
        moves = float(tm.move_s(start[0][None], start[1][None], home[0][None], home[1][None])[0])
        moves += float(np.sum(tm.move_s(hp, hr, ps, rs)) + np.sum(tm.move_s(ps, rs, hp, hr)))  # out and back
    else:
        p0 = np.concatenate([start[0][None], ps[:-1]])
        r0 = np.concatenate([start[1][None], rs[:-1]])
        moves = float(np.sum(tm.move_s(p0, r0, ps, rs)))
    shots = n * len(step.targets) * tm.repeats * tm.shot_s
    out = {"poses": n, "moves_s": moves, "settle_s": n * tm.settle_s, "shots_s": shots,
           "technician_s": n * tm.technician_s_per_pose}
    out["tracker_time_s"] = out["moves_s"] + out["settle_s"] + out["shots_s"] + out["technician_s"]
    return out, end


def plan_time(plan: list[PlannedStep], tm: TimeModel, kin: Kinematics) -> dict[str, Any]:
    """The campaign's tracker time in the time model: the station's registration, then each step from where the
    previous one ended (from home). `identification_time_s` is the identification steps' share (what a design's
    budget bounds; the validation poses are the same for every design)."""
    home = (kin.home_position, kin.home_rotation)
    at = home
    registration = tm.registration_targets * tm.repeats * tm.shot_s + tm.technician_s_per_pose
    steps: dict[str, Any] = {REGISTER_STATION: {"poses": 0, "tracker_time_s": registration}}
    for step in plan:
        steps[step.name], at = step_time(step, tm, at, home)
    ident = sum(s["tracker_time_s"] for name, s in steps.items() if name in IDENTIFICATION)
    return {"tracker_time_s": sum(s["tracker_time_s"] for s in steps.values()), "identification_time_s": ident,
            "steps": steps, "time_model": tm.to_dict()}


# ---------------------------------------------------------------------------------------------- the criterion
@dataclass(frozen=True)
class MeasurementModel:
    """What the weights of the design (and the prediction) assume of the measurement."""

    tracker: TrackerErrorModel = field(default_factory=TrackerErrorModel)
    station_position: FloatArray = field(default_factory=lambda: DEFAULT_STATION_POSITION.copy())  # (3,) m, base
    layout: TargetLayout = DEFAULT_LAYOUT
    repeats: int = 3  # shots averaged per reflector

    def point_covariance(self, points: FloatArray) -> FloatArray:
        """Covariance (..., 3, 3) m^2 of a reflector measured at points (..., 3) m, base frame, `repeats` averaged."""
        p = np.asarray(points, dtype=np.float64)
        cov = self.tracker.covariance(p.reshape(-1, 3) - self.station_position) / self.repeats
        return np.asarray(cov.reshape(*p.shape[:-1], 3, 3))


def skew(v: FloatArray) -> FloatArray:
    """[v]x (..., 3, 3) of vectors v (..., 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def pose_covariance_from(points: FloatArray, covariances: FloatArray, rotations: FloatArray,
                         reflectors: FloatArray) -> FloatArray:
    """Covariance (N, 6, 6) of poses [dp; dw] (base frame: dp of the platform origin, dw a small rotation) fitted
    to reflectors (J, 3) (platform frame) measured at points (N, J, 3) with covariances (N, J, 3, 3): the
    linearised Kabsch fit, (sum_j A_j^T C_j^-1 A_j)^-1 with A_j = [I, -[R r_j]x]."""
    rr = np.einsum("nij,kj->nki", np.asarray(rotations).reshape(-1, 3, 3), reflectors)
    w = np.linalg.inv(np.asarray(covariances))
    a = np.concatenate([np.broadcast_to(np.eye(3), (*rr.shape, 3)), -skew(rr)], axis=-1)
    return np.asarray(np.linalg.inv(np.einsum("nkia,nkij,nkjb->nab", a, w, a)))


def pose_covariance(positions: FloatArray, rotations: FloatArray, mm: MeasurementModel) -> FloatArray:
    """pose_covariance_from at the points the tracker model expects at the poses (before the campaign)."""
    r = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    pts = np.asarray(positions, dtype=np.float64).reshape(-1, 1, 3) + np.einsum("nij,kj->nki", r, mm.layout.reflectors)
    return pose_covariance_from(pts, mm.point_covariance(pts), r, mm.layout.reflectors)


@dataclass(frozen=True)
class ClosureModel:
    """The closure model's parameters, in one frame: A_i (6, 3) base, B_i (6, 3) platform, offset and gain (6,)."""

    base_joints: FloatArray
    platform_joints: FloatArray
    offset: FloatArray = field(default_factory=lambda: np.zeros(6))
    gain: FloatArray = field(default_factory=lambda: np.zeros(6))

    @staticmethod
    def nominal(kin: Kinematics) -> ClosureModel:
        g = kin.geometry
        return ClosureModel(np.asarray(g.base_joints), np.asarray(g.platform_joints))

    def legs(self, positions: FloatArray, rotations: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Leg vectors' unit directions u (N, 6, 3), R B_i (N, 6, 3) and real lengths (N, 6) at poses."""
        rb = np.einsum("nij,kj->nki", rotations, self.platform_joints)
        d = positions[:, None, :] + rb - self.base_joints[None]
        rho = np.linalg.norm(d, axis=-1)
        return d / rho[..., None], rb, rho

    def commanded(self, positions: FloatArray, rotations: FloatArray) -> FloatArray:
        """The actuator lengths (N, 6) that reach the poses: (real - offset) / (1 + gain)."""
        return (self.legs(positions, rotations)[2] - self.offset) / (1.0 + self.gain)


def identification_rows(model: ClosureModel, positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """The closure residual's gradient (N, 6, 8) per pose and leg w.r.t. [A_i, B_i, o_i, g_i], as
    core.calibration.indirect differentiates it: [-u, R^T u, -1, -c]."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    u, _, _ = model.legs(p, r)
    c = model.commanded(p, r)
    rtu = np.einsum("nji,nkj->nki", r, u)
    return np.concatenate([-u, rtu, -np.ones((*c.shape, 1)), -c[..., None]], axis=-1)


def residual_sensitivity(model: ClosureModel, positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """How each leg's closure residual moves with the measured pose: h (N, 6, 6), dr_i = h_i . [dp; dw]."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    u, rb, _ = model.legs(p, r)
    return np.concatenate([u, np.cross(rb, u)], axis=-1)


def residual_variances(model: ClosureModel, positions: FloatArray, rotations: FloatArray, mm: MeasurementModel
                       ) -> FloatArray:
    """Variance (N, 6) m^2 of each leg's closure residual: the fitted pose's covariance through h."""
    h = residual_sensitivity(model, positions, rotations)
    cov = pose_covariance(positions, rotations, mm)
    return np.asarray(np.einsum("nka,nab,nkb->nk", h, cov, h))


def information(rows: FloatArray, variances: FloatArray) -> FloatArray:
    """The information matrices (6, 8, 8) of the legs: sum_k g g^T / var over the poses (rows (N, 6, 8))."""
    return np.asarray(np.einsum("nka,nkb->kab", rows, rows / variances[..., None]))


def d_criterion(rows: FloatArray, variances: FloatArray) -> float:
    """The D-criterion: the mean over the 48 parameters of log eigenvalue of M, (1/48) sum_i log det M_i (-inf when
    a leg's parameters are not identifiable)."""
    signs, logdets = np.linalg.slogdet(information(rows, variances))
    if np.any(signs <= 0):
        return -math.inf
    return float(np.sum(logdets) / N_PARAMETERS)


def position_sensitivity(model: ClosureModel, positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """K (N, 3, 6): the platform origin's position error per unit closure error of each leg at poses, with the
    commanded lengths held: J dx = -G dtheta, so dp = K (G dtheta) with K = -(J^-1)[:3]."""
    jac = residual_sensitivity(model, positions, rotations)  # the kinematic Jacobian's rows [u, (R b) x u]
    return np.asarray(-np.linalg.inv(jac)[:, :3, :])


def prediction_weights(model: ClosureModel, positions: FloatArray, rotations: FloatArray) -> FloatArray:
    """W (6, 8, 8): the mean over the use poses of |K_i|^2 g_i g_i^T per leg, so that the mean squared position
    error the parameters' errors cause there is sum_i tr(Cov_i W_i) (legs' errors taken independent)."""
    rows = identification_rows(model, positions, rotations)  # (U, 6, 8)
    k2 = np.sum(position_sensitivity(model, positions, rotations) ** 2, axis=1)  # (U, 6)
    return np.asarray(np.einsum("uk,uka,ukb->kab", k2, rows, rows) / rows.shape[0])


def i_criterion(rows: FloatArray, variances: FloatArray, weights: FloatArray) -> float:
    """The mean squared position error (m^2) over the use poses that the identification leaves: sum_i tr(M_i^-1 W_i)
    (inf when a leg's parameters are not identifiable)."""
    m = information(rows, variances)
    signs, _ = np.linalg.slogdet(m)
    if np.any(signs <= 0):
        return math.inf
    return float(np.sum(np.linalg.inv(m) * np.swapaxes(weights, -1, -2)))


def indices(rows: FloatArray) -> Observability:
    """O1-O5 (core.calibration.indirect.observability) of the identification Jacobian of these poses, unweighted as
    the calibration report's: the legs' rows stacked block-diagonally."""
    n = rows.shape[0]
    q = rows.shape[2]
    full = np.zeros((6 * n, 6 * q))
    for i in range(6):
        full[i * n:(i + 1) * n, i * q:(i + 1) * q] = rows[:, i, :]
    return observability(full)


def exchange(rows: FloatArray, variances: FloatArray, n: int, seed: int = 0, passes: int = 30,
             restarts: int = 4, weights: FloatArray | None = None) -> list[int]:
    """The n candidates (of rows (C, 6, 8), variances (C, 6)) whose information has the largest determinant:
    a greedy start (each next candidate the one that adds the most log det, regularised until identifiable),
    then Fedorov's exchange (the best swap of a chosen and an unchosen candidate, by the determinant lemma,
    until no swap gains), from `restarts` starts (the greedy one and random ones); the best result. Indices
    in ascending order. With `weights` (prediction_weights), the exchange then minimises the I-criterion
    (i_criterion: the mean squared position error over the use poses) from the D-optimal set, each swap by
    Sherman-Morrison."""
    c = rows.shape[0]
    if not PARAMETERS_PER_LEG <= n <= c:
        raise ConfigurationError(f"a design of {n} poses from {c} candidates: need {PARAMETERS_PER_LEG} <= n <= {c}")
    g = rows / np.sqrt(variances)[..., None]  # (C, 6, 8) whitened
    scale = np.einsum("cka,cka->ka", g, g) / c  # (6, 8) per parameter: the regularisation's scale
    rng = np.random.default_rng(seed)
    best: tuple[float, list[int]] | None = None
    for start in range(restarts):
        chosen = _greedy(g, n, scale) if start == 0 else list(rng.choice(c, n, replace=False))
        chosen = _exchange_passes(g, chosen, passes, scale)
        value = _logdet(g[chosen], scale * 0.0)
        # a start better by more than round-off: a symmetric machine's mirror designs have equal determinants, and
        # which of them wins must not hang on the last bits of the home pose's solve
        if best is None or value > best[0] + 1e-9 * max(1.0, abs(best[0])):
            best = (value, chosen)
    assert best is not None
    chosen = best[1]
    if weights is not None:
        chosen = _exchange_passes_i(g, chosen, passes, weights)
    return sorted(int(k) for k in chosen)


def i_swap_values(g: FloatArray, chosen: list[int], pos: int, w: FloatArray) -> tuple[float, FloatArray] | None:
    """The I-criterion of the chosen set (whitened rows g (C, 6, 8), weights w (6, 8, 8)) now, and (C,) with its
    candidate at `pos` swapped for each candidate c (inf for the chosen ones), by Sherman-Morrison: the leaving
    row removed, (M - a a^T)^-1 = M^-1 + M^-1 a a^T M^-1 / (1 - a^T M^-1 a), then each entering row b,
    tr((M1 + b b^T)^-1 W) = tr(M1^-1 W) - b^T M1^-1 W M1^-1 b / (1 + b^T M1^-1 b). None when removing it leaves a
    leg unidentifiable (only a swap could then)."""
    m = np.einsum("nka,nkb->kab", g[chosen], g[chosen])
    minv = np.linalg.inv(m)
    a = g[chosen[pos]]  # (6, 8) leaving
    ma = np.einsum("kab,kb->ka", minv, a)
    da = np.einsum("ka,ka->k", a, ma)
    if np.any(da >= 1.0 - 1e-12):
        return None
    m1 = minv + np.einsum("ka,kb->kab", ma, ma) / (1.0 - da)[:, None, None]  # (M - a a^T)^-1
    now = float(np.sum(minv * np.swapaxes(w, -1, -2)))
    base = np.sum(m1 * np.swapaxes(w, -1, -2), axis=(1, 2))  # (6,) tr(M1^-1 W)
    q = np.einsum("kab,kbc,kcd->kad", m1, w, m1)
    num = np.einsum("cka,kab,ckb->ck", g, q, g)
    den = 1.0 + np.einsum("cka,kab,ckb->ck", g, m1, g)
    after: FloatArray = np.sum(base[None] - num / den, axis=1)  # (C,) the criterion with candidate c in pos
    after[chosen] = np.inf
    return now, after


def _exchange_passes_i(g: FloatArray, chosen: list[int], passes: int, w: FloatArray) -> list[int]:
    chosen = list(chosen)
    for _ in range(passes):
        improved = False
        for pos in range(len(chosen)):
            values = i_swap_values(g, chosen, pos, w)
            if values is None:
                continue
            now, after = values
            k = _first_best(-after)
            if after[k] < now * (1.0 - 1e-9):
                chosen[pos] = k
                improved = True
        if not improved:
            break
    return chosen


def _first_best(values: FloatArray) -> int:
    """The first index of the largest value, values within 1e-9 (relative) of it counting as equal: a symmetric
    machine offers mirror candidates of equal worth, and round-off alone (1e-18 m in the home pose) must not
    choose between them, or the design changes with the solver that found home."""
    best = float(np.max(values))
    if not math.isfinite(best):
        return int(np.argmax(values))
    return int(np.flatnonzero(values >= best - 1e-9 * max(abs(best), 1e-300))[0])


def _logdet(g: FloatArray, ridge: FloatArray) -> float:
    m = np.einsum("nka,nkb->kab", g, g) + np.einsum("ka,ab->kab", ridge, np.eye(g.shape[2]))
    signs, logdets = np.linalg.slogdet(m)
    return float(np.sum(logdets)) if np.all(signs > 0) else -math.inf


def _greedy(g: FloatArray, n: int, scale: FloatArray) -> list[int]:
    ridge = 1e-6 * scale
    m = np.einsum("ka,ab->kab", ridge, np.eye(g.shape[2]))
    chosen: list[int] = []
    free = np.ones(g.shape[0], dtype=bool)
    for _ in range(n):
        minv = np.linalg.inv(m)
        gain = np.sum(np.log1p(np.einsum("cka,kab,ckb->ck", g, minv, g)), axis=1)
        gain[~free] = -np.inf
        k = _first_best(gain)
        chosen.append(k)
        free[k] = False
        m = m + np.einsum("ka,kb->kab", g[k], g[k])
    return chosen


def _exchange_passes(g: FloatArray, chosen: list[int], passes: int, scale: FloatArray) -> list[int]:
    chosen = list(chosen)
    ridge = 1e-9 * scale  # only to invert a not yet identifiable start
    for _ in range(passes):
        improved = False
        for pos in range(len(chosen)):
            m = np.einsum("nka,nkb->kab", g[chosen], g[chosen]) + np.einsum("ka,ab->kab", ridge, np.eye(g.shape[2]))
            minv = np.linalg.inv(m)
            a = g[chosen[pos]]  # (6, 8) leaving
            da = np.einsum("ka,kab,kb->k", a, minv, a)
            db = np.einsum("cka,kab,ckb->ck", g, minv, g)
            ab = np.einsum("ka,kab,ckb->ck", a, minv, g)
            ratio = (1.0 + db) * (1.0 - da) + ab**2  # det(M - a a^T + b b^T) / det M, per leg
            with np.errstate(divide="ignore", invalid="ignore"):
                gain = np.sum(np.log(np.maximum(ratio, 1e-300)), axis=1)
            gain[chosen] = -np.inf
            k = _first_best(gain)
            if gain[k] > 1e-9:
                chosen[pos] = k
                improved = True
        if not improved:
            break
    return chosen


# ---------------------------------------------------------------------------------------------- the candidates
def ray_passes(guard: Guard, positions: FloatArray, rotations: FloatArray, samples: int = 40) -> BoolArray:
    """(N,) True where the straight move from home to the pose (the planner's LINEAR path: position and rotation
    vector linear in one parameter) passes the guard at `samples` points."""
    kin = guard.kin
    p0, r0 = kin.home_position, kin.home_rotation
    lam = np.linspace(0.0, 1.0, samples)
    dp = np.asarray(positions) - p0
    w = matrix_to_rotation_vector(np.swapaxes(r0, -1, -2)[None] @ np.asarray(rotations))  # (N, 3) body frame
    n = dp.shape[0]
    pp = p0 + lam[None, :, None] * dp[:, None, :]
    rr = r0 @ rotation_vector_to_matrix((lam[None, :, None] * w[:, None, :]).reshape(-1, 3))
    ok = guard.check_batch(pp.reshape(-1, 3), rr).ok.reshape(n, samples)
    return np.asarray(np.all(ok, axis=1))


def candidate_poses(guard: Guard, directions: int = 160, seed: int = 30, margin: float = 0.005,
                    reach: float = 0.6, sweep_share: float = 1.0, shares: tuple[float, ...] = (1.0, 0.5)
                    ) -> CampaignPoses:
    """The candidates of a designed campaign: the direct method's sweep arcs (the paper's base- and platform-joint
    sweeps and the stroke levels), and on `directions` rays from home in random twist directions (translations,
    rotations and both at once) the furthest pose the guard passes less `margin`, and the pose half way. Only
    poses whose straight move from home passes the guard are kept."""
    kin = guard.kin
    rng = np.random.default_rng(seed)
    arcs = [scaled(base_joint_poses(guard), sweep_share), scaled(platform_joint_poses(guard), sweep_share),
            actuator_poses(guard)]
    pos = [a.positions for a in arcs]
    rot = [a.rotations for a in arcs]
    labels = [f"{name}: {lab}" for name, a in zip(("base sweep", "platform sweep", "stroke level"), arcs, strict=True)
              for lab in a.labels]
    p0, r0 = kin.home_position, kin.home_rotation
    for k in range(directions):
        v, w = rng.normal(size=3), rng.normal(size=3)
        mix = rng.uniform(0.0, 0.5 * math.pi)  # 0: a pure translation, pi/2: a pure rotation
        d = np.concatenate([math.cos(mix) * v / np.linalg.norm(v), math.sin(mix) * w / np.linalg.norm(w)])
        s, _, _ = guard.furthest_along(p0, r0, d, reach)
        s -= margin
        if s < 0.02:
            continue
        for share in shares:
            pos.append((p0 + share * s * d[:3])[None])
            rot.append((rotation_vector_to_matrix(share * s * d[3:]) @ r0)[None])
            labels.append(f"ray {k + 1} at {100 * share:.0f} % of its reach")
    cand = CampaignPoses(np.concatenate(pos), np.concatenate(rot), labels)
    ok = guard.check_batch(cand.positions, cand.rotations).ok & ray_passes(guard, cand.positions, cand.rotations)
    keep = np.flatnonzero(ok)
    return CampaignPoses(cand.positions[keep], cand.rotations[keep], [cand.labels[k] for k in keep])


# ---------------------------------------------------------------------------------------------- the plans
@dataclass
class CampaignDesign:
    """A campaign's plan and what it is expected to give."""

    design: str
    plan: list[PlannedStep]
    time: dict[str, Any]
    d_criterion: float
    observability: Observability
    budget_s: float | None = None
    candidates: int = 0

    @property
    def identification_poses(self) -> CampaignPoses:
        steps = [s.poses for s in self.plan if s.identification]
        return CampaignPoses(np.concatenate([s.positions for s in steps]), np.concatenate([s.rotations for s in steps]),
                             [lab for s in steps for lab in s.labels])

    def fingerprint(self) -> str:
        """A short hash of the identification poses (mm and mrad, rounded): the same design, the same print."""
        p = self.identification_poses
        text = np.round(np.concatenate([p.positions * 1e3, p.rotations.reshape(-1, 9) * 1e3], axis=1)).astype(int)
        return hashlib.sha256(text.tobytes()).hexdigest()[:12]

    def summary(self) -> dict[str, Any]:
        o = self.observability
        return {"design": self.design, "tracker_time_s": self.time["tracker_time_s"],
                "identification_time_s": self.time["identification_time_s"],
                "budget_s": self.budget_s, "identification_poses": len(self.identification_poses.labels),
                "d_criterion": self.d_criterion, "candidates": self.candidates, "fingerprint": self.fingerprint(),
                "indices": {"O1": o.o1, "O2": o.o2, "O3": o.o3, "O4": o.o4, "O5": o.o5,
                            "condition_number": o.condition_number, "rank": o.rank, "parameters": o.parameters},
                "time": self.time}


def _assess(design: str, plan: list[PlannedStep], kin: Kinematics, tm: TimeModel, mm: MeasurementModel,
            budget_s: float | None = None, candidates: int = 0) -> CampaignDesign:
    steps = [s.poses for s in plan if s.identification]
    p = np.concatenate([s.positions for s in steps])
    r = np.concatenate([s.rotations for s in steps])
    model = ClosureModel.nominal(kin)
    rows = identification_rows(model, p, r)
    var = residual_variances(model, p, r, mm)
    return CampaignDesign(design, plan, plan_time(plan, tm, kin), d_criterion(rows, var), indices(rows), budget_s,
                          candidates)


def paper_design(guard: Guard, tm: TimeModel | None = None, mm: MeasurementModel | None = None, validation: int = 8,
                 sweep_share: float = 1.0) -> CampaignDesign:
    """The paper's campaign (core.calibration.campaign), as the calibration node runs it, assessed."""
    tm, mm = tm or TimeModel(), mm or MeasurementModel()
    plan = [PlannedStep(BASE_JOINTS, scaled(base_joint_poses(guard), sweep_share), tuple(STEP_TARGETS[BASE_JOINTS])),
            PlannedStep(PLATFORM_JOINTS, scaled(platform_joint_poses(guard), sweep_share),
                        tuple(STEP_TARGETS[PLATFORM_JOINTS])),
            PlannedStep(ACTUATORS, actuator_poses(guard), tuple(STEP_TARGETS[ACTUATORS])),
            PlannedStep(ACCURACY_CHECK, validation_poses(guard, validation), tuple(STEP_TARGETS[ACCURACY_CHECK]))]
    return _assess("paper", plan, guard.kin, tm, mm)


def optimal_design(guard: Guard, budget_s: float, tm: TimeModel | None = None, mm: MeasurementModel | None = None,
                   validation: int = 8, seed: int = 30, directions: int = 160,
                   candidates: CampaignPoses | None = None, criterion: str = "I",
                   use: CampaignPoses | None = None, region: str | CampaignPoses = DEFAULT_REGION) -> CampaignDesign:
    """The optimal campaign whose identification fits in `budget_s` s of the time model: as many designed poses as
    the budget holds (each visited from home, its three reflectors measured), chosen by exchange from the
    candidates for `criterion` (CRITERIA) over `region` (REGIONS, or poses: region_poses; `use` overrides it with
    the poses themselves); the same validation poses as the paper's campaign. ConfigurationError when the budget
    cannot hold MIN_DESIGN_POSES poses."""
    tm, mm = tm or TimeModel(), mm or MeasurementModel()
    if not (math.isfinite(budget_s) and budget_s > 0):
        raise ConfigurationError(f"time budget must be a positive number of seconds, got {budget_s!r}")
    kin = guard.kin
    cand = candidates if candidates is not None else candidate_poses(guard, directions, seed)
    model = ClosureModel.nominal(kin)
    rows = identification_rows(model, cand.positions, cand.rotations)
    var = residual_variances(model, cand.positions, cand.rotations, mm)
    home = (kin.home_position, kin.home_rotation)
    per_pose = tm.pose_s(len(REFLECTORS))
    there = tm.move_s(np.repeat(home[0][None], len(cand.labels), 0), np.repeat(home[1][None], len(cand.labels), 0),
                      cand.positions, cand.rotations)
    least = per_pose + 2.0 * float(np.min(there)) if there.size else per_pose
    n = min(int(budget_s // least), len(cand.labels))
    if n < MIN_DESIGN_POSES:
        need = MIN_DESIGN_POSES * (per_pose + 2.0 * float(np.median(there)))
        raise ConfigurationError(f"time budget {budget_s / 60:.1f} min holds {n} designed poses of {per_pose:.0f} s or "
                                 f"more; a designed campaign needs at least {MIN_DESIGN_POSES} (about "
                                 f"{need / 60:.1f} min)")
    if criterion not in CRITERIA:
        raise ConfigurationError(f"design criterion must be one of {CRITERIA}, got {criterion!r}")
    weights = None
    if criterion == "I":
        use = use if use is not None else region_poses(guard, region, seed)
        weights = prediction_weights(model, use.positions, use.rotations)
    while True:
        chosen = exchange(rows, var, n, seed, weights=weights)
        step = _designed_step(cand, chosen)
        t, _ = step_time(step, tm, home, home)
        if t["tracker_time_s"] <= budget_s or n <= MIN_DESIGN_POSES:
            break
        n -= 1
    if t["tracker_time_s"] > budget_s:
        raise ConfigurationError(f"time budget {budget_s / 60:.1f} min: {MIN_DESIGN_POSES} designed poses take "
                                 f"{t['tracker_time_s'] / 60:.1f} min")
    plan = [step, PlannedStep(ACCURACY_CHECK, validation_poses(guard, validation),
                              tuple(STEP_TARGETS[ACCURACY_CHECK]))]
    return _assess("optimal", plan, kin, tm, mm, budget_s, len(cand.labels))


def _designed_step(cand: CampaignPoses, chosen: list[int]) -> PlannedStep:
    # visited in order of azimuth about home (the moves via home do not depend on it; the thermal drift's
    # effect spreads over the workspace instead of following the candidates' order)
    # (the azimuth to 1e-9 rad, then the candidate's index: poses on the home axis, as a stroke level, have an
    # azimuth of round-off alone)
    order = sorted(chosen, key=lambda k: math.atan2(cand.positions[k, 1], cand.positions[k, 0]))
    poses = CampaignPoses(cand.positions[order], cand.rotations[order],
                          [f"designed {j + 1} ({cand.labels[k]})" for j, k in enumerate(order)])
    return PlannedStep(DESIGNED_STEP, poses, tuple(REFLECTORS), via_home=True)


def design_campaign(guard: Guard, design: str, budget_s: float | None = None, tm: TimeModel | None = None,
                    mm: MeasurementModel | None = None, validation: int = 8, sweep_share: float = 1.0,
                    seed: int = 30, region: str | CampaignPoses = DEFAULT_REGION) -> CampaignDesign:
    """The campaign of `design` (one of DESIGNS); 'optimal' needs `budget_s` and takes `region`."""
    if design == "paper":
        return paper_design(guard, tm, mm, validation, sweep_share)
    if design == "optimal":
        if budget_s is None:
            raise ConfigurationError("an optimal design needs a time budget (--time-budget-min, design_time_budget)")
        return optimal_design(guard, budget_s, tm, mm, validation, seed, region=region)
    raise ConfigurationError(f"design must be one of {DESIGNS}, got {design!r}")

"""A calibration campaign simulated without ROS: the same poses (core.calibration.campaign), the as-built cell
at rest at each commanded pose, the same tracker error model and target layout as the ingester.

For tests and studies of the analysis against known truth (what the nodes record, minus the
dynamics: the drives reach the commanded lengths exactly, as they do at rest within 2 um).
"""

from __future__ import annotations

import numpy as np

from hexapod_ros.core.calibration.campaign import (
    STEP_REPEATS,
    STEP_TARGETS,
    CampaignPoses,
    actuator_poses,
    base_joint_poses,
    platform_joint_poses,
    scaled,
    validation_poses,
)
from hexapod_ros.core.calibration.data import (
    ACCURACY_CHECK,
    ACTUATORS,
    BASE_JOINTS,
    PLATFORM_JOINTS,
    REGISTER_STATION,
    CampaignData,
    PoseData,
)
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT, TargetLayout, target_positions
from hexapod_ros.core.metrology.tracker import TrackerErrorModel, measure
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import CalibratedModel
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.motion.guard import Guard, GuardLimits

DEFAULT_STATION = Rigid(np.eye(3), np.zeros(3))


def simulate_campaign(cell: AsBuiltCell, rng: np.random.Generator, model: TrackerErrorModel | None = None,
                      station: Rigid | None = None, layout: TargetLayout = DEFAULT_LAYOUT, sweep_share: float = 1.0,
                      validation: int = 8, repeats: int = 3, seconds_per_pose: float = 45.0,
                      extra_steps: dict[str, CampaignPoses] | None = None,
                      controller: CalibratedModel | None = None,
                      step_repeats: dict[str, int] | None = None, limits: GuardLimits | None = None,
                      steps: dict[str, CampaignPoses] | None = None) -> CampaignData:
    """Every step's poses commanded on the nominal model, reached by the as-built cell, measured. The k-th
    pose is measured at k x seconds_per_pose s (the cell's thermal profile, when it has one). `extra_steps`
    (name -> poses; the name one of campaign.STEP_TARGETS) come after the campaign's, in that order.
    `controller`: the model the controller commands with (its IK and actuator corrections, poses in its
    frames), as with a calibrated model loaded in the cell; None: the nominal model. `step_repeats`: shots
    per target of the steps that take more than `repeats` (default campaign.STEP_REPEATS, as the
    calibration node does). `limits`: the cell's guard limits the poses are planned within (the calibration node
    reads them from the guard node; here the caller states them); None: the guard's defaults. `steps`: the campaign's
    identification and validation steps in order (name -> poses; a designed campaign's, core.calibration.design),
    instead of the paper's four."""
    per_step = STEP_REPEATS if step_repeats is None else step_repeats
    model = model or TrackerErrorModel()
    if station is None:
        from hexapod_ros.core.model.orientation import tt_to_matrix

        station = Rigid(tt_to_matrix(2.7, 0.05, 0.4).reshape(3, 3), np.array([3.2, -1.6, 1.3]))
    guard = Guard(Kinematics(cell.nominal), limits or GuardLimits())
    nominal = guard.kin
    true_kin = Kinematics(cell.true)
    if steps is None:
        steps = {BASE_JOINTS: scaled(base_joint_poses(guard), sweep_share),
                 PLATFORM_JOINTS: scaled(platform_joint_poses(guard), sweep_share),
                 ACTUATORS: actuator_poses(guard), ACCURACY_CHECK: validation_poses(guard, validation)}
    steps = {**steps, **(extra_steps or {})}
    poses: list[PoseData] = []
    k_all = 0
    # the rods within each actuator's lost motion, pose after pose in the campaign's order, from rest
    # at mid-stroke (the nuts reach the commanded lengths exactly: no dynamics here)
    half = np.zeros(6) if cell.lost_motion is None else 0.5 * cell.lost_motion
    rod = cell.actuator_errors.real_from_commanded(np.asarray(cell.nominal.stroke_mid, dtype=np.float64))
    for step, cp in steps.items():
        times = np.asarray((k_all + np.arange(len(cp.labels))) * seconds_per_pose, dtype=np.float64)
        k_all += len(cp.labels)
        growth = cell.thermal.growth(times) if cell.thermal is not None else np.zeros(len(cp.labels))
        # the cell's temperature sensor (ideal), as joint_driver_sim publishes it; none without a profile
        temps = cell.thermal.temperature(times) if cell.thermal is not None else np.full(len(cp.labels), np.nan)
        if controller is None:
            cmd = nominal.leg_lengths(cp.positions, cp.rotations)
        else:  # a temperature-compensated model scales by the sensor's reading
            real_wanted = Kinematics(controller.geometry).leg_lengths(cp.positions, cp.rotations)
            cmd = controller.command_at(real_wanted, temps if cell.thermal is not None else None)
        nut = cell.actuator_errors.real_from_commanded(cmd)
        rods = np.empty_like(nut)
        for k in range(nut.shape[0]):
            rod = np.minimum(np.maximum(rod, nut[k] - half), nut[k] + half)
            rods[k] = rod
        real = rods * (1.0 + growth[:, None])
        fk = true_kin.forward(real, cp.positions, cp.rotations, check_stroke=False)
        names = STEP_TARGETS[step]
        n_shots = int(per_step.get(step, repeats))
        for k in range(len(cp.labels)):
            p, r = fk.position[k], fk.rotation[k]
            a = cell.true.base_joints
            b = p + cell.true.platform_joints @ r.T
            true_pts, _ = target_positions(names, layout, a, b, p, r)
            pts, _cov, _lost = measure(np.repeat(true_pts, n_shots, axis=0), station, model, rng)
            mean_t = np.nanmean(pts.reshape(len(names), n_shots, 3), axis=1)
            cov_t = model.covariance(mean_t) / n_shots
            pose = PoseData(step, k + 1, cp.labels[k], cp.positions[k], cp.rotations[k], cmd[k],
                            temperature_c=float(temps[k]))
            for j, name in enumerate(names):
                if np.all(np.isfinite(mean_t[j])):
                    pose.points[name] = station.apply(mean_t[j])
                    pose.covariances[name] = station.apply_covariance(cov_t[j])
            poses.append(pose)
    return CampaignData(poses, [REGISTER_STATION, *steps], {}, "simulated (core.sim.campaign)")

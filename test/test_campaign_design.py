"""Issue 30: designed campaigns (core.calibration.design) and the predicted accuracy (core.calibration.prediction).

Oracles: a brute-force search over a few candidates with the information matrix built pose by pose in a plain loop;
the guard's own check of every returned pose; the time model summed by hand; a Monte Carlo through the production
identification against the linear propagation; coverage of held-out poses on simulated machines whose errors the
model does not hold (thermal drift, lost motion, settling).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.calibration.campaign import CampaignPoses, validation_poses
from hexapod_ros.core.calibration.design import (
    MIN_DESIGN_POSES,
    ClosureModel,
    MeasurementModel,
    PlannedStep,
    TimeModel,
    candidate_poses,
    d_criterion,
    exchange,
    i_criterion,
    i_swap_values,
    identification_rows,
    optimal_design,
    paper_design,
    plan_time,
    prediction_weights,
    residual_variances,
    step_time,
)
from hexapod_ros.core.calibration.pipeline import run_calibration
from hexapod_ros.core.calibration.prediction import predict_after, predict_before, predict_monte_carlo
from hexapod_ros.core.calibration.thermal import compensation_for
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.metrology.targets import REFLECTORS
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.motion.guard import Guard, GuardLimits
from hexapod_ros.core.sim.campaign import simulate_campaign
from hexapod_ros.resources import config_dir, default_geometry_file


@pytest.fixture(scope="module")
def guard() -> Guard:
    return Guard(Kinematics(load_geometry(default_geometry_file())))


@pytest.fixture(scope="module")
def candidates(guard: Guard) -> CampaignPoses:
    return candidate_poses(guard, directions=60)


def _plain_logdet(kin: Kinematics, poses: CampaignPoses, idx: tuple[int, ...], mm: MeasurementModel) -> float:
    """log det of each leg's information, built pose by pose from the closure's gradient written out here."""
    g = kin.geometry
    total = 0.0
    var = residual_variances(ClosureModel.nominal(kin), poses.positions[list(idx)], poses.rotations[list(idx)], mm)
    for i in range(6):
        m = np.zeros((8, 8))
        for j, k in enumerate(idx):
            p, r = poses.positions[k], poses.rotations[k]
            leg = p + r @ g.platform_joints[i] - g.base_joints[i]
            u = leg / np.linalg.norm(leg)
            row = np.concatenate([-u, r.T @ u, [-1.0], [-np.linalg.norm(leg)]])
            m += np.outer(row, row) / var[j, i]
        total += np.linalg.slogdet(m)[1]
    return total / 48.0


def test_the_criterion_and_the_exchange_against_a_brute_force_search(guard: Guard, candidates: CampaignPoses) -> None:
    mm = MeasurementModel()
    rng = np.random.default_rng(4)
    few = rng.choice(len(candidates.labels), 11, replace=False)
    small = CampaignPoses(candidates.positions[few], candidates.rotations[few], [candidates.labels[k] for k in few])
    model = ClosureModel.nominal(guard.kin)
    rows = identification_rows(model, small.positions, small.rotations)
    var = residual_variances(model, small.positions, small.rotations, mm)
    values = {c: _plain_logdet(guard.kin, small, c, mm) for c in itertools.combinations(range(11), 9)}
    for c in list(values)[:5]:
        assert math.isclose(d_criterion(rows[list(c)], var[list(c)]), values[c], rel_tol=1e-9, abs_tol=1e-9)
    best = max(values, key=lambda c: values[c])
    got = tuple(exchange(rows, var, 9, seed=1))
    assert values[got] >= values[best] - 1e-9, (got, best)


def test_the_i_exchange_never_does_worse_than_the_d_optimal_set_it_starts_from(guard: Guard,
                                                                              candidates: CampaignPoses) -> None:
    mm = MeasurementModel()
    model = ClosureModel.nominal(guard.kin)
    rows = identification_rows(model, candidates.positions, candidates.rotations)
    var = residual_variances(model, candidates.positions, candidates.rotations, mm)
    use = validation_poses(guard, 40, seed=3)
    w = prediction_weights(model, use.positions, use.rotations)
    d_set = exchange(rows, var, 12, seed=2)
    i_set = exchange(rows, var, 12, seed=2, weights=w)
    assert i_criterion(rows[i_set], var[i_set], w) <= i_criterion(rows[d_set], var[d_set], w)
    # the I-criterion written out: each leg's covariance M_i^-1 through the position's sensitivity to that leg,
    # K = -(J^-1)[:3] with J's rows [u, (R b) x u], averaged over the use poses
    g = guard.kin.geometry
    m = [np.zeros((8, 8)) for _ in range(6)]
    for k in i_set:
        p, r = candidates.positions[k], candidates.rotations[k]
        for i in range(6):
            leg = p + r @ g.platform_joints[i] - g.base_joints[i]
            u = leg / np.linalg.norm(leg)
            row = np.concatenate([-u, r.T @ u, [-1.0], [-np.linalg.norm(leg)]])
            m[i] += np.outer(row, row) / var[k, i]
    total = 0.0
    for p, r in zip(use.positions, use.rotations, strict=True):
        jac, rows_u = np.zeros((6, 6)), []
        for i in range(6):
            rb = r @ g.platform_joints[i]
            leg = p + rb - g.base_joints[i]
            u = leg / np.linalg.norm(leg)
            jac[i] = np.concatenate([u, np.cross(rb, u)])
            rows_u.append(np.concatenate([-u, r.T @ u, [-1.0], [-np.linalg.norm(leg)]]))
        kmat = -np.linalg.inv(jac)[:3]
        for i in range(6):
            total += float(kmat[:, i] @ kmat[:, i]) * float(rows_u[i] @ np.linalg.solve(m[i], rows_u[i]))
    assert math.isclose(i_criterion(rows[i_set], var[i_set], w), total / len(use.labels), rel_tol=1e-8)


def test_each_sherman_morrison_swap_value_is_the_i_criterion_of_the_swapped_set(guard: Guard,
                                                                                candidates: CampaignPoses) -> None:
    """Issue 36 §3: the I-exchange's swap values (a mutation flipping the Sherman-Morrison update's sign passed every
    test). For chosen sets and positions, every candidate's value is i_criterion of the set with that candidate in
    that position, computed afresh (the inverse of the information matrix, no update): the oracle."""
    mm = MeasurementModel()
    model = ClosureModel.nominal(guard.kin)
    rng = np.random.default_rng(36)
    few = rng.choice(len(candidates.labels), 40, replace=False)
    rows = identification_rows(model, candidates.positions[few], candidates.rotations[few])
    var = residual_variances(model, candidates.positions[few], candidates.rotations[few], mm)
    use = validation_poses(guard, 20, seed=5)
    w = prediction_weights(model, use.positions, use.rotations)
    g = rows / np.sqrt(var)[..., None]
    checked = 0
    for trial in range(3):
        chosen = [int(k) for k in rng.choice(40, 12, replace=False)]
        for pos in (0, 5, 11):
            values = i_swap_values(g, chosen, pos, w)
            assert values is not None
            now, after = values
            assert math.isclose(now, i_criterion(rows[chosen], var[chosen], w), rel_tol=1e-9)
            for c in range(40):
                if c in chosen:
                    assert after[c] == math.inf
                    continue
                swapped = list(chosen)
                swapped[pos] = c
                assert math.isclose(after[c], i_criterion(rows[swapped], var[swapped], w), rel_tol=1e-7), \
                    (trial, pos, c, after[c])
                checked += 1
    assert checked == 3 * 3 * 28


@pytest.mark.parametrize("seed", [2, 4, 5])
def test_the_i_exchange_reaches_the_brute_force_i_optimum(guard: Guard, candidates: CampaignPoses, seed: int) -> None:
    """Issue 36 §3: the I-optimum of 12 candidates choose 9 by brute force (220 sets, the criterion of each computed
    afresh); the exchange from the D-optimal set reaches it, and the D-optimal set is not it (an exchange that did
    nothing passed every test)."""
    mm = MeasurementModel()
    model = ClosureModel.nominal(guard.kin)
    few = np.random.default_rng(seed).choice(len(candidates.labels), 12, replace=False)
    rows = identification_rows(model, candidates.positions[few], candidates.rotations[few])
    var = residual_variances(model, candidates.positions[few], candidates.rotations[few], mm)
    use = validation_poses(guard, 40, seed=3)
    w = prediction_weights(model, use.positions, use.rotations)
    values = {c: i_criterion(rows[list(c)], var[list(c)], w) for c in itertools.combinations(range(12), 9)}
    best = min(values, key=lambda c: values[c])
    d_set = tuple(exchange(rows, var, 9, seed=1))
    i_set = tuple(exchange(rows, var, 9, seed=1, weights=w))
    assert values[i_set] <= values[best] * (1 + 1e-9), (i_set, best, values[i_set] / values[best])
    assert values[d_set] > values[best] * 1.01 and d_set != i_set  # the I step did something


def test_the_design_does_not_hang_on_round_off_in_the_home_pose() -> None:
    """A symmetric machine offers mirror designs of equal worth: round-off in the home pose (1e-18 m, from the
    solver that found it) picked one or the other, and at the suite's 9-minute budget one fitted and the other did
    not ("9 designed poses take 9.0 min"). Oracle: the same poses (the visiting order by azimuth may differ for
    poses on the home axis, whose azimuth is round-off) and the same time for the home pose moved by +-1e-15 m
    and rotated by 1e-15 rad."""
    kin0 = Kinematics(load_geometry(default_geometry_file()))

    def design(kin: Kinematics) -> tuple[list[str], float]:
        d = optimal_design(Guard(kin), 540.0, validation=3, seed=21, region="accuracy-check")
        return sorted(label.split(" (", 1)[1] for label in d.identification_poses.labels), d.time["identification_time_s"]

    ref, t_ref = design(kin0)
    assert len(ref) == MIN_DESIGN_POSES and t_ref <= 540.0
    for dp, dw in (((1e-15, 0, 0), 0.0), ((0, -1e-15, 0), 0.0), ((0, 1e-15, 0), 1e-15), ((0, 0, 0), -1e-15)):
        kin = Kinematics(load_geometry(default_geometry_file()))
        c, s_ = math.cos(dw), math.sin(dw)
        kin.home_position = kin0.home_position + np.array(dp)
        kin.home_rotation = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ kin0.home_rotation
        got, t = design(kin)
        assert got == ref and t == pytest.approx(t_ref, abs=1e-6), (dp, dw)


def test_the_time_model_counts_the_technician_at_every_pose_and_at_the_registration(guard: Guard) -> None:
    """Issue 36 §3: the time model's figures by hand (a mutation leaving the technician's time out of pose_s and of the
    registration passed every test): a pose costs settle + targets x repeats x shot + technician; the registration
    its nests' shots + technician; a step of n poses, n technicians; 10 s more of technician per pose cost a paper
    campaign 10 s x (poses + 1)."""
    tm = TimeModel(technician_s_per_pose=45.0, shot_s=1.0, settle_s=0.3, repeats=3, registration_targets=3)
    assert tm.pose_s(3) == pytest.approx(0.3 + 3 * 3 * 1.0 + 45.0)
    assert tm.pose_s(2, repeats=5) == pytest.approx(0.3 + 2 * 5 * 1.0 + 45.0)
    d = paper_design(guard, tm)
    reg = d.time["steps"]["register_station"]["tracker_time_s"]
    assert reg == pytest.approx(3 * 3 * 1.0 + 45.0)
    poses = sum(st["poses"] for st in d.time["steps"].values())
    for step in d.time["steps"].values():
        if step["poses"]:
            assert step["technician_s"] == pytest.approx(step["poses"] * 45.0)
    slower = plan_time(d.plan, TimeModel(technician_s_per_pose=55.0, shot_s=1.0, settle_s=0.3, repeats=3),
                       guard.kin)
    assert slower["tracker_time_s"] - d.time["tracker_time_s"] == pytest.approx(10.0 * (poses + 1))


@settings(max_examples=4, deadline=None)
@given(st.floats(9.5, 40.0), st.integers(1, 50))
def test_the_budget_is_respected_and_every_pose_passes_the_guard(guard: Guard, candidates: CampaignPoses,
                                                                  minutes: float, seed: int) -> None:
    budget = minutes * 60.0
    tm = TimeModel()
    d = optimal_design(guard, budget, tm, validation=2, seed=seed, candidates=candidates)
    step = d.plan[0]
    assert d.time["identification_time_s"] <= budget
    # the time summed by hand: via home, out and back, each pose's settle, shots and technician
    home = (guard.kin.home_position, guard.kin.home_rotation)
    n = len(step.poses.labels)
    moves = sum(2 * float(tm.move_s(home[0][None], home[1][None], step.poses.positions[k][None],
                                    step.poses.rotations[k][None])[0]) for k in range(n))
    assert math.isclose(d.time["identification_time_s"],
                        moves + n * (tm.settle_s + len(REFLECTORS) * tm.repeats * tm.shot_s + tm.technician_s_per_pose),
                        rel_tol=1e-9)
    assert n >= MIN_DESIGN_POSES
    assert np.all(guard.check_batch(step.poses.positions, step.poses.rotations).ok)


def test_a_designed_campaign_under_tighter_limits_stays_inside_them() -> None:
    tight = Guard(Kinematics(load_geometry(default_geometry_file())),
                  GuardLimits(base_joint_half_angle=math.radians(25), platform_joint_half_angle=math.radians(25)))
    d = optimal_design(tight, 15 * 60.0, validation=4)
    for s in d.plan:
        assert np.all(tight.check_batch(s.poses.positions, s.poses.rotations).ok), s.name


def test_a_budget_too_small_is_refused_naming_it(guard: Guard, candidates: CampaignPoses) -> None:
    with pytest.raises(ConfigurationError, match=r"time budget 3\.0 min"):
        optimal_design(guard, 180.0, candidates=candidates)
    with pytest.raises(ConfigurationError, match="campaign step"):
        PlannedStep("no_such_step", candidates, ())


def test_the_paper_design_s_time_is_its_poses_in_the_time_model(guard: Guard) -> None:
    d = paper_design(guard)
    steps = d.time["steps"]
    assert [steps[s]["poses"] for s in ("base_joints", "platform_joints", "actuators")] == [9, 11, 3]
    tm = TimeModel()
    b = d.plan[0]
    t, _ = step_time(b, tm, (guard.kin.home_position, guard.kin.home_rotation),
                     (guard.kin.home_position, guard.kin.home_rotation))
    assert math.isclose(t["shots_s"], 9 * len(b.targets) * 3 * tm.shot_s)
    assert d.time["identification_time_s"] == pytest.approx(sum(steps[s]["tracker_time_s"] for s in
                                                                 ("base_joints", "platform_joints", "actuators")))


def test_the_monte_carlo_agrees_with_the_linear_propagation_within_its_sampling_error(guard: Guard) -> None:
    d = optimal_design(guard, 12 * 60.0, validation=2)
    model, mm = ClosureModel.nominal(guard.kin), MeasurementModel()
    at = validation_poses(guard, 12, seed=8)
    lin = predict_before(model, d.identification_poses, mm, at)
    draws = 300
    mc, err = predict_monte_carlo(model, d.identification_poses, mm, at, draws=draws, seed=3)
    # the mean squared error over the poses: its estimate from `draws` draws has a relative standard error of
    # about sqrt(2 / draws) per pose (less over 12 correlated poses); 4 of them is the test's margin
    ratio = float(np.mean(mc.rms**2) / np.mean(lin.rms**2))
    assert abs(ratio - 1.0) < 4 * math.sqrt(2.0 / draws), ratio
    assert np.all(np.isfinite(err))


@pytest.mark.parametrize("machine", ["default", "other"])
def test_the_prediction_covers_the_measured_errors_of_held_out_poses(guard: Guard, machine: str,
                                                                     tmp_path_factory: pytest.TempPathFactory) -> None:
    """At least 90 % of 40 held-out validation poses inside their predicted 95 % bound, on the default simulated
    machine and on one with other joint and actuator errors, twice the lost motion and a faster drift."""
    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    if machine == "other":
        path = tmp_path_factory.mktemp("machine") / "other.yaml"
        text = (config_dir() / "as_built_sim.yaml").read_text()
        text = text.replace("leg_4: [ 1.60, -1.25,  1.05]", "leg_4: [-0.90,  1.70, -0.35]")
        text = text.replace("leg_3: [ 1.85,  1.20, -0.75]", "leg_3: [-0.60, -1.40,  1.10]")
        text = text.replace("leg_5: -4.0 ", "leg_5:  3.1 ").replace("leg_5: -0.0057", "leg_5:  0.0041")
        text = text.replace("lost_motion: 0.003 ", "lost_motion: 0.006 ")
        text = text.replace("[3600, 21.0], [7200, 21.5]", "[3600, 21.6], [7200, 22.4]")
        path.write_text(text)
        cell = load_as_built(path, nominal_path=config_dir() / "moog_5000e.yaml")
    g = Guard(Kinematics(cell.nominal))
    d = optimal_design(g, 14 * 60.0, validation=2)
    steps = {s.name: s.poses for s in d.plan if s.name != "accuracy_check"}
    steps["accuracy_check"] = validation_poses(g, 40, seed=91)
    data = simulate_campaign(cell, np.random.default_rng(21 if machine == "default" else 22), steps=steps)
    out = run_calibration(data, cell.nominal, thermal=compensation_for(data, "auto", 11.7e-6))
    after = predict_after(out)
    assert after.validation_error.size == 40
    assert after.coverage >= 0.9, after.summary()["validation"]


def _campaign_outcome(cell: object, g: Guard, validation: int, noise: float = 1.0, seed: int = 21) -> object:
    """A designed campaign (14 min) and `validation` held-out poses simulated on `cell` with the tracker's noise
    `noise` x its stated model, the recorded covariances the stated model's (a tracker that claims better than it
    does: noise > 1), identified."""
    from hexapod_ros.core.metrology.tracker import TrackerErrorModel

    d = optimal_design(g, 14 * 60.0, validation=2)
    steps = {s.name: s.poses for s in d.plan if s.name != "accuracy_check"}
    steps["accuracy_check"] = validation_poses(g, validation, seed=91)
    data = simulate_campaign(cell, np.random.default_rng(seed), TrackerErrorModel(sigma_fraction=0.5 * noise),  # type: ignore[arg-type]
                             steps=steps)
    for pose in data.poses:
        pose.covariances = {n: c / noise**2 for n, c in pose.covariances.items()}
    thermal = compensation_for(data, "auto", 11.7e-6) if getattr(cell, "thermal", None) is not None else None
    return run_calibration(data, cell.nominal, thermal=thermal)  # type: ignore[attr-defined]


def test_the_prediction_is_neither_too_narrow_nor_too_wide_on_200_held_out_poses(guard: Guard) -> None:
    """Issue 36 §3, two-sided (a bound 1.5 times too wide, or the 99.9th percentile for the 95th, passed every test):
    on the default machine (every error source), of 200 held-out poses between 90 % and 99 % inside their 95 %
    bound, and the median of measured error / bound where a 3-D Gaussian puts it (about 0.55: the median over the
    95th percentile of a chi with 3 degrees of freedom, 1.54 / 2.80; a band for anisotropy and the model's own
    error)."""
    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    after = predict_after(_campaign_outcome(cell, Guard(Kinematics(cell.nominal)), 200))
    assert after.validation_error.size == 200
    ratio = after.validation_error / after.validation_bound95
    assert 0.90 <= after.coverage <= 0.99, after.coverage
    assert 0.40 <= float(np.median(ratio)) <= 0.70, float(np.median(ratio))


def test_the_birge_ratio_scales_the_prediction_only_when_the_residuals_say_the_tracker_claimed_too_little(
        guard: Guard) -> None:
    """Issue 36 §3: the Birge ratio on a machine the model describes exactly, measured by a tracker whose real noise is
    a known multiple of what it states (recorded covariances of the stated model). Twice the noise: the ratio twice
    the stated tracker's, and the parameters' covariance scaled by its square; half: the ratio half, and no scaling
    below 1 (a campaign never claims better than its instrument). A mutation never applying the scale, or applying
    it below 1 too, passed every test."""
    from conftest import ideal_cell

    cell = ideal_cell()
    g = Guard(Kinematics(cell.nominal))
    runs = {k: predict_after(_campaign_outcome(cell, g, 20, noise=k)) for k in (1.0, 2.0, 0.5)}
    b = {k: a.birge_ratio for k, a in runs.items()}
    assert 0.6 <= b[1.0] <= 1.25, b
    assert b[2.0] / b[1.0] == pytest.approx(2.0, rel=0.05) and b[0.5] / b[1.0] == pytest.approx(0.5, rel=0.05), b
    assert b[2.0] > 1.0 > b[0.5]
    trace = {k: float(np.trace(a.parameter_covariance)) for k, a in runs.items()}
    # the same poses and the same draws: the unscaled covariance is the same (to the fitted parameters' change)
    assert trace[2.0] / trace[1.0] == pytest.approx(max(1.0, b[2.0]) ** 2 / max(1.0, b[1.0]) ** 2, rel=0.02), trace
    assert trace[0.5] / trace[1.0] == pytest.approx(1.0 / max(1.0, b[1.0]) ** 2, rel=0.02), trace
    assert runs[2.0].prediction.scale == pytest.approx(b[2.0] ** 2) and runs[0.5].prediction.scale == 1.0


def test_the_monte_carlo_95_percentile_agrees_with_the_linear_one(guard: Guard) -> None:
    """Issue 36 §3 (a Monte Carlo at the 68th percentile passed every test): with 400 draws the Monte Carlo 95 % bound
    of each pose agrees with the linear propagation's, median over the poses within 6 % (the 95th percentile's
    sampling error at 400 draws is about 4 %), and neither the 68th nor the 99th would."""
    d = optimal_design(guard, 12 * 60.0, validation=2)
    model, mm = ClosureModel.nominal(guard.kin), MeasurementModel()
    at = validation_poses(guard, 12, seed=8)
    lin = predict_before(model, d.identification_poses, mm, at)
    mc, _ = predict_monte_carlo(model, d.identification_poses, mm, at, draws=400, seed=5)
    ratio = float(np.median(mc.bound95 / lin.bound95))
    assert abs(ratio - 1.0) < 0.06, ratio


def test_predict_only_reports_time_indices_and_the_prediction_before_measuring(capsys: pytest.CaptureFixture[str],
                                                                               tmp_path: Path) -> None:
    import json

    from hexapod_ros.cli.app import main

    assert main(["campaign", "--design", "optimal", "--time-budget-min", "12", "--predict-only", "--json",
                 "--draws", "20", "--report", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"] == "optimal" and out["predict_only"]
    assert out["identification_time_s"] <= 720.0 < out["tracker_time_s"]
    assert set(out["indices"]) >= {"O1", "O2", "O3", "O4", "O5"}
    lin, mc = out["prediction"]["linear"], out["prediction"]["monte_carlo"]
    assert 0.004 < lin["position_error_95_median_mm"] < 0.04  # 0.0127 mm: about 3 times either way
    # 20 draws: the percentile is rough (the agreement is the Monte Carlo test's), but of the same size (0.94 here)
    assert mc["draws"] == 20 and 0.8 < mc["position_error_95_median_mm"] / lin["position_error_95_median_mm"] < 1.2
    assert (tmp_path / "predicted_accuracy.png").stat().st_size > 10_000
    assert main(["campaign", "--predict-only", "--json", "--draws", "10"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["design"] == "paper" and paper["identification_poses"] == 23 and paper["tracker_time_s"] > 0
    # bad input: the field and the value, exit 2
    assert main(["campaign", "--design", "optimal", "--predict-only"]) == 2
    assert "--time-budget-min" in capsys.readouterr().err
    assert main(["campaign", "--design", "optimal", "--time-budget-min", "3", "--predict-only"]) == 2
    assert "time budget 3.0 min" in capsys.readouterr().err


def _machine_outside_the_model() -> Any:
    """The default simulated machine (thermal drift, lost motion, settling) with a lead-screw error too: every error
    source the closure model does not describe."""
    import dataclasses

    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    errs = dataclasses.replace(cell.actuator_errors, amplitude=np.full(6, 4e-6), period=np.full(6, 5e-3),
                               phase=np.linspace(0, 2, 6))
    return dataclasses.replace(cell, actuator_errors=errs)


def test_by_default_half_the_paper_s_time_is_within_15_percent_of_its_accuracy_over_the_whole_workspace() -> None:
    """Issue 36 §2b: judged over the whole workspace the guard passes (120 held-out poses drawn over it), on a machine
    with error sources outside the model, the default design (the criterion over the workspace) at half the paper's
    identification time is within 1.15 x the paper's full campaign (the accuracy check's region gave 1.3 x); over
    the accuracy check's own region it stays within 1.15 x too. Paired campaigns: the same 3 seeds."""
    from hexapod_ros.core.calibration.campaign import workspace_poses

    cell = _machine_outside_the_model()
    g = Guard(Kinematics(cell.nominal))
    paper = paper_design(g)
    half = optimal_design(g, 0.5 * paper.time["identification_time_s"], validation=8)  # the default region
    assert half.time["identification_time_s"] <= 0.5 * paper.time["identification_time_s"]
    sets = {"workspace": workspace_poses(g, 120, seed=5150), "accuracy-check": validation_poses(g, 30, seed=77)}
    plans = {"paper": {s.name: s.poses for s in paper.plan if s.identification},
             "half": {half.plan[0].name: half.plan[0].poses}}
    rms: dict[tuple[str, str], list[float]] = {}
    for name, steps in plans.items():
        for where, val in sets.items():
            for seed in (200, 201, 202):
                data = simulate_campaign(cell, np.random.default_rng(seed), steps={**steps, "accuracy_check": val})
                out = run_calibration(data, cell.nominal, thermal=compensation_for(data, "auto", 11.7e-6))
                rms.setdefault((name, where), []).append(out.models[out.best].accuracy.position_rms)
    for where in sets:
        ratio = float(np.mean(rms[("half", where)]) / np.mean(rms[("paper", where)]))
        print(f"{where}: half the time / the paper's campaign = {ratio:.3f}")
        assert ratio <= 1.15, (where, ratio, rms)


def test_each_region_s_design_is_the_better_one_over_its_own_region(guard: Guard) -> None:
    """The criterion follows the region: the workspace design predicts the lower error over the workspace, the accuracy
    check's design over the accuracy check's region (the I-criterion of each over both, from both sides); a file of
    poses is a region too, refused when the guard refuses one of its poses."""
    from hexapod_ros.core.calibration.design import region_poses

    mm = MeasurementModel()
    model = ClosureModel.nominal(guard.kin)
    designs = {r: optimal_design(guard, 10 * 60.0, validation=2, region=r) for r in ("workspace", "accuracy-check")}
    score = {}
    for where in ("workspace", "accuracy-check"):
        use = region_poses(guard, where, seed=99)
        w = prediction_weights(model, use.positions, use.rotations)
        for r, d in designs.items():
            p = d.plan[0].poses
            score[(r, where)] = i_criterion(identification_rows(model, p.positions, p.rotations),
                                            residual_variances(model, p.positions, p.rotations, mm), w)
    assert score[("workspace", "workspace")] < score[("accuracy-check", "workspace")], score
    assert score[("accuracy-check", "accuracy-check")] < score[("workspace", "accuracy-check")], score


def test_a_region_file_of_poses_is_read_and_refused_naming_the_line_and_field(guard: Guard, tmp_path: Path) -> None:
    from hexapod_ros.core.calibration.campaign import read_pose_file
    from hexapod_ros.core.calibration.design import region_poses

    home = guard.kin.home_position * 1e3
    good = tmp_path / "poses.csv"
    good.write_text("# my cell's working poses (mm, T&T deg)\ntheta_deg,phi_deg,sigma_deg,x_mm,y_mm,z_mm\n"
                    + "".join(f"{th},{30 * k},0,{home[0] + 10 * k},{home[1]},{home[2] - 5 * k}\n"
                              for k, th in enumerate((0.0, 2.0, 5.0, 4.0, 3.0, 1.0, 6.0, 4.0, 2.0, 3.0))))
    poses = read_pose_file(good)
    assert len(poses.labels) == 10 and np.allclose(poses.positions[3] * 1e3, [home[0] + 30, home[1], home[2] - 15])
    from hexapod_ros.core.model.orientation import tt_to_matrix

    assert np.allclose(poses.rotations[2], tt_to_matrix(np.radians(60.0), np.radians(5.0), 0.0))
    assert region_poses(guard, str(good)) is not None
    d = optimal_design(guard, 10 * 60.0, validation=2, region=str(good))
    assert len(d.plan[0].poses.labels) >= MIN_DESIGN_POSES
    cases = {"x_mm,y_mm,z_mm,phi_deg,theta_deg\n1,2,3,4,5\n": "header lacks sigma_deg",
             "x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg\n1,2,3,4,5\n": "line 2: 5 fields",
             "x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg\n1,2,x,4,5,6\n": "line 2: not a number",
             "x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg\n1,2,nan,4,5,6\n": "line 2: z_mm not finite",
             "x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg\n": "a header and no pose", "": "empty"}
    for k, (text, needle) in enumerate(cases.items()):
        bad = tmp_path / f"bad{k}.csv"
        bad.write_text(text)
        with pytest.raises(ConfigurationError, match=needle):
            region_poses(guard, str(bad))
    far = tmp_path / "far.csv"
    far.write_text(f"x_mm,y_mm,z_mm,phi_deg,theta_deg,sigma_deg\n{home[0]},{home[1]},{home[2] + 900},0,0,0\n")
    with pytest.raises(ConfigurationError, match="outside the guard's limits"):
        region_poses(guard, str(far))
    with pytest.raises(ConfigurationError, match="workspace, accuracy-check or a file"):
        region_poses(guard, "workspce")

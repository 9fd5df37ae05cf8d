"""The ISO 9283 pose test (issue 16) on the simulated cell without ROS: the test poses, and the pose
characteristics of what the simulated tracker measures there, before and after calibration.

Oracles: the guard and the workspace's own certificate for the poses; for the characteristics, the
machine's known errors (nominal model: millimetres of AP; calibrated: the calibration's validation
level), the tracker's noise (RP the same before and after: calibration removes the systematic part
only), and for the lost motion a prediction written here from its definition (a play operator on the
nut lengths, the true forward kinematics), not from the code under test.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from conftest import ideal_cell
from hexapod_ros.core.calibration.campaign import CampaignPoses
from hexapod_ros.core.calibration.data import CampaignData
from hexapod_ros.core.calibration.pipeline import run_calibration
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import CalibratedModel
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.performance.pose_test import (
    CYCLE,
    DIRECTIONS,
    POSES,
    VAP_POSES,
    cycle_order,
    directional_poses,
    lead_in,
    pose_test_characteristics,
    pose_test_poses,
)
from hexapod_ros.core.sim.campaign import simulate_campaign

CYCLES = 10


@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    """The default machine with its error sources off (no lost motion, settling or drift): RP at the
    measurement's floor; each source is switched on where a test needs it."""
    return ideal_cell()


@pytest.fixture(scope="module")
def model(cell: AsBuiltCell) -> CalibratedModel:
    return run_calibration(simulate_campaign(cell, np.random.default_rng(16)), cell.nominal).model("direct")


def _test_run(cell: AsBuiltCell, controller: CalibratedModel | None, seed: int = 5) -> CampaignData:
    _, poses = pose_test_poses(Guard(Kinematics(cell.nominal)), CYCLES)
    return simulate_campaign(cell, np.random.default_rng(seed), extra_steps={"pose_test": poses}, controller=controller)


def test_the_test_poses_are_the_standards_in_a_cube_the_guard_passes(cell: AsBuiltCell) -> None:
    guard = Guard(Kinematics(cell.nominal))
    cube, poses = pose_test_poses(guard, 3)
    assert len(poses.labels) == 15 and poses.labels[:5] == [f"{n} cycle 1" for n in CYCLE]
    assert cycle_order(2) == list(CYCLE) * 2 == ["P1", "P5", "P4", "P3", "P2"] * 2  # §7.2.1, every cycle
    assert cycle_order(2, alternate=True) == ["P1", "P5", "P4", "P3", "P2", "P1", "P2", "P3", "P4", "P5"]
    assert np.allclose(cube.positions[0], cube.centre)
    # P2..P5: on the cube's diagonal plane, 0.1 of the cube's diagonal in from its corners
    d = np.linalg.norm(cube.positions[1:] - cube.centre, axis=1)
    assert np.allclose(d, 0.4 * np.sqrt(3) * cube.side)
    assert cube.side > 0.2  # the 5000E's level workspace holds a cube of about 0.3 m
    assert np.all(guard.check(poses.positions, poses.rotations).ok)


def test_calibration_removes_the_systematic_part_of_ap_and_not_rp(cell: AsBuiltCell, model: CalibratedModel) -> None:
    before = pose_test_characteristics(_test_run(cell, None), model)
    after = pose_test_characteristics(_test_run(cell, model), model)
    assert before.cycles_complete == after.cycles_complete == CYCLES
    for name in POSES:
        b, a = before.characteristics[name], after.characteristics[name]
        assert b is not None and a is not None and b.n == a.n == CYCLES
        assert b.ap_p > 1e-3  # the nominal model on the as-built machine: millimetres
        assert a.ap_p < 0.03e-3  # the calibration's validation level (0.012 mm RMS on this campaign)
        # repeatability is the machine's and the tracker's: the same before and after (same noise draws)
        assert abs(a.rp_l - b.rp_l) < 0.005e-3, (a.rp_l * 1e3, b.rp_l * 1e3)
        # a machine without play or drift repeats exactly: RP is the measurement's, 50 tracker shots per
        # reflector (campaign.STEP_REPEATS), below the aerospace target of 0.01 mm
        assert 0 < a.rp_l < 0.01e-3, a.rp_l * 1e3
        assert a.ap_abc is not None and np.degrees(np.abs(a.ap_abc)).max() < 0.002


def _run_with_directions(cell: AsBuiltCell, controller: CalibratedModel | None, seed: int = 5
                         ) -> tuple[CampaignData, CampaignPoses]:
    """The standard cycles, then the vAP approaches (each approach pose visited before its pose)."""
    guard = Guard(Kinematics(cell.nominal))
    cube, poses = pose_test_poses(guard, CYCLES)
    plan = directional_poses(guard, cube, 4)
    seq, start = plan.with_approaches(), lead_in(cube)
    both = CampaignPoses(np.vstack([start.positions, poses.positions, seq.positions]),
                         np.vstack([start.rotations, poses.rotations, seq.rotations]),
                         start.labels + poses.labels + seq.labels)
    return simulate_campaign(cell, np.random.default_rng(seed), extra_steps={"pose_test": both},
                             controller=controller), both


def _predicted_rods(cell: AsBuiltCell, model: CalibratedModel, seq: CampaignPoses, play: float) -> np.ndarray:
    """The attained positions (N, 3) of a pose sequence from the lost motion's definition: each rod stays
    within +-play/2 of its nut and moves only when pushed (a plain loop), then the true forward kinematics."""
    cmd = model.actuators.command(Kinematics(model.geometry).leg_lengths(seq.positions, seq.rotations))
    nut = cell.actuator_errors.real_from_commanded(cmd)
    rod = nut[0].copy()
    rods = []
    for k in range(len(nut)):
        for i in range(6):
            if rod[i] < nut[k, i] - play / 2:
                rod[i] = nut[k, i] - play / 2
            elif rod[i] > nut[k, i] + play / 2:
                rod[i] = nut[k, i] + play / 2
        rods.append(rod.copy())
    return Kinematics(cell.true).forward(np.array(rods), seq.positions, seq.rotations, check_stroke=False).position


def test_lost_motion_stays_out_of_rp_and_shows_in_vap_as_predicted(cell: AsBuiltCell, model: CalibratedModel) -> None:
    """Issue 29 §1: the standard's cycle approaches each pose from one direction, so the drives' lost motion
    stays out of RP; approached from +x, +y, +z it separates the directions' barycentres: vAP (§7.3), as the
    play operator predicts it."""
    play = 0.05e-3
    lossy = dataclasses.replace(cell, lost_motion=np.full(6, play))
    data, seq = _run_with_directions(lossy, model)
    res = pose_test_characteristics(data, model)
    plain = pose_test_characteristics(_run_with_directions(cell, model)[0], model)
    attained = _predicted_rods(cell, model, seq, play)
    assert not any("not a test pose" in w for w in res.warnings)
    for name in POSES:
        c, c0 = res.characteristics[name], plain.characteristics[name]
        assert c is not None and c0 is not None and c.n == c0.n == CYCLES  # the vAP poses are not in AP, RP
        # every approach from the same pose (the lead-in from P2 too): the play the same each time
        assert abs(c.rp_l - c0.rp_l) < 0.004e-3, (name, c.rp_l * 1e3, c0.rp_l * 1e3)
    grew = 0
    for name in VAP_POSES:
        bary = np.array([attained[[k for k, lab in enumerate(seq.labels) if lab.startswith(f"{name} from {d} ")
                                   and not lab.endswith("approach")]].mean(axis=0) for d in DIRECTIONS])
        predicted = max(float(np.linalg.norm(bary[h] - bary[k])) for h in range(3) for k in range(h + 1, 3))
        vap, vap0 = res.vap[name], plain.vap[name]
        assert vap is not None and vap0 is not None
        assert res.direction_counts[name] == {"x": 4, "y": 4, "z": 4}
        # the tracker's noise on 4 shots: 0.31 um the worst of the three here, about 3 times that
        assert abs(vap - predicted) < 1.0e-6, (name, vap * 1e3, predicted * 1e3)
        assert vap0 < 0.006e-3  # no play: the measurement's floor
        grew += predicted > 0.02e-3
    assert grew >= 2  # the play shows at most of the poses
    summary = res.summary()
    assert summary["vap_max_mm"] == pytest.approx(max(v for v in res.vap.values() if v is not None) * 1e3)
    assert "P3" not in res.vap and "vap_mm" in summary["poses"]["P1"]


def test_a_run_cut_short_gives_the_cycles_that_are_complete(cell: AsBuiltCell, model: CalibratedModel) -> None:
    data = _test_run(cell, model)
    cut = [p for p in data.poses if p.step != "pose_test"] + data.of_step("pose_test")[: 5 * CYCLES - 3]
    res = pose_test_characteristics(dataclasses.replace(data, poses=cut), model)
    assert res.cycles_complete == CYCLES - 1
    assert sum(len(v) for v in res.attained.values()) == 5 * CYCLES - 3
    assert all(c is not None for c in res.characteristics.values())


def test_a_tilted_test_cube_holds_its_orientation_and_the_calibration_holds_there(cell: AsBuiltCell,
                                                                                  model: CalibratedModel) -> None:
    """The standard's cube at a tilted orientation (issue 16: "as an option, tilted"): the largest cube
    the guard passes at 10 deg of tilt is smaller than the level one, every pose carries the tilted
    orientation (T&T, zero torsion: the platform normal tilted by 10 deg toward azimuth 30 deg), and the
    calibrated model reaches it as it reaches the level one (AP at the validation level, orientation
    AP below 0.002 deg)."""
    from hexapod_ros.core.errors import RequestError
    from hexapod_ros.core.performance.pose_test import tilted_work_orientation

    guard = Guard(Kinematics(cell.nominal))
    level, _ = pose_test_poses(guard, 1)
    rot = tilted_work_orientation(guard, np.radians(10.0), np.radians(30.0))
    normal = rot @ guard.kin.home_rotation.T @ np.array([0.0, 0.0, 1.0])  # relative to the work orientation
    assert np.degrees(np.arccos(normal[2])) == pytest.approx(10.0, abs=1e-9)
    assert np.degrees(np.arctan2(normal[1], normal[0])) == pytest.approx(30.0, abs=1e-9)
    cube, poses = pose_test_poses(guard, CYCLES, rotation=rot)
    assert 0.05 < cube.side < level.side and np.allclose(cube.rotation, rot)
    assert np.allclose(poses.rotations, rot) and np.all(guard.check(poses.positions, poses.rotations).ok)
    run = simulate_campaign(cell, np.random.default_rng(5), extra_steps={"pose_test": poses}, controller=model)
    res = pose_test_characteristics(run, model)
    for name in POSES:
        c = res.characteristics[name]
        assert c is not None and c.ap_p < 0.03e-3, (name, c.ap_p if c else None)
        assert c.ap_abc is not None and np.degrees(np.abs(c.ap_abc)).max() < 0.002
    for tilt in (-0.1, np.radians(60.0), float("nan")):
        with pytest.raises(RequestError, match="tilt must be in"):
            tilted_work_orientation(guard, tilt)


def test_distance_accuracy_and_repeatability_pair_p2_and_p4_cycle_by_cycle(cell: AsBuiltCell,
                                                                           model: CalibratedModel) -> None:
    """AD and RD (§7.3) of the pose test, against a plain loop over the labels: per cycle the attained
    P2 - P4 distance, AD its mean minus the commanded distance, RD three times its standard deviation;
    after calibration both at the measurement's level, before it AD is the machine's scale error."""
    from hexapod_ros.core.performance.pose_test import attained_poses

    ads = []
    for controller, ad_max in ((model, 0.01e-3), (None, 5e-3)):
        run = _test_run(cell, controller)
        res = pose_test_characteristics(run, model)
        labels, cmd, _, pos, _ = attained_poses(run, model)
        p2 = {lab.split()[-1]: k for k, lab in enumerate(labels) if lab.startswith("P2 ")}
        p4 = {lab.split()[-1]: k for k, lab in enumerate(labels) if lab.startswith("P4 ")}
        d = [float(np.linalg.norm(pos[p2[c]] - pos[p4[c]])) for c in sorted(p2) if c in p4]
        dc = float(np.linalg.norm(cmd[p2["1"]] - cmd[p4["1"]]))
        assert res.distance is not None and res.distance_pairs == len(d) == CYCLES
        assert res.distance.ad_p == pytest.approx(np.mean(d) - dc, abs=1e-12)
        assert res.distance.rd_p == pytest.approx(3 * np.std(d, ddof=1), abs=1e-12)
        assert abs(res.distance.ad_p) < ad_max and res.distance.rd_p < 0.02e-3
        assert res.summary()["distance"]["cycles"] == CYCLES
        ads.append(abs(res.distance.ad_p))
    assert ads[1] > 0.1e-3 > 10 * ads[0]  # the nominal model: 0.29 mm short over the diagonal; calibrated: 2 um


def test_the_barycentres_are_means_under_noise(cell: AsBuiltCell, model: CalibratedModel) -> None:
    """Issue 36 §3 (a barycentre replaced by the last shot passed every test): a metamorphic oracle. Every measured
    point of each directional approach and of each cycle pose is moved by a rigid translation (millimetres, so far
    above the tracker's noise that a shot stands out), chosen to sum to zero over the shots of that pose and
    direction, and over the cycles of that pose: each barycentre is unchanged, so vAP and AP are unchanged to
    within the fit's rounding, while RP, the spread about the barycentre, grows."""
    from hexapod_ros.core.performance.pose_test import DIRECTION_LABEL, LABEL

    data, _ = _run_with_directions(cell, model)
    base = pose_test_characteristics(data, model)
    rng = np.random.default_rng(36)
    groups: dict[tuple[str, str], list[Any]] = {}
    for pose in data.poses:
        if pose.step != "pose_test":
            continue
        m = DIRECTION_LABEL.match(pose.label)
        c = LABEL.match(pose.label)
        key = (m.group(1), m.group(2)) if m else (c.group(1), "cycles") if c else None
        if key is not None:
            groups.setdefault(key, []).append(pose)
    assert {k[1] for k in groups} == {"x", "y", "z", "cycles"} and len(groups) >= 5 + 3
    for poses in groups.values():
        shifts = rng.normal(0.0, 1e-3, (len(poses), 3))
        shifts -= shifts.mean(axis=0)  # zero over the group: the same barycentre
        for pose, t in zip(poses, shifts, strict=True):
            pose.points = {n: p + t for n, p in pose.points.items()}
    moved = pose_test_characteristics(data, model)
    for name in VAP_POSES:
        assert abs(moved.vap[name] - base.vap[name]) < 1e-9, (name, moved.vap[name], base.vap[name])  # type: ignore[operator]
    for name in POSES:
        a, b = moved.characteristics[name], base.characteristics[name]
        assert a is not None and b is not None
        assert abs(a.ap_p - b.ap_p) < 1e-9 and np.abs(a.barycentre - b.barycentre).max() < 1e-9
        assert a.rp_l > 100 * b.rp_l  # the shots themselves moved by millimetres

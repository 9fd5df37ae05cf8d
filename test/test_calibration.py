"""Offline calibration core: sphere fits, the paper's frames, the direct and indirect methods on a
simulated campaign against the simulator's truth, the calibrated model file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import CONFIG, ideal_cell
from hexapod_ros.core.calibration.direct import IDENTIFICATION_STEPS, direct_calibration
from hexapod_ros.core.calibration.indirect import indirect_calibration, nominal_in_reflector_frame
from hexapod_ros.core.calibration.pipeline import CalibrationOutcome, run_calibration
from hexapod_ros.core.errors import CalibrationError, SphereFitError
from hexapod_ros.core.metrology.frame_fit import paper_frame
from hexapod_ros.core.metrology.sphere_fit import algebraic_sphere, fit_sphere
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT
from hexapod_ros.core.model.as_built import AsBuiltCell
from hexapod_ros.core.model.calibrated_model import load_calibrated, save_calibrated
from hexapod_ros.core.model.orientation import rotation_vector_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.sim.campaign import simulate_campaign


def _cap(rng: np.random.Generator, n: int, half_angle: float, radius: float, centre: np.ndarray,
         axis: np.ndarray) -> np.ndarray:
    """n points on a spherical cap of the given half-angle (rad) about `axis`."""
    cosmax = np.cos(half_angle)
    z = rng.uniform(cosmax, 1.0, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    s = np.sqrt(1 - z**2)
    local = np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)
    a = axis / np.linalg.norm(axis)
    tmp = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(a, tmp)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return np.asarray(centre + radius * (local @ np.array([e1, e2, a])))


# ------------------------------------------------------------------------------------- sphere fits
@given(cx=st.floats(-2, 2), cy=st.floats(-2, 2), cz=st.floats(-2, 2), r=st.floats(0.05, 1.5),
       seed=st.integers(0, 2**16))
def test_exact_points_on_a_sphere_give_its_centre_and_radius(cx: float, cy: float, cz: float, r: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = np.array([cx, cy, cz])
    pts = _cap(rng, 12, np.radians(40), r, c, rng.normal(size=3))
    fit = fit_sphere(pts)
    assert np.allclose(fit.centre, c, atol=1e-8) and fit.radius == pytest.approx(r, abs=1e-8)
    ca, ra = algebraic_sphere(pts)
    assert np.allclose(ca, c, atol=1e-6) and ra == pytest.approx(r, abs=1e-6)


def test_four_points_fix_the_sphere_of_the_papers_determinant() -> None:
    rng = np.random.default_rng(3)
    c = np.array([0.3, -0.2, 0.1])
    pts = _cap(rng, 4, np.radians(60), 0.4, c, np.array([0, 0, 1.0]))
    fit = fit_sphere(pts)
    # eq. 2: the 5x5 determinant vanishes for the centre's sphere through the four points
    rows = [[p @ p, *p, 1.0] for p in pts]
    for q in (c + np.array([0.4, 0, 0]), c + np.array([0, 0, -0.4])):
        assert abs(np.linalg.det(np.array([[q @ q, *q, 1.0], *rows]))) < 1e-9
    assert np.allclose(fit.centre, c, atol=1e-9) and fit.rms < 1e-12


@given(w=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
       t=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)))
def test_a_sphere_fit_is_invariant_under_rigid_motions(w: tuple[float, float, float], t: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(7)
    pts = _cap(rng, 15, np.radians(25), 0.3, np.zeros(3), np.array([0, 0, 1.0])) + rng.normal(0, 10e-6, (15, 3))
    rot = rotation_vector_to_matrix(np.array(w))
    move = Rigid(rot, np.array(t))
    a, b = fit_sphere(pts), fit_sphere(move.apply(pts))
    assert np.allclose(move.apply(a.centre), b.centre, atol=1e-9)
    assert b.radius == pytest.approx(a.radius, abs=1e-10)
    assert np.allclose(rot @ a.covariance @ rot.T, b.covariance, atol=1e-15)


def test_the_reported_uncertainty_matches_the_scatter_and_grows_on_a_small_cap() -> None:
    """Monte Carlo: the covariance predicts the centre's scatter; a 10 deg cap is weak along its axis."""
    rng = np.random.default_rng(11)
    sigma = 10e-6
    cov = np.tile(np.eye(3) * sigma**2, (20, 1, 1))
    for half, lo, hi in ((np.radians(10), 0.2e-3, 0.6e-3), (np.radians(30), 0.02e-3, 0.08e-3)):
        errs, sig = [], []
        for _ in range(200):
            pts = _cap(rng, 20, half, 0.3, np.zeros(3), np.array([0, 0, 1.0])) + rng.normal(0, sigma, (20, 3))
            f = fit_sphere(pts, cov)
            errs.append(f.centre[2])
            sig.append(f.sigma_axial)
        scatter = float(np.std(errs))
        assert lo < scatter < hi  # the DESIGN's figures: ~0.3 mm at 10 deg, ~0.04 mm at 30 deg
        assert np.median(sig) == pytest.approx(scatter, rel=0.25)
    small = fit_sphere(_cap(rng, 20, np.radians(5), 0.3, np.zeros(3), np.array([0, 0, 1.0]))
                       + rng.normal(0, sigma, (20, 3)), cov)
    assert "small cap" in small.warning


@pytest.mark.parametrize("pts, why", [
    (np.zeros((3, 3)) + np.eye(3), "at least 4 points"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.2, 0]], dtype=float), "coplanar"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 1, 0.3]], dtype=float), "not finite"),
    (np.zeros((4, 2)), "shape"),
])
def test_degenerate_input_is_refused_with_a_reason(pts: np.ndarray, why: str) -> None:
    with pytest.raises(SphereFitError, match=why):
        fit_sphere(pts, what="A_1")


# ------------------------------------------------------------------------------------- frames
@given(w=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-3.1, 3.1)),
       t=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)))
def test_the_paper_frame_undoes_any_placement_of_the_nominal_joints(w: tuple[float, float, float],
                                                                    t: tuple[float, float, float]) -> None:
    from hexapod_ros.core.model.geometry import load_geometry

    nom = load_geometry(CONFIG / "moog_5000e.yaml")
    move = Rigid(rotation_vector_to_matrix(np.array(w)), np.array(t))
    for joints in (nom.base_joints, nom.platform_joints):
        f = paper_frame(move.apply(joints), joints, up=move.rotation[:, 2])
        assert np.allclose(f.apply(move.apply(joints)), joints, atol=1e-9)


def test_the_paper_frame_puts_the_barycentre_and_plane_where_the_nominal_ones_are() -> None:
    from hexapod_ros.core.metrology.frame_fit import best_fit_plane
    from hexapod_ros.core.model.geometry import load_geometry

    nom = load_geometry(CONFIG / "moog_5000e.yaml")
    rng = np.random.default_rng(5)
    meas = nom.base_joints + rng.normal(0, 1.5e-3, (6, 3))
    f = paper_frame(meas, nom.base_joints)
    g, n = best_fit_plane(f.apply(meas))
    assert np.allclose(g, nom.base_joints.mean(axis=0), atol=1e-12) and np.allclose(n, [0, 0, 1], atol=1e-12)
    mid = f.apply(0.5 * (meas[0] + meas[1]))
    ang = np.arctan2(mid[1], mid[0]) - np.arctan2(*(0.5 * (nom.base_joints[0] + nom.base_joints[1]))[1::-1])
    assert abs(ang) < 1e-12


# ------------------------------------------------------------------------------------- the methods
@pytest.fixture(scope="module")
def cell() -> AsBuiltCell:
    """The default machine as the fitted model describes it (no lost motion, settling or drift)."""
    return ideal_cell()


@pytest.fixture(scope="module")
def outcome(cell: AsBuiltCell) -> CalibrationOutcome:
    """A full simulated campaign (default tracker noise: AT500 MPE, sigma = MPE/2, 3 repeats;
    9 + 11 + 3 identification poses, 8 validation poses)."""
    data = simulate_campaign(cell, np.random.default_rng(2010))
    return run_calibration(data, cell.nominal, truth=cell)


def test_before_calibration_the_nominal_model_is_millimetres_off(outcome: CalibrationOutcome) -> None:
    assert outcome.before is not None and len(outcome.before.labels) == 8
    assert 1e-3 < outcome.before.position_rms < 20e-3


def test_the_direct_method_reaches_aerospace_accuracy_on_validation_poses(outcome: CalibrationOutcome) -> None:
    acc = outcome.models["direct"].accuracy
    assert acc is not None and acc.position_rms <= 0.03e-3


def test_the_best_method_reaches_twenty_micrometres(outcome: CalibrationOutcome) -> None:
    assert outcome.best in outcome.models
    acc = outcome.models[outcome.best].accuracy
    assert acc is not None and acc.position_rms <= 0.02e-3
    # without gains the length model cannot follow the actuators: the 42-parameter set falls short
    a42 = outcome.models["indirect_42"].accuracy
    assert a42 is not None and a42.position_rms > 5 * acc.position_rms


@pytest.mark.parametrize("method", ["direct", "indirect_48"])
def test_recovered_joint_centres_match_the_truth_across_the_legs_and_within_their_uncertainty(
        outcome: CalibrationOutcome, method: str) -> None:
    assert outcome.truth is not None
    t = outcome.truth[method]
    assert t["across_leg_max_mm"] <= 0.1
    assert t["all_within_3_sigma"], [j for j in t["joints"] if j["max_sigma_ratio"] > 3]
    # along the legs the sphere fits are weak, and they say so: the error stays within what they report
    for j in t["joints"]:
        assert abs(j["along_leg_mm"]) <= 3.5 * j["sigma_along_mm"] + 1e-3


def test_the_actuator_errors_are_recovered(outcome: CalibrationOutcome, cell: AsBuiltCell) -> None:
    for m in ("direct", "indirect_48"):
        act = outcome.models[m].model.actuators
        # offsets absorb the along-leg joint error: compare the real length at mid stroke
        mid = cell.nominal.stroke_mid
        # 0.18 mm seen (both methods, this campaign): about 3 times that
        assert np.allclose(act.real(mid), cell.actuator_errors.real_from_commanded(mid), atol=0.55e-3)
        assert np.allclose(act.gain, cell.actuator_errors.gain, atol=1e-4)


def test_observability_ranks_the_pose_sets(cell: AsBuiltCell, outcome: CalibrationOutcome) -> None:
    """Full rank with every identification pose; dropping the translated (base-joint) poses leaves
    only rotations and level poses: the condition number rises, the indices fall."""
    ind = outcome.models["indirect_48"].indirect
    assert ind is not None and ind.observability.rank == 48 and ind.observability.condition_number < 1000
    d = outcome.direct
    assert d is not None
    ident = [p for p in outcome.data.of_step(*IDENTIFICATION_STEPS) if p.step != "base_joints"]
    b0 = nominal_in_reflector_frame(cell.nominal.platform_joints, DEFAULT_LAYOUT.reflectors, d.frame)
    fewer = indirect_calibration(ident, d.frame, cell.nominal.base_joints, b0, gains=True)
    assert fewer.observability.condition_number > 1.5 * ind.observability.condition_number
    assert fewer.observability.o3 < ind.observability.o3 and fewer.observability.o1 < ind.observability.o1


def test_a_campaign_without_the_actuator_step_says_what_is_missing(cell: AsBuiltCell) -> None:
    data = simulate_campaign(cell, np.random.default_rng(1))
    data.poses = [p for p in data.poses if p.step == "base_joints"]
    with pytest.raises(CalibrationError, match=r"platform|reflector|4 points"):
        direct_calibration(data, cell.nominal)
    out = run_calibration(data, cell.nominal)
    assert "direct" in out.errors and not out.models


def test_the_calibrated_model_file_round_trips(outcome: CalibrationOutcome, tmp_path: Path) -> None:
    m = outcome.model()
    path = tmp_path / "cal.yaml"
    save_calibrated(m, path, header="test")
    back = load_calibrated(path)
    assert np.allclose(back.geometry.base_joints, m.geometry.base_joints, atol=1e-9)
    assert np.allclose(back.geometry.platform_joints, m.geometry.platform_joints, atol=1e-9)
    assert np.allclose(back.actuators.offset, m.actuators.offset, atol=1e-9)
    assert np.allclose(back.actuators.gain, m.actuators.gain, atol=1e-12)
    assert np.allclose(back.base_frame.rotation, m.base_frame.rotation) and np.allclose(back.reflectors, m.reflectors)
    # any geometry loader reads it as a geometry; the nominal file loads with identity corrections
    nominal = load_calibrated(CONFIG / "moog_5000e.yaml")
    assert nominal.actuators.is_identity


def test_the_papers_three_level_actuator_fit_is_offered_and_reaches_the_target(cell: AsBuiltCell) -> None:
    data = simulate_campaign(cell, np.random.default_rng(2010))
    out = run_calibration(data, cell.nominal, actuator_fit="levels")
    d = out.direct
    assert d is not None and d.actuators.poses == 3 and len(d.actuators.table) == 3
    acc = out.models["direct"].accuracy
    assert acc is not None and acc.position_rms <= 0.03e-3
    with pytest.raises(CalibrationError, match="actuator_fit"):
        direct_calibration(data, cell.nominal, actuator_fit="two")

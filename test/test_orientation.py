"""T&T angles (eq. 1): properties against scipy's ZYZ Euler angles as an independent reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.orientation import (
    canonical_tt,
    matrix_to_quaternion,
    matrix_to_tt,
    quaternion_to_matrix,
    quaternion_to_tt,
    rotation_angle_between,
    rotation_vector_to_matrix,
    tt_to_matrix,
    tt_to_quaternion,
    wrap_angle,
)

angle = st.floats(-np.pi, np.pi, allow_nan=False)
tilt = st.floats(0.0, np.pi - 1e-3, allow_nan=False)


@given(angle, tilt, angle)
def test_matrix_is_eq1_and_orthonormal(phi: float, theta: float, sigma: float) -> None:
    r = tt_to_matrix(phi, theta, sigma)
    ref = Rotation.from_euler("ZYZ", [phi, theta, sigma - phi]).as_matrix()  # intrinsic Rz Ry Rz
    np.testing.assert_allclose(r, ref, atol=1e-14)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(r) - 1.0) < 1e-14


@given(angle, tilt, angle)
def test_equivalent_triplet(phi: float, theta: float, sigma: float) -> None:
    """{phi +- 180 deg, -theta, sigma} is the same orientation."""
    r = tt_to_matrix(phi, theta, sigma)
    np.testing.assert_allclose(tt_to_matrix(phi + np.pi, -theta, sigma), r, atol=1e-14)
    np.testing.assert_allclose(tt_to_matrix(phi - np.pi, -theta, sigma), r, atol=1e-14)


@given(angle, st.floats(-np.pi + 1e-3, np.pi - 1e-3), angle)
def test_matrix_round_trip_canonical(phi: float, theta: float, sigma: float) -> None:
    r = tt_to_matrix(phi, theta, sigma)
    ph, th, sg = matrix_to_tt(r)
    assert -np.pi < ph <= np.pi and 0.0 <= th < np.pi and -np.pi < sg <= np.pi
    np.testing.assert_allclose(tt_to_matrix(ph, th, sg), r, atol=1e-12)
    cph, cth, csg = canonical_tt(phi, theta, sigma)
    np.testing.assert_allclose(tt_to_matrix(cph, cth, csg), r, atol=1e-13)
    assert abs(th - cth) < 1e-7
    assert abs(wrap_angle(sg - csg)) < 1e-7
    if np.sin(th) > 1e-6:
        assert abs(wrap_angle(ph - cph)) < 1e-6


@given(angle, angle)
def test_zero_tilt_has_no_nan_and_zero_azimuth(phi: float, sigma: float) -> None:
    r = tt_to_matrix(phi, 0.0, sigma)
    np.testing.assert_allclose(r, Rotation.from_euler("z", sigma).as_matrix(), atol=1e-14)
    ph, th, sg = matrix_to_tt(r)
    assert np.isfinite([ph, th, sg]).all()
    assert ph == 0.0 and th == 0.0
    assert abs(wrap_angle(sg - sigma)) < 1e-12
    q_ph, q_th, q_sg = quaternion_to_tt(tt_to_quaternion(phi, 0.0, sigma))
    assert q_ph == 0.0 and abs(q_th) < 1e-12 and abs(wrap_angle(q_sg - sigma)) < 1e-12


@given(angle, tilt)
def test_zero_torsion_tilts_about_horizontal_axis_at_azimuth_plus_90(phi: float, theta: float) -> None:
    axis = np.array([np.cos(phi + np.pi / 2), np.sin(phi + np.pi / 2), 0.0])
    ref = Rotation.from_rotvec(axis * theta).as_matrix()
    np.testing.assert_allclose(tt_to_matrix(phi, theta, 0.0), ref, atol=1e-14)


@given(angle, tilt, angle)
def test_quaternion_forms_agree(phi: float, theta: float, sigma: float) -> None:
    q = tt_to_quaternion(phi, theta, sigma)
    r = tt_to_matrix(phi, theta, sigma)
    np.testing.assert_allclose(quaternion_to_matrix(q), r, atol=1e-14)
    q2 = matrix_to_quaternion(r)
    assert min(np.abs(q - q2).max(), np.abs(q + q2).max()) < 1e-13
    ref = Rotation.from_matrix(r).as_quat()  # scipy is (x, y, z, w) too
    assert min(np.abs(ref - q2).max(), np.abs(ref + q2).max()) < 1e-13
    ph, th, sg = quaternion_to_tt(q)
    np.testing.assert_allclose(tt_to_matrix(ph, th, sg), r, atol=1e-12)


@settings(max_examples=50)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_rotation_vector(w: list[float]) -> None:
    np.testing.assert_allclose(rotation_vector_to_matrix(np.array(w)), Rotation.from_rotvec(w).as_matrix(), atol=1e-13)


def test_vectorised_shapes() -> None:
    rng = np.random.default_rng(1)
    phi, theta, sigma = rng.uniform(-3, 3, 100), rng.uniform(0, 3, 100), rng.uniform(-3, 3, 100)
    r = tt_to_matrix(phi, theta, sigma)
    assert r.shape == (100, 3, 3)
    assert matrix_to_quaternion(r).shape == (100, 4)
    out = matrix_to_tt(r)
    assert all(a.shape == (100,) for a in out)
    assert np.all(rotation_angle_between(r, r) < 1e-7)


def test_singular_tilt_and_bad_quaternion_refused() -> None:
    with pytest.raises(RequestError, match="180"):
        canonical_tt(0.0, np.pi, 0.0)
    with pytest.raises(RequestError, match="norm"):
        quaternion_to_matrix([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(RequestError, match="non-finite"):
        quaternion_to_matrix([np.nan, 0.0, 0.0, 1.0])


def test_tiny_negative_tilt_keeps_its_orientation() -> None:
    """Found by hypothesis: a tilt of -4.6e-13 rad must not lose its azimuth when canonicalised."""
    cph, cth, csg = canonical_tt(0.0, -4.578223246717044e-13, 0.0)
    np.testing.assert_allclose(tt_to_matrix(cph, cth, csg), tt_to_matrix(0.0, -4.578223246717044e-13, 0.0), atol=1e-14)

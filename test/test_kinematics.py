"""IK, Jacobian and FK: properties against independent plain-loop computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import FKStatus, Kinematics, LegStatus, pose_from_tt
from hexapod_ros.core.model.orientation import rotation_angle_between, tt_to_matrix


def reference_lengths(geom: HexapodGeometry, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Leg lengths by the definition, one leg at a time (independent of the batch kernels)."""
    return np.array([np.linalg.norm(p + r @ geom.platform_joints[i] - geom.base_joints[i]) for i in range(6)])


def random_poses(kin: Kinematics, n: int, seed: int, span: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """n positions within +-span (m) of home and rotations with tilt and torsion up to `tilt` (rad)."""
    rng = np.random.default_rng(seed)
    p = kin.home_position + rng.uniform(-span, span, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, tilt, n), rng.uniform(-tilt, tilt, n))
    return p, r


pose_strategy = st.tuples(
    st.floats(-0.25, 0.25), st.floats(-0.25, 0.25), st.floats(0.95, 1.45),  # x, y, z (m)
    st.floats(-np.pi, np.pi), st.floats(0.0, np.radians(25)), st.floats(-np.radians(25), np.radians(25)),
)


@settings(max_examples=300, deadline=None)
@given(pose_strategy)
def test_ik_fk_round_trip(pose: tuple[float, ...]) -> None:
    """IK -> FK -> pose within 1e-9 m and 1e-9 rad over reachable poses, from home."""
    kin = KIN
    x, y, z, phi, theta, sigma = pose
    p, r = pose_from_tt(x, y, z, phi, theta, sigma)
    ik = kin.inverse(p, r)
    assume(bool(ik.reachable[0]))
    np.testing.assert_allclose(ik.lengths[0], reference_lengths(kin.geometry, p[0], r[0]), atol=1e-14)
    fk = kin.forward(ik.lengths)
    assert fk.success[0], fk.message()
    assert np.max(np.abs(fk.position[0] - p[0])) < 1e-9
    assert rotation_angle_between(fk.rotation[0], r[0]) < 1e-9
    assert fk.residual[0] <= 1e-12
    np.testing.assert_allclose(fk.rotation[0] @ fk.rotation[0].T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(fk.rotation[0]) - 1.0) < 1e-12


@settings(max_examples=100, deadline=None)
@given(pose_strategy, st.floats(-np.pi, np.pi), st.floats(0, 2 * np.pi))
def test_frame_invariance_of_lengths(pose: tuple[float, ...], yaw: float, _unused: float) -> None:
    """Rotating base and platform joints by the same yaw about z, and the pose with them, keeps lengths."""
    x, y, z, phi, theta, sigma = pose
    p, r = pose_from_tt(x, y, z, phi, theta, sigma)
    q = Rotation.from_euler("z", yaw).as_matrix()
    g = KIN.geometry
    a2, b2 = g.base_joints @ q.T, g.platform_joints @ q.T
    lengths = KIN.leg_lengths(p, r)[0]
    p2, r2 = q @ p[0], q @ r[0] @ q.T
    ref = np.array([np.linalg.norm(p2 + r2 @ b2[i] - a2[i]) for i in range(6)])
    np.testing.assert_allclose(lengths, ref, atol=1e-12)


def test_fast_paths_agree_with_full_ik(kin: Kinematics) -> None:
    rng = np.random.default_rng(7)
    n = 10_000  # more than one chunk
    xyz = kin.home_position + rng.uniform(-0.2, 0.2, (n, 3))
    phi, theta, sigma = rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.4, n), rng.uniform(-0.4, 0.4, n)
    r = tt_to_matrix(phi, theta, sigma)
    full = kin.inverse(xyz, r)
    np.testing.assert_allclose(kin.leg_lengths(xyz, r), full.lengths, atol=1e-14)
    np.testing.assert_allclose(kin.leg_lengths_tt(xyz, phi, theta, sigma), full.lengths, atol=1e-14)
    for k in (0, 123, n - 1):
        np.testing.assert_allclose(full.lengths[k], reference_lengths(kin.geometry, xyz[k], r[k]), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(full.unit_vectors, axis=2), 1.0, atol=1e-14)


def test_stroke_status_and_margin(kin: Kinematics) -> None:
    p, r = pose_from_tt([0, 0, 0], [0, 0, 0], [1.1769, 0.80, 1.55], 0, 0, 0)
    ik = kin.inverse(p, r)
    assert ik.reachable.tolist() == [True, False, False]
    assert np.all(ik.leg_status[1] == LegStatus.BELOW_MIN_STROKE)
    assert np.all(ik.leg_status[2] == LegStatus.ABOVE_MAX_STROKE)
    assert np.all(ik.stroke_margin[1:] < 0) and np.all(ik.stroke_margin[0] > 0.25)
    assert "leg_1 stroke" in kin.violations(ik, 1)[0]


def test_jacobian_matches_finite_differences(kin: Kinematics) -> None:
    p, r = pose_from_tt(0.05, -0.08, 1.25, 0.7, 0.2, -0.1)
    jac = kin.jacobian(p, r)[0]
    h = 1e-6
    num = np.empty((6, 6))
    for j in range(3):
        dp = np.zeros(3)
        dp[j] = h
        num[:, j] = (kin.leg_lengths(p + dp, r) - kin.leg_lengths(p - dp, r))[0] / (2 * h)
    for j in range(3):
        w = np.zeros(3)
        w[j] = h
        rp = Rotation.from_rotvec(w).as_matrix() @ r[0]
        rm = Rotation.from_rotvec(-w).as_matrix() @ r[0]
        num[:, 3 + j] = (kin.leg_lengths(p, rp) - kin.leg_lengths(p, rm))[0] / (2 * h)
    np.testing.assert_allclose(jac, num, atol=1e-8)
    np.testing.assert_allclose(kin.jacobian_of(kin.inverse(p, r), p)[0], jac, atol=1e-15)


def test_singularity_measures(kin: Kinematics) -> None:
    sm = kin.singularity(kin.home_position, kin.home_rotation)
    assert sm.det_sign[0] == kin.home_det_sign != 0
    assert 0.5 < sm.min_singular_value[0] < 2.0 and 1.0 < sm.condition_number[0] < 10.0
    assert sm.length_scale == pytest.approx(0.8226, abs=1e-4)
    # the octahedral design stiffens as the platform rises: conditioning changes smoothly, sign holds
    p, r = pose_from_tt(0.0, 0.0, np.linspace(1.0, 1.45, 10), 0.0, 0.0, 0.0)
    assert np.all(kin.singularity(p, r).det_sign == kin.home_det_sign)


def test_batch_fk_equals_single(kin: Kinematics) -> None:
    n = 300
    p, r = random_poses(kin, n, seed=3, span=0.15, tilt=0.25)
    lengths = kin.leg_lengths(p, r)
    batch = kin.forward(lengths)
    for k in range(0, n, 37):
        single = kin.forward(lengths[k])
        assert single.status[0] == batch.status[k]
        if single.success[0]:
            np.testing.assert_allclose(single.position[0], batch.position[k], atol=1e-13)
            assert single.iterations[0] == batch.iterations[k]


def test_fk_from_previous_pose_takes_few_iterations(kin: Kinematics) -> None:
    """A 1 kHz servo stream at 0.2 m/s moves 0.2 mm between samples: <= 3 Newton steps."""
    t = np.linspace(0, 1, 1000)
    p = kin.home_position + np.column_stack([0.2 * np.sin(2 * np.pi * t), 0.1 * np.cos(2 * np.pi * t), 0.05 * t])
    r = tt_to_matrix(2 * np.pi * t, 0.15 * t, 0.1 * np.sin(2 * np.pi * t))
    lengths = kin.leg_lengths(p, r)
    fk = kin.forward(lengths[1:], p[:-1], r[:-1])
    assert fk.success.all()
    assert fk.iterations.max() <= 3
    assert np.max(np.abs(fk.position - p[1:])) < 1e-9


def test_fk_never_returns_a_wrong_pose_silently(kin: Kinematics) -> None:
    p, r = random_poses(kin, 3000, seed=11, span=0.35, tilt=0.5)
    lengths = kin.leg_lengths(p, r)
    inside = np.all((lengths >= kin.geometry.stroke_min) & (lengths <= kin.geometry.stroke_max), axis=1)
    fk = kin.forward(lengths[inside])
    ok = fk.success
    assert ok.mean() > 0.95
    check = np.array([reference_lengths(kin.geometry, fk.position[k], fk.rotation[k]) for k in np.flatnonzero(ok)])
    assert np.max(np.abs(check - lengths[inside][ok])) <= 1e-12
    assert np.all(np.isnan(fk.position[~ok]))


def test_fk_failure_modes(kin: Kinematics) -> None:
    g = kin.geometry
    bad = kin.forward([1.4, 1.4, np.nan, 1.4, 1.4, 1.4])
    assert bad.status[0] == FKStatus.INVALID_INPUT and not bad.success[0] and np.isnan(bad.position).all()
    assert kin.forward([1.4, 1.4, -1.0, 1.4, 1.4, 1.4]).status[0] == FKStatus.INVALID_INPUT
    out = kin.forward([1.4, 1.4, 1.7, 1.4, 1.4, 1.4])
    assert out.status[0] == FKStatus.OUTSIDE_STROKE
    # iteration limit: one Newton step cannot reach a pose 0.3 m away
    p, r = pose_from_tt(0.2, -0.1, 1.0, 0.5, 0.2, 0.1)
    lim = kin.forward(kin.leg_lengths(p, r), max_iterations=1)
    assert lim.status[0] == FKStatus.MAX_ITERATIONS and not lim.success[0]
    # lengths no assembly can take: by the triangle inequality leg 1 is at most
    # |A1 A2| + rho_2 + |B2 B1| = 1.72 + 1.4 + 0.25 m < 3.5 m
    a, b = g.base_joints, g.platform_joints
    assert np.linalg.norm(a[0] - a[1]) + 1.4 + np.linalg.norm(b[0] - b[1]) < 3.5
    imp = kin.forward([3.5, 1.4, 1.4, 1.4, 1.4, 1.4], check_stroke=False)
    assert not imp.success[0] and np.isnan(imp.position).all()
    assert imp.status[0] in (FKStatus.DIVERGED, FKStatus.MAX_ITERATIONS, FKStatus.SINGULAR)
    # seeded with the mirror image of home (platform below the base) Newton finds the mirror assembly:
    # same leg lengths, opposite det J sign -> refused as another assembly mode
    mirror = np.diag([1.0, 1.0, -1.0])
    p0, r0 = kin.home_position * np.array([1, 1, -1]), mirror @ kin.home_rotation @ mirror
    wrong = kin.forward(g.stroke_mid, p0 + 0.01, r0)
    assert wrong.status[0] == FKStatus.WRONG_BRANCH and not wrong.success[0]
    allowed = kin.forward(g.stroke_mid, p0 + 0.01, r0, check_branch=False)
    assert allowed.success[0] and allowed.position[0, 2] < 0
    with pytest.raises(RequestError, match="shape"):
        kin.forward(np.ones(5))


KIN: Kinematics


@pytest.fixture(autouse=True, scope="module")
def _module_kin(kin: Kinematics) -> None:
    global KIN
    KIN = kin


def test_the_compiled_single_pose_fk_follows_the_numpy_rules(kin: Kinematics) -> None:
    """Kinematics.forward for one solve runs core.kernels.fk_newton_one; its numpy twin _newton_one and
    the batch solver must give the same status, pose and iteration count on poses near and far."""
    rng = np.random.default_rng(11)
    n = 400
    p = kin.home_position + rng.uniform(-0.25, 0.25, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.5, n), rng.uniform(-0.5, 0.5, n))
    legs = kin.leg_lengths(p, r)
    batch = kin.forward(legs, check_stroke=False)
    for k in range(n):
        one = kin.forward(legs[k], check_stroke=False)
        st, p1, _, it, _ = kin._newton_one(legs[k], kin.home_position.copy(), kin.home_rotation.copy(), 1e-12, 30, True)
        assert one.status[0] == st == batch.status[k], k
        if st == 0:
            assert np.abs(one.position[0] - p1).max() < 1e-11 and one.iterations[0] == it
            assert np.abs(one.position[0] - p[k]).max() < 1e-9
    bad = kin.forward(np.array([1.4, 1.4, np.nan, 1.4, 1.4, 1.4]))
    assert bad.status[0] == 1 and not bad.success[0]
    out = kin.forward(np.full(6, 1.0))
    assert out.status[0] == 2  # outside the stroke, before any iteration


def test_a_single_solve_without_the_compiler_follows_the_same_rules(kin: Kinematics) -> None:
    """forward(..., compiled=False) (what `hexapod fk` runs, loading no compiler) against the compiled single solve:
    the same status on poses near, far, seeded, outside the stroke and of the other assembly mode; the same pose
    to 1e-11 m and the same iteration count where they converge; the true pose (the oracle) to 1e-9 m."""
    rng = np.random.default_rng(12)
    n = 300
    p = kin.home_position + rng.uniform(-0.25, 0.25, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.5, n), rng.uniform(-0.5, 0.5, n))
    legs = kin.leg_lengths(p, r)
    converged = 0
    for k in range(n):
        for check_stroke in (True, False):
            seed = (p[k] + 0.003, r[k]) if k % 3 == 0 else (None, None)
            a = kin.forward(legs[k], *seed, check_stroke=check_stroke)
            b = kin.forward(legs[k], *seed, check_stroke=check_stroke, compiled=False)
            assert a.status[0] == b.status[0] and a.iterations[0] == b.iterations[0], (k, a.status, b.status)
            if a.success[0]:
                converged += 1
                assert np.abs(a.position[0] - b.position[0]).max() < 1e-11
                assert np.abs(b.position[0] - p[k]).max() < 1e-9
    assert converged > n  # most poses converge, some are outside the stroke: both branches of the rules ran
    mirror = np.diag([1.0, 1.0, -1.0])
    p0, r0 = kin.home_position * np.array([1, 1, -1]), mirror @ kin.home_rotation @ mirror
    g = kin.geometry
    assert kin.forward(g.stroke_mid, p0 + 0.01, r0, compiled=False).status[0] == FKStatus.WRONG_BRANCH
    assert kin.forward(np.full(6, 1.0), compiled=False).status[0] == FKStatus.OUTSIDE_STROKE


def test_batch_ik_from_tt_angles_compiled_equals_numpy(kin: Kinematics) -> None:
    rng = np.random.default_rng(12)
    n = 5000
    p = kin.home_position + rng.uniform(-0.2, 0.2, (n, 3))
    phi, theta, sigma = rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.6, n), rng.uniform(-1, 1, n)
    a = kin.leg_lengths_tt(p, phi, theta, sigma)
    b = kin.leg_lengths_tt_numpy(p, phi, theta, sigma)
    c = kin.leg_lengths(p, tt_to_matrix(phi, theta, sigma))
    assert np.abs(a - b).max() < 1e-13 and np.abs(a - c).max() < 1e-13


_KIN: dict[str, Kinematics] = {}  # hypothesis runs a test many times: the kinematics built once


@settings(max_examples=200, deadline=None)
@given(pose_strategy)
def test_one_pose_goes_the_compiled_single_pose_way_and_gives_the_definition(pose: tuple[float, ...]) -> None:
    """leg_lengths(p (3,), R (3, 3)) and leg_lengths_tt(p (3,), floats): one pose straight into its compiled loop
    (issue 39), against the definition leg by leg; the same pose given any other way (a batch of one, a
    non-contiguous view, a list, numpy scalars) takes the batch path and gives the same lengths."""
    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.resources import default_geometry_file

    kin = _KIN.setdefault("k", Kinematics(load_geometry(default_geometry_file())))
    x, y, z, phi, theta, sigma = pose
    p = np.array([x, y, z])
    r = np.ascontiguousarray(tt_to_matrix(phi, theta, sigma).reshape(3, 3))
    want = reference_lengths(kin.geometry, p, r)
    one_r, one_tt = kin.leg_lengths(p, r), kin.leg_lengths_tt(p, phi, theta, sigma)
    assert one_r.shape == one_tt.shape == (1, 6)
    assert np.abs(one_r[0] - want).max() < 1e-13 and np.abs(one_tt[0] - want).max() < 1e-13
    wide = np.zeros((3, 2))
    wide[:, 0] = p
    for other in (kin.leg_lengths(p[None], r[None]), kin.leg_lengths(wide[:, 0], r.T.copy().T),
                  kin.leg_lengths(list(p), r.tolist()), kin.leg_lengths_tt(p[None], [phi], [theta], [sigma]),
                  kin.leg_lengths_tt(wide[:, 0], np.float64(phi), theta, np.array(sigma))):
        assert other.shape == (1, 6) and np.abs(other[0] - want).max() < 1e-13



def test_the_single_pose_paths_are_taken(kin: Kinematics, monkeypatch: pytest.MonkeyPatch) -> None:
    """The fast paths are really the compiled single-pose kernels (a path that silently took the batch route would
    pass the test above)."""
    from hexapod_ros.core.compiled import kernels

    calls: list[str] = []
    for name in ("leg_lengths_one", "leg_lengths_tt_one"):
        real = getattr(kernels, name)
        monkeypatch.setattr(kernels, name, lambda *a, _real=real, _name=name: (calls.append(_name), _real(*a))[1])
    p = kin.home_position.copy()
    kin.leg_lengths(p, np.eye(3))
    kin.leg_lengths_tt(p, 0.1, 0.0, 0.2)
    assert calls == ["leg_lengths_one", "leg_lengths_tt_one"]
    kin.leg_lengths(p[None], np.eye(3)[None])
    kin.leg_lengths_tt(p, 0.1, np.array([0.0]), 0.2)
    assert calls == ["leg_lengths_one", "leg_lengths_tt_one"]

"""Workspace: certified bounds against independent brute-force computations and random orientations."""

from __future__ import annotations

import numpy as np
import pytest

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.workspace.analysis import (
    constant_orientation_workspace,
    inscribed_cylinder,
    inscribed_sphere,
    level_box,
    orientation_margin,
    singularity_certificate,
    tilt_workspace,
)
from hexapod_ros.core.workspace.tilt_cone import leg_length_extremes, make_tilt_cone, tilt_rotation, tilt_to_tt

TILT = np.radians(6.0)


def random_cone(n: int, theta_max: float, rng: np.random.Generator) -> np.ndarray:
    """Random rotations of the tilt cone, a third of them at the extreme tilt, as T&T (sigma = 0)."""
    phi = rng.uniform(-np.pi, np.pi, n)
    theta = theta_max * np.sqrt(rng.uniform(0, 1, n))
    theta[: n // 3] = theta_max
    return tt_to_matrix(phi, theta, np.zeros(n))


def brute_inside(geom: HexapodGeometry, pts: np.ndarray, rots: np.ndarray) -> np.ndarray:
    """Points inside every shell for every given rotation, leg by leg (independent of the kernels)."""
    ok = pts[:, 2] > 0
    for r in rots:
        for i in range(6):
            idx = np.flatnonzero(ok)  # a point already out stays out: only the others are tested again
            leg = pts[idx] + (r @ geom.platform_joints[i] - geom.base_joints[i])
            d = np.sqrt(np.einsum("ij,ij->i", leg, leg))
            ok[idx] = (d >= geom.stroke_min[i]) & (d <= geom.stroke_max[i])
    return ok


@pytest.fixture(scope="module")
def ws(nominal: HexapodGeometry):  # type: ignore[no-untyped-def]
    return tilt_workspace(nominal, TILT, max_levels=3)


def test_tilt_cone_parametrisation_is_tt_with_zero_torsion() -> None:
    rng = np.random.default_rng(0)
    a, t = rng.uniform(0, 2 * np.pi, 50), rng.uniform(0, 0.5, 50)
    np.testing.assert_allclose(tilt_rotation(a, t), tt_to_matrix(*tilt_to_tt(a, t)), atol=1e-14)


def test_leg_length_bounds_hold_for_every_orientation(nominal: HexapodGeometry, kin: Kinematics) -> None:
    rng = np.random.default_rng(1)
    pts = kin.home_position + rng.uniform(-0.3, 0.3, (300, 3))
    cone = make_tilt_cone(nominal.platform_joints, TILT, 72, 4)
    dmin_s, dmax_s, dmin_lo, dmax_up = leg_length_extremes(cone, nominal.base_joints, pts)
    rots = random_cone(400, TILT, rng)
    lengths = np.stack([kin.leg_lengths(pts, np.broadcast_to(r, (len(pts), 3, 3))) for r in rots])
    assert np.all(lengths.max(axis=0) <= dmax_up + 1e-12)
    assert np.all(lengths.min(axis=0) >= dmin_lo - 1e-12)
    # sampled extremes are attained: the true ones lie beyond them
    samples = np.stack([kin.leg_lengths(pts, np.broadcast_to(r, (len(pts), 3, 3))) for r in cone.rotations])
    np.testing.assert_allclose(samples.max(axis=0), dmax_s, atol=1e-12)
    np.testing.assert_allclose(samples.min(axis=0), dmin_s, atol=1e-12)
    assert np.max(dmax_up - dmax_s) < 3e-3 and np.max(dmin_s - dmin_lo) < 3e-3  # slack, second order


def test_inner_cells_hold_for_random_orientations(ws, nominal: HexapodGeometry) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(2)
    k = rng.integers(0, len(ws.inside.centres), 4000)
    pts = ws.inside.centres[k] + (rng.uniform(-0.5, 0.5, (4000, 3)) * ws.inside.sides[k][:, None])
    assert brute_inside(nominal, pts, random_cone(300, TILT, rng)).all()


def test_against_brute_force_count(ws, nominal: HexapodGeometry) -> None:  # type: ignore[no-untyped-def]
    """A voxel grid tested leg by leg against many sampled orientations (a superset test): every voxel
    centre it keeps must lie in a cell the octree did not exclude, and its volume lies in the bracket
    up to the voxel size."""
    rng = np.random.default_rng(3)
    lo = np.r_[ws.inside.centres.min(axis=0), ws.boundary.centres.min(axis=0)].reshape(2, 3).min(axis=0) - 0.03
    hi = np.r_[ws.inside.centres.max(axis=0), ws.boundary.centres.max(axis=0)].reshape(2, 3).max(axis=0) + 0.03
    step = 0.01
    axes = [np.arange(lo[d], hi[d], step) + step / 2 for d in range(3)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    rots = np.concatenate([random_cone(120, TILT, rng), tt_to_matrix(np.linspace(-np.pi, np.pi, 24), TILT, 0.0)])
    keep = brute_inside(nominal, grid, rots)
    cells = np.concatenate([ws.inside.centres, ws.boundary.centres])
    sides = np.concatenate([ws.inside.sides, ws.boundary.sides])
    kept = grid[keep]
    inside_any = np.zeros(len(kept), dtype=bool)
    for s in np.unique(sides):  # octree cells of one size sit on a grid of that size from ws.origin
        ids = {tuple(v) for v in np.floor((cells[sides == s] - ws.origin) / s).astype(np.int64)}
        pid = np.floor((kept - ws.origin) / s).astype(np.int64)
        inside_any |= np.array([tuple(v) in ids for v in pid])
    assert inside_any.all(), f"{(~inside_any).sum()} brute-force points fall in excluded cells"
    v_brute = keep.sum() * step**3
    v_lo, v_hi = ws.volume_bounds
    assert v_lo * 0.97 <= v_brute <= v_hi * 1.03, (v_lo, v_brute, v_hi)


def test_constant_orientation_workspace_exact_margin(nominal: HexapodGeometry, kin: Kinematics) -> None:
    r = tt_to_matrix(0.7, np.radians(8), np.radians(3))
    rng = np.random.default_rng(4)
    pts = kin.home_position + rng.uniform(-0.3, 0.3, (2000, 3))
    m = orientation_margin(nominal, pts, r)
    lengths = kin.leg_lengths(pts, np.broadcast_to(r, (len(pts), 3, 3)))
    ref = np.minimum(lengths - nominal.stroke_min, nominal.stroke_max - lengths).min(axis=1)
    np.testing.assert_allclose(m, ref, atol=1e-12)
    co = constant_orientation_workspace(nominal, r, max_levels=2)
    lo, hi = co.volume_bounds
    assert 0 < lo < hi


def test_tilt_shrinks_the_workspace(nominal: HexapodGeometry, ws) -> None:  # type: ignore[no-untyped-def]
    level = tilt_workspace(nominal, 0.0, max_levels=3)
    assert level.volume_bounds[0] > ws.volume_bounds[1]


@pytest.fixture(scope="module")
def sphere(nominal: HexapodGeometry, ws):  # type: ignore[no-untyped-def]
    """The inscribed sphere of the module's workspace (seconds to compute: once for the tests that judge it)."""
    return inscribed_sphere(nominal, TILT, ws)


def test_inscribed_sphere_is_inside_and_maximal(nominal: HexapodGeometry, sphere) -> None:  # type: ignore[no-untyped-def]
    sp = sphere
    assert sp.radius > 0.1 and sp.radius_upper - sp.radius < 1e-4  # radius known to 0.1 mm
    rng = np.random.default_rng(5)
    d = rng.normal(size=(3000, 3))
    pts = sp.centre + sp.radius * d / np.linalg.norm(d, axis=1, keepdims=True)
    assert brute_inside(nominal, pts, random_cone(100, TILT, rng)).all()
    # a ball 0.5 mm larger somewhere off its surface reaches outside for some sampled orientation
    pts = sp.centre + (sp.radius + 5e-4) * d / np.linalg.norm(d, axis=1, keepdims=True)
    cone = make_tilt_cone(nominal.platform_joints, TILT, 360, 16)
    assert not brute_inside(nominal, pts, cone.rotations).all()


def test_no_ball_a_brute_force_finds_beats_the_sphere_bound(nominal: HexapodGeometry, sphere) -> None:  # type: ignore[no-untyped-def]
    """radius_bound holds for every ball in the workspace: the largest ball a grid search finds (r* by
    a plain min over legs and 360 orientations, every centre of a 5 mm grid around the optimum and a
    60 mm one over the level workspace) is no larger; and the bound is within 0.5 mm of the radius."""
    sp = sphere
    assert sp.radius <= sp.radius_upper <= sp.radius_bound <= sp.radius + 5e-4
    cone = make_tilt_cone(nominal.platform_joints, TILT, 180, 1).rotations
    lo, hi = level_box(nominal)
    near = sp.centre + np.stack([g.ravel() for g in np.meshgrid(*[np.arange(-0.02, 0.0201, 0.005)] * 3,
                                                                 indexing="ij")], axis=1)
    far = np.stack([g.ravel() for g in np.meshgrid(*[np.arange(lo[d], hi[d], 0.06) for d in range(3)],
                                                   indexing="ij")], axis=1)
    best = -np.inf
    for pts in (near, far):
        pts = pts[pts[:, 2] > 0]
        m = np.full(len(pts), np.inf)
        for r in cone:
            c = nominal.base_joints - nominal.platform_joints @ r.T
            v = pts[:, None, :] - c[None]
            d = np.sqrt(np.einsum("nli,nli->nl", v, v))
            m = np.minimum(m, np.minimum(d - nominal.stroke_min, nominal.stroke_max - d).min(axis=1))
        best = max(best, float(m.max()))
    assert sp.radius - 1e-3 < best <= sp.radius_bound, (best, sp.radius, sp.radius_bound)


def test_inscribed_cylinder_is_inside(nominal: HexapodGeometry, ws) -> None:  # type: ignore[no-untyped-def]
    cy = inscribed_cylinder(nominal, TILT, 0.01, ws)
    assert cy.radius > 0.05 and cy.height > 0.05
    rng = np.random.default_rng(6)
    ang = rng.uniform(0, 2 * np.pi, 3000)
    rad = cy.radius * np.sqrt(rng.uniform(0, 1, 3000))
    rad[:1000] = cy.radius
    z = cy.centre[2] + cy.height * rng.uniform(-0.5, 0.5, 3000)
    pts = np.column_stack([cy.centre[0] + rad * np.cos(ang), cy.centre[1] + rad * np.sin(ang), z])
    assert brute_inside(nominal, pts, random_cone(100, TILT, rng)).all()


def test_singularity_certificate(nominal: HexapodGeometry, ws) -> None:  # type: ignore[no-untyped-def]
    cert = singularity_certificate(nominal, ws)
    assert cert.singularity_free and cert.uncertified_cells == 0
    assert 0.5 < cert.min_singular_value < 1.0 and cert.worst_condition_number < 5


def test_bad_requests(nominal: HexapodGeometry) -> None:
    with pytest.raises(WorkspaceError, match="tilt"):
        tilt_workspace(nominal, float("nan"))
    with pytest.raises(WorkspaceError, match="tilt"):
        tilt_workspace(nominal, np.radians(75))
    with pytest.raises(WorkspaceError, match="empty"):
        inscribed_sphere(nominal, np.radians(45))


def test_halfspace_volume_closed_form() -> None:
    from hexapod_ros.core.workspace.cell_volume import halfspace_volume

    rng = np.random.default_rng(7)
    s = 0.01
    a = rng.normal(size=(6, 3))
    a[0] = [1.0, 0.0, 0.0]  # axis-aligned: exercises the small-coefficient guard
    b = rng.normal(size=6) * 0.01
    x = rng.uniform(0, s, (200_000, 3))
    mc = np.array([(x @ a[k] <= b[k]).mean() for k in range(6)]) * s**3
    lo = halfspace_volume(a, b, s, outer=False)
    hi = halfspace_volume(a, b, s, outer=True)
    assert np.all(lo <= hi + 1e-18)
    np.testing.assert_allclose(lo, mc, atol=4e-3 * s**3)
    np.testing.assert_allclose(hi, mc, atol=4e-3 * s**3)


def test_partial_cell_volumes_bracket_monte_carlo(ws, nominal: HexapodGeometry) -> None:  # type: ignore[no-untyped-def]
    """Within the undecided cells, the certified partial volumes bracket a Monte Carlo estimate
    (points tested against a fine orientation grid: the sampled test over-, the certified under-counts)."""
    from hexapod_ros.core.workspace.cell_volume import undecided_cell_volumes
    from hexapod_ros.core.workspace.tilt_cone import leg_extremes_nested, make_nested_cone

    nc = make_nested_cone(nominal.platform_joints, TILT)
    c, s = ws.boundary.centres, float(ws.boundary.sides[0])
    lo, hi = undecided_cell_volumes(nominal, nc, c, s)
    rng = np.random.default_rng(8)
    n = 60_000
    pts = c[rng.integers(0, len(c), n)] + rng.uniform(-s / 2, s / 2, (n, 3))
    sampled = np.ones(n, dtype=bool)
    certified = np.ones(n, dtype=bool)
    for i in range(6):
        ex = leg_extremes_nested(nc, i, nominal.base_joints[i], pts)
        sampled &= (ex[0] >= nominal.stroke_min[i]) & (ex[1] <= nominal.stroke_max[i])
        certified &= (ex[2] >= nominal.stroke_min[i]) & (ex[3] <= nominal.stroke_max[i])
    total = len(c) * s**3
    sigma = 3 * np.sqrt(0.25 / n) * total
    assert lo <= certified.mean() * total + sigma
    assert hi >= sampled.mean() * total - sigma
    assert lo < hi


def test_torsion_free_set_contains_the_zero_torsion_set(nominal: HexapodGeometry, kin: Kinematics) -> None:
    from hexapod_ros.core.workspace.analysis import cone_margins
    from hexapod_ros.core.workspace.torsion_free import torsion_free_margin_bounds

    rng = np.random.default_rng(9)
    pts = kin.home_position + rng.uniform(-0.25, 0.25, (300, 3))
    tf_lo, tf_up = torsion_free_margin_bounds(nominal, TILT)(pts, np.inf)
    z_lo, _ = cone_margins(nominal, make_tilt_cone(nominal.platform_joints, TILT, 72, 4), pts)
    assert np.all(tf_lo <= tf_up)
    # choosing the torsion per direction can only help: the zero-torsion margin bounds it from below
    assert np.all(tf_up >= z_lo - 1e-12)
    # certified torsion-free points: for each direction some torsion keeps the legs in stroke (torsions
    # 0.1 deg apart: a point certified by more than |b| * 0.05 deg = 0.72 mm has one among them)
    ok = np.flatnonzero(tf_lo > 1e-3)[:20]
    assert ok.size > 0
    sig = np.linspace(-np.radians(30), np.radians(30), 601)
    for k in ok:
        for phi in np.linspace(-np.pi, np.pi, 12, endpoint=False):
            lengths = kin.leg_lengths(np.broadcast_to(pts[k], (601, 3)), tt_to_matrix(phi, TILT, sig))
            assert np.any(np.all((lengths >= nominal.stroke_min) & (lengths <= nominal.stroke_max), axis=1))


def test_constant_orientation_with_joint_cones(nominal: HexapodGeometry, kin: Kinematics) -> None:
    from hexapod_ros.core.motion.guard import Guard, GuardLimits

    guard = Guard(kin, GuardLimits(base_joint_half_angle=np.radians(12), platform_joint_half_angle=np.radians(12)))
    lim = guard.limits
    r = tt_to_matrix(0.3, np.radians(4), 0.0)
    joint = (lim.base_joint_axes, lim.platform_joint_axes, lim.base_joint_half_angle, lim.platform_joint_half_angle)
    free = constant_orientation_workspace(nominal, r, max_levels=3)
    cones = constant_orientation_workspace(nominal, r, max_levels=3, joint_limits=joint)  # type: ignore[arg-type]
    assert cones.volume_bounds[1] < free.volume_bounds[0]  # 12 deg cones cut the workspace
    # every certified point passes the guard's stroke and joint-angle tiers at that orientation
    rng = np.random.default_rng(10)
    k = rng.integers(0, len(cones.inside.centres), 3000)
    pts = cones.inside.centres[k] + rng.uniform(-0.5, 0.5, (3000, 3)) * cones.inside.sides[k][:, None]
    res = guard.check(pts, np.broadcast_to(r, (3000, 3, 3)))
    assert np.all(res.stroke_margin >= 0) and np.all(res.joint_angle_margin >= 0)


def test_singularity_certificate_can_fail_and_says_where(nominal: HexapodGeometry, ws) -> None:  # type: ignore[no-untyped-def]
    """With an orientation grid far too coarse for its Lipschitz bound, the certificate refuses."""
    cert = singularity_certificate(nominal, ws, covering_angle=3.0)
    assert not cert.singularity_free and cert.uncertified_cells > 0
    assert cert.uncertified_at.shape[1] == 3 and len(cert.uncertified_at) > 0

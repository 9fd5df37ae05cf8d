"""The inscribed vertical cylinder and sphere of the maximum tilt workspace, against independent
checks: leg lengths by inverse kinematics (core.model.kinematics, not the cylinder's closed form) at
dense samples of the cylinder and of the tilt cone, and a brute-force search for the bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIG
from hexapod_ros.core.model.as_built import load_as_built
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.workspace.cylinder import (
    CertifiedCylinder,
    lower_end,
    maximal_cylinder,
    tallest_cylinder,
    upper_end,
    widest_cylinder,
)

TILTS = (0.0, 10.0)


def _cone(theta_max: float, n_azimuth: int = 720, n_tilt: int = 4) -> np.ndarray:
    """Rotations of the zero-torsion tilt cone from T&T angles (phi, theta, sigma = 0): every azimuth
    at the largest tilt (where the extremes lie), fewer inside, and the identity."""
    rows = [np.eye(3)[None]]
    if theta_max > 0:
        for k in range(1, n_tilt + 1):
            n = n_azimuth if k == n_tilt else n_azimuth // 4
            phi = 2 * np.pi * np.arange(n) / n
            rows.append(tt_to_matrix(phi, np.full(n, theta_max * k / n_tilt), np.zeros(n)).reshape(-1, 3, 3))
    return np.concatenate(rows)


def _worst_margin(kin: Kinematics, points: np.ndarray, rotations: np.ndarray) -> float:
    """The smallest stroke margin (m, negative outside) of any leg at any point and orientation: the leg
    lengths of inverse kinematics, |p + R b_i - a_i| (paper eq. 1), for every pair at once."""
    g = kin.geometry
    worst = np.inf
    for k in range(0, len(rotations), 64):
        rb = np.einsum("kij,lj->kli", rotations[k:k + 64], g.platform_joints) - g.base_joints  # (K, 6, 3)
        v = points[None, :, None, :] + rb[:, None, :, :]  # (K, N, 6, 3)
        legs = np.sqrt(np.einsum("knli,knli->knl", v, v))  # (K, N, 6)
        worst = min(worst, float(np.min(np.minimum(legs - g.stroke_min, g.stroke_max - legs))))
    return worst


def _cylinder_points(centre: np.ndarray, r: float, z0: float, z1: float, n_rim: int = 720) -> np.ndarray:
    """Both rims, the wall at a few heights, both end discs and the axis: where a cylinder leaves a shell."""
    a = 2 * np.pi * np.arange(n_rim) / n_rim
    ring = np.stack([np.cos(a), np.sin(a)], axis=1)
    pts = []
    for z in np.linspace(z0, z1, 5):
        pts.append(np.column_stack([centre[0] + r * ring[:, 0], centre[1] + r * ring[:, 1], np.full(n_rim, z)]))
    for z in (z0, z1):
        for f in (0.0, 0.5, 0.9):
            m = n_rim // 8
            pts.append(np.column_stack([centre[0] + f * r * ring[::8, 0], centre[1] + f * r * ring[::8, 1],
                                        np.full(m, z)]))
    return np.concatenate(pts)


_MAXIMAL: dict[float, CertifiedCylinder] = {}


def _maximal(kin: Kinematics, theta: float) -> CertifiedCylinder:
    """maximal_cylinder of the nominal geometry, computed once per tilt for the module (seconds each)."""
    if theta not in _MAXIMAL:
        _MAXIMAL[theta] = maximal_cylinder(kin.geometry, theta)
    return _MAXIMAL[theta]


@pytest.fixture(scope="module", params=TILTS, ids=lambda t: f"tilt{t:g}")
def optimum(request: pytest.FixtureRequest, kin: Kinematics) -> tuple[float, CertifiedCylinder]:
    theta = math.radians(request.param)
    return theta, _maximal(kin, theta)


def test_the_cylinder_is_inside_and_one_percent_more_is_not(optimum: tuple[float, CertifiedCylinder],
                                                            kin: Kinematics) -> None:
    theta, cyl = optimum
    rots = _cone(theta)
    z0, z1 = cyl.centre[2] - cyl.height / 2, cyl.centre[2] + cyl.height / 2
    assert _worst_margin(kin, _cylinder_points(cyl.centre, cyl.radius, z0, z1), rots) >= -1e-9
    # 1 % wider, 1 % taller at the top, 1 % taller at the bottom: each leaves the workspace somewhere
    dh = 0.01 * cyl.height
    for r, lo, hi in ((1.01 * cyl.radius, z0, z1), (cyl.radius, z0, z1 + dh), (cyl.radius, z0 - dh, z1)):
        assert _worst_margin(kin, _cylinder_points(cyl.centre, r, lo, hi), rots) < 0, (r, lo, hi)
    assert cyl.relative_gap <= 0.005  # within 0.5 % of what any vertical cylinder can reach


def test_the_targets_of_the_paper_figure(optimum: tuple[float, CertifiedCylinder]) -> None:
    """Fig. 9's cylinders on the nominal MOOG 5000E: an independent search found 0.0634 m^3 at 0 deg
    (r 320 x h 197 mm on the z axis) and 0.0091 m^3 at 10 deg; the grid method gave 0.0557 and 0.0064."""
    theta, cyl = optimum
    target = {0.0: 0.063, 10.0: 0.0088}[round(math.degrees(theta), 6)]
    assert cyl.volume >= target
    assert abs(cyl.centre[0]) < 2e-3 and abs(cyl.centre[1]) < 2e-3  # on the axis of three-fold symmetry


def _brute_height(kin: Kinematics, axis: np.ndarray, r: float, rots: np.ndarray, z_mid: float,
                  n_rim: int = 360, steps: int = 14) -> float:
    """Height of the tallest cylinder (axis, r) through z_mid by bisection on disc checks by IK (a disc is
    in the workspace when its rim and centre are, for these orientations); 0 when the disc at z_mid is not."""
    a = 2 * np.pi * np.arange(n_rim) / n_rim
    disc = np.column_stack([axis[0] + r * np.cos(a), axis[1] + r * np.sin(a)])
    disc = np.vstack([disc, axis[None]])

    def ok(z: float) -> bool:
        return _worst_margin(kin, np.column_stack([disc, np.full(len(disc), z)]), rots) >= 0

    if not ok(z_mid):
        return 0.0
    ends = []
    for direction in (1.0, -1.0):
        good, bad = 0.0, 0.3
        for _ in range(steps):
            mid = 0.5 * (good + bad)
            good, bad = (mid, bad) if ok(z_mid + direction * mid) else (good, mid)
        ends.append(good)
    return float(sum(ends))


def test_no_cylinder_a_brute_force_finds_beats_the_bound(kin: Kinematics) -> None:
    theta = math.radians(10.0)
    cyl = _maximal(kin, theta)
    rots = _cone(theta, n_azimuth=180, n_tilt=1)
    best = 0.0
    for x, y in ((0.0, 0.0), (0.01, 0.0), (-0.005, 0.008)):
        for r in (0.14, 0.16, 0.166, 0.175):
            h = _brute_height(kin, np.array([x, y]), r, rots, cyl.centre[2])
            best = max(best, np.pi * r**2 * h)
    assert 0.95 * cyl.volume < best <= cyl.volume_upper, (best, cyl.volume, cyl.volume_upper)


def test_tallest_and_widest_agree_with_the_maximal_cylinder(kin: Kinematics) -> None:
    theta = math.radians(10.0)
    cyl = _maximal(kin, theta)
    tall = tallest_cylinder(kin.geometry, theta, cyl.radius)
    assert cyl.height - 1e-4 <= tall.height <= tall.height_upper
    assert tall.height_upper <= cyl.volume_upper / (np.pi * cyl.radius**2) * 1.001
    wide = widest_cylinder(kin.geometry, theta, cyl.height, tolerance=5e-4)
    assert abs(wide.radius - cyl.radius) < 1.5e-3 and wide.radius <= wide.radius_upper
    # the tallest cylinder of a radius is inside, and a radius beyond the bound has no cylinder that tall
    rots = _cone(theta)
    z0, z1 = tall.centre[2] - tall.height / 2, tall.centre[2] + tall.height / 2
    assert _worst_margin(kin, _cylinder_points(tall.centre, tall.radius, z0, z1), rots) >= -1e-9
    beyond = tallest_cylinder(kin.geometry, theta, wide.radius_upper + 1e-3)
    assert beyond.height_upper < cyl.height


def test_another_machine_gets_a_cylinder_inside_it() -> None:
    """The simulated as-built machine (joints off by up to 2.3 mm, no symmetry): the method is not tuned
    to the nominal geometry."""
    geom: HexapodGeometry = load_as_built(CONFIG / "as_built_sim.yaml").true
    kin = Kinematics(geom)
    theta = math.radians(7.0)
    cyl = maximal_cylinder(geom, theta)
    z0, z1 = cyl.centre[2] - cyl.height / 2, cyl.centre[2] + cyl.height / 2
    rots = _cone(theta, n_azimuth=360)
    assert _worst_margin(kin, _cylinder_points(cyl.centre, cyl.radius, z0, z1), rots) >= -1e-9
    assert _worst_margin(kin, _cylinder_points(cyl.centre, 1.01 * cyl.radius, z0, z1), rots) < 0
    assert cyl.relative_gap <= 0.005


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.0, 0.2), st.floats(0.02, 0.6),
       st.floats(0.8, 1.6), st.floats(1.0, 1.3), st.floats(0.1, 0.5))
def test_the_disc_bounds_are_those_of_sampled_discs(cx: float, cy: float, cz: float, r: float, z: float,
                                                    rho_min: float, extra: float) -> None:
    """L <= z <= U exactly when every sampled point of the disc at z is in the shell around c (a plain
    point check; near the two ends the sampling decides nothing, so 1 um is left on both sides)."""
    c = np.array([[cx, cy, cz]])
    rho_max = rho_min + extra
    axis = np.zeros(2)
    lo = float(lower_end(c, np.array([rho_min]), axis, r)[0])
    hi = float(upper_end(c, np.array([rho_max]), axis, r)[0])
    a = 2 * np.pi * np.arange(2000) / 2000
    f = np.linspace(0.0, 1.0, 60)
    pts = np.concatenate([np.column_stack([k * r * np.cos(a), k * r * np.sin(a)]) for k in f])
    d = np.sqrt(np.sum((pts - c[0, :2]) ** 2, axis=1) + (z - cz) ** 2)
    inside = bool(np.all((d >= rho_min) & (d <= rho_max)))
    if z > cz and lo + 1e-6 < z < hi - 1e-6:
        assert inside
    if z > cz and (z < lo - 1e-6 or z > hi + 1e-6):
        assert not inside

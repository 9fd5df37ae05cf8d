"""The torsion-free maximum tilt workspace (core.workspace.torsion_free) against plain sampling with the
project's inverse kinematics and T&T matrices: its bounds of G(p) = min over tilts of max over torsions
of the stroke margin hold and are tight (its volume bracket: test_torsion_free_volume)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.workspace.analysis import cone_margins
from hexapod_ros.core.workspace.tilt_cone import make_tilt_cone
from hexapod_ros.core.workspace.torsion_free import (
    SIGMA_MAX,
    torsion_free_box,
    torsion_free_margin_bounds,
)

TILT = math.radians(10.0)
SIGMAS = np.radians(np.arange(-30.0, 30.0 + 1e-9, 0.02))  # the oracle's torsions: 0.02 deg apart


def _best_over_torsion(kin: Kinematics, p: np.ndarray, phi: float, theta: float) -> float:
    """max over the oracle's torsions of the stroke margin at tilt (phi, theta): IK of every pose."""
    g = kin.geometry
    n = SIGMAS.size
    r = tt_to_matrix(np.full(n, phi), np.full(n, theta), SIGMAS)
    legs = kin.leg_lengths(np.repeat(p[None], n, axis=0), r)
    m = np.minimum(legs - g.stroke_min, g.stroke_max - legs).min(axis=1)
    return float(m.max())


def _oracle(kin: Kinematics, p: np.ndarray) -> tuple[float, float]:
    """(value, tilt slack): the least over a grid of tilts, refined by a local search from the three
    worst, of the best margin over torsions. A torsion between two of the oracle's is at most 0.01 deg
    away, so the true G(p) is at most that value + |b| * 0.01 deg."""
    vals = []
    for theta in np.linspace(0.0, TILT, 5):
        for phi in np.radians(np.arange(0.0, 360.0, 10.0 if theta > 0 else 360.0)):
            vals.append((_best_over_torsion(kin, p, float(phi), float(theta)), float(phi), float(theta)))
    vals.sort()
    best = vals[0][0]
    for v0, phi0, th0 in vals[:3]:
        def f(x: np.ndarray) -> float:
            th = min(abs(float(x[1])), TILT)
            return _best_over_torsion(kin, p, float(x[0]), th)
        res = minimize(f, np.array([phi0, th0]), method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-6, "maxiter": 60})
        best = min(best, float(res.fun), v0)
    slack = float(np.max(np.linalg.norm(kin.geometry.platform_joints[:, :2], axis=1))) * math.radians(0.01)
    return best, slack


@pytest.fixture(scope="module")
def points(nominal: HexapodGeometry) -> np.ndarray:
    """Positions around the boundary of the set and inside it (a fixed seed: the same every run)."""
    rng = np.random.default_rng(7)
    home = np.array([0.0, 0.0, 1.18])
    dirs = rng.normal(size=(14, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    dist = rng.uniform(0.1, 0.8, size=14)
    return home + dirs * dist[:, None] * np.array([1.0, 1.0, 0.5])


def test_the_bounds_hold_against_sampling_and_are_tight(nominal: HexapodGeometry, kin: Kinematics,
                                                        points: np.ndarray) -> None:
    margins = torsion_free_margin_bounds(nominal, TILT)
    lo, up = margins(points, math.inf)
    inside = outside = 0
    for k, p in enumerate(points):
        g, slack = _oracle(kin, p)
        # the lower bound is certified: every tilt has a torsion with margin >= lo, so the least over the
        # oracle's tilts of the best over its torsions cannot fall below lo (but for the torsion step)
        assert lo[k] <= g + slack + 1e-9, (k, p, lo[k], g)
        # the upper bound is attained at a tilt the kernel evaluated: the oracle's search finds as low
        assert up[k] >= lo[k] and g <= up[k] + 0.3e-3, (k, p, up[k], g)
        # tight where the sign is decided (near the boundary); far from it a tenth of |G| is enough
        assert up[k] - lo[k] <= max(0.5e-3, 0.12 * abs(up[k])), (k, up[k], lo[k])
        inside += int(lo[k] > 0)
        outside += int(up[k] < 0)
    assert inside >= 3 and outside >= 3, (inside, outside)  # both sides of the boundary were probed


def test_the_zero_torsion_set_is_inside_and_a_torsion_widens_it(nominal: HexapodGeometry) -> None:
    """Every position the zero-torsion cone certifies (an independent bound: the tilt cone's Taylor
    cells) has G >= its margin; some positions out of the zero-torsion set are in with a torsion."""
    cone = make_tilt_cone(nominal.platform_joints, TILT, 72, 6)
    rng = np.random.default_rng(3)
    pts = np.array([0.0, 0.0, 1.18]) + rng.uniform(-1, 1, size=(400, 3)) * np.array([0.35, 0.35, 0.15])
    zt_lo, zt_up = cone_margins(nominal, cone, pts)
    lo, up = torsion_free_margin_bounds(nominal, TILT)(pts, math.inf)
    ok = zt_lo > 0
    assert ok.sum() > 20
    assert np.all(up[ok] >= zt_lo[ok] - 1e-9)
    assert np.any((zt_up < 0) & (lo > 0))  # the torsion reaches positions the zero-torsion set does not


def test_the_box_holds_every_position_some_orientation_reaches(nominal: HexapodGeometry, kin: Kinematics) -> None:
    lo, hi = torsion_free_box(nominal)
    rng = np.random.default_rng(5)
    n = 20000
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, TILT, n), rng.uniform(-SIGMA_MAX, SIGMA_MAX, n))
    p = np.array([0.0, 0.0, 1.18]) + rng.uniform(-1, 1, size=(n, 3)) * np.array([0.6, 0.6, 0.35])
    legs = kin.leg_lengths(p, r)
    ok = np.all((legs >= nominal.stroke_min) & (legs <= nominal.stroke_max), axis=1)
    assert ok.sum() > 10
    assert np.all((p[ok] >= lo) & (p[ok] <= hi))

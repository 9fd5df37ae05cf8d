"""Second-order volumes of the torsion-free workspace's boundary cells (core.workspace.torsion_free_volume)
against oracles that share none of its code: the first-order branch and bound of core.workspace.torsion_free
(exp-map tilts, Lipschitz bounds) at points, and plain sampling with the project's inverse kinematics and
T&T matrices.

Every point the method certifies inside must be reachable, every point it rules out must not be; its
bracket must lie in the first-order octree's and be narrower."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.workspace.analysis import tilt_workspace
from hexapod_ros.core.workspace.cell_volume import CORNERS
from hexapod_ros.core.workspace.torsion_free import (
    SIGMA_MAX,
    torsion_free_bounds,
    torsion_free_box,
    torsion_free_margin_bounds,
)
from hexapod_ros.core.workspace.torsion_free_volume import (
    torsion_free_cell_volume_bounds,
    torsion_free_cell_volumes,
    torsion_free_vertex_bounds,
)

TILT = math.radians(10.0)
SIDE = 0.025
N_SUB = 2


def _arrays(g: HexapodGeometry) -> tuple[np.ndarray, ...]:
    return tuple(np.ascontiguousarray(x, dtype=np.float64)
                 for x in (g.base_joints, g.platform_joints, g.stroke_min, g.stroke_max))


@pytest.fixture(scope="module")
def cells(nominal: HexapodGeometry) -> np.ndarray:
    """Cells of SIDE straddling the boundary: on rays from home, where the first-order bounds change sign."""
    a, b, lo, hi = _arrays(nominal)
    rng = np.random.default_rng(11)
    home = np.array([0.0, 0.0, 1.18])
    dirs = rng.normal(size=(7, 3)) * np.array([1.0, 1.0, 0.4])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    out = []
    for d in dirs:
        r_in, r_out = 0.0, 0.9
        for _ in range(12):  # bisection on the sign of the certified upper bound
            r = 0.5 * (r_in + r_out)
            _, up = torsion_free_bounds((home + r * d)[None], math.inf, a, b, lo, hi, TILT, SIGMA_MAX)
            r_in, r_out = (r, r_out) if up[0] > 0 else (r_in, r)
        out.append(home + r_in * d + rng.uniform(-0.3, 0.3, 3) * SIDE)  # the boundary anywhere in the cell
    return np.array(out)


def _interpolate(vertex_vals: np.ndarray, centre: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of lattice values (V,) of one cell at points (M, 3), sub-cube by sub-cube."""
    m = N_SUB + 1
    t = SIDE / N_SUB
    u = (pts - (centre - SIDE / 2)) / t
    i0 = np.clip(np.floor(u).astype(int), 0, N_SUB - 1)
    f = u - i0
    out = np.zeros(len(pts))
    for c in CORNERS.astype(int):
        w = np.prod(np.where(c == 1, f, 1.0 - f), axis=1)
        idx = ((i0[:, 0] + c[0]) * m + (i0[:, 1] + c[1])) * m + (i0[:, 2] + c[2])
        out += w * vertex_vals[idx]
    return out


def test_what_is_certified_inside_is_reachable_and_what_is_ruled_out_is_not(nominal: HexapodGeometry,
                                                                            cells: np.ndarray) -> None:
    """Pointwise: where the interpolated lower bound is >= 0 the first-order oracle's upper bound of G is
    >= 0; where the interpolated upper bound is < 0 the oracle's lower bound is < 0. Both are tight."""
    a, b, lo, hi = _arrays(nominal)
    lower, upper, evals = torsion_free_vertex_bounds(np.ascontiguousarray(cells), SIDE, N_SUB, a, b, lo, hi, TILT,
                                                     SIGMA_MAX, 0.03 * SIDE / N_SUB, 3000, 4, 64)
    assert np.all(evals > 0)
    rng = np.random.default_rng(5)
    certified_in = ruled_out = 0
    gaps = []
    for k, c in enumerate(cells):
        pts = c + rng.uniform(-0.5, 0.5, size=(40, 3)) * SIDE
        l_i = _interpolate(lower[k], c, pts)
        u_i = np.min([_interpolate(upper[k, q], c, pts) for q in range(upper.shape[1])
                      if np.all(np.isfinite(upper[k, q]))], axis=0)
        g_lo, g_up = torsion_free_bounds(np.ascontiguousarray(pts), math.inf, a, b, lo, hi, TILT, SIGMA_MAX,
                                         25, 1e-5, 2e-5, 1e-5)
        # the interpolants bound G: lower <= G <= upper, and the oracle brackets G
        assert np.all(l_i <= g_up + 1e-9), (k, np.max(l_i - g_up))
        assert np.all(u_i >= g_lo - 1e-9), (k, np.max(g_lo - u_i))
        certified_in += int(np.sum(l_i >= 0))
        ruled_out += int(np.sum(u_i < 0))
        gaps.append(u_i - l_i)
    gap = np.concatenate(gaps)
    assert certified_in > 15 and ruled_out > 15, (certified_in, ruled_out)
    # second order: a fraction of a millimetre at the boundary of 25 mm cells (first order would be ~ the cell)
    assert np.median(gap) < 1.5e-3 and np.percentile(gap, 90) < 4e-3, np.percentile(gap, [50, 90])


def test_the_vertex_bounds_hold_against_inverse_kinematics_sampling(nominal: HexapodGeometry, kin: Kinematics,
                                                                    cells: np.ndarray) -> None:
    """At lattice vertices the lower bound is below the least over sampled tilts of the best over sampled
    torsions (each pose by the project's IK), up to the torsion step's slack."""
    a, b, lo, hi = _arrays(nominal)
    sel = np.ascontiguousarray(cells[:3])
    lower, upper, _ = torsion_free_vertex_bounds(sel, SIDE, N_SUB, a, b, lo, hi, TILT, SIGMA_MAX,
                                                 0.03 * SIDE / N_SUB, 3000, 4, 64)
    sig = np.radians(np.arange(-30.0, 30.0 + 1e-9, 0.05))
    phis = np.radians(np.arange(-180.0, 180.0, 1.0))
    slack = float(np.max(np.linalg.norm(nominal.platform_joints[:, :2], axis=1))) * math.radians(0.025)
    m = N_SUB + 1
    t = SIDE / N_SUB
    for k, c in enumerate(sel):
        for v in (0, m**3 - 1, (m**3) // 2):  # two opposite corners and the centre
            i, j, kk = v // (m * m), (v // m) % m, v % m
            p = c - SIDE / 2 + t * np.array([i, j, kk])
            # the tilt that binds is at the rim (theta = TILT)
            r = tt_to_matrix(np.repeat(phis, sig.size), np.full(phis.size * sig.size, TILT), np.tile(sig, phis.size))
            legs = kin.leg_lengths(np.repeat(p[None], len(r), axis=0), r)
            marg = np.minimum(legs - nominal.stroke_min, nominal.stroke_max - legs).min(axis=1)
            g_sampled = float(marg.reshape(phis.size, sig.size).max(axis=1).min())
            assert lower[k, v] <= g_sampled + slack, (k, v, lower[k, v], g_sampled)
            # and the upper bound is not below it by more than the tilt sampling's step (1 deg of azimuth)
            best_upper = float(np.min(upper[k, :, v]))
            assert best_upper >= g_sampled - 0.3e-3, (k, v, best_upper, g_sampled)


def test_the_bracket_lies_in_the_first_order_octree_and_is_narrower(nominal: HexapodGeometry) -> None:
    """At 2 deg (seconds): the octree decides 100 mm cells with the first-order bounds, then the second-order
    volumes of their 50 mm children give a bracket inside the first-order one, at least 5 times narrower,
    that holds the zero-torsion set's volume and a Monte Carlo estimate."""
    theta = math.radians(2.0)
    ws = tilt_workspace(nominal, theta, max_levels=2, initial_side=0.1, target_relative_bracket=0.0,
                        margins=torsion_free_margin_bounds(nominal, theta), box=torsion_free_box(nominal),
                        cell_volumes=torsion_free_cell_volume_bounds(nominal, theta, n_sub=N_SUB))
    first, second = ws.levels
    f_lo, f_up = first["volume_lower_m3"], first["volume_upper_m3"]
    s_lo, s_up = ws.volume_bounds
    assert (second["volume_lower_m3"], second["volume_upper_m3"]) == (s_lo, s_up)
    assert f_lo - 1e-12 <= s_lo <= s_up <= f_up + 1e-12, (first, ws.volume_bounds)
    assert (s_up - s_lo) * 5 < f_up - f_lo, (first, ws.volume_bounds)
    assert second["side_m"] == pytest.approx(0.05)
    # the torsion-free set holds the zero-torsion set (its own certified octree with partial volumes)
    assert s_up >= tilt_workspace(nominal, theta, max_levels=2).volume_bounds[0]
    # Monte Carlo with the first-order point decisions (h = 0.1 mm) in the box of the cells that count
    cells_all = np.concatenate([ws.inside.centres, ws.boundary.centres])
    lo_b, hi_b = cells_all.min(axis=0) - 0.025, cells_all.max(axis=0) + 0.025
    rng = np.random.default_rng(2)
    n = 20000
    pts = lo_b + rng.uniform(size=(n, 3)) * (hi_b - lo_b)
    a, b, lo, hi = _arrays(nominal)
    g_lo, g_up = torsion_free_bounds(np.ascontiguousarray(pts), 1e-4, a, b, lo, hi, theta, SIGMA_MAX)
    box_vol = float(np.prod(hi_b - lo_b))
    p_in, p_maybe = float(np.mean(g_lo >= 1e-4)), float(np.mean(g_up > -1e-4))
    sigma = math.sqrt(p_maybe * (1 - p_maybe) / n) * box_vol
    assert p_maybe * box_vol >= s_lo - 4 * sigma and p_in * box_vol <= s_up + 4 * sigma, \
        (p_in * box_vol, p_maybe * box_vol, ws.volume_bounds, sigma)
    print(f"2 deg: first order at 100 mm [{f_lo:.4f}, {f_up:.4f}], second order {ws.volume_bounds}, Monte Carlo "
          f"[{p_in * box_vol:.4f}, {p_maybe * box_vol:.4f}] +- {sigma:.4f} m^3")


def test_cells_far_inside_are_full_and_far_outside_are_empty(nominal: HexapodGeometry) -> None:
    inner, outer = torsion_free_cell_volumes(nominal, TILT, np.array([[0.0, 0.0, 1.18], [0.0, 0.0, 2.3]]), SIDE)
    assert inner[0] == pytest.approx(SIDE**3) and outer[0] == pytest.approx(SIDE**3)
    assert inner[1] == 0.0 and outer[1] == 0.0

"""Torsion-free maximum tilt workspace: the positions from which every tilt of the cone is reachable
with a torsion chosen for that tilt (|sigma| <= sigma_max), as a machine that may turn its tool
about the platform normal would use it.

A tilt is the horizontal rotation vector w = theta (cos a, sin a, 0) (axis angle a = phi + 90 deg,
|w| = theta <= theta_max); the orientation is R(w, sigma) = exp([w]) Rz(sigma) (T&T: Rz(phi) Ry(theta)
Rz(sigma - phi)). With m(p, R) the stroke margin (m: the least distance of a leg length to its stroke
limits, negative outside),

    G(p) = min over |w| <= theta_max of  max over |sigma| <= sigma_max of  m(p, R(w, sigma))

and the workspace is {G >= 0}. G is 1-Lipschitz in p (each leg length is), so the octree of
`analysis.tilt_workspace` decides a cell of half-diagonal h at its centre from bounds of G there.

Bounds of G at a point (`torsion_free_bounds`, compiled):

- Torsion. Leg i is |q_i + cos(sigma) U_i + sin(sigma) V_i| with q_i = p - a_i + b_iz exp([w]) e_z and
  U_i, V_i the rotated in-plane joint vector and its quarter turn (|U_i| = |V_i| = |b_i,xy|, U_i.V_i = 0):
  its square is A_i + B_i cos(sigma) + C_i sin(sigma), and it moves by at most |b_i,xy| per radian of
  sigma. Branch and bound over sigma intervals with max over [s0, s1] <= (f(s0) + f(s1)) / 2 +
  L (s1 - s0) / 2, until every interval is within `tol` of the best torsion found: the lower value is
  a torsion that works (attained), the upper one is certified.
- Tilt. Two tilts w1, w2 give rotations at most |w1 - w2| apart (the exponential map is 1-Lipschitz
  onto SO(3)), so every leg, and the margin, move by at most |b|max |w1 - w2| for any fixed torsion.
  Branch and bound over squares of the w plane (the disk first, then quadrants): a square's lower
  bound is the lower value at its point minus |b|max times its covering radius; the upper bound of G
  is the least upper value at any point of the disk. A square is split while its bound is below both
  the cell's half-diagonal (the octree's test) and the best upper bound found (minus `tol`).

Both bounds are first order in the branch sizes, but the branches are only refined where they bind
(the tilt direction and the torsion that decide the point), so the bracket narrows to the octree's
last cell size at a cost that grows with the boundary surface, not with the orientation grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit, prange

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray

#: the torsion range of the torsion-free workspace by default, rad (30 deg either way)
SIGMA_MAX = math.radians(30.0)


@njit(cache=True, fastmath=False)
def leg_coefficients(px: float, py: float, pz: float, m: FloatArray, a: FloatArray, b: FloatArray,
                     A: FloatArray, B: FloatArray, C: FloatArray) -> None:
    """d_i(sigma)^2 = A_i + B_i cos(sigma) + C_i sin(sigma) (6,) at position p, the legs' platform joints
    rotated by the tilt matrix m (9,) (row-major) and then Rz(sigma): q_i = p - a_i + b_iz m e_z,
    U_i = m (b_ix, b_iy, 0), V_i = m (-b_iy, b_ix, 0)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]
    for i in range(6):
        bx, by, bz = b[i, 0], b[i, 1], b[i, 2]
        qx = px - a[i, 0] + bz * m02
        qy = py - a[i, 1] + bz * m12
        qz = pz - a[i, 2] + bz * m22
        ux, uy, uz = bx * m00 + by * m01, bx * m10 + by * m11, bx * m20 + by * m21
        vx, vy, vz = bx * m01 - by * m00, bx * m11 - by * m10, bx * m21 - by * m20
        A[i] = qx * qx + qy * qy + qz * qz + (bx * bx + by * by)
        B[i] = 2.0 * (qx * ux + qy * uy + qz * uz)
        C[i] = 2.0 * (qx * vx + qy * vy + qz * vz)


@njit(cache=True, fastmath=False)
def _sigma_search(px: float, py: float, pz: float, wx: float, wy: float, a: FloatArray, b: FloatArray,
                  lo: FloatArray, hi: FloatArray, sigma_max: float, n_coarse: int, tol: float,
                  min_width: float) -> tuple[float, float]:
    """(attained best margin, certified upper bound of the margin) over |sigma| <= sigma_max at the
    tilt w = (wx, wy, 0)."""
    th = math.sqrt(wx * wx + wy * wy)
    if th > 0.0:
        kx, ky = wx / th, wy / th
    else:
        kx, ky = 1.0, 0.0
    c, s = math.cos(th), math.sin(th)
    # exp([w]) (Rodrigues with k = (kx, ky, 0)), row-major
    m = np.empty(9)
    m[0], m[3], m[6] = c + (1 - c) * kx * kx, (1 - c) * kx * ky, -s * ky
    m[1], m[4], m[7] = (1 - c) * kx * ky, c + (1 - c) * ky * ky, s * kx
    m[2], m[5], m[8] = s * ky, -s * kx, c
    A = np.empty(6)
    B = np.empty(6)
    C = np.empty(6)
    leg_coefficients(px, py, pz, m, a, b, A, B, C)
    lip = 0.0
    for i in range(6):
        lip = max(lip, math.sqrt(b[i, 0] * b[i, 0] + b[i, 1] * b[i, 1]))

    def margin(sig: float) -> float:
        cs, sn = math.cos(sig), math.sin(sig)
        m = np.inf
        for i in range(6):
            d = math.sqrt(max(A[i] + B[i] * cs + C[i] * sn, 0.0))
            m = min(m, d - lo[i], hi[i] - d)
        return m

    n = max(n_coarse, 2)
    step = 2.0 * sigma_max / (n - 1) if sigma_max > 0 else 0.0
    vals = np.empty(n)
    best = -np.inf
    for k in range(n):
        vals[k] = margin(-sigma_max + k * step)
        best = max(best, vals[k])
    if sigma_max <= 0.0:
        return best, best
    upper = best
    cap = 512
    sa = np.empty(cap)
    sb = np.empty(cap)
    fa = np.empty(cap)
    fb = np.empty(cap)
    top = 0
    for k in range(n - 1):
        bound = 0.5 * (vals[k] + vals[k + 1]) + 0.5 * lip * step
        if bound <= best + tol:
            upper = max(upper, bound)
        else:
            sa[top], sb[top], fa[top], fb[top] = -sigma_max + k * step, -sigma_max + (k + 1) * step, vals[k], vals[k + 1]
            top += 1
    while top > 0:
        top -= 1
        s0, s1, f0, f1 = sa[top], sb[top], fa[top], fb[top]
        bound = 0.5 * (f0 + f1) + 0.5 * lip * (s1 - s0)
        eps = max(tol, 0.1 * abs(best))  # far from zero the margin's sign needs no precision
        if bound <= best + eps or s1 - s0 < min_width or top + 2 > cap:
            upper = max(upper, bound)
            continue
        sm = 0.5 * (s0 + s1)
        fm = margin(sm)
        best = max(best, fm)
        sa[top], sb[top], fa[top], fb[top] = s0, sm, f0, fm
        sa[top + 1], sb[top + 1], fa[top + 1], fb[top + 1] = sm, s1, fm, f1
        top += 2
    return best, max(upper, best)


@njit(cache=True, fastmath=False)
def _point_bounds(px: float, py: float, pz: float, h: float, a: FloatArray, b: FloatArray, lo: FloatArray,
                  hi: FloatArray, theta_max: float, sigma_max: float, n_coarse: int, tol: float,
                  min_radius: float, min_width: float) -> tuple[float, float]:
    """(lower, upper) bound of G at p, refined only as far as deciding G >= h or G <= -h needs."""
    lip_t = 0.0
    for i in range(6):
        lip_t = max(lip_t, math.sqrt(b[i, 0] ** 2 + b[i, 1] ** 2 + b[i, 2] ** 2))
    g_lo0, g_up = _sigma_search(px, py, pz, 0.0, 0.0, a, b, lo, hi, sigma_max, n_coarse,
                                max(tol, 0.2 * h) if h < np.inf else tol, min_width)
    # the root: the whole disk around w = 0 (radius theta_max)
    if theta_max <= 0.0:
        return g_lo0, g_up
    decide = h < np.inf
    tol_s = max(tol, 0.2 * h) if decide else tol  # the torsion's precision a decision at +-h needs
    g_low = np.inf
    root_bound = g_lo0 - lip_t * theta_max  # a lower bound over the whole disk
    if g_up <= -h or root_bound >= h:
        return root_bound, g_up
    cap = 4096
    cx = np.empty(cap)
    cy = np.empty(cap)
    half = np.empty(cap)
    top = 0
    q = 0.5 * theta_max
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            cx[top], cy[top], half[top] = sx * q, sy * q, q
            top += 1
    while top > 0:
        top -= 1
        x0, y0, hs = cx[top], cy[top], half[top]
        # the square's point in the disk (its centre, or the centre pulled onto the rim)
        rc = math.sqrt(x0 * x0 + y0 * y0)
        ex, ey = (x0, y0) if rc <= theta_max else (x0 * theta_max / rc, y0 * theta_max / rc)
        rad = 0.0
        for dx in (-hs, hs):
            for dy in (-hs, hs):
                rad = max(rad, math.sqrt((x0 + dx - ex) ** 2 + (y0 + dy - ey) ** 2))
        s_lo, s_up = _sigma_search(px, py, pz, ex, ey, a, b, lo, hi, sigma_max, n_coarse, tol_s, min_width)
        g_up = min(g_up, s_up)
        if g_up <= -h:
            return root_bound, g_up  # outside: decided (the disk's bound is the one that covers it all)
        bound = s_lo - lip_t * rad
        if decide:
            # split only where it can still decide: to certify G >= h (possible only while g_up >= h),
            # or to find a tilt with G <= -h (only in a square whose bound is below -h)
            useful = (g_up >= h and bound < h) or bound < -h
        else:
            useful = bound < h and bound < g_up - max(tol, 0.1 * abs(g_up))
        if not useful or rad < min_radius or top + 4 > cap:
            g_low = min(g_low, bound)
            continue
        q = 0.5 * hs
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                nx, ny = x0 + sx * q, y0 + sy * q
                # keep the children that meet the disk (nearest point of the square within theta_max)
                mx = max(abs(nx) - q, 0.0)
                my = max(abs(ny) - q, 0.0)
                if mx * mx + my * my <= theta_max * theta_max:
                    cx[top], cy[top], half[top] = nx, ny, q
                    top += 1
    return min(g_low, g_up), g_up


@njit(cache=True, parallel=True, fastmath=False)
def torsion_free_bounds(points: FloatArray, h: float, a: FloatArray, b: FloatArray, lo: FloatArray,
                        hi: FloatArray, theta_max: float, sigma_max: float, n_coarse: int = 25,
                        tol: float = 1e-4, min_radius: float = 2e-4, min_width: float = 1e-4
                        ) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds (N,), m, of G at points (N, 3), refined until G >= h or G <= -h is decided
    (h = inf: until within tol, or the branch limits min_radius (rad of tilt) and min_width (rad of
    torsion))."""
    n = points.shape[0]
    out_lo = np.empty(n)
    out_up = np.empty(n)
    for k in prange(n):
        out_lo[k], out_up[k] = _point_bounds(points[k, 0], points[k, 1], points[k, 2], h, a, b, lo, hi, theta_max,
                                             sigma_max, n_coarse, tol, min_radius, min_width)
    return out_lo, out_up


def torsion_free_box(geom: HexapodGeometry) -> tuple[FloatArray, FloatArray]:
    """Box (lo (3,), hi (3,)) holding every position some orientation reaches: |p - a_i| <= stroke_max_i + |b_i|
    for every leg (the level box of `level_box` would cut off positions reached only with a torsion)."""
    reach = geom.stroke_max + np.linalg.norm(geom.platform_joints, axis=1)
    lo = np.max(geom.base_joints - reach[:, None], axis=0)
    hi = np.min(geom.base_joints + reach[:, None], axis=0)
    lo[2] = max(lo[2], 0.0)
    return lo, hi


def torsion_free_margin_bounds(geom: HexapodGeometry, theta_max: float, sigma_max: float = SIGMA_MAX,
                               tol: float = 1e-4) -> Callable[[FloatArray, float], tuple[FloatArray, FloatArray]]:
    """margins(points (N, 3), h) -> (lower, upper) of G for `analysis.tilt_workspace`."""
    a = np.ascontiguousarray(geom.base_joints, dtype=np.float64)
    b = np.ascontiguousarray(geom.platform_joints, dtype=np.float64)
    lo = np.ascontiguousarray(geom.stroke_min, dtype=np.float64)
    hi = np.ascontiguousarray(geom.stroke_max, dtype=np.float64)

    reach = np.linalg.norm(b, axis=1)  # (6,) |b_i|

    def margins(points: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        pts = np.ascontiguousarray(points, dtype=np.float64)
        # every orientation gives leg i a length within |p - a_i| -+ |b_i|: an upper bound of G that
        # decides most of the box's far cells without the branch and bound
        dist = np.linalg.norm(pts[:, None, :] - a[None], axis=2)  # (N, 6)
        g_sphere = np.min(np.minimum(hi - dist + reach, dist + reach - lo), axis=1)
        m_lo = np.full(len(pts), -np.inf)
        m_up = g_sphere.copy()
        todo = np.flatnonzero((g_sphere > -h) & (pts[:, 2] > 0))
        if todo.size:
            t_lo, t_up = torsion_free_bounds(np.ascontiguousarray(pts[todo]), float(h), a, b, lo, hi, float(theta_max),
                                             float(sigma_max), 25, float(tol), 2e-4, 1e-4)
            m_lo[todo] = t_lo
            m_up[todo] = np.minimum(t_up, g_sphere[todo])
        below = pts[:, 2] <= 0
        return np.where(below, -np.inf, m_lo), np.where(below, -np.inf, m_up)

    return margins

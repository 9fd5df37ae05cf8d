"""Second-order certified volume of the torsion-free workspace inside the octree's undecided cells.

G(x) = min over tilts w (|w| <= theta_max) of F(x, w), F(x, w) = max over |sigma| <= sigma_max of
min over legs of the stroke margin m_i (see `torsion_free`). The octree decides a cell only when
|G(centre)| exceeds its half-diagonal, so its undecided shell is first order in the cell size. Here
each undecided cell gets a certified inside volume and an upper bound of the workspace volume in it,
both with errors second order in the cell size, from semiconcavity and semiconvexity.

Poses are T&T, R = Rz(phi) Ry(theta) Rz(sigma - phi) (the rotation exp([w]) Rz(sigma) of
`torsion_free` with w = theta (-sin phi, cos phi, 0)); tilts are cells of the polar rectangle
theta in [0, theta_max], phi in [-pi, pi].

Curvature along an axis. Leg i is d = |q|, q = x - a_i + R b_i. Along a direction y of the
variables z = (x, theta, phi) with sigma an affine function of z (slope k),

    d''  <= |q'|^2 / d + |q''|          -d'' <= |q''|

with, per axis, |q'| and |q''| bounded from |d(R b)/d theta| <= |b|, |d2/d theta2| <= |b|,
|d(R b)/d phi| <= theta |b| (Rz(phi) Ry(theta) Rz(-phi) has derivative [e_z, M], of norm
2 sin(theta / 2)), its second derivative <= 2 theta |b|, and |d Rz(sigma) b / d sigma| = |b_xy| = its
second derivative. So each leg's margin min(d - lo, hi - d) is semiconcave along every axis with a
constant Q_j, and so is any minimum of such functions; a maximum of the semiconvex pieces
(d - lo or hi - d alone, with constants from -d'' and d'') is semiconvex.

Inside (lower bound). For each tilt cell T, a torsion sigma_T(z) affine in position and tilt (the
best torsion at the cell's centres, with its finite-difference slopes, kept inside |sigma| <= sigma_max)
gives f_T(z) = min_i m_i(x, w, sigma_T(z)) <= F(x, w). Along axis j, f_T is Q_j-semiconcave, so over
the box (spatial sub-cube x tilt cell) it is at least the multilinear interpolant of its 32 corner
values minus sum_j s_j^2 Q_j / 8; the multilinear interpolant is at least the trilinear interpolant
in x of the minimum over the tilt corners. Hence at every lattice vertex v

    l(v) = min over tilt cells T [ min over T's corners f_T(v, w_c) - C_T ]

and G(x) >= trilinear interpolant of l over the sub-cube holding x. Tilt cells are refined (branch and
bound) where l is below the best value found minus `eps` at a vertex that can matter.

Upper bound. For a tilt w* (the worst tilts found by the inside search), G(x) <= F(x, w*). Shifting
the torsion axis with position, tau = sigma - k (x - c) (k: the best torsion's slope at w*), and
choosing on each interval of tau the leg piece (d - lo or hi - d of one leg) that is smallest at the
cell's centre, F(x, w*) <= max over intervals of that piece, a function semiconvex along every axis,
bounded at the vertices by its interval end values plus K_sigma (interval)^2 / 8. So F(x, w*) <= the
trilinear interpolant of those vertex values plus sum_j t^2 K_j / 8.

Both bounds become half-spaces per sub-cube (`cell_volume.trilinear_bound`) with closed-form volumes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit, prange

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.cell_volume import halfspace_volume, trilinear_bound
from hexapod_ros.core.workspace.torsion_free import SIGMA_MAX, leg_coefficients

#: torsion slopes kept within these bounds (rad per m, rad per rad): larger slopes only loosen C_T
K_POSITION_MAX = 8.0
K_TILT_MAX = 4.0


@njit(cache=True)
def _tilt_matrix(th: float, ph: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """M = Rz(phi) Ry(theta) Rz(-phi), row-major."""
    cp, sp = math.cos(ph), math.sin(ph)
    ct, st = math.cos(th), math.sin(th)
    # T&T with sigma = 0 (psi = -phi)
    cs, ss = cp, -sp
    return (cp * ct * cs - sp * ss, -cp * ct * ss - sp * cs, cp * st,
            sp * ct * cs + cp * ss, -sp * ct * ss + cp * cs, sp * st,
            -st * cs, st * ss, ct)


@njit(cache=True)
def _leg_coefficients(px: float, py: float, pz: float, th: float, ph: float, a: FloatArray, b: FloatArray,
                      A: FloatArray, B: FloatArray, C: FloatArray) -> None:
    """d_i(sigma)^2 = A_i + B_i cos(sigma) + C_i sin(sigma) at position p and tilt (theta, phi)."""
    m = np.empty(9)
    m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8] = _tilt_matrix(th, ph)
    leg_coefficients(px, py, pz, m, a, b, A, B, C)


@njit(cache=True)
def _margin_at(sig: float, A: FloatArray, B: FloatArray, C: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    cs, sn = math.cos(sig), math.sin(sig)
    m = np.inf
    for i in range(6):
        d = math.sqrt(max(A[i] + B[i] * cs + C[i] * sn, 0.0))
        m = min(m, d - lo[i], hi[i] - d)
    return m


@njit(cache=True)
def _best_sigma(A: FloatArray, B: FloatArray, C: FloatArray, lo: FloatArray, hi: FloatArray, s0: float, s1: float,
                n_grid: int, n_golden: int = 30) -> tuple[float, float]:
    """(value, sigma) of a maximum of the margin over [s0, s1]: a grid, then golden section around the
    best grid point (any torsion is a valid choice; this only makes the bound tight)."""
    if s1 <= s0:
        return _margin_at(s0, A, B, C, lo, hi), s0
    step = (s1 - s0) / (n_grid - 1)
    best, arg = -np.inf, s0
    for k in range(n_grid):
        s = s0 + k * step
        v = _margin_at(s, A, B, C, lo, hi)
        if v > best:
            best, arg = v, s
    lo_s, hi_s = max(s0, arg - step), min(s1, arg + step)
    g = 0.6180339887498949
    x1 = hi_s - g * (hi_s - lo_s)
    x2 = lo_s + g * (hi_s - lo_s)
    f1 = _margin_at(x1, A, B, C, lo, hi)
    f2 = _margin_at(x2, A, B, C, lo, hi)
    for _ in range(n_golden):
        if f1 < f2:
            lo_s, x1, f1 = x1, x2, f2
            x2 = lo_s + g * (hi_s - lo_s)
            f2 = _margin_at(x2, A, B, C, lo, hi)
        else:
            hi_s, x2, f2 = x2, x1, f1
            x1 = hi_s - g * (hi_s - lo_s)
            f1 = _margin_at(x1, A, B, C, lo, hi)
        if hi_s - lo_s < 1e-7:
            break
    for s, f in ((x1, f1), (x2, f2)):
        if f > best:
            best, arg = f, s
    return best, arg


@njit(cache=True)
def _sigma_near(px: float, py: float, pz: float, th: float, ph: float, s_ref: float, a: FloatArray, b: FloatArray,
                lo: FloatArray, hi: FloatArray, sigma_max: float, A: FloatArray, B: FloatArray, C: FloatArray) -> float:
    """The best torsion near s_ref (the same branch of the maximum, for finite differences)."""
    _leg_coefficients(px, py, pz, th, ph, a, b, A, B, C)
    w = 0.06
    return _best_sigma(A, B, C, lo, hi, max(-sigma_max, s_ref - w), min(sigma_max, s_ref + w), 7, 22)[1]


@njit(cache=True)
def _torsion_and_slopes(c: FloatArray, th: float, ph: float, dx: float, a: FloatArray, b: FloatArray,
                        lo: FloatArray, hi: FloatArray, sigma_max: float, A: FloatArray, B: FloatArray,
                        C: FloatArray) -> tuple[float, FloatArray]:
    """The best torsion at position c and tilt (theta, phi), and its slopes (3,) in position (rad/m, forward
    differences of dx on the same branch, within K_POSITION_MAX; 0 where the torsion is at its limit)."""
    _leg_coefficients(c[0], c[1], c[2], th, ph, a, b, A, B, C)
    _, sc = _best_sigma(A, B, C, lo, hi, -sigma_max, sigma_max, 25)
    k = np.zeros(3)
    if abs(sc) < sigma_max - 1e-9:
        for j in range(3):
            p = c.copy()
            p[j] += dx
            k[j] = (_sigma_near(p[0], p[1], p[2], th, ph, sc, a, b, lo, hi, sigma_max, A, B, C) - sc) / dx
            k[j] = min(max(k[j], -K_POSITION_MAX), K_POSITION_MAX)
    return sc, k


@njit(cache=True)
def _pose_margin(px: float, py: float, pz: float, th: float, ph: float, sig: float, a: FloatArray, b: FloatArray,
                 lo: FloatArray, hi: FloatArray) -> tuple[float, float]:
    """(least stroke margin, least leg length) at the T&T pose (theta, phi, sigma) and position p."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _tilt_matrix(th, ph)
    cs, sn = math.cos(sig), math.sin(sig)
    m = np.inf
    dmin = np.inf
    for i in range(6):
        bx = b[i, 0] * cs - b[i, 1] * sn
        by = b[i, 0] * sn + b[i, 1] * cs
        bz = b[i, 2]
        qx = px - a[i, 0] + m00 * bx + m01 * by + m02 * bz
        qy = py - a[i, 1] + m10 * bx + m11 * by + m12 * bz
        qz = pz - a[i, 2] + m20 * bx + m21 * by + m22 * bz
        d = math.sqrt(qx * qx + qy * qy + qz * qz)
        m = min(m, d - lo[i], hi[i] - d)
        dmin = min(dmin, d)
    return m, dmin


@njit(cache=True)
def _pose_margin_m(px: float, py: float, pz: float, m: FloatArray, cs: float, sn: float, a: FloatArray,
                   b: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    """Least stroke margin at position p, tilt matrix m (9,) and torsion (cos, sin)."""
    out = np.inf
    for i in range(6):
        bx = b[i, 0] * cs - b[i, 1] * sn
        by = b[i, 0] * sn + b[i, 1] * cs
        bz = b[i, 2]
        qx = px - a[i, 0] + m[0] * bx + m[1] * by + m[2] * bz
        qy = py - a[i, 1] + m[3] * bx + m[4] * by + m[5] * bz
        qz = pz - a[i, 2] + m[6] * bx + m[7] * by + m[8] * bz
        d = math.sqrt(qx * qx + qy * qy + qz * qz)
        out = min(out, d - lo[i], hi[i] - d)
    return out


@njit(cache=True)
def _cell_inside(c: FloatArray, side: float, X: FloatArray, t: float, a: FloatArray, b: FloatArray, lo: FloatArray,
                 hi: FloatArray, theta_max: float, sigma_max: float, eps: float, max_cells: int,
                 ell: FloatArray, worst: FloatArray) -> int:
    """Lower bounds ell (V,) of G at the lattice vertices X (V, 3) of one cell; worst (V, 2) receives each
    vertex's worst tilt corner (theta, phi) found. Returns the number of tilt cells evaluated."""
    nv = X.shape[0]
    bmax = 0.0
    bxy = 0.0
    for i in range(6):
        bmax = max(bmax, math.sqrt(b[i, 0] ** 2 + b[i, 1] ** 2 + b[i, 2] ** 2))
        bxy = max(bxy, math.sqrt(b[i, 0] ** 2 + b[i, 1] ** 2))
    A = np.empty(6)
    B = np.empty(6)
    C = np.empty(6)
    U = np.full(nv, np.inf)
    for v in range(nv):
        ell[v] = np.inf
    reach = t * math.sqrt(3.0)  # vertex values beyond +-reach change no sub-cube's volume much
    cap = 8192
    st0 = np.empty(cap)
    st1 = np.empty(cap)
    sp0 = np.empty(cap)
    sp1 = np.empty(cap)
    depth = np.empty(cap, dtype=np.int64)
    top = 0
    n_th, n_ph = 2, 12
    for i in range(n_th):
        for j in range(n_ph):
            st0[top], st1[top] = theta_max * i / n_th, theta_max * (i + 1) / n_th
            sp0[top], sp1[top] = -math.pi + 2 * math.pi * j / n_ph, -math.pi + 2 * math.pi * (j + 1) / n_ph
            depth[top] = 0
            top += 1
    lt = np.empty(nv)
    mats = np.empty((5, 9))
    dcs = np.empty(4)
    dsn = np.empty(4)
    n_eval = 0
    half = 0.5 * side
    head = 0  # a queue (breadth first): every vertex has an estimate U before the deeper levels
    while head != top:
        q0 = head % cap
        head += 1
        th0, th1, ph0, ph1, dep = st0[q0], st1[q0], sp0[q0], sp1[q0], depth[q0]
        n_eval += 1
        thc, phc = 0.5 * (th0 + th1), 0.5 * (ph0 + ph1)
        s_th, s_ph = th1 - th0, ph1 - ph0
        # the best torsion and its slopes in position, then in tilt (forward differences on the same branch)
        sc, kx = _torsion_and_slopes(c, thc, phc, 0.25 * t, a, b, lo, hi, sigma_max, A, B, C)
        k = np.zeros(5)
        k[:3] = kx
        if abs(sc) < sigma_max - 1e-9:
            dth = 0.25 * s_th
            k[3] = (_sigma_near(c[0], c[1], c[2], thc + dth, phc, sc, a, b, lo, hi, sigma_max, A, B, C) - sc) / dth
            dph = 0.25 * s_ph
            k[4] = (_sigma_near(c[0], c[1], c[2], thc, phc + dph, sc, a, b, lo, hi, sigma_max, A, B, C) - sc) / dph
            k[3] = min(max(k[3], -K_TILT_MAX), K_TILT_MAX)
            k[4] = min(max(k[4], -K_TILT_MAX), K_TILT_MAX)
        rng = (abs(k[0]) + abs(k[1]) + abs(k[2])) * half + abs(k[3]) * 0.5 * s_th + abs(k[4]) * 0.5 * s_ph
        if rng > 0.0 and abs(sc) + rng > sigma_max:
            scale = max(0.0, (sigma_max - abs(sc)) / rng)
            for j in range(5):
                k[j] *= scale
            rng *= scale
        # least leg length over the box, from the centre pose and the Lipschitz bounds
        _, d_c = _pose_margin(c[0], c[1], c[2], thc, phc, sc, a, b, lo, hi)
        d_low = d_c - (half * math.sqrt(3.0) + bmax * (0.5 * s_th + th1 * 0.5 * s_ph) + bxy * rng)
        cost_x = 0.0  # the spatial part: refining tilts cannot reduce it
        if d_low <= 0.05:
            cost = np.inf
        else:
            q_x = 0.0
            for j in range(3):
                q_x += (1.0 + bxy * abs(k[j])) ** 2 / d_low + bxy * k[j] ** 2
            kt, kp = abs(k[3]), abs(k[4])
            q_th = (bmax + bxy * kt) ** 2 / d_low + bmax + 2.0 * bxy * kt + bxy * kt * kt
            q_ph = (th1 * bmax + bxy * kp) ** 2 / d_low + 2.0 * th1 * bmax + 2.0 * th1 * bxy * kp + bxy * kp * kp
            cost_x = t * t * q_x / 8.0
            cost = cost_x + (s_th * s_th * q_th + s_ph * s_ph * q_ph) / 8.0
        # refining the tilt cell can only remove its tilt curvature term (and improve the torsion's fit
        # to the tilt): below a quarter of eps it is not worth another level
        # the four tilt corners' matrices, their torsion offsets (cos, sin), and the outer edge's middle
        q = 0
        for thj in (th0, th1):
            for phj in (ph0, ph1):
                tm_ = _tilt_matrix(thj, phj)
                for e in range(9):
                    mats[q, e] = tm_[e]
                dsg = k[3] * (thj - thc) + k[4] * (phj - phc)
                dcs[q], dsn[q] = math.cos(dsg), math.sin(dsg)
                q += 1
        tm_ = _tilt_matrix(th1, phc)
        for e in range(9):
            mats[4, e] = tm_[e]
        for v in range(nv):
            r = np.inf
            ox = X[v, 0] - c[0]
            oy = X[v, 1] - c[1]
            oz = X[v, 2] - c[2]
            base = sc + k[0] * ox + k[1] * oy + k[2] * oz
            cb, sb = math.cos(base), math.sin(base)
            for q in range(4):
                f = _pose_margin_m(X[v, 0], X[v, 1], X[v, 2], mats[q], cb * dcs[q] - sb * dsn[q],
                                   sb * dcs[q] + cb * dsn[q], a, b, lo, hi)
                r = min(r, f)
            lt[v] = r - cost
            # an estimate of G(v) from above for the refinement test: the best torsion near the affine
            # one at the middle of the cell's outer edge (the largest tilt, where G usually binds;
            # F(v, w) >= G(v) for every tilt w when it is the global best). It is about r or more, so
            # it is skipped where r cannot lower the estimate or the vertex is far inside
            if r >= U[v] or r > 2.0 * reach:
                continue
            s_e = base + k[3] * (th1 - thc)
            leg_coefficients(X[v, 0], X[v, 1], X[v, 2], mats[4], a, b, A, B, C)
            f_c, _ = _best_sigma(A, B, C, lo, hi, max(-sigma_max, s_e - 0.04), min(sigma_max, s_e + 0.04), 5, 6)
            if f_c < U[v]:
                U[v] = f_c
                worst[v, 0], worst[v, 1] = th1, phc
        useful = False
        if cost - cost_x > 0.25 * eps:
            for v in range(nv):
                if U[v] > -reach and lt[v] + cost_x < min(U[v], reach) - eps:
                    useful = True
                    break
        if useful and dep < 14 and top - head + 4 <= cap and n_eval < max_cells:
            tm, pm = thc, phc
            for (a0, a1) in ((th0, tm), (tm, th1)):
                for (b0, b1) in ((ph0, pm), (pm, ph1)):
                    q1 = top % cap
                    st0[q1], st1[q1], sp0[q1], sp1[q1], depth[q1] = a0, a1, b0, b1, dep + 1
                    top += 1
        else:
            for v in range(nv):
                ell[v] = min(ell[v], lt[v])
    return n_eval


@njit(cache=True)
def _cell_upper(c: FloatArray, side: float, X: FloatArray, t: float, th: float, ph: float, a: FloatArray,
                b: FloatArray, lo: FloatArray, hi: FloatArray, sigma_max: float, n_tau: int, out: FloatArray) -> None:
    """Upper bounds out (V,) at the lattice vertices of a function >= F(x, w*) that is semiconvex along
    the axes, with the interpolation allowance t^2 sum_j K_j / 8 already added."""
    nv = X.shape[0]
    bxy = 0.0
    for i in range(6):
        bxy = max(bxy, math.sqrt(b[i, 0] ** 2 + b[i, 1] ** 2))
    A = np.empty(6)
    B = np.empty(6)
    C = np.empty(6)
    sc, k = _torsion_and_slopes(c, th, ph, 0.25 * t, a, b, lo, hi, sigma_max, A, B, C)
    ext = (abs(k[0]) + abs(k[1]) + abs(k[2])) * 0.5 * side
    dt = (2.0 * (sigma_max + ext)) / (n_tau - 1)
    # a node at the best torsion of the centre: there the smallest piece changes (a crossing of two legs'
    # margins), and an interval across it would lose the piece's slope times its width
    t0 = sc - math.ceil((sc + sigma_max + ext) / dt) * dt
    # the leg piece kept on each tau interval: the smallest at the cell's centre, interval midpoint
    _leg_coefficients(c[0], c[1], c[2], th, ph, a, b, A, B, C)
    leg = np.empty(n_tau, dtype=np.int64)
    upper_piece = np.empty(n_tau, dtype=np.bool_)
    for q in range(n_tau):
        s = t0 + (q + 0.5) * dt
        cs, sn = math.cos(s), math.sin(s)
        best = np.inf
        for i in range(6):
            d = math.sqrt(max(A[i] + B[i] * cs + C[i] * sn, 0.0))
            if d - lo[i] < best:
                best, leg[q], upper_piece[q] = d - lo[i], i, False
            if hi[i] - d < best:
                best, leg[q], upper_piece[q] = hi[i] - d, i, True
    d_min = np.inf
    for v in range(nv):
        _leg_coefficients(X[v, 0], X[v, 1], X[v, 2], th, ph, a, b, A, B, C)
        shift = k[0] * (X[v, 0] - c[0]) + k[1] * (X[v, 1] - c[1]) + k[2] * (X[v, 2] - c[2])
        prev = np.empty(6)
        best = -np.inf
        g0 = -np.inf
        # interval end values: evaluate each end once per leg used
        for q in range(n_tau + 1):
            s = t0 + q * dt + shift
            cs, sn = math.cos(s), math.sin(s)
            for i in range(6):
                prev[i] = math.sqrt(max(A[i] + B[i] * cs + C[i] * sn, 0.0))
            if q > 0:
                i = leg[q - 1]
                g1 = hi[i] - prev[i] if upper_piece[q - 1] else prev[i] - lo[i]
                g = max(g0, g1)
                if g > best:
                    best = g
                d_min = min(d_min, prev[i])
            if q < n_tau:
                i = leg[q]
                g0 = hi[i] - prev[i] if upper_piece[q] else prev[i] - lo[i]
                d_min = min(d_min, prev[i])
        out[v] = best
    d_low = d_min - 0.5 * t * math.sqrt(3.0) * (1.0 + bxy * (abs(k[0]) + abs(k[1]) + abs(k[2]))) - bxy * 0.5 * dt
    if d_low <= 0.05:
        for v in range(nv):
            out[v] = np.inf
        return
    k_sigma = bxy * bxy / d_low + bxy
    k_x = 0.0
    for j in range(3):
        k_x += (1.0 + bxy * abs(k[j])) ** 2 / d_low + bxy * k[j] ** 2
    allowance = k_sigma * dt * dt / 8.0 + t * t * k_x / 8.0
    for v in range(nv):
        out[v] += allowance


@njit(cache=True, parallel=True)
def torsion_free_vertex_bounds(centres: FloatArray, side: float, n_sub: int, a: FloatArray, b: FloatArray,
                               lo: FloatArray, hi: FloatArray, theta_max: float, sigma_max: float, eps: float,
                               max_cells: int, n_cand: int, n_tau: int
                               ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per cell (N, 3) of one side: lower bounds of G at the (n_sub + 1)^3 lattice vertices (N, V),
    upper bounds from up to n_cand worst tilts (N, n_cand, V) (inf where unused), and the number of
    tilt cells evaluated (N,)."""
    n = centres.shape[0]
    m = n_sub + 1
    nv = m * m * m
    t = side / n_sub
    lower = np.empty((n, nv))
    upper = np.full((n, n_cand, nv), np.inf)
    evals = np.empty(n)
    for e in prange(n):
        c = centres[e].copy()
        X = np.empty((nv, 3))
        for i in range(m):
            for j in range(m):
                for k in range(m):
                    v = (i * m + j) * m + k
                    X[v, 0] = c[0] - 0.5 * side + i * t
                    X[v, 1] = c[1] - 0.5 * side + j * t
                    X[v, 2] = c[2] - 0.5 * side + k * t
        ell = np.empty(nv)
        worst = np.zeros((nv, 2))
        evals[e] = _cell_inside(c, side, X, t, a, b, lo, hi, theta_max, sigma_max, eps, max_cells, ell, worst)
        lower[e] = ell
        # candidate tilts for the upper bound: the worst tilts of the cell's corner vertices, distinct
        cand = np.zeros((n_cand, 2))
        nc = 0
        for ci in (0, m - 1):
            for cj in (0, m - 1):
                for ck in (0, m - 1):
                    v = (ci * m + cj) * m + ck
                    wx = worst[v, 0] * math.cos(worst[v, 1])
                    wy = worst[v, 0] * math.sin(worst[v, 1])
                    new = True
                    for q in range(nc):
                        ux = cand[q, 0] * math.cos(cand[q, 1])
                        uy = cand[q, 0] * math.sin(cand[q, 1])
                        if (wx - ux) ** 2 + (wy - uy) ** 2 < 1e-4:
                            new = False
                    if new and nc < n_cand:
                        cand[nc, 0], cand[nc, 1] = worst[v, 0], worst[v, 1]
                        nc += 1
        out = np.empty(nv)
        for q in range(nc):
            _cell_upper(c, side, X, t, cand[q, 0], cand[q, 1], a, b, lo, hi, sigma_max, n_tau, out)
            upper[e, q] = out
    return lower, upper, evals


def _sub_cube_corners(n_sub: int) -> tuple[np.ndarray, FloatArray]:
    """Lattice indices (S, 8) of each sub-cube's corners in CORNERS order, and the sub-cube origins (S, 3)
    in lattice steps."""
    m = n_sub + 1
    idx = []
    org = []
    for i in range(n_sub):
        for j in range(n_sub):
            for k in range(n_sub):
                idx.append([((i + di) * m + (j + dj)) * m + (k + dk)
                            for di in (0, 1) for dj in (0, 1) for dk in (0, 1)])
                org.append([i, j, k])
    return np.array(idx, dtype=np.int64), np.array(org, dtype=np.float64)


def torsion_free_cell_volumes(geom: HexapodGeometry, theta_max: float, centres: FloatArray, side: float, *,
                              sigma_max: float = SIGMA_MAX, n_sub: int = 2, eps: float | None = None,
                              max_tilt_cells: int = 3000, n_cand: int = 4, n_tau: int = 64
                              ) -> tuple[FloatArray, FloatArray]:
    """(certified inside volume (N,), upper bound of the workspace volume (N,)) in cubes (N, 3) of one
    side, m^3, each from n_sub^3 sub-cubes."""
    n = len(centres)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    t = side / n_sub
    eps_v = 0.03 * t if eps is None else eps
    a = np.ascontiguousarray(geom.base_joints, dtype=np.float64)
    b = np.ascontiguousarray(geom.platform_joints, dtype=np.float64)
    lo = np.ascontiguousarray(geom.stroke_min, dtype=np.float64)
    hi = np.ascontiguousarray(geom.stroke_max, dtype=np.float64)
    lower, upper, _ = torsion_free_vertex_bounds(np.ascontiguousarray(centres, dtype=np.float64), float(side),
                                                 int(n_sub), a, b, lo, hi, float(theta_max), float(sigma_max),
                                                 float(eps_v), int(max_tilt_cells), int(n_cand), int(n_tau))
    idx, org = _sub_cube_corners(n_sub)
    s = len(idx)
    # inside: the trilinear interpolant of the lower bounds is >= g.y + c0 on each sub-cube
    # z <= 0 is outside by definition: credit only sub-cubes above the base plane
    sub_lo_z = (centres[:, None, 2] - side / 2 + org[None, :, 2] * t).reshape(-1)
    inner = _sub_cube_volumes(lower[:, idx].reshape(-1, 8), t, upper=False, usable=sub_lo_z >= 0.0)
    inner = inner.reshape(n, s).sum(axis=1)
    outer_all = np.full((n, s), t**3)
    for q in range(upper.shape[1]):
        vol = _sub_cube_volumes(upper[:, q][:, idx].reshape(-1, 8), t, upper=True, usable=None).reshape(n, s)
        outer_all = np.minimum(outer_all, vol)
    outer = outer_all.sum(axis=1)
    return inner, np.maximum(outer, inner)


def _sub_cube_volumes(vals: FloatArray, t: float, *, upper: bool, usable: np.ndarray | None) -> FloatArray:
    """Volume of {f >= 0} in sub-cubes of side t from bounds of f at their corners (M, 8): certified below
    (upper=False: vals bound f from below through a trilinear interpolant) or above (upper=True).
    Non-finite corner values give 0 (below) or t^3 (above); so do sub-cubes not usable."""
    out = np.full(len(vals), t**3 if upper else 0.0)
    ok = np.all(np.isfinite(vals), axis=1)
    if usable is not None:
        ok &= usable
    rows = np.flatnonzero(ok)
    if rows.size:
        g, c0 = trilinear_bound(vals[rows], t, upper=upper)
        flat = np.linalg.norm(g, axis=1) < 1e-12  # a constant bound: all or nothing
        vol = np.where(c0 >= 0.0, t**3, 0.0)
        tilted = np.flatnonzero(~flat)
        if tilted.size:
            # {g.y + c0 >= 0} = {-g.y <= c0}
            vol[tilted] = halfspace_volume(-g[tilted], c0[tilted], t, outer=upper)
        out[rows] = vol
    return out


def torsion_free_cell_volume_bounds(geom: HexapodGeometry, theta_max: float, sigma_max: float = SIGMA_MAX,
                                    n_sub: int = 2) -> Callable[[FloatArray, float], tuple[FloatArray, FloatArray]]:
    """cell_volumes(centres, side) -> (inside, upper) for `analysis.tilt_workspace`."""

    def cell_volumes(centres: FloatArray, side: float) -> tuple[FloatArray, FloatArray]:
        return torsion_free_cell_volumes(geom, theta_max, centres, side, sigma_max=sigma_max, n_sub=n_sub)

    return cell_volumes


def warm_up() -> None:
    """Compile (or load from numba's cache) the torsion-free workspace's kernels (this module's and
    `torsion_free`'s) on a small regular hexapod: `make setup` calls this, so that the first
    `hexapod workspace --torsion-free` does not pay the compile time."""
    from hexapod_ros.core.workspace.torsion_free import torsion_free_bounds

    z6 = np.zeros(6)
    ang = np.radians([0.0, 60.0, 120.0, 180.0, 240.0, 300.0]) + 0.2 * np.array([1, -1, 1, -1, 1, -1])
    a = np.ascontiguousarray(np.column_stack([np.cos(ang), np.sin(ang), z6]))
    b = np.ascontiguousarray(np.column_stack([0.6 * np.cos(ang + 0.5), 0.6 * np.sin(ang + 0.5), z6]))
    lo, hi = z6 + 0.9, z6 + 1.4
    pts = np.array([[0.0, 0.0, 1.1], [0.2, 0.0, 1.0]])
    theta = math.radians(5.0)
    torsion_free_bounds(pts, 0.01, a, b, lo, hi, theta, SIGMA_MAX)  # with the defaults, and with every argument
    torsion_free_bounds(pts, 0.01, a, b, lo, hi, theta, SIGMA_MAX, 25, 1e-4, 2e-4, 1e-4)
    torsion_free_vertex_bounds(pts, 0.02, 2, a, b, lo, hi, theta, SIGMA_MAX, 3e-4, 50, 2, 16)

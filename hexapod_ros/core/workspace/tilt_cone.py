"""Certified extremes of leg lengths over a cone of tilts (the orientation set of the maximum tilt
workspace, paper §2.4: every azimuth, tilt 0..theta_max, torsion 0).

With sigma = 0 the platform is tilted by theta about the horizontal axis k(alpha) = (cos a, sin a, 0),
alpha = phi + 90 deg. Leg i at position p has length |q + v| with q = p - a_i and v = R b_i, so

    |q + v|^2 = |q|^2 + |b_i|^2 + 2 q.v(alpha, theta)

and the longest / shortest leg over the cone come from the largest / smallest value of the linear
function f = q.v over the 2-D patch of vectors v(alpha, theta) = R(k(alpha), theta) b_i.

The (alpha, theta) domain [0, 2 pi) x [0, theta_max] is tiled by Na x Nt cells with samples at their
centres. The sampled extremes are attained orientations (a *superset* test: outer bound of the
workspace). For an inner bound, each cell is bounded by Taylor's theorem at its sample s:

    f(s + d) <= f(s) + |f_a| da + |f_t| dt + |q| (K_aa da^2 + 2 K_at da dt + K_tt dt^2) / 2

with K bounds of the second derivatives of v over the whole domain (derived in `_curvature_bounds`).
Near the extremum the first-order term is small or exact, so the slack is second order in the cell
size, which keeps the certified bracket tight with a few thousand samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.types import FloatArray


def tilt_rotation(alpha: FloatArray, theta: FloatArray) -> FloatArray:
    """Rotations (N, 3, 3) by theta about the horizontal axis at angle alpha (Rodrigues)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    k = np.stack([ca, sa, np.zeros_like(ca)], axis=-1)
    kx = np.zeros((*alpha.shape, 3, 3))
    kx[..., 0, 2], kx[..., 1, 2] = sa, -ca
    kx[..., 2, 0], kx[..., 2, 1] = -sa, ca
    kk = k[..., :, None] * k[..., None, :]
    eye = np.eye(3)
    r: FloatArray = ct[..., None, None] * eye + st[..., None, None] * kx + (1 - ct)[..., None, None] * kk
    return r


def tilt_to_tt(alpha: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """T&T angles (phi, theta, sigma = 0) of a tilt about the horizontal axis at alpha."""
    return alpha - np.pi / 2, theta, np.zeros_like(theta)


@dataclass(frozen=True)
class TiltCone:
    """Cell-centred samples of the tilt cone and, per leg, v = R b_i with its derivatives.

    Attributes:
        theta_max: largest tilt, rad.
        alpha: (S,) sample axis angles; theta: (S,) sample tilts.
        half_alpha, half_theta: half-widths of the cells, rad.
        theta_minus, theta_plus: (S,) extent of each sample's cell below / above its tilt, rad.
        v, v_a, v_t: (6, S, 3) R b_i and its partial derivatives in alpha and theta.
        k2: (6,) |q| multiplier of the second-order remainder per leg (m): the remainder of cell
            Taylor bounds is |q| * k2[i].
    """

    theta_max: float
    alpha: FloatArray
    theta: FloatArray
    half_alpha: float
    half_theta: float
    theta_minus: FloatArray
    theta_plus: FloatArray
    v: FloatArray
    v_a: FloatArray
    v_t: FloatArray
    k2: FloatArray

    @property
    def rotations(self) -> FloatArray:
        """(S, 3, 3) sample rotations."""
        return tilt_rotation(self.alpha, self.theta)

    @property
    def covering_angle(self) -> float:
        """Every rotation of the cone is within this rotation angle (rad) of a sample.

        d(R(k, t), R(k', t')) <= |t - t'| + t' |a - a'| (triangle inequality through R(k, t')).
        """
        return float(self.half_theta + (self.theta_max) * self.half_alpha)


def make_tilt_cone(platform_joints: FloatArray, theta_max: float, n_alpha: int, n_theta: int) -> TiltCone:
    """Sample the cone theta in [0, theta_max], alpha in [0, 2 pi).

    alpha: n_alpha cell centres (periodic, half-width pi / n_alpha). theta: n_theta + 1 nodes
    0, theta_max / n_theta, ..., theta_max, each owning [theta_k - h, theta_k + h] clipped to
    [0, theta_max] (h = theta_max / (2 n_theta)); the end nodes own half cells, so the extreme
    tilt itself is sampled and the Taylor bound is one-sided there.
    """
    if not np.isfinite(theta_max) or not 0.0 <= theta_max < np.pi / 2:
        raise WorkspaceError(f"theta_max must be in [0, 90) deg, got {np.degrees(theta_max)} deg")
    if n_alpha < 1 or n_theta < 1:
        raise WorkspaceError(f"n_alpha and n_theta must be >= 1, got {n_alpha}, {n_theta}")
    da = np.pi / n_alpha
    a = (np.arange(n_alpha) + 0.5) * 2 * da
    dt = theta_max / (2 * n_theta)
    t = np.linspace(0.0, theta_max, n_theta + 1)
    if theta_max == 0.0:  # a single orientation
        a, t, da = a[:1], t[:1], 0.0
    aa, tt = (x.ravel() for x in np.meshgrid(a, t, indexing="ij"))
    d_minus = np.where(tt <= 0.0, 0.0, dt)
    d_plus = np.where(tt >= theta_max, 0.0, dt)
    b = np.asarray(platform_joints, dtype=np.float64)
    k = np.stack([np.cos(aa), np.sin(aa), np.zeros_like(aa)], axis=1)  # (S, 3)
    kp = np.stack([-np.sin(aa), np.cos(aa), np.zeros_like(aa)], axis=1)  # dk/dalpha
    ct, st = np.cos(tt)[:, None], np.sin(tt)[:, None]
    v = np.empty((6, aa.size, 3))
    va = np.empty_like(v)
    vt = np.empty_like(v)
    for i in range(6):
        bi = b[i]
        kxb = np.cross(k, bi)
        kpxb = np.cross(kp, bi)
        kb = (k @ bi)[:, None]
        kpb = (kp @ bi)[:, None]
        v[i] = bi * ct + kxb * st + k * kb * (1 - ct)
        vt[i] = -bi * st + kxb * ct + k * kb * st
        va[i] = kpxb * st + (kp * kb + k * kpb) * (1 - ct)
    nb = np.linalg.norm(b, axis=1)
    k_aa, k_at, k_tt = _curvature_bounds(nb, theta_max)
    k2 = 0.5 * (k_aa * da**2 + 2 * k_at * da * dt + k_tt * dt**2)
    return TiltCone(theta_max, aa, tt, da, dt, d_minus, d_plus, v, va, vt, k2)


def _curvature_bounds(nb: FloatArray, theta_max: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bounds on |d2v/da2|, |d2v/da dt|, |d2v/dt2| over the cone, per leg (|b_i| = nb).

    v = b c + (k x b) s + k (k.b)(1 - c), c = cos t, s = sin t, k(a) horizontal unit, k' = dk/da, k'' = -k.
    v_tt = -(b - k (k.b)) c - (k x b) s                        -> |b| (1 + sin t_max)
    v_at = (k' x b) c + (k' (k.b) + k (k'.b)) s                -> |b| (1 + 2 sin t_max)
    v_aa = -(k x b) s + (2 k' (k'.b) - 2 k (k.b))(1 - c)       -> |b| (sin t_max + 4 (1 - cos t_max))
    """
    s, c = np.sin(theta_max), np.cos(theta_max)
    return nb * (s + 4 * (1 - c)), nb * (1 + 2 * s), nb * (1 + s)


def leg_length_extremes(
    cone: TiltCone, base_joints: FloatArray, points: FloatArray, chunk: int = 0
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Extremes of each leg's length over the cone at points (N, 3).

    Returns (dmin_sampled, dmax_sampled, dmin_lower, dmax_upper), each (N, 6), m:
    sampled extremes are attained at sample orientations; the certified bounds satisfy
    dmin_lower <= min over the cone <= dmin_sampled and dmax_sampled <= max over the cone <= dmax_upper.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty((4, pts.shape[0], 6))
    for i in range(6):
        out[:, :, i] = leg_extremes(cone, i, base_joints[i], pts, chunk)
    return out[0], out[1], out[2], out[3]


def leg_extremes(cone: TiltCone, leg: int, base_joint: FloatArray, points: FloatArray, chunk: int = 0,
                 arg: FloatArray | None = None, samples: NDArray[np.int64] | None = None) -> FloatArray:
    """(4, N) = dmin_sampled, dmax_sampled, dmin_lower, dmax_upper of one leg at points (N, 3), m.

    arg: optional (2, N) output, filled with the sample indices of the sampled min and max.
    samples: evaluate only these samples (the bounds then hold over the union of their cells).
    """
    n = points.shape[0]
    sel = np.arange(cone.alpha.size) if samples is None else samples
    s = sel.size
    chunk = chunk or max(1, 2_000_000 // (3 * s))
    out = np.empty((4, n))
    nb2 = float(cone.v[leg, 0] @ cone.v[leg, 0])  # |b_i|^2
    vt = np.concatenate([cone.v[leg][sel], cone.v_a[leg][sel], cone.v_t[leg][sel]], axis=0).T  # (3, 3S)
    tplus, tminus = cone.theta_plus[sel], cone.theta_minus[sel]
    for st in range(0, n, chunk):
        e = min(st + chunk, n)
        q = points[st:e] - base_joint
        qn2 = np.einsum("ij,ij->i", q, q)
        qn = np.sqrt(qn2)
        prod = q @ vt  # (m, 3S)
        f = prod[:, :s]
        sa = np.abs(prod[:, s : 2 * s]) * cone.half_alpha
        ft = prod[:, 2 * s :]
        # first-order change over the (one-sided at the ends) theta extent of each cell
        t_up = np.maximum(ft * tplus, -ft * tminus)
        t_dn = np.minimum(ft * tplus, -ft * tminus)
        rem = qn * cone.k2[leg]
        up = (f + sa + t_up).max(axis=1) + rem
        lo = (f - sa + t_dn).min(axis=1) - rem
        base = qn2 + nb2
        out[0, st:e] = np.sqrt(np.maximum(base + 2 * f.min(axis=1), 0.0))
        out[1, st:e] = np.sqrt(base + 2 * f.max(axis=1))
        if arg is not None:
            arg[0, st:e] = sel[f.argmin(axis=1)]
            arg[1, st:e] = sel[f.argmax(axis=1)]
        out[2, st:e] = np.sqrt(np.maximum(base + 2 * lo, 0.0))
        out[3, st:e] = np.sqrt(base + 2 * up)
    return out


@dataclass(frozen=True)
class NestedCone:
    """A coarse and a fine sampling of the same cone, with the fine samples grouped by coarse cell.

    groups: (S_coarse, G) indices of the fine samples whose cells meet each coarse cell (padded
    by repeating the first); every point of a coarse cell lies in the cell of some sample of its group.
    """

    coarse: TiltCone
    fine: TiltCone
    groups: NDArray[np.int64]


def make_nested_cone(platform_joints: FloatArray, theta_max: float, coarse: tuple[int, int] = (36, 2),
                     fine: tuple[int, int] = (360, 16)) -> NestedCone:
    if fine[0] % coarse[0] or fine[1] % coarse[1]:
        raise WorkspaceError(f"fine grid {fine} must refine the coarse grid {coarse}")
    c = make_tilt_cone(platform_joints, theta_max, *coarse)
    f = make_tilt_cone(platform_joints, theta_max, *fine)
    if theta_max == 0.0:  # one orientation in both grids
        return NestedCone(c, f, np.zeros((1, 1), dtype=np.int64))
    tol = 1e-12
    ca_lo, ca_hi = c.alpha - c.half_alpha, c.alpha + c.half_alpha
    ct_lo, ct_hi = c.theta - c.theta_minus, c.theta + c.theta_plus
    fa_lo, fa_hi = f.alpha - f.half_alpha, f.alpha + f.half_alpha
    ft_lo, ft_hi = f.theta - f.theta_minus, f.theta + f.theta_plus
    meet = ((fa_lo[None] < ca_hi[:, None] - tol) & (fa_hi[None] > ca_lo[:, None] + tol)
            & (ft_lo[None] <= ct_hi[:, None] + tol) & (ft_hi[None] >= ct_lo[:, None] - tol))
    g = int(meet.sum(axis=1).max())
    groups = np.empty((c.alpha.size, g), dtype=np.int64)
    for j in range(c.alpha.size):
        idx = np.flatnonzero(meet[j])
        groups[j] = np.concatenate([idx, np.full(g - idx.size, idx[0])])
    return NestedCone(c, f, groups)


def _sample_bounds(cone: TiltCone, leg: int, q: FloatArray, v: FloatArray, va: FloatArray, vt: FloatArray,
                   tminus: FloatArray, tplus: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """f = q.v, and upper / lower Taylor bounds over each sample's cell; v etc. (m, K, 3) or (K, 3)."""
    if v.ndim == 2:
        f = q @ v.T
        fa = np.abs(q @ va.T) * cone.half_alpha
        ft = q @ vt.T
    else:
        f = np.einsum("mk,mjk->mj", q, v)
        fa = np.abs(np.einsum("mk,mjk->mj", q, va)) * cone.half_alpha
        ft = np.einsum("mk,mjk->mj", q, vt)
    rem = (np.sqrt(np.einsum("ij,ij->i", q, q)) * cone.k2[leg])[:, None]
    up = f + fa + np.maximum(ft * tplus, -ft * tminus) + rem
    lo = f - fa + np.minimum(ft * tplus, -ft * tminus) - rem
    return f, up, lo


def leg_extremes_nested(nc: NestedCone, leg: int, base_joint: FloatArray, points: FloatArray, block: int = 128,
                        arg: FloatArray | None = None) -> FloatArray:
    """leg_extremes with the fine cone's accuracy at a fraction of its cost (branch and bound).

    Only coarse cells whose Taylor bound reaches the best sampled value can hold the maximum
    (likewise the minimum). Points are taken in blocks of neighbours (octree order keeps them
    close); per block, the fine samples of every candidate coarse cell of any point are evaluated
    together as one dense product. The bounds are those of the fine grid over those cells.
    """
    c, f = nc.coarse, nc.fine
    n = points.shape[0]
    out = np.empty((4, n))
    q = points - base_joint
    fc, upc, loc = _sample_bounds(c, leg, q, c.v[leg], c.v_a[leg], c.v_t[leg], c.theta_minus, c.theta_plus)
    cand = (upc >= fc.max(axis=1, keepdims=True)) | (loc <= fc.min(axis=1, keepdims=True))
    a2 = np.empty((2, min(block, n))) if arg is not None else None
    for st in range(0, n, block):
        e = min(st + block, n)
        patches = np.flatnonzero(cand[st:e].any(axis=0))
        idx = np.unique(nc.groups[patches])
        sub = a2[:, : e - st] if a2 is not None else None
        out[:, st:e] = leg_extremes(f, leg, base_joint, points[st:e], arg=sub, samples=idx)
        if arg is not None and sub is not None:
            arg[:, st:e] = sub
    # the coarse samples are attained orientations too
    nb2 = float(c.v[leg, 0] @ c.v[leg, 0])
    base = np.einsum("ij,ij->i", q, q) + nb2
    out[0] = np.minimum(out[0], np.sqrt(np.maximum(base + 2 * fc.min(axis=1), 0.0)))
    out[1] = np.maximum(out[1], np.sqrt(base + 2 * fc.max(axis=1)))
    return out

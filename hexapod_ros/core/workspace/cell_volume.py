"""Certified inside / outside volume of the maximum tilt workspace within undecided octree cells.

For one leg, d_R(x) = |x - c(R)| over the orientations R of the cone.
  * dmax(x) = max_R d_R(x) is convex (a max of convex functions), so inside a cube it is below the
    trilinear interpolant of its vertex values (trilinear weights are a convex combination that
    reproduces x); the vertex values are bounded above by the certified dmax_upper.
  * d_R(x)^2 = sum_k w_k d_R(v_k)^2 - sum_k w_k |v_k - x|^2 exactly (a quadratic with Hessian 2I),
    and sum_k w_k |v_k - x|^2 <= 3 s^2 / 4, so dmin(x)^2 >= trilinear(dmin_lower(v)^2) - 3 s^2 / 4.
  * Outside cuts: dmax(x) >= d_R*(c) + u*.(x - c) (support plane of the convex d_R* at the centre,
    R* the sampled maximiser); dmin(x) <= d_R0(x) <= d_R0(c) + u0.(x - c) + h^2 / (2 d_R0(c)).
A trilinear function is bounded by its linear part plus the sum of |cross coefficients|, so every
test becomes a half-space, whose volume in the cube has a closed form. Per cell:
inside >= s^3 - sum_j vol(cube outside inner half-space j), outside bound: <= min_j vol(cube in outer
half-space j). Summed over cells, these replace the whole-cell [0, s^3] of undecided cells.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.tilt_cone import NestedCone, leg_extremes, leg_extremes_nested

CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)  # (8, 3)


def halfspace_volume(a: FloatArray, b: FloatArray, s: float, *, outer: bool) -> FloatArray:
    """Volume of {x in [0, s]^3 : a.x <= b} for rows a (N, 3), b (N,).

    Closed form (inclusion-exclusion over the vertices) after flipping axes so that a >= 0. Tiny
    coefficients are raised to eps |a| and b shifted so the result stays a certified lower bound
    (outer=False) or upper bound (outer=True) of the true volume.
    """
    a = np.array(a, dtype=np.float64)
    b = np.array(b, dtype=np.float64)
    neg = a < 0
    b = b - np.sum(np.where(neg, a, 0.0), axis=1) * s  # x -> s - x on flipped axes
    a = np.abs(a)
    eps = 1e-4 * np.maximum(np.linalg.norm(a, axis=1), 1e-300)
    small = a < eps[:, None]
    a = np.where(small, eps[:, None], a)
    # a'.x >= a.x on the cube: {a'.x <= b} is inside {a.x <= b}; for an upper bound widen b
    b = b + (np.sum(np.where(small, eps[:, None], 0.0), axis=1) * s if outer else 0.0)
    tot = np.zeros(len(b))
    for v in CORNERS:
        sign = -1.0 if int(v.sum()) % 2 else 1.0
        tot += sign * np.maximum(0.0, b - s * (a @ v)) ** 3
    vol = tot / (6.0 * a[:, 0] * a[:, 1] * a[:, 2])
    out: FloatArray = np.clip(vol, 0.0, s**3)
    return out


def trilinear_bound(vals: FloatArray, s: float, upper: bool) -> tuple[FloatArray, FloatArray]:
    """Half-space form of a bound on trilinear interpolants over a cube of side s at the origin.

    vals (N, 8) at CORNERS order -> (g (N, 3), c0 (N,)) with T(x) <= g.x + c0 (upper) or
    T(x) >= g.x + c0 (lower) on the cube. L is the plane with the mean edge slopes through the mean
    value; T - L is multilinear, so its extremes over the cube are at the vertices: |T - L| <= E with
    E = max_k |vals_k - L(v_k)|.
    """
    v = vals.reshape(-1, 2, 2, 2)
    g = np.stack([(v[:, 1] - v[:, 0]).mean(axis=(1, 2)), (v[:, :, 1] - v[:, :, 0]).mean(axis=(1, 2)),
                  (v[:, :, :, 1] - v[:, :, :, 0]).mean(axis=(1, 2))], axis=1) / s
    c0 = vals.mean(axis=1) - g @ np.full(3, s / 2)
    lin = c0[:, None] + np.einsum("kj,nj->nk", s * CORNERS, g)
    e = np.max(np.abs(vals - lin), axis=1)
    return g, (c0 + e if upper else c0 - e)


def undecided_cell_volumes(geom: HexapodGeometry, nested: NestedCone, centres: FloatArray, side: float
                           ) -> tuple[float, float]:
    """(certified inside volume, upper bound of the workspace volume) within cubes of one side.

    A leg whose certified margin at a cell centre (coarse grid) already exceeds the cell's
    half-diagonal satisfies its stroke over the whole cell and is skipped there.
    """
    n = len(centres)
    if n == 0:
        return 0.0, 0.0
    h = side * np.sqrt(3) / 2
    active = np.ones((n, 6), dtype=bool)
    cone = nested.fine
    for i in range(6):
        ex = leg_extremes(nested.coarse, i, geom.base_joints[i], centres)
        m = np.minimum(ex[2] - geom.stroke_min[i], geom.stroke_max[i] - ex[3])
        active[:, i] = m < h
    # half-spaces per cell and slot (2 per leg): inner y.a <= b certifies the slot's test, outer y.a <= b
    # holds wherever the test can pass (y in the cube [0, s]^3); unused slots are always satisfied
    k_slots = 12
    in_a = np.zeros((n, k_slots, 3))
    in_b = np.full((n, k_slots), np.inf)
    out_a = np.zeros((n, k_slots, 3))
    out_b = np.full((n, k_slots), np.inf)
    for i in range(6):
        sel = np.flatnonzero(active[:, i])
        if not sel.size:
            continue
        c = centres[sel]
        verts = (c[:, None, :] - side / 2 + side * CORNERS[None]).reshape(-1, 3)
        # vertices are shared between neighbouring cells: evaluate each once
        vmin = verts.min(axis=0)
        key = np.round((verts - vmin) / side * 2).astype(np.int64)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        upts = vmin + uniq * side / 2
        m = len(sel)
        ex_v = leg_extremes_nested(nested, i, geom.base_joints[i], upts)[:, inv.ravel()].reshape(4, m, 8)
        arg = np.empty((2, m))
        leg_extremes_nested(nested, i, geom.base_joints[i], c, arg=arg)
        rmin, rmax = geom.stroke_min[i], geom.stroke_max[i]
        # inner: trilinear(dmax_upper) <= rmax
        g, c0 = trilinear_bound(ex_v[3], side, upper=True)
        in_a[sel, 2 * i], in_b[sel, 2 * i] = g, rmax - c0
        # inner: trilinear(dmin_lower^2) - 3 s^2 / 4 >= rmin^2  <=>  -g.y <= c0 - 3 s^2/4 - rmin^2
        g2, c2 = trilinear_bound(ex_v[2] ** 2, side, upper=False)
        in_a[sel, 2 * i + 1], in_b[sel, 2 * i + 1] = -g2, c2 - 0.75 * side**2 - rmin**2
        # outer cuts from the sampled extreme orientations at the centre
        q = c - geom.base_joints[i]
        dm = q + cone.v[i][arg[1].astype(np.int64)]  # x - c(R*) at the centre
        dmax_c = np.linalg.norm(dm, axis=1)
        u = dm / dmax_c[:, None]
        # feasible part: u.(x - c) <= rmax - dmax_c, with x - c = y - side/2 for y in the cube
        out_a[sel, 2 * i], out_b[sel, 2 * i] = u, rmax - dmax_c + u @ np.full(3, side / 2)
        dn = q + cone.v[i][arg[0].astype(np.int64)]
        dmin_c = np.linalg.norm(dn, axis=1)
        u0 = dn / dmin_c[:, None]
        # feasible part: d0 + u0.(x - c) + h^2/(2 d0) >= rmin  <=>  -u0.y <= d0 + h^2/(2 d0) - rmin - u0.(side/2)
        out_a[sel, 2 * i + 1] = -u0
        out_b[sel, 2 * i + 1] = dmin_c + h**2 / (2 * dmin_c) - rmin - u0 @ np.full(3, side / 2)
    inner, outer = _cube_volumes(in_a, in_b, out_a, out_b, side, subdivisions=4)
    above = centres[:, 2] - side / 2 > 0.0
    inner = np.where(above, inner, 0.0)
    return float(inner.sum()), float(np.maximum(outer, inner).sum())


def _status(a: FloatArray, b: FloatArray, t: float) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """For half-spaces a.z <= b over the cube [0, t]^3: (satisfied everywhere, violated everywhere)."""
    hi = t * np.sum(np.maximum(a, 0.0), axis=-1)
    lo = t * np.sum(np.minimum(a, 0.0), axis=-1)
    return b >= hi, b < lo


def _cube_volumes(in_a: FloatArray, in_b: FloatArray, out_a: FloatArray, out_b: FloatArray, side: float,
                  subdivisions: int) -> tuple[FloatArray, FloatArray]:
    """Certified inside volume and upper bound per cube from the slot half-spaces (n, K, ...).

    A cube with at most one partially satisfied slot has an exact inner volume (one half-space);
    cubes with several are split into subdivisions^3 sub-cubes, where usually only one slot is
    partial (near the crease of two constraints both are: the union bound applies there).
    The outer bound is the smallest single-slot volume (per sub-cube for split cubes).
    """

    def volumes(a: FloatArray, b: FloatArray, t: float, outer: bool) -> tuple[FloatArray, FloatArray]:
        """Per row of slot arrays a (m, K, 3), b (m, K) over cubes of side t: the certified inner volume
        (union bound over partial slots) or the outer bound (smallest partial slot), and the number
        of partial slots."""
        sat, vio = _status(a, b, t)
        part = ~sat & ~vio
        vol = np.full(len(b), t**3)
        vol[np.any(vio, axis=1)] = 0.0
        rows, slots = np.nonzero(part)
        if rows.size:
            v = halfspace_volume(a[rows, slots], b[rows, slots], t, outer=outer)
            if outer:
                np.minimum.at(vol, rows, v)
            else:
                np.subtract.at(vol, rows, t**3 - v)
        return np.clip(vol, 0.0, None), part.sum(axis=1)

    inner, n_part = volumes(in_a, in_b, side, outer=False)
    outer, n_part_o = volumes(out_a, out_b, side, outer=True)
    multi = np.flatnonzero((n_part > 1) | (n_part_o > 1))
    if multi.size and subdivisions > 1:
        t = side / subdivisions
        sub = np.array([[i, j, k] for i in range(subdivisions) for j in range(subdivisions)
                        for k in range(subdivisions)], dtype=np.float64) * t  # (S, 3) sub-cube origins
        ns = len(sub)
        a = np.repeat(in_a[multi], ns, axis=0)
        b = (in_b[multi][:, None, :] - np.einsum("mkj,sj->msk", in_a[multi], sub)).reshape(-1, in_b.shape[1])
        si, _ = volumes(a, b, t, outer=False)
        inner[multi] = si.reshape(-1, ns).sum(axis=1)
        a = np.repeat(out_a[multi], ns, axis=0)
        b = (out_b[multi][:, None, :] - np.einsum("mkj,sj->msk", out_a[multi], sub)).reshape(-1, out_b.shape[1])
        so, _ = volumes(a, b, t, outer=True)
        outer[multi] = np.minimum(outer[multi], so.reshape(-1, ns).sum(axis=1))
    return inner, outer

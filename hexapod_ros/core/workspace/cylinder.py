"""The maximal inscribed vertical cylinder of the maximum tilt workspace, certified, with an upper
bound on what any vertical cylinder could reach (paper Fig. 9, continuous instead of on a grid).

A vertical cylinder, axis at (x0, y0), radius r, from z0 to z1, lies in the vertex space of leg i at
orientation R (the shell rho_min <= |p - c| <= rho_max around c = a_i - R b_i) exactly when each of
its horizontal discs does. For a disc at height z, at horizontal distance d = |c_xy - (x0, y0)| from
c, the farthest point is at sqrt((d + r)^2 + (z - c_z)^2) and the nearest at
sqrt(max(d - r, 0)^2 + (z - c_z)^2). On the upper branch (the workspace lies above the joints):

    L_i(R) = c_z + sqrt(max(rho_min^2 - max(d - r, 0)^2, 0)) <= z <= c_z + sqrt(rho_max^2 - (d + r)^2) = U_i(R)

so the cylinder is inside for every orientation of the cone exactly when
z0 >= max_{i,R} L_i(R) and z1 <= min_{i,R} U_i(R): the best height for an axis and a radius is
h(x0, y0, r) = min U - max L, and the best cylinder maximises pi r^2 h.

Certification over the continuous cone. The zero-torsion tilt cone is the disc |w| <= theta_max of
horizontal rotation vectors w (R = exp([w]x), a tilt of |w| about the horizontal axis w/|w|). The
exponential map of SO(3) is 1-Lipschitz (non-negative curvature), so |c(w) - c(w')| <= |b_i| |w - w'|;
L_i and U_i are Lipschitz in c with constants bounded per cell (their derivative in d grows towards
the shell's rim). A branch and bound over squares of w gives, per leg, max L and min U to within a
tolerance, with the orientation that attains it (its witness): the returned height never exceeds
the certified one.

The upper bound. Any set of orientations gives an upper bound of h (fewer constraints), and h is
decreasing in r and Lipschitz in the axis position; a branch and bound over boxes of (x0, y0, r)
with the cone's samples plus the witnesses of the best cylinder bounds pi r^2 h from above over all
vertical cylinders: `volume_upper`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray

#: branch-and-bound tolerance on max L and min U (m): the height is certified to within twice this
HEIGHT_TOLERANCE = 2e-5


def rotations_of(w: FloatArray) -> FloatArray:
    """Rotations (N, 3, 3) of horizontal rotation vectors w (N, 2) (Rodrigues)."""
    w = np.asarray(w, dtype=np.float64).reshape(-1, 2)
    t = np.hypot(w[:, 0], w[:, 1])
    safe = np.where(t > 0, t, 1.0)
    kx, ky = w[:, 0] / safe, w[:, 1] / safe
    s, c = np.sin(t), np.cos(t)
    r = np.empty((len(w), 3, 3))
    # R = c I + s [k]x + (1 - c) k k^T with k = (kx, ky, 0)
    r[:, 0, 0] = c + (1 - c) * kx * kx
    r[:, 0, 1] = (1 - c) * kx * ky
    r[:, 0, 2] = s * ky
    r[:, 1, 0] = (1 - c) * kx * ky
    r[:, 1, 1] = c + (1 - c) * ky * ky
    r[:, 1, 2] = -s * kx
    r[:, 2, 0] = -s * ky
    r[:, 2, 1] = s * kx
    r[:, 2, 2] = c
    return r


def joint_centres(geom: HexapodGeometry, legs: NDArray[np.int64], w: FloatArray) -> FloatArray:
    """c = a_i - R(w) b_i for pairs (leg index (N,), rotation vector (N, 2)) -> (N, 3)."""
    legs = np.asarray(legs, dtype=np.int64)
    rot = rotations_of(w)
    return np.asarray(geom.base_joints[legs] - np.einsum("nij,nj->ni", rot, geom.platform_joints[legs]))


def lower_end(c: FloatArray, rho_min: FloatArray, axis: FloatArray, r: float | FloatArray) -> FloatArray:
    """L: the lowest disc height the inner sphere of the shell allows, per centre c (N, 3)."""
    d = np.hypot(c[:, 0] - axis[..., 0], c[:, 1] - axis[..., 1])
    m = np.maximum(d - r, 0.0)
    return np.asarray(c[:, 2] + np.sqrt(np.maximum(rho_min**2 - m**2, 0.0)))


def upper_end(c: FloatArray, rho_max: FloatArray, axis: FloatArray, r: float | FloatArray) -> FloatArray:
    """U: the highest disc height the outer sphere allows (-inf where the disc is wider than the shell)."""
    d = np.hypot(c[:, 0] - axis[..., 0], c[:, 1] - axis[..., 1])
    q = rho_max**2 - (d + r) ** 2
    return np.asarray(np.where(q >= 0, c[:, 2] + np.sqrt(np.maximum(q, 0.0)), -np.inf))


def _slope_lower(d_hi: FloatArray, rho_min: FloatArray, r: float) -> FloatArray:
    """Bound of |dL/dd| for d <= d_hi (increasing in d); inf where the bound blows up."""
    m = np.maximum(d_hi - r, 0.0)
    q = rho_min**2 - m**2
    return np.asarray(np.where(q > 1e-12, m / np.sqrt(np.maximum(q, 1e-12)), np.inf))


def _slope_upper(d_hi: FloatArray, rho_max: FloatArray, r: float) -> FloatArray:
    """Bound of |dU/dd| for d <= d_hi."""
    s = d_hi + r
    q = rho_max**2 - s**2
    return np.asarray(np.where(q > 1e-12, s / np.sqrt(np.maximum(q, 1e-12)), np.inf))


@dataclass(frozen=True)
class ConeExtremes:
    """Per leg (6,): max over the cone of L and min of U, as attained (at the witness rotation vectors)
    and as certified (within `tolerance`), for one axis and radius."""

    lower_attained: FloatArray  # (6,) m, L at the witness: a lower bound of max L
    lower_certified: FloatArray  # (6,) m, an upper bound of max L
    upper_attained: FloatArray  # (6,) m, U at the witness: an upper bound of min U
    upper_certified: FloatArray  # (6,) m, a lower bound of min U
    lower_witness: FloatArray  # (6, 2) rotation vectors
    upper_witness: FloatArray  # (6, 2)

    @property
    def height_certified(self) -> float:
        return float(np.min(self.upper_certified) - np.max(self.lower_certified))

    @property
    def height_attained(self) -> float:
        return float(np.min(self.upper_attained) - np.max(self.lower_attained))


def cone_extremes(geom: HexapodGeometry, theta_max: float, axis: FloatArray, r: float,
                  tolerance: float = HEIGHT_TOLERANCE, initial: int = 8, max_cells: int = 200_000) -> ConeExtremes:
    """max over the tilt cone of L_i and min of U_i for every leg, by branch and bound over squares of
    rotation vectors (see the module docstring)."""
    axis = np.asarray(axis, dtype=np.float64)
    out = {}
    for kind in ("L", "U"):
        out[kind] = _branch_and_bound(geom, theta_max, axis, float(r), kind, tolerance, initial, max_cells)
    return ConeExtremes(out["L"][0], out["L"][1], out["U"][0], out["U"][1], out["L"][2], out["U"][2])


def _branch_and_bound(geom: HexapodGeometry, theta_max: float, axis: FloatArray, r: float, kind: str,
                      tol: float, initial: int, max_cells: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(attained (6,), certified (6,), witness (6, 2)) of max L (kind 'L') or min U (kind 'U'). A cell
    that cannot be decided within `max_cells` evaluations keeps its (conservative) bound."""
    sign = 1.0 if kind == "L" else -1.0  # maximise sign * f
    b_norm = np.linalg.norm(geom.platform_joints, axis=1)
    rho = geom.stroke_min if kind == "L" else geom.stroke_max

    def evaluate(lg: NDArray[np.int64], w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        c = joint_centres(geom, lg, w)
        f = lower_end(c, rho[lg], axis, r) if kind == "L" else upper_end(c, rho[lg], axis, r)
        d = np.hypot(c[:, 0] - axis[0], c[:, 1] - axis[1])
        return sign * f, f, d

    if theta_max == 0.0:
        w0 = np.zeros((6, 2))
        _, f, _ = evaluate(np.arange(6), w0)
        return f, f.copy(), w0
    side = 2 * theta_max / initial
    g = -theta_max + side * (np.arange(initial) + 0.5)
    cx, cy = (v.ravel() for v in np.meshgrid(g, g, indexing="ij"))
    centres = np.stack([cx, cy], axis=1)
    half = side / 2
    centres = centres[np.hypot(centres[:, 0], centres[:, 1]) - half * math.sqrt(2) <= theta_max]
    legs = np.repeat(np.arange(6), len(centres))
    cells = np.tile(centres, (6, 1))
    best = np.full(6, -np.inf)
    best_w = np.zeros((6, 2))
    bound = np.full(6, -np.inf)  # the largest upper bound of the cells closed so far, per leg
    count = 0
    while len(cells):
        count += len(cells)
        norm = np.hypot(cells[:, 0], cells[:, 1])
        w_eval = np.where((norm > theta_max)[:, None], cells * (theta_max / np.maximum(norm, 1e-300))[:, None], cells)
        reach = half * math.sqrt(2) + np.hypot(*(cells - w_eval).T)  # the whole cell is this close to w_eval
        val, f, d = evaluate(legs, w_eval)
        dc = b_norm[legs] * reach  # the joint centre moves at most this far within the cell
        slope = _slope_lower(d + dc, rho[legs], r) if kind == "L" else _slope_upper(d + dc, rho[legs], r)
        ub = np.where(np.isfinite(val), val + dc * (1.0 + slope), val)  # |df| <= |dc_z| + |df/dd| |dd|
        for i in range(6):  # the best attained value per leg (a real orientation of the cone)
            sel = np.flatnonzero(legs == i)
            if sel.size:
                k = sel[int(np.argmax(val[sel]))]
                if val[k] > best[i]:
                    best[i], best_w[i] = val[k], w_eval[k]
        done = ub <= best[legs] + tol
        if count > max_cells:
            done[:] = True  # out of budget: what is left keeps its conservative bound
        np.maximum.at(bound, legs[done], ub[done])
        cells, legs = cells[~done], legs[~done]
        if not len(cells):
            break
        half /= 2
        offs = np.array([[-half, -half], [-half, half], [half, -half], [half, half]])
        cells = (cells[:, None, :] + offs[None]).reshape(-1, 2)
        legs = np.repeat(legs, 4)
        inside = np.hypot(cells[:, 0], cells[:, 1]) - half * math.sqrt(2) <= theta_max
        cells, legs = cells[inside], legs[inside]
    return sign * best, sign * np.maximum(bound, best), best_w


@dataclass(frozen=True)
class CertifiedCylinder:
    """A vertical cylinder inside the maximum tilt workspace for every orientation of the cone."""

    centre: FloatArray  # (3,) axis midpoint, m
    radius: float  # m
    height: float  # m, certified
    volume_upper: float  # m^3: no vertical cylinder in the workspace is larger
    evaluations: int
    witnesses: FloatArray  # (K, 2) rotation vectors of the active constraints

    @property
    def volume(self) -> float:
        return float(np.pi * self.radius**2 * self.height)

    @property
    def relative_gap(self) -> float:
        """How far from the optimum the returned cylinder can be: (upper - volume) / upper."""
        return float((self.volume_upper - self.volume) / self.volume_upper) if self.volume_upper > 0 else 0.0


# ------------------------------------------------------------------------------ sampled constraints
@dataclass(frozen=True)
class SampledConstraints:
    """The joint centres c (M, 3) of every leg at a set of the cone's orientations, with the leg's
    stroke ends (M,): any such set bounds the height of a cylinder from above (fewer constraints)."""

    c: FloatArray
    rho_min: FloatArray
    rho_max: FloatArray

    def with_orientations(self, geom: HexapodGeometry, w: FloatArray) -> SampledConstraints:
        """The same set and every leg at the rotation vectors w (K, 2)."""
        more = sample_constraints(geom, np.asarray(w, dtype=np.float64).reshape(-1, 2))
        return SampledConstraints(np.concatenate([self.c, more.c]), np.concatenate([self.rho_min, more.rho_min]),
                                  np.concatenate([self.rho_max, more.rho_max]))


def cone_samples(theta_max: float, n_alpha: int = 96) -> FloatArray:
    """Rotation vectors (K, 2): the cone's rim at n_alpha azimuths, half its tilt at n_alpha / 2, the
    identity (the extremes of L and U lie on the rim for the geometries of this project)."""
    if theta_max == 0.0:
        return np.zeros((1, 2))
    a1 = 2 * np.pi * np.arange(n_alpha) / n_alpha
    a2 = 2 * np.pi * (np.arange(n_alpha // 2) + 0.5) / (n_alpha // 2)
    rim = theta_max * np.stack([np.cos(a1), np.sin(a1)], axis=1)
    mid = 0.5 * theta_max * np.stack([np.cos(a2), np.sin(a2)], axis=1)
    return np.concatenate([rim, mid, np.zeros((1, 2))])


def sample_constraints(geom: HexapodGeometry, w: FloatArray) -> SampledConstraints:
    w = np.asarray(w, dtype=np.float64).reshape(-1, 2)
    legs = np.repeat(np.arange(6), len(w))
    c = joint_centres(geom, legs, np.tile(w, (6, 1)))
    return SampledConstraints(c, geom.stroke_min[legs], geom.stroke_max[legs])


def height_bound(s: SampledConstraints, axes: FloatArray, r_lo: FloatArray, reach: FloatArray | float = 0.0,
                 chunk: int = 4096) -> FloatArray:
    """Upper bound (N,) of the height of any vertical cylinder whose axis is within `reach` (N,) of
    axes (N, 2) and whose radius is at least r_lo (N,), under the constraints s: U is decreasing and L
    increasing in the radius, and both monotone in the axis distance d, so the bound takes each at
    its most favourable d and r_lo. With reach 0 it is the height of the sampled constraints."""
    axes = np.asarray(axes, dtype=np.float64).reshape(-1, 2)
    r_lo = np.broadcast_to(np.asarray(r_lo, dtype=np.float64), (len(axes),))
    reach = np.broadcast_to(np.asarray(reach, dtype=np.float64), (len(axes),))
    out = np.empty(len(axes))
    for k0 in range(0, len(axes), chunk):
        sl = slice(k0, k0 + chunk)
        d = np.hypot(s.c[None, :, 0] - axes[sl, 0:1], s.c[None, :, 1] - axes[sl, 1:2])  # (n, M)
        rr, ee = r_lo[sl, None], reach[sl, None]
        q_up = s.rho_max**2 - (np.maximum(d - ee, 0.0) + rr) ** 2
        upper = np.where(q_up >= 0, s.c[:, 2] + np.sqrt(np.maximum(q_up, 0.0)), -np.inf).min(axis=1)
        m = np.maximum(d + ee - rr, 0.0)
        lower = (s.c[:, 2] + np.sqrt(np.maximum(s.rho_min**2 - m**2, 0.0))).max(axis=1)
        out[sl] = upper - lower
    return out


def axis_region(s: SampledConstraints) -> tuple[FloatArray, FloatArray]:
    """A box (lo (2,), hi (2,)) holding every admissible axis: d + r <= rho_max for every joint centre."""
    lo = (s.c[:, :2] - s.rho_max[:, None]).max(axis=0)
    hi = (s.c[:, :2] + s.rho_max[:, None]).min(axis=0)
    if np.any(hi <= lo):
        raise WorkspaceError("no vertical axis is inside every vertex space")
    return lo, hi


# ------------------------------------------------------------------------------ the maximal cylinder
def certified_height(geom: HexapodGeometry, theta_max: float, axis: FloatArray, r: float) -> tuple[float, ConeExtremes]:
    e = cone_extremes(geom, theta_max, np.asarray(axis, dtype=np.float64), float(r))
    return e.height_certified, e


def maximal_cylinder(geom: HexapodGeometry, theta_max: float, *, gap: float = 0.001, n_alpha: int = 96,
                     max_boxes: int = 400_000) -> CertifiedCylinder:
    """The maximal-volume vertical cylinder inside the maximum tilt workspace (zero torsion), certified
    for every orientation of the cone, and an upper bound within `gap` (relative) of it that no
    vertical cylinder exceeds (see the module docstring)."""
    from scipy.optimize import minimize

    samples = sample_constraints(geom, cone_samples(theta_max, n_alpha))
    lo, hi = axis_region(samples)
    # 1. coarse: the sampled heights over a grid of axes and radii, then their optimum (cheap)
    centre = 0.5 * (lo + hi)
    span = np.minimum(hi - lo, 0.4)
    gx = centre[0] + np.linspace(-0.5, 0.5, 9) * span[0]
    gy = centre[1] + np.linspace(-0.5, 0.5, 9) * span[1]
    radii = np.linspace(0.01, 0.8, 40)
    ax, ay, rr = (v.ravel() for v in np.meshgrid(gx, gy, radii, indexing="ij"))
    vol = np.pi * rr**2 * np.maximum(height_bound(samples, np.stack([ax, ay], axis=1), rr), 0.0)
    if vol.max() <= 0:
        raise WorkspaceError(f"the maximum tilt workspace for {np.degrees(theta_max):.2f} deg holds no vertical cylinder")
    k = int(np.argmax(vol))

    def neg_sampled(x: FloatArray) -> float:
        return 0.0 if x[2] <= 0 else -float(np.pi * x[2] ** 2 * max(height_bound(samples, x[None, :2], x[2:3])[0], 0.0))

    step = np.array([span[0] / 8, span[1] / 8, 0.02])
    x0 = np.array([ax[k], ay[k], rr[k]])
    res = minimize(neg_sampled, x0, method="Nelder-Mead", options={
        "initial_simplex": x0 + np.vstack([np.zeros(3), np.diag(step)]), "xatol": 1e-4, "fatol": 1e-10, "maxfev": 2000})
    x0 = np.asarray(res.x)
    evaluations = [0]

    def neg_volume(x: FloatArray) -> float:
        if x[2] <= 0:
            return 0.0
        evaluations[0] += 1
        h, _ = certified_height(geom, theta_max, x[:2], x[2])
        return -float(np.pi * x[2] ** 2 * max(h, 0.0))

    # 2. the certified volume, maximised from there (a 1 mm simplex, down to 20 um)
    res = minimize(neg_volume, x0, method="Nelder-Mead", options={
        "initial_simplex": x0 + np.vstack([np.zeros(3), 0.001 * np.eye(3)]), "xatol": 2e-5, "fatol": 1e-9,
        "maxfev": 300})
    best = np.asarray(res.x)
    h_best, ext = certified_height(geom, theta_max, best[:2], best[2])
    v_best = float(np.pi * best[2] ** 2 * h_best)
    if v_best <= 0:
        raise WorkspaceError(f"no certified vertical cylinder for {np.degrees(theta_max):.2f} deg")
    # 3. the upper bound over every vertical cylinder: the samples plus the active orientations
    witnesses = np.concatenate([ext.lower_witness, ext.upper_witness])
    bound_set = samples.with_orientations(geom, witnesses)
    upper = _volume_upper_bound(bound_set, lo, hi, v_best, gap, max_boxes)
    z0 = float(np.max(ext.lower_certified))
    return CertifiedCylinder(np.array([best[0], best[1], z0 + h_best / 2]), float(best[2]), float(h_best),
                             max(upper, v_best), evaluations[0], witnesses)


def _axis_radius_boxes(s: SampledConstraints, lo: FloatArray, hi: FloatArray, n: int = 8
                       ) -> tuple[FloatArray, FloatArray]:
    """n^3 boxes (centres (n^3, 3) of axis x, y and radius, half-widths (3,)) covering the admissible
    axes and every radius up to the largest outer stroke."""
    r_top = float(np.max(s.rho_max))
    cx = lo[0] + (hi[0] - lo[0]) * (np.arange(n) + 0.5) / n
    cy = lo[1] + (hi[1] - lo[1]) * (np.arange(n) + 0.5) / n
    cr = r_top * (np.arange(n) + 0.5) / n
    boxes = np.stack([v.ravel() for v in np.meshgrid(cx, cy, cr, indexing="ij")], axis=1)
    return boxes, np.array([(hi[0] - lo[0]) / (2 * n), (hi[1] - lo[1]) / (2 * n), r_top / (2 * n)])


def _split_boxes(boxes: FloatArray, half: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each (axis, radius) box into its 8 halves; halves wholly at negative radius dropped."""
    half = half / 2
    offs = np.array([[sx, sy, sr] for sx in (-1, 1) for sy in (-1, 1) for sr in (-1, 1)]) * half
    boxes = (boxes[:, None, :] + offs[None]).reshape(-1, 3)
    return boxes[boxes[:, 2] + half[2] > 0], half


def _volume_upper_bound(s: SampledConstraints, lo: FloatArray, hi: FloatArray, v_best: float, gap: float,
                        max_boxes: int) -> float:
    """max of pi r^2 h over boxes of (axis, r), refined until every box is within `gap` of v_best
    (or the budget is spent: then the largest open bound is returned)."""
    boxes, half = _axis_radius_boxes(s, lo, hi)
    closed = v_best
    used = 0
    while len(boxes):
        used += len(boxes)
        reach = float(np.hypot(half[0], half[1]))
        r_lo = np.maximum(boxes[:, 2] - half[2], 0.0)
        r_hi = boxes[:, 2] + half[2]
        h = height_bound(s, boxes[:, :2], r_lo, reach)
        ub = np.pi * r_hi**2 * np.maximum(h, 0.0)
        done = ub <= v_best * (1.0 + gap)
        if used > max_boxes:
            return float(max(closed, ub.max()))
        if done.any():
            closed = max(closed, float(ub[done].max()))
        boxes = boxes[~done]
        if not len(boxes):
            break
        boxes, half = _split_boxes(boxes, half)
    return closed


# ------------------------------------------------------------------- a given radius, a given height
@dataclass(frozen=True)
class CylinderOfRadius:
    """The tallest vertical cylinder of a given radius (certified) and a bound on any of that radius."""

    centre: FloatArray  # (3,) m
    radius: float  # m
    height: float  # m, certified
    height_upper: float  # m: no cylinder of this radius in the workspace is taller


def _tallest_axis(geom: HexapodGeometry, theta_max: float, samples: SampledConstraints, lo: FloatArray,
                  hi: FloatArray, r: float, start: FloatArray | None = None) -> tuple[FloatArray, float, ConeExtremes]:
    """The axis of the tallest cylinder of radius r: sampled heights on a grid, then the certified
    height maximised by Nelder-Mead."""
    from scipy.optimize import minimize

    if start is None:
        g = [np.linspace(lo[d] + 0.05 * (hi[d] - lo[d]), hi[d] - 0.05 * (hi[d] - lo[d]), 21) for d in range(2)]
        gx, gy = (v.ravel() for v in np.meshgrid(*g, indexing="ij"))
        axes = np.stack([gx, gy], axis=1)
        hs = height_bound(samples, axes, np.full(len(axes), r))
        start = axes[int(np.argmax(hs))]
    x0 = np.asarray(start, dtype=np.float64)

    def neg_h(x: FloatArray) -> float:
        return -certified_height(geom, theta_max, x, r)[0]

    res = minimize(neg_h, x0, method="Nelder-Mead", options={
        "initial_simplex": x0 + np.vstack([np.zeros(2), 0.002 * np.eye(2)]), "xatol": 2e-5, "fatol": 1e-8,
        "maxfev": 200})
    axis = np.asarray(res.x)
    h, ext = certified_height(geom, theta_max, axis, r)
    return axis, h, ext


def _height_upper_bound(s: SampledConstraints, lo: FloatArray, hi: FloatArray, r: float, h_best: float, tol: float,
                        max_boxes: int = 200_000) -> float:
    """max over axes of the height of cylinders of radius r, bounded from above to within tol (m)."""
    n = 16
    cx = lo[0] + (hi[0] - lo[0]) * (np.arange(n) + 0.5) / n
    cy = lo[1] + (hi[1] - lo[1]) * (np.arange(n) + 0.5) / n
    bx, by = (v.ravel() for v in np.meshgrid(cx, cy, indexing="ij"))
    boxes = np.stack([bx, by], axis=1)
    half = np.array([(hi[0] - lo[0]) / (2 * n), (hi[1] - lo[1]) / (2 * n)])
    closed, used = h_best, 0
    while len(boxes):
        used += len(boxes)
        ub = height_bound(s, boxes, np.full(len(boxes), r), float(np.hypot(*half)))
        if used > max_boxes:
            return float(max(closed, ub.max()))
        done = ub <= h_best + tol
        if done.any():
            closed = max(closed, float(ub[done].max()))
        boxes = boxes[~done]
        half = half / 2
        offs = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)]) * half
        boxes = (boxes[:, None, :] + offs[None]).reshape(-1, 2)
    return closed


def tallest_cylinder(geom: HexapodGeometry, theta_max: float, radius: float, n_alpha: int = 96) -> CylinderOfRadius:
    """The tallest vertical cylinder of `radius` (m) inside the maximum tilt workspace, certified, with
    an upper bound (within 0.1 % of its height) on any cylinder of that radius."""
    if not (np.isfinite(radius) and radius > 0):
        raise WorkspaceError(f"cylinder radius must be a positive number of metres, got {radius}")
    samples = sample_constraints(geom, cone_samples(theta_max, n_alpha))
    lo, hi = axis_region(samples)
    axis, h, ext = _tallest_axis(geom, theta_max, samples, lo, hi, radius)
    if h <= 0:
        raise WorkspaceError(f"no vertical cylinder of radius {radius * 1e3:.1f} mm fits the maximum tilt workspace "
                             f"for {np.degrees(theta_max):.2f} deg")
    bound_set = samples.with_orientations(geom, np.concatenate([ext.lower_witness, ext.upper_witness]))
    upper = _height_upper_bound(bound_set, lo, hi, radius, h, 1e-3 * h)
    z0 = float(np.max(ext.lower_certified))
    return CylinderOfRadius(np.array([axis[0], axis[1], z0 + h / 2]), float(radius), float(h), float(max(upper, h)))


@dataclass(frozen=True)
class CylinderOfHeight:
    """The widest vertical cylinder of a given height (certified) and a bound on any of that height."""

    centre: FloatArray  # (3,) m
    radius: float  # m, certified
    height: float  # m
    radius_upper: float  # m: no cylinder of this height in the workspace is wider


def widest_cylinder(geom: HexapodGeometry, theta_max: float, height: float, n_alpha: int = 96,
                    tolerance: float = 2e-4) -> CylinderOfHeight:
    """The widest vertical cylinder of `height` (m) inside the maximum tilt workspace: the largest
    radius whose tallest cylinder is at least that tall (the height falls with the radius), by
    bisection on the certified height to within `tolerance` (m); the upper bound is the same search
    on the sampled heights' upper bound, which no cylinder of that height exceeds."""
    if not (np.isfinite(height) and height > 0):
        raise WorkspaceError(f"cylinder height must be a positive number of metres, got {height}")
    samples = sample_constraints(geom, cone_samples(theta_max, n_alpha))
    lo, hi = axis_region(samples)
    # the upper bound first: the largest r for which some axis box's bound still reaches the height
    r_up = _radius_upper_bound(samples, lo, hi, height)
    if r_up <= 0:
        raise WorkspaceError(f"no vertical cylinder {height * 1e3:.1f} mm tall fits the maximum tilt workspace for "
                             f"{np.degrees(theta_max):.2f} deg")
    from scipy.optimize import minimize

    # the sampled constraints first (cheap): the radius at which their tallest cylinder is `height`
    def sampled_tallest(r: float, x0: FloatArray) -> tuple[FloatArray, float]:
        res = minimize(lambda x: -float(height_bound(samples, x[None], np.array([r]))[0]), x0, method="Nelder-Mead",
                       options={"initial_simplex": x0 + np.vstack([np.zeros(2), 0.005 * np.eye(2)]), "xatol": 1e-5,
                                "fatol": 1e-9, "maxfev": 400})
        return np.asarray(res.x), -float(res.fun)

    g = [np.linspace(lo[d] + 0.05 * (hi[d] - lo[d]), hi[d] - 0.05 * (hi[d] - lo[d]), 21) for d in range(2)]
    axes = np.stack([v.ravel() for v in np.meshgrid(*g, indexing="ij")], axis=1)
    start = axes[int(np.argmax(height_bound(samples, axes, np.full(len(axes), 0.5 * r_up))))]
    a, b = 0.0, r_up
    while b - a > tolerance / 4:
        r = 0.5 * (a + b)
        start, h_s = sampled_tallest(r, start)
        a, b = (r, b) if h_s >= height else (a, r)
    # then the certified height, below that radius (the sampled constraints are a superset of nothing:
    # their radius is an upper bound), stepping down until a certified cylinder is found, then bisecting
    best: tuple[FloatArray, float, float] | None = None
    r_hi, step = b, tolerance
    while best is None and step < b:
        r = max(b - step, 0.0)
        axis, h, ext = _tallest_axis(geom, theta_max, samples, lo, hi, r, start)
        if h >= height:
            best, r_lo = (axis, h, float(np.max(ext.lower_certified))), r
        else:
            r_hi, step = r, 2 * step
    if best is not None:
        start = best[0]
        while r_hi - r_lo > tolerance:
            r = 0.5 * (r_lo + r_hi)
            axis, h, ext = _tallest_axis(geom, theta_max, samples, lo, hi, r, start)
            if h >= height:
                r_lo, best = r, (axis, h, float(np.max(ext.lower_certified)))
            else:
                r_hi = r
    if best is None:
        raise WorkspaceError(f"no certified vertical cylinder {height * 1e3:.1f} mm tall for "
                             f"{np.degrees(theta_max):.2f} deg (within {tolerance * 1e3:.2f} mm of radius)")
    axis, h, z0 = best
    return CylinderOfHeight(np.array([axis[0], axis[1], z0 + height / 2]), float(r_lo), float(height), float(r_up))


def _radius_upper_bound(s: SampledConstraints, lo: FloatArray, hi: FloatArray, height: float,
                        max_boxes: int = 400_000) -> float:
    """The largest radius r_hi of an (axis, r) box whose height bound still reaches `height`, refined
    until the boxes are within 0.1 mm of radius: no cylinder of that height is wider."""
    boxes, half = _axis_radius_boxes(s, lo, hi)
    reached = 0.0  # a radius the sampled constraints allow at some axis (their height there >= height)
    used = 0
    while len(boxes):
        used += len(boxes)
        r_lo = np.maximum(boxes[:, 2] - half[2], 0.0)
        h = height_bound(s, boxes[:, :2], r_lo, float(np.hypot(half[0], half[1])))
        keep = h >= height
        h0 = height_bound(s, boxes[keep, :2], r_lo[keep])  # at the box's axis itself
        if np.any(h0 >= height):
            reached = max(reached, float(r_lo[keep][h0 >= height].max()))
        boxes = boxes[keep]
        if not len(boxes):
            break
        r_hi = boxes[:, 2] + half[2]
        if half[2] < 5e-5 or used > max_boxes:
            return float(max(r_hi.max(), reached))
        # a box whose top is below a radius the sampled constraints reach cannot hold their maximum,
        # which is at least the true one
        boxes = boxes[r_hi > reached]
        boxes, half = _split_boxes(boxes, half)
    return reached

"""Workspace of a 6-6 hexapod: constant-orientation and maximum tilt workspaces with certified
volume bounds, maximal inscribed sphere and vertical cylinder, singularity-free certificate.

The constant-orientation workspace for rotation R is the intersection of the six vertex spaces
(paper §2.3): spherical shells rho_min_i <= |p - c_i(R)| <= rho_max_i, c_i(R) = a_i - R b_i, above the
base plane (z > 0). The maximum tilt workspace (§2.4) is its intersection over every azimuth, every
tilt 0..theta_max and zero torsion.

Everything rests on the stroke margin r*(p) = min over legs and orientations of
min(|p - c_i| - rho_min, rho_max - |p - c_i|): the radius of the largest ball centred at p inside the
workspace (negative outside). It is 1-Lipschitz in p, so a cell of half-diagonal h with centre c is
certainly inside when r*(c) >= h and certainly outside when r*(c) <= -h. Over the tilt cone r* is
bracketed by `tilt_cone.leg_length_extremes` (sampled orientations give an upper bound, Taylor
bounds per orientation cell a lower bound), so the inner volume counts only points reachable for
*every* orientation of the cone. Cells are refined where neither test decides (an octree), with
finer orientation sampling at finer levels so the orientation slack stays below the cell size.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.cell_volume import undecided_cell_volumes
from hexapod_ros.core.workspace.tilt_cone import (
    NestedCone,
    TiltCone,
    leg_extremes,
    leg_extremes_nested,
    leg_length_extremes,
    make_nested_cone,
    make_tilt_cone,
    tilt_rotation,
)

#: (n_alpha, n_theta) of the orientation grid by cell half-diagonal (m): slack well below the cell.
CONE_RESOLUTION: list[tuple[float, tuple[int, int]]] = [
    (0.030, (36, 2)), (0.010, (72, 4)), (0.004, (180, 8)), (0.0, (360, 16)),
]



def check_tilt(theta_max: float) -> None:
    if not np.isfinite(theta_max) or not 0.0 <= theta_max <= np.radians(60.0):
        raise WorkspaceError(f"tilt must be a finite angle in [0, 60] deg, got {np.degrees(theta_max)} deg")


# ---------------------------------------------------------------------------------------- margins
def orientation_margin(geom: HexapodGeometry, points: FloatArray, rotation: FloatArray) -> FloatArray:
    """Exact stroke margin (N,) of points (N, 3) at one orientation R (3, 3), m (negative outside)."""
    c = geom.base_joints - geom.platform_joints @ np.asarray(rotation).T  # c_i = a_i - R b_i
    d = np.linalg.norm(np.asarray(points)[:, None, :] - c[None], axis=2)
    m = np.minimum(d - geom.stroke_min, geom.stroke_max - d).min(axis=1)
    out: FloatArray = np.where(np.asarray(points)[:, 2] > 0.0, m, -np.inf)
    return out


def cone_margins(geom: HexapodGeometry, cone: TiltCone, points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) bounds (N,) of r*(p) over the tilt cone at points (N, 3), m."""
    dmin_s, dmax_s, dmin_lo, dmax_up = leg_length_extremes(cone, geom.base_joints, points)
    upper = np.minimum(dmin_s - geom.stroke_min, geom.stroke_max - dmax_s).min(axis=1)
    lower = np.minimum(dmin_lo - geom.stroke_min, geom.stroke_max - dmax_up).min(axis=1)
    below = np.asarray(points)[:, 2] <= 0.0  # the mirror assembly below the base is not the workspace
    return np.where(below, -np.inf, lower), np.where(below, -np.inf, upper)


class TwoStageMargins:
    """r* bounds over the tilt cone at a cell size h, computed in two stages.

    A coarse orientation grid bounds every leg; legs whose coarse lower bound already exceeds h
    cannot decide the cell (neither the inside test nor, since upper >= lower, the outside test),
    so only the others, usually one leg near the cell's shell, get the fine grid matched to h.
    """

    def __init__(self, geom: HexapodGeometry, theta_max: float) -> None:
        self.geom = geom
        self.theta_max = theta_max
        self.coarse = make_tilt_cone(geom.platform_joints, theta_max, *CONE_RESOLUTION[0][1])
        self._cones: dict[float, NestedCone] = {}

    def fine(self, h: float) -> NestedCone | None:
        """The orientation grid matched to cell half-diagonal h (None: the coarse grid suffices)."""
        key, res = next((hh, r) for hh, r in CONE_RESOLUTION if h >= hh)
        if res == CONE_RESOLUTION[0][1]:
            return None
        if key not in self._cones:
            self._cones[key] = make_nested_cone(self.geom.platform_joints, self.theta_max,
                                                CONE_RESOLUTION[0][1], res)
        return self._cones[key]

    def per_leg(self, points: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        """Per-leg (lower, upper) margins (N, 6)."""
        g = self.geom
        lo = np.empty((len(points), 6))
        up = np.empty((len(points), 6))
        fine = self.fine(h)
        for i in range(6):
            ex = leg_extremes(self.coarse, i, g.base_joints[i], points)
            lo[:, i] = np.minimum(ex[2] - g.stroke_min[i], g.stroke_max[i] - ex[3])
            up[:, i] = np.minimum(ex[0] - g.stroke_min[i], g.stroke_max[i] - ex[1])
            if fine is None:
                continue
            sel = np.flatnonzero(lo[:, i] < h)
            if sel.size:
                ex = leg_extremes_nested(fine, i, g.base_joints[i], points[sel])
                lo[sel, i] = np.minimum(ex[2] - g.stroke_min[i], g.stroke_max[i] - ex[3])
                up[sel, i] = np.minimum(up[sel, i], np.minimum(ex[0] - g.stroke_min[i], g.stroke_max[i] - ex[1]))
        return lo, up

    def __call__(self, points: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        # R = I is in the cone, so its exact margin bounds r* from above: cells it puts outside
        # need no orientation work
        m_level = orientation_margin(self.geom, points, np.eye(3))
        lo = np.full(len(points), -np.inf)
        up = m_level.copy()
        sel = np.flatnonzero(m_level > -h)
        if sel.size:
            l6, u6 = self.per_leg(points[sel], h)
            lo[sel] = l6.min(axis=1)
            up[sel] = np.minimum(up[sel], u6.min(axis=1))
        below = points[:, 2] <= 0.0
        return np.where(below, -np.inf, lo), np.where(below, -np.inf, up)


def level_box(geom: HexapodGeometry) -> tuple[FloatArray, FloatArray]:
    """Box (lo (3,), hi (3,)) holding the level workspace, hence every tilt workspace (R = I is in the cone)."""
    c = geom.base_joints - geom.platform_joints
    lo = np.max(c - geom.stroke_max[:, None], axis=0)
    hi = np.min(c + geom.stroke_max[:, None], axis=0)
    lo[2] = max(lo[2], 0.0)
    return lo, hi


# ---------------------------------------------------------------------------------------- octree
@dataclass
class CellSet:
    """Cubic cells: centres (N, 3) and side lengths (N,), m."""

    centres: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    sides: FloatArray = field(default_factory=lambda: np.zeros(0))

    def add(self, centres: FloatArray, side: float) -> None:
        self.centres = np.concatenate([self.centres, centres])
        self.sides = np.concatenate([self.sides, np.full(len(centres), side)])

    @property
    def volume(self) -> float:
        return float(np.sum(self.sides**3))


@dataclass
class TiltWorkspace:
    """Maximum tilt workspace with certified volume bounds.

    inside: cells every point of which is reachable for every orientation of the cone;
    boundary: undecided cells at the finest level. volume_bounds = [inside, inside + boundary].
    """

    theta_max: float
    inside: CellSet
    boundary: CellSet
    levels: list[dict[str, float]]
    elapsed_s: float
    origin: FloatArray = field(default_factory=lambda: np.zeros(3))  # corner of the level-0 grid
    #: certified (inside, upper bound) volume within the undecided cells, when computed
    boundary_volume_bounds: tuple[float, float] | None = None

    @property
    def volume_bounds(self) -> tuple[float, float]:
        if self.boundary_volume_bounds is not None:
            lo, hi = self.boundary_volume_bounds
            return self.inside.volume + lo, self.inside.volume + hi
        return self.inside.volume, self.inside.volume + self.boundary.volume

    @property
    def volume(self) -> float:
        """Best estimate: the inner volume plus half the undecided shell."""
        lo, hi = self.volume_bounds
        return 0.5 * (lo + hi)

    @property
    def relative_bracket(self) -> float:
        lo, hi = self.volume_bounds
        return (hi - lo) / hi if hi > 0 else float("inf")


def _children(centres: FloatArray, side: float) -> FloatArray:
    off = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64) * side / 4
    out: FloatArray = (centres[:, None, :] + off[None]).reshape(-1, 3)
    return out


def tilt_workspace(
    geom: HexapodGeometry,
    theta_max: float,
    *,
    target_relative_bracket: float = 0.01,
    initial_side: float = 0.05,
    max_levels: int = 5,
    margins: Callable[[FloatArray, float], tuple[FloatArray, FloatArray]] | None = None,
    progress: Callable[[str], None] | None = None,
    fractional: bool | None = None,
    box: tuple[FloatArray, FloatArray] | None = None,
    cell_volumes: Callable[[FloatArray, float], tuple[FloatArray, FloatArray]] | None = None,
) -> TiltWorkspace:
    """Maximum tilt workspace for tilts up to theta_max (rad), refined until the volume bracket is
    within target_relative_bracket (or max_levels octree levels).

    margins(points, half_diagonal) -> (lower, upper) of r*; default: the tilt cone with a resolution
    matched to the cell size (custom functions serve the constant-orientation and torsion cases).
    fractional: credit undecided cells with their certified partial volumes (`cell_volume`); default
    on for the tilt cone (off for custom margins, whose structure it does not know).
    box: (lo (3,), hi (3,)) holding the set, m; default the level box (every set whose orientations
    include R = I is in it).
    cell_volumes(centres (N, 3), side) -> (certified inside volume (N,), upper bound (N,)), m^3: when
    given, the last level (max_levels - 1, at least 1) is not decided point by point; every child of
    the undecided cells gets these volumes (the torsion-free set's second-order bounds).
    """
    check_tilt(theta_max)
    t0 = time.perf_counter()
    if fractional is None:
        fractional = margins is None
    frac_cone = make_nested_cone(geom.platform_joints, theta_max) if fractional else None
    if margins is None:
        margins = TwoStageMargins(geom, theta_max)

    lo, hi = level_box(geom) if box is None else box
    if np.any(hi <= lo):
        raise WorkspaceError("the level workspace is empty: no position reaches every leg's stroke at R = I")
    n = np.maximum(np.ceil((hi - lo) / initial_side).astype(int), 1)
    side = initial_side
    axes = [lo[d] + (np.arange(n[d]) + 0.5) * side for d in range(3)]
    todo = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    inside, boundary = CellSet(), CellSet()
    levels: list[dict[str, float]] = []
    bvb: tuple[float, float] | None = None
    for level in range(max_levels):
        h = side * np.sqrt(3.0) / 2
        if cell_volumes is not None and level >= 1 and level == max_levels - 1:
            v_cell_in, v_cell_up = cell_volumes(todo, side)
            full = v_cell_in >= side**3 * (1.0 - 1e-12)
            rest = ~full & (v_cell_up > 0.0)
            inside.add(todo[full], side)
            boundary.add(todo[rest], side)
            bvb = (float(v_cell_in[rest].sum()), float(v_cell_up[rest].sum()))
            v_in = inside.volume
            levels.append({"level": level, "side_m": side, "cells": float(len(todo)), "inside_m3": v_in,
                           "undecided_m3": float(rest.sum()) * side**3, "volume_lower_m3": v_in + bvb[0],
                           "volume_upper_m3": v_in + bvb[1], "elapsed_s": time.perf_counter() - t0})
            if progress:
                progress(f"level {level}: cell {side * 1e3:.1f} mm, {len(todo)} cells with second-order volumes, "
                         f"volume in [{v_in + bvb[0]:.5f}, {v_in + bvb[1]:.5f}] m^3")
            break
        m_lo, m_up = margins(todo, h)
        is_in = m_lo >= h
        is_out = m_up <= -h
        undecided = ~is_in & ~is_out
        inside.add(todo[is_in], side)
        v_in = inside.volume
        v_bd = float(undecided.sum()) * side**3
        frac = None
        if frac_cone is not None and level >= 1:
            frac = undecided_cell_volumes(geom, frac_cone, todo[undecided], side)
        lo_v, hi_v = (v_in + frac[0], v_in + frac[1]) if frac else (v_in, v_in + v_bd)
        levels.append({"level": level, "side_m": side, "cells": float(len(todo)), "inside_m3": v_in,
                       "undecided_m3": v_bd, "volume_lower_m3": lo_v, "volume_upper_m3": hi_v,
                       "elapsed_s": time.perf_counter() - t0})
        if progress:
            progress(f"level {level}: cell {side * 1e3:.1f} mm, {len(todo)} cells, volume in "
                     f"[{lo_v:.5f}, {hi_v:.5f}] m^3")
        last = level == max_levels - 1 or (hi_v > 0 and (hi_v - lo_v) / hi_v <= target_relative_bracket)
        if last:
            boundary.add(todo[undecided], side)
            bvb = frac
            break
        todo = _children(todo[undecided], side)
        side /= 2
    return TiltWorkspace(theta_max, inside, boundary, levels, time.perf_counter() - t0, lo, bvb)


def constant_orientation_workspace(geom: HexapodGeometry, rotation: FloatArray, *,
                                   joint_limits: tuple[FloatArray, FloatArray, float, float] | None = None,
                                   **kw: object) -> TiltWorkspace:
    """Constant-orientation workspace at rotation R: the six vertex spaces (exact stroke margins, so only
    the position cells bound the volume), and the Cardan joint cones when joint_limits =
    (base_axes (6, 3), platform_axes (6, 3) in the platform frame, base half-angle, platform half-angle).

    A joint angle moves by at most |dx| / d over a displacement dx when the leg is d long, so over a
    cell of half-diagonal h the margin (half-angle - angle) * (d - h) at the centre plays the role of
    the 1-Lipschitz stroke margin: >= h certifies the cell, <= -h excludes it.
    """
    r = np.asarray(rotation, dtype=np.float64)
    c = geom.base_joints - geom.platform_joints @ r.T

    def margins(points: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        m = orientation_margin(geom, points, r)
        if joint_limits is not None:
            base_axes, plat_axes, half_b, half_p = joint_limits
            legs = points[:, None, :] - c[None]  # (N, 6, 3) = p + R b_i - a_i
            d = np.linalg.norm(legs, axis=2)
            u = legs / d[:, :, None]
            ang_b = np.arccos(np.clip(np.einsum("nik,ik->ni", u, base_axes), -1, 1))
            ang_p = np.arccos(np.clip(np.einsum("nik,ik->ni", u, plat_axes @ r.T), -1, 1))
            scale = np.maximum(d - h, 1e-9)
            m_ang = np.minimum((half_b - ang_b) * scale, (half_p - ang_p) * scale).min(axis=1)
            m = np.minimum(m, m_ang)
        return m, m

    return tilt_workspace(geom, 0.0, margins=margins, **kw)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------- sphere
@dataclass(frozen=True)
class InscribedSphere:
    centre: FloatArray  # (3,), m
    radius: float  # certified: the ball is inside the workspace for every orientation of the cone
    radius_upper: float  # no ball centred at `centre` is larger than this
    radius_bound: float = float("inf")  # no ball anywhere in the workspace is larger than this


def inscribed_sphere(geom: HexapodGeometry, theta_max: float, ws: TiltWorkspace | None = None,
                     tolerance: float = 1e-4, starts: int = 3) -> InscribedSphere:
    """Largest ball inside the maximum tilt workspace, centre anywhere: maximises the certified lower
    bound of r* (fine orientation grid, slack ~0.1 mm) from the best inner cell, by a pattern search
    that halves its step down to `tolerance` (m)."""
    check_tilt(theta_max)
    fine = make_nested_cone(geom.platform_joints, theta_max)
    coarse = make_tilt_cone(geom.platform_joints, theta_max, 72, 4)

    def fine_margins(pts: FloatArray) -> tuple[FloatArray, FloatArray]:
        lo = np.full(len(pts), np.inf)
        up = np.full(len(pts), np.inf)
        for i in range(6):
            ex = leg_extremes_nested(fine, i, geom.base_joints[i], pts)
            lo = np.minimum(lo, np.minimum(ex[2] - geom.stroke_min[i], geom.stroke_max[i] - ex[3]))
            up = np.minimum(up, np.minimum(ex[0] - geom.stroke_min[i], geom.stroke_max[i] - ex[1]))
        return lo, up
    if ws is not None and len(ws.inside.centres):
        cand = ws.inside.centres
        m_lo, _ = cone_margins(geom, coarse, cand)
    else:  # candidates: a 50 mm grid over the level workspace, screened by the R = I margin first
        lo, hi = level_box(geom)
        axes = [np.arange(lo[d] + 0.025, hi[d], 0.05) for d in range(3)]
        cand = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        cand = cand[orientation_margin(geom, cand, np.eye(3)) > 0]
        if not len(cand):
            raise WorkspaceError("the level workspace is empty")
        m_lo, _ = cone_margins(geom, coarse, cand)
    order = np.argsort(m_lo)[::-1][:5]
    if not np.isfinite(m_lo[order[0]]) or m_lo[order[0]] <= 0:
        raise WorkspaceError(f"the maximum tilt workspace for {np.degrees(theta_max):.2f} deg is empty")
    dirs = np.concatenate([np.eye(3), -np.eye(3)])
    best_c, best_r = cand[order[0]], -np.inf

    def coarse_margins(pts: FloatArray) -> FloatArray:
        return cone_margins(geom, coarse, pts)[0]

    for start in cand[order[:starts]]:
        c = start.copy()
        step = 0.02
        # big steps on the cheap grid (its slack is far below the step), small ones on the fine grid
        for fn, stop in ((coarse_margins, 2e-3), (lambda pts: fine_margins(pts)[0], tolerance / 4)):
            r = float(fn(c[None])[0])
            while step >= stop:
                trial = c[None] + step * dirs
                vals = fn(trial)
                k = int(np.argmax(vals))
                if vals[k] > r:
                    c, r = trial[k], float(vals[k])
                else:
                    step /= 2
        if r > best_r:
            best_c, best_r = c, r
    lower, upper = (float(v[0]) for v in fine_margins(best_c[None]))
    for finer in ((720, 32), (1440, 64)):  # large tilts: finer orientation grids close the gap at the optimum
        if upper - lower <= tolerance:
            break
        fine = make_nested_cone(geom.platform_joints, theta_max, (36, 2), finer)
        lower, upper = (float(v[0]) for v in fine_margins(best_c[None]))
    radius = max(lower, best_r)
    # the bound on any ball: within the certification slack of the centre found plus 0.2 mm
    bound = sphere_radius_bound(geom, theta_max, radius, tolerance=(upper - radius) + 2e-4)
    return InscribedSphere(best_c, radius, upper, max(bound, upper))


def sphere_radius_bound(geom: HexapodGeometry, theta_max: float, radius: float, tolerance: float = 3e-4,
                        max_cells: int = 600_000) -> float:
    """An upper bound, within `tolerance` (m) of `radius` where it can, on the radius of every ball in
    the maximum tilt workspace: r* at a set of the cone's orientations bounds r* from above (fewer
    constraints) and is 1-Lipschitz, so a cell of half-diagonal h around c holds no centre better than
    r*_S(c) + h; cells that cannot beat radius + tolerance are dropped, the others split."""
    from hexapod_ros.core.workspace.cylinder import cone_samples, rotations_of

    rots = rotations_of(cone_samples(theta_max, 48))  # any subset of the cone bounds r* from above
    lo, hi = level_box(geom)
    side = 0.05
    axes = [np.arange(lo[d] + side / 2, hi[d], side) for d in range(3)]
    cells = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    closed, used = radius, 0

    def sampled(pts: FloatArray) -> FloatArray:
        m = np.full(len(pts), np.inf)
        for r in rots:
            m = np.minimum(m, orientation_margin(geom, pts, r))
        return m

    while len(cells):
        used += len(cells)
        h = side * np.sqrt(3) / 2
        ub = sampled(cells) + h
        if used > max_cells:
            return float(max(closed, ub.max()))
        done = ub <= radius + tolerance
        if done.any():
            closed = max(closed, float(ub[done].max()))
        cells = cells[~done]
        side /= 2
        q = side / 2
        offs = np.array([[sx, sy, sz] for sx in (-q, q) for sy in (-q, q) for sz in (-q, q)])
        cells = (cells[:, None, :] + offs[None]).reshape(-1, 3)
    return float(closed)


def _rows_in(rows: NDArray[np.int64], table: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Which integer rows (N, 3) occur in table (M, 3)."""
    if not len(table):
        return np.zeros(len(rows), dtype=bool)
    both = np.concatenate([table, rows])
    base = both.min(axis=0)
    span = both.max(axis=0) - base + 1
    key_t = np.ravel_multi_index((table - base).T, span)
    key_r = np.ravel_multi_index((rows - base).T, span)
    out: NDArray[np.bool_] = np.isin(key_r, key_t)
    return out


def _certified_grid(geom: HexapodGeometry, theta_max: float, ws: TiltWorkspace, cells: FloatArray, sides: FloatArray,
                    spacing: float) -> tuple[list[FloatArray], NDArray[np.bool_]]:
    """Grid axes and the (nx, ny, nz) mask of grid cubes certified inside (see inscribed_cylinder)."""
    lo = (cells - sides[:, None] / 2).min(axis=0)
    hi = (cells + sides[:, None] / 2).max(axis=0)
    first = ws.origin + (np.floor((lo - ws.origin) / spacing) + 0.5) * spacing
    axes = [np.arange(first[d], hi[d], spacing) for d in range(3)]
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    h = spacing * np.sqrt(3) / 2
    # the cube of a grid point lying wholly in an inside cell is inside; a point in no cell is outside
    inside_flat = np.zeros(len(grid), dtype=bool)
    unknown = np.zeros(len(grid), dtype=bool)
    for group, certain in ((ws.inside, True), (ws.boundary, False)):
        for side in np.unique(group.sides):
            ids = np.floor((group.centres[group.sides == side] - ws.origin) / side).astype(np.int64)
            pid = np.floor((grid - ws.origin) / side).astype(np.int64)
            member = _rows_in(pid, ids)
            if certain:
                off = grid - (ws.origin + (pid + 0.5) * side)
                whole = np.all(np.abs(off) + spacing / 2 <= side / 2 + 1e-12, axis=1)
                inside_flat |= member & whole
                unknown |= member & ~whole
            else:
                unknown |= member
    todo = np.flatnonzero(unknown & ~inside_flat)
    if todo.size:
        m_lo, _ = TwoStageMargins(geom, theta_max)(grid[todo], h)
        inside_flat[todo] = m_lo >= h
    inside = inside_flat.reshape(len(axes[0]), len(axes[1]), len(axes[2]))
    return axes, inside


# ---------------------------------------------------------------------------------------- cylinder
@dataclass(frozen=True)
class InscribedCylinder:
    centre: FloatArray  # (3,) centre of the cylinder (axis midpoint), m
    radius: float
    height: float

    @property
    def volume(self) -> float:
        return float(np.pi * self.radius**2 * self.height)


def inscribed_cylinder(geom: HexapodGeometry, theta_max: float, spacing: float = 0.01,
                       ws: TiltWorkspace | None = None) -> InscribedCylinder:
    """Maximal-volume vertical cylinder inside the maximum tilt workspace (axis anywhere).

    Points of a uniform grid (spacing s, rounded down to a power-of-two fraction of the octree's
    level-0 cell so the grid nests in the octree) carry a cube of side s that is inside the
    workspace when the cube lies in an inside octree cell or the certified lower bound of r* at the
    point is at least s*sqrt(3)/2. Per z slice, a 2-D Euclidean distance
    transform gives the largest disc over inside cubes at each grid column (disc radius = distance to
    the nearest non-inside centre minus s*sqrt(2)/2, a conservative bound); per column and radius
    the longest run of slices gives the height. The best (column, radius) maximises pi r^2 H.
    """
    from scipy.ndimage import distance_transform_edt

    check_tilt(theta_max)
    if ws is None:
        ws = tilt_workspace(geom, theta_max, max_levels=3)
    cells = np.concatenate([ws.inside.centres, ws.boundary.centres])
    sides = np.concatenate([ws.inside.sides, ws.boundary.sides])
    if not len(cells):
        raise WorkspaceError(f"the maximum tilt workspace for {np.degrees(theta_max):.2f} deg is empty")
    # a grid aligned with the octree, its spacing a power-of-two fraction of the level-0 side: every
    # grid cube then lies wholly in one octree cell, so inside cells need no evaluation
    side0 = ws.levels[0]["side_m"]
    spacing = side0 / 2 ** max(0, int(np.floor(np.log2(side0 / spacing))))
    while True:
        axes, inside = _certified_grid(geom, theta_max, ws, cells, sides, spacing)
        if inside.any() or spacing < 1e-3:
            break
        spacing /= 2  # a workspace smaller than the grid: refine
    if not inside.any():
        raise WorkspaceError(f"no certified inner cell down to {spacing * 1e3:.1f} mm for {np.degrees(theta_max):.2f} deg")
    disc = np.zeros(inside.shape)
    for k in range(inside.shape[2]):
        sl = np.pad(inside[:, :, k], 1)  # outside beyond the box
        dist = distance_transform_edt(sl)[1:-1, 1:-1] * spacing
        disc[:, :, k] = np.where(inside[:, :, k], dist - spacing * np.sqrt(2) / 2, 0.0)
    radii = np.unique(np.round(disc[disc > 0], 9))
    best: tuple[float, int, int, float, int, int] = (0.0, 0, 0, 0.0, 0, 0)  # volume, i, j, r, k0, k1
    nz = inside.shape[2]
    for r in radii[:: max(1, len(radii) // 200)]:
        ok = disc >= r - 1e-9  # (nx, ny, nz); radii were rounded to 1e-9 m
        cols = np.flatnonzero(ok.any(axis=2).ravel())
        if not cols.size:
            continue
        okc = ok.reshape(-1, nz)[cols]  # only columns that reach this radius somewhere
        # longest run of True along z per column
        run = np.zeros(len(cols), dtype=int)
        longest = np.zeros(len(cols), dtype=int)
        end = np.zeros(len(cols), dtype=int)
        for k in range(nz):
            run = np.where(okc[:, k], run + 1, 0)
            better = run > longest
            longest = np.where(better, run, longest)
            end = np.where(better, k, end)
        m = int(np.argmax(longest))
        ci, cj = (int(v) for v in np.unravel_index(int(cols[m]), inside.shape[:2]))
        vol = float(np.pi * r**2 * longest[m] * spacing)
        if vol > best[0]:
            best = (vol, ci, cj, float(r) - 1e-9, int(end[m] - longest[m] + 1), int(end[m]))
    _, i, j, r, k0, k1 = best
    height = (k1 - k0 + 1) * spacing
    z_mid = 0.5 * (axes[2][k0] + axes[2][k1])
    return InscribedCylinder(np.array([axes[0][i], axes[1][j], z_mid]), r, height)


# ---------------------------------------------------------------------------------------- singularity
@dataclass(frozen=True)
class SingularityCertificate:
    singularity_free: bool
    min_singular_value: float
    min_singular_value_at: FloatArray  # (6,) x, y, z (m), phi, theta, sigma (rad)
    worst_condition_number: float
    uncertified_cells: int
    cells: int
    orientations: int
    uncertified_at: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))  # (k, 3) cell centres, m


def singularity_certificate(geom: HexapodGeometry, ws: TiltWorkspace, covering_angle: float = 0.04
                            ) -> SingularityCertificate:
    """Certify sigma_min(J_n) > 0 over every cell of the workspace (inside and boundary) x every
    orientation cell of the tilt cone.

    |sigma_min(A) - sigma_min(B)| <= |A - B|_2, and each row of J_n = [u_i, (R b_i x u_i)/s] moves by at
    most L_p |dp| + L_R |dR| with L_p = sqrt(1 + (b/s)^2) / rho_min and
    L_R = (b / rho_min) sqrt(1 + (b/s)^2) + b / s (b = max |b_i|); the matrix by sqrt(6) times that.
    A cell passes when sigma_min at its centre and sample orientation exceeds that bound over the
    cell's half-diagonal and the cone's covering angle (about `covering_angle`, rad: the orientation
    grid is sized so that d_theta/2 and theta_max * d_alpha/2 are each at most half of it).
    """
    from hexapod_ros.core.model.kinematics import Kinematics

    kin = Kinematics(geom)
    n_theta = max(1, int(np.ceil(ws.theta_max / covering_angle)))
    n_alpha = max(1, int(np.ceil(np.pi * ws.theta_max / covering_angle)))
    cone = make_tilt_cone(geom.platform_joints, ws.theta_max, n_alpha, n_theta) if ws.theta_max > 0 else None
    rots = tilt_rotation(cone.alpha, cone.theta) if cone is not None else np.eye(3)[None]
    delta = cone.covering_angle if cone is not None else 0.0
    # cover the workspace by the level-0 octree cells holding any inside or undecided cell: octree
    # cells nest, so each one lies wholly in its level-0 ancestor
    cell_side = ws.levels[0]["side_m"]
    origin = ws.origin
    pts = np.concatenate([ws.inside.centres, ws.boundary.centres])
    idx = np.unique(np.floor((pts - origin) / cell_side).astype(np.int64), axis=0)
    cells = origin + (idx + 0.5) * cell_side
    sides = np.full(len(cells), cell_side)
    b = float(np.max(np.linalg.norm(geom.platform_joints, axis=1)))
    s = kin.length_scale
    rho = float(np.min(geom.stroke_min))
    lp = np.sqrt(6) * np.sqrt(1 + (b / s) ** 2) / rho
    lr = np.sqrt(6) * ((b / rho) * np.sqrt(1 + (b / s) ** 2) + b / s)
    need = lp * sides * np.sqrt(3) / 2 + lr * delta  # (cells,)
    smin_cell = np.full(len(cells), np.inf)
    worst_cond = 1.0
    best = (np.inf, np.zeros(6))
    for r in rots:
        sm = kin.singularity(cells, np.broadcast_to(r, (len(cells), 3, 3)))
        k = int(np.argmin(sm.min_singular_value))
        if sm.min_singular_value[k] < best[0]:
            from hexapod_ros.core.model.orientation import matrix_to_tt

            phi, th, sg = matrix_to_tt(r)
            best = (float(sm.min_singular_value[k]), np.r_[cells[k], phi, th, sg])
        worst_cond = max(worst_cond, float(np.max(sm.condition_number)))
        smin_cell = np.minimum(smin_cell, sm.min_singular_value)
    bad_mask = smin_cell <= need
    bad = int(np.sum(bad_mask))
    worst_first = np.argsort(smin_cell[bad_mask])[:20]
    return SingularityCertificate(bad == 0, best[0], best[1], worst_cond, bad, len(cells), len(rots),
                                  cells[bad_mask][worst_first])

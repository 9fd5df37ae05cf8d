"""The largest axis-aligned cube the workspace holds: the ISO 9283 test cube (§6.8) of the cell.

A cube is inside one leg's shell {rho_min <= |p - c_i(R)| <= rho_max} for every orientation R of a set
when, over the cube and the set,
  * the longest leg is short enough: |p - c_i(R)| is convex in p, so its maximum over the cube is at a
    vertex; over a tilt cone the certified dmax_upper at each of the 8 vertices bounds it (tilt_cone);
  * the shortest leg is long enough: at one orientation the nearest point of the cube to c_i is the
    clamp of c_i to the cube (exact); over a cone, per sub-cube of a 4 x 4 x 4 split, the certified
    dmin_lower at its centre minus its half-diagonal bounds it from below.
At one orientation (the work orientation) the test is exact. The side is found by bisection at a centre
(a smaller concentric cube is inside when a larger one is), the centre by a pattern search that
maximises it; `side_upper` is where the exact test at the cone's sampled orientations fails (no cube at
this centre is larger).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import WorkspaceError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.tilt_cone import NestedCone, leg_extremes_nested, make_nested_cone, tilt_rotation

CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)  # (8, 3)
_SPLIT = 4
SUB = (np.array([[i, j, k] for i in range(_SPLIT) for j in range(_SPLIT) for k in range(_SPLIT)],
                dtype=np.float64) + 0.5) / _SPLIT * 2 - 1  # (64, 3) sub-cube centres in [-1, 1]^3


@dataclass(frozen=True)
class InscribedCube:
    centre: FloatArray  # (3,) m
    side: float  # m, certified inside for every orientation of the set
    side_upper: float  # m, no axis-aligned cube at this centre is larger (sampled orientations, exact test)
    tilt_max: float  # rad, the orientation set: tilts 0..tilt_max, every azimuth, zero torsion (0: R = I)


def cube_inside_at(geom: HexapodGeometry, rotations: FloatArray, centre: FloatArray, side: float) -> bool:
    """Exact: the cube (centre (3,), side m) is inside the constant-orientation workspace of every
    rotation (K, 3, 3) given."""
    h = side / 2
    c = np.asarray(centre, dtype=np.float64)
    if c[2] - h <= 0.0:
        return False
    joints = geom.base_joints[None] - np.einsum("kij,lj->kli", np.asarray(rotations), geom.platform_joints)  # (K, 6, 3)
    verts = c + h * CORNERS  # (8, 3)
    far = np.linalg.norm(verts[None, None] - joints[:, :, None], axis=-1).max(axis=2)  # (K, 6)
    near_pt = np.clip(joints, c - h, c + h)
    near = np.linalg.norm(near_pt - joints, axis=-1)  # (K, 6)
    return bool(np.all(far <= geom.stroke_max) and np.all(near >= geom.stroke_min))


def cube_inside_cone(geom: HexapodGeometry, cone: NestedCone, centre: FloatArray, side: float) -> bool:
    """Certified: the cube is inside the workspace for every orientation of the tilt cone."""
    h = side / 2
    c = np.asarray(centre, dtype=np.float64)
    if c[2] - h <= 0.0:
        return False
    verts = c + h * CORNERS
    subs = c + h * SUB
    h_sub = h / _SPLIT * np.sqrt(3.0)
    for i in range(6):
        dmax_up = leg_extremes_nested(cone, i, geom.base_joints[i], verts)[3]
        if np.any(dmax_up > geom.stroke_max[i]):
            return False
        dmin_lo = leg_extremes_nested(cone, i, geom.base_joints[i], subs)[2]
        if np.any(dmin_lo - h_sub < geom.stroke_min[i]):
            return False
    return True


def _largest_side(inside: Callable[[FloatArray, float], bool], centre: FloatArray, hi: float,
                  tolerance: float) -> float:
    """Bisection of the side at a centre (`inside(centre, side)` is monotone in the side); 0 if not even
    a cube of `tolerance` fits."""
    if not inside(centre, tolerance):
        return 0.0
    lo = tolerance
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if inside(centre, mid):
            lo = mid
        else:
            hi = mid
    return lo


def inscribed_cube(geom: HexapodGeometry, tilt_max: float, start: FloatArray, tolerance: float = 2e-4,
                   side_max: float = 1.0, rotation: FloatArray | None = None) -> InscribedCube:
    """The largest axis-aligned cube inside the workspace for tilts up to tilt_max (rad; 0 = the level
    platform only), found from `start` (3,) (e.g. the inscribed sphere's centre) by a pattern search of
    its centre; side certified to `tolerance` (m). `rotation` (3, 3), with tilt_max 0: the constant
    orientation to hold instead of the level one (a tilted test cube)."""
    if not (np.isfinite(tilt_max) and 0.0 <= tilt_max < np.pi / 2):
        raise WorkspaceError(f"tilt_max must be in [0, 90) deg, got {np.degrees(tilt_max)} deg")
    if rotation is not None and tilt_max != 0.0:
        raise WorkspaceError("inscribed_cube: a constant rotation or a tilt cone, not both")
    if tilt_max == 0.0:
        rot = (np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64).reshape(3, 3))[None]

        def inside(c: FloatArray, s: float) -> bool:
            return cube_inside_at(geom, rot, c, s)
        sampled = rot
    else:
        cone = make_nested_cone(geom.platform_joints, tilt_max)

        def inside(c: FloatArray, s: float) -> bool:
            return cube_inside_cone(geom, cone, c, s)
        sampled = tilt_rotation(cone.fine.alpha, cone.fine.theta)
    c = np.asarray(start, dtype=np.float64).copy()
    best = _largest_side(inside, c, side_max, tolerance)
    if best == 0.0:
        raise WorkspaceError(f"no cube of {tolerance * 1e3:.2f} mm fits at the start {np.round(c * 1e3, 1)} mm")
    dirs = np.concatenate([np.eye(3), -np.eye(3)])
    step = 0.02
    while step >= tolerance:
        moved = False
        for d in dirs:
            trial = c + step * d
            if inside(trial, best + tolerance):  # only a centre that holds a larger cube is a move
                s = _largest_side(inside, trial, side_max, tolerance)
                if s > best:
                    c, best, moved = trial, s, True
                    break
        if not moved:
            step /= 2
    upper = _largest_side(lambda cc, s: cube_inside_at(geom, sampled, cc, s), c, side_max, tolerance / 4)
    return InscribedCube(c, best, max(upper + tolerance / 4, best), tilt_max)

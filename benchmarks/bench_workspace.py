"""Workspace and guard benchmarks (issue 3). Prints one JSON object.

- maximum tilt workspace at 10 deg: time until the certified volume bracket is within 1 %, with the
  octree trace, next to a brute-force voxel count at the same finest resolution in the same run
  (voxel centres tested leg by leg against a fixed orientation sample; uncertified);
- inscribed sphere to 0.1 mm (given the workspace, and from scratch);
- the maximal vertical cylinder at 0, 5, 10, 15 deg (issue 14): certified volume, its upper bound and
  the time, next to the grid method of before (12.5 mm octree grid) in the same run; targets >= 0.063 m^3
  at 0 deg and >= 0.0088 m^3 at 10 deg, each within 0.5 % of its upper bound, <= 5 s per tilt;
- the torsion-free workspace at 10 deg: bracket width and time (target <= 5 % in <= 30 s), next to the
  point-decided octree it replaces;
- the 0..20 deg sweep (workspace, sphere, cylinder, singularity certificate per tilt);
- guard check throughput in batch.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hexapod_ros.cli.workspace_report import sweep
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.workspace.analysis import (
    inscribed_cylinder,
    inscribed_sphere,
    level_box,
    tilt_workspace,
)
from hexapod_ros.core.workspace.cylinder import maximal_cylinder
from hexapod_ros.core.workspace.tilt_cone import make_tilt_cone, tilt_rotation
from hexapod_ros.core.workspace.torsion_free import torsion_free_box, torsion_free_margin_bounds
from hexapod_ros.core.workspace.torsion_free_volume import torsion_free_cell_volume_bounds, torsion_free_cell_volumes
from hexapod_ros.resources import default_geometry_file


def bench_torsion_free(geom: Any, theta: float) -> dict[str, Any]:
    """The torsion-free workspace at `theta` as `hexapod workspace --torsion-free` computes it (octree to
    50 mm, then second-order volumes of the 25 mm cells from 12.5 mm sub-cubes), next to the point-decided
    octree to 12.5 mm cells (the method before) and the first-order sampled baseline, in the same run."""
    box = torsion_free_box(geom)
    t0 = time.perf_counter()
    torsion_free_cell_volumes(geom, theta, np.array([[0.0, 0.0, 1.18], [0.3, 0.0, 1.1]]), 0.025)
    t_compile = time.perf_counter() - t0  # numba compiles (or loads its cache) on the first call
    t0 = time.perf_counter()
    tf = tilt_workspace(geom, theta, target_relative_bracket=0.05, max_levels=2,
                        margins=torsion_free_margin_bounds(geom, theta), box=box,
                        cell_volumes=torsion_free_cell_volume_bounds(geom, theta, n_sub=2))
    t_tf = time.perf_counter() - t0
    t0 = time.perf_counter()
    before = tilt_workspace(geom, theta, target_relative_bracket=0.05, max_levels=3, fractional=False,
                            margins=torsion_free_margin_bounds(geom, theta), box=box)
    t_before = time.perf_counter() - t0
    t0 = time.perf_counter()
    base = tilt_workspace(geom, theta, target_relative_bracket=0.05, max_levels=3,
                          margins=first_order_torsion_margins(geom, theta))
    t_base = time.perf_counter() - t0
    return {"volume_bounds_m3": list(tf.volume_bounds), "relative_bracket": tf.relative_bracket,
            "finest_cell_mm": tf.levels[-1]["side_m"] * 1e3 / 2, "method": "second-order cell volumes",
            "levels": [{k: lv[k] for k in ("side_m", "volume_lower_m3", "volume_upper_m3", "elapsed_s")}
                       for lv in tf.levels],
            "seconds": t_tf, "seconds_first_call_compile": t_compile, "target_bracket": 0.05, "target_s": 30.0,
            "before_point_decided_octree": {"volume_bounds_m3": list(before.volume_bounds),
                                            "relative_bracket": before.relative_bracket,
                                            "finest_cell_mm": before.levels[-1]["side_m"] * 1e3,
                                            "seconds": t_before},
            "baseline_first_order": {"volume_bounds_m3": list(base.volume_bounds),
                                     "relative_bracket": base.relative_bracket,
                                     "finest_cell_mm": base.levels[-1]["side_m"] * 1e3, "seconds": t_base}}


def first_order_torsion_margins(geom: Any, theta_max: float, n_alpha: int = 24, n_theta: int = 3,
                         n_sigma: int = 13, sigma_max: float = np.radians(30.0)
                         ) -> Callable[[FloatArray, float], tuple[FloatArray, FloatArray]]:
    """The baseline (hexapod_ros before the branch and bound of core.workspace.torsion_free).

    Margins of the larger set where the torsion may be chosen per tilt direction (|sigma| <= sigma_max).

    r_tf(p) = min over directions of max over sigma of the margin at R(direction) Rz(sigma).
    Lower bound: per direction cell (covering angle delta), the best sampled torsion minus |b| delta
    (that torsion then serves the whole cell). Upper bound: sampled directions, best sampled torsion
    plus |b| * (sigma step / 2) (no torsion between samples does better than that).
    These are first-order bounds: the bracket is wide unless the grids are fine (costly).
    """
    cone = make_tilt_cone(geom.platform_joints, theta_max, n_alpha, n_theta)
    sig = np.linspace(-sigma_max, sigma_max, n_sigma)
    rz = np.zeros((n_sigma, 3, 3))
    rz[:, 0, 0] = rz[:, 1, 1] = np.cos(sig)
    rz[:, 0, 1], rz[:, 1, 0] = -np.sin(sig), np.sin(sig)
    rz[:, 2, 2] = 1.0
    rots = tilt_rotation(cone.alpha, cone.theta)  # (S, 3, 3)
    full = np.einsum("sij,tjk->stik", rots, rz)  # (S, T, 3, 3)
    c = geom.base_joints[None, None] - np.einsum("stij,lj->stli", full, geom.platform_joints)  # (S, T, 6, 3)
    bmax = float(np.max(np.linalg.norm(geom.platform_joints, axis=1)))
    delta = cone.covering_angle
    dsig = (sig[1] - sig[0]) / 2 if n_sigma > 1 else 0.0

    def margins(points: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
        out_lo = np.empty(len(points))
        for s in range(0, len(points), 256):
            p = points[s : s + 256]
            d = np.linalg.norm(p[:, None, None, None, :] - c[None], axis=-1)  # (n, S, T, 6)
            m = np.minimum(d - geom.stroke_min, geom.stroke_max - d).min(axis=-1)  # (n, S, T)
            best = m.max(axis=2)  # best torsion per direction
            out_lo[s : s + 256] = best.min(axis=1)
        below = points[:, 2] <= 0
        return (np.where(below, -np.inf, out_lo - bmax * delta), np.where(below, -np.inf, out_lo + bmax * dsig))

    return margins

def brute_voxels(geom: Any, theta: float, side: float) -> dict[str, Any]:
    t0 = time.perf_counter()
    lo, hi = level_box(geom)
    axes = [np.arange(lo[d] + side / 2, hi[d], side) for d in range(3)]
    cone = make_tilt_cone(geom.platform_joints, theta, 72, 4)  # 360 orientations incl. the extreme tilt
    rots = cone.rotations
    count = 0
    for x in axes[0]:
        yz = np.stack([g.ravel() for g in np.meshgrid(axes[1], axes[2], indexing="ij")], axis=1)
        pts = np.column_stack([np.full(len(yz), x), yz])
        ok = pts[:, 2] > 0
        for r in rots:
            if not ok.any():
                break
            c = geom.base_joints - geom.platform_joints @ r.T
            d = np.linalg.norm(pts[ok][:, None, :] - c[None], axis=2)
            good = np.all((d >= geom.stroke_min) & (d <= geom.stroke_max), axis=1)
            idx = np.flatnonzero(ok)
            ok[idx[~good]] = False
        count += int(ok.sum())
    return {"voxel_mm": side * 1e3, "orientations": len(rots), "volume_m3": count * side**3,
            "elapsed_s": time.perf_counter() - t0, "certified": False}


def bench_cylinders(geom: Any) -> list[dict[str, Any]]:
    rows = []
    targets = {0.0: 0.063, 10.0: 0.0088}
    for tilt in (0.0, 5.0, 10.0, 15.0):
        theta = np.radians(tilt)
        t0 = time.perf_counter()
        ws = tilt_workspace(geom, theta, target_relative_bracket=0.01, max_levels=3)
        grid = inscribed_cylinder(geom, theta, 0.01, ws)
        t_grid = time.perf_counter() - t0
        t0 = time.perf_counter()
        cyl = maximal_cylinder(geom, theta)
        t_cyl = time.perf_counter() - t0
        rows.append({"tilt_deg": tilt,
                     "certified": {"volume_m3": cyl.volume, "volume_upper_m3": cyl.volume_upper,
                                   "relative_gap": cyl.relative_gap, "radius_mm": cyl.radius * 1e3,
                                   "height_mm": cyl.height * 1e3, "seconds": t_cyl,
                                   "certified_height_evaluations": cyl.evaluations},
                     "grid_method_before": {"volume_m3": grid.volume, "radius_mm": grid.radius * 1e3,
                                            "height_mm": grid.height * 1e3, "seconds_with_its_workspace": t_grid},
                     "gain": cyl.volume / grid.volume - 1.0 if grid.volume > 0 else None,
                     "target_volume_m3": targets.get(tilt), "target_gap": 0.005, "target_s": 5.0})
    return rows


def main() -> int:
    geom = load_geometry(default_geometry_file())
    kin = Kinematics(geom)
    out: dict[str, Any] = {"benchmark": "workspace", "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    theta = np.radians(10.0)
    print("tilt workspace 10 deg ...", file=sys.stderr)
    ws = tilt_workspace(geom, theta, target_relative_bracket=0.01, max_levels=5)
    lo, hi = ws.volume_bounds
    trace = [{k: v for k, v in lvl.items()} for lvl in ws.levels]
    first_1pct = next((lv["elapsed_s"] for lv in trace
                       if (lv["volume_upper_m3"] - lv["volume_lower_m3"]) / lv["volume_upper_m3"] <= 0.01), None)
    out["tilt_workspace_10deg"] = {"volume_bounds_m3": [lo, hi], "relative_bracket": ws.relative_bracket,
                                   "seconds_to_1_percent": first_1pct, "elapsed_s": ws.elapsed_s, "levels": trace,
                                   "target_s": 2.0}
    print("brute-force voxels ...", file=sys.stderr)
    out["tilt_workspace_10deg"]["brute_force_same_resolution"] = brute_voxels(geom, theta, ws.levels[-1]["side_m"])
    print("sphere ...", file=sys.stderr)
    t0 = time.perf_counter()
    sp = inscribed_sphere(geom, theta, ws)
    t_given = time.perf_counter() - t0
    t0 = time.perf_counter()
    sp2 = inscribed_sphere(geom, theta)
    t_scratch = time.perf_counter() - t0
    out["inscribed_sphere_10deg"] = {"radius_mm": sp.radius * 1e3, "radius_upper_mm": sp.radius_upper * 1e3,
                                     "centre_mm": (sp.centre * 1e3).tolist(), "seconds_given_workspace": t_given,
                                     "seconds_from_scratch": t_scratch, "radius_from_scratch_mm": sp2.radius * 1e3,
                                     "target_s": 1.0}
    print("cylinders ...", file=sys.stderr)
    out["maximal_cylinder"] = bench_cylinders(geom)
    print("torsion-free workspace 10 deg ...", file=sys.stderr)
    out["torsion_free_10deg"] = bench_torsion_free(geom, theta)
    print("sweep 0..20 deg ...", file=sys.stderr)
    t0 = time.perf_counter()
    rows = []
    for row in sweep(geom, [float(t) for t in range(0, 21)], min_cell_mm=25.0):
        rows.append({"tilt_deg": row["tilt_deg"], "volume_m3": row["volume_m3"], "bracket": row["relative_bracket"],
                     "sphere_radius_mm": row["sphere"]["radius_mm"], "sphere_z_mm": row["sphere"]["center_mm"][2],
                     "cylinder_radius_mm": row["cylinder"]["radius_mm"], "cylinder_height_mm": row["cylinder"]["height_mm"],
                     "singularity_free": row["singularity_free"]})
    out["sweep_0_20deg"] = {"seconds": time.perf_counter() - t0, "rows": rows, "target_s": 30.0,
                            "processes": min(4, os.cpu_count() or 1)}
    print("guard throughput ...", file=sys.stderr)
    guard = Guard(kin)
    rng = np.random.default_rng(0)
    n = 200_000
    p = kin.home_position + rng.uniform(-0.3, 0.3, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.3, n), rng.uniform(-0.3, 0.3, n))
    guard.check(p[:1000], r[:1000])
    t0 = time.perf_counter()
    for s in range(0, n, 20_000):
        guard.check(p[s : s + 20_000], r[s : s + 20_000])
    dt = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(500):
        guard.check(p[k : k + 1], r[k : k + 1])
    single = (time.perf_counter() - t0) / 500
    out["guard"] = {"batch_us_per_pose": dt / n * 1e6, "single_pose_us": single * 1e6, "target_us_per_pose": 50.0}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

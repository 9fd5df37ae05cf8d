"""Workspace analysis at the human edge: numbers (mm, m^3, degrees) and pictures (matplotlib, Agg).

Used by `hexapod workspace` and `hexapod workspace-sweep`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.errors import HexapodError
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.workspace.analysis import (
    TiltWorkspace,
    inscribed_sphere,
    singularity_certificate,
    tilt_workspace,
)
from hexapod_ros.core.workspace.cylinder import maximal_cylinder, tallest_cylinder, widest_cylinder
from hexapod_ros.core.workspace.torsion_free import torsion_free_box, torsion_free_margin_bounds
from hexapod_ros.core.workspace.torsion_free_volume import torsion_free_cell_volume_bounds

#: the torsion-free set's last cells are split into this many sub-cubes a side for their volumes
TORSION_FREE_SUB_CUBES = 2


def analyse(geom: HexapodGeometry, tilt_deg: float, *, torsion_free: bool = False, min_cell_mm: float = 12.5,
            target_relative_bracket: float = 0.01, progress: Callable[[str], None] | None = None,
            cylinder_radius_mm: float | None = None, cylinder_height_mm: float | None = None
            ) -> tuple[dict[str, Any], TiltWorkspace]:
    """Maximum tilt workspace for tilt_deg, its inscribed sphere and cylinder, singularity certificate."""
    theta = float(np.radians(tilt_deg))
    t0 = time.perf_counter()
    levels = max(1, round(np.log2(50.0 / min_cell_mm)) + 1)
    # torsion free: G(p) = min over tilts of max over torsions of the stroke margin, bounded by branch
    # and bound over tilts and torsions (core.workspace.torsion_free), in a box that holds positions
    # reached only with a torsion; the last level's cells (sub-cubes of min_cell_mm) get second-order
    # certified volumes (core.workspace.torsion_free_volume) instead of a point decision
    if torsion_free:
        ws = tilt_workspace(geom, theta, target_relative_bracket=target_relative_bracket, max_levels=max(2, levels - 1),
                            margins=torsion_free_margin_bounds(geom, theta), progress=progress,
                            box=torsion_free_box(geom),
                            cell_volumes=torsion_free_cell_volume_bounds(geom, theta, n_sub=TORSION_FREE_SUB_CUBES))
    else:
        ws = tilt_workspace(geom, theta, target_relative_bracket=target_relative_bracket, max_levels=levels,
                            progress=progress)
    t_ws = time.perf_counter() - t0
    sphere = inscribed_sphere(geom, theta, None if torsion_free else ws)
    t_sp = time.perf_counter() - t0 - t_ws
    cyl = maximal_cylinder(geom, theta)  # continuous, certified, with an upper bound (core.workspace.cylinder)
    t_cyl = time.perf_counter() - t0 - t_ws - t_sp
    cert = singularity_certificate(geom, ws)
    lo, hi = ws.volume_bounds
    out: dict[str, Any] = {
        "tilt_deg": tilt_deg,
        "torsion": "free per direction (|sigma| <= 30 deg)" if torsion_free else "zero",
        "volume_m3": ws.volume,
        "volume_bounds_m3": [lo, hi],
        "relative_bracket": ws.relative_bracket,
        "finest_cell_mm": ws.levels[-1]["side_m"] * 1e3 / (TORSION_FREE_SUB_CUBES if torsion_free else 1),
        "volume_method": ("octree, then second-order certified volumes of the last cells (semiconcave lower, "
                          "semiconvex upper bounds)" if torsion_free else "octree with certified partial volumes"),
        "sphere": {"center_mm": [float(v) for v in sphere.centre * 1e3], "radius_mm": sphere.radius * 1e3,
                   "radius_upper_mm": sphere.radius_upper * 1e3,  # no ball centred there is larger
                   "radius_bound_mm": sphere.radius_bound * 1e3},  # no ball anywhere is larger
        "cylinder": {"center_mm": [float(v) for v in cyl.centre * 1e3], "radius_mm": cyl.radius * 1e3,
                     "height_mm": cyl.height * 1e3, "volume_m3": cyl.volume,
                     "volume_upper_m3": cyl.volume_upper,  # no vertical cylinder in the workspace is larger
                     "relative_gap": cyl.relative_gap, "certified": True},
        "singularity_free": cert.singularity_free,
        "singularity": {"min_singular_value": cert.min_singular_value,
                        "at": {"x_mm": float(cert.min_singular_value_at[0] * 1e3),
                               "y_mm": float(cert.min_singular_value_at[1] * 1e3),
                               "z_mm": float(cert.min_singular_value_at[2] * 1e3),
                               "phi_deg": float(np.degrees(cert.min_singular_value_at[3])),
                               "theta_deg": float(np.degrees(cert.min_singular_value_at[4])),
                               "sigma_deg": float(np.degrees(cert.min_singular_value_at[5]))},
                        "worst_condition_number": cert.worst_condition_number,
                        "uncertified_cells": cert.uncertified_cells, "cells": cert.cells,
                        "uncertified_at_mm": [[float(v) for v in c * 1e3] for c in cert.uncertified_at],
                        "orientations": cert.orientations},
        "elapsed_s": {"workspace": t_ws, "sphere": t_sp, "cylinder": t_cyl, "total": time.perf_counter() - t0},
        "geometry": geom.name,
    }
    if cylinder_radius_mm is not None:
        tall = tallest_cylinder(geom, theta, cylinder_radius_mm * 1e-3)
        out["cylinder_of_radius"] = {"radius_mm": tall.radius * 1e3, "height_mm": tall.height * 1e3,
                                     "height_upper_mm": tall.height_upper * 1e3,
                                     "center_mm": [float(v) for v in tall.centre * 1e3]}
    if cylinder_height_mm is not None:
        wide = widest_cylinder(geom, theta, cylinder_height_mm * 1e-3)
        out["cylinder_of_height"] = {"height_mm": wide.height * 1e3, "radius_mm": wide.radius * 1e3,
                                     "radius_upper_mm": wide.radius_upper * 1e3,
                                     "center_mm": [float(v) for v in wide.centre * 1e3]}
    if torsion_free:
        out["note"] = ("the sphere and the cylinder are those of the zero-torsion set: inside the torsion-free set "
                       "(which holds it) but not maximal in it")
    return out, ws


def plot_workspace(ws: TiltWorkspace, result: dict[str, Any], outdir: Path) -> list[Path]:
    """Slices (xy at the sphere centre height, xz at y = 0) and a 3-D view of the inner cells (Fig. 4-5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    tilt = result["tilt_deg"]
    files = []
    zc = result["sphere"]["center_mm"][2] / 1e3
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, (i, j, k, val, lab) in zip(axes, [(0, 1, 2, zc, "z"), (0, 2, 1, 0.0, "y")], strict=False):
        for cells, colour, name in ((ws.inside, "tab:green", "certified inside"),
                                    (ws.boundary, "tab:orange", "undecided")):
            sel = np.abs(cells.centres[:, k] - val) <= cells.sides / 2
            ax.scatter(cells.centres[sel, i] * 1e3, cells.centres[sel, j] * 1e3, s=(cells.sides[sel] * 1e3) ** 2 / 8,
                       marker="s", c=colour, label=name, linewidths=0)
        ax.set_xlabel(f"{'xyz'[i]} (mm)")
        ax.set_ylabel(f"{'xyz'[j]} (mm)")
        ax.set_aspect("equal")
        ax.set_title(f"slice {lab} = {val * 1e3:.1f} mm")
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"maximum tilt workspace, tilt <= {tilt:g} deg: volume in "
                 f"[{result['volume_bounds_m3'][0]:.4f}, {result['volume_bounds_m3'][1]:.4f}] m^3")
    f = outdir / f"workspace_slices_tilt{tilt:g}.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)
    fig = plt.figure(figsize=(7, 6))
    ax3 = fig.add_subplot(projection="3d")
    c = ws.boundary.centres if len(ws.boundary.centres) else ws.inside.centres
    c = c[:: max(1, len(c) // 20000)]
    ax3.scatter(c[:, 0] * 1e3, c[:, 1] * 1e3, c[:, 2] * 1e3, s=1, c=c[:, 2], cmap="viridis")
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title(f"maximum tilt workspace surface, tilt <= {tilt:g} deg")
    f = outdir / f"workspace_3d_tilt{tilt:g}.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)
    return files


def plot_sweep(rows: list[dict[str, Any]], outdir: Path) -> list[Path]:
    """The paper's Fig. 7 (sphere radius and centre vs tilt) and Fig. 9 (cylinder radius, height, volume,
    centre), each optimum drawn with its certified bound (no sphere or cylinder is larger)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir.mkdir(parents=True, exist_ok=True)
    t = [r["tilt_deg"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].plot(t, [r["sphere"]["radius_mm"] for r in rows], "o-", ms=3, label="certified inscribed sphere")
    if all("radius_bound_mm" in r["sphere"] for r in rows):
        ax[0].plot(t, [r["sphere"]["radius_bound_mm"] for r in rows], "k--", lw=0.8, label="bound: no ball is larger")
    ax[0].set_xlabel("maximum tilt (deg)")
    ax[0].set_ylabel("radius of the maximal inscribed sphere (mm)")
    ax[0].legend(fontsize=8)
    for k, name in enumerate("xyz"):
        ax[1].plot(t, [r["sphere"]["center_mm"][k] for r in rows], "o-", ms=3, label=name)
    ax[1].set_xlabel("maximum tilt (deg)")
    ax[1].set_ylabel("sphere centre (mm)")
    ax[1].legend()
    fig.suptitle("maximal inscribed sphere vs tilt (cf. paper Fig. 7)")
    fig.tight_layout()
    f7 = outdir / "sweep_sphere.png"
    fig.savefig(f7, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(1, 4, figsize=(19, 4.5))
    ax[0].plot(t, [r["cylinder"]["radius_mm"] for r in rows], "o-", ms=3)
    ax[0].set_ylabel("cylinder radius (mm)")
    ax[1].plot(t, [r["cylinder"]["height_mm"] for r in rows], "o-", ms=3)
    ax[1].set_ylabel("cylinder height (mm)")
    ax[2].plot(t, [r["cylinder"]["volume_m3"] for r in rows], "o-", ms=3, label="certified cylinder")
    if all("volume_upper_m3" in r["cylinder"] for r in rows):
        ax[2].plot(t, [r["cylinder"]["volume_upper_m3"] for r in rows], "k--", lw=0.8,
                   label="bound: no vertical cylinder is larger")
    ax[2].set_ylabel("cylinder volume (m^3)")
    ax[2].set_yscale("log")
    ax[2].legend(fontsize=8)
    for k, name in enumerate("xyz"):
        ax[3].plot(t, [r["cylinder"]["center_mm"][k] for r in rows], "o-", ms=3, label=name)
    ax[3].set_ylabel("cylinder centre (mm)")
    ax[3].legend()
    for a in ax:
        a.set_xlabel("maximum tilt (deg)")
    fig.suptitle("maximal-volume inscribed vertical cylinder vs tilt (cf. paper Fig. 9)")
    fig.tight_layout()
    f9 = outdir / "sweep_cylinder.png"
    fig.savefig(f9, dpi=110)
    plt.close(fig)
    return [f7, f9]


def _one_blas_thread() -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _sweep_one(args: tuple[HexapodGeometry, float, float]) -> dict[str, Any]:
    geom, tilt, min_cell_mm = args
    try:
        row, _ = analyse(geom, tilt, min_cell_mm=min_cell_mm)
    except HexapodError as exc:
        row = {"tilt_deg": tilt, "error": str(exc)}
    return row


def sweep(geom: HexapodGeometry, tilts_deg: list[float], *, min_cell_mm: float = 25.0, workers: int = 0,
          progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """analyse() over several tilts, in `workers` processes (0: one per core, at most 4), in tilt order."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    n = workers or max(1, min(4, os.cpu_count() or 1))
    jobs = [(geom, float(t), min_cell_mm) for t in tilts_deg]
    rows: list[dict[str, Any]] = []
    if n == 1:
        for k, job in enumerate(jobs):
            rows.append(_sweep_one(job))
            if progress:
                progress(f"tilt {job[1]:g} deg done ({k + 1}/{len(jobs)})")
        return rows
    # each worker keeps BLAS to one thread so the processes do not compete for the cores
    with ProcessPoolExecutor(max_workers=n, initializer=_one_blas_thread) as pool:
        for k, row in enumerate(pool.map(_sweep_one, jobs)):
            rows.append(row)
            if progress:
                progress(f"tilt {row['tilt_deg']:g} deg done ({k + 1}/{len(jobs)})")
    return rows

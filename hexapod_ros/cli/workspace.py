"""`hexapod workspace` and `hexapod workspace-sweep`: the maximum tilt workspace (paper §2.3-2.4),
its certified volume bounds, inscribed sphere and cylinder and singularity certificate, with plots.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.cli.common import CliError, add_common, model_of, progress_of, report
from hexapod_ros.core.errors import HexapodError


def register(sub: Any) -> None:
    ws = sub.add_parser("workspace", help="maximum tilt workspace, inscribed sphere and cylinder, singularities")
    ws.add_argument("--tilt", type=float, required=True, help="maximum tilt (deg)")
    ws.add_argument("--torsion-free", action="store_true", help="torsion chosen per tilt direction (|sigma| <= 30 deg)")
    ws.add_argument("--plot", metavar="DIR", help="write PNG slices and a 3-D view to DIR")
    ws.add_argument("--min-cell-mm", type=float, default=12.5, help="finest octree cell (mm, default 12.5)")
    ws.add_argument("--cylinder-radius-mm", type=float, metavar="R",
                    help="also the tallest vertical cylinder of this radius (mm), with its bound")
    ws.add_argument("--cylinder-height-mm", type=float, metavar="H",
                    help="also the widest vertical cylinder of this height (mm), with its bound")
    add_common(ws)
    ws.set_defaults(run=run_workspace)

    sw = sub.add_parser("workspace-sweep", help="workspace measures over tilts 0..--tilt-max")
    sw.add_argument("--tilt-max", type=float, default=20.0, help="largest tilt (deg, default 20)")
    sw.add_argument("--step", type=float, default=1.0, help="tilt step (deg, default 1)")
    sw.add_argument("--plot", metavar="DIR", help="write the Fig. 7 / Fig. 9 curves as PNG to DIR")
    sw.add_argument("--workers", type=int, default=0, help="processes (default: one per core, at most 4)")
    sw.add_argument("--min-cell-mm", type=float, default=25.0, help="finest octree cell (mm, default 25)")
    add_common(sw)
    sw.set_defaults(run=run_sweep)


def _tilt_arg(value: float, name: str = "--tilt") -> float:
    if not math.isfinite(value) or not 0.0 <= value <= 60.0:
        raise CliError(f"{name} must be a finite tilt in [0, 60] deg, got {value}")
    return value


def run_workspace(args: argparse.Namespace) -> int:
    from hexapod_ros.cli.workspace_report import analyse, plot_workspace

    tilt = _tilt_arg(args.tilt)
    if not math.isfinite(args.min_cell_mm) or not 0.5 <= args.min_cell_mm <= 50.0:
        raise CliError(f"--min-cell-mm must be in [0.5, 50] mm, got {args.min_cell_mm}")
    for name in ("cylinder_radius_mm", "cylinder_height_mm"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and 0.0 < v < 5000.0):
            raise CliError(f"--{name.replace('_', '-')} must be a positive length below 5000 mm, got {v}")
    kin = model_of(args.geometry).kin
    try:
        out, ws = analyse(kin.geometry, tilt, torsion_free=args.torsion_free, min_cell_mm=args.min_cell_mm,
                          progress=progress_of(args), cylinder_radius_mm=args.cylinder_radius_mm,
                          cylinder_height_mm=args.cylinder_height_mm)
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    if args.plot:
        out["plots"] = [str(f) for f in plot_workspace(ws, out, Path(args.plot))]
    return report(args, out, 0, _print_workspace)


def run_sweep(args: argparse.Namespace) -> int:
    from hexapod_ros.cli.workspace_report import plot_sweep, sweep

    top = _tilt_arg(args.tilt_max, "--tilt-max")
    if not math.isfinite(args.step) or not 0.1 <= args.step <= 60:
        raise CliError(f"--step must be in [0.1, 60] deg, got {args.step}")
    if args.workers < 0:
        raise CliError(f"--workers must be >= 0, got {args.workers}")
    kin = model_of(args.geometry).kin
    tilts = np.arange(0.0, top + 1e-9, args.step)
    rows = sweep(kin.geometry, [float(t) for t in tilts], min_cell_mm=args.min_cell_mm, workers=args.workers,
                 progress=progress_of(args))
    good = [r for r in rows if "error" not in r]
    out: dict[str, Any] = {"geometry": kin.geometry.name, "tilts_deg": [float(t) for t in tilts], "rows": rows}
    if args.plot and good:
        out["plots"] = [str(f) for f in plot_sweep(good, Path(args.plot))]
    return report(args, out, 0, _print_sweep)


def _print_workspace(out: dict[str, Any]) -> None:
    lo, hi = out["volume_bounds_m3"]
    sp, cy, sg = out["sphere"], out["cylinder"], out["singularity"]
    print(f"maximum tilt workspace, tilt <= {out['tilt_deg']:g} deg, torsion {out['torsion']}:")
    print(f"  volume {out['volume_m3']:.5f} m^3, certified bounds [{lo:.5f}, {hi:.5f}] m^3 "
          f"(bracket {out['relative_bracket'] * 100:.1f} %, finest cell {out['finest_cell_mm']:.2f} mm)")
    print(f"  inscribed sphere: radius {sp['radius_mm']:.2f} mm (no larger than {sp['radius_upper_mm']:.2f} mm there, "
          f"no ball anywhere larger than {sp['radius_bound_mm']:.2f} mm), "
          f"centre ({sp['center_mm'][0]:.1f}, {sp['center_mm'][1]:.1f}, {sp['center_mm'][2]:.1f}) mm")
    print(f"  inscribed vertical cylinder: radius {cy['radius_mm']:.1f} mm, height {cy['height_mm']:.1f} mm, "
          f"volume {cy['volume_m3']:.5f} m^3 (no vertical cylinder is larger than {cy['volume_upper_m3']:.5f} m^3: "
          f"within {cy['relative_gap'] * 100:.2f} %), centre ({cy['center_mm'][0]:.1f}, {cy['center_mm'][1]:.1f}, "
          f"{cy['center_mm'][2]:.1f}) mm")
    if "cylinder_of_radius" in out:
        c = out["cylinder_of_radius"]
        print(f"  tallest cylinder of radius {c['radius_mm']:.1f} mm: height {c['height_mm']:.1f} mm "
              f"(none is taller than {c['height_upper_mm']:.1f} mm)")
    if "cylinder_of_height" in out:
        c = out["cylinder_of_height"]
        print(f"  widest cylinder {c['height_mm']:.1f} mm tall: radius {c['radius_mm']:.1f} mm "
              f"(none is wider than {c['radius_upper_mm']:.1f} mm)")
    at = sg["at"]
    cert = (f"yes (certified over {sg['cells']} cells x {sg['orientations']} orientation cells)"
            if out["singularity_free"] else f"NOT certified on {sg['uncertified_cells']} cells, e.g. around "
            + ", ".join("(" + ", ".join(f"{v:.0f}" for v in c) + ") mm" for c in sg["uncertified_at_mm"][:3]))
    print(f"  singularity-free: {cert}; smallest sigma_min {sg['min_singular_value']:.4f} at "
          f"({at['x_mm']:.0f}, {at['y_mm']:.0f}, {at['z_mm']:.0f}) mm, "
          f"tilt {at['theta_deg']:.1f} deg; worst condition number {sg['worst_condition_number']:.3f}")
    if "note" in out:
        print(f"  note: {out['note']}")
    for f in out.get("plots", []):
        print(f"  plot: {f}")


def _print_sweep(out: dict[str, Any]) -> None:
    print(f"{'tilt (deg)':>10} {'volume (m^3)':>14} {'sphere r (mm)':>14} {'sphere z (mm)':>14} "
          f"{'cyl r (mm)':>11} {'cyl h (mm)':>11} {'singularity-free':>17}")
    for r in out["rows"]:
        if "error" in r:
            print(f"{r['tilt_deg']:10.1f}  {r['error']}")
            continue
        print(f"{r['tilt_deg']:10.1f} {r['volume_m3']:14.5f} {r['sphere']['radius_mm']:14.2f} "
              f"{r['sphere']['center_mm'][2]:14.1f} {r['cylinder']['radius_mm']:11.1f} {r['cylinder']['height_mm']:11.1f} "
              f"{r['singularity_free']!s:>17}")
    for f in out.get("plots", []):
        print(f"plot: {f}")

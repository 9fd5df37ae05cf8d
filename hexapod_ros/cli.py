"""The `hexapod` command: offline and batch work at the human edge (mm and degrees, labelled).

  hexapod ik X Y Z PHI THETA SIGMA      pose in mm and T&T degrees -> leg lengths (mm)
  hexapod fk L1 L2 L3 L4 L5 L6          leg lengths in mm -> pose (mm, T&T degrees)
  hexapod workspace --tilt DEG          maximum tilt workspace: certified volume bounds, inscribed sphere
                                        and cylinder, singularity certificate [--torsion-free] [--plot DIR]
  hexapod workspace-sweep               the same for tilts 0..--tilt-max by --step (paper Fig. 7 and 9)
  hexapod demo                          the kinematics server at work over ROS 2 (the main job for now)

Every subcommand takes --geometry FILE (default: nominal MOOG FCS 5000E) and --json.
Exit status: 0 done, 1 no solution (fk), 2 bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import json_out
from hexapod_ros.core.errors import GeometryError, HexapodError, RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES, load_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import canonical_tt, matrix_to_tt, tt_to_matrix
from hexapod_ros.resources import default_geometry_file


class CliError(RequestError):
    """Bad command-line input: printed as one line (or JSON), exit status 2."""


def _finite(values: list[float], names: list[str]) -> None:
    bad = [f"{n}={v}" for n, v in zip(names, values, strict=False) if not math.isfinite(v)]
    if bad:
        raise CliError(f"non-finite input: {', '.join(bad)}")


def _kinematics(path: str | None) -> Kinematics:
    try:
        return Kinematics(load_geometry(path or default_geometry_file()))
    except GeometryError as exc:
        raise CliError(str(exc)) from None


def _corrections(path: str | None) -> Any:
    """The geometry file's actuator corrections (identity unless it is a calibrated model)."""
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    try:
        return load_calibrated(path or default_geometry_file()).actuators
    except GeometryError as exc:
        raise CliError(str(exc)) from None


def pose_dict_mm_deg(position: np.ndarray, rotation: np.ndarray) -> dict[str, float]:
    """Pose as the CLI reports it: mm and T&T degrees."""
    phi, theta, sigma = matrix_to_tt(rotation)
    return {
        "x_mm": float(position[0] * 1e3), "y_mm": float(position[1] * 1e3), "z_mm": float(position[2] * 1e3),
        "phi_deg": float(np.degrees(phi)), "theta_deg": float(np.degrees(theta)), "sigma_deg": float(np.degrees(sigma)),
    }


def cmd_ik(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    vals = [args.x, args.y, args.z, args.phi, args.theta, args.sigma]
    _finite(vals, ["X", "Y", "Z", "PHI", "THETA", "SIGMA"])
    kin = _kinematics(args.geometry)
    try:
        phi, theta, sigma = canonical_tt(np.radians(args.phi), np.radians(args.theta), np.radians(args.sigma))
    except RequestError as exc:
        raise CliError(f"THETA={args.theta}: {exc}") from None
    p = np.array([args.x, args.y, args.z]) * 1e-3
    r = tt_to_matrix(phi, theta, sigma)
    ik = kin.inverse(p[None], r[None])
    sm = kin.singularity(p[None], r[None])
    g = kin.geometry
    act = _corrections(args.geometry)
    out = {
        # actuator lengths (what the drives are commanded); with a calibrated geometry they differ
        # from the real joint-centre distances by its actuator_corrections
        "lengths_mm": [float(v) for v in act.command(ik.lengths[0]) * 1e3],
        "real_lengths_mm": [float(v) for v in ik.lengths[0] * 1e3],
        "reachable": bool(ik.reachable[0]),
        # "finite": false when the pose is so far away that its leg lengths overflow (they print as null)
        "finite": bool(np.all(np.isfinite(ik.lengths[0]))),
        "violations": kin.violations(ik),
        "stroke_margin_mm": [float(v) for v in ik.stroke_margin[0] * 1e3],
        "stroke_mm": {"min": [float(v) for v in g.stroke_min * 1e3], "max": [float(v) for v in g.stroke_max * 1e3]},
        "pose": {"x_mm": args.x, "y_mm": args.y, "z_mm": args.z,
                 "phi_deg": float(np.degrees(phi)), "theta_deg": float(np.degrees(theta)),
                 "sigma_deg": float(np.degrees(sigma))},
        "jacobian_det_sign": int(sm.det_sign[0]),
        "min_singular_value": float(sm.min_singular_value[0]),
        "condition_number": float(sm.condition_number[0]),
        "length_scale_mm": float(sm.length_scale * 1e3),
        "geometry": g.name,
    }
    return out, 0


def cmd_fk(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    _finite(args.lengths, [f"L{i + 1}" for i in range(6)])
    bad = [f"L{i + 1}={v:g}" for i, v in enumerate(args.lengths) if v <= 0]
    if bad:
        raise CliError(f"leg lengths are positive distances in mm; bad: {', '.join(bad)}")
    kin = _kinematics(args.geometry)
    rho = _corrections(args.geometry).real(np.array(args.lengths) * 1e-3)  # actuator -> real lengths
    seed_p = seed_r = None
    if args.seed is not None:
        _finite(args.seed, ["seed X", "seed Y", "seed Z", "seed PHI", "seed THETA", "seed SIGMA"])
        seed_p = np.array(args.seed[:3]) * 1e-3
        seed_r = tt_to_matrix(*np.radians(args.seed[3:]))
    res = kin.forward(rho, seed_p, seed_r)
    ok = bool(res.success[0])
    out: dict[str, Any] = {
        "success": ok,
        "pose": pose_dict_mm_deg(res.position[0], res.rotation[0]) if ok else None,
        "iterations": int(res.iterations[0]),
        "residual_mm": float(res.residual[0] * 1e3),
        "status": int(res.status[0]),
        "message": res.message(),
        "geometry": kin.geometry.name,
    }
    return out, 0 if ok else 1


def _tilt_arg(value: float, name: str = "--tilt") -> float:
    if not math.isfinite(value) or not 0.0 <= value <= 60.0:
        raise CliError(f"{name} must be a finite tilt in [0, 60] deg, got {value}")
    return value


def _progress(args: argparse.Namespace) -> Any:
    return None if args.json else (lambda msg: print(f"  {msg}", file=sys.stderr))


def cmd_workspace(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    from pathlib import Path

    from hexapod_ros.workspace_report import analyse, plot_workspace

    tilt = _tilt_arg(args.tilt)
    if not math.isfinite(args.min_cell_mm) or not 0.5 <= args.min_cell_mm <= 50.0:
        raise CliError(f"--min-cell-mm must be in [0.5, 50] mm, got {args.min_cell_mm}")
    kin = _kinematics(args.geometry)
    try:
        out, ws = analyse(kin.geometry, tilt, torsion_free=args.torsion_free, min_cell_mm=args.min_cell_mm,
                          progress=_progress(args))
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    if args.plot:
        out["plots"] = [str(f) for f in plot_workspace(ws, out, Path(args.plot))]
    return out, 0


def cmd_sweep(args: argparse.Namespace) -> tuple[dict[str, Any], int]:
    from pathlib import Path

    from hexapod_ros.workspace_report import plot_sweep, sweep

    top = _tilt_arg(args.tilt_max, "--tilt-max")
    if not math.isfinite(args.step) or not 0.1 <= args.step <= 60:
        raise CliError(f"--step must be in [0.1, 60] deg, got {args.step}")
    if args.workers < 0:
        raise CliError(f"--workers must be >= 0, got {args.workers}")
    kin = _kinematics(args.geometry)
    tilts = np.arange(0.0, top + 1e-9, args.step)
    rows = sweep(kin.geometry, [float(t) for t in tilts], min_cell_mm=args.min_cell_mm, workers=args.workers,
                 progress=_progress(args))
    good = [r for r in rows if "error" not in r]
    out: dict[str, Any] = {"geometry": kin.geometry.name, "tilts_deg": [float(t) for t in tilts], "rows": rows}
    if args.plot and good:
        out["plots"] = [str(f) for f in plot_sweep(good, Path(args.plot))]
    return out, 0


def _print_workspace(out: dict[str, Any]) -> None:
    lo, hi = out["volume_bounds_m3"]
    sp, cy, sg = out["sphere"], out["cylinder"], out["singularity"]
    print(f"maximum tilt workspace, tilt <= {out['tilt_deg']:g} deg, torsion {out['torsion']}:")
    print(f"  volume {out['volume_m3']:.5f} m^3, certified bounds [{lo:.5f}, {hi:.5f}] m^3 "
          f"(bracket {out['relative_bracket'] * 100:.1f} %, finest cell {out['finest_cell_mm']:.2f} mm)")
    print(f"  inscribed sphere: radius {sp['radius_mm']:.2f} mm (no larger than {sp['radius_upper_mm']:.2f} mm there), "
          f"centre ({sp['center_mm'][0]:.1f}, {sp['center_mm'][1]:.1f}, {sp['center_mm'][2]:.1f}) mm")
    print(f"  inscribed vertical cylinder: radius {cy['radius_mm']:.1f} mm, height {cy['height_mm']:.1f} mm, "
          f"volume {cy['volume_m3']:.5f} m^3, centre ({cy['center_mm'][0]:.1f}, {cy['center_mm'][1]:.1f}, "
          f"{cy['center_mm'][2]:.1f}) mm")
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


def _print_ik(out: dict[str, Any]) -> None:
    p = out["pose"]
    print(f"pose: x {p['x_mm']:.3f} mm, y {p['y_mm']:.3f} mm, z {p['z_mm']:.3f} mm, "
          f"phi {p['phi_deg']:.4f} deg, theta {p['theta_deg']:.4f} deg, sigma {p['sigma_deg']:.4f} deg")
    for name, length, margin in zip(LEG_NAMES, out["lengths_mm"], out["stroke_margin_mm"], strict=False):
        print(f"  {name}: {length:10.4f} mm   (margin to stroke end {margin:9.4f} mm)")
    print(f"reachable: {'yes' if out['reachable'] else 'NO'}")
    for v in out["violations"]:
        print(f"  violated: {v}")
    print(f"Jacobian: det sign {out['jacobian_det_sign']:+d}, smallest singular value {out['min_singular_value']:.4f}, "
          f"condition number {out['condition_number']:.3f} (angular columns / {out['length_scale_mm']:.1f} mm)")


def _print_fk(out: dict[str, Any]) -> None:
    if out["success"]:
        p = out["pose"]
        print(f"pose: x {p['x_mm']:.4f} mm, y {p['y_mm']:.4f} mm, z {p['z_mm']:.4f} mm, "
              f"phi {p['phi_deg']:.5f} deg, theta {p['theta_deg']:.5f} deg, sigma {p['sigma_deg']:.5f} deg")
    else:
        print("no pose: " + out["message"])
    print(f"iterations: {out['iterations']}, residual: {out['residual_mm']:.3g} mm")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hexapod", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--geometry", metavar="FILE", help="geometry YAML (default: nominal MOOG FCS 5000E)")
        sp.add_argument("--json", action="store_true", help="print one JSON object")

    ik = sub.add_parser("ik", help="inverse kinematics of one pose (mm, T&T degrees)")
    for name, unit in (("x", "mm"), ("y", "mm"), ("z", "mm"), ("phi", "deg"), ("theta", "deg"), ("sigma", "deg")):
        ik.add_argument(name, type=float, help=f"{name} ({unit})")
    common(ik)
    ik.set_defaults(func=cmd_ik, show=_print_ik)

    fk = sub.add_parser("fk", help="forward kinematics of six leg lengths (mm)")
    fk.add_argument("lengths", type=float, nargs=6, metavar="L", help="leg lengths leg_1..leg_6 (mm)")
    fk.add_argument("--seed", type=float, nargs=6, metavar=("X", "Y", "Z", "PHI", "THETA", "SIGMA"),
                    help="seed pose (mm, deg); default home")
    common(fk)
    fk.set_defaults(func=cmd_fk, show=_print_fk)

    ws = sub.add_parser("workspace", help="maximum tilt workspace, inscribed sphere and cylinder, singularities")
    ws.add_argument("--tilt", type=float, required=True, help="maximum tilt (deg)")
    ws.add_argument("--torsion-free", action="store_true", help="torsion chosen per tilt direction (|sigma| <= 30 deg)")
    ws.add_argument("--plot", metavar="DIR", help="write PNG slices and a 3-D view to DIR")
    ws.add_argument("--min-cell-mm", type=float, default=12.5, help="finest octree cell (mm, default 12.5)")
    common(ws)
    ws.set_defaults(func=cmd_workspace, show=_print_workspace)

    sw = sub.add_parser("workspace-sweep", help="workspace measures over tilts 0..--tilt-max")
    sw.add_argument("--tilt-max", type=float, default=20.0, help="largest tilt (deg, default 20)")
    sw.add_argument("--step", type=float, default=1.0, help="tilt step (deg, default 1)")
    sw.add_argument("--plot", metavar="DIR", help="write the Fig. 7 / Fig. 9 curves as PNG to DIR")
    sw.add_argument("--workers", type=int, default=0, help="processes (default: one per core, at most 4)")
    sw.add_argument("--min-cell-mm", type=float, default=25.0, help="finest octree cell (mm, default 25)")
    common(sw)
    sw.set_defaults(func=cmd_sweep, show=_print_sweep)

    camp = sub.add_parser("campaign", help="run the calibration campaign on the simulated cell, recorded to bags/<run-id>")
    camp.add_argument("--bag-dir", default="bags", help="directory of the run bags (default bags/)")
    camp.add_argument("--run-id", default="", help="bag name (default run-<UTC time>)")
    camp.add_argument("--sweep-share", type=float, default=1.0, help="share of the furthest sweeps used, (0, 1] (default 1)")
    camp.add_argument("--validation-poses", type=int, default=8, help="poses of the accuracy check (default 8)")
    camp.add_argument("--topics", default="", help="comma-separated topics to record (default: the recorder's list)")
    camp.add_argument("--steps", default="", help="comma-separated steps to run (default: all five, in order)")
    camp.add_argument("--geometry", metavar="FILE", default="",
                      help="(calibrated) geometry the controller nodes load (default: nominal)")
    camp.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine (format of config/as_built_sim.yaml; default: that file)")
    camp.add_argument("--json", action="store_true", help="print the result as JSON")
    camp.set_defaults(func=None, show=None)

    acc = sub.add_parser("accuracy", help="commanded against measured platform poses of a campaign bag's accuracy check, "
                         "in a calibrated model's frames")
    acc.add_argument("bag", help="bag with an accuracy_check step (e.g. from `hexapod campaign --geometry FILE "
                     "--steps register_station,accuracy_check`)")
    acc.add_argument("--model", metavar="FILE", required=True,
                     help="calibrated geometry (its metrology section gives the frames)")
    acc.add_argument("--json", action="store_true", help="print one JSON object")
    acc.set_defaults(func=None, show=None)

    cal = sub.add_parser("calibrate", help="offline calibration from a campaign bag: direct and indirect methods, "
                         "calibrated geometry, report")
    cal.add_argument("bag", help="campaign bag directory (bags/<run-id>) or .mcap file")
    cal.add_argument("--out", metavar="FILE", help="calibrated geometry YAML (default: <bag>-calibrated.yaml)")
    cal.add_argument("--report", metavar="DIR", help="write report.md and PNG plots to DIR")
    cal.add_argument("--method", choices=["direct", "indirect_42", "indirect_48"],
                     help="model written to --out (default: the best on the validation poses)")
    cal.add_argument("--actuator-fit", choices=["all", "levels"], default="all",
                     help="direct method's offset and gain fit: every identification pose with the platform measured "
                     "(default) or the 8/50/92 %% stroke levels only, as the paper")
    cal.add_argument("--truth", metavar="AS_BUILT", help="as-built cell YAML of a simulated campaign: compare with the truth")
    common(cal)
    cal.set_defaults(func=None, show=None)

    rec = sub.add_parser("bag-recover", help="rebuild a bag cut short by a crash (no metadata.yaml) into DIR-recovered")
    rec.add_argument("bag", help="bag directory (bags/<run-id>)")
    rec.add_argument("--json", action="store_true", help="print the result as JSON")
    rec.set_defaults(func=None, show=None)

    cell = sub.add_parser("cell", help="start the simulated cell's nodes (like a launch file); Ctrl-C stops all")
    cell.add_argument("--config", default=None, help="cell parameters file (default: config/cell.yaml)")
    cell.add_argument("--enable", action="store_true", help="enable the drives once the driver is active")
    cell.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (default: run until Ctrl-C)")
    cell.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine (format of config/as_built_sim.yaml; default: that file)")
    cell.set_defaults(func=None, show=None)

    demo = sub.add_parser("demo", help="run the kinematics server and exercise it over ROS 2")
    common(demo)
    demo.add_argument("--poses", type=int, default=200, help="joint states streamed through FK (default 200)")
    demo.add_argument("--no-campaign", action="store_true", help="skip step 5, the recorded calibration campaign")
    demo.add_argument("--bag-dir", default="bags", help="directory of the campaign bag (default bags/)")
    demo.add_argument("--sweep-share", type=float, default=1.0, help="share of the calibration sweeps used (default 1)")
    demo.add_argument("--validation-poses", type=int, default=8, help="poses of the accuracy check (default 8)")
    demo.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine the campaign measures and the calibration is checked against "
                      "(format of config/as_built_sim.yaml; default: that file)")
    demo.set_defaults(func=None, show=None)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "campaign":
            from hexapod_ros.campaign_run import STEPS, run_campaign

            if not 0 < args.sweep_share <= 1 or args.validation_poses < 1:
                raise CliError(f"--sweep-share must be in (0, 1] and --validation-poses >= 1, got {args.sweep_share}, "
                               f"{args.validation_poses}")
            try:
                topics = [t.strip() for t in args.topics.split(",") if t.strip()] or None
                steps = tuple(t.strip() for t in args.steps.split(",") if t.strip())
                res = run_campaign(args.bag_dir, args.run_id, args.sweep_share, args.validation_poses, topics,
                                   geometry=args.geometry, steps=steps or STEPS, as_built=args.as_built)
            except (FileExistsError, RuntimeError, HexapodError) as exc:
                raise CliError(str(exc)) from None
            if args.json:
                print(json_out.dumps(res))
            return 0 if res["ok"] else 1
        if args.command == "accuracy":
            from hexapod_ros.calibrate_cmd import run_accuracy

            return run_accuracy(args)
        if args.command == "calibrate":
            from hexapod_ros.calibrate_cmd import run_calibrate

            return run_calibrate(args)
        if args.command == "bag-recover":
            from hexapod_ros.bag.store import recover
            from hexapod_ros.core.errors import BagError

            try:
                out_dir, n, reports = recover(Path(args.bag))
            except BagError as exc:
                raise CliError(str(exc)) from None
            res = {"recovered_bag": str(out_dir), "messages": n,
                   "damaged": any(r.damaged for r in reports),
                   "files": [{"file": r.file, "chunks_read": r.chunks_read,
                              "skipped": [{"offset": k.offset, "reason": k.reason} for k in r.skipped],
                              "torn_tail_bytes": r.torn_tail_bytes, "chunks_without_crc": r.chunks_without_crc}
                             for r in reports]}
            if args.json:
                print(json_out.dumps(res))
            else:
                print(f"recovered {n} messages into {out_dir}")
                for r in reports:
                    print(f"  {r.describe()}")
            return 0 if n > 0 else 1  # nothing recovered is a failure
        if args.command == "cell":
            from hexapod_ros.cell import run_cell

            return run_cell(args.config, enable=args.enable, duration=args.duration, as_built=args.as_built)
        if args.command == "demo":
            from hexapod_ros.demo import run_demo

            if not 0 < args.sweep_share <= 1 or args.validation_poses < 1:
                raise CliError(f"--sweep-share must be in (0, 1] and --validation-poses >= 1, got {args.sweep_share}, "
                               f"{args.validation_poses}")
            camp = None if args.no_campaign else {"bag_dir": args.bag_dir, "sweep_share": args.sweep_share,
                                                  "validation_poses": args.validation_poses, "as_built": args.as_built}
            return int(run_demo(geometry=args.geometry, as_json=args.json, n_poses=args.poses, campaign=camp))
        out, code = args.func(args)
    except HexapodError as exc:  # CliError and every refusal of the core: bad input
        if getattr(args, "json", False):
            print(json_out.dumps({"error": str(exc)}))
        else:
            print(f"hexapod {args.command}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json_out.dumps(out))
    else:
        args.show(out)
    return int(code)


if __name__ == "__main__":
    raise SystemExit(main())

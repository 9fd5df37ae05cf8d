"""`hexapod calibrate BAG`: read the campaign, run every method, write the model and the report.

Exit status: 0 every method ran and the models were validated; 3 partial (a method or the
validation could not run, or the bag is damaged or cut and part of it could not be read: what
could be computed is written and printed, the damage named);
2 the bag cannot be read or the input is bad.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from hexapod_ros import json_out
from hexapod_ros.cli.common import add_common
from hexapod_ros.core.calibration.pipeline import METHODS
from hexapod_ros.core.errors import BagError, CalibrationError, GeometryError
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.resources import config_dir, default_geometry_file


def _fail(args: argparse.Namespace, message: str) -> int:
    if args.json:
        print(json_out.dumps({"error": message}))
    else:
        print(f"hexapod calibrate: {message}", file=sys.stderr)
    return 2


def _print(res: dict[str, Any]) -> None:
    print(f"campaign {res['bag']}: poses {res['poses']}")
    for w in res["warnings"]:
        print(f"  warning: {w}")
    for k, e in res["errors"].items():
        print(f"  {k}: not computed: {e}")
    print("validation poses (not used for identification), platform position error:")
    print(f"  {'model':24s} {'poses':>5s} {'RMS mm':>9s} {'max mm':>9s} {'orient. RMS deg':>16s}")
    for name, a in res["accuracy"].items():
        if a:
            print(f"  {name:24s} {a['poses']:5d} {a['position_rms_mm']:9.4f} {a['position_max_mm']:9.4f} "
                  f"{a['orientation_rms_deg']:16.5f}")
    print(f"best method: {res['best_method']}")
    if "truth" in res:
        for m, t in res["truth"].items():
            if isinstance(t, dict) and "across_leg_max_mm" in t:
                print(f"  truth, {m}: joint centres across the legs within {t['across_leg_max_mm']:.4f} mm, along "
                      f"within {t['along_leg_max_mm']:.4f} mm; all within 3 sigma: {t['all_within_3_sigma']}")
    out = res.get("output", {})
    if "geometry" in out:
        print(f"calibrated geometry ({out['method']}): {out['geometry']}")
    if "report" in out:
        print(f"report: {out['report']}")
    print(f"analysis took {res['analysis_s']:.2f} s")


def drift_screened(data: Any, accept: bool, quiet: bool) -> Any:
    """The campaign without the steps its drift check flagged (their nests moved more than the tolerance since the
    registration: the station moved, the points since are suspect), said on stderr; all of it with --accept-drift."""
    flagged = data.drift_flagged()
    if not flagged:
        return data
    detail = ", ".join(f"{st} (nests moved {data.drift[st].get('max_mm')} mm, tolerance {data.drift[st].get('tolerance_mm')}"
                       " mm)" for st in flagged)
    if accept:
        if not quiet:
            print(f"hexapod calibrate: drift flagged on {detail}: used all the same (--accept-drift)", file=sys.stderr)
        return data
    if not quiet:
        print(f"hexapod calibrate: drift flagged on {detail}: these steps' poses are left out (--accept-drift uses "
              "them); measure again after registering the station", file=sys.stderr)
    return data.without_steps(flagged, "their drift check flagged them (--accept-drift uses them)")


def run_calibrate(args: argparse.Namespace) -> int:
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.calibration_report import write_outputs
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.model.as_built import load_as_built

    t0 = time.perf_counter()
    geometry_out = Path(args.out) if args.out else Path(str(Path(args.bag)).rstrip("/") + "-calibrated.yaml")
    if geometry_out.exists() and not args.force:  # a model in use is never replaced by a re-run unasked
        return _fail(args, f"{geometry_out} exists (a calibrated model, perhaps the one in use): --force replaces it, "
                     "or --out names another file")
    try:
        nominal = load_geometry(args.geometry or default_geometry_file())
        truth = load_as_built(args.truth, geometry_dir=config_dir()) if args.truth else None
        data = read_campaign(args.bag)
    except (BagError, GeometryError) as exc:
        return _fail(args, str(exc))
    data = drift_screened(data, args.accept_drift, args.json)
    bag = str(Path(args.bag))
    try:
        thermal = compensation_for(data, args.temperature_compensation, args.expansion_per_kelvin)
        out = run_calibration(data, nominal, info={"bag": bag}, truth=truth, actuator_fit=args.actuator_fit,
                              thermal=thermal)
    except CalibrationError as exc:
        return _fail(args, str(exc))
    try:
        res = write_outputs(out, geometry_out if out.models else None, Path(args.report) if args.report else None,
                            args.method, bag)
    except CalibrationError as exc:
        return _fail(args, str(exc))
    res["analysis_s"] = round(time.perf_counter() - t0, 3)
    if args.json:
        print(json_out.dumps(res))
    else:
        _print(res)
    return 0 if not out.errors and out.models and not data.partial else 3


def run_accuracy(args: argparse.Namespace) -> int:
    """`hexapod accuracy BAG --model FILE`: commanded against measured poses of the accuracy check."""
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.calibration_report import _r
    from hexapod_ros.core.calibration.validation import commanded_vs_measured
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    try:
        model = load_calibrated(args.model)
        data = read_campaign(args.bag)
        acc = commanded_vs_measured(data, model)
    except (BagError, GeometryError, CalibrationError) as exc:
        return _fail(args, str(exc))
    res = _r({"bag": str(args.bag), "model": str(args.model), **acc.summary()})
    if args.json:
        print(json_out.dumps(res))
        return 0
    print(f"{res['bag']}: {res['poses']} poses, commanded against measured (frames of {res['model']})")
    for row in res["per_pose"]:
        e = row["position_error_mm"]
        print(f"  {row['pose']:16s} dx {e[0]:9.4f}  dy {e[1]:9.4f}  dz {e[2]:9.4f} mm   "
              f"orientation {row['orientation_error_deg']:.5f} deg")
    print(f"position RMS {res['position_rms_mm']:.4f} mm (horizontal {res['horizontal_rms_mm']:.4f} mm), "
          f"max {res['position_max_mm']:.4f} mm; orientation RMS {res['orientation_rms_deg']:.5f} deg")
    return 0


def register(sub: Any) -> None:
    cal = sub.add_parser("calibrate", help="offline calibration from a campaign bag: direct and indirect methods, "
                         "calibrated geometry, report")
    cal.add_argument("bag", help="campaign bag directory (bags/<run-id>) or .mcap file")
    cal.add_argument("--out", metavar="FILE", help="calibrated geometry YAML (default: <bag>-calibrated.yaml)")
    cal.add_argument("--force", action="store_true", help="replace the calibrated geometry file if it exists (refused "
                     "otherwise: it may be the model in use)")
    cal.add_argument("--report", metavar="DIR", help="write report.md and PNG plots to DIR")
    cal.add_argument("--method", choices=list(METHODS),
                     help="model written to --out (default: the best on the validation poses)")
    cal.add_argument("--actuator-fit", choices=["all", "levels"], default="all",
                     help="direct method's offset and gain fit: every identification pose with the platform measured "
                     "(default) or the 8/50/92 %% stroke levels only, as the paper")
    cal.add_argument("--temperature-compensation", choices=["auto", "on", "off"], default="auto",
                     help="fit a temperature-compensated model (lengths at 20 deg C; the controller scales them by "
                     "/hexapod/cell_temperature): on, off, or auto (default: on when the bag has the cell's temperature "
                     "at every pose)")
    cal.add_argument("--expansion-per-kelvin", type=float, default=11.7e-6, metavar="1/K",
                     help="the legs' linear expansion for the compensation (default steel's 11.7e-6 1/K)")
    cal.add_argument("--accept-drift", action="store_true", help="use the steps whose drift check flagged them (the "
                                                                  "nests moved more than the tolerance); default: "
                                                                  "left out, said on stderr")
    cal.add_argument("--truth", metavar="AS_BUILT", help="as-built cell YAML of a simulated campaign: compare with the truth")
    add_common(cal)
    cal.set_defaults(run=run_calibrate)

    acc = sub.add_parser("accuracy", help="commanded against measured platform poses of a campaign bag's accuracy check, "
                         "in a calibrated model's frames")
    acc.add_argument("bag", help="bag with an accuracy_check step (e.g. from `hexapod campaign --geometry FILE "
                     "--steps register_station,accuracy_check`)")
    acc.add_argument("--model", metavar="FILE", required=True,
                     help="calibrated geometry (its metrology section gives the frames)")
    acc.add_argument("--json", action="store_true", help="print one JSON object")
    acc.set_defaults(run=run_accuracy)

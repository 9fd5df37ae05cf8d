"""`hexapod performance BAG [BAG ...] --model FILE [--report DIR] [--json]`: the ISO 9283 pose test of each
bag (core.performance.pose_test), in the calibrated model's measurement frames.

One bag per test run: record the test with the nominal model in the controller and again with the
calibrated one (`hexapod campaign --steps register_station,pose_test [--geometry cal.yaml]`), then give
both bags: the table says what calibration changed. Every number is in mm (and degrees) at this edge.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import json_out
from hexapod_ros.cli.common import add_common
from hexapod_ros.core.errors import BagError, CalibrationError, GeometryError


def _analyse(bag: str, model: Any) -> dict[str, Any]:
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.core.performance.iso9283 import pose_drift
    from hexapod_ros.core.performance.pose_test import POSES, STEP, pose_test_characteristics

    data = read_campaign(bag)
    res = pose_test_characteristics(data, model)
    out: dict[str, Any] = {"bag": str(bag), "partial": bool(data.partial),
                           "step_completed": STEP in data.steps_completed,
                           "step_failed": data.steps_failed.get(STEP), **res.summary()}
    out["warnings"] = list(data.warnings) + list(out["warnings"])
    drift: dict[str, Any] = {}
    for name in POSES:
        pts = res.attained.get(name)
        if pts is None or len(pts) < 4:
            continue
        group = max(2, len(pts) // 4)
        d = pose_drift(res.commanded[name], pts, group)
        drift[name] = {"group_cycles": group, "d_ap_mm": d.d_ap * 1e3, "d_rp_mm": d.d_rp * 1e3,
                       "ap_mm": (d.ap * 1e3).tolist(), "rp_mm": (d.rp * 1e3).tolist()}
    out["drift"] = drift
    out["_result"] = res
    return out


def _save(fig: Any, report_dir: Path, png: str, caption: str) -> list[str]:
    """The figure as report_dir/png (closed); the report's lines that show it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(report_dir / png, dpi=100)
    plt.close(fig)
    return [f"![{caption}]({png})", ""]


def _report(tests: list[dict[str, Any]], report_dir: Path, model_path: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hexapod_ros.core.performance.pose_test import POSES

    report_dir.mkdir(parents=True, exist_ok=True)
    lines = ["# ISO 9283 pose test", "", f"Measurement frames: the calibrated model `{model_path}`.", "",
             "| bag | cycles | pose | measurements | AP (mm) | AP x, y, z (mm) | RP (mm) |", "|---|---|---|---|---|---|---|"]
    for t in tests:
        for name in POSES:
            row = t["poses"].get(name, {})
            if "ap_mm" not in row:
                continue
            xyz = ", ".join(f"{v:.4f}" for v in row["ap_xyz_mm"])
            lines.append(f"| {Path(t['bag']).name} | {t['cycles_complete']} | {name} | {row['measurements']} | "
                         f"{row['ap_mm']:.4f} | {xyz} | {row['rp_mm']:.4f} |")
    lines.append("")
    for k, t in enumerate(tests):
        res = t["_result"]
        fig, axes = plt.subplots(1, 5, figsize=(16, 3.4))
        for ax, name in zip(axes, POSES, strict=True):
            pts = res.attained.get(name)
            if pts is None:
                ax.set_visible(False)
                continue
            dev = (pts - res.commanded[name]) * 1e3
            ax.scatter(dev[:, 0], dev[:, 1], s=10, c=np.arange(len(dev)), cmap="viridis")
            bary = dev.mean(axis=0)
            ax.plot([0, bary[0]], [0, bary[1]], "r-", lw=1)
            ax.plot([0], [0], "k+", ms=10)
            ax.set_title(f"{name}: AP {t['poses'][name].get('ap_mm', float('nan')):.3f} mm")
            ax.set_xlabel("x - commanded (mm)")
            ax.set_ylabel("y - commanded (mm)")
            ax.set_aspect("equal", adjustable="datalim")
        fig.suptitle(f"{Path(t['bag']).name}: attained positions (colour: time), barycentre in red")
        lines += _save(fig, report_dir, f"clusters_{k + 1}.png", f"clusters of {Path(t['bag']).name}")
        if t["drift"]:
            fig, ax = plt.subplots(figsize=(7, 3.4))
            for name, d in t["drift"].items():
                ax.plot(np.arange(1, len(d["ap_mm"]) + 1), d["ap_mm"], "o-", label=f"{name} AP")
                ax.plot(np.arange(1, len(d["rp_mm"]) + 1), d["rp_mm"], "x--", label=f"{name} RP")
            ax.set_xlabel("group of cycles (in time order)")
            ax.set_ylabel("mm")
            ax.legend(fontsize=7, ncol=2)
            ax.set_title(f"{Path(t['bag']).name}: drift of AP and RP")
            lines += _save(fig, report_dir, f"drift_{k + 1}.png", f"drift of {Path(t['bag']).name}")
    md = report_dir / "report.md"
    md.write_text("\n".join(lines) + "\n")
    return md


def run(args: argparse.Namespace) -> int:
    """0 done, 2 bad input (an unreadable bag or model, no pose test in a bag), 3 a bag cut short."""
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    try:
        model = load_calibrated(args.model)
        tests = [_analyse(b, model) for b in args.bags]
    except (BagError, GeometryError, CalibrationError) as exc:
        if args.json:
            print(json_out.dumps({"error": str(exc)}))
        else:
            print(f"hexapod performance: {exc}", file=sys.stderr)
        return 2
    report = str(_report(tests, Path(args.report), args.model)) if args.report else None
    public = [{k: v for k, v in t.items() if k != "_result"} for t in tests]
    if args.json:
        print(json_out.dumps({"model": str(args.model), "report": report, "tests": public}))
    else:
        for t in public:
            print(f"{t['bag']}: {t['cycles_complete']} complete cycles"
                  + (" (bag cut short)" if t["partial"] else ""))
            for name, row in t["poses"].items():
                if "ap_mm" in row:
                    print(f"  {name}  {row['measurements']:3d} measurements  AP {row['ap_mm']:8.4f} mm  "
                          f"RP {row['rp_mm']:8.4f} mm")
            for w in t["warnings"]:
                print(f"  warning: {w}")
        if report:
            print(f"report: {report}")
    return 3 if any(t["partial"] for t in public) else 0


def register(sub: Any) -> None:
    perf = sub.add_parser("performance", help="the ISO 9283 pose test of bags (AP, RP, drift), in a calibrated "
                          "model's frames")
    perf.add_argument("bags", nargs="+", metavar="BAG", help="bags with a pose_test step (`hexapod campaign --steps "
                      "register_station,pose_test`), one per test run (e.g. nominal, then calibrated model)")
    perf.add_argument("--model", metavar="FILE", required=True,
                      help="calibrated geometry (its metrology section gives the measurement frames)")
    perf.add_argument("--report", metavar="DIR", help="write report.md and PNG plots to DIR")
    add_common(perf, geometry=False)
    perf.set_defaults(run=run)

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
from hexapod_ros.core.calibration.data import PATH_TEST
from hexapod_ros.core.errors import BagError, CalibrationError, GeometryError


def _analyse(bag: str, model: Any, band: float | None = None) -> dict[str, Any]:
    """The pose test and the path test of one bag (either may be absent, not both)."""
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.core.performance import path_test, pose_test

    data = read_campaign(bag)
    has_pose = bool(data.of_step(pose_test.STEP))
    has_path = any(e.step == path_test.STEP for e in data.events)
    if not (has_pose or has_path):
        raise CalibrationError(f"bag '{bag}' holds neither a pose test ({pose_test.STEP}) nor a path test "
                               f"({path_test.STEP})")
    out: dict[str, Any] = {"bag": str(bag), "partial": bool(data.partial), "warnings": list(data.warnings)}
    if has_pose:
        out.update(_pose(data, model, band))
        out["warnings"] += out.pop("pose_warnings")
    else:
        out.update(cycles_complete=0, poses={}, drift={}, ap_max_mm=None, rp_max_mm=None, step_completed=False,
                   stabilisation=None, distance=None)
    if has_path:
        res = path_test.path_test_characteristics(data, model)
        out[PATH_TEST] = {"step_completed": path_test.STEP in data.steps_completed,
                            "step_failed": data.steps_failed.get(path_test.STEP), **res.summary()}
        out["warnings"] += res.warnings
        out["_path_result"] = res
    else:
        out[PATH_TEST] = None
    return out


def _pose(data: Any, model: Any, band: float | None) -> dict[str, Any]:
    from hexapod_ros.core.performance.iso9283 import pose_drift
    from hexapod_ros.core.performance.pose_test import (
        POSES,
        STABILISATION_BAND,
        STEP,
        pose_test_characteristics,
        stabilisation_characteristics,
    )

    res = pose_test_characteristics(data, model)
    out: dict[str, Any] = {"step_completed": STEP in data.steps_completed, "step_failed": data.steps_failed.get(STEP),
                           **res.summary()}
    out["pose_warnings"] = out.pop("warnings")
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
    out["stabilisation"] = stabilisation_characteristics(data, model, STABILISATION_BAND if band is None else band) \
        or None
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
    vap = [(t, n, t["poses"][n]) for t in tests for n in POSES if "vap_mm" in t["poses"].get(n, {})]
    if vap:
        lines += ["## Multi-directional pose accuracy variation vAP (ISO 9283 §7.3)", "",
                  "Each pose approached from +x, +y and +z of the base frame; vAP is the largest distance between the "
                  "three directions' barycentres (angles: a, b, c about the base frame's x, y, z).", "",
                  "| bag | pose | approaches x / y / z | vAP (mm) | vAP a, b, c (deg) |", "|---|---|---|---|---|"]
        for t, n, row in vap:
            cnt = " / ".join(str(row["vap_approaches"].get(d, 0)) for d in "xyz")
            abc = ", ".join(f"{v:.5f}" for v in row.get("vap_abc_deg", []))
            lines.append(f"| {Path(t['bag']).name} | {n} | {cnt} | {row['vap_mm']:.4f} | {abc} |")
        lines.append("")
    dist = [t for t in tests if t.get("distance")]
    if dist:
        lines += ["## Distance accuracy and repeatability (P2 to P4, cycle by cycle)", "",
                  "| bag | cycles | AD (mm) | AD x, y, z (mm) | RD (mm) |", "|---|---|---|---|---|"]
        for t in dist:
            d = t["distance"]
            xyz = ", ".join(f"{v:.4f}" for v in d["ad_xyz_mm"])
            lines.append(f"| {Path(t['bag']).name} | {d['cycles']} | {d['ad_mm']:.4f} | {xyz} | {d['rd_mm']:.4f} |")
        lines.append("")
    stab = [t for t in tests if t.get("stabilisation")]
    if stab:
        lines += ["## Pose stabilisation and overshoot", "",
                  "| bag | pose | approaches | band (mm) | stabilisation mean / max (s) | after the signal, max (s) "
                  "| overshoot max (mm) | never settled |", "|---|---|---|---|---|---|---|---|"]
        for t in stab:
            st = t["stabilisation"]
            for name, row in st["poses"].items():
                lines.append(f"| {Path(t['bag']).name} | {name} | {row['approaches']} | {st['band_mm']:g} | "
                             f"{_opt(row['stabilisation_s_mean'])} / {_opt(row['stabilisation_s_max'])} | "
                             f"{_opt(row['after_signal_s_max'])} | {_opt(row['overshoot_mm_max'])} | "
                             f"{row['never_settled']} |")
        lines.append("")
    for k, t in enumerate(tests):
        res = t.get("_result")
        if res is None:
            continue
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
    lines += _path_report(tests, report_dir)
    md = report_dir / "report.md"
    md.write_text("\n".join(lines) + "\n")
    return md


def _opt(v: float | None, unit: str = "") -> str:
    """A value that may be missing, 3 decimals."""
    return "-" if v is None else f"{v:.3f}{unit}"


def _abc(row: dict[str, Any], key: str) -> str:
    return ", ".join(f"{v:.4f}" for v in row[key]) if key in row else "-"


def _path_report(tests: list[dict[str, Any]], report_dir: Path) -> list[str]:
    """The path test's table (AT, RT, CR, CO, AV, RV, FV per path and speed) and deviation plots."""
    import matplotlib.pyplot as plt

    done = [t for t in tests if t.get(PATH_TEST)]
    if not done:
        return []

    def f(row: dict[str, Any], key: str, fmt: str = ".4f") -> str:
        return format(row[key], fmt) if key in row else "-"

    lines = ["# ISO 9283 path test", "",
             "AT and RT are the largest over the commanded points whose normal plane every attained path crosses "
             "(points used of the total; the warnings say which were left out and why).", "",
             "| bag | measured | path | speed (mm/s) | cycles | points used | AT (mm) | RT (mm) | CR (mm) | CO (mm) | AV (%) "
             "| RV (%) | FV (mm/s) | AT a, b, c (deg) | RT a, b, c (deg) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in done:
        pt = t[PATH_TEST]
        for row in pt["paths"]:
            lines.append(f"| {Path(t['bag']).name} | {pt['measured_point']} | {row['path']} | "
                         f"{row['commanded_speed_mm_s']:.1f} | {row['cycles']} | "
                         f"{row.get('points_used', '-')} / {row.get('points_total', '-')} | "
                         f"{f(row, 'at_mm')} | {f(row, 'rt_mm')} | "
                         f"{f(row, 'cr_mm')} | {f(row, 'co_mm')} | {f(row, 'av_percent', '.2f')} | "
                         f"{f(row, 'rv_percent', '.2f')} | {f(row, 'fv_mm_s', '.3f')} | {_abc(row, 'at_abc_deg')} | "
                         f"{_abc(row, 'rt_abc_deg')} |")
    lines.append("")
    notes = [(t, w) for t in done for w in t["warnings"] if "commanded points" in w]
    if notes:
        lines += ["Points left out of AT and RT:", ""] + [f"- {Path(t['bag']).name}: {w}" for t, w in notes] + [""]
    for k, t in enumerate(done):
        res = t["_path_result"]
        keys = sorted(res.rows)
        fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.4), squeeze=False)
        for ax, key in zip(axes[0], keys, strict=True):
            ch = res.rows[key].get("_path")
            if ch is None:
                ax.set_visible(False)
                continue
            s = np.linspace(0.0, 1.0, len(ch.deviation))
            ax.plot(s, ch.deviation * 1e3, label="|barycentre - commanded|")
            ax.plot(s, ch.repeatability * 1e3, "--", label="l + 3 S_l")
            ax.set_xlabel("fraction of the path")
            ax.set_ylabel("mm")
            ax.set_title(f"{key[0]} at {res.rows[key]['commanded_speed_mm_s']:.0f} mm/s")
            ax.legend(fontsize=7)
        fig.suptitle(f"{Path(t['bag']).name}: path deviation and repeatability along the path")
        lines += _save(fig, report_dir, f"paths_{k + 1}.png", f"path deviations of {Path(t['bag']).name}")
    return lines


def run(args: argparse.Namespace) -> int:
    """0 done, 2 bad input (an unreadable bag or model, no pose test in a bag), 3 a bag cut short."""
    from hexapod_ros.core.model.calibrated_model import load_calibrated

    try:
        model = load_calibrated(args.model)
        if not 0 < args.stabilisation_band_mm < 100:
            raise CalibrationError(f"--stabilisation-band-mm must be in (0, 100) mm, got {args.stabilisation_band_mm}")
        tests = [_analyse(b, model, args.stabilisation_band_mm * 1e-3) for b in args.bags]
    except (BagError, GeometryError, CalibrationError) as exc:
        if args.json:
            print(json_out.dumps({"error": str(exc)}))
        else:
            print(f"hexapod performance: {exc}", file=sys.stderr)
        return 2
    report = str(_report(tests, Path(args.report), args.model)) if args.report else None
    public = [{k: v for k, v in t.items() if not k.startswith("_")} for t in tests]
    if args.json:
        print(json_out.dumps({"model": str(args.model), "report": report, "tests": public}))
    else:
        for t in public:
            print(f"{t['bag']}: {t['cycles_complete']} complete pose-test cycles"
                  + (" (bag cut short)" if t["partial"] else ""))
            for name, row in t["poses"].items():
                if "ap_mm" in row:
                    vap = f"  vAP {row['vap_mm']:8.4f} mm" if "vap_mm" in row else ""
                    print(f"  {name}  {row['measurements']:3d} measurements  AP {row['ap_mm']:8.4f} mm  "
                          f"RP {row['rp_mm']:8.4f} mm{vap}")
            dist = t.get("distance")
            if dist:
                print(f"  distance {dist['between'][0]}-{dist['between'][1]}  {dist['cycles']:3d} cycles        "
                      f"AD {dist['ad_mm']:8.4f} mm  RD {dist['rd_mm']:8.4f} mm")
            st = t.get("stabilisation")
            if st:
                print(f"  stabilisation (band {st['band_mm']:g} mm, {st['measured_point']}):")
                for name, row in st["poses"].items():
                    print(f"    {name}  {row['approaches']:3d} approaches"
                          f"  time mean {_opt(row['stabilisation_s_mean'], ' s')}"
                          f"  max {_opt(row['stabilisation_s_max'], ' s')}"
                          f"  after the signal {_opt(row['after_signal_s_max'], ' s')}"
                          f"  overshoot {_opt(row['overshoot_mm_max'], ' mm')}  never settled {row['never_settled']}")
            if t[PATH_TEST]:
                print(f"  path test, measured at the {t[PATH_TEST]['measured_point']}:")
                for row in t[PATH_TEST]["paths"]:
                    extra = "".join(f"  {lab} {row[k]:.4f}{unit}" for k, lab, unit in (
                        ("at_mm", "AT", " mm"), ("rt_mm", "RT", " mm"), ("cr_mm", "CR", " mm"), ("co_mm", "CO", " mm"),
                        ("av_percent", "AV", " %"), ("rv_percent", "RV", " %"), ("fv_mm_s", "FV", " mm/s"))
                        if k in row)
                    if "at_abc_deg" in row:
                        extra += ("  AT a,b,c " + ", ".join(f"{v:.4f}" for v in row["at_abc_deg"]) + " deg  RT a,b,c "
                                  + ", ".join(f"{v:.4f}" for v in row["rt_abc_deg"]) + " deg")
                    if "points_total" in row:
                        extra += f"  over {row['points_used']}/{row['points_total']} points"
                    print(f"    {row['path']:7s} {row['commanded_speed_mm_s']:7.1f} mm/s  {row['cycles']:2d} cycles{extra}")
            for w in t["warnings"]:
                print(f"  warning: {w}")
        if report:
            print(f"report: {report}")
    return 3 if any(t["partial"] for t in public) else 0


def register(sub: Any) -> None:
    perf = sub.add_parser("performance", help="the ISO 9283 pose and path tests of bags (AP, RP, drift; AT, RT, "
                          "CR, CO, AV, RV, FV), in a calibrated model's frames")
    perf.add_argument("bags", nargs="+", metavar="BAG", help="bags with a pose_test or path_test step (`hexapod "
                      "campaign --steps register_station,pose_test,path_test`), one per test run (e.g. nominal, then "
                      "calibrated model)")
    perf.add_argument("--model", metavar="FILE", required=True,
                      help="calibrated geometry (its metrology section gives the measurement frames)")
    perf.add_argument("--report", metavar="DIR", help="write report.md and PNG plots to DIR")
    perf.add_argument("--stabilisation-band-mm", type=float, default=0.1,
                      help="limit band of the pose stabilisation time, mm (default 0.1: above the continuous "
                      "single shots' noise)")
    add_common(perf, geometry=False)
    perf.set_defaults(run=run)

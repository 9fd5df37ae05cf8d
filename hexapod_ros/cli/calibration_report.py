"""`hexapod calibrate`: the offline analysis of a campaign bag, its JSON summary (mm, degrees, %),
the calibrated geometry file and a Markdown report with PNG plots (matplotlib, Agg)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros.core.calibration.pipeline import METHODS, CalibrationOutcome
from hexapod_ros.core.calibration.result import joint_tables
from hexapod_ros.core.model.calibrated_model import save_calibrated
from hexapod_ros.core.model.geometry import LEG_NAMES


def _r(x: Any, nd: int = 4) -> Any:
    """Round floats (recursively) for a stable, readable JSON."""
    if isinstance(x, dict):
        return {k: _r(v, nd) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if not np.isfinite(v) else round(v, nd)
    if isinstance(x, np.integer):
        return int(x)
    return x


def prediction_of(out: CalibrationOutcome) -> tuple[Any, str]:
    """The closure model's predicted accuracy (core.calibration.prediction.predict_after) over the map's poses (the
    level workspace at home height, within the guard's default limits) and its coverage on the validation poses;
    (None, why) when it cannot be made."""
    from hexapod_ros.core.calibration.prediction import map_poses, predict_after
    from hexapod_ros.core.errors import HexapodError
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.motion.guard import Guard

    try:
        return predict_after(out, map_poses(Guard(Kinematics(out.nominal)))), ""
    except (HexapodError, np.linalg.LinAlgError) as exc:
        return None, str(exc)


def summary(out: CalibrationOutcome, prediction: Any = None, prediction_error: str = "") -> dict[str, Any]:
    data = out.data
    steps: dict[str, int] = {}
    for p in data.poses:
        steps[p.step] = steps.get(p.step, 0) + 1
    sig = [float(np.sqrt(np.trace(c) / 3)) for p in data.poses for c in p.covariances.values()]
    res: dict[str, Any] = {
        "bag": data.source, "poses": steps, "steps_completed": data.steps_completed, "steps_failed": data.steps_failed,
        "tracker_sigma_mm": {"median": float(np.median(sig) * 1e3) if sig else None,
                             "max": float(np.max(sig) * 1e3) if sig else None},
        "warnings": out.warnings, "errors": out.errors, "best_method": out.best,
        "best_chosen_on": "validation position RMS (accuracy-check poses, not used for identification)",
    }
    d = out.direct
    if d is not None:
        res["direct"] = {
            "reflector_frame_rms_mm": d.frame.rms * 1e3,
            "base_fits": [dict(joint=f"A{i + 1}", **f.to_report()) for i, f in enumerate(d.base_fits)],
            "platform_fits": [dict(joint=f"B{i + 1}", **f.to_report()) for i, f in enumerate(d.platform_fits)],
            "table2_base_joint_errors": d.table2, "table3_platform_joint_errors": d.table3,
            "actuators": {"model": "real = offset + (1 + gain) * commanded", "poses": d.actuators.poses,
                          "fit_on": d.model.info.get("actuator_fit", "all"),
                          "offset_mm": (d.actuators.correction.offset * 1e3).tolist(),
                          "offset_sigma_mm": (d.actuators.offset_sigma * 1e3).tolist(),
                          "gain_percent": (d.actuators.correction.gain * 100).tolist(),
                          "gain_sigma_percent": (d.actuators.gain_sigma * 100).tolist(),
                          "residual_rms_mm": (d.actuators.residual_rms * 1e3).tolist(),
                          "table4": d.actuators.table},
        }
    res["models"] = {}
    for m, r in out.models.items():
        t2, t3 = joint_tables(r, out.nominal)
        entry: dict[str, Any] = {"table2_base_joint_errors": t2, "table3_platform_joint_errors": t3,
                                 "offset_mm": (r.model.actuators.offset * 1e3).tolist(),
                                 "gain_percent": (r.model.actuators.gain * 100).tolist(),
                                 "validation": r.accuracy.summary() if r.accuracy is not None else None}
        if r.indirect is not None:
            ind = r.indirect
            entry["identification"] = {"parameters": ind.parameters_per_leg * 6, "poses": ind.poses,
                                       "residual_rms_mm": ind.residual_rms * 1e3, "iterations": ind.iterations,
                                       "observability": ind.observability.to_report(),
                                       "per_leg_condition_number": [o.condition_number for o in ind.leg_observability],
                                       "base_joint_sigma_max_mm": [float(np.sqrt(max(np.linalg.eigvalsh(c).max(), 0))
                                                                         * 1e3) for c in r.base_cov]}
        res["models"][m] = entry
    res["accuracy"] = {"before (nominal model)": out.before.summary() if out.before is not None else None,
                       **{m: r.accuracy.summary() if r.accuracy is not None else None for m, r in out.models.items()}}
    if "direct" in out.models and "indirect_48" in out.models:
        a, b = out.models["direct"], out.models["indirect_48"]
        da = np.linalg.norm(a.model.geometry.base_joints - b.model.geometry.base_joints, axis=1)
        db = np.linalg.norm(a.model.geometry.platform_joints - b.model.geometry.platform_joints, axis=1)
        res["comparison"] = {
            "base_joint_difference_mm": (da * 1e3).tolist(),
            "platform_joint_difference_mm": (db * 1e3).tolist(),
            "offset_difference_mm": ((a.model.actuators.offset - b.model.actuators.offset) * 1e3).tolist(),
            "note": "joint centres differ mostly along the legs, where a sphere fit on the swept cap is weak and the "
                    "length offset absorbs the difference; the validation errors are the comparison that matters"}
    if prediction is not None:
        res["prediction"] = prediction.summary()
        res["prediction"]["note"] = ("predicted position error of the platform origin (95 % bound of its norm) of the "
                                     f"{prediction.prediction.method} model over the level workspace at home height; "
                                     "coverage: the validation poses whose measured error is inside its predicted "
                                     "95 % bound (model and validation measurement)")
    elif prediction_error:
        res["prediction"] = {"error": prediction_error}
    if out.truth is not None:
        res["truth"] = out.truth
    out_: dict[str, Any] = _r(res)
    return out_


def write_outputs(out: CalibrationOutcome, geometry_out: Path | None, report_dir: Path | None, method: str | None,
                  bag: str) -> dict[str, Any]:
    """Write the calibrated geometry (best or chosen method) and the report; return the summary."""
    prediction, why = prediction_of(out)
    res = summary(out, prediction, why)
    if geometry_out is not None:
        chosen = method or out.best
        model = out.model(chosen)
        validation = res["accuracy"].get(chosen)
        model.info.update({"bag": bag, "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                           "method_key": chosen,
                           "validation_position_rms_mm": validation["position_rms_mm"] if validation else None})
        geometry_out.parent.mkdir(parents=True, exist_ok=True)
        save_calibrated(model, geometry_out, header=(
            f"Calibrated geometry from {bag} ({chosen}), written by `hexapod calibrate`.\n"
            "Frames: the paper's (§3.1): base frame from the measured base joints, platform frame from the\n"
            "measured platform joints. Load it as geometry_file in kinematics_server, workspace_guard and\n"
            "trajectory_planner; they apply actuator_corrections."))
        res["output"] = {"geometry": str(geometry_out), "method": chosen}
    if report_dir is not None:
        res.setdefault("output", {})["report"] = str(write_report(out, res, report_dir, prediction))
    return res


def write_report(out: CalibrationOutcome, res: dict[str, Any], report_dir: Path, prediction: Any = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report_dir.mkdir(parents=True, exist_ok=True)
    pngs: list[tuple[str, str]] = []
    models = [m for m in METHODS if m in out.models]
    # 1. joint centre errors against nominal, per joint and method
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, key, label in ((axes[0], "table2_base_joint_errors", "base joints A_i"),
                           (axes[1], "table3_platform_joint_errors", "platform joints B_i")):
        width = 0.8 / max(len(models), 1)
        for k, m in enumerate(models):
            rows = res["models"][m][key]
            ax.bar(np.arange(6) + k * width, [r["norm_mm"] for r in rows], width, label=m,
                   yerr=[3 * float(np.linalg.norm(r["sigma_mm"])) for r in rows], capsize=2)
        ax.set_xticks(np.arange(6) + 0.4 - width / 2, [f"{label.split()[-1][0]}{i + 1}" for i in range(6)])
        ax.set_ylabel("error norm against nominal (mm)")
        ax.set_title(f"{label}: as measured minus nominal (3 sigma bars)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(report_dir / "joint_errors.png", dpi=110)
    plt.close(fig)
    pngs.append(("Joint centre errors against nominal (Tables 2 and 3)", "joint_errors.png"))
    # 2. validation pose errors before and after
    acc = {k: v for k, v in res["accuracy"].items() if v}
    if acc:
        fig, ax = plt.subplots(figsize=(10, 4.2))
        names = list(acc)
        n = max(len(v["per_pose"]) for v in acc.values())
        width = 0.8 / len(names)
        for k, name in enumerate(names):
            err = [float(np.linalg.norm(p["position_error_mm"])) for p in acc[name]["per_pose"]]
            ax.bar(np.arange(len(err)) + k * width, err, width, label=f"{name}: RMS {acc[name]['position_rms_mm']:.4f} mm")
        ax.set_yscale("log")
        ax.set_xticks(np.arange(n) + 0.4 - width / 2, [f"V{i + 1}" for i in range(n)])
        ax.set_ylabel("platform position error (mm, log scale)")
        ax.set_title("Validation poses: measured minus predicted pose")
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
        fig.tight_layout()
        fig.savefig(report_dir / "pose_errors.png", dpi=110)
        plt.close(fig)
        pngs.append(("Pose errors before and after calibration (validation poses)", "pose_errors.png"))
    # 3. actuator errors (Table 4 style)
    if out.direct is not None and out.direct.actuators.table:
        fig, ax = plt.subplots(figsize=(8, 4))
        for row in out.direct.actuators.table:
            ax.plot(range(1, 7), row["error_mm"], "o-", label=row["pose"])
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("actuator")
        ax.set_ylabel("real minus commanded length (mm)")
        ax.set_title("Actuator length errors (Table 4)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(report_dir / "actuator_errors.png", dpi=110)
        plt.close(fig)
        pngs.append(("Actuator length errors at 8, 50, 92 % of stroke (Table 4)", "actuator_errors.png"))
    if prediction is not None and prediction.prediction.bound95.size:
        write_prediction_map(prediction.prediction, report_dir / "predicted_accuracy.png")
        pngs.append(("Predicted accuracy over the workspace (95 % bound of the position error)", "predicted_accuracy.png"))
    lines = _markdown(out, res, pngs)
    path = report_dir / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_prediction_map(pred: Any, path: Path, title: str = "") -> Path:
    """The predicted 95 % bound of the position error (um) over the map's poses, as a coloured grid (x, y in mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5.4))
    sc = ax.scatter(pred.positions[:, 0] * 1e3, pred.positions[:, 1] * 1e3, c=pred.bound95 * 1e6, marker="s", s=60,
                    cmap="viridis")
    fig.colorbar(sc, ax=ax, label="predicted position error, 95 % bound (um)")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal")
    ax.set_title(title or f"Predicted accuracy ({pred.method}, {pred.source}), level, at z = "
                 f"{pred.positions[0, 2] * 1e3:.0f} mm", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _markdown(out: CalibrationOutcome, res: dict[str, Any], pngs: list[tuple[str, str]]) -> list[str]:
    L = [f"# Calibration report: {res['bag']}", "",
         f"Poses per step: {res['poses']}; steps completed: {', '.join(res['steps_completed'])}.",
         f"Tracker point sigma (from the recorded covariances): median {res['tracker_sigma_mm']['median']} mm.", ""]
    for w in res["warnings"]:
        L.append(f"- warning: {w}")
    for k, e in res["errors"].items():
        L.append(f"- {k}: not computed: {e}")
    L += ["", "## Accuracy on the validation poses (not used for identification)", "",
          "| model | poses | position RMS (mm) | position max (mm) | orientation RMS (deg) | reflector RMS (mm) |",
          "|---|---|---|---|---|---|"]
    for name, a in res["accuracy"].items():
        if a:
            L.append(f"| {name} | {a['poses']} | {a['position_rms_mm']:.4f} | {a['position_max_mm']:.4f} | "
                     f"{a['orientation_rms_deg']:.5f} | {a['reflector_rms_mm']:.4f} |")
    L += ["", f"Best method: **{res['best_method']}** (chosen on the validation position RMS).", ""]
    d = res.get("direct")
    if d:
        for title, key in (("Table 2: base joint centres, measured minus nominal (direct method, mm)",
                            "table2_base_joint_errors"),
                           ("Table 3: platform joint centres, measured minus nominal (direct method, mm)",
                            "table3_platform_joint_errors")):
            L += [f"## {title}", "", "| joint | x | y | z | norm | sigma x, y, z |", "|---|---|---|---|---|---|"]
            for r in d[key]:
                e = r["error_mm"]
                L.append(f"| {r['joint']} | {e[0]:.3f} | {e[1]:.3f} | {e[2]:.3f} | {r['norm_mm']:.3f} | "
                         + ", ".join(f"{s:.3f}" for s in r["sigma_mm"]) + " |")
            L.append("")
        L += ["## Sphere fits", "", "| joint | radius (mm) | RMS (mm) | cap half-angle (deg) | sigma along cap axis (mm) "
              "| sigma across (mm) | points | warning |", "|---|---|---|---|---|---|---|---|"]
        for f in d["base_fits"] + d["platform_fits"]:
            L.append(f"| {f['joint']} | {f['radius_mm']:.3f} | {f['rms_mm']:.4f} | {f['cap_half_angle_deg']:.1f} | "
                     f"{f['sigma_axial_mm']:.4f} | {f['sigma_transverse_mm']:.4f} | {f['points']} | {f['warning']} |")
        a = d["actuators"]
        L += ["", "## Table 4: actuator lengths (direct method)", "",
              f"Model: {a['model']}, fitted on {a['poses']} poses.", "",
              "| leg | offset (mm) | gain (%) | residual RMS (mm) |", "|---|---|---|---|"]
        for i in range(6):
            L.append(f"| {LEG_NAMES[i]} | {a['offset_mm'][i]:.3f} +- {a['offset_sigma_mm'][i]:.3f} | "
                     f"{a['gain_percent'][i]:.4f} +- {a['gain_sigma_percent'][i]:.4f} | {a['residual_rms_mm'][i]:.4f} |")
        L += ["", "| pose | " + " | ".join(f"leg {i} (mm, %)" for i in range(1, 7)) + " |", "|---" * 7 + "|"]
        for row in a["table4"]:
            L.append(f"| {row['pose']} | " + " | ".join(f"{e:.2f}, {p:.2f}" for e, p in
                                                        zip(row["error_mm"], row["error_percent"], strict=True)) + " |")
    for m, e in res["models"].items():
        ident = e.get("identification")
        if ident:
            o = ident["observability"]
            L += ["", f"## Identification: {m}", "",
                  f"{ident['parameters']} parameters from {ident['poses']} poses ({o['equations']} equations), rank "
                  f"{o['rank']}, condition number {o['condition_number']:.1f}, residual RMS {ident['residual_rms_mm']:.4f} mm.",
                  f"Observability: O1 {o['O1']:.4g}, O2 {o['O2']:.4g}, O3 {o['O3']:.4g}, O4 {o['O4']:.4g}, O5 {o['O5']:.4g}"
                  " (singular values of the identification Jacobian, parameters in m and, for gains, per unit)."]
    if "comparison" in res:
        c = res["comparison"]
        L += ["", "## Direct against indirect_48", "",
              "Base joint differences (mm): " + ", ".join(f"{v:.3f}" for v in c["base_joint_difference_mm"]),
              "Platform joint differences (mm): " + ", ".join(f"{v:.3f}" for v in c["platform_joint_difference_mm"]),
              "Offset differences (mm): " + ", ".join(f"{v:.3f}" for v in c["offset_difference_mm"]), "", c["note"]]
    if "truth" in res:
        L += ["", "## Against the simulator's truth", "",
              "| method | across-leg max (mm) | along-leg max (mm) | all joints within 3 sigma |", "|---|---|---|---|"]
        for m in METHODS:
            t = res["truth"].get(m)
            if t:
                L.append(f"| {m} | {t['across_leg_max_mm']:.4f} | {t['along_leg_max_mm']:.4f} | "
                         f"{t['all_within_3_sigma']} |")
    pr = res.get("prediction")
    if pr and "error" not in pr:
        v = pr["validation"]
        L += ["", "## Predicted accuracy", "",
              f"{pr['method']} model: predicted position error over the level workspace at home height, 95 % bound "
              f"{pr['position_error_95_median_mm']:.4f} mm (median over {pr['poses']} poses), "
              f"{pr['position_error_95_mm']:.4f} mm (largest); RMS {pr['position_rms_mm']:.4f} mm. Birge ratio of the "
              f"identification {pr['birge_ratio']:.2f}; unmodelled leg error {pr['unmodelled_leg_error_mm']:.4f} mm.",
              f"Coverage on the validation poses: {v['inside_95']} of {v['poses']} measured errors inside their "
              f"predicted 95 % bound ({100 * v['coverage']:.0f} %)."]
    elif pr:
        L += ["", "## Predicted accuracy", "", f"not predicted: {pr['error']}"]
    for title, png in pngs:
        L += ["", f"## {title}", "", f"![{title}]({png})"]
    return L

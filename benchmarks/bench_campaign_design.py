"""Benchmark of designed campaigns (issue 30). Prints JSON.

On the default simulated machine with all its error sources (config/as_built_sim.yaml: joint and actuator errors,
thermal drift with the calibration's compensation, lost motion; core.sim.campaign at rest), the validation position
RMS against the identification's tracker time (core.calibration.design.TimeModel, the same for every design), for
  paper    the paper's campaign at 100 % of its time, and thinned (every pose of each step kept in proportion) to
           50 % and 25 %
  optimal  the designed campaign (I-optimal, reflectors only, each pose from home) at 25, 50 and 100 % of the
           paper's identification time, and the D-optimal one at 50 % (the criterion's choice)
each over SEEDS simulated campaigns (paired: the same tracker noise seeds), on 30 held-out validation poses; the
best model of each campaign (chosen on the validation poses, as `hexapod calibrate` does) and the closure model
(indirect_48), with its predicted 95 % bound's coverage. Also the designs' O1-O5 and D-criterion, and the time a
design takes to compute.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np

SEEDS = range(200, 212)


def _thinned(poses: Any, share: float) -> Any:
    from hexapod_ros.core.calibration.campaign import CampaignPoses

    n = len(poses.labels)
    keep = max(1, round(n * share))
    idx = np.unique(np.linspace(0, n - 1, keep).round().astype(int))
    return CampaignPoses(poses.positions[idx], poses.rotations[idx], [poses.labels[k] for k in idx])


def _run(cell: Any, steps: dict[str, Any]) -> dict[str, Any]:
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.prediction import predict_after
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.errors import HexapodError
    from hexapod_ros.core.sim.campaign import simulate_campaign

    best, closure, coverage, errors = [], [], [], []
    for seed in SEEDS:
        data = simulate_campaign(cell, np.random.default_rng(seed), steps=steps)
        try:
            out = run_calibration(data, cell.nominal, thermal=compensation_for(data, "auto", 11.7e-6))
        except HexapodError as exc:
            errors.append(str(exc))
            continue
        if out.best is None or out.models[out.best].accuracy is None:
            errors.append("; ".join(f"{k}: {v}" for k, v in out.errors.items()))
            continue
        best.append(out.models[out.best].accuracy.position_rms)
        if "indirect_48" in out.models:
            closure.append(out.models["indirect_48"].accuracy.position_rms)
            try:
                coverage.append(predict_after(out).coverage)
            except HexapodError as exc:
                errors.append(str(exc))
    return {"campaigns": len(best),
            "validation_rms_best_mm": float(np.mean(best) * 1e3) if best else None,
            "validation_rms_indirect_48_mm": float(np.mean(closure) * 1e3) if closure else None,
            "coverage_mean": float(np.mean(coverage)) if coverage else None,
            "coverage_min": float(np.min(coverage)) if coverage else None,
            "best_per_seed_mm": [round(v * 1e3, 5) for v in best],
            "failed": errors[:3], "failures": len(errors)}


def main() -> int:
    from hexapod_ros.core.calibration.campaign import validation_poses
    from hexapod_ros.core.calibration.design import TimeModel, optimal_design, paper_design, plan_time
    from hexapod_ros.core.errors import ConfigurationError
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.motion.guard import Guard
    from hexapod_ros.resources import config_dir

    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    guard = Guard(Kinematics(cell.nominal))
    val = validation_poses(guard, 30, seed=77)
    paper = paper_design(guard)
    full = paper.time["identification_time_s"]
    res: dict[str, Any] = {"machine": "config/as_built_sim.yaml", "seeds": len(SEEDS), "validation_poses": 30,
                           "paper_identification_time_s": full, "time_model": paper.time["time_model"], "curve": []}

    def indices(d: Any) -> dict[str, float]:
        o = d.observability
        return {"O1": o.o1, "O2": o.o2, "O3": o.o3, "O4": o.o4, "O5": o.o5, "d_criterion": d.d_criterion}

    for share in (1.0, 0.5, 0.25):
        ident = {s.name: _thinned(s.poses, share) for s in paper.plan if s.identification}
        plan = [type(s)(s.name, ident[s.name], s.targets) for s in paper.plan if s.identification]
        t = plan_time(plan, TimeModel(), guard.kin)["identification_time_s"]
        print(f"paper at {share:.0%}: {sum(len(p.labels) for p in ident.values())} poses ...", file=sys.stderr)
        row = {"design": "paper", "share_of_paper_time": share, "identification_time_s": t,
               "poses": sum(len(p.labels) for p in ident.values()), **_run(cell, {**ident, "accuracy_check": val})}
        if share == 1.0:
            row["indices"] = indices(paper)
        res["curve"].append(row)
    for share, criterion in ((1.0, "I"), (0.5, "I"), (0.25, "I"), (0.5, "D")):
        t0 = time.perf_counter()
        try:
            d = optimal_design(guard, share * full, validation=8, criterion=criterion)
        except ConfigurationError as exc:
            res["curve"].append({"design": "optimal", "criterion": criterion, "share_of_paper_time": share,
                                 "error": str(exc)})
            continue
        took = time.perf_counter() - t0
        step = d.plan[0]
        print(f"optimal at {share:.0%}: {len(step.poses.labels)} poses ...", file=sys.stderr)
        res["curve"].append({"design": "optimal", "criterion": criterion, "share_of_paper_time": share,
                             "identification_time_s": d.time["identification_time_s"], "poses": len(step.poses.labels),
                             "design_s": took, "indices": indices(d),
                             **_run(cell, {step.name: step.poses, "accuracy_check": val})})
    res["regions"] = _regions()
    print(json.dumps(res, indent=2))
    return 0


def _regions() -> dict[str, Any]:
    """Issue 36 §2b: the design's criterion over each region (REGIONS) at half the paper's identification time, against
    the paper's full campaign, on the machine with every error source outside the model (the default's and a
    lead-screw error): the validation RMS measured over 120 poses drawn over the whole workspace and over 30 of the
    accuracy check's region (the same seeds for every design), and the prediction (linear, the tracker's error through
    the identification) over the same sets."""
    import dataclasses

    from hexapod_ros.core.calibration.campaign import validation_poses, workspace_poses
    from hexapod_ros.core.calibration.design import (
        REGIONS,
        ClosureModel,
        MeasurementModel,
        optimal_design,
        paper_design,
    )
    from hexapod_ros.core.calibration.prediction import predict_before
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.motion.guard import Guard
    from hexapod_ros.resources import config_dir

    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    errs = dataclasses.replace(cell.actuator_errors, amplitude=np.full(6, 4e-6), period=np.full(6, 5e-3),
                               phase=np.linspace(0, 2, 6))
    cell = dataclasses.replace(cell, actuator_errors=errs)
    guard = Guard(Kinematics(cell.nominal))
    sets = {"workspace": workspace_poses(guard, 120, seed=5150), "accuracy-check": validation_poses(guard, 30, seed=77)}
    paper = paper_design(guard)
    full = paper.time["identification_time_s"]
    model, mm = ClosureModel.nominal(guard.kin), MeasurementModel()
    designs: dict[str, Any] = {"paper_100": paper}
    for region in REGIONS:
        designs[f"optimal_50_{region}"] = optimal_design(guard, 0.5 * full, validation=8, region=region)
    out: dict[str, Any] = {"machine": "config/as_built_sim.yaml + lead-screw error 4 um / 5 mm", "rows": []}
    for name, d in designs.items():
        ident = {s.name: s.poses for s in d.plan if s.identification}
        poses = d.identification_poses
        row: dict[str, Any] = {"design": name, "identification_time_s": d.time["identification_time_s"],
                               "poses": len(poses.labels)}
        for where, val in sets.items():
            print(f"regions: {name} measured over {where} ...", file=sys.stderr)
            measured = _run(cell, {**ident, "accuracy_check": val})
            lin = predict_before(model, poses, mm, val)
            row[where] = {"measured_rms_mm": measured["validation_rms_best_mm"],
                          "predicted_rms_mm": float(np.sqrt(np.mean(lin.rms**2)) * 1e3),
                          "predicted_95_median_mm": float(np.median(lin.bound95) * 1e3)}
        out["rows"].append(row)
    base = out["rows"][0]
    for row in out["rows"]:
        row["measured_over_paper"] = {w: round(row[w]["measured_rms_mm"] / base[w]["measured_rms_mm"], 3) for w in sets}
    return out


if __name__ == "__main__":
    raise SystemExit(main())

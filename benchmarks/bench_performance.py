"""ISO 9283 performance of the default simulated cell before and after calibration (issue 16). Prints JSON.

  1. `hexapod campaign` (nominal model in the controller): the five calibration steps, then the pose
     test (POSE_CYCLES cycles) and the path test (the linear path at 100 % of 150 mm/s, PATH_CYCLES
     cycles), recorded;
  2. calibration from that bag (core.calibration.pipeline, the best method);
  3. `hexapod campaign --geometry calibrated.yaml`: the pose and path tests again;
  4. the analysis of both bags (`hexapod performance`'s code, timed), in the calibrated model's frames.

  5. offline (bench_drift): the drift of a long run on the default machine, calibrated with and
     without the temperature compensation.

Figures: AP (largest over P1..P5) and RP before and after, AT and RT of the linear path at 100 %,
AV/RV, each test's duration, the analysis time. Targets: AP <= 0.02 mm and RP <= 0.01 mm after
calibration; analysis <= 10 s.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 30))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

POSE_CYCLES = 10
PATH_CYCLES = 3
PATH = {"cycles": PATH_CYCLES, "paths": ["linear"], "speeds": [1.0], "rated_speed": 0.15}


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _step_seconds(res: dict[str, Any], step: str) -> float | None:
    return next((float(s["seconds"]) for s in res["steps"] if s.get("step") == step and "seconds" in s), None)


def _figures(test: dict[str, Any]) -> dict[str, Any]:
    row = next((r for r in (test["path_test"] or {}).get("paths", []) if r["path"] == "linear"), {})
    return {"ap_max_mm": test["ap_max_mm"], "rp_max_mm": test["rp_max_mm"],
            "ap_mm": {n: r.get("ap_mm") for n, r in test["poses"].items()},
            "rp_mm": {n: r.get("rp_mm") for n, r in test["poses"].items()},
            "cycles": test["cycles_complete"],
            "linear_100_percent": {k: row.get(k) for k in ("at_mm", "rt_mm", "av_percent", "rv_percent", "fv_mm_s",
                                                           "cycles", "commanded_speed_mm_s")}}


def bench_drift(cycles: int = 30, seconds_per_pose: float = 45.0) -> dict[str, Any]:
    """The default machine's thermal drift over a long run, without ROS (core.sim.campaign): the campaign,
    then a `cycles`-cycle pose test, every pose `seconds_per_pose` after the last (31 + 5 x cycles poses:
    about 2 h of the as-built profile, 20 -> 21.5 deg C). Calibrated without and with the temperature
    compensation; AP, RP and the drift of AP (first against last group of 6 cycles) each time."""
    import numpy as np

    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.motion.guard import Guard
    from hexapod_ros.core.performance.iso9283 import pose_drift
    from hexapod_ros.core.performance.pose_test import POSES, pose_test_characteristics, pose_test_poses
    from hexapod_ros.core.sim.campaign import simulate_campaign
    from hexapod_ros.resources import config_dir

    cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
    data = simulate_campaign(cell, np.random.default_rng(16), seconds_per_pose=seconds_per_pose)
    _, poses = pose_test_poses(Guard(Kinematics(cell.nominal)), cycles)
    out: dict[str, Any] = {"cycles": cycles, "seconds_per_pose": seconds_per_pose,
                           "campaign_c": [data.poses[0].temperature_c, data.poses[-1].temperature_c]}
    for label, thermal in (("not_compensated", None), ("compensated", compensation_for(data, "on"))):
        cal = run_calibration(data, cell.nominal, thermal=thermal)
        model = cal.model("indirect_48")
        acc = cal.models["indirect_48"].accuracy
        run = simulate_campaign(cell, np.random.default_rng(5), seconds_per_pose=seconds_per_pose,
                                extra_steps={"pose_test": poses}, controller=model)
        res = pose_test_characteristics(run, model)
        chars = {n: res.characteristics[n] for n in POSES}
        group = max(2, 2 * (cycles // 10))  # an even number of cycles: both approach directions in each group
        drift = {n: pose_drift(res.commanded[n], res.attained[n], group).d_ap * 1e3 for n in POSES}
        pt = run.of_step("pose_test")
        out[label] = {"validation_rms_mm": acc.position_rms * 1e3 if acc else None,
                      "pose_test_c": [pt[0].temperature_c, pt[-1].temperature_c],
                      "ap_max_mm": max(c.ap_p for c in chars.values() if c) * 1e3,
                      "rp_max_mm": max(c.rp_l for c in chars.values() if c) * 1e3,
                      "drift_ap_max_mm": max(drift.values())}
    return out


def main() -> int:
    say("thermal drift over a long run, offline ...")
    drift = bench_drift()
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.campaign import STEPS, run_campaign
    from hexapod_ros.cli.performance import _analyse
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.calibrated_model import load_calibrated, save_calibrated
    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.resources import config_dir, default_geometry_file

    out: dict[str, Any] = {"pose_cycles": POSE_CYCLES, "path": PATH, "targets": {"ap_mm": 0.02, "rp_mm": 0.01,
                                                                                  "analysis_s": 10.0},
                           "drift_offline": drift}
    with tempfile.TemporaryDirectory() as tmp:
        say(f"campaign with the nominal model, then the pose test ({POSE_CYCLES} cycles) and the path test ...")
        before = run_campaign(bag_dir=tmp, run_id="before", say=say, steps=(*STEPS, "pose_test", "path_test"),
                              pose_test_cycles=POSE_CYCLES, path_test=PATH)
        if not before.get("ok"):
            print(json.dumps({"error": "the campaign failed", "result": before}, default=str))
            return 1
        say("calibrating ...")
        data = read_campaign(before["bag"])
        cell = load_as_built(config_dir() / "as_built_sim.yaml", geometry_dir=config_dir())
        cal = run_calibration(data, load_geometry(default_geometry_file()), truth=cell,
                              thermal=compensation_for(data))
        model_file = Path(tmp) / "calibrated.yaml"
        save_calibrated(cal.model(), model_file)
        out["calibration"] = {"best": cal.best, "temperature_compensated": cal.model().thermal is not None}
        say("the pose and path tests with the calibrated model in the controller ...")
        after = run_campaign(bag_dir=tmp, run_id="after", say=say, steps=("register_station", "pose_test", "path_test"),
                             geometry=str(model_file), pose_test_cycles=POSE_CYCLES, path_test=PATH)
        if not after.get("ok"):
            print(json.dumps({"error": "the verification campaign failed", "result": after}, default=str))
            return 1
        model = load_calibrated(model_file)
        for label, res in (("before", before), ("after", after)):
            t0 = time.perf_counter()
            test = _analyse(res["bag"], model)
            analysis = time.perf_counter() - t0
            out[label] = {**_figures(test), "analysis_s": analysis,
                          "pose_test_s": _step_seconds(res, "pose_test"), "path_test_s": _step_seconds(res, "path_test")}
    print(json.dumps(out, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmarks of the offline calibration (issue 6). Prints JSON.

  analysis:  `hexapod calibrate` of the committed sample bag: read + every method + validation,
             without and with the report (matplotlib), best of 3, in-process
  accuracy:  validation position RMS of each method on simulated campaigns (core.sim.campaign:
             default tracker noise, AT500 MPE, sigma = MPE / 2, 3 repeats per target; 23
             identification and 8 validation poses) at sweep shares 1.0, 0.6 and 0.3, with the
             sphere fits' mean sigma along the cap axis and the largest across-leg error against truth
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "bags" / "sample-campaign"


def bench_analysis() -> dict[str, Any]:
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.calibration_report import write_outputs
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.model.geometry import load_geometry

    nominal = load_geometry(ROOT / "config" / "moog_5000e.yaml")
    plain, full = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(3):
            t = time.perf_counter()
            out = run_calibration(read_campaign(SAMPLE), nominal, info={"bag": str(SAMPLE)})
            write_outputs(out, Path(tmp) / f"cal{k}.yaml", None, None, str(SAMPLE))
            plain.append(time.perf_counter() - t)
            t = time.perf_counter()
            out = run_calibration(read_campaign(SAMPLE), nominal, info={"bag": str(SAMPLE)})
            write_outputs(out, Path(tmp) / f"cal{k}.yaml", Path(tmp) / f"report{k}", None, str(SAMPLE))
            full.append(time.perf_counter() - t)
    return {"bag": str(SAMPLE.relative_to(ROOT)), "poses": len(out.data.poses), "seconds": min(plain),
            "seconds_with_report": min(full), "target_seconds": 10.0}


def bench_accuracy(seeds: tuple[int, ...] = (1, 2, 3)) -> dict[str, Any]:
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.sim.campaign import simulate_campaign

    cell = load_as_built(ROOT / "config" / "as_built_sim.yaml")
    res: dict[str, Any] = {"noise": "AT500 MPE, sigma = MPE/2, 3 repeats", "seeds": list(seeds)}
    for share in (1.0, 0.6, 0.3):
        rows: dict[str, list[float]] = {}
        axial, across = [], {"direct": 0.0, "indirect_48": 0.0}
        for seed in seeds:
            data = simulate_campaign(cell, np.random.default_rng(seed), sweep_share=share)
            out = run_calibration(data, cell.nominal, truth=cell, thermal=compensation_for(data))
            assert out.before is not None and out.direct is not None and out.truth is not None
            rows.setdefault("before", []).append(out.before.position_rms * 1e3)
            for m, r in out.models.items():
                assert r.accuracy is not None
                rows.setdefault(m, []).append(r.accuracy.position_rms * 1e3)
            axial.append(float(np.mean([f.sigma_axial for f in out.direct.base_fits + out.direct.platform_fits])))
            for m in across:
                across[m] = max(across[m], out.truth[m]["across_leg_max_mm"])
        res[f"sweep_share_{share}"] = {
            "validation_position_rms_mm": {m: {"mean": float(np.mean(v)), "max": float(np.max(v))} for m, v in rows.items()},
            "sphere_fit_sigma_axial_mm_mean": float(np.mean(axial) * 1e3),
            "across_leg_error_max_mm": across,
        }
    return res


def main() -> int:
    print("calibration: analysis of the sample bag ...", file=sys.stderr, flush=True)
    out = {"analysis": bench_analysis()}
    print("calibration: simulated campaigns at three sweep shares ...", file=sys.stderr, flush=True)
    out["accuracy"] = bench_accuracy()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

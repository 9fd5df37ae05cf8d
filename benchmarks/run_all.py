"""Run every benchmark (each in its own process, so BLAS thread pinning applies) and print one JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHES = ["bench_kinematics.py", "bench_genhexkins.py",
           "bench_workspace.py", "bench_cell.py", "bench_cell_cpu.py", "bench_campaign.py",
           "bench_campaign_cpu.py",
           "bench_calibrate.py", "bench_reliability.py", "bench_console.py", "bench_performance.py",
           "bench_motion_safety.py", "bench_linuxcnc_driver.py", "bench_linuxcnc_stops.py", "bench_campaign_design.py",
           "bench_tracker_sources.py", "bench_startup.py"]


def main() -> int:
    results = {}
    for name in BENCHES:
        print(f"running {name} ...", file=sys.stderr)
        res = subprocess.run([sys.executable, str(HERE / name)], capture_output=True, text=True)
        sys.stderr.write(res.stderr)
        if res.returncode != 0:
            print(f"{name} failed (exit {res.returncode})", file=sys.stderr)
            return res.returncode
        results[name.removesuffix(".py")] = json.loads(res.stdout)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

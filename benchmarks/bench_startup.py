"""Start-up of each `hexapod` subcommand and of each node's import, against bare imports on the same machine (issue
39). Prints JSON.

Each command runs HEXAPOD_BENCH_REPEATS times (default 7) as a fresh process, interleaved with the baselines, so a
machine that slows down during the run slows both; the medians are reported with their ratio to
`python -c "import numpy"` and to `python -c "import numpy, scipy.linalg"` (the issue's baseline). A command's
wall time is the whole process: interpreter, imports, the answer, exit.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
REPEATS = int(os.environ.get("HEXAPOD_BENCH_REPEATS", "7"))

BASELINES = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
    "python -c 'import numpy, scipy.linalg'": [sys.executable, "-c", "import numpy, scipy.linalg"],
}
COMMANDS = {
    "hexapod --help": [str(BIN / "hexapod"), "--help"],
    "hexapod ik 0 0 1176.9 0 10 0": [str(BIN / "hexapod"), "ik", "0", "0", "1176.9", "0", "10", "0"],
    "hexapod fk 1397 x6": [str(BIN / "hexapod"), "fk", *["1397"] * 6],
    "hexapod ik --json": [str(BIN / "hexapod"), "ik", "0", "0", "1176.9", "0", "10", "0", "--json"],
    "hexapod calibrate --help": [str(BIN / "hexapod"), "calibrate", "--help"],
    "hexapod campaign --help": [str(BIN / "hexapod"), "campaign", "--help"],
}
NODES = ("kinematics_server", "workspace_guard", "joint_driver_sim", "joint_driver_linuxcnc", "trajectory_planner",
         "recorder", "tracker_ingester", "calibration", "operator_console")
for _node in NODES:
    COMMANDS[f"import nodes.{_node}"] = [sys.executable, "-c", f"import hexapod_ros.nodes.{_node}"]


def wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({res.returncode}): {res.stderr[-1000:]}")
    return dt


def main() -> int:
    everything = {**BASELINES, **COMMANDS}
    for argv in everything.values():  # once each, unmeasured: the file cache warm, numba's cache loaded once
        wall(argv)
    times: dict[str, list[float]] = {name: [] for name in everything}
    for k in range(REPEATS):
        print(f"startup: round {k + 1} of {REPEATS}", file=sys.stderr, flush=True)
        for name, argv in everything.items():
            times[name].append(wall(argv))
    med = {name: statistics.median(v) for name, v in times.items()}
    numpy_s = med["python -c 'import numpy'"]
    scipy_s = med["python -c 'import numpy, scipy.linalg'"]
    out = {"repeats": REPEATS, "baselines_s": {n: round(med[n], 4) for n in BASELINES}, "commands": {}}
    for name in COMMANDS:
        out["commands"][name] = {"median_s": round(med[name], 4), "min_s": round(min(times[name]), 4),
                                 "max_s": round(max(times[name]), 4),
                                 "ratio_to_numpy_import": round(med[name] / numpy_s, 2),
                                 "ratio_to_numpy_scipy_import": round(med[name] / scipy_s, 2)}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

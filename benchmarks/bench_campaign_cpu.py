"""CPU of the full calibration campaign's seven processes (issue 11). Prints one JSON object.

Runs `hexapod campaign` (full sweeps, the default) and samples the CPU time of every node process
(/proc, utime + stime) from the moment they run until the campaign ends: the average share of one
core per node and in total over the campaign's wall time, and the campaign's result.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
from cpu_probe import cpu_seconds  # noqa: E402

NODES = ("kinematics_server", "workspace_guard", "joint_driver_sim", "trajectory_planner", "tracker_ingester",
         "calibration", "recorder")


def node_pids(parent: int) -> dict[str, int]:
    """The node processes started by `hexapod campaign` (children of `parent`), by executable name."""
    out: dict[str, int] = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                argv = fh.read().split(b"\0")
        except OSError:
            continue
        if ppid != parent:
            continue
        for a in argv[:2]:
            name = os.path.basename(a.decode(errors="replace"))
            if name in NODES:
                out[name] = int(pid)
    return out


def main() -> int:
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    bags = Path(tempfile.mkdtemp(prefix="bench_campaign_cpu_"))
    proc = subprocess.Popen([str(Path(sys.executable).parent / "hexapod"), "campaign", "--bag-dir", str(bags), "--run-id",
                             "cpu", "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, text=True)
    pids: dict[str, int] = {}
    last: dict[str, float] = {}
    t0 = None
    while proc.poll() is None:
        found = node_pids(proc.pid)
        for name, pid in found.items():
            if name not in pids:
                pids[name] = pid
                t0 = t0 or time.monotonic()
        for name, pid in pids.items():
            c = cpu_seconds(pid)
            if c > 0:
                last[name] = c  # the last reading before the process ends
        time.sleep(0.2)
    wall = time.monotonic() - (t0 or time.monotonic())
    stdout = proc.stdout.read() if proc.stdout else ""
    try:
        res = json.loads(stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        res = {"ok": False, "stdout": stdout[-2000:]}
    share = {k: round(v / wall, 4) for k, v in last.items()}
    print(json.dumps({"unit": "average share of one core over the campaign (the machine has 2)",
                      "campaign_ok": bool(res.get("ok")), "campaign_seconds": res.get("seconds"),
                      "wall_seconds_sampled": round(wall, 1), "per_node": share,
                      "total": round(sum(share.values()), 4), "target_total": 0.5}, indent=2))
    return 0 if res.get("ok") else 1


if __name__ == "__main__":
    raise SystemExit(main())

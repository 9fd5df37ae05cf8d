"""The cell on LinuxCNC next to the simulated driver, same run (issue 27). Prints one JSON object.

For each driver (joint_driver_sim; joint_driver_linuxcnc on a LinuxCNC the cell starts) the four nodes of
`hexapod cell` run as processes:
  idle:    drives enabled, holding, no goal: share of one core per process over 10 s;
  moving:  LINEAR moves of 60 mm back and forth for 12 s: the same, and the driver's figures while moving:
           the samples' timing (DriverState.servo_period_jitter_p99/max: for LinuxCNC, a sample's time minus
           when LinuxCNC commanded it, from the stream's consumption), the largest trajectory tracking error,
           the goals' results;
  busy:    LinuxCNC only: the moving case again with one core kept 100 % busy by another process.
CPU of LinuxCNC is every process of its run (rtapi_app with the servo thread, milltask, io,
linuxcncsvr: LinuxCnc.processes()); the bridge is the joint_driver_linuxcnc process. Shares of one core (the machine has 2).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "benchmarks"))
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 80))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from cpu_probe import cpu_share  # noqa: E402

from hexapod_ros.cli.cell import DRIVER_NODES, Cell  # noqa: E402


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _spin() -> None:
    while True:
        pass


def _linuxcnc_pids(cell: Cell) -> dict[str, int]:
    """Every process of the cell's LinuxCNC run, rtapi_app (the servo thread) and linuxcncsvr included: they
    detach from the launcher's session, so the session alone would miss them."""
    if cell.linuxcnc is None:
        return {}
    return {f"linuxcnc:{name}:{pid}": pid for pid, name in cell.linuxcnc.processes().items()}


def _summed(share: dict[str, float]) -> dict[str, float]:
    lc = sum(v for k, v in share.items() if k.startswith("linuxcnc:"))
    out = {k: round(v, 4) for k, v in share.items() if not k.startswith("linuxcnc:")}
    out["linuxcnc_processes"] = round(lc, 4)
    out["total"] = round(sum(share.values()), 4)
    return out


def _moving(client: Any, kin: Any, pids: dict[str, int], seconds: float) -> dict[str, Any]:
    from test_node_cell import _current_pose, _goal

    p0, _ = _current_pose(client, kin)
    stop = threading.Event()
    results: list[int] = []
    jitter: list[tuple[float, float]] = []
    tracking: list[float] = []

    def mover() -> None:
        k = 0
        while not stop.is_set():
            target = p0 + np.array([0.06 if k % 2 == 0 else 0.0, 0.0, 0.0])
            handle = client.send(_goal([target]))
            res = client.wait(handle.get_result_async(), 60.0).result
            results.append(int(res.error_code))
            d = client.latest["driver"]
            jitter.append((d.servo_period_jitter_p99, d.servo_period_jitter_max))
            tracking.append(d.max_tracking_error)
            k += 1

    th = threading.Thread(target=mover, daemon=True)
    th.start()
    time.sleep(2.0)
    share = cpu_share(pids, seconds)
    stop.set()
    th.join(60.0)
    return {"cpu": _summed(share), "goal_results": results,
            "timing_p99_ms": round(max((j[0] for j in jitter), default=0.0) * 1e3, 3),
            "timing_max_ms": round(max((j[1] for j in jitter), default=0.0) * 1e3, 3),
            "max_tracking_error_um": round(max(tracking, default=0.0) * 1e6, 3)}


def run_driver(controller: str) -> dict[str, Any]:
    from test_node_cell import Client, _ready

    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.core.model.kinematics import Kinematics

    kin = Kinematics(load_geometry(ROOT / "config" / "moog_5000e.yaml"))
    logs = Path(tempfile.mkdtemp(prefix=f"bench_lcnc_{controller}_"))
    cell = Cell(ROOT / "config" / "cell.yaml", log_dir=logs, controller=controller)
    cell.start()
    out: dict[str, Any] = {"driver": DRIVER_NODES[controller]}
    try:
        client = Client(DRIVER_NODES[controller])
        _ready(client)
        time.sleep(3.0)
        pids = {p.name: p.proc.pid for p in cell.procs} | _linuxcnc_pids(cell)
        out["idle"] = _summed(cpu_share(pids, 10.0))
        say(f"bench_linuxcnc_driver {controller}: idle {out['idle']}")
        out["moving"] = _moving(client, kin, pids, 12.0)
        say(f"bench_linuxcnc_driver {controller}: moving {out['moving']}")
        if controller == "linuxcnc":
            busy = multiprocessing.Process(target=_spin, daemon=True)
            busy.start()
            try:
                out["moving_one_core_busy"] = _moving(client, kin, pids, 12.0)
            finally:
                busy.terminate()
            say(f"bench_linuxcnc_driver {controller}: moving, one core busy {out['moving_one_core_busy']}")
        client.close()
    finally:
        out["exit_codes"] = cell.stop()
        shutil.rmtree(logs, ignore_errors=True)
    return out


def main() -> int:
    import rclpy

    from hexapod_ros.linuxcnc.process import available

    rclpy.init()
    results: dict[str, Any] = {"unit": "cpu: share of one core (the machine has 2); timing ms; tracking um"}
    results["sim"] = run_driver("sim")
    why = available()
    results["linuxcnc"] = {"skipped": why} if why else run_driver("linuxcnc")
    rclpy.try_shutdown()
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

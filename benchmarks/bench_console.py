"""The operator console (issue 15): joint state -> page latency measured in the browser, and the console's
CPU while the cell moves. Prints one JSON object.

The cell's four nodes and operator_console run as processes (config/cell.yaml); a headless Chromium
(Debian's, driven by Playwright) keeps the page open. A client moves the platform 60 mm back and forth
(LINEAR goals) while:
  latency: for every snapshot the page draws, Date.now() minus the stamp of the joint state it shows
           (same machine, same clock), over the window; target p50 <= 100 ms;
  cpu:     the console process's CPU (utime + stime) over the window, as a share of one core, with the
           page open and, for comparison in the same run, with no page (and at rest before the moves:
           what the process costs with nothing to show); target <= 5 % with the page;
  rate:    snapshots drawn per second (the page's own count), against `update_rate`.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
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

from hexapod_ros.cli.cell import CELL_NODES, Cell, console_url  # noqa: E402

WINDOW = 15.0


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--update-rate", type=float, default=20.0, help="the console's update_rate, Hz")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright
    from test_node_cell import Client, _current_pose, _goal, _ready

    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.core.model.kinematics import Kinematics

    kin = Kinematics(load_geometry(ROOT / "config" / "moog_5000e.yaml"))
    port = free_port()
    cell = Cell(ROOT / "config" / "cell.yaml", log_dir=Path(tempfile.mkdtemp(prefix="bench_console_")),
                nodes=(*CELL_NODES, "operator_console"), extra_args={"operator_console": ["-p", f"port:={port}",
                                                                         "-p", f"update_rate:={args.update_rate}"]})
    cell.start()
    out: dict[str, Any] = {"window_s": WINDOW}
    client = None
    try:
        url = console_url(cell, 30.0)
        if not url:
            raise RuntimeError("the console did not start")
        pid = next(p.proc.pid for p in cell.procs if p.name == "operator_console")
        client = Client()
        _ready(client)
        p0, _ = _current_pose(client, kin)
        stop = threading.Event()
        codes: list[int] = []

        def mover() -> None:
            k = 0
            while not stop.is_set():
                target = p0 + np.array([0.06 if k % 2 == 0 else 0.0, 0.0, 0.0])
                handle = client.send(_goal([target]))
                codes.append(int(client.wait(handle.get_result_async(), 60.0).result.error_code))
                k += 1

        time.sleep(2.0)
        out["cpu_at_rest_no_page"] = round(cpu_share({"c": pid}, WINDOW / 3)["c"], 4)
        say(f"bench_console: at rest, no page, console CPU {out['cpu_at_rest_no_page']:.3f} of a core")
        th = threading.Thread(target=mover, daemon=True)
        th.start()
        time.sleep(2.0)
        out["cpu_moving_no_page"] = round(cpu_share({"c": pid}, WINDOW)["c"], 4)
        say(f"bench_console: no page, console CPU {out['cpu_moving_no_page']:.3f} of a core")
        exe = shutil.which("chromium") or shutil.which("chromium-browser")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            page.wait_for_function("window.hexapodConsole.updates > 10", timeout=20000)
            time.sleep(1.0)
            n0 = page.evaluate("window.hexapodConsole.latencies.length")
            u0 = page.evaluate("window.hexapodConsole.updates")
            t0 = time.monotonic()
            cpu = cpu_share({"c": pid}, WINDOW)["c"]
            dt = time.monotonic() - t0
            lat = np.array(page.evaluate(f"window.hexapodConsole.latencies.slice({n0})"))
            updates = page.evaluate("window.hexapodConsole.updates") - u0
            browser.close()
        stop.set()
        th.join(60.0)
        out["cpu_moving_with_page"] = round(cpu, 4)
        out["cpu_target"] = 0.05
        out["latency_ms"] = {"p50": round(float(np.percentile(lat, 50)) * 1e3, 1),
                             "p99": round(float(np.percentile(lat, 99)) * 1e3, 1),
                             "max": round(float(lat.max()) * 1e3, 1), "samples": int(lat.size),
                             "target_p50": 100.0}
        out["page_updates_per_s"] = round(updates / dt, 1)
        out["update_rate_param_hz"] = args.update_rate
        out["goals"] = {"sent": len(codes), "failed": sum(1 for c in codes if c != 0)}
        say(f"bench_console: page open: console CPU {cpu:.3f} of a core, latency p50 {out['latency_ms']['p50']} ms "
            f"p99 {out['latency_ms']['p99']} ms, {out['page_updates_per_s']} updates/s")
    finally:
        if client is not None:
            client.close()
        out["exit_codes"] = cell.stop()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

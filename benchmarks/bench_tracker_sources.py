"""Calibration through each tracker source (issue 37). Prints JSON.

For each driver (sim, linuxcnc where LinuxCNC is installed) and each source (simulated; t2sa and stream, each
through `hexapod tracker-emulator` on the same simulated machine): `hexapod campaign` (the paper's five steps,
HEXAPOD_BENCH_SWEEP sweep share, 8 validation poses), then `hexapod calibrate`. Reports the best model's validation
position RMS and the campaign's wall time, so what each source adds to the wall time reads against the simulated
source in the same run. The emulator's noise is the simulated tracker's model with another seed.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_DOMAIN_ID", str(40 + os.getpid() % 30))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
BIN = Path(sys.executable).parent
SWEEP = os.environ.get("HEXAPOD_BENCH_SWEEP", "0.5")


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def one(driver: str, source: str, out: Path) -> dict[str, Any]:
    emu = None
    extra: list[str] = []
    try:
        if source == "t2sa":
            emu = subprocess.Popen([str(BIN / "hexapod"), "tracker-emulator", "--protocol", "t2sa", "--port", "0"],
                                   stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            line = emu.stdout.readline() if emu.stdout else ""
            m = re.search(r"127\.0\.0\.1:(\d+)", line)
            assert m, line
            extra = ["--tracker", "t2sa", "--tracker-address", f"127.0.0.1:{m.group(1)}"]
        elif source == "stream":
            port = free_port()
            emu = subprocess.Popen([str(BIN / "hexapod"), "tracker-emulator", "--protocol", "stream", "--port",
                                    str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            extra = ["--tracker", "stream", "--tracker-address", f"127.0.0.1:{port}"]
        run_id = f"{driver}-{source}"
        t0 = time.monotonic()
        res = subprocess.run([str(BIN / "hexapod"), "campaign", "--bag-dir", str(out), "--run-id", run_id,
                              "--sweep-share", SWEEP, "--controller", driver, "--json", *extra],
                             capture_output=True, text=True, timeout=3600)
        wall = time.monotonic() - t0
        camp = json.loads(res.stdout.strip().splitlines()[-1]) if res.stdout.strip() else {}
        if res.returncode != 0:
            return {"ok": False, "error": res.stderr[-1500:]}
        cal = subprocess.run([str(BIN / "hexapod"), "calibrate", str(out / run_id), "--json"], capture_output=True,
                             text=True, timeout=600)
        c = json.loads(cal.stdout.strip().splitlines()[-1])
        best = c["best_method"]
        acc = c["accuracy"]
        return {"ok": True, "campaign_wall_s": round(wall, 1), "steps_s": {s["step"]: round(s["seconds"], 1)
                                                                          for s in camp["steps"]},
                "best_method": best, "validation_rms_mm": acc[best]["position_rms_mm"],
                "before_rms_mm": acc["before (nominal model)"]["position_rms_mm"]}
    finally:
        if emu is not None:
            emu.terminate()
            emu.wait(10)


def main() -> int:
    from hexapod_ros.linuxcnc.process import available

    drivers = ["sim"] + ([] if available() else ["linuxcnc"])
    drivers = [d for d in drivers if d in os.environ.get("HEXAPOD_BENCH_DRIVERS", "sim,linuxcnc").split(",")]
    out: dict[str, Any] = {"sweep_share": float(SWEEP)}
    with tempfile.TemporaryDirectory(prefix="hexapod_bench_sources_") as tmp:
        for driver in drivers:
            for source in ("simulated", "t2sa", "stream"):
                say(f"campaign on {driver} through the {source} source ...")
                r = one(driver, source, Path(tmp))
                say(f"  {r}")
                out[f"{driver}/{source}"] = r
    for driver in drivers:
        base = out.get(f"{driver}/simulated", {})
        for source in ("t2sa", "stream"):
            r = out.get(f"{driver}/{source}", {})
            if base.get("ok") and r.get("ok"):
                r["wall_added_s"] = round(r["campaign_wall_s"] - base["campaign_wall_s"], 1)
                r["rms_ratio_to_simulated"] = round(r["validation_rms_mm"] / base["validation_rms_mm"], 3)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

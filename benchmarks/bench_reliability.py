"""Reliability figures of issue 12. Prints one JSON object.

- recorder: the most a SIGKILL loses, in seconds of recording, at the campaign's rates (joint states
  100 Hz, driver state 20 Hz, a burst of 30 tracker measurements and 3 calibration events every 2 s,
  diagnostics 1 Hz); 6 kills at random moments, each bag recovered with `hexapod bag-recover`; the
  loss is the time from the last message published before the kill to the last one recovered.
- service burst: 4 clients each sending 200 SolveIK requests at once to kinematics_server: answers
  received, median and p99 latency from sending to answer (same run, one machine).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 60))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _publisher(node: Any, stop: threading.Event, stamps: list[float]) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from hexapod_interfaces.msg import CalibrationEvent, DriverState, TrackerMeasurement
    from sensor_msgs.msg import JointState

    js = node.create_publisher(JointState, "/hexapod/joint_states", 50)
    ds = node.create_publisher(DriverState, "/hexapod/driver/state", 10)
    tm = node.create_publisher(TrackerMeasurement, "/tracker/measurements", 1000)
    ev = node.create_publisher(CalibrationEvent, "/hexapod/calibration/events", 100)
    dg = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    k = 0
    t0 = time.monotonic()
    while not stop.is_set():
        js.publish(JointState(name=[f"leg_{i}" for i in range(1, 7)], position=[1.4] * 6, velocity=[0.0] * 6,
                              effort=[0.0] * 6))
        if k % 5 == 0:
            ds.publish(DriverState(state_name="ENABLED"))
        if k % 100 == 0:
            dg.publish(DiagnosticArray())
        if k % 200 == 0:
            for j in range(30):
                tm.publish(TrackerMeasurement(name=f"p{k}_{j}", valid=True, registered=True))
            for e in ("pose_reached", "measured", "completed"):
                ev.publish(CalibrationEvent(step="bench", event=e, index=k))
        stamps.append(time.time())
        k += 1
        time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))


#: where a bag that could not be recovered is kept (the benchmark's own directory is removed)
KEEP_DIR = Path(os.environ.get("HEXAPOD_BENCH_KEEP", Path(tempfile.gettempdir()) / "hexapod_bench_failed_bags"))


def bench_recorder(kills: int = int(os.environ.get("HEXAPOD_BENCH_KILLS", "6"))) -> dict[str, Any]:
    import rclpy

    from hexapod_ros.bag.store import read_messages

    rng = np.random.default_rng(0)
    work = Path(tempfile.mkdtemp(prefix="bench_rec_"))
    node = rclpy.create_node("bench_recorder_source")
    losses = []
    failures: list[dict[str, Any]] = []
    try:
        for k in range(kills):
            run = f"kill{k}"
            rec = subprocess.Popen([str(BIN / "recorder"), "--ros-args", "-p", f"bag_dir:={work}", "-p",
                                    f"run_id:={run}"], stdout=open(work / f"{run}.log", "wb"), stderr=subprocess.STDOUT)
            stop, stamps = threading.Event(), []
            th = threading.Thread(target=_publisher, args=(node, stop, stamps), daemon=True)
            time.sleep(3.0)  # the recorder discovers the topics (every 0.5 s)
            th.start()
            t_start = time.time()
            time.sleep(float(rng.uniform(4.0, 9.0)))
            rec.send_signal(signal.SIGKILL)
            t_kill = time.time()
            rec.wait(10)
            stop.set()
            th.join(5)
            last_sent = max(s for s in stamps if s <= t_kill)
            res = subprocess.run([str(BIN / "hexapod"), "bag-recover", str(work / run), "--json"], capture_output=True,
                                 text=True, timeout=120)
            out = json.loads(res.stdout) if res.stdout.strip() else {}
            if "recovered_bag" not in out:  # kept, and said: what the bag and the tool looked like
                files = sorted((p.name, p.stat().st_size) for p in (work / run).glob("*"))
                kept = KEEP_DIR / f"{run}-{time.strftime('%Y%m%d-%H%M%S')}"
                shutil.copytree(work / run, kept)  # the failing bag outlives the benchmark's directory
                failures.append({"kill": k, "exit": res.returncode, "answer": out or res.stderr[-500:],
                                 "files": files, "seconds_recorded": round(t_kill - t_start, 2), "kept": str(kept)})
                say(f"bench_reliability: kill {k}: bag-recover exit {res.returncode}: {failures[-1]}")
                continue
            times = [t for _topic, t, _m in read_messages(Path(out["recovered_bag"]))]
            last_kept = max(times) * 1e-9 if times else float("nan")
            losses.append(last_sent - last_kept)
            say(f"bench_reliability: kill {k}: {out['messages']} messages recovered, lost the last "
                f"{losses[-1]:.2f} s of recording")
    finally:
        node.destroy_node()
        shutil.rmtree(work, ignore_errors=True)
    return {"kills": kills, "recover_failures": failures, "lost_seconds": [round(x, 3) for x in losses],
            "max_lost_seconds": round(max(losses), 3) if losses else None,
            "median_lost_seconds": round(float(np.median(losses)), 3) if losses else None, "chunk_seconds": 1.0,
            "rates": "joint states 100 Hz, driver state 20 Hz, 30 measurements + 3 events / 2 s, diagnostics 1 Hz"}


def bench_service_burst(clients: int = 4, per_client: int = 200) -> dict[str, Any]:
    import rclpy
    from hexapod_interfaces.srv import SolveIK
    from rclpy.executors import SingleThreadedExecutor

    from hexapod_ros.nodes.common import service_qos, wait_until_matched

    log = tempfile.NamedTemporaryFile(prefix="bench_ks_", suffix=".log", delete=False)
    srv = subprocess.Popen([str(BIN / "kinematics_server")], stdout=log, stderr=subprocess.STDOUT)
    ex = SingleThreadedExecutor()
    nodes, clis = [], []
    try:
        for c in range(clients):
            n = rclpy.create_node(f"bench_burst_{c}")
            ex.add_node(n)
            nodes.append(n)
            cli = n.create_client(SolveIK, "/hexapod/kinematics/solve_ik", qos_profile=service_qos())
            assert wait_until_matched(n, cli, 30.0)
            clis.append(cli)
        sent: list[tuple[float, Any]] = []
        done_at: dict[int, float] = {}
        for cli in clis:
            for k in range(per_client):
                req = SolveIK.Request()
                req.pose.position.x, req.pose.position.z, req.pose.orientation.w = 1e-4 * k, 1.2, 1.0
                fut = cli.call_async(req)
                idx = len(sent)
                fut.add_done_callback(lambda _f, idx=idx: done_at.__setitem__(idx, time.perf_counter()))
                sent.append((time.perf_counter(), fut))
        end = time.monotonic() + 60.0
        while len(done_at) < len(sent) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        lat = np.array([(done_at[i] - sent[i][0]) * 1e3 for i in done_at])
        return {"requests": len(sent), "answered": len(done_at),
                "latency_median_ms": round(float(np.median(lat)), 2) if lat.size else None,
                "latency_p99_ms": round(float(np.percentile(lat, 99)), 2) if lat.size else None,
                "note": "all sent at once; latency includes waiting behind the others (one server thread)"}
    finally:
        for n in nodes:
            n.destroy_node()
        srv.send_signal(signal.SIGINT)
        srv.wait(20)


def main() -> int:
    import rclpy

    rclpy.init()
    try:
        out = {"service_burst": bench_service_burst(), "recorder_sigkill": bench_recorder()}
    finally:
        rclpy.try_shutdown()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

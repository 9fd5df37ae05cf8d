"""Benchmarks of the campaign pieces (issue 5). Prints JSON.

  ingest_file:   point-list parsing (core) of a 20 000-line export, and the same file through
                 tracker_ingester's /tracker/import_file until every point is received over DDS
  ingest_stream: lines per second over the TCP stream, each answered OK
  recorder:      messages per second the recorder node writes (a TrackerMeasurement flood) next to a
                 bare rosbags Writer writing the same serialized messages in one process
  campaign:      `hexapod campaign` duration, full sweeps, 8 validation poses
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
BIN = Path(sys.executable).parent


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def export_text(n: int) -> str:
    rows = ["# units: mm", "name, x, y, z, sx, sy, sz, time"]
    rows += [f"pt_{k:06d}, {1000 + k * 1e-3:.4f}, {k % 97:.4f}, {300 + k % 13:.4f}, 0.008, 0.008, 0.012, {k * 0.01:.2f}"
             for k in range(n)]
    return "\n".join(rows) + "\n"


def bench_parse(n: int = 20_000) -> dict[str, float]:
    from hexapod_ros.core.metrology.pointfile import parse_points

    text = export_text(n)
    t = time.perf_counter()
    res = parse_points(text)
    el = time.perf_counter() - t
    assert len(res.records) == n
    return {"lines": n, "seconds": el, "lines_per_s": n / el}


class Listener:
    def __init__(self) -> None:
        import rclpy
        from hexapod_interfaces.msg import TrackerMeasurement
        from rclpy.executors import SingleThreadedExecutor

        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f"bench_campaign_{os.getpid()}")
        self.count = 0
        self.node.create_subscription(TrackerMeasurement, "/tracker/measurements", self._on, 20000)
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.ex.spin()
        except Exception:  # the context was shut down
            pass

    def _on(self, _msg: Any) -> None:
        self.count += 1

    def close(self) -> None:
        import rclpy.utilities

        rclpy.utilities.try_shutdown()  # wakes the spinning thread first
        self.thread.join(timeout=3.0)
        self.ex.shutdown(timeout_sec=2.0)
        self.node.destroy_node()


def bench_import(tmp: Path, listener: Listener, n: int = 20_000) -> dict[str, float]:
    from hexapod_interfaces.srv import ImportPoints

    f = tmp / "export.csv"
    f.write_text(export_text(n))
    proc = subprocess.Popen([str(BIN / "tracker_ingester"), "--ros-args", "-p", "source:=file"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        cli = listener.node.create_client(ImportPoints, "/tracker/import_file")
        assert cli.wait_for_service(timeout_sec=30)
        end = time.monotonic() + 10
        while listener.node.count_publishers("/tracker/measurements") == 0 and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.5)
        start = listener.count
        t = time.perf_counter()
        fut = cli.call_async(ImportPoints.Request(path=str(f)))
        while not fut.done():
            time.sleep(0.005)
        t_service = time.perf_counter() - t
        end = time.monotonic() + 60
        while listener.count - start < n and time.monotonic() < end:
            time.sleep(0.01)
        el = time.perf_counter() - t
        got = listener.count - start
    finally:
        proc.terminate()
        proc.wait(10)
    return {"points": n, "received": got, "service_s": t_service, "until_all_received_s": el, "points_per_s": got / el}


def bench_stream(listener: Listener, n: int = 5000) -> dict[str, float]:
    log = tempfile.NamedTemporaryFile("w+", delete=False, suffix=".log")
    proc = subprocess.Popen([str(BIN / "tracker_ingester"), "--ros-args", "-p", "source:=stream"], stdout=log,
                            stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        port = None
        end = time.monotonic() + 30
        while port is None and time.monotonic() < end:
            time.sleep(0.1)
            m = re.search(r"stream on 127\.0\.0\.1:(\d+)", Path(log.name).read_text())
            port = int(m.group(1)) if m else None
        assert port is not None
        lines = [f"s_{k:06d} {1000 + k * 1e-3:.4f} 1.0 300.0\n".encode() for k in range(n)]
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            t = time.perf_counter()
            replies = 0
            buf = b""
            for k in range(0, n, 100):
                s.sendall(b"".join(lines[k : k + 100]))
                while buf.count(b"\n") < min(k + 100, n):
                    buf += s.recv(65536)
            replies = buf.count(b"OK")
            el = time.perf_counter() - t
    finally:
        proc.terminate()
        proc.wait(10)
    return {"lines": n, "answered_ok": replies, "seconds": el, "lines_per_s": n / el}


def bench_recorder(tmp: Path, seconds: float = 3.0) -> dict[str, Any]:
    """Bare rosbags write of n serialized messages in one process, then the recorder node fed at
    paced rates: the share of messages that reach the bag at each rate."""
    import rclpy
    from hexapod_interfaces.msg import TrackerMeasurement
    from rclpy.serialization import serialize_message

    from hexapod_ros.bag.store import BagWriter, make_typestore, read_messages

    msg = TrackerMeasurement(name="leg_3_ball", station="S1", source="simulated", valid=True)
    data = serialize_message(msg)
    n = 20_000
    store = make_typestore()
    t = time.perf_counter()
    with BagWriter(tmp / "bare", store) as w:
        w.add_topic("/tracker/measurements", "hexapod_interfaces/msg/TrackerMeasurement")
        for k in range(n):
            w.write("/tracker/measurements", 1_000_000 + k, data)
    out: dict[str, Any] = {"bare_rosbags_msgs_per_s": n / (time.perf_counter() - t), "paced": []}
    node = rclpy.create_node(f"bench_pub_{os.getpid()}")
    pub = node.create_publisher(TrackerMeasurement, "/tracker/measurements", 20000)
    time.sleep(1.0)
    others = pub.get_subscription_count()  # other subscribers (the listener): wait for the recorder's own
    for rate in (1000, 2000, 4000, 8000):
        run = f"rec{rate}"
        proc = subprocess.Popen([str(BIN / "recorder"), "--ros-args", "-p", f"bag_dir:={tmp}", "-p", f"run_id:={run}",
                                 "-p", "topics:=['/tracker/measurements']"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            end = time.monotonic() + 30
            while pub.get_subscription_count() <= others and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(1.0)
            count = int(rate * seconds)
            t0 = time.perf_counter()
            for k in range(count):
                while time.perf_counter() < t0 + k / rate:
                    pass
                pub.publish(msg)
            time.sleep(2.0)
        finally:
            proc.send_signal(2)
            proc.wait(30)
        written = sum(1 for _ in read_messages(tmp / run))
        out["paced"].append({"rate_msgs_per_s": rate, "published": count, "written": written,
                             "written_share": written / count})
    node.destroy_node()
    return out


def bench_campaign(tmp: Path) -> dict[str, Any]:
    t = time.perf_counter()
    res = subprocess.run([str(BIN / "hexapod"), "campaign", "--bag-dir", str(tmp), "--run-id", "bench", "--json"],
                         capture_output=True, text=True, timeout=900)
    el = time.perf_counter() - t
    out = json.loads(res.stdout.strip().splitlines()[-1]) if res.stdout.strip() else {"ok": False}
    return {"ok": out.get("ok"), "wall_s": el, "steps_s": {s["step"]: s["seconds"] for s in out.get("steps", [])}}


def main() -> int:
    out: dict[str, Any] = {}
    say("bench_campaign: parse")
    out["parse_point_file"] = bench_parse()
    listener = Listener()
    try:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            say("bench_campaign: file import over DDS")
            out["ingest_file"] = bench_import(tmp, listener)
            say("bench_campaign: TCP stream")
            out["ingest_stream"] = bench_stream(listener)
            say("bench_campaign: recorder")
            out["recorder"] = bench_recorder(tmp)
            say("bench_campaign: full campaign (about 90 s)")
            out["campaign"] = bench_campaign(tmp)
    finally:
        listener.close()
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

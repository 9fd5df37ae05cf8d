"""CPU of the cell's nodes and the messages on its motion path (issue 11). Prints one JSON object.

For each variant the four nodes of `hexapod cell` run as processes (config/cell.yaml of that tree):
  idle:    drives enabled, holding, no goal: share of one core per node over 15 s;
  moving:  LINEAR moves of 60 mm back and forth for 15 s: share of one core per node, and messages
           per second on the planner -> guard -> driver path (every topic of it, counted by a probe).
Variants, same run:
  after          this tree (trajectories handed over ahead in segments, batched servo, EventsExecutor);
  after_single   the same with HEXAPOD_EXECUTOR=single (rclpy's SingleThreadedExecutor everywhere);
  after_multi    the same with HEXAPOD_EXECUTOR=multi (MultiThreadedExecutor, 2 threads);
  before         the tree at BEFORE (the 100 Hz setpoint stream, a 1 kHz servo thread), run from a git
                 worktree with this venv (its nodes import its own hexapod_ros first).
Figures are a share of one core (1.0 = 100 %); the machine has 2.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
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
BEFORE = os.environ.get("HEXAPOD_BENCH_BEFORE", "03e6acd")
PATH_TOPICS = ("/hexapod/planner/trajectory", "/hexapod/driver/trajectory", "/hexapod/planner/setpoint",
               "/hexapod/driver/command")

from cpu_probe import cpu_share  # noqa: E402

from hexapod_ros.cli.cell import Cell  # noqa: E402


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Counter:
    """Counts messages on the motion path's topics (raw: no deserialisation cost on the probe)."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import PoseStamped
        from hexapod_interfaces.msg import LegTrajectorySegment, PoseTrajectorySegment
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.counts = dict.fromkeys(PATH_TOPICS, 0)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        for topic, typ in zip(PATH_TOPICS, (PoseTrajectorySegment, LegTrajectorySegment, PoseStamped, JointState),
                              strict=True):
            node.create_subscription(typ, topic, self._cb(topic), qos, raw=True)

    def _cb(self, topic: str) -> Any:
        def cb(_data: bytes) -> None:
            self.counts[topic] += 1
        return cb


def run_variant(name: str, tree: Path, env_extra: dict[str, str]) -> dict[str, Any]:
    from test_node_cell import Client, _current_pose, _goal, _ready

    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.core.model.kinematics import Kinematics

    env = dict(os.environ)
    env.update(env_extra)
    env["PYTHONUNBUFFERED"] = "1"
    kin = Kinematics(load_geometry(ROOT / "config" / "moog_5000e.yaml"))
    logs = Path(tempfile.mkdtemp(prefix=f"bench_cpu_{name}_"))
    cell = Cell(tree / "config" / "cell.yaml", log_dir=logs, env=env)
    cell.start()
    out: dict[str, Any] = {"tree": str(tree)}
    try:
        client = Client()
        counter = Counter(client.node)
        _ready(client)
        time.sleep(4.0)
        pids = {p.name: p.proc.pid for p in cell.procs}
        idle = cpu_share(pids, 15.0)
        out["idle"] = {k: round(v, 4) for k, v in idle.items()} | {"total": round(sum(idle.values()), 4)}
        say(f"bench_cell_cpu {name}: idle {out['idle']}")
        p0, _ = _current_pose(client, kin)
        stop = threading.Event()
        results: list[int] = []
        failures: list[str] = []

        def mover() -> None:
            k = 0
            while not stop.is_set():
                target = p0 + np.array([0.06 if k % 2 == 0 else 0.0, 0.0, 0.0])
                handle = client.send(_goal([target]))
                res = client.wait(handle.get_result_async(), 60.0).result
                results.append(int(res.error_code))
                if res.error_code != 0 and len(failures) < 3:
                    failures.append(f"{res.error_code}: {res.error_string}")
                k += 1

        th = threading.Thread(target=mover, daemon=True)
        th.start()
        time.sleep(2.0)
        c0 = dict(counter.counts)
        t0 = time.monotonic()
        moving = cpu_share(pids, 15.0)
        dt = time.monotonic() - t0
        rates = {t: (counter.counts[t] - c0[t]) / dt for t in PATH_TOPICS}
        stop.set()
        th.join(60.0)
        out["moving"] = {k: round(v, 4) for k, v in moving.items()} | {"total": round(sum(moving.values()), 4)}
        out["path_messages_per_s"] = {t: round(v, 2) for t, v in rates.items()} | {
            "total": round(sum(rates.values()), 2)}
        out["move_results"] = results
        out["move_failures"] = failures
        say(f"bench_cell_cpu {name}: moving {out['moving']}, path messages/s {out['path_messages_per_s']}")
        client.close()
    finally:
        out["exit_codes"] = cell.stop()
        shutil.rmtree(logs, ignore_errors=True)
    return out


def main() -> int:
    import rclpy

    rclpy.init()
    results: dict[str, Any] = {"unit": "share of one core (the machine has 2)", "before_commit": BEFORE}
    results["after"] = run_variant("after", ROOT, {})
    results["after_single"] = run_variant("after_single", ROOT, {"HEXAPOD_EXECUTOR": "single"})
    results["after_multi"] = run_variant("after_multi", ROOT, {"HEXAPOD_EXECUTOR": "multi"})
    wt = Path(tempfile.mkdtemp(prefix="hexapod_before_"))
    try:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-f", "--detach", str(wt), BEFORE], check=True,
                       capture_output=True)
        results["before"] = run_variant("before", wt, {"PYTHONPATH": str(wt)})
    except subprocess.CalledProcessError as exc:
        results["before"] = {"error": f"git worktree of {BEFORE} failed: {exc.stderr.decode(errors='replace')}"}
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], capture_output=True)
        shutil.rmtree(wt, ignore_errors=True)
    rclpy.try_shutdown()
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

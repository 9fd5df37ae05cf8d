"""`hexapod tracker-emulator` and `hexapod tracker-import`: the real-tracker side of a cell, at the human edge.

  hexapod tracker-emulator --protocol t2sa [--port P]   a T2SA server (SpatialAnalyzer's interface) measuring the
                                                        simulated cell's ground truth with the tracker noise model
  hexapod tracker-emulator --protocol stream --port P   a stream adapter connected to the ingester's stream port P,
                                                        answering its MEASURE requests the same way
  hexapod tracker-import FILE                           an operator's export (SA ASCII or a point list) into the
                                                        running tracker_ingester (/tracker/import_file)
Faults for rehearsal and tests: --fault KIND:FIRST[-LAST] or KIND:<target> (hexapod_ros.tracker.emulator).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import json_out, names
from hexapod_ros.cli.common import CliError
from hexapod_ros.core.errors import HexapodError

#: the ingester's default station_pose (m, rad), in mm and degrees
DEFAULT_STATION = (3200.0, -1600.0, 1300.0, math.degrees(2.7), math.degrees(0.05), math.degrees(0.4))


def register(sub: Any) -> None:
    em = sub.add_parser("tracker-emulator", help="a T2SA server or stream adapter answering from the simulated "
                                                 "cell's ground truth (tests, rehearsal)")
    em.add_argument("--protocol", choices=("t2sa", "stream"), required=True)
    em.add_argument("--port", type=int, default=0, help="t2sa: the port to serve (0: any free one, printed); stream: "
                                                        "the ingester's stream port to connect to")
    em.add_argument("--host", default="127.0.0.1", help="t2sa: the address to serve on; stream: the ingester's host")
    em.add_argument("--station", default=",".join(f"{v:g}" for v in DEFAULT_STATION),
                    metavar="X,Y,Z,PHI,THETA,SIGMA", help="the tracker in the base frame: mm and T&T degrees (default: "
                                                          "the ingester's station_pose)")
    em.add_argument("--layout", default="", metavar="FILE", help="the cell's target layout (default: built in)")
    em.add_argument("--seed", type=int, default=7, help="noise seed")
    em.add_argument("--no-noise", action="store_true", help="measure the truth exactly")
    em.add_argument("--fault", action="append", default=[], metavar="SPEC",
                    help="KIND:FIRST[-LAST] (measurements numbered from 1) or KIND:<target>; KIND: beam-lost, busy, "
                         "not-ready, unknown, silent, garbage, drop (repeatable)")
    em.add_argument("--namespace", default="", help="the cell's ROS namespace")
    em.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")
    em.set_defaults(run=run_emulator)
    imp = sub.add_parser("tracker-import", help="import an operator's export (SA ASCII or point list) into the cell")
    imp.add_argument("file")
    imp.add_argument("--unit", default="mm", help="the file's unit when it does not say (mm, m, cm, in)")
    imp.add_argument("--namespace", default="", help="the cell's ROS namespace")
    imp.add_argument("--timeout", type=float, default=60.0, help="s to wait for the ingester")
    imp.add_argument("--json", action="store_true")
    imp.set_defaults(run=run_import)


def _station(text: str) -> Any:
    from hexapod_ros.core.model.orientation import tt_to_matrix
    from hexapod_ros.core.model.rigid import Rigid

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise CliError(f"--station '{text}': six numbers X,Y,Z (mm),PHI,THETA,SIGMA (deg)") from None
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        raise CliError(f"--station '{text}': six finite numbers X,Y,Z (mm),PHI,THETA,SIGMA (deg)")
    return Rigid(tt_to_matrix(*np.radians(v[3:])).reshape(3, 3), np.array(v[:3]) * 1e-3)


def run_emulator(args: argparse.Namespace) -> int:
    import rclpy
    import rclpy.utilities
    from hexapod_interfaces.msg import GroundTruth
    from rclpy.executors import SingleThreadedExecutor

    from hexapod_ros.cli.cell import normalise_namespace, scope_discovery
    from hexapod_ros.core.metrology.targets import load_layout, target_positions
    from hexapod_ros.core.metrology.tracker import TrackerErrorModel, measure
    from hexapod_ros.nodes.conversions import truth_arrays
    from hexapod_ros.tracker.emulator import FaultPlan, NotReady, StreamAdapter, T2saServer

    try:
        station = _station(args.station)
        layout = load_layout(args.layout)
        faults = FaultPlan.parse(args.fault)
        namespace = normalise_namespace(args.namespace)
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    if args.protocol == "stream" and not 0 < args.port < 65536:
        raise CliError(f"--protocol stream connects to the ingester's stream port: --port 1-65535, got {args.port}")
    model = TrackerErrorModel(**({} if not args.no_noise else {"range_mpe_a": 0.0, "range_mpe_b": 0.0,
                                                                 "transverse_mpe_a": 0.0, "transverse_mpe_b": 0.0}))
    rng = np.random.default_rng(args.seed)
    lock = threading.Lock()
    latest: list[Any] = [None]

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def measure_target(name: str) -> Any:
        msg = latest[0]
        if msg is None or not msg.valid:
            raise NotReady("no ground truth from the cell yet (/hexapod/sim/ground_truth)")
        a, b, p, r = truth_arrays(msg)
        true_b, unknown = target_positions([name], layout, a, b, p, r)
        if unknown:
            return None
        with lock:
            pt, _cov, _lost = measure(true_b, station, model, rng)
        return pt[0]

    scope_discovery("hexapod tracker-emulator")
    own = not rclpy.utilities.ok()
    if own:
        rclpy.init()
    node = rclpy.create_node(f"hexapod_tracker_emulator_{os.getpid()}", namespace=namespace)
    def on_truth(msg: Any) -> None:
        if latest[0] is None and msg.valid:  # said once: a client may measure from now on (?STAT says so too)
            log("tracker-emulator: the instrument is ready (ground truth from the cell)")
        latest[0] = msg

    node.create_subscription(GroundTruth, names.GROUND_TRUTH, on_truth, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    server: Any
    if args.protocol == "t2sa":
        try:
            server = T2saServer(measure_target, faults, args.port, args.host, log=log,
                                ready=lambda: latest[0] is not None and bool(latest[0].valid)).start()
        except OSError as exc:
            raise CliError(f"cannot serve T2SA on {args.host}:{args.port}: {exc.strerror or exc}") from None
        print(f"tracker-emulator: T2SA on {args.host}:{server.port}", flush=True)
    else:
        server = StreamAdapter(measure_target, faults, (args.host, args.port), log=log).start()
        print(f"tracker-emulator: stream adapter for {args.host}:{args.port}", flush=True)
    end = time.monotonic() + args.duration if args.duration > 0 else math.inf
    try:
        while not stop.is_set() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()  # type: ignore[no-untyped-call]
        if own:
            rclpy.utilities.try_shutdown()
    return 0


def run_import(args: argparse.Namespace) -> int:
    import rclpy
    import rclpy.utilities
    from hexapod_interfaces.srv import ImportPoints
    from rclpy.executors import SingleThreadedExecutor

    from hexapod_ros.cli.cell import normalise_namespace, scope_discovery
    from hexapod_ros.nodes.common import call_service, service_qos

    path = Path(args.file).resolve()
    if not path.is_file():
        raise CliError(f"'{args.file}' is not a file")
    try:
        namespace = normalise_namespace(args.namespace)
    except HexapodError as exc:
        raise CliError(str(exc)) from None
    scope_discovery("hexapod tracker-import")
    own = not rclpy.utilities.ok()
    if own:
        rclpy.init()
    node = rclpy.create_node(f"hexapod_tracker_import_{os.getpid()}", namespace=namespace)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        cli = node.create_client(ImportPoints, names.TRACKER_IMPORT_FILE, qos_profile=service_qos())
        resp = call_service(node, ex, cli, ImportPoints.Request(path=str(path), default_unit=args.unit), args.timeout,
                            idempotent=False)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()  # type: ignore[no-untyped-call]
        if own:
            rclpy.utilities.try_shutdown()
    out = {"success": bool(resp.success), "message": resp.message, "imported": int(resp.imported),
           "errors": list(resp.errors)}
    if args.json:
        print(json_out.dumps(out))
    else:
        print(resp.message)
        for e in resp.errors[:20]:
            print(f"  {e}")
    return 0 if resp.success else 1


def prompt_text(prompt: dict[str, Any]) -> str:
    """The operator's prompt as the terminal shows it (mm): pose k of N, each target, where to find it."""
    if not prompt.get("active"):
        return ""
    head = f"operator: {prompt.get('step') or 'measure'}"
    if prompt.get("index"):
        head += f", pose {prompt['index']} of {prompt['total']} ({prompt.get('label', '')})"
    lines = [head + f": measure {len(prompt['targets'])} targets, {prompt.get('repeats', 1)} shot(s) each; "
             f"expected positions in the {prompt.get('frame', 'tracker')} frame (mm):"]
    for t in prompt["targets"]:
        where = t.get("expected_tracker_mm") or t.get("expected_base_mm")
        at = "  ".join(f"{v:10.1f}" for v in where) if where else "(unknown)"
        mark = {"pending": " ", "measured": "x", "skipped": "-", "failed": "!"}.get(t["status"], "?")
        lines.append(f"  [{mark}] {t['name']:22s} {at}" + (f"   {t['error']}" if t.get("error") else ""))
    lines.append("  then import the export (hexapod tracker-import FILE, or the console's Tracker panel); skip, again "
                 "and abort in the console")
    return "\n".join(lines)


def follow_prompt(node: Any, say: Any) -> Any:
    """Print the operator's prompt on `say` each time what it asks changes (a subscription on `node`)."""
    import json

    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    last: list[Any] = [None]

    def on_prompt(msg: Any) -> None:
        try:
            prompt = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        key = (prompt.get("request_id"), tuple((t["name"], t["status"]) for t in prompt.get("targets", [])))
        if key != last[0]:
            last[0] = key
            text = prompt_text(prompt)
            if text:
                say(text)

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)  # type: ignore[no-untyped-call]
    return node.create_subscription(String, names.TRACKER_OPERATOR_PROMPT, on_prompt, qos)

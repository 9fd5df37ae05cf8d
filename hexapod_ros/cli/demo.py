"""`hexapod demo`: the main job. The kinematics server at work over ROS 2, then the calibration
campaign on the simulated cell, recorded.

Starts kinematics_server as its own process, then, as any client would over DDS:
  1. solve_ik on the paper's kind of poses (home, offsets, 10 deg tilts at several azimuths, an
     unreachable one) and prints lengths, stroke margins and conditioning;
  2. solve_fk on each reachable answer and reports the round-trip error;
  3. streams a circular path as /hexapod/joint_states and checks every /hexapod/platform_pose
     against the commanded path (FK seeded with the previous solution);
  4. computes the maximum tilt workspace for 10 deg (certified bounds, sphere, cylinder,
     singularity certificate) and runs workspace_guard in line: valid setpoints reach the
     driver topic, the first one beyond the stroke stops the stream with its reason (latched);
  5. runs the calibration campaign (`hexapod campaign`): the simulated cell with tracker_ingester,
     calibration and recorder, every step called as a service, the run left in bags/<run-id>/;
  6. calibrates offline from that bag (`hexapod calibrate`): direct and indirect methods, the
     calibrated geometry in bags/<run-id>-calibrated.yaml, the report in bags/<run-id>-report/;
  7. loads the calibrated geometry into the controller nodes and measures the validation poses
     again (`hexapod campaign --geometry ... --steps register_station,accuracy_check,pose_test`, bag
     bags/<run-id>-verify/), then prints commanded against measured poses before and after, and the
     ISO 9283 pose test (`--pose-test-cycles`, run at the end of step 5 and of step 7): AP and RP per
     test pose before and after calibration, in the calibrated model's frames.
Human output in mm and degrees; --json prints one object.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_ros import json_out, names
from hexapod_ros.cli.common import CliError, add_common
from hexapod_ros.core.calibration.data import POSE_TEST, VERIFY_STEPS
from hexapod_ros.core.errors import GeometryError, HexapodError
from hexapod_ros.core.model.geometry import load_geometry
from hexapod_ros.core.model.kinematics import Kinematics, pose_from_tt
from hexapod_ros.core.model.orientation import (
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_angle_between,
    tt_to_matrix,
)
from hexapod_ros.nodes.common import call_service, service_qos
from hexapod_ros.resources import default_geometry_file

DEMO_POSES_MM_DEG: list[tuple[str, tuple[float, float, float, float, float, float]]] = [
    ("home (all legs mid-stroke)", (0.0, 0.0, 1176.9, 0.0, 0.0, 0.0)),
    ("up 150 mm", (0.0, 0.0, 1326.9, 0.0, 0.0, 0.0)),
    ("x +120 mm, y -80 mm", (120.0, -80.0, 1176.9, 0.0, 0.0, 0.0)),
    ("tilt 10 deg, azimuth 0 deg", (0.0, 0.0, 1176.9, 0.0, 10.0, 0.0)),
    ("tilt 10 deg, azimuth 60 deg", (0.0, 0.0, 1176.9, 60.0, 10.0, 0.0)),
    ("tilt 10 deg, azimuth 135 deg, torsion 5 deg", (0.0, 0.0, 1176.9, 135.0, 10.0, 5.0)),
    ("down 400 mm (unreachable)", (0.0, 0.0, 776.9, 0.0, 0.0, 0.0)),
]


def _exe(name: str) -> list[str]:
    """The node executable next to this interpreter (venv), else `python -m`."""
    cand = Path(sys.executable).parent / name
    return [str(cand)] if cand.exists() else [sys.executable, "-m", f"hexapod_ros.nodes.{name}"]


def _workspace_and_guard(kin: Kinematics, geom_path: Path, env: dict[str, str], logdir: Path,
                         say: Any) -> dict[str, Any]:
    """Maximum tilt workspace at 10 deg, then workspace_guard refusing a setpoint outside it."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from hexapod_interfaces.msg import LegSetpoint, SafetyState
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from hexapod_ros.cli.workspace_report import analyse

    say("\n4. maximum tilt workspace for tilts up to 10 deg (certified):")
    ws, _ = analyse(kin.geometry, 10.0)
    lo, hi = ws["volume_bounds_m3"]
    sp, cy = ws["sphere"], ws["cylinder"]
    say(f"   volume in [{lo:.5f}, {hi:.5f}] m^3; inscribed sphere radius {sp['radius_mm']:.2f} mm at z = "
        f"{sp['center_mm'][2]:.1f} mm; vertical cylinder r {cy['radius_mm']:.1f} mm x h {cy['height_mm']:.1f} mm; "
        f"singularity-free: {ws['singularity_free']}")
    guard = subprocess.Popen([*_exe("workspace_guard"), "--ros-args", "-p", f"geometry_file:={geom_path}"],
                             stdout=open(logdir / "workspace_guard.log", "wb"), stderr=subprocess.STDOUT, env=env)
    node = rclpy.create_node("hexapod_demo_guard_client")
    commands: list[LegSetpoint] = []
    states: list[SafetyState] = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(LegSetpoint, names.LEG_COMMAND, commands.append, 100)
    node.create_subscription(SafetyState, names.SAFETY_STATE, states.append, latched)
    pub = node.create_publisher(PoseStamped, names.SETPOINT, 100)
    try:
        end = time.monotonic() + 20.0
        while (pub.get_subscription_count() == 0 or node.count_publishers(names.LEG_COMMAND) == 0) \
                and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        # the guard reads setpoints best effort: a writer that sees the reader can still lose the
        # first samples until the reader has matched it too. Probe with home until one comes back.
        end = time.monotonic() + 20.0
        while not commands and time.monotonic() < end:
            probe = PoseStamped()
            probe.pose.position.z = float(kin.home_position[2])
            pub.publish(probe)
            for _ in range(4):
                rclpy.spin_once(node, timeout_sec=0.05)
        commands.clear()
        # each setpoint is a motion of its own (a stream_gap of silence before it): the guard's arbiter
        # refuses a setpoint 57 mm off the stream in force as a second stream (one motion at a time)
        say("   workspace_guard in line: 6 setpoints rising 57 mm each from home, each a new motion, to the driver "
            "topic ...")
        for k in range(6):
            end = time.monotonic() + 0.6
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
            msg = PoseStamped()
            msg.header.stamp.sec = 100 + k  # told apart from the probes (stamp 0), whose answers may still come
            msg.pose.position.z = float(kin.home_position[2] + 0.057 * k)
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.02)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        commands = [c for c in commands if 100 <= c.header.stamp.sec < 106]
        early_stop = any(not st.forwarding for st in states)
        say(f"   forwarded {len(commands)} of 6 setpoints (the highest, 285 mm above home, is within the stroke)"
            + ("; the stream was stopped early" if early_stop else ""))
        # the stroke ends 292.9 mm above home: one more setpoint 350 mm above home must be refused
        msg = PoseStamped()
        msg.pose.position.z = float(kin.home_position[2] + 0.35)
        pub.publish(msg)
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any(not st.forwarding for st in states):
            rclpy.spin_once(node, timeout_sec=0.05)
        stopped = [st for st in states if not st.forwarding]
        if stopped:
            say(f"   setpoint at z = {stopped[-1].refused_pose.position.z * 1e3:.1f} mm refused, forwarding latched off: "
                f"{stopped[-1].reason.split(';')[0]}")
        ok = len(commands) == 6 and bool(stopped) and ws["singularity_free"]
        return {**{k: ws[k] for k in ("volume_bounds_m3", "sphere", "cylinder", "singularity_free")},
                "guard_forwarded": len(commands), "guard_stopped": bool(stopped), "ok": ok}
    finally:
        node.destroy_node()
        guard.send_signal(2)
        try:
            guard.wait(10)
        except subprocess.TimeoutExpired:
            guard.kill()


def _calibrate_and_verify(camp: dict[str, Any], campaign: dict[str, Any], say: Any) -> dict[str, Any]:
    """Steps 6 and 7: offline calibration of the campaign bag, then the validation poses measured
    again with the calibrated model in the controller nodes; before/after in the model's frames."""
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.calibration_report import write_outputs
    from hexapod_ros.cli.campaign import run_campaign
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.calibration.validation import commanded_vs_measured
    from hexapod_ros.core.errors import BagError, CalibrationError
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.resources import config_dir

    bag = Path(camp["bag"])
    out: dict[str, Any] = {"ok": False}
    say("\n6. offline calibration from the bag (direct and indirect methods):")
    t0 = time.perf_counter()
    try:
        data = read_campaign(bag)
        nominal = load_geometry(default_geometry_file())
        truth_file = campaign.get("as_built") or str(config_dir() / "as_built_sim.yaml")
        cal = run_calibration(data, nominal, info={"bag": str(bag)},
                              truth=load_as_built(truth_file, geometry_dir=config_dir()),
                              thermal=compensation_for(data))
        geometry_out = bag.with_name(bag.name + "-calibrated.yaml")
        summary = write_outputs(cal, geometry_out, bag.with_name(bag.name + "-report"), None, str(bag))
    except (BagError, CalibrationError, GeometryError) as exc:
        say(f"   calibration failed: {exc}")
        out["error"] = str(exc)
        return out
    out["analysis_s"] = time.perf_counter() - t0
    for name, a in summary["accuracy"].items():
        if a:
            say(f"   {name:24s} validation position RMS {a['position_rms_mm']:9.4f} mm (predicted from the commanded "
                "lengths)")
    say(f"   best: {summary['best_method']}; geometry {geometry_out}; report {summary['output']['report']} "
        f"({out['analysis_s']:.1f} s)")
    out["summary"] = {k: summary[k] for k in ("best_method", "accuracy", "output")}
    say("\n7. the calibrated model in the controller: the validation poses commanded and measured again:")
    try:
        cycles = int(campaign.get("pose_test_cycles", 0))
        ver = run_campaign(bag_dir=str(bag.parent), run_id=bag.name + "-verify", say=say,
                           validation_poses=int(campaign.get("validation_poses", 8)),
                           steps=(*VERIFY_STEPS, *((POSE_TEST,) if cycles else ())),
                           geometry=str(geometry_out), as_built=str(campaign.get("as_built") or ""),
                           pose_test_cycles=max(cycles, 1), vap_cycles=int(campaign.get("vap_cycles", -1)),
                           controller=str(campaign.get("controller", "sim")),
                           linuxcnc_wait=float(campaign.get("linuxcnc_wait", 0.0)),
                           tracker=str(campaign.get("tracker", "simulated")),
                           tracker_address=str(campaign.get("tracker_address", "")))
    except (FileExistsError, RuntimeError, HexapodError) as exc:
        say(f"   verification failed to start: {exc}")
        out["error"] = str(exc)
        return out
    out["verify"] = ver
    if not ver.get("ok"):
        return out
    model = cal.model()
    before = commanded_vs_measured(data, model).summary()
    after = commanded_vs_measured(read_campaign(Path(ver["bag"])), model).summary()
    say(f"\n   {'commanded vs measured pose':28s} {'poses':>5s} {'position RMS':>13s} {'max':>9s} {'x, y RMS':>9s} "
        f"{'orientation RMS':>16s}")
    for label, s_ in (("before (nominal model)", before), (f"after ({cal.best})", after)):
        say(f"   {label:28s} {s_['poses']:5d} {s_['position_rms_mm']:10.4f} mm {s_['position_max_mm']:9.4f} "
            f"{s_['horizontal_rms_mm']:9.4f} {s_['orientation_rms_deg']:12.5f} deg")
    out.update(before=before, after=after, ok=True)
    if cycles:
        out[POSE_TEST] = _pose_test_before_after(data, read_campaign(Path(ver["bag"])), model, cal.best, say)
        out["ok"] = out[POSE_TEST] is not None
    return out


def _pose_test_before_after(before_data: Any, after_data: Any, model: Any, best: str | None, say: Any
                            ) -> dict[str, Any] | None:
    """The ISO 9283 pose test of the campaign (nominal model in the controller) and of the verification
    (calibrated model), both measured in the calibrated model's frames: AP and RP per pose."""
    from hexapod_ros.core.errors import CalibrationError
    from hexapod_ros.core.performance.pose_test import POSES, pose_test_characteristics

    try:
        rows = {"before": pose_test_characteristics(before_data, model).summary(),
                "after": pose_test_characteristics(after_data, model).summary()}
    except CalibrationError as exc:
        say(f"   pose test: {exc}")
        return None
    say(f"\n   ISO 9283 pose test, {rows['after']['cycles_complete']} cycles (P1 P5 P4 P3 P2 of the test cube, each pose "
        "approached from one direction), measured with the reflectors:")
    say(f"   {'':24s}" + "".join(f"{n:>20s}" for n in POSES) + f"{'worst':>20s}")
    for label, key in (("before (nominal model)", "before"), (f"after ({best})", "after")):
        r = rows[key]
        cells = "".join(f"{r['poses'][n].get('ap_mm', float('nan')):9.4f}/{r['poses'][n].get('rp_mm', float('nan')):<9.4f}"
                        f"{'':2s}" for n in POSES)
        say(f"   {label:24s}{cells}{r['ap_max_mm']:9.4f}/{r['rp_max_mm']:<9.4f}  AP/RP mm")
    if any(rows[k].get("vap_max_mm") is not None for k in rows):
        say("   multi-directional pose accuracy variation (P1, P2, P4 approached from +x, +y, +z; §7.3):")
        for label, key in (("before (nominal model)", "before"), (f"after ({best})", "after")):
            r = rows[key]
            cells = "".join(f"{n} {r['poses'][n]['vap_mm']:.4f}   " for n in POSES if "vap_mm" in r["poses"][n])
            say(f"   {label:24s}{cells}worst {r['vap_max_mm']:.4f}  vAP mm" if r.get("vap_max_mm") is not None
                else f"   {label:24s}no vAP")
    return rows


def run_demo(geometry: str | None, as_json: bool, n_poses: int = 200, campaign: dict[str, Any] | None = None) -> int:
    """Steps 1-4; then, with `campaign` (keyword arguments of run_campaign), step 5: the calibration
    campaign on the simulated cell, recorded to bags/<run-id>/."""
    result: dict[str, Any] = {}
    code = _run_kinematics_demo(geometry, as_json, n_poses, result)
    if campaign is not None:
        from hexapod_ros.cli.campaign import run_campaign
        from hexapod_ros.core.calibration.data import STEPS

        say = (lambda *a: None) if as_json else print
        on = " driven by LinuxCNC" if campaign.get("controller") == "linuxcnc" else ""
        say(f"\n5. the calibration campaign on the simulated as-built cell{on}, one service per step, recorded:")
        try:
            cycles = int(campaign.get("pose_test_cycles", 0))
            kwargs = {k: v for k, v in campaign.items() if k != "pose_test_cycles"}
            if cycles:  # the pose test before calibration: the nominal model in the controller
                kwargs.update(steps=(*STEPS, POSE_TEST), pose_test_cycles=cycles)
            res = run_campaign(say=say, **kwargs)
        except (FileExistsError, RuntimeError, HexapodError) as exc:
            res = {"ok": False, "error": str(exc)}
            say(f"   campaign failed to start: {exc}")
        result["campaign"] = res
        if res.get("ok"):
            res_cal = _calibrate_and_verify(res, campaign, say)
            result["calibration"] = res_cal
            res = {**res, "ok": bool(res_cal.get("ok"))}
        result["ok"] = bool(result.get("ok")) and bool(res.get("ok"))
        say("\ndemo " + ("passed" if result["ok"] else "FAILED") + (f"; the run is in {res.get('bag')}" if res.get("ok") else ""))
        code = 0 if result["ok"] else 1
    if as_json:
        print(json_out.dumps(result))
    return code


def _ik_fk_over_dds(node: Any, executor: Any, ik_cli: Any, fk_cli: Any, say: Any) -> list[dict[str, Any]]:
    """Steps 1-2: solve_ik of each demo pose, then solve_fk of its answer; one row per pose."""
    from hexapod_interfaces.srv import SolveFK, SolveIK

    rows: list[dict[str, Any]] = []

    def call(cli: Any, req: Any) -> Any:  # IK and FK are idempotent: a lost answer is asked again, counted
        return call_service(node, executor, cli, req, 10.0, idempotent=True)

    say("\n1-2. solve_ik, then solve_fk of its answer (over DDS):")
    say(f"  {'pose':44s} {'reach':5s} {'legs (mm)':>44s} {'min margin':>11s} {'cond':>6s} {'FK err':>9s} {'iter':>4s}")
    for label, (x, y, z, phi, theta, sigma) in DEMO_POSES_MM_DEG:
        p, r = pose_from_tt(x * 1e-3, y * 1e-3, z * 1e-3, np.radians(phi), np.radians(theta), np.radians(sigma))
        req = SolveIK.Request()
        req.pose.position.x, req.pose.position.y, req.pose.position.z = (float(v) for v in p[0])
        q = matrix_to_quaternion(r[0])
        (req.pose.orientation.x, req.pose.orientation.y,
         req.pose.orientation.z, req.pose.orientation.w) = (float(v) for v in q)
        ik = call(ik_cli, req)
        row: dict[str, Any] = {"pose": label, "reachable": bool(ik.reachable),
                               "lengths_mm": [v * 1e3 for v in ik.leg_lengths],
                               "min_stroke_margin_mm": min(ik.stroke_margin) * 1e3,
                               "condition_number": ik.condition_number, "violations": list(ik.violations)}
        fk_txt, it_txt = "-", "-"
        if ik.reachable:
            fk = call(fk_cli, SolveFK.Request(leg_lengths=list(ik.leg_lengths)))
            got = np.array([fk.pose.position.x, fk.pose.position.y, fk.pose.position.z])
            qf = [fk.pose.orientation.x, fk.pose.orientation.y, fk.pose.orientation.z, fk.pose.orientation.w]
            row["fk_position_error_mm"] = float(np.max(np.abs(got - p[0])) * 1e3)
            row["fk_rotation_error_deg"] = float(np.degrees(rotation_angle_between(quaternion_to_matrix(qf), r[0])))
            row["fk_iterations"] = int(fk.iterations)
            fk_txt, it_txt = f"{row['fk_position_error_mm']:.1e}", str(fk.iterations)
        rows.append(row)
        legs = " ".join(f"{v:7.1f}" for v in row["lengths_mm"])
        say(f"  {label:44s} {'yes' if ik.reachable else 'NO':5s} {legs:>44s} "
            f"{row['min_stroke_margin_mm']:9.1f} mm {ik.condition_number:6.2f} {fk_txt:>6s} mm {it_txt:>4s}")
        for v in ik.violations:
            say(f"      {v}")
    return rows


def _stream_joint_states(node: Any, executor: Any, kin: Kinematics, n_poses: int, say: Any
                         ) -> tuple[dict[str, Any], bool]:
    """Step 3: joint states streamed at 200 Hz, each platform pose received back through FK and held
    against the path (every pose, within 1e-9 m); the stream's figures and whether it held."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    t = np.linspace(0.0, 1.0, n_poses)
    path_p = kin.home_position + np.column_stack([0.1 * np.cos(2 * np.pi * t) - 0.1, 0.1 * np.sin(2 * np.pi * t),
                                                  0.05 * np.sin(4 * np.pi * t)])
    path_r = tt_to_matrix(2 * np.pi * t, np.radians(5.0) * np.sin(np.pi * t), np.zeros_like(t))
    lengths = kin.leg_lengths(path_p, path_r)
    received: dict[int, tuple[float, np.ndarray]] = {}
    sent: dict[int, float] = {}

    def on_pose(msg: PoseStamped) -> None:
        received[msg.header.stamp.nanosec] = (time.perf_counter(), np.array(
            [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z]))

    node.create_subscription(PoseStamped, names.PLATFORM_POSE, on_pose, 1000)
    pub = node.create_publisher(JointState, names.JOINT_STATES, 1000)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    end = time.monotonic() + 20.0
    while (pub.get_subscription_count() == 0 or node.count_publishers(names.PLATFORM_POSE) == 0) \
            and time.monotonic() < end:
        time.sleep(0.05)
    period = 0.005  # 200 Hz: twice the cell's joint-state rate, with room for the client's own receiving on 2 cores
    say(f"\n3. streaming {n_poses} joint states at {1 / period:.0f} Hz on /hexapod/joint_states ...")
    t0 = time.perf_counter()
    for k in range(n_poses):
        msg = JointState(name=[f"leg_{i + 1}" for i in range(6)], position=[float(v) for v in lengths[k]])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
        sent[k] = time.perf_counter()
        pub.publish(msg)
        time.sleep(max(0.0, t0 + (k + 1) * period - time.perf_counter()))
    end = time.monotonic() + 10.0
    while len(received) < n_poses and time.monotonic() < end:
        time.sleep(0.02)
    errs = [float(np.max(np.abs(pos - path_p[k]))) for k, (_, pos) in received.items()]
    lat = np.array([(ts - sent[k]) * 1e3 for k, (ts, _) in received.items()])
    stream = {"sent": n_poses, "received": len(received),
              "max_position_error_mm": max(errs) * 1e3 if errs else None,
              "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
              "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None}
    if lat.size:
        say(f"   received {len(received)}/{n_poses} platform poses; largest deviation from the path "
            f"{stream['max_position_error_mm']:.2e} mm; joint state -> pose latency p50 "
            f"{stream['latency_ms_p50']:.2f} ms, p99 {stream['latency_ms_p99']:.2f} ms")
    return stream, len(received) == n_poses and all(e < 1e-9 for e in errs)


def _run_kinematics_demo(geometry: str | None, as_json: bool, n_poses: int, result: dict[str, Any]) -> int:
    import rclpy
    import rclpy.utilities
    from hexapod_interfaces.srv import SolveFK, SolveIK
    from rclpy.executors import SingleThreadedExecutor

    say = (lambda *a: None) if as_json else print
    geom_path = Path(geometry) if geometry else default_geometry_file()
    try:
        kin = Kinematics(load_geometry(geom_path))
    except GeometryError as exc:
        print(f"hexapod demo: {exc}", file=sys.stderr)
        return 2
    g = kin.geometry
    say(f"geometry: {g.name} ({geom_path})")
    say(f"stroke {g.stroke_min[0] * 1e3:.1f} .. {g.stroke_max[0] * 1e3:.1f} mm; home P = "
        f"({kin.home_position[0] * 1e3:.3f}, {kin.home_position[1] * 1e3:.3f}, {kin.home_position[2] * 1e3:.3f}) mm")

    log = Path(tempfile.mkdtemp(prefix="hexapod_demo_")) / "kinematics_server.log"
    from hexapod_ros.cli.cell import scope_discovery

    scope_discovery("hexapod demo")
    env = dict(os.environ)
    server = subprocess.Popen(
        [*_exe("kinematics_server"), "--ros-args", "-p", f"geometry_file:={geom_path}"],
        stdout=open(log, "wb"), stderr=subprocess.STDOUT, env=env,
    )
    rclpy.init()
    node = rclpy.create_node("hexapod_demo_client")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    result.update({"geometry": g.name, "ik": [], "stream": {}})
    try:
        ik_cli = node.create_client(SolveIK, names.SOLVE_IK, qos_profile=service_qos())
        fk_cli = node.create_client(SolveFK, names.SOLVE_FK, qos_profile=service_qos())
        if not ik_cli.wait_for_service(timeout_sec=30.0):
            print(f"hexapod demo: kinematics_server did not come up; its log: {log}", file=sys.stderr)
            return 1

        result["ik"] = _ik_fk_over_dds(node, executor, ik_cli, fk_cli, say)
        result["stream"], stream_ok = _stream_joint_states(node, executor, kin, n_poses, say)
        # 4. the workspace the guard protects, and the guard in line
        result["workspace"] = _workspace_and_guard(kin, geom_path, env, log.parent, say)
        ok = stream_ok and all(row.get("fk_position_error_mm", 0.0) < 1e-6 for row in result["ik"]) \
            and result["workspace"]["ok"]
        result["ok"] = ok
        say("\nsteps 1-4 " + ("passed: every answer checked against the commanded poses" if ok else "FAILED"))
        return 0 if ok else 1
    finally:
        # shut the context down first: it wakes the spinner thread, so executor.shutdown cannot hang
        if rclpy.utilities.ok():
            rclpy.shutdown()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        server.send_signal(2)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()


def register(sub: Any) -> None:
    demo = sub.add_parser("demo", help="run the kinematics server and exercise it over ROS 2")
    add_common(demo)
    demo.add_argument("--poses", type=int, default=200, help="joint states streamed through FK (default 200)")
    demo.add_argument("--no-campaign", action="store_true", help="skip step 5, the recorded calibration campaign")
    demo.add_argument("--bag-dir", default="bags", help="directory of the campaign bag (default bags/)")
    demo.add_argument("--sweep-share", type=float, default=1.0, help="share of the calibration sweeps used (default 1)")
    demo.add_argument("--validation-poses", type=int, default=8, help="poses of the accuracy check (default 8)")
    demo.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine the campaign measures and the calibration is checked against "
                      "(format of config/as_built_sim.yaml; default: that file)")
    demo.add_argument("--pose-test-cycles", type=int, default=3,
                      help="cycles of the ISO 9283 pose test run before calibration (in the campaign) and after (in "
                      "the verification), AP and RP printed; 0 skips it (default 3)")
    demo.add_argument("--vap-cycles", type=int, default=2,
                      help="the pose test's approaches of P1, P2, P4 from each of +x, +y, +z for vAP (ISO 9283 §7.3), "
                      "before and after (default 2; 0: none)")
    from hexapod_ros.cli.cell import add_linuxcnc_wait, add_tracker_options

    add_linuxcnc_wait(demo)
    add_tracker_options(demo)
    demo.add_argument("--controller", choices=("sim", "linuxcnc"), default="sim",
                      help="the campaign's joint driver: sim (default) or linuxcnc (LinuxCNC started with the driver "
                           "configuration, the as-built machine behind its simulated drives)")
    demo.add_argument("--no-console", action="store_true", help="do not start the operator console with the "
                      "campaign (by default it serves on a free port of 127.0.0.1 and its address is printed)")
    demo.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not 0 < args.sweep_share <= 1 or args.validation_poses < 1:
        raise CliError(f"--sweep-share must be in (0, 1] and --validation-poses >= 1, got {args.sweep_share}, "
                       f"{args.validation_poses}")
    if not 0 <= args.pose_test_cycles <= 1000:
        raise CliError(f"--pose-test-cycles must be in [0, 1000], got {args.pose_test_cycles}")
    if not 0 <= args.vap_cycles <= 100:
        raise CliError(f"--vap-cycles must be in [0, 100], got {args.vap_cycles}")
    camp = None if args.no_campaign else {"bag_dir": args.bag_dir, "sweep_share": args.sweep_share,
                                          "validation_poses": args.validation_poses, "as_built": args.as_built,
                                          "console": not args.no_console, "pose_test_cycles": args.pose_test_cycles,
                                          "vap_cycles": args.vap_cycles, "controller": args.controller,
                                          "linuxcnc_wait": args.wait_for_linuxcnc, "tracker": args.tracker,
                                          "tracker_address": args.tracker_address}
    return int(run_demo(geometry=args.geometry, as_json=args.json, n_poses=args.poses, campaign=camp))

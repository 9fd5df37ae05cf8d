"""The calibration campaign end to end in simulation, the bag read back by both readers; step failures."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CAMPAIGN_ARGS, CONFIG, DESIGN_REGION, DESIGN_SEED, VENV_BIN, BackgroundCampaign, wait_for
from hexapod_ros.bag.store import read_messages
from hexapod_ros.cli.cell import CELL_NODES, Cell

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

STEPS = ["register_station", "base_joints", "platform_joints", "actuators", "accuracy_check"]


@pytest.fixture(scope="module")
def busy_core() -> Any:
    """One core kept 100 % busy by another process (a plain busy loop) while the campaign and its
    verification run: the cell must hold on a loaded 2-core machine."""
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "while True:\n    pass"])
    yield proc
    proc.kill()
    proc.wait()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The reduced campaign on a loaded machine: run during the core tests (conftest.BackgroundCampaign,
    pytest keeping one core busy), or here next to a busy loop when the session has no core tests."""
    done = BackgroundCampaign.result()
    if done is None:
        bag_dir = tmp_path_factory.mktemp("bags")
        load = subprocess.Popen([sys.executable, "-c", "while True:\n    pass"])
        try:
            res = subprocess.run([str(VENV_BIN / "hexapod"), CAMPAIGN_ARGS[0], "--bag-dir", str(bag_dir),
                                  *CAMPAIGN_ARGS[1:]], capture_output=True, text=True, timeout=400, cwd=bag_dir)
        finally:
            load.kill()
            load.wait()
        done = (res.returncode, res.stdout, res.stderr, bag_dir)
    rc, stdout, stderr, _ = done
    assert rc == 0, stdout[-3000:] + stderr[-3000:]
    out = json.loads(stdout.strip().splitlines()[-1])
    out["stderr"] = stderr
    return out


def test_a_designed_identification_measures_its_design_within_its_budget_and_calibrates(campaign: dict[str, Any],
                                                                                      tmp_path: Path) -> None:
    """Issue 30 over DDS: the calibration node's designed_poses step (9 min: 9 poses, after the reduced campaign)
    designs within the guard's limits and the budget, measures the reflectors at each designed pose (reached from
    home); the designed campaign alone (its registration, its poses, the validation poses) identifies and predicts."""
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.cli.calibration_report import write_outputs
    from hexapod_ros.core.calibration.data import CampaignData
    from hexapod_ros.core.calibration.design import optimal_design
    from hexapod_ros.core.calibration.pipeline import run_calibration
    from hexapod_ros.core.calibration.thermal import compensation_for
    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.motion.guard import Guard
    from hexapod_ros.resources import default_geometry_file

    designed = next(s for s in campaign["steps"] if s["step"] == "designed_poses")
    assert designed["budget_s"] == 540.0 and designed["identification_time_s"] <= 540.0 and designed["poses"] >= 9
    # as run: the design's time and the move from where the path test left the platform to home
    assert designed["identification_time_s"] <= designed["tracker_time_s"] <= designed["identification_time_s"] + 30.0
    assert all(s["tracker_time_s"] > 0 for s in campaign["steps"] if s["step"] != "path_test")
    guard = Guard(Kinematics(load_geometry(default_geometry_file())))
    planned = optimal_design(guard, 540.0, validation=3, seed=DESIGN_SEED, region=DESIGN_REGION)  # the default limits
    assert designed["fingerprint"] == planned.fingerprint() == campaign["design"]["fingerprint"]
    # issue 36 §2: the plan visits home, where the platform stands each time it comes back: a goal already
    # reached is SUCCESSFUL at once, the step goes on
    home = guard.kin.home_position
    assert np.min(np.linalg.norm(planned.plan[0].poses.positions - home, axis=1)) < 1e-9
    assert not campaign.get("warnings") and campaign["design"]["design"] == "optimal"
    assert campaign["tracker_time_s"] == pytest.approx(sum(s.get("tracker_time_s", 0.0) for s in campaign["steps"]))
    data = read_campaign(campaign["bag"])
    poses = data.of_step("designed_poses")
    assert len(poses) == designed["poses"] and all(set(p.points) == {f"platform_reflector_{j}" for j in (1, 2, 3)}
                                                   for p in poses)
    plan = planned.plan[0].poses
    assert np.allclose([p.commanded_position for p in poses], plan.positions, atol=1e-9)
    assert np.all(guard.check_batch(plan.positions, plan.rotations).ok)
    alone = CampaignData([p for p in data.poses if p.step in ("designed_poses", "accuracy_check")],
                         ["register_station", "designed_poses", "accuracy_check"], {}, data.source)
    out = run_calibration(alone, guard.kin.geometry, thermal=compensation_for(alone, "auto", 11.7e-6))
    assert out.best == "indirect_48" and "direct" not in out.errors and "direct" not in out.models
    rms = out.models["indirect_48"].accuracy.position_rms
    res = write_outputs(out, tmp_path / "m.yaml", tmp_path / "report", None, campaign["bag"])
    print(f"designed campaign alone: validation RMS {rms * 1e3:.4f} mm, predicted 95 % bound "
          f"{res['prediction']['position_error_95_mm']:.4f} mm")
    assert rms < 0.05e-3  # from about 10 mm before (nominal)
    assert res["prediction"]["validation"]["poses"] == 3 and 0.0 < res["prediction"]["position_error_95_mm"] < 0.1
    assert (tmp_path / "report" / "predicted_accuracy.png").stat().st_size > 10_000


def test_every_step_runs_and_the_bag_holds_the_campaign(campaign: dict[str, Any]) -> None:
    assert campaign["ok"] and [s["step"] for s in campaign["steps"]] == [*STEPS, "pose_test", "path_test",
                                                                        "designed_poses"]
    assert all(code == 0 for code in campaign["exit_codes"].values()), campaign["exit_codes"]
    # as `hexapod demo` runs it: with the operator console, whose address is said
    assert "operator_console" in campaign["exit_codes"]
    assert campaign["console_url"].startswith("http://127.0.0.1:") and campaign["console_url"] in campaign["stderr"]
    # the step lines are for people: figures with units, no raw floats (issue 28 §5; --json keeps the precision)
    lines = [ln for ln in campaign["stderr"].splitlines() if any(ln.startswith(f"  {s}: done") for s in STEPS)]
    assert len(lines) == len(STEPS) and "residuals" in lines[0] and " mm" in lines[0], lines
    assert not any(re.search(r"\d\.\d{6,}", ln) for ln in lines), lines
    bag = Path(campaign["bag"])
    counts: Counter[str] = Counter()
    names: Counter[str] = Counter()
    events = []
    temperatures: list[float] = []
    tilts: list[float] = []
    for topic, _, msg in read_messages(bag):
        counts[topic] += 1
        if topic == "/tracker/measurements":
            names[msg.name.rsplit("_", 1)[0] if msg.name.startswith("platform") else msg.name] += 1
            assert msg.valid
            if not msg.name.startswith("nest_"):  # the nests register the station: measured before it is
                assert msg.registered and np.isfinite(msg.point_base.x)
        elif topic == "/hexapod/calibration/events":
            events.append((msg.step, msg.event, msg.index, msg.total))
            if msg.step in ("pose_test", "path_test") and msg.event in ("pose_reached", "path_started"):
                o = msg.commanded_pose.orientation  # the tests' cube tilted by 5 deg toward azimuth 45 deg
                tilts.append(np.degrees(2 * np.arcsin(np.hypot(o.x, o.y))))
        elif topic == "/hexapod/cell_temperature":  # the default machine's profile: 20 deg C, 1 K in the first hour
            temperatures.append(msg.temperature)
            assert msg.header.stamp.sec > 0
    # 9 base poses x 6 leg balls; 11 platform poses + 3 actuator levels for rod balls
    assert names["leg_1_ball"] >= 9 + 3 and names["rod_6_ball"] >= 11 + 3
    assert names["platform_reflector"] >= 3 * (11 + 3 + 3)
    assert names["nest_1"] >= 1
    # the motion goes as segments handed over ahead (about 2 a second), the joint states at 100 Hz
    assert counts["/hexapod/joint_states"] > 1000 and counts["/hexapod/planner/trajectory"] > 40
    assert counts["/hexapod/guard/safety_state"] >= 1 and counts["/hexapod/driver/state"] > 100
    assert counts["/hexapod/cell_temperature"] > 60  # 1 Hz over a campaign of minutes
    assert 20.0 <= temperatures[0] < temperatures[-1] < 20.5  # warming, a campaign of minutes
    assert np.all(np.diff(temperatures) >= 0)
    for step in STEPS:
        assert (step, "started", 0, 0) in events and (step, "completed", 0, 0) in events
    assert ("base_joints", "measured", 9, 9) in events and ("accuracy_check", "measured", 3, 3) in events
    assert ("pose_test", "completed", 0, 0) in events and ("pose_test", "measured", 10, 10) in events
    assert ("pose_test", "measured", 9, 9) in events  # vAP: P1, P2, P4 from +x, +y, +z, once each
    # the path test: two traversals of the linear path, each bracketed by its events, the tracker following
    assert ("path_test", "completed", 0, 0) in events and ("path_test", "path_done", 2, 2) in events
    assert sum(1 for e in events if e[:2] == ("path_test", "path_waypoint")) == 2
    # --test-tilt 5: every pose and path of the ISO tests at the tilted orientation, in the step's summary too
    assert len(tilts) == 10 + 9 + 2 and np.allclose(tilts, 5.0, atol=0.01), tilts
    pose_step = next(s for s in campaign["steps"] if s["step"] == "pose_test")
    assert abs(pose_step["cube_tilt_deg"] - 5.0) < 1e-9 and pose_step["cube_side_mm"] < 300.0, pose_step
    # issue 37: the run's target layout is in the bag, and every step after the registration checked the nests
    from hexapod_ros.bag.campaign_reader import read_campaign
    from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT

    data = read_campaign(bag)
    assert data.layout == DEFAULT_LAYOUT.to_dict()
    assert set(data.drift) == {s["step"] for s in campaign["steps"]} - {"register_station"}, data.drift
    assert not data.drift_flagged() and all(0 < d["max_mm"] < 0.1 for d in data.drift.values()), data.drift
    assert names["nest_1"] >= 1 + len(data.drift)  # the registration, then each drift check


def test_an_independent_reader_decodes_the_same_bag(campaign: dict[str, Any]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = Path(campaign["bag"])
    ours = Counter(topic for topic, _, _ in read_messages(bag))
    theirs: Counter[str] = Counter()
    first_event = None
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        for _s, channel, _m, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            theirs[channel.topic] += 1
            if channel.topic == "/hexapod/calibration/events" and first_event is None:
                first_event = msg
    assert theirs == ours
    assert first_event is not None and first_event.step == "register_station" and first_event.run_id == "sim-1"


def _hexapod(*args: str, cwd: Path, timeout: float = 400.0) -> tuple[int, dict[str, Any]]:
    res = subprocess.run([str(VENV_BIN / "hexapod"), *args, "--json"], capture_output=True, text=True, timeout=timeout,
                         cwd=cwd)
    assert res.stdout.strip(), res.stderr[-3000:]
    return res.returncode, json.loads(res.stdout.strip().splitlines()[-1])


def test_the_calibrated_model_in_the_controller_makes_the_commanded_pose_the_reached_pose(
        campaign: dict[str, Any], tmp_path: Path, busy_core: Any) -> None:
    """The loop closed on the simulated as-built cell: calibrate the recorded (reduced) campaign,
    load the model into kinematics_server, workspace_guard, trajectory_planner and calibration,
    command the validation poses again and measure them with the simulated tracker. Both campaigns
    run with one core of two kept busy by another process (the busy_core fixture)."""
    assert busy_core.poll() is None  # still burning its core
    bag = Path(campaign["bag"])
    model = tmp_path / "calibrated.yaml"
    code, cal = _hexapod("calibrate", str(bag), "--out", str(model), cwd=tmp_path)
    assert code == 0, cal.get("errors")
    assert cal["accuracy"]["before (nominal model)"]["position_rms_mm"] > 1.0
    # the bag has the cell's temperature at every pose: the model is temperature-compensated (auto), and the
    # nodes below run it scaled by the driver's 20 deg C (a factor of 1)
    from hexapod_ros.core.model.calibrated_model import load_calibrated
    assert load_calibrated(model).thermal is not None
    code, ver = _hexapod("campaign", "--bag-dir", str(tmp_path), "--run-id", "verify", "--geometry", str(model),
                         "--steps", "register_station,accuracy_check", "--validation-poses", "3", cwd=tmp_path)
    assert code == 0 and ver["ok"], ver
    code, before = _hexapod("accuracy", str(bag), "--model", str(model), cwd=tmp_path)
    assert code == 0 and before["poses"] == 3 and before["position_rms_mm"] > 1.0
    code, after = _hexapod("accuracy", str(tmp_path / "verify"), "--model", str(model), cwd=tmp_path)
    # reduced sweeps (0.3) leave the joint centres less certain than a full campaign: 0.05 mm here,
    # about 0.01 mm with full sweeps (the sample bag)
    assert code == 0 and after["poses"] == 3 and after["position_rms_mm"] < 0.05, after
    assert after["orientation_rms_deg"] < 0.005
    # the ISO 9283 pose test of the campaign's bag (2 cycles on the nominal model, the second the other
    # way round), analysed offline in the calibrated model's frames: AP is the machine's millimetres
    # (the offline test holds AP after calibration: test_pose_test.py), RP its repeatability
    code, perf = _hexapod("performance", str(bag), "--model", str(model), "--report", str(tmp_path / "perf"),
                          cwd=tmp_path)
    assert code == 0, perf
    test = perf["tests"][0]
    assert test["step_completed"] and test["cycles_complete"] == 2 and not test["partial"]
    for name in ("P1", "P2", "P3", "P4", "P5"):
        row = test["poses"][name]
        assert row["measurements"] == 2 and 1.0 < row["ap_mm"] < 20.0 and row["rp_mm"] < 0.1, (name, row)
    dist = test["distance"]  # AD and RD between P2 and P4 (§7.3), both cycles paired
    assert dist["between"] == ["P2", "P4"] and dist["cycles"] == 2 and abs(dist["ad_mm"]) < 5.0, dist
    assert (tmp_path / "perf" / "report.md").is_file() and (tmp_path / "perf" / "clusters_1.png").is_file()
    assert "Distance accuracy" in (tmp_path / "perf" / "report.md").read_text()
    # each approach followed by the tracker in continuous mode: every pose settles into the 0.1 mm band
    stab = test["stabilisation"]
    assert stab is not None and set(stab["poses"]) == {"P1", "P2", "P3", "P4", "P5"}, stab
    for name, row in stab["poses"].items():
        assert row["approaches"] == 2 and row["never_settled"] == 0, (name, row)
        assert 0 <= row["stabilisation_s_max"] < 1.0 and row["overshoot_mm_max"] < 0.5, (name, row)
    # the path test of the same bag (the linear path at 150 mm/s, 2 cycles, a reflector tracked at 50 Hz): AT is
    # the machine's millimetres too, RT the tracker's single shots, and the speed is the commanded one
    path = test["path_test"]
    assert path["step_completed"] and path["measured_point"].startswith("platform_reflector_1"), path
    (row,) = path["paths"]
    assert row["path"] == "linear" and row["speed_percent"] == 100 and row["cycles"] == 2, row
    assert 1.0 < row["at_mm"] < 20.0 and row["rt_mm"] < 0.1, row
    assert abs(row["av_percent"]) < 1.0 and row["rv_percent"] < 1.0 and row["commanded_speed_mm_s"] == 150.0, row
    assert (tmp_path / "perf" / "paths_1.png").is_file()


def _quiet_start(node: Any) -> None:
    """As `hexapod campaign` does: every node serving, then the start-up load (seven processes
    importing numpy, scipy and rclpy on two cores) left to die down before the first motion."""
    end = time.monotonic() + 60.0
    want = {"/hexapod/calibration/base_joints", "/hexapod/guard/check_trajectory", "/hexapod/driver/enable"}
    while not want <= {n for n, _ in node.get_service_names_and_types()} and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(3.0)


def _call(node: Any, name: str, timeout: float = 60.0) -> Any:
    """Sent once, after the service is matched both ways (a step moves the machine: never repeated)."""
    from std_srvs.srv import Trigger

    from conftest import call_service
    from hexapod_ros.nodes.common import service_qos

    cli = node.create_client(Trigger, name, qos_profile=service_qos())
    return call_service(node, cli, Trigger.Request(), timeout, idempotent=False)


def test_steps_fail_cleanly_when_the_tracker_is_offline_or_loses_the_beam(tmp_path: Path, rclpy_node: Any) -> None:
    import rclpy

    # the calibration node waits tracker_wait (5 s by default) for the tracker's services before it says "offline"
    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "offline", nodes=(*CELL_NODES, "calibration"),
              extra_args={"calibration": ["-p", "tracker_wait:=1.0"]}):
        _quiet_start(rclpy_node)
        assert _call(rclpy_node, "/hexapod/driver/enable").success
        from hexapod_interfaces.msg import CalibrationEvent
        from std_srvs.srv import Trigger

        from hexapod_ros.nodes.common import service_qos, wait_until_matched

        events: list[Any] = []
        sub = rclpy_node.create_subscription(CalibrationEvent, "/hexapod/calibration/events", events.append, 100)
        r = _call(rclpy_node, "/hexapod/calibration/register_station")
        assert not r.success and "offline" in r.message
        # base_joints moves to its first pose before it finds no tracker; meanwhile another step is refused
        cli = rclpy_node.create_client(Trigger, "/hexapod/calibration/base_joints", qos_profile=service_qos())
        assert wait_until_matched(rclpy_node, cli, 30.0)
        running = cli.call_async(Trigger.Request())
        assert wait_for(lambda: (rclpy.spin_once(rclpy_node, timeout_sec=0.05), any(
            e.step == "base_joints" and e.event == "started" for e in events))[1], 30.0)
        busy = _call(rclpy_node, "/hexapod/calibration/register_station")
        assert not busy.success and "another calibration step is running" in busy.message
        rclpy.spin_until_future_complete(rclpy_node, running, timeout_sec=120.0)
        r = running.result()
        assert not r.success and "offline" in r.message  # it moved to the first pose, then found no tracker
        assert wait_for(lambda: (rclpy.spin_once(rclpy_node, timeout_sec=0.05), any(
            e.step == "base_joints" and e.event == "failed" and "offline" in e.message for e in events))[1], 10.0)
        rclpy_node.destroy_subscription(sub)
        r = _call(rclpy_node, "/hexapod/calibration/register_station")  # re-runnable, still a clear answer
        assert not r.success
    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "lost", nodes=("joint_driver_sim", "tracker_ingester", "calibration"),
              extra_args={"tracker_ingester": ["-p", "lost_beam_probability:=1.0"]}):
        # every node serving and the driver's ground truth flowing before the first request
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (
                {"/hexapod/calibration/register_station", "/tracker/measure", "/hexapod/driver/enable"}
                <= {n for n, _ in rclpy_node.get_service_names_and_types()}
                and rclpy_node.count_publishers("/hexapod/sim/ground_truth") > 0):
            time.sleep(0.1)
        time.sleep(2.0)
        r = _call(rclpy_node, "/hexapod/calibration/register_station")
        assert not r.success and "lost beam" in r.message


def test_the_committed_sample_bag_reads_with_both_readers() -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = Path(__file__).resolve().parent.parent / "bags" / "sample-campaign"
    ours = Counter(topic for topic, _, _ in read_messages(bag))
    # the counts bags/README.md gives: zstd-compressed chunks, read by rosbags and by mcap (CRCs checked)
    assert ours["/tracker/measurements"] == 8333 and ours["/hexapod/calibration/events"] == 227
    assert ours["/hexapod/cell_temperature"] == 386
    with open(bag / "sample-campaign.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        theirs = Counter(ch.topic for _s, ch, _m, _d in reader.iter_decoded_messages())
        summary = reader.get_summary()
    assert theirs == ours
    assert summary is not None and {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_the_campaign_plans_within_the_guards_own_limits_and_refuses_a_plan_before_moving(
        tmp_path: Path, rclpy_node: Any, kin: Any) -> None:
    """Issue 28 §1: the guard node owns the limits. Its cones at 25 deg and a user envelope (a 70 mm cylinder
    off the axis, 8 deg of tilt): the steps plan inside them (the calibration node reads the guard's parameters
    at each step), every pose commanded lies inside the envelope (its geometry) and within the cones (the
    plain-loop oracle), and the guard passed it (the move went through it). The envelope then lowered at run
    time below the actuators' 92 % stroke level: that step fails before its first motion, naming the pose and
    the envelope."""
    import rclpy
    from guard_oracle import Oracle
    from hexapod_interfaces.msg import CalibrationEvent
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from conftest import call_service
    from hexapod_ros.core.model.orientation import quaternion_to_matrix
    from hexapod_ros.nodes.common import service_qos

    cone, centre, radius, max_tilt = math.radians(25.0), (0.01, -0.02), 0.07, math.radians(8.0)
    guard_args = ["-p", f"base_joint_half_angle:={cone}", "-p", f"platform_joint_half_angle:={cone}",
                  "-p", "envelope_enabled:=true", "-p", f"envelope_centre_xy:=[{centre[0]}, {centre[1]}]",
                  "-p", f"envelope_radius:={radius}", "-p", "envelope_z_min:=0.90", "-p", "envelope_z_max:=1.43",
                  "-p", f"envelope_max_tilt:={max_tilt}"]
    with Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "limits", nodes=(*CELL_NODES, "tracker_ingester", "calibration"),
              extra_args={"workspace_guard": guard_args,
                          "calibration": ["-p", "validation_poses:=4", "-p", "settle_time:=0.1", "-p", "repeats:=1"]}):
        _quiet_start(rclpy_node)
        events: list[Any] = []
        sub = rclpy_node.create_subscription(CalibrationEvent, "/hexapod/calibration/events", events.append, 1000)
        assert _call(rclpy_node, "/hexapod/driver/enable").success
        assert _call(rclpy_node, "/hexapod/calibration/register_station").success
        for step in ("accuracy_check", "actuators"):
            r = _call(rclpy_node, f"/hexapod/calibration/{step}", 120.0)
            assert r.success, r.message
        # the guard's envelope lowered below the 92 % level: the plan is refused whole, nothing moves
        setp = rclpy_node.create_client(SetParameters, "/workspace_guard/set_parameters", qos_profile=service_qos())
        time.sleep(0.5)  # the last move's samples have run out (the guard takes no new limits while they are due)
        res = call_service(rclpy_node, setp, SetParameters.Request(parameters=[ParameterMsg(
            name="envelope_z_max", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.40))]))
        assert res is not None and res.results[0].successful, res
        r = _call(rclpy_node, "/hexapod/calibration/actuators", 60.0)
        assert not r.success and "nothing moved" in r.message and "92 % of stroke" in r.message, r.message
        assert "envelope" in r.message, r.message
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not any(e.event == "failed" for e in events):
            rclpy.spin_once(rclpy_node, timeout_sec=0.05)
        rclpy_node.destroy_subscription(sub)
    reached = [e for e in events if e.event == "pose_reached"]
    assert len(reached) == 4 + 3, [(e.step, e.event) for e in events]  # 4 validation poses, 3 stroke levels
    failed = [k for k, e in enumerate(events) if e.event == "failed"]
    assert failed and not any(e.event == "pose_reached" for e in events[failed[0] - 1:]), "a refused plan moved"
    oracle = Oracle(kin)
    for e in reached:
        p = np.array([e.commanded_pose.position.x, e.commanded_pose.position.y, e.commanded_pose.position.z])
        q = e.commanded_pose.orientation
        r_ = quaternion_to_matrix(np.array([q.x, q.y, q.z, q.w])).reshape(3, 3)
        assert math.hypot(p[0] - centre[0], p[1] - centre[1]) <= radius + 1e-9 and 0.90 <= p[2] <= 1.43, (e.message, p)
        assert math.acos(min(1.0, float(r_[2, 2]))) <= max_tilt + 1e-9, e.message
        v = oracle.values(p, r_)
        assert v["base_angle"] <= cone + 1e-9 and v["platform_angle"] <= cone + 1e-9, (e.message, v)


def test_a_campaign_that_fails_on_the_machine_exits_1_and_keeps_its_bag(tmp_path: Path) -> None:
    """The controller is given a model whose stroke ends at 1300 mm while the machine stands at
    mid-stroke (1397 mm): the station registers (no motion), the first motion of base_joints is
    refused because the measured legs are outside the model's stroke. `hexapod campaign` exits 1
    (a failed campaign, not bad input: 2), says which step failed and why, shuts every node down
    cleanly and keeps what was measured up to there in the bag."""
    text = (CONFIG / "moog_5000e.yaml").read_text()
    assert "  max: 1651.0" in text
    short = tmp_path / "short_stroke.yaml"
    short.write_text(text.replace("  max: 1651.0", "  max: 1300.0"))
    bag_dir = tmp_path / "bags"
    res = subprocess.run([str(VENV_BIN / "hexapod"), "campaign", "--bag-dir", str(bag_dir), "--run-id", "fails",
                          "--geometry", str(short), "--steps", "register_station,base_joints", "--sweep-share", "0.3",
                          "--json"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 1, res.stdout[-2000:] + res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["ok"] is False
    assert [(s["step"], s["success"]) for s in out["steps"]] == [("register_station", True), ("base_joints", False)]
    assert "stroke" in out["steps"][1]["error"], out["steps"][1]
    assert all(code == 0 for code in out["exit_codes"].values()), out["exit_codes"]
    assert "base_joints: FAILED" in res.stderr and "campaign stopped" in res.stderr
    events = [(m.step, m.event) for topic, _, m in read_messages(Path(out["bag"]), ["/hexapod/calibration/events"])]
    assert ("register_station", "completed") in events and ("base_joints", "failed") in events, events
    assert ("base_joints", "completed") not in events
    nests = [m.name for _, _, m in read_messages(Path(out["bag"]), ["/tracker/measurements"])]
    assert {"nest_1", "nest_2", "nest_3"} <= set(nests), nests

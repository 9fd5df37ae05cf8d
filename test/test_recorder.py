"""The recorder node: bags read back with rosbags and with mcap + mcap-ros2-support; SIGINT and SIGKILL."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import yaml

from conftest import VENV_BIN, NodeProcess, wait_for
from hexapod_ros.bag.store import read_messages, recover
from hexapod_ros.core.errors import BagError

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)


def _start(tmp: Path, run_id: str) -> NodeProcess:
    return NodeProcess([str(VENV_BIN / "recorder"), "--ros-args", "-p", f"bag_dir:={tmp}", "-p", f"run_id:={run_id}"],
                       tmp / f"{run_id}.log")


def _mcap_counts(mcap_file: Path) -> tuple[Counter[str], list[Any]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: Counter[str] = Counter()
    tracker = []
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, ros_msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == "/tracker/measurements":
                tracker.append(ros_msg)
    return counts, tracker


def _publish(node: Any, n: int, payload: int = 0) -> None:
    from hexapod_interfaces.msg import TrackerMeasurement
    from sensor_msgs.msg import JointState

    js = node.create_publisher(JointState, "/hexapod/joint_states", 1000)
    tm = node.create_publisher(TrackerMeasurement, "/tracker/measurements", 1000)
    assert wait_for(lambda: js.get_subscription_count() > 0 and tm.get_subscription_count() > 0, 20.0)
    for k in range(n):
        js.publish(JointState(name=[f"leg_{i}" for i in range(1, 7)], position=[1.4 + 1e-6 * k] * 6))
        m = TrackerMeasurement(name=f"leg_3_ball_{k:04d}", station="S1", source="simulated", valid=True,
                               message="x" * payload)
        m.point_base.x, m.covariance_base[0] = 1e-3 * k, 1e-10
        tm.publish(m)
        time.sleep(0.002)
    node.destroy_publisher(js)
    node.destroy_publisher(tm)


def test_bag_is_read_back_by_both_readers_after_sigint(tmp_path: Path, rclpy_node: Any) -> None:
    from hexapod_interfaces.msg import SafetyState
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    guard_state = rclpy_node.create_publisher(SafetyState, "/hexapod/guard/safety_state", latched)
    guard_state.publish(SafetyState(forwarding=False, reason="published before the recorder started"))
    rec = _start(tmp_path, "run-a")
    try:
        _publish(rclpy_node, 300)
        time.sleep(1.0)
    finally:
        assert rec.stop() == 0, rec.log()
        rclpy_node.destroy_publisher(guard_state)
    bag = tmp_path / "run-a"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    got = Counter(topic for topic, _, _ in read_messages(bag))
    assert got["/hexapod/joint_states"] == 300 and got["/tracker/measurements"] == 300
    assert got["/hexapod/guard/safety_state"] == 1  # the latched message, received late
    msgs = [m for topic, _, m in read_messages(bag, ["/tracker/measurements"])]
    assert msgs[7].name == "leg_3_ball_0007" and msgs[7].point_base.x == pytest.approx(0.007)
    counts, tracker = _mcap_counts(bag / "run-a.mcap")  # an independent reader
    assert counts["/hexapod/joint_states"] == 300 and counts["/tracker/measurements"] == 300
    assert tracker[299].name == "leg_3_ball_0299" and tracker[299].covariance_base[0] == pytest.approx(1e-10)


def test_after_sigkill_the_complete_chunks_are_recovered(tmp_path: Path, rclpy_node: Any) -> None:
    rec = _start(tmp_path, "run-k")
    try:
        _publish(rclpy_node, 1200, payload=1500)  # about 2 MiB: at least one complete 1 MiB chunk
        time.sleep(1.0)
    finally:
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(10)
        rec.stop()
    bag = tmp_path / "run-k"
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError):
        list(read_messages(bag))
    cli = subprocess.run([str(VENV_BIN / "hexapod"), "bag-recover", str(bag), "--json"], capture_output=True, text=True,
                         timeout=60)
    assert cli.returncode == 0, cli.stderr
    out = json.loads(cli.stdout)
    fixed, n = Path(out["recovered_bag"]), int(out["messages"])
    # every message of the complete chunks, as the mcap library counts them in the cut file
    from test_bag_damage import _chunks

    whole = _chunks(next(bag.glob("*.mcap")).read_bytes())
    assert n == sum(1 for _c, recs in whole for r in recs if type(r).__name__ == "Message") and n >= 500
    assert recover(bag)[1] == n  # the library call gives the same
    got = Counter(topic for topic, _, _ in read_messages(fixed))
    assert sum(got.values()) == n and got["/tracker/measurements"] >= 250
    counts, tracker = _mcap_counts(next(fixed.glob("*.mcap")))
    assert sum(counts.values()) == n
    names = [m.name for m in tracker]
    assert names == sorted(names) and names[0] == "leg_3_ball_0000"  # a prefix of the run, in order


def test_recorder_refuses_an_existing_run(tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    rec = _start(tmp_path, "taken")
    assert rec.proc.wait(30) == 2
    assert "already exists" in rec.log()
    rec.stop()

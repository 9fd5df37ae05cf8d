"""tracker_ingester over DDS: file import (good and bad rows), the TCP line stream, registration refusal,
the continuous mode."""

from __future__ import annotations

import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from conftest import VENV_BIN, NodeProcess, call_service, wait_for

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)


def _ingester(tmp: Path, name: str, *params: str) -> NodeProcess:
    argv = [str(VENV_BIN / "tracker_ingester"), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return NodeProcess(argv, tmp / f"{name}.log")


@pytest.fixture()
def measurements(rclpy_node: Any) -> Iterator[list[Any]]:
    from hexapod_interfaces.msg import TrackerMeasurement

    got: list[Any] = []
    sub = rclpy_node.create_subscription(TrackerMeasurement, "/tracker/measurements", got.append, 100)
    _SUBS[id(got)] = sub
    yield got
    _SUBS.pop(id(got), None)
    rclpy_node.destroy_subscription(sub)


#: the fixture's subscriptions, so that a test can wait until the reader has matched the tracker's writer
_SUBS: dict[int, Any] = {}


def _matched(node: Any, got: list[Any]) -> bool:
    """The measurements' reader has matched a writer (not only seen one in the graph), then settled: a
    reliable volatile message sent before the match would be lost."""
    ok = _spin_until(node, lambda: _SUBS[id(got)].get_publisher_count() > 0, 10.0)
    # and the writer's side of the match: on a loaded machine 0.5 s was once not enough (a live-stream
    # point published after it was lost, 1 clean run in 3 of issue 25's session)
    _spin_until(node, lambda: False, 1.5)
    return ok


def _spin_until(node: Any, pred: Any, timeout: float) -> bool:
    import rclpy

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
        if pred():
            return True
    return False


def test_file_import_keeps_good_rows_and_names_bad_ones(tmp_path: Path, rclpy_node: Any,
                                                         measurements: list[Any]) -> None:
    from hexapod_interfaces.srv import ImportPoints

    f = tmp_path / "export.csv"
    f.write_text("# units: mm\nname, x, y, z, sx, sy, sz\nA, 1000, 0, 300, 0.01, 0.01, 0.01\n"
                 "B, 1001, nan, 300\nA, 1, 2, 3\nC, 1002, 1, 301, 0.01, 0.01, 0.02\nD, 5\n")
    proc = _ingester(tmp_path, "file", "source:=file")
    try:
        cli = rclpy_node.create_client(ImportPoints, "/tracker/import_file")
        assert cli.wait_for_service(timeout_sec=20.0)
        # the points are published once (volatile): the subscription must be matched both ways first
        assert _matched(rclpy_node, measurements)
        resp = call_service(rclpy_node, cli, ImportPoints.Request(path=str(f), station="S7"), idempotent=False)
        assert resp.success and resp.imported == 2, resp.message
        assert len(resp.errors) == 3
        assert any("line 4" in e and "not finite" in e for e in resp.errors)
        assert any("duplicate point name 'A'" in e for e in resp.errors)
        assert any("line 7" in e for e in resp.errors)
        assert _spin_until(rclpy_node, lambda: len(measurements) >= 2, 5.0)
        a = next(m for m in measurements if m.name == "A")
        assert a.point_tracker.x == pytest.approx(1.0) and a.covariance_tracker[0] == pytest.approx(1e-10)
        assert a.station == "S7" and a.source == "file" and not a.registered
        # a file that cannot be read at all: a clear refusal, and the node keeps serving
        bad = tmp_path / "bad.txt"
        bad.write_text("# units: furlong\nA 1 2 3\n")
        binary = tmp_path / "binary.csv"
        binary.write_bytes(bytes(range(256)) * 16)
        for path, needle in ((bad, "furlong"), (tmp_path / "missing.csv", "cannot read"), (binary, "not UTF-8"),
                             (tmp_path, "directory")):
            r = call_service(rclpy_node, cli, ImportPoints.Request(path=str(path)), idempotent=False)
            assert not r.success and needle in r.message
    finally:
        assert proc.stop() == 0, proc.log()


def test_live_stream_over_tcp(tmp_path: Path, rclpy_node: Any, measurements: list[Any]) -> None:
    proc = _ingester(tmp_path, "stream", "source:=stream")
    try:
        assert wait_for(lambda: "stream on 127.0.0.1:" in proc.log(), 20.0), proc.log()
        port = int(re.search(r"stream on 127\.0\.0\.1:(\d+)", proc.log()).group(1))  # type: ignore[union-attr]
        assert _matched(rclpy_node, measurements)
        replies: list[str] = []
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            s.sendall(b"# units: m\nP1 1.0 2.0 3.0\nP2 1.5 abc 3.5\n")
            buf = b""
            end = time.monotonic() + 5
            while buf.count(b"\n") < 2 and time.monotonic() < end:
                buf += s.recv(4096)
            replies = buf.decode().splitlines()
        assert replies[0] == "OK" and replies[1].startswith("ERR") and "abc" in replies[1]
        assert _spin_until(rclpy_node, lambda: any(m.name == "P1" for m in measurements), 5.0)
        p1 = next(m for m in measurements if m.name == "P1")
        assert p1.source == "stream" and p1.point_tracker.y == pytest.approx(2.0)
        # a last record without its newline, the client closing its side: taken and answered (issue 12 §7)
        with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
            s.sendall(b"# units: MM\nP3 1000 2000 3000")
            s.shutdown(socket.SHUT_WR)
            reply = s.recv(4096).decode()
        assert reply == "OK\n"
        assert _spin_until(rclpy_node, lambda: any(m.name == "P3" for m in measurements), 5.0)
        p3 = next(m for m in measurements if m.name == "P3")
        assert p3.point_tracker.z == pytest.approx(3.0)
    finally:
        assert proc.stop() == 0, proc.log()


def test_registration_without_ground_truth_or_nests_is_refused(tmp_path: Path, rclpy_node: Any) -> None:
    from hexapod_interfaces.srv import Measure, RegisterStation

    proc = _ingester(tmp_path, "sim")  # simulated, but no driver: no ground truth
    try:
        cli = rclpy_node.create_client(RegisterStation, "/tracker/register_station")
        assert cli.wait_for_service(timeout_sec=20.0)
        r = call_service(rclpy_node, cli, RegisterStation.Request())
        assert not r.success and "ground truth" in r.message
        mcli = rclpy_node.create_client(Measure, "/tracker/measure")
        assert mcli.wait_for_service(timeout_sec=10.0)
        r = call_service(rclpy_node, mcli, Measure.Request(names=["nest_1"]))
        assert not r.success and "ground truth" in r.message
    finally:
        assert proc.stop() == 0, proc.log()



def test_a_large_import_delivers_what_it_reports_and_the_node_keeps_answering(tmp_path: Path, rclpy_node: Any) -> None:
    """Issue 12 §6: 200 000 rows used to block the node for 81 s and report 200 000 while a reliable
    subscriber got 58 000. Now every point reported is acknowledged by the subscriber (counted here),
    and the node answers other services during the import (100 000 rows here: already 2.5 times what a
    subscriber got then, at half the suite's seconds)."""
    import threading

    import rclpy
    from hexapod_interfaces.msg import TrackerMeasurement
    from hexapod_interfaces.srv import ImportPoints, RegisterStation
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hexapod_ros.nodes.common import service_qos

    n_rows = 100_000
    f = tmp_path / "big.csv"
    f.write_text("# units: mm\n" + "".join(f"p{k:06d} {k * 1e-3:.3f} 1 2\n" for k in range(n_rows)))
    proc = _ingester(tmp_path, "big", "source:=file")
    node = rclpy.create_node(f"big_import_client_{time.monotonic_ns()}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    # the counting subscriber: its own node, in no executor, drained by a tight take loop (an executor
    # callback per message is what a Python subscriber of 200 000 points cannot afford)
    sub_node = rclpy.create_node(f"big_import_counter_{time.monotonic_ns()}")
    got = [0]
    stop = threading.Event()

    def drain(handle: Any) -> None:
        while not stop.is_set():
            with handle:
                taken = handle.take_message(TrackerMeasurement, True)
            if taken is None:
                time.sleep(0.0005)
            else:
                got[0] += 1

    try:
        sub = sub_node.create_subscription(TrackerMeasurement, "/tracker/measurements", lambda _d: None,
                                           QoSProfile(depth=n_rows + 1000, reliability=ReliabilityPolicy.RELIABLE),
                                           raw=True)
        drainer = threading.Thread(target=drain, args=(sub.handle,), daemon=True)
        drainer.start()
        imp = node.create_client(ImportPoints, "/tracker/import_file", qos_profile=service_qos())
        reg = node.create_client(RegisterStation, "/tracker/register_station", qos_profile=service_qos())
        assert imp.wait_for_service(timeout_sec=20.0) and reg.wait_for_service(timeout_sec=20.0)
        end = time.monotonic() + 10
        while node.count_publishers("/tracker/measurements") == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.05)  # let the match complete both ways
        fut = imp.call_async(ImportPoints.Request(path=str(f)))
        answers_during = 0
        end = time.monotonic() + 240.0
        while not fut.done() and time.monotonic() < end:
            r = reg.call_async(RegisterStation.Request())
            ex.spin_until_future_complete(r, timeout_sec=20.0)
            if r.done() and not fut.done():
                answers_during += 1  # answered (a refusal: no nests measured) while the import ran
            ex.spin_once(timeout_sec=0.2)
        resp = fut.result()
        assert resp.success and resp.imported == n_rows, resp.message
        assert wait_for(lambda: got[0] >= n_rows, 60.0), got[0]
        assert got[0] == n_rows  # every point reported was delivered, none twice
        assert answers_during >= 1
    finally:
        stop.set()
        node.destroy_node()
        sub_node.destroy_node()
        assert proc.stop() == 0, proc.log()


def test_set_station_moves_the_tracker_and_asks_for_a_new_registration(tmp_path: Path, rclpy_node: Any) -> None:
    """Issue 12 §12: /tracker/set_station takes a pose (a bad one refused with its field), names the new
    station and drops the registration, so that measuring needs a new one."""
    from hexapod_interfaces.srv import SetStation

    proc = _ingester(tmp_path, "station", "source:=simulated")
    try:
        cli = rclpy_node.create_client(SetStation, "/tracker/set_station")
        req = SetStation.Request(station="S2")
        req.pose.position.x, req.pose.position.y, req.pose.position.z = 3.0, 1.0, 1.4
        req.pose.orientation.w = 1.0
        r = call_service(rclpy_node, cli, req, idempotent=False)
        assert r.success and "S2" in r.message and "register" in r.message
        bad = SetStation.Request(station="S3")
        bad.pose.position.x = float("nan")
        bad.pose.orientation.w = 1.0
        r = call_service(rclpy_node, cli, bad, idempotent=False)
        assert not r.success and "pose" in r.message
    finally:
        assert proc.stop() == 0, proc.log()


def test_continuous_mode_samples_the_true_pose_at_its_rate_with_the_trackers_clock(tmp_path: Path,
                                                                                   rclpy_node: Any) -> None:
    """Issue 16: the tracker follows a moving platform. The test plays the simulated cell's ground truth
    at 100 Hz (a platform moving 1 mm per message); the tracker set to 50 Hz and a 6-DoF target (the
    three reflectors) answers every second message with three samples stamped at the true pose's instant
    plus its clock offset, each within the tracker's noise of the true reflector, and stops when told."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import Point
    from hexapod_interfaces.msg import GroundTruth, TrackerMeasurement
    from std_srvs.srv import SetBool

    from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT
    from hexapod_ros.core.model.geometry import load_geometry
    from hexapod_ros.core.model.kinematics import Kinematics
    from hexapod_ros.core.model.orientation import tt_to_matrix
    from hexapod_ros.resources import default_geometry_file

    kin = Kinematics(load_geometry(default_geometry_file()))
    names = ["platform_reflector_1", "platform_reflector_2", "platform_reflector_3"]
    proc = _ingester(tmp_path, "continuous", "source:=simulated", "continuous_rate:=50.0", "clock_offset:=0.25",
                     "continuous_targets:=[" + ",".join(f"'{n}'" for n in names) + "]")
    got: list[Any] = []
    sub = rclpy_node.create_subscription(TrackerMeasurement, "/tracker/measurements", got.append, 1000)
    pub = rclpy_node.create_publisher(GroundTruth, "/hexapod/sim/ground_truth", 100)
    try:
        cli = rclpy_node.create_client(SetBool, "/tracker/continuous")
        r = call_service(rclpy_node, cli, SetBool.Request(data=True), idempotent=True)
        assert r.success and "50 Hz" in r.message, r.message
        assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
        t0, n = 1000.0, 40
        truth = {}
        for k in range(n + 10):
            if k == n:  # continuous mode off: the last ten messages give nothing
                assert call_service(rclpy_node, cli, SetBool.Request(data=False), idempotent=True).success
            p = kin.home_position + np.array([1e-3 * k, 0.0, 0.0])
            rot = tt_to_matrix(0.0, 0.0, 0.0).reshape(3, 3)
            msg = GroundTruth(valid=True)
            stamp = t0 + 0.01 * k
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), round((stamp - int(stamp)) * 1e9)
            msg.platform_pose.position.x, msg.platform_pose.position.y, msg.platform_pose.position.z = map(float, p)
            msg.platform_pose.orientation.w = 1.0
            msg.base_joints = [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])) for a in kin.geometry.base_joints]
            msg.platform_joints = [Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))
                                   for v in p + kin.geometry.platform_joints @ rot.T]
            truth[round(stamp + 0.25, 3)] = p
            pub.publish(msg)
            end = time.monotonic() + 0.01
            while time.monotonic() < end:
                rclpy.spin_once(rclpy_node, timeout_sec=0.002)
        _spin_until(rclpy_node, lambda: False, 1.0)
        cont = [m for m in got if m.source == "continuous"]
        stamps = sorted({round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 3) for m in cont})
        assert 18 <= len(stamps) <= 21, stamps  # 50 of the 100 Hz, for the 40 messages while on
        assert all(s in truth for s in stamps) and np.allclose(np.diff(stamps), 0.02, atol=1e-6), stamps
        assert stamps[-1] < t0 + 0.01 * n + 0.25  # nothing after it was turned off
        assert all(sum(1 for m in cont if abs(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - s) < 1e-4) == 3
                   for s in stamps)  # the three reflectors of the 6-DoF target in every sample
        assert all(m.valid and not m.registered and m.name in names for m in cont)
        # the samples follow the platform: 2 mm between successive samples of one reflector, in the tracker
        # frame (rigid: distances are kept), within the tracker's noise (a few hundredths of a mm)
        first = sorted((m for m in cont if m.name == names[0]), key=lambda m: m.header.stamp.nanosec
                       + m.header.stamp.sec * 1_000_000_000)
        pts = np.array([[m.point_tracker.x, m.point_tracker.y, m.point_tracker.z] for m in first])
        moved = np.linalg.norm(pts[-1] - pts[0])
        assert abs(moved - 2e-3 * (len(pts) - 1)) < 0.2e-3, (moved, len(pts))
        assert len(DEFAULT_LAYOUT.reflectors) == 3
    finally:
        rclpy_node.destroy_subscription(sub)
        rclpy_node.destroy_publisher(pub)
        assert proc.stop() == 0, proc.log()


def test_an_import_waits_for_a_slow_subscriber_as_long_as_it_makes_progress(tmp_path: Path, rclpy_node: Any
                                                                           ) -> None:
    """Issue 25 §5: a reliable subscriber that keeps every sample (KEEP_ALL) and sleeps 1 ms per message
    takes about 8 s for 4000 points, far more than import_ack_timeout (1 s here), and carries a backlog from
    block to block: the import waits as long as the subscriber keeps up import_min_rate (200 points/s)
    since the start and finishes, reporting as many sent as acknowledged, and the subscriber has them all."""
    import threading

    import rclpy
    from hexapod_interfaces.msg import TrackerMeasurement
    from hexapod_interfaces.srv import ImportPoints
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from hexapod_ros.nodes.common import service_qos

    n_rows = 4000
    f = tmp_path / "slow.csv"
    f.write_text("# units: mm\n" + "".join(f"p{k:06d} {k * 1e-3:.3f} 1 2\n" for k in range(n_rows)))
    proc = _ingester(tmp_path, "slow", "source:=file", "import_ack_timeout:=1.0", "import_block:=1000",
                     "import_min_rate:=200.0")
    node = rclpy.create_node(f"slow_import_client_{time.monotonic_ns()}")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    sub_node = rclpy.create_node(f"slow_import_counter_{time.monotonic_ns()}")
    got = [0]
    stop = threading.Event()

    def drain(handle: Any) -> None:
        while not stop.is_set():
            with handle:
                taken = handle.take_message(TrackerMeasurement, True)
            if taken is None:
                time.sleep(0.0005)
            else:
                got[0] += 1
                time.sleep(0.001)  # a slow subscriber: 1 ms per message

    try:
        sub = sub_node.create_subscription(TrackerMeasurement, "/tracker/measurements", lambda _d: None,
                                           QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                                                      reliability=ReliabilityPolicy.RELIABLE), raw=True)
        drainer = threading.Thread(target=drain, args=(sub.handle,), daemon=True)
        drainer.start()
        imp = node.create_client(ImportPoints, "/tracker/import_file", qos_profile=service_qos())
        assert imp.wait_for_service(timeout_sec=20.0)
        end = time.monotonic() + 10
        while node.count_publishers("/tracker/measurements") == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.05)
        t0 = time.monotonic()
        fut = imp.call_async(ImportPoints.Request(path=str(f)))
        ex.spin_until_future_complete(fut, timeout_sec=240.0)
        took = time.monotonic() - t0
        resp = fut.result()
        assert resp is not None
        assert resp.success and resp.imported == resp.sent == n_rows, resp.message
        assert wait_for(lambda: got[0] >= n_rows, 60.0), got[0]
        assert got[0] == n_rows
        print(f"slow subscriber: {n_rows} points in {took:.1f} s (import_ack_timeout 1 s, 1000-point blocks)")
    finally:
        stop.set()
        node.destroy_node()
        sub_node.destroy_node()
        assert proc.stop() == 0, proc.log()

"""tracker_ingester's measurement on request from real-tracker sources, over DDS: T2SA (against the emulator's
server with a fake instrument whose points are known), the two-way stream (the emulator's adapter) and the
operator (the prompt, an imported export, paste, skip, again, abort, the timeout). Every fault ends as a clear
answer, what arrived is published, and the node keeps serving."""

from __future__ import annotations

import json
import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import VENV_BIN, NodeProcess, call_service, wait_for
from hexapod_ros.core.metrology.targets import DEFAULT_LAYOUT
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.tracker.emulator import FaultPlan, StreamAdapter, T2saServer

pytestmark = pytest.mark.node

#: the tracker's station in the base frame, and the true points of the fake instrument (tracker frame)
STATION = Rigid(tt_to_matrix(2.0, 0.1, -0.3).reshape(3, 3), np.array([3.0, -1.5, 1.2]))
BASE = {f"nest_{k + 1}": DEFAULT_LAYOUT.nests[k] for k in range(3)} | {
    "leg_1_ball": np.array([0.9, 0.2, 0.3]), "platform_reflector_1": np.array([0.55, 0.0, 1.23]),
    "platform_reflector_2": np.array([-0.27, 0.47, 1.23])}
TRUE_T = {n: STATION.apply_inverse(p[None])[0] for n, p in BASE.items()}


def _instrument(name: str) -> Any:
    return TRUE_T.get(name)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ingester(tmp: Path, name: str, *params: str) -> NodeProcess:
    argv = [str(VENV_BIN / "tracker_ingester"), "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return NodeProcess(argv, tmp / f"{name}.log")


def _clients(node: Any) -> tuple[Any, Any, Any, Any]:
    from hexapod_interfaces.srv import ImportPoints, Measure, OperatorAction, RegisterStation

    from hexapod_ros.nodes.common import service_qos

    q = service_qos()
    return (node.create_client(Measure, "/tracker/measure", qos_profile=q),
            node.create_client(RegisterStation, "/tracker/register_station", qos_profile=q),
            node.create_client(ImportPoints, "/tracker/import_file", qos_profile=q),
            node.create_client(OperatorAction, "/tracker/operator_action", qos_profile=q))


def _measure(node: Any, cli: Any, names: list[str], repeats: int = 1, timeout: float = 0.0, step: str = "s") -> Any:
    from hexapod_interfaces.srv import Measure

    return call_service(node, cli, Measure.Request(names=names, repeats=repeats, timeout=timeout, step=step),
                        timeout=(timeout or 60.0) + 15.0, idempotent=False)


@pytest.fixture()
def published(rclpy_node: Any) -> Iterator[list[Any]]:
    from hexapod_interfaces.msg import TrackerMeasurement

    got: list[Any] = []
    sub = rclpy_node.create_subscription(TrackerMeasurement, "/tracker/measurements", got.append, 1000)
    yield got
    rclpy_node.destroy_subscription(sub)


def _spin(node: Any, seconds: float) -> None:
    import rclpy

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)


def test_t2sa_registers_measures_and_ends_every_fault_with_a_clear_answer(tmp_path: Path, rclpy_node: Any,
                                                                          published: list[Any]) -> None:
    faults = FaultPlan()
    srv = T2saServer(_instrument, faults, 0, log=lambda s: None).start()
    proc = _ingester(tmp_path, "t2sa", "source:=t2sa", f"t2sa_address:=127.0.0.1:{srv.port}", "t2sa_read_timeout:=1.0",
                     "t2sa_retries:=2")
    try:
        mcli, rcli, _icli, _ocli = _clients(rclpy_node)
        r = call_service(rclpy_node, rcli, __import__("hexapod_interfaces.srv", fromlist=["RegisterStation"])
                         .RegisterStation.Request(), timeout=30.0, idempotent=False)
        assert r.success, r.message
        assert max(r.residuals) < 1e-6  # an exact instrument: 0.1 um of the reply's text, no more
        p = np.array([r.station_pose.position.x, r.station_pose.position.y, r.station_pose.position.z])
        assert np.allclose(p, STATION.translation, atol=1e-6)
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "platform_reflector_1"], repeats=3)
        assert m.success and all(x.valid and x.registered and x.source == "t2sa" for x in m.measurements)
        got = np.array([[x.point_base.x, x.point_base.y, x.point_base.z] for x in m.measurements])
        assert np.allclose(got, [BASE["leg_1_ball"], BASE["platform_reflector_1"]], atol=1e-6)
        assert m.elapsed > 0
        # ERR-305 three times: two retries, then the target fails; the other one measured
        faults.count, faults.ranges = 0, [("beam-lost", 1, 3)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "platform_reflector_1"])
        a, b = m.measurements
        assert m.success and not a.valid and "ERR-305" in a.message and "2 retries" in a.message and b.valid
        # ERR-338 and ERR-306 name the target
        faults.count, faults.ranges, faults.targets = 0, [], {"leg_1_ball": "not-ready", "platform_reflector_1": "unknown"}
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "platform_reflector_1", "nest_2"])
        assert "ERR-338" in m.measurements[0].message and "leg_1_ball" in m.measurements[0].message
        assert "ERR-306" in m.measurements[1].message and m.measurements[2].valid
        # no reply, then garbage: those targets fail, the link recovers for the next
        faults.count, faults.targets, faults.ranges = 0, {}, [("silent", 1, 1), ("garbage", 2, 2)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "platform_reflector_1", "nest_2"])
        assert "no reply" in m.measurements[0].message and "garbage" in m.measurements[1].message
        assert m.measurements[2].valid
        # the connection dropped once in a step: reconnected, measured; twice: the request fails naming the step
        faults.count, faults.ranges = 0, [("drop", 1, 1)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball"], step="base_joints")
        assert m.success and m.measurements[0].valid
        faults.count, faults.ranges = 0, [("drop", 1, 1)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "nest_1"], step="base_joints")
        assert not m.success and "second time in step 'base_joints'" in m.message
        assert [x.valid for x in m.measurements] == [False, False]
        faults.count, faults.ranges = 0, []
        m = _measure(rclpy_node, mcli, ["nest_1"], step="platform_joints")  # the node goes on serving
        assert m.success and m.measurements[0].valid
        _spin(rclpy_node, 1.0)
        # everything answered was published too: the bag holds the failed targets with their reasons
        assert any(not x.valid and "ERR-338" in x.message for x in published)
        assert sum(1 for x in published if x.valid and x.name == "leg_1_ball") == 2  # the clean one, the re-connected one
    finally:
        srv.close()
        assert proc.stop() == 0, proc.log()


def test_the_stream_adapter_answers_requests_and_a_drop_is_ridden_once(tmp_path: Path, rclpy_node: Any) -> None:
    port = _free_port()
    proc = _ingester(tmp_path, "stream", "source:=stream", f"stream_port:={port}", "measure_timeout:=10.0",
                     "adapter_reconnect_timeout:=5.0")
    faults = FaultPlan()
    adapter = None
    try:
        mcli, _rcli, _icli, _ocli = _clients(rclpy_node)
        m = _measure(rclpy_node, mcli, ["leg_1_ball"])
        assert not m.success and "no tracker adapter is connected" in m.message
        adapter = StreamAdapter(_instrument, faults, ("127.0.0.1", port), log=lambda s: None).start()
        assert adapter.connected.wait(10.0)
        assert wait_for(lambda: "adapter 'hexapod tracker-emulator' connected" in proc.log(), 10.0)
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "nest_3"], repeats=2)
        assert m.success and [x.valid for x in m.measurements] == [True, True] and m.measurements[0].source == "stream"
        assert np.allclose([m.measurements[1].point_tracker.x, m.measurements[1].point_tracker.y],
                           TRUE_T["nest_3"][:2], atol=1e-6)
        faults.count, faults.ranges = 0, [("beam-lost", 1, 1), ("garbage", 2, 2)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "nest_1", "nest_2"])
        assert "adapter: beam lost" in m.measurements[0].message
        assert "bad record" in m.measurements[1].message and m.measurements[2].valid
        faults.count, faults.ranges = 0, [("drop", 2, 2)]
        m = _measure(rclpy_node, mcli, ["leg_1_ball", "nest_1", "nest_2"], step="actuators")
        assert m.success and all(x.valid for x in m.measurements), m.message  # asked again once reconnected
        faults.count, faults.ranges = 0, [("drop", 1, 1)]
        m = _measure(rclpy_node, mcli, ["nest_1"], step="actuators")
        assert not m.success and "second time in step 'actuators'" in m.message
        faults.count, faults.ranges = 0, [("silent", 1, 1)]
        t0 = time.monotonic()
        m = _measure(rclpy_node, mcli, ["nest_1", "nest_2"], timeout=2.0, step="x")
        assert not m.success and "timed out" in m.message and "nest_1" in m.message
        assert 2.0 <= time.monotonic() - t0 < 8.0 and m.measurements[1].valid and not m.measurements[0].valid
    finally:
        if adapter is not None:
            adapter.close()
        assert proc.stop() == 0, proc.log()


def test_the_operator_is_prompted_and_answers_by_import_paste_skip_again_and_abort(tmp_path: Path, rclpy_node: Any,
                                                                                   published: list[Any]) -> None:
    import rclpy
    from geometry_msgs.msg import Point
    from hexapod_interfaces.srv import ImportPoints, Measure, OperatorAction
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    proc = _ingester(tmp_path, "op", "source:=operator")
    prompts: list[dict[str, Any]] = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = rclpy_node.create_subscription(String, "/tracker/operator_prompt", lambda m: prompts.append(json.loads(m.data)),
                                         qos)
    try:
        mcli, _rcli, icli, ocli = _clients(rclpy_node)
        assert mcli.wait_for_service(timeout_sec=20.0)
        names = ["leg_1_ball", "platform_reflector_1", "platform_reflector_2"]
        expected = [Point(x=float(BASE[n][0]), y=float(BASE[n][1]), z=float(BASE[n][2])) for n in names]
        t0 = time.monotonic()
        fut = mcli.call_async(Measure.Request(names=names, repeats=1, step="accuracy_check", index=2, total=8,
                                              label="v2", expected=expected, timeout=60.0))

        def prompt_with(pred: Any) -> dict[str, Any]:
            end = time.monotonic() + 15.0
            while time.monotonic() < end:
                rclpy.spin_once(rclpy_node, timeout_sec=0.05)
                if prompts and pred(prompts[-1]):
                    return prompts[-1]
            raise AssertionError(f"no such prompt; last {prompts[-1] if prompts else None}")

        p = prompt_with(lambda q: q.get("active") and q["step"] == "accuracy_check")
        assert (p["index"], p["total"], p["label"]) == (2, 8, "v2") and [t["name"] for t in p["targets"]] == names
        assert np.allclose(p["targets"][0]["expected_base_mm"], BASE["leg_1_ball"] * 1e3, atol=0.05)
        # the operator's export: SA's format, one of the targets and a point of no request
        export = tmp_path / "export.txt"
        q = TRUE_T["leg_1_ball"] * 1e3
        export.write_text(f"// SA export\nA HEXAPOD leg_1_ball {q[0]:.4f} {q[1]:.4f} {q[2]:.4f} 0.01\n"
                          "A HEXAPOD spare_point 1 2 3\n")
        r = call_service(rclpy_node, icli, ImportPoints.Request(path=str(export)), timeout=20.0, idempotent=False)
        assert r.success and "1 answered the operator's request" in r.message, r.message
        p = prompt_with(lambda q: q.get("active") and q["targets"][0]["status"] == "measured")
        # measure platform_reflector_1 by paste, then again (the operator saw a wrong value), then skip the other
        q = TRUE_T["platform_reflector_1"] * 1e3

        def action(a: str, target: str = "", text: str = "") -> Any:
            return call_service(rclpy_node, ocli, OperatorAction.Request(action=a, target=target, text=text),
                                timeout=20.0, idempotent=False)

        assert action("paste", text="A HEXAPOD platform_reflector_1 1 2 3\n").success
        assert action("again", "platform_reflector_1").success
        assert action("paste", text=f"platform_reflector_1, {q[0]}, {q[1]}, {q[2]}\n").success
        assert not action("skip", "nest_9").success  # not in the request: refused, naming it
        assert action("skip", "platform_reflector_2").success
        rclpy.spin_until_future_complete(rclpy_node, fut, timeout_sec=20.0)
        m = fut.result()
        assert m.success, m.message
        a, b, c = m.measurements
        assert a.valid and b.valid and not c.valid and c.message.startswith("skipped")
        assert np.allclose([a.point_tracker.x, a.point_tracker.y, a.point_tracker.z], TRUE_T["leg_1_ball"], atol=1e-6)
        assert np.allclose(np.reshape(a.covariance_tracker, (3, 3)), np.eye(3) * 1e-10, atol=1e-16)  # the file's 0.01 mm
        assert np.allclose(b.point_tracker.x, TRUE_T["platform_reflector_1"][0], atol=1e-6)  # the second paste
        assert 0 < m.elapsed <= time.monotonic() - t0 + 0.5
        prompt_with(lambda q: not q.get("active"))
        # abort: the request as a whole fails, saying so
        fut = mcli.call_async(Measure.Request(names=["nest_1"], timeout=60.0))
        prompt_with(lambda q: q.get("active") and q["targets"][0]["name"] == "nest_1")
        assert action("abort").success
        rclpy.spin_until_future_complete(rclpy_node, fut, timeout_sec=20.0)
        assert not fut.result().success and "aborted by the operator" in fut.result().message
        # an operator who never answers: the request's timeout, what was measured kept and published
        fut = mcli.call_async(Measure.Request(names=["nest_1", "nest_2"], timeout=3.0))
        prompt_with(lambda q: q.get("active") and q["targets"][0]["name"] == "nest_1")
        n1 = TRUE_T["nest_1"] * 1e3
        assert action("paste", text=f"nest_1 {n1[0]} {n1[1]} {n1[2]}\n").success
        rclpy.spin_until_future_complete(rclpy_node, fut, timeout_sec=20.0)
        m = fut.result()
        assert not m.success and "timed out after 3 s" in m.message and "nest_2" in m.message
        assert m.measurements[0].valid and not m.measurements[1].valid
        _spin(rclpy_node, 1.0)
        assert any(x.name == "nest_1" and x.valid and x.source == "operator" for x in published)
        assert any(x.name == "spare_point" and x.source == "file" for x in published)  # not asked: published as is
        assert not action("skip", "nest_1").success  # nothing waiting: refused
    finally:
        rclpy_node.destroy_subscription(sub)
        assert proc.stop() == 0, proc.log()


def test_a_campaign_with_the_operator_prompts_in_the_terminal_and_takes_tracker_import(tmp_path: Path) -> None:
    """`hexapod campaign --tracker operator` prints what to measure; `hexapod tracker-import FILE` answers it."""
    import subprocess

    from hexapod_ros.core.metrology.request import MeasurementRequest
    from hexapod_ros.tracker.t2sa_client import T2saClient

    emu = NodeProcess([str(VENV_BIN / "hexapod"), "tracker-emulator", "--protocol", "t2sa", "--port", "0"],
                      tmp_path / "emulator.log")
    camp = NodeProcess([str(VENV_BIN / "hexapod"), "campaign", "--tracker", "operator", "--steps", "register_station",
                        "--bag-dir", str(tmp_path), "--run-id", "op", "--json"], tmp_path / "campaign.log")
    try:
        assert wait_for(lambda: re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()) is not None, 20.0), emu.log()
        port = re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()).group(1)  # type: ignore[union-attr]
        assert wait_for(lambda: "operator: register_station" in camp.log(), 90.0), camp.log()[-3000:]
        log = camp.log()
        for k in (1, 2, 3):  # each nest with where to find it (the base frame: the station is not registered yet)
            assert re.search(rf"\[ \] nest_{k} +-?\d+\.\d", log), log[-2000:]
        req = MeasurementRequest(0, ["nest_1", "nest_2", "nest_3"], 3, 30.0)
        T2saClient(f"127.0.0.1:{port}", log=lambda s: None).measure(req, "operator")
        export = tmp_path / "nests.txt"
        export.write_text("".join(f"A HEXAPOD {o.name} " + " ".join(f"{v * 1e3:.4f}" for v in o.point) + "\n"
                                  for o in req.outcomes()))
        out = subprocess.run([str(VENV_BIN / "hexapod"), "tracker-import", str(export), "--json"], capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert "3 answered the operator's request" in json.loads(out.stdout)["message"]
        assert camp.proc.wait(120) == 0, camp.log()[-3000:]
        res = json.loads(camp.log().strip().splitlines()[-1])
        assert res["ok"] and res["steps"][0]["measure_time_s"] > 0
    finally:
        camp.stop()
        emu.stop()


def test_hostile_requests_are_refused_naming_the_field_and_the_node_keeps_serving(tmp_path: Path,
                                                                                  rclpy_node: Any) -> None:
    from hexapod_interfaces.srv import Measure, OperatorAction

    srv = T2saServer(_instrument, FaultPlan(), 0, log=lambda s: None).start()
    proc = _ingester(tmp_path, "hostile", "source:=t2sa", f"t2sa_address:=127.0.0.1:{srv.port}")
    try:
        mcli, _rcli, _icli, ocli = _clients(rclpy_node)
        for req, what in ((Measure.Request(names=[]), "names must be"),
                          (Measure.Request(names=["a", "a"]), "distinct"),
                          (Measure.Request(names=["nest_1"], repeats=2**31), "repeats must be at most"),
                          (Measure.Request(names=["nest_1"], timeout=float("nan")), "timeout must be"),
                          (Measure.Request(names=["nest_1"], timeout=-1.0), "timeout must be"),
                          (Measure.Request(names=["nest_1", "nest_2"], expected=[__import__("geometry_msgs.msg", fromlist=[
                              "Point"]).Point()]), "expected has 1 points for 2 names")):
            r = call_service(rclpy_node, mcli, req, timeout=20.0, idempotent=False)
            assert not r.success and what in r.message, (what, r.message)
        r = _measure(rclpy_node, mcli, ["nest_1", "a;b:c\r\n!LST:0"])  # an SA path injection: that target refused
        assert r.success and r.measurements[0].valid and not r.measurements[1].valid
        assert "holds ';', ':' or a line break" in r.measurements[1].message
        r = call_service(rclpy_node, ocli, OperatorAction.Request(action="rm -rf"), timeout=20.0, idempotent=False)
        assert not r.success and ("unknown" in r.message or "no operator request" in r.message)
        r = call_service(rclpy_node, ocli, OperatorAction.Request(action="paste", text="\x00\x01garbage"), timeout=20.0,
                         idempotent=False)
        assert not r.success
        assert _measure(rclpy_node, mcli, ["nest_2"]).success  # still serving
    finally:
        srv.close()
        assert proc.stop() == 0, proc.log()

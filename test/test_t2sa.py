"""SpatialAnalyzer's T2SA interface: the protocol text, the client's handling of every fault, against the emulator's
server (a plain socket server written from the protocol facts, with a fake instrument)."""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hexapod_ros.core.errors import ConfigurationError, MetrologyError, RequestError
from hexapod_ros.core.metrology import t2sa
from hexapod_ros.core.metrology.request import MeasurementRequest
from hexapod_ros.core.metrology.target_map import TargetMap, parse_target_map
from hexapod_ros.tracker.emulator import FaultPlan, T2saServer
from hexapod_ros.tracker.t2sa_client import LinkLost, T2saClient

POINTS = {"leg_1_ball": np.array([1.0123, 0.127, 0.3105]), "nest_1": np.array([-2.5, 1.25, -0.75])}


class CountingInstrument:
    """The fake instrument behind the server: the true points, and every target it was asked for."""

    def __init__(self) -> None:
        self.asked: list[str] = []

    def __call__(self, name: str) -> Any:
        self.asked.append(name)
        return POINTS.get(name)


def _server(*faults: str) -> tuple[T2saServer, CountingInstrument]:
    inst = CountingInstrument()
    return T2saServer(inst, FaultPlan.parse(list(faults)), 0, log=lambda s: None).start(), inst


def _client(srv: T2saServer, **kw: Any) -> T2saClient:
    kw.setdefault("read_timeout", 0.5)
    kw.setdefault("busy_wait", 0.05)
    return T2saClient(f"127.0.0.1:{srv.port}", log=lambda s: None, **kw)


def test_a_reply_is_parsed_as_the_public_client_does_and_garbage_is_refused() -> None:
    r = t2sa.parse_reply("ACK-300 Single Point Measurement leg_1_ball result 1012.3,127.0,-310.55 12/25/2026 10:01:02 True\r\n")
    assert r.ok and r.code == 300
    p = t2sa.parse_point(r)
    assert p.target == "leg_1_ball" and np.allclose(p.position, [1.0123, 0.127, -0.31055]) and p.flag is True
    assert p.stamp == "12/25/2026 10:01:02"
    e = t2sa.parse_reply("ERR-305 Measurement of point failed")
    assert not e.ok and e.code == 305 and e.meaning == "measurement of point failed"
    for bad in ("", "ACK300 x", "ack-300 x", "ERR-30 x", "\x15%%$ 12,,OK?", "ACK-300"):
        with pytest.raises(t2sa.T2saProtocolError):
            t2sa.parse_reply(bad)
    with pytest.raises(t2sa.T2saProtocolError):  # an ACK that is no point
        t2sa.parse_point(t2sa.parse_reply("ACK-300 Instrument is connected"))
    with pytest.raises(t2sa.T2saProtocolError):
        t2sa.parse_point(t2sa.parse_reply("ACK-300 Single Point Measurement a result 1,nan,3"))


@given(st.lists(st.floats(-30.0, 30.0, allow_nan=False), min_size=3, max_size=3))
def test_a_point_survives_the_reply_text_to_a_tenth_of_a_micrometre(xyz: list[float]) -> None:
    text = t2sa.point_reply_text("p", np.array(xyz), "12/25/2026", "10:00:00.000")
    back = t2sa.parse_point(t2sa.parse_reply(text)).position
    assert np.all(np.abs(back - np.array(xyz)) <= 0.5e-7 + 1e-12)


def test_the_point_path_and_the_target_map() -> None:
    assert t2sa.measure_command(TargetMap().sa_point("leg_1_ball")) == "!MEAS_SINGLE_POINT:A;HEXAPOD;leg_1_ball"
    m = parse_target_map("# cell  SA\nnest_1  A;NESTS;N1\nleg_1_ball, LEG1\nrod_2_ball = G2;R2\n", collection="C",
                         group="G")
    assert m.sa_point("nest_1").text() == "A;NESTS;N1" and m.sa_point("leg_1_ball").text() == "C;G;LEG1"
    assert m.sa_point("rod_2_ball").text() == "C;G2;R2" and m.sa_point("nest_2").text() == "C;G;nest_2"
    assert m.cell_name("A", "NESTS", "N1") == "nest_1" and m.cell_name(None, None, "LEG1") == "leg_1_ball"
    assert m.cell_name("A", "OTHER", "N1") == "N1"  # another group's N1 is not the nest
    for bad, what in (("nest_1\n", "line 1"), ("a x\na y\n", "mapped twice"), ("a x\nb x\n", "already mapped"),
                      ("a ;;\n", "line 1")):
        with pytest.raises(ConfigurationError, match=what):
            parse_target_map(bad)
    with pytest.raises(MetrologyError, match="holds"):
        t2sa.measure_command(t2sa.PointPath("A", "B", "x\r\n!LST:0"))


def test_a_clean_measurement_averages_its_shots_and_names_what_it_measured() -> None:
    srv, inst = _server()
    try:
        cl = _client(srv)
        req = MeasurementRequest(1, ["leg_1_ball", "nest_1"], 4, 10.0)
        cl.measure(req, "s")
        out = req.outcomes()
        assert [o.ok for o in out] == [True, True] and [o.shots for o in out] == [4, 4]
        assert np.allclose(out[0].point, POINTS["leg_1_ball"], atol=1e-7)
        assert inst.asked == ["leg_1_ball"] * 4 + ["nest_1"] * 4  # exactly the shots asked, no more
        assert srv.laser_on  # the session switched the laser on first
    finally:
        srv.close()


@pytest.mark.parametrize("lost, ok", [(2, True), (3, False)])
def test_a_lost_beam_is_retried_up_to_retries_then_the_target_fails(lost: int, ok: bool) -> None:
    srv, _inst = _server(f"beam-lost:1-{lost}")
    try:
        cl = _client(srv, retries=2)
        req = MeasurementRequest(1, ["leg_1_ball", "nest_1"], 1, 10.0)
        cl.measure(req, "s")
        a, b = req.outcomes()
        assert a.ok is ok and b.ok  # the next target goes on either way
        if ok:
            assert "2 beam lost (ERR-305) retried" in a.note
        else:
            assert "ERR-305" in a.error and "after 2 retries" in a.error
        # !LST:1; the first target's tries (each lost one, then the good one; at most 1 + retries); the second's
        assert cl.commands == 1 + (lost + 1 if ok else 3) + 1
    finally:
        srv.close()


def test_busy_is_waited_out_and_a_busy_that_lasts_fails_the_target() -> None:
    srv, _inst = _server("busy:1-3")
    try:
        req = MeasurementRequest(1, ["leg_1_ball"], 1, 10.0)
        _client(srv).measure(req, "s")
        assert req.outcomes()[0].ok and "3 busy (ERR-201) waited" in req.outcomes()[0].note
    finally:
        srv.close()
    srv, _inst = _server("busy:1-1000")
    try:
        req = MeasurementRequest(1, ["leg_1_ball"], 1, 10.0)
        t0 = time.monotonic()
        _client(srv, busy_timeout=0.3).measure(req, "s")
        o = req.outcomes()[0]
        assert not o.ok and "busy (ERR-201)" in o.error and 0.3 <= time.monotonic() - t0 < 2.0
    finally:
        srv.close()


@pytest.mark.parametrize("fault, code", [("not-ready", "ERR-338"), ("unknown", "ERR-306")])
def test_not_ready_and_unknown_target_fail_at_once_naming_the_target(fault: str, code: str) -> None:
    srv, _inst = _server(f"{fault}:leg_1_ball")
    try:
        req = MeasurementRequest(1, ["leg_1_ball", "nest_1"], 3, 10.0)
        cl = _client(srv)
        cl.measure(req, "s")
        a, b = req.outcomes()
        assert not a.ok and code in a.error and "leg_1_ball" in a.error and b.ok
        assert cl.commands == 1 + 1 + 3  # no retry of a refusal
    finally:
        srv.close()
    srv, _ = _server()
    try:  # a target SA does not hold: the server's own 306
        req = MeasurementRequest(1, ["rod_9_ball"], 1, 10.0)
        _client(srv).measure(req, "s")
        assert "ERR-306" in req.outcomes()[0].error
    finally:
        srv.close()


@pytest.mark.parametrize("fault, text", [("silent", "no reply"), ("garbage", "garbage reply")])
def test_a_reply_that_never_comes_or_is_garbage_fails_the_target_and_the_link_recovers(fault: str, text: str) -> None:
    srv, _inst = _server(f"{fault}:1")
    try:
        req = MeasurementRequest(1, ["leg_1_ball", "nest_1"], 1, 10.0)
        t0 = time.monotonic()
        cl = _client(srv, read_timeout=0.4)
        cl.measure(req, "s")
        a, b = req.outcomes()
        assert not a.ok and text in a.error and b.ok  # the link was reopened for the next target
        assert time.monotonic() - t0 < 0.4 + 2.0
    finally:
        srv.close()


def test_a_dropped_connection_reconnects_once_per_step_and_a_second_drop_fails_naming_the_step() -> None:
    srv, _inst = _server("drop:2", "drop:6")
    try:
        cl = _client(srv)
        req = MeasurementRequest(1, ["leg_1_ball"], 3, 10.0)
        cl.measure(req, "base_joints")  # command 2 dropped: reconnected, shot again (3, 4); 6 is the next request's
        with pytest.raises(LinkLost, match="second time in step 'base_joints'"):
            cl.measure(MeasurementRequest(2, ["nest_1"], 3, 10.0), "base_joints")
        assert req.outcomes()[0].ok
    finally:
        srv.close()
    srv, _inst = _server("drop:1", "drop:4")
    try:  # one drop in each of two steps: both go on
        cl = _client(srv)
        for k, step in enumerate(("a", "b")):
            req = MeasurementRequest(k, ["nest_1"], 2, 10.0)
            cl.measure(req, step)
            assert req.outcomes()[0].ok
    finally:
        srv.close()


def test_no_server_fails_the_request_at_once() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    cl = T2saClient(f"127.0.0.1:{port}", log=lambda m: None)
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="cannot connect"):
        cl.measure(MeasurementRequest(1, ["nest_1"], 1, 10.0), "s")
    assert time.monotonic() - t0 < 2.0


def test_the_request_deadline_ends_a_slow_measurement() -> None:
    srv, _inst = _server("silent:1-100")
    try:
        req = MeasurementRequest(1, ["leg_1_ball", "nest_1", "rod_1_ball"], 1, 1.0)
        t0 = time.monotonic()
        _client(srv, read_timeout=0.6).measure(req, "s")
        assert time.monotonic() - t0 < 1.0 + 0.6 + 0.5
        assert all(not o.ok for o in req.outcomes())
    finally:
        srv.close()


def test_a_request_is_answered_target_by_target_from_other_threads() -> None:
    req = MeasurementRequest(1, ["a", "b", "c"], 1, 5.0)
    threading.Timer(0.1, lambda: req.offer("a", np.zeros(3))).start()
    threading.Timer(0.2, lambda: req.fail("b", "beam lost")).start()
    assert not req.wait(0.5)  # c never comes within 0.5 s
    assert req.pending() == ["c"] and not req.offer("b", np.ones(3))  # b was answered: it stays failed
    assert req.again("a") and req.pending() == ["a", "c"]  # measure a again
    assert req.offer("a", np.ones(3)) and not req.offer("zz", np.ones(3))
    assert not req.offer("c", np.array([np.nan, 0, 0])) and "non-finite" in req.outcomes()[2].error
    assert req.done() and req.wait(0.1)
    r2 = MeasurementRequest(2, ["a", "b"], 1, 0.2)
    r2.offer("a", np.zeros(3))
    assert not r2.wait() and "timed out" in r2.outcomes()[1].error and r2.outcomes()[0].ok
    r3 = MeasurementRequest(3, ["a", "b"], 1, 5.0)
    r3.offer("a", np.zeros(3))
    assert r3.abort("aborted by the operator") == ["b"] and r3.outcomes()[0].ok and not r3.offer("b", np.zeros(3))
    with pytest.raises(RequestError, match="named twice"):
        MeasurementRequest(4, ["a", "a"], 1, 1.0)


def test_the_emulators_status_says_not_ready_until_it_can_measure() -> None:
    """?STAT, as SA answers it: ERR-338 while the instrument cannot measure (the emulator before the cell's first
    ground truth), ACK-300 once it can; the reply parses as the public client parses it."""
    ready = [False]
    srv = T2saServer(lambda name: np.zeros(3), FaultPlan(), 0, log=lambda s: None, ready=lambda: ready[0]).start()
    try:
        with socket.create_connection(("127.0.0.1", srv.port), timeout=5.0) as conn:
            stream = conn.makefile("rwb")

            def ask(cmd: str) -> str:
                stream.write((cmd + "\r\n").encode())
                stream.flush()
                return stream.readline().decode().rstrip("\r\n")

            assert ask("?STAT").startswith("ERR-338")
            ready[0] = True
            assert ask("?STAT") == "ACK-300 Instrument is connected"
    finally:
        srv.close()

"""The operator console in a real browser (Debian's headless Chromium driven by Playwright) on the live cell.

The cell's four nodes and operator_console run as processes on this session's domain; a plain rclpy
client moves the platform and checks every motion on /hexapod/joint_states through its own forward
kinematics, never on the page's numbers. Tests run in file order (module-scoped cell and page).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_node_cell import BASE, Client, _current_pose, _ready

from conftest import CONFIG, ROOT, VENV_BIN, node_env, wait_for
from hexapod_ros.cli.cell import CELL_NODES, Cell
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_quaternion, rotation_angle_between

pytestmark = pytest.mark.node  # starts nodes as processes, talks DDS (conftest checks every such test is marked)

# the README's screenshots: `HEXAPOD_SCREENSHOTS=docs pytest test/test_node_console.py` writes them into
# docs/; otherwise into the session's temporary directory (a test run leaves the tree as it was)
SCREENSHOTS_FOR_DOCS = os.environ.get("HEXAPOD_SCREENSHOTS") == "docs"
DOCS = ROOT / "docs" if SCREENSHOTS_FOR_DOCS else Path(tempfile.mkdtemp(prefix="hexapod_console_shots_"))


# below the driver's 20 Hz state rate while moving, so that the page's rate cap binds; the driver says
# its state at 2 Hz at rest here, below the page's floor of 4 Hz, so that the console's own refresh
# has to keep it (test_the_page_updates_with_the_driver_at_most_update_rate_and_at_least_4_hz)
UPDATE_RATE = 8.0
IDLE_STATE_RATE = 2.0


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.fail("no chromium on PATH: `make setup` installs Debian's chromium (apt-get install chromium)")
    return exe


@pytest.fixture(scope="module")
def console_cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Cell, str, Path]]:
    port = _free_port()
    # for the docs' screenshots the page shows the project's bag directory, not a test's temporary one
    bags = ROOT / "bags" if SCREENSHOTS_FOR_DOCS else tmp_path_factory.mktemp("console_bags")
    c = Cell(CONFIG / "cell.yaml", log_dir=tmp_path_factory.mktemp("console_cell"),
             nodes=(*CELL_NODES, "tracker_ingester", "calibration", "operator_console"),
             extra_args={"operator_console": ["-p", f"port:={port}", "-p", f"bag_dir:={bags}",
                                              "-p", "jog_linear_speed:=0.02",
                                              "-p", f"update_rate:={UPDATE_RATE}"],
                         "joint_driver_sim": ["-p", f"idle_state_rate:={IDLE_STATE_RATE}"]})
    c.start()
    url = f"http://127.0.0.1:{port}/"
    console = next(p for p in c.procs if p.name == "operator_console")
    assert wait_for(lambda: "serving on" in console.tail(50) or console.proc.poll() is not None, 30.0), console.tail()
    assert console.proc.poll() is None, console.tail()
    yield c, url, bags
    codes = c.stop()
    logs = "\n".join(f"--- {p.name}\n{p.tail(30)}" for p in c.procs)
    assert all(code == 0 for code in codes.values()), f"{codes}\n{logs}"


@pytest.fixture(scope="module")
def client(console_cell: tuple[Cell, str, Path], rclpy_node: object) -> Iterator[Client]:
    c = Client()
    yield c
    c.close()


@pytest.fixture(scope="module")
def page(console_cell: tuple[Cell, str, Path]) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    exe = _chromium()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        pg = browser.new_page(viewport={"width": 1400, "height": 900})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(console_cell[1])
        pg.wait_for_function("window.hexapodConsole && window.hexapodConsole.updates > 3", timeout=20000)
        yield pg
        browser.close()
        assert not errors, f"errors in the page: {errors}"


def _at_rest(client: Client, kin: Kinematics, tol: float = 5e-6) -> tuple[np.ndarray, np.ndarray]:
    """Wait until two poses 0.3 s apart agree within tol (m), then return the pose."""
    end = time.monotonic() + 30.0
    prev = _current_pose(client, kin)
    while time.monotonic() < end:
        time.sleep(0.3)
        cur = _current_pose(client, kin)
        if np.abs(cur[0] - prev[0]).max() < tol and client.latest["driver"].trajectory_state != 2:
            return cur
        prev = cur
    raise AssertionError("the platform did not come to rest")


def _move(client: Client, target: np.ndarray, rotation: np.ndarray, scaling: float = 1.0) -> Any:
    from geometry_msgs.msg import Pose
    from hexapod_interfaces.action import ExecutePath

    from hexapod_ros.nodes.conversions import arrays_to_pose

    goal = ExecutePath.Goal(path_type=ExecutePath.Goal.LINEAR, frame="base", velocity_scaling=scaling)
    goal.waypoints = [arrays_to_pose(target, rotation, Pose())]
    return client.send(goal)


def _page_pose(page: Any) -> np.ndarray:
    return np.array([float(page.inner_text(f"#pose-{k}")) for k in "xyz"]) * 1e-3


def _status(page: Any, sel: str, pattern: str, timeout: float = 20.0) -> str:
    end = time.monotonic() + timeout
    text = ""
    while time.monotonic() < end:
        text = page.inner_text(sel)
        if re.search(pattern, text):
            return text
        time.sleep(0.1)
    raise AssertionError(f"{sel} never matched {pattern!r}; last: {text!r}")


def _post(url: str, body: Any, token: str | None = None, content_type: str = "application/json") -> tuple[int, Any]:
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    req = urllib.request.Request(url + "api/command", data=data, method="POST", headers={"Content-Type": content_type})
    if token is not None:
        req.add_header("X-Hexapod-Token", token)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"{}")


def test_the_page_follows_a_move_made_by_another_client(client: Client, page: Any, kin: Kinematics) -> None:
    _ready(client)
    p0, r0 = _at_rest(client, kin)
    # the page has a pose once the console has the driver's first state
    assert wait_for(lambda: page.inner_text("#pose-x") != "-", 20.0)
    assert wait_for(lambda: np.abs(_page_pose(page) - p0).max() < 0.01e-3, 5.0)  # 3 decimals of mm
    handle = _move(client, p0 + np.array([0.02, 0.0, 0.0]), r0)
    assert handle.accepted
    res = client.wait(handle.get_result_async(), 30.0).result
    assert res.error_code == 0, res.error_string
    p1, r1 = _at_rest(client, kin)
    assert abs(p1[0] - p0[0] - 0.02) < 0.05e-3
    assert wait_for(lambda: np.abs(_page_pose(page) - p1).max() < 0.01e-3, 5.0), (_page_pose(page), p1)
    last = page.evaluate("window.hexapodConsole.last")
    b = np.array(last["platform_joints_m"])
    assert np.abs(b - (p1 + kin.geometry.platform_joints @ r1.T)).max() < 0.02e-3  # the 3-D view's joints
    page.screenshot(path=str(DOCS / "console_monitoring.png"))


def _page_rate(page: Any, seconds: float) -> float:
    u0, t0 = page.evaluate("window.hexapodConsole.updates"), time.monotonic()
    time.sleep(seconds)
    return float(page.evaluate("window.hexapodConsole.updates") - u0) / (time.monotonic() - t0)


def test_the_page_updates_with_the_driver_at_most_update_rate_and_at_least_4_hz(client: Client, page: Any,
                                                                                  kin: Kinematics) -> None:
    """Moving, the driver says its state at 20 Hz: the page gets at most `update_rate` (8 Hz here). At
    rest it says it at 2 Hz here: the console's own refresh keeps the page at 4 Hz or more."""
    from hexapod_ros.nodes.operator_console import FLOOR_PERIOD

    p0, r0 = _at_rest(client, kin)
    handle = _move(client, p0 + np.array([0.0, 0.05, 0.0]), r0, scaling=0.15)
    assert handle.accepted
    assert wait_for(lambda: client.latest["driver"].trajectory_state == 2, 10.0)
    moving = _page_rate(page, 2.0)
    running = client.latest["driver"].trajectory_state == 2
    res = client.wait(handle.get_result_async(), 60.0).result
    assert res.error_code == 0, res.error_string
    assert running, "the move ended inside the window: make it slower"
    _at_rest(client, kin)
    rest = _page_rate(page, 2.0)
    back = client.wait(_move(client, p0, r0).get_result_async(), 60.0).result  # where the next tests start
    assert back.error_code == 0, back.error_string
    assert 0.8 * UPDATE_RATE <= moving <= 1.1 * UPDATE_RATE, moving
    assert 0.8 / FLOOR_PERIOD <= rest <= 1.1 * max(IDLE_STATE_RATE, 1.0 / FLOOR_PERIOD) + 1.0, rest


def test_a_step_jog_moves_the_platform_by_the_step(client: Client, page: Any, kin: Kinematics) -> None:
    p0, r0 = _at_rest(client, kin)
    accepted = client.latest["driver"].setpoints_accepted
    page.click("button[data-view=jog]")
    page.fill("#jog-step-mm", "3")
    page.check("input[name=jog-mode][value=step]")
    page.dispatch_event("#jog-y-plus", "pointerdown")
    _status(page, "#jog-status", r"done: 3\.00 mm")
    p1, r1 = _at_rest(client, kin)
    assert np.abs(p1 - p0 - np.array([0.0, 0.003, 0.0])).max() < 0.03e-3, (p1 - p0) * 1e3
    assert float(rotation_angle_between(r0[None], r1[None])[0]) < 2e-5
    # the jog went through the guard's stream: the driver takes commands from the guard only
    assert client.latest["driver"].setpoints_accepted > accepted + 20
    # a rotation step about the pivot (the tool frame's origin: the platform centre by default)
    page.fill("#jog-step-deg", "0.5")
    page.dispatch_event("#jog-rz-plus", "pointerdown")
    _status(page, "#jog-status", r"jog base rz: done: 0\.50 deg")
    p2, r2 = _at_rest(client, kin)
    assert np.abs(p2 - p1).max() < 0.03e-3
    assert abs(math.degrees(float(rotation_angle_between(r1[None], r2[None])[0])) - 0.5) < 0.005
    assert abs((r2 @ r1.T)[2, 2] - 1.0) < 1e-8  # about the base z axis


def test_go_to_a_pose_checks_it_with_the_guard_then_moves_there(client: Client, page: Any, kin: Kinematics) -> None:
    _ready(client)  # enabled, whatever the tests before left (run alone, the driver starts disabled)
    p0, r0 = _at_rest(client, kin)
    page.click("button[data-view=jog]")  # the go-to panel is on the jogging view (run alone, the page opens on monitoring)
    page.click("#goto-here")
    assert abs(float(page.input_value("#goto-x")) - p0[0] * 1e3) < 0.01
    page.fill("#goto-z", f"{(p0[2] + 0.40) * 1e3:.3f}")  # 400 mm up: beyond the stroke
    page.click("#goto-check")
    text = _status(page, "#goto-status", r"refuses")
    assert "stroke" in text
    page.click("#goto-go")
    _status(page, "#goto-status", r"refuses")
    p1, _ = _at_rest(client, kin)
    assert np.abs(p1 - p0).max() < 5e-6  # nothing moved
    page.fill("#goto-z", f"{(p0[2] + 0.01) * 1e3:.3f}")
    page.fill("#goto-y", f"{(p0[1] - 0.005) * 1e3:.3f}")
    page.click("#goto-check")
    _status(page, "#goto-status", r"accepts")
    page.click("#goto-go")
    _status(page, "#goto-status", r"go-to: done", 30.0)
    p2, r2 = _at_rest(client, kin)
    assert np.abs(p2 - (p0 + np.array([0.0, -0.005, 0.01]))).max() < 0.02e-3, (p2 - p0) * 1e3
    assert float(rotation_angle_between(r0[None], r2[None])[0]) < 1e-4  # the pose's angles, as filled in


def test_a_held_jog_moves_while_held_and_stops_when_released(console_cell: tuple[Cell, str, Path], client: Client,
                                                             page: Any, kin: Kinematics) -> None:
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    stream: list[tuple[float, np.ndarray]] = []  # the jog stream as the guard reads it (best effort)
    sub = client.node.create_subscription(
        PoseStamped, "/hexapod/planner/setpoint",
        lambda m: stream.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                                 np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]))),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert wait_for(lambda: sub.get_publisher_count() > 0, 20.0)
    p0, _ = _at_rest(client, kin)
    page.click("button[data-view=jog]")
    page.check("input[name=jog-mode][value=hold]")
    try:
        page.dispatch_event("#jog-x-minus", "pointerdown")
        time.sleep(1.5)
        mid, _ = _current_pose(client, kin)
        page.dispatch_event("#jog-x-minus", "pointerup")
        p1, _ = _at_rest(client, kin)
        with urllib.request.urlopen(console_cell[1] + "api/state", timeout=10) as r:
            code, st = r.status, json.loads(r.read())
    finally:
        page.check("input[name=jog-mode][value=step]")  # what follows steps, whatever happened here
    # the stream is one motion in time: between any two setpoints (stamps), no faster than the jog
    # speed (0.02 m/s). A late wake-up of the streamer must not bunch stamps against positions (the
    # driver refuses a setpoint that leaps from the stream it extrapolates, and faults).
    client.node.destroy_subscription(sub)
    sp = list(stream)
    assert len(sp) > 50, len(sp)
    stamps = np.array([s[0] for s in sp])
    pos = np.array([s[1] for s in sp])
    assert np.all(np.diff(stamps) > 0)
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.diff(stamps)
    assert speed.max() <= 0.02 * 1.02 + 1e-6, (speed.max(), int(np.argmax(speed)))
    moved = p0[0] - p1[0]
    assert mid[0] < p0[0] - 0.01  # moving while held (0.02 m/s after a 0.4 s ramp)
    # after the console took the release it decelerates at 0.05 m/s^2 from at most 0.02 m/s: at most
    # v^2 / 2a = 4 mm more (the release's way from the page to the console is the machine's latency,
    # not the jog's: measured from the console's own account of where the hold ended)
    assert code == 200 and st["jog"]["released_at"] is not None, (code, st)
    travelled, released = st["jog"]["travelled"] * 1e-3, st["jog"]["released_at"] * 1e-3
    assert released >= p0[0] - mid[0] - 0.5e-3, (released, p0[0] - mid[0])  # released after `mid`
    assert 0.0 <= travelled - released <= 0.02**2 / (2 * 0.05) + 0.2e-3, (travelled, released)
    assert abs(moved - travelled) < 0.05e-3, (moved, travelled)  # the platform went where the stream said
    assert abs(p1[1] - p0[1]) < 0.03e-3 and abs(p1[2] - p0[2]) < 0.03e-3


def test_a_jog_beyond_the_workspace_stops_at_the_boundary_with_the_guard_reason(client: Client, page: Any,
                                                                               kin: Kinematics) -> None:
    p0, r0 = _at_rest(client, kin)
    handle = _move(client, np.array([p0[0], p0[1], kin.home_position[2] + 0.265]), r0)
    res = client.wait(handle.get_result_async(), 60.0).result
    d = client.latest["driver"]
    assert res.error_code == 0, (res.error_string, d.trajectory_message, d.segments_refused, d.state_name,
                                 d.trajectory_id, d.trajectory_state, d.segments_accepted, d.trajectory_time,
                                 d.trajectory_queued_until, d.trajectory_offset, d.setpoints_accepted)
    p1, _ = _at_rest(client, kin)
    accepted = client.latest["driver"].setpoints_refused
    page.fill("#jog-step-mm", "50")
    page.dispatch_event("#jog-z-plus", "pointerdown")
    text = _status(page, "#jog-status", r"stopped at the workspace boundary", 30.0)
    assert "stroke" in text, text
    p2, r2 = _at_rest(client, kin)
    legs = kin.leg_lengths(p2[None], r2[None])[0]
    g = kin.geometry
    assert 0.005 < p2[2] - p1[2] < 0.05  # it went up, and not the whole 50 mm
    assert np.all(legs <= g.stroke_max + 1e-6) and np.max(legs - g.stroke_max) > -0.002, legs - g.stroke_max
    # the guard never had to refuse: the console stopped the jog at the boundary it had checked
    assert client.latest["guard"].forwarding and client.latest["driver"].setpoints_refused == accepted
    page.screenshot(path=str(DOCS / "console_jogging.png"))


def test_the_stop_button_stops_a_move_in_progress(client: Client, page: Any, kin: Kinematics) -> None:
    p0, r0 = _at_rest(client, kin)
    target = p0 + np.array([0.0, 0.0, -0.15])
    handle = _move(client, target, r0, scaling=0.3)
    assert handle.accepted
    assert wait_for(lambda: client.latest["driver"].moving and client.latest["driver"].trajectory_state == 2, 10.0)
    time.sleep(1.0)
    page.click("#stop")
    res = client.wait(handle.get_result_async(), 30.0).result
    assert res.error_code != 0  # it did not reach its goal
    p1, _ = _at_rest(client, kin)
    assert p0[2] - p1[2] > 0.5e-3 and p1[2] - target[2] > 0.1, (p0[2] - p1[2], p1[2] - target[2])
    _ready(client)  # enable again for what follows


def test_a_recording_started_from_the_page_is_a_bag_both_readers_read(console_cell: tuple[Cell, str, Path],
                                                                      client: Client, page: Any,
                                                                      kin: Kinematics) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    bags = console_cell[2]
    page.click("button[data-view=daq]")
    page.check("#daq-signals input[value=tracking_error]")
    page.fill("#rec-name", "from_the_page")
    page.click("#rec-start")
    # the recorder has subscribed every topic of the cell (each has a publisher here). A new process
    # discovers some publishers only at DDS's next announcement, seconds later with one core busy: the
    # page says how many are recorded, and a bag started before "7 of 7" misses the first seconds
    _status(page, "#rec-status", r"^recording: .*\(7 of 7 topics with a publisher, all recorded\)", 30.0)
    # a new process's readers are matched to the writers some time after it subscribes: wait until the
    # graph shows the recorder on the jog stream and the guard's state, as the bag must hold both
    assert wait_for(lambda: all(any(i.node_name == "recorder" for i in client.node.get_subscriptions_info_by_topic(t))
                                for t in ("/hexapod/planner/setpoint", "/hexapod/guard/safety_state")), 20.0)
    time.sleep(1.0)
    page.click("button[data-view=jog]")
    page.fill("#jog-step-mm", "2")
    page.dispatch_event("#jog-x-plus", "pointerdown")
    _status(page, "#jog-status", r"done: 2\.00 mm")
    page.click("button[data-view=daq]")
    time.sleep(1.0)
    page.screenshot(path=str(DOCS / "console_daq.png"))
    page.click("#rec-stop")
    _status(page, "#rec-status", r"^stopped")
    path = bags / "from_the_page"
    with AnyReader([path]) as reader:
        counts: dict[str, int] = {}
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/hexapod/joint_states":
                reader.deserialize(raw, conn.msgtype)
    # about 3 s: joint states at 100 Hz, the driver's state at 5 Hz at rest and 20 Hz while the jog moves
    assert counts.get("/hexapod/joint_states", 0) > 150 and counts.get("/hexapod/driver/state", 0) > 10, counts
    assert counts.get("/hexapod/planner/setpoint", 0) > 20, counts  # the jog's stream, recorded
    assert counts.get("/hexapod/guard/safety_state", 0) >= 1, counts  # latched: its last state
    mcap_file = next(path.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        n = sum(1 for _s, ch, _m, _msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
                if ch.topic == "/hexapod/joint_states")
    assert n == counts["/hexapod/joint_states"]


def test_the_csv_of_a_window_downloads_from_the_page(client: Client, page: Any) -> None:
    page.fill("#csv-seconds", "5")
    page.dispatch_event("#csv-seconds", "input")
    href = page.get_attribute("#csv-link", "href")
    assert href is not None and "seconds=5" in href and "tracking_error" in href
    with page.expect_download() as dl:
        page.click("#csv-link")
    text = Path(dl.value.path()).read_text()
    rows = list(csv.DictReader(io.StringIO(text)))  # one table: a time column, a column per quantity
    legs = [[r["time_s"], *[r[f"leg_lengths.leg_{i}_m"] for i in range(1, 7)]] for r in rows
            if r["leg_lengths.leg_1_m"]]
    times = [float(r[0]) for r in legs]
    # 5 s of driver states: IDLE_STATE_RATE at rest, 20 Hz moving
    assert 5 * IDLE_STATE_RATE - 1 <= len(legs) < 130, len(legs)
    assert max(times) - min(times) < 5.01 and np.all(np.diff(times) > 0)
    assert np.allclose([float(x) for x in legs[-1][1:]], client.latest["driver"].position, atol=2e-6)
    assert text.splitlines()[0].startswith("time_s,") and "tracking_error.leg_6_m" in text.splitlines()[0]


def test_a_calibration_step_runs_from_the_page_with_its_progress_and_the_tracker_state(page: Any) -> None:
    page.click("button[data-view=calibration]")
    assert page.inner_text("#trk-registered") in ("-", "no")
    page.click("#cal-register_station")
    _status(page, "#cal-status", r"running: register_station|idle")
    text = _status(page, "#cal-results", r"register_station: .*rms_mm", 30.0)
    assert "FAILED" not in text, text
    assert "register_station completed" in page.inner_text("#cal-events")
    assert page.inner_text("#trk-registered") == "yes" and int(page.inner_text("#trk-count")) >= 3
    page.screenshot(path=str(DOCS / "console_calibration.png"))


def test_bad_commands_are_answered_with_the_field_and_the_console_keeps_serving(
        console_cell: tuple[Cell, str, Path]) -> None:
    url = console_cell[1]
    for body, status, words in (
        ({"command": "jog_step", "axis": "y", "distance": "abc"}, 400, "distance must be a finite number"),
        ({"command": "jog_step", "axis": "w", "distance": 0.001}, 400, "axis must be one of"),
        ({"command": "jog_step", "axis": "y", "distance": 0.5}, 400, "at most 0.05"),
        ({"command": "jog_start", "axis": "x", "direction": 2}, 400, "direction must be 1 or -1"),
        ({"command": "goto", "position_m": [0, 0]}, 400, "position_m and tt_rad must be 3 numbers"),
        ({"command": "calibrate", "step": "everything"}, 400, "step must be one of"),
        ({"command": "record_start", "name": "../etc"}, 400, "plain bag name"),
        ({"command": "record_start", "name": "x", "signals": ["nope"]}, 400, "unknown 'nope'"),
        ({"command": "fly"}, 400, "unknown 'fly'"),
        ({"command": 7}, 400, "command must be a string"),
    ):
        code, out = _post(url, body)
        assert code == status and words in out["message"], (body, code, out)
    code, _ = _post(url, b'{"command": "enable"}', content_type="text/plain")
    assert code in (415, 422)  # a cross-site form post is not a command
    code, _ = _post(url, b"[1, 2]")
    assert code == 422
    with urllib.request.urlopen(url + "api/state", timeout=5) as r:
        assert r.status == 200 and json.loads(r.read())["driver"]["state"] == "ENABLED"
    req = urllib.request.Request(url + "api/state", headers={"Origin": "http://evil.example"})
    with pytest.raises(urllib.error.HTTPError) as exc:
        urllib.request.urlopen(req, timeout=5)
    assert exc.value.code == 403


def test_off_loopback_every_command_needs_the_token(console_cell: tuple[Cell, str, Path], client: Client,
                                                   tmp_path: Path) -> None:
    """Off loopback every command needs the token; issue 25 §3: the token (given in a 0600 file, or drawn
    into one) goes to no log file the node writes, not to /rosout, not to a parameter."""
    from rcl_interfaces.msg import Log
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    rosout: list[str] = []
    sub = client.node.create_subscription(Log, "/rosout", lambda m: rosout.append(f"{m.name}: {m.msg}"), QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    ros_home = tmp_path / "ros_home"
    given = tmp_path / "given.token"
    token = "console-test-token-123"
    given.write_text(token + "\n")
    given.chmod(0o600)
    procs = []
    # a token as a parameter is refused (a parameter is readable by any node on the domain): started now, judged last
    bad = subprocess.Popen([str(VENV_BIN / "operator_console"), "--ros-args", "-r", "__node:=operator_console_bad",
                            "-p", "host:=0.0.0.0", "-p", f"port:={_free_port()}", "-p", f"token:={token}"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           env=node_env(ROS_HOME=str(ros_home)))
    try:
        started = []
        for name, extra in (("operator_console_remote", ["-p", f"token_file:={given}"]),
                            ("operator_console_drawn", [])):  # both start at once: their start-ups overlap
            log = tmp_path / f"{name}.log"
            proc = subprocess.Popen([str(VENV_BIN / "operator_console"), "--ros-args", "-r", f"__node:={name}",
                                     "-p", "host:=0.0.0.0", "-p", "port:=0", *extra],  # any free port: no race
                                    stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                                    env=node_env(ROS_HOME=str(ros_home)))
            procs.append(proc)
            started.append((name, log, proc))
        for name, log, proc in started:
            assert wait_for(lambda log=log, proc=proc: "serving on" in log.read_text() or proc.poll() is not None,
                            60.0), log.read_text()
            m = re.search(r"serving on http://[^:]+:(\d+)/", log.read_text())
            assert m is not None and proc.poll() is None, log.read_text()
            url = f"http://127.0.0.1:{m.group(1)}/"
            tok = token if name.endswith("remote") else (ros_home / "hexapod_ros" / f"{name}.token").read_text().strip()
            assert len(tok) >= 20 and (name.endswith("remote") or
                                       ((ros_home / "hexapod_ros" / f"{name}.token").stat().st_mode & 0o777) == 0o600)
            code, out = _post(url, {"command": "guard_reset"})
            assert code == 401 and "needs its token" in out["message"]
            code, out = _post(url, {"command": "guard_reset"}, token=tok + "x")
            assert code == 401 and "wrong token" in out["message"]
            code, out = _post(url, {"command": "guard_reset"}, token=tok)
            assert code == 200 and out["ok"], out
            with urllib.request.urlopen(url + "api/state", timeout=5) as r:  # reading stays open
                assert json.loads(r.read())["needs_token"] is True
            time.sleep(1.0)
            texts = [f.read_text(errors="replace") for f in [*tmp_path.glob("*.log"), *ros_home.rglob("*.log*")]]
            assert texts and not any(tok in t for t in texts), name
            # its own lines have reached /rosout (a reader sees them after discovery), none with the token
            assert wait_for(lambda name=name: any(line.startswith(f"{name}:") for line in rosout), 15.0), rosout[-5:]
            assert not any(tok in line for line in rosout), name
        bad_out, _ = bad.communicate(timeout=60)
        assert bad.returncode != 0 and "token_file" in bad_out, bad_out
    finally:
        if bad.poll() is None:
            bad.kill()
            bad.communicate()
        client.node.destroy_subscription(sub)
        for proc in procs:
            proc.send_signal(2)
            assert proc.wait(15) == 0


def test_hexapod_cell_console_prints_the_address(tmp_path: Path) -> None:
    """`hexapod cell --console` starts the console with the cell's file and says where it serves."""
    import yaml

    cfg = yaml.safe_load((CONFIG / "cell.yaml").read_text())
    cfg["/**/operator_console"]["ros__parameters"]["port"] = 0  # the test takes any free port
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = subprocess.run([str(VENV_BIN / "hexapod"), "cell", "--config", str(path), "--nodes", "operator_console",
                          "--console", "--duration", "1"], capture_output=True, text=True, timeout=60,
                         env=node_env(HEXAPOD_LOG_DIR=str(tmp_path / "log")))
    assert out.returncode == 0, out.stdout + out.stderr
    m = re.search(r"operator console at (http://127\.0\.0\.1:\d+/)", out.stdout)
    assert m, out.stdout
    assert "started operator_console " in out.stdout  # --console with it in --nodes: started once
    assert "hexapod cell: DDS discovery" in out.stderr  # issue 25 §6: the range said at start-up (set here)


def test_hexapod_cell_shows_an_off_loopback_token_once_and_writes_it_to_no_log(tmp_path: Path) -> None:
    """Issue 25 §3: a console bound off loopback under `hexapod cell`: the drawn token is shown once, on the
    cell's terminal (stderr), and is in no log file the cell or ROS wrote."""
    import yaml

    cfg = yaml.safe_load((CONFIG / "cell.yaml").read_text())
    cfg["/**/operator_console"]["ros__parameters"].update(port=0, host="0.0.0.0")
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(cfg))
    ros_home = tmp_path / "ros_home"
    out = subprocess.run([str(VENV_BIN / "hexapod"), "cell", "--config", str(path), "--nodes", "operator_console",
                          "--duration", "1"], capture_output=True, text=True, timeout=60,
                         env=node_env(HEXAPOD_LOG_DIR=str(tmp_path / "log"), ROS_HOME=str(ros_home)))
    assert out.returncode == 0, out.stdout + out.stderr
    token = (ros_home / "hexapod_ros" / "operator_console.token").read_text().strip()
    assert len(token) >= 20
    assert out.stderr.count(f"?token={token}") == 1 and token not in out.stdout, (out.stdout, out.stderr)
    logs = [f for f in [*(tmp_path / "log").rglob("*"), *ros_home.rglob("*.log*")] if f.is_file()]
    assert logs and not any(token in f.read_text(errors="replace") for f in logs)


# ---------------------------------------------------------------- issue 25: one motion, STOP stops all
def _legs_now(client: Client) -> np.ndarray:
    with client.lock:
        return client.joints[-1][1].copy()


def _travel_after(client: Client, t_from: float, t_to: float) -> float:
    """Largest leg travel (m) on /hexapod/joint_states between perf_counter times t_from and t_to."""
    with client.lock:
        legs = np.array([j[1] for j in client.joints if t_from <= j[0] <= t_to])
    assert legs.shape[0] > 5, legs.shape
    return float(np.abs(legs - legs[0]).max())


def _console_idle(url: str, timeout: float = 20.0) -> dict[str, Any]:
    """Wait until the console itself sees the driver ENABLED and nothing moving (its `busy` is what a motion
    command would be refused for); returns that state."""
    end = time.monotonic() + timeout
    st: dict[str, Any] = {}
    while time.monotonic() < end:
        with urllib.request.urlopen(url + "api/state", timeout=5) as r:
            st = json.loads(r.read())
        if (st.get("driver") or {}).get("state") == "ENABLED" and st["busy"] == "" and st["goal"] != "executing":
            return st
        time.sleep(0.1)
    raise AssertionError(f"the console did not see the cell idle in {timeout} s: busy={st.get('busy')!r}, "
                         f"driver={st.get('driver')}")


def _burst(url: str, bodies: list[dict[str, Any]]) -> list[tuple[int, Any]]:
    """POST every body at the same moment (threads released together)."""
    import threading

    out: list[tuple[int, Any]] = [(0, None)] * len(bodies)
    gate = threading.Barrier(len(bodies))

    def one(k: int) -> None:
        gate.wait()
        out[k] = _post(url, bodies[k])

    threads = [threading.Thread(target=one, args=(k,)) for k in range(len(bodies))]
    for th in threads:
        th.start()
    for th in threads:
        th.join(30.0)
    return out


@pytest.mark.parametrize("n", [4, 16])
def test_simultaneous_motion_commands_start_exactly_one(console_cell: tuple[Cell, str, Path], client: Client,
                                                        kin: Kinematics, n: int) -> None:
    """Issue 25 §1: n jog_step / jog_start / goto requests at the same moment (as from two pages): exactly
    one runs, every other one is answered 409 with the reason, and the driver never faults."""
    url = console_cell[1]
    _ready(client)
    _at_rest(client, kin)
    _console_idle(url)
    p0, _ = _current_pose(client, kin)
    kinds = [{"command": "jog_step", "frame": "base", "axis": "x", "distance": 0.004},
             {"command": "jog_start", "frame": "base", "axis": "y", "direction": 1},
             {"command": "goto", "position_m": [float(p0[0]), float(p0[1]), float(p0[2] + 0.004)]}]
    bodies = [kinds[k % 3] for k in range(n)]
    answers = _burst(url, bodies)
    codes = [c for c, _ in answers]
    assert codes.count(200) == 1 and codes.count(409) == n - 1, answers
    assert all("one motion at a time" in out["message"] for c, out in answers if c == 409), answers
    winner = bodies[codes.index(200)]["command"]
    if winner == "jog_start":
        time.sleep(1.0)  # the dead man ends it (no hold comes)
    _console_idle(url)
    assert client.latest["driver"].state_name == "ENABLED", client.latest["driver"].fault
    assert client.latest["driver"].fault == ""


@pytest.mark.parametrize("kind", ["jog", "goto", "foreign_stream"])
def test_stop_stops_every_motion(console_cell: tuple[Cell, str, Path], client: Client, kin: Kinematics,
                                 kind: str) -> None:
    """Issue 25 §2: STOP during a console jog, a go-to, and a setpoint stream from another client that
    ignores STOP (plus a console jog at once, if it could start): leg travel from 0.3 s after STOP stays
    below 0.05 mm on /hexapod/joint_states, and nothing moves until a new motion is commanded."""
    from geometry_msgs.msg import PoseStamped

    url = console_cell[1]
    _ready(client)
    p0, r0 = _at_rest(client, kin)
    q0 = matrix_to_quaternion(r0)
    streaming = threading.Event()
    pub = None
    thread = None
    if kind == "jog":
        code, out = _post(url, {"command": "jog_step", "frame": "base", "axis": "x", "distance": 0.03})
        assert code == 200, out
    elif kind == "goto":
        # 40 mm towards home (earlier tests may have left the platform near the top of the stroke)
        home = kin.home_position
        step = (home - p0) / np.linalg.norm(home - p0) if np.linalg.norm(home - p0) > 0.05 else np.array([0.0, -1.0, 0.0])
        target = p0 + 0.04 * step
        code, out = _post(url, {"command": "goto", "position_m": [float(v) for v in target]})
        assert code == 200, out
    else:
        pub = client.node.create_publisher(PoseStamped, "/hexapod/planner/setpoint", 50)
        assert wait_for(lambda: pub.get_subscription_count() > 0, 10.0)
        clock = client.node.get_clock()
        streaming.set()

        def stream() -> None:  # 10 mm/s in x, ramped, stamped 0.1 s ahead; it never stops by itself
            t0 = time.monotonic()
            while streaming.is_set():
                t = time.monotonic() - t0
                x = 0.01 * (t * t / 2.0 if t < 1.0 else t - 0.5)
                m = PoseStamped()
                s = clock.now().nanoseconds * 1e-9 + 0.1
                m.header.stamp.sec, m.header.stamp.nanosec = int(s), int((s - int(s)) * 1e9)
                m.header.frame_id = BASE
                m.pose.position.x, m.pose.position.y, m.pose.position.z = float(p0[0] + x), float(p0[1]), float(p0[2])
                m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (
                    float(v) for v in q0)
                pub.publish(m)
                time.sleep(0.02)

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
    try:
        time.sleep(1.2)
        moving = _legs_now(client)
        assert np.abs(moving - kin.leg_lengths(p0[None], r0[None])[0]).max() > 0.5e-3  # it moves
        if kind == "foreign_stream":  # a console motion meanwhile is refused: the guard forwards a stream
            code, out = _post(url, {"command": "jog_step", "frame": "base", "axis": "y", "distance": 0.01})
            assert code == 409, out
        code, out = _post(url, {"command": "stop"})
        t_stop = time.perf_counter()
        assert code == 200 and out["ok"], out
        time.sleep(2.5)  # the foreign stream goes on all this time
        travel = _travel_after(client, t_stop + 0.3, time.perf_counter())
        assert travel < 0.05e-3, (kind, travel * 1e3)
        assert client.latest["guard"].stops >= 1
    finally:
        streaming.clear()
        if thread is not None:
            thread.join(2.0)
        if pub is not None:
            client.node.destroy_publisher(pub)
    # a new motion after STOP moves again
    time.sleep(0.7)
    _ready(client)
    p_before, _ = _at_rest(client, kin)
    code, out = _post(url, {"command": "jog_step", "frame": "base", "axis": "x", "distance": -0.002})
    assert code == 200, out
    time.sleep(1.0)
    p_after, _ = _at_rest(client, kin)
    assert abs((p_after[0] - p_before[0]) + 0.002) < 0.1e-3, (p_after - p_before) * 1e3


def test_data_acquisition_plots_one_unit_a_strip_and_fits_a_1280_px_window(page: Any) -> None:
    """Issue 25 §4: positions and angles on separate strips, each trace named with its unit; the azimuth is
    left out at zero tilt and unwrapped across +-180 deg; the tab is no wider than a 1280 px window."""
    page.set_viewport_size({"width": 1280, "height": 900})
    try:
        page.click("button[data-view=daq]")
        page.check("#daq-signals input[value=platform_pose]")
        page.check("#daq-signals input[value=servo]")
        strips = [s for s in page.evaluate("window.hexapodPlotStrips()") if s["signal"] in ("platform_pose", "servo")]
        units = {(s["signal"], s["label"]): s["unit"] for s in strips}
        assert units[("platform_pose", "platform position")] == "mm"
        assert units[("platform_pose", "platform orientation")] == "deg"
        assert units[("servo", "servo rate")] == "Hz" and units[("servo", "servo period jitter")] == "ms"
        assert len(strips) == 4 and [len(s["traces"]) for s in strips] == [3, 3, 1, 2]
        # the azimuth: none at zero tilt, unwrapped where the tilt makes it meaningful (closed form here)
        d = math.pi / 180
        level = page.evaluate(f"scaleSignal('platform_pose', [0, 0, 1.177, {179.9 * d}, 0, 0], null)")
        assert level[3] is None or (isinstance(level[3], float) and math.isnan(level[3]))
        a = page.evaluate(f"scaleSignal('platform_pose', [0, 0, 1.177, {179.0 * d}, {1.0 * d}, 0], null)")
        b = page.evaluate(f"scaleSignal('platform_pose', [0, 0, 1.177, {-179.0 * d}, {1.0 * d}, 0], "
                          f"{json.dumps(a)})")
        assert a[3] == pytest.approx(179.0) and b[3] == pytest.approx(181.0)
        page.wait_for_timeout(500)
        width = page.evaluate("Math.max(document.documentElement.scrollWidth, document.body.scrollWidth)")
        assert width <= 1280, width
    finally:
        page.uncheck("#daq-signals input[value=platform_pose]")
        page.uncheck("#daq-signals input[value=servo]")
        page.set_viewport_size({"width": 1400, "height": 900})


def test_stop_ends_a_calibration_step(console_cell: tuple[Cell, str, Path], client: Client, kin: Kinematics) -> None:
    """Issue 25 §2: STOP during a calibration step (its planner goals): the legs stop (travel from 0.3 s
    after STOP below 0.05 mm while the step would go on to its next pose) and the step ends, saying STOP."""
    url = console_cell[1]
    _ready(client)
    _at_rest(client, kin)
    code, out = _post(url, {"command": "calibrate", "step": "base_joints"})
    assert code == 200, out
    legs0 = _legs_now(client)
    assert wait_for(lambda: np.abs(_legs_now(client) - legs0).max() > 1e-3, 30.0)  # the step moves
    code, out = _post(url, {"command": "stop"})
    t_stop = time.perf_counter()
    assert code == 200 and out["ok"], out
    time.sleep(4.0)  # a step left to itself would be at its next pose by now
    assert _travel_after(client, t_stop + 0.3, time.perf_counter()) < 0.05e-3

    def ended() -> bool:
        with urllib.request.urlopen(url + "api/state", timeout=5) as r:
            st = json.loads(r.read())
        res = st["calibration"]["results"].get("base_joints")
        return not st["calibration"]["running"] and res is not None and not res["ok"] and "STOP" in res["message"]

    assert wait_for(ended, 30.0)
    _ready(client)

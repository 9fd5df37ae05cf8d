"""The paper's manual procedure through the operator console, in a real Chromium (issue 37): the tracker ingester's
operator source prompts, the test plays the technician (reads the page's prompt, measures the asked targets with
the tracker emulator's T2SA interface as the tracker's own software would, writes SA's ASCII export and imports it
through the page's file picker), measures one target again, and the calibration steps complete."""

from __future__ import annotations

import json
import re
import shutil
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG, VENV_BIN, NodeProcess, call_service, wait_for
from hexapod_ros.cli.cell import CELL_NODES, Cell
from hexapod_ros.core.metrology.request import MeasurementRequest
from hexapod_ros.tracker.t2sa_client import T2saClient

pytestmark = pytest.mark.node


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


BLUNDERS: list[float] = []  # z (m, tracker frame) of each blunder exported


def _export(tracker: T2saClient, names: list[str], path: Path, wrong: str = "") -> None:
    """What the technician's software does: measure the targets (3 shots each), export SA's ASCII points (mm)."""
    req = MeasurementRequest(0, names, 3, 30.0)
    tracker.measure(req, "operator")
    lines = ["// SpatialAnalyzer ASCII export", "// Working frame: Tracker"]
    for o in req.outcomes():
        assert o.ok, o
        q = o.point * 1e3 + (np.array([0.0, 0.0, 5.0]) if o.name == wrong else 0.0)  # a 5 mm blunder
        if o.name == wrong:
            BLUNDERS.append(round(q[2], 4) * 1e-3)
        lines.append(f"A HEXAPOD {o.name} {q[0]:.4f} {q[1]:.4f} {q[2]:.4f}")
    path.write_text("\n".join(lines) + "\n")


def test_the_operator_measures_the_steps_through_the_console(tmp_path: Path, rclpy_node: Any) -> None:
    from playwright.sync_api import sync_playwright
    from std_srvs.srv import Trigger

    from hexapod_ros.nodes.common import service_qos

    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.fail("no chromium on PATH: `make setup` installs Debian's chromium (apt-get install chromium)")
    port = _free_port()
    emu = NodeProcess([str(VENV_BIN / "hexapod"), "tracker-emulator", "--protocol", "t2sa", "--port", "0"],
                      tmp_path / "emulator.log")
    cell = Cell(CONFIG / "cell.yaml", log_dir=tmp_path / "cell",
                nodes=(*CELL_NODES, "tracker_ingester", "calibration", "operator_console"),
                extra_args={"tracker_ingester": ["-p", "source:=operator"],
                            "calibration": ["-p", "measure_timeout:=120.0", "-p", "validation_poses:=2",
                                            "-p", "max_linear_velocity:=0.25"],
                            "operator_console": ["-p", f"port:={port}"]})
    cell.start()
    try:
        assert wait_for(lambda: re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()) is not None, 20.0), emu.log()
        tracker = T2saClient("127.0.0.1:" + re.search(r"T2SA on 127\.0\.0\.1:(\d+)", emu.log()).group(1),  # type: ignore[union-attr]
                             log=lambda s: None)
        console = next(p for p in cell.procs if p.name == "operator_console")
        assert wait_for(lambda: "serving on" in console.tail(50), 30.0), console.tail()

        def step(name: str) -> Any:
            cli = rclpy_node.create_client(Trigger, f"/hexapod/calibration/{name}", qos_profile=service_qos())
            box: list[Any] = []
            th = threading.Thread(target=lambda: box.append(call_service(rclpy_node, cli, Trigger.Request(), 300.0,
                                                                         idempotent=False)), daemon=True)
            return th, box

        from hexapod_interfaces.msg import TrackerMeasurement

        published: list[Any] = []
        sub = rclpy_node.create_subscription(TrackerMeasurement, "/tracker/measurements", published.append, 1000)
        en = rclpy_node.create_client(Trigger, "/hexapod/driver/enable", qos_profile=service_qos())
        assert call_service(rclpy_node, en, Trigger.Request(), 30.0, idempotent=False).success
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_function("window.hexapodConsole && window.hexapodConsole.updates > 3", timeout=20000)
            page.click("button[data-view=calibration]")
            answered: list[tuple[str, int, list[str]]] = []
            blunder_done = False
            seen = -1  # the last request answered (the page may still show it when the next step starts)
            for name, prompts in (("register_station", 1), ("accuracy_check", 3)):  # 2 poses, then the drift check
                th, box = step(name)
                th.start()
                while th.is_alive() or not box:
                    if not th.is_alive():
                        break
                    # the technician reads the page: which targets, pose k of N, where to look (one read of the
                    # page: the table as drawn with the prompt it was drawn from)
                    prompt, targets, text = page.evaluate(
                        "[window.hexapodConsole.prompt, Array.from(document.querySelectorAll('#op-targets tbody tr'))"
                        ".map((r) => r.dataset.target), document.getElementById('op-prompt').textContent]")
                    if not prompt or not prompt.get("active") or prompt["request_id"] == seen:
                        time.sleep(0.2)
                        continue
                    assert targets == [t["name"] for t in prompt["targets"]]
                    assert name in text and "expected positions" in text
                    if prompt["index"]:
                        assert f"pose {prompt['index']} of 2" in text
                    for t in prompt["targets"]:  # a position to look for, a few mm from the truth
                        assert "expected_tracker_mm" in t or name == "register_station"
                    export = tmp_path / f"export_{prompt['request_id']}.txt"
                    wrong = targets[0] if name == "accuracy_check" and not blunder_done else ""
                    # with a blunder: all but the last target first (a request ends when every target is in)
                    _export(tracker, [str(t) for t in (targets[:-1] if wrong else targets)], export, wrong)
                    page.set_input_files("#op-file", str(export))
                    if wrong:  # the technician sees the blunder and measures that target again
                        page.wait_for_function("(w) => { const p = window.hexapodConsole.prompt; return p && "
                                               "p.targets.some((t) => t.name === w && t.status === 'measured'); }",
                                               arg=wrong, timeout=20000)
                        page.locator(f"#op-targets tr[data-target={wrong}] button.op-again").click()
                        page.wait_for_function("(w) => window.hexapodConsole.prompt.targets.some((t) => t.name === w "
                                               "&& t.status === 'pending')", arg=wrong, timeout=20000)
                        _export(tracker, [wrong, str(targets[-1])], tmp_path / "again.txt")
                        page.set_input_files("#op-file", str(tmp_path / "again.txt"))
                        blunder_done = True
                    answered.append((name, int(prompt["index"]), [str(t) for t in targets]))
                    seen = prompt["request_id"]
                th.join(timeout=60.0)
                assert box and box[0].success, (name, box[0].message if box else "no answer")
                summary = json.loads(box[0].message)
                assert summary["measure_time_s"] > 0 and summary["technician_time_model_s"] == 45.0
                assert len([a for a in answered if a[0] == name]) == prompts, answered
                if name == "accuracy_check":
                    assert summary["drift"]["flagged"] is False and summary["drift"]["max_mm"] < 0.1, summary
            page.screenshot(path=str(tmp_path / "operator.png"))
            browser.close()
            assert not errors, errors
        assert blunder_done and len(BLUNDERS) == 1
        # the blunder measured again never reached the bag: what was published for that target is the second value
        wait_for(lambda: (__import__("rclpy").spin_once(rclpy_node, timeout_sec=0.05), False)[1], 1.0)
        ops = [m for m in published if m.source == "operator" and m.valid]
        assert len(ops) == 3 + 2 * 3 + 3, len(ops)  # nests, 2 poses of 3 reflectors, the drift check's nests
        assert not any(abs(m.point_tracker.z - BLUNDERS[0]) < 1e-6 for m in ops)
        rclpy_node.destroy_subscription(sub)
        ingester = next(p for p in cell.procs if p.name == "tracker_ingester")
        assert "operator: measure" in ingester.tail(200)
    finally:
        cell.stop()
        emu.stop()

"""Is the LinuxCNC under the driver alive (core.controller.linuxcnc_health, linuxcnc.process.process_state): a real
child process through its life (running, exited but not reaped, reaped), and the verdict on LinuxCNC's parts.
Needs no LinuxCNC: the node tests kill its real processes (test_node_cell.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import time

from hexapod_ros.core.controller.linuxcnc_health import LinuxCncParts, Part
from hexapod_ros.linuxcnc.process import process_state


def test_a_process_reads_running_then_exited_then_gone() -> None:
    child = subprocess.Popen(["sleep", "30"])
    try:
        for _ in range(3):  # read again and again from the same open file: the state of now, each time
            assert process_state(child.pid) in ("S", "R", "D")  # D: paging its program in, on a loaded machine
        os.kill(child.pid, signal.SIGSTOP)
        end = time.monotonic() + 5.0
        while process_state(child.pid) != "T" and time.monotonic() < end:
            time.sleep(0.01)
        assert process_state(child.pid) == "T"  # stopped is not gone (a realtime thread descheduled)
        os.kill(child.pid, signal.SIGKILL)
        end = time.monotonic() + 5.0
        while process_state(child.pid) != "Z" and time.monotonic() < end:
            time.sleep(0.01)
        assert process_state(child.pid) == "Z"  # exited, not reaped yet
    finally:
        child.kill()
        child.wait()
    assert process_state(child.pid) is None  # reaped: gone
    assert process_state(2**22 + 7) is None  # no such pid


def test_the_first_part_that_stopped_is_named_with_its_role() -> None:
    parts = LinuxCncParts((Part("rtapi", "rtapi_app", 11), Part("task", "milltask", 12), Part("io", "io", 13)))
    states: dict[int, str | None] = {11: "S", 12: "S", 13: "R"}
    assert parts.lost(states.get) == ""
    states[11] = "T"
    assert parts.lost(states.get) == ""  # stopped for a while: ServoProgress's business, not the process table's
    states[12] = "Z"
    assert parts.lost(states.get) == ("milltask (pid 12), the task controller (every E-stop, machine-off and MDI "
                                      "command goes through it), has exited")
    states[11] = None
    assert parts.lost(states.get).startswith("rtapi_app (pid 11), the realtime process") and "is gone" in \
        parts.lost(states.get)

"""nodes.held_off: the report of a real-time loop held off (joint_driver_linuxcnc's bridge), taken safely with the
GIL (faulthandler's timer dump, which it replaces, read other threads' frames without it and crashed the driver)."""

from __future__ import annotations

import threading
import time

import pytest

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.nodes.held_off import HeldOffWatch


def _loop(watch: HeldOffWatch, stop: threading.Event, hold: threading.Event, armed: bool) -> None:
    while not stop.is_set():
        watch.tick(armed)
        if hold.is_set():
            _held_here(hold)
        time.sleep(0.002)


def _held_here(hold: threading.Event) -> None:
    """Where the loop is held (a name the report must show)."""
    while hold.is_set():
        time.sleep(0.005)


def _run(armed: bool, holds: list[float], min_interval: float = 0.0) -> tuple[HeldOffWatch, list[str]]:
    out: list[str] = []
    watch = HeldOffWatch("bridge", 0.05, write=out.append, period=0.01, min_interval=min_interval)
    watch.start()
    stop, hold = threading.Event(), threading.Event()
    t = threading.Thread(target=_loop, args=(watch, stop, hold, armed), name="servo", daemon=True)
    t.start()
    time.sleep(0.1)
    for length in holds:
        hold.set()
        time.sleep(length)
        hold.clear()
        time.sleep(0.1)
    stop.set()
    t.join(2.0)
    watch.close()
    return watch, out


def test_a_loop_held_off_is_reported_once_per_hold_with_where_it_is() -> None:
    watch, out = _run(True, [0.3, 0.3])
    assert watch.reports == 2 and len(out) == 2, out
    report = out[0]
    assert report.startswith("bridge: held off ") and "more than 50 ms" in report
    assert "Thread servo (the loop):" in report and "_held_here" in report
    held_ms = float(report.split("held off ")[1].split(" ms")[0])
    # reported at the first check past the limit (late > 50 ms, printed to the whole ms: "50" for 50.3 ms), not at the
    # end of the 300 ms hold
    assert 50 <= held_ms < 150, held_ms


def test_a_short_hold_or_a_loop_not_armed_is_never_reported() -> None:
    watch, out = _run(True, [0.02, 0.03])  # within the limit
    assert watch.reports == 0 and out == []
    watch, out = _run(False, [0.3])  # held while not armed (LinuxCNC off: enable's NML commands)
    assert watch.reports == 0 and out == []


def test_reports_are_rate_limited() -> None:
    watch, out = _run(True, [0.2, 0.2, 0.2], min_interval=5.0)
    assert watch.reports == 1 and len(out) == 1


def test_a_limit_that_is_not_a_positive_time_is_refused() -> None:
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigurationError, match="limit"):
            HeldOffWatch("bridge", bad)

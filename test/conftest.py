"""Shared fixtures: the nominal geometry, an isolated ROS domain per test session, node processes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

from hexapod_ros.core.geometry import HexapodGeometry, load_geometry
from hexapod_ros.core.kinematics import Kinematics

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"
DATA = Path(__file__).resolve().parent / "data"
VENV_BIN = Path(sys.executable).parent

# CI runs the same examples every time (a failure reproduces); locally, hypothesis explores afresh.
# HYPOTHESIS_PROFILE=thorough for a long search.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("thorough", max_examples=5000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "default"))

# One DDS domain per test session, traffic kept on this host (DESIGN.md §3).
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture(scope="session")
def nominal() -> HexapodGeometry:
    return load_geometry(CONFIG / "moog_5000e.yaml")


@pytest.fixture(scope="session")
def kin(nominal: HexapodGeometry) -> Kinematics:
    return Kinematics(nominal)


def node_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


class NodeProcess:
    """A node started as its own process; its log is kept for failure messages."""

    def __init__(self, argv: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        self.log_path = log
        self._log = open(log, "wb")
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT, env=env or node_env())

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        if self.alive():
            self.proc.send_signal(2)  # SIGINT, as Ctrl-C
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


def node_from_config(tmp_path_factory: pytest.TempPathFactory, executable: str) -> Iterator[NodeProcess]:
    """Run a node executable with its config/<executable>.yaml parameters; it must exit 0 on SIGINT."""
    log = tmp_path_factory.mktemp(executable) / f"{executable}.log"
    proc = NodeProcess([str(VENV_BIN / executable), "--ros-args", "--params-file",
                        str(CONFIG / f"{executable}.yaml")], log)
    yield proc
    assert proc.stop() == 0, proc.log()


@pytest.fixture(scope="session")
def rclpy_node() -> Iterator[object]:
    """A plain rclpy client node for the whole session."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node(f"test_client_{os.getpid()}")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def call_service(node: Any, cli: Any, req: Any, timeout: float = 10.0) -> Any:
    """Call a service from a plain rclpy node and return the answer. A request sent right after
    discovery can lose its response (the client's response reader not yet matched at the server:
    a known DDS service race), so an unanswered request is sent once more; two without an answer
    fail the test."""
    import rclpy

    assert cli.wait_for_service(timeout_sec=20.0), f"{cli.srv_name} not available"
    for _attempt in range(2):
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
        if fut.done():
            return fut.result()
        cli.remove_pending_request(fut)
    raise AssertionError(f"{cli.srv_name}: no answer to two requests")


def wait_for(pred, timeout: float, step: float = 0.05) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return False

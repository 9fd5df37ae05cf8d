"""Shared fixtures: the nominal geometry, an isolated ROS domain per test session, node processes."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import settings

from hexapod_ros.core.model.geometry import HexapodGeometry, load_geometry
from hexapod_ros.core.model.kinematics import Kinematics

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"


def ideal_cell(path: Path | None = None) -> Any:
    """The default as-built machine (or the file at `path`) without the errors of a real cell that the
    fitted model does not describe (lost motion, settling, thermal drift): its geometry and actuator
    errors only, for the tests whose oracle is a machine the model describes exactly."""
    import dataclasses

    from hexapod_ros.core.model.as_built import load_as_built

    cell = load_as_built(path or CONFIG / "as_built_sim.yaml")
    return dataclasses.replace(cell, lost_motion=None, settling=None, thermal=None)
DATA = Path(__file__).resolve().parent / "data"
VENV_BIN = Path(sys.executable).parent

# CI runs the same examples every time (a failure reproduces); locally, hypothesis explores afresh.
# HYPOTHESIS_PROFILE=thorough for a long search.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("thorough", max_examples=5000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "default"))

# One DDS domain per test session, traffic kept on this host (README "Tests").
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

# A test that starts nodes as processes and talks DDS carries the marker `node` (its module's
# `pytestmark = pytest.mark.node`, or its own decorator; `make test-fast` skips them); every other test is
# `core`. test_layout.py fails for a test that starts nodes without the marker (node_marking.py).


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(_CoreFirst(), "hexapod_core_first")
    config.addinivalue_line("markers", "node: starts the nodes as processes and talks to them over DDS (slow)")
    config.addinivalue_line("markers", "core: core mathematics, files and CLI without DDS (fast)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("node") is None:
            item.add_marker(pytest.mark.core)


class _CoreFirst:
    """After the markers have selected the tests (trylast): the core tests first, then the node tests,
    each in file order (a stable sort), the tests of the background campaign's results last (by then it has
    ended: waiting for it at the start of the node tests cost 57 s); when test_colcon is selected its colcon
    build starts now and runs in the background (ColconBuild) on the core the core tests leave free."""

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, config: pytest.Config, items: list[pytest.Item]) -> None:
        items.sort(key=lambda it: (it.get_closest_marker("node") is not None,
                                   "campaign" in getattr(it, "fixturenames", ()) or "test_colcon.py" in it.nodeid))
        campaign = any("test_campaign.py" in it.nodeid for it in items)
        colcon = any("test_colcon.py" in it.nodeid for it in items)
        if campaign and sum(it.get_closest_marker("core") is not None for it in items) >= 50:
            # the campaign first, during the core tests (it moves the cell: it must not wait behind the build),
            # the colcon build when it has ended (test_colcon runs last with the campaign's tests)
            BackgroundCampaign.start_after(None, then=ColconBuild.start if colcon else None)
        elif colcon:
            ColconBuild.start()

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        ColconBuild.clean()
        BackgroundCampaign.clean()


def _kill_and_remove(proc: subprocess.Popen[str] | None, directory: Path | None) -> None:
    """End a background process of the session (if still running) and remove its directory."""
    import shutil

    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()
    if directory is not None:
        shutil.rmtree(directory, ignore_errors=True)


#: the designed identification's seed in the suite's campaign: its 9 poses include home, where the platform stands
#: when the step starts (issue 36 §2: a move to where the platform stands failed the step)
DESIGN_SEED = 21
#: ... with the criterion over the accuracy check's region (the workspace's, the default, never picks home at 9 min)
DESIGN_REGION = "accuracy-check"
#: the reduced calibration campaign that test_campaign checks (module fixture `campaign`)
#: the five steps, then the ISO 9283 pose test (2 cycles) and path test (the linear path at 100 %, 2 cycles,
#: the tracker in continuous mode) on the nominal model: `hexapod performance`; then a designed campaign's
#: identification at the least budget that holds one (9 min: 9 poses; issue 30)
CAMPAIGN_ARGS = ("campaign", "--run-id", "sim-1", "--sweep-share", "0.3", "--validation-poses", "3", "--console",
                 "--steps", "register_station,base_joints,platform_joints,actuators,accuracy_check,pose_test,path_test,"
                 "designed_poses", "--time-budget-min", "9", "--design-seed", str(DESIGN_SEED), "--region", DESIGN_REGION,
                 "--pose-test-cycles", "2", "--vap-cycles", "1", "--path-test-paths", "linear", "--path-test-speeds", "100",
                 "--path-test-cycles", "2", "--test-tilt", "5", "--test-azimuth", "45", "--json")


class BackgroundCampaign:
    """test_campaign's recorded campaign, run during the core tests when the session has them.

    It moves the simulated cell for about 70 s of wall time at under half a core: in the node phase it
    was the slowest tenth of the suite. Started after the colcon build (never three loads at once), it
    runs while pytest keeps one core 100 % busy with the core tests: the same load the busy_core fixture
    puts on a campaign run in the module itself. It has a DDS domain of its own, so nothing of it is
    seen by a node test that starts before it ends (a slower machine)."""

    thread: Any = None
    proc: subprocess.Popen[str] | None = None
    bag_dir: Path | None = None
    started: float = 0.0

    @staticmethod
    def domain() -> str:
        return str((int(os.environ["ROS_DOMAIN_ID"]) - 10 + 45) % 90 + 10)

    @classmethod
    def start_after(cls, first: subprocess.Popen[str] | None, then: Any = None) -> None:
        import tempfile
        import threading

        if cls.thread is not None:
            return
        cls.bag_dir = Path(tempfile.mkdtemp(prefix="hexapod_campaign_"))

        def run() -> None:
            if first is not None:
                first.wait()
            cls.started = time.monotonic()
            assert cls.bag_dir is not None
            cls.proc = subprocess.Popen([str(VENV_BIN / "hexapod"), *CAMPAIGN_ARGS[:1], "--bag-dir", str(cls.bag_dir),
                                         *CAMPAIGN_ARGS[1:]], cwd=cls.bag_dir, text=True,
                                        env=dict(os.environ, ROS_DOMAIN_ID=cls.domain()),
                                        stdout=open(cls.bag_dir / "campaign.stdout", "w"),
                                        stderr=open(cls.bag_dir / "campaign.stderr", "w"))
            if then is not None:
                cls.proc.wait()
                then()

        cls.thread = threading.Thread(target=run, name="background-campaign", daemon=True)
        cls.thread.start()

    @classmethod
    def result(cls, timeout: float = 400.0) -> tuple[int, str, str, Path] | None:
        """(exit code, stdout, stderr, bag directory) of the background campaign, or None if the session
        did not start one."""
        if cls.thread is None:
            return None
        while cls.proc is None and cls.thread.is_alive():  # the thread starts the campaign, then may wait for it
            time.sleep(0.1)
        assert cls.proc is not None and cls.bag_dir is not None
        try:
            rc = cls.proc.wait(max(timeout - (time.monotonic() - cls.started), 1.0))
        except subprocess.TimeoutExpired:
            cls.proc.kill()
            rc = cls.proc.wait()
        return (rc, (cls.bag_dir / "campaign.stdout").read_text(), (cls.bag_dir / "campaign.stderr").read_text(),
                cls.bag_dir)

    @classmethod
    def clean(cls) -> None:
        _kill_and_remove(cls.proc, cls.bag_dir)


class ColconBuild:
    """`colcon build` of both packages into a temporary workspace, started at collection (or when the background
    campaign has ended) and awaited by test_colcon (it takes about a minute; other tests run meanwhile)."""

    proc: subprocess.Popen[str] | None = None
    workspace: Path | None = None
    log: Path | None = None

    @classmethod
    def start(cls) -> None:
        import shutil
        import tempfile

        if cls.proc is not None or shutil.which("colcon", path=str(VENV_BIN)) is None:
            return  # test_colcon says what is missing
        ws = Path(tempfile.mkdtemp(prefix="hexapod_colcon_ws_"))
        venv = VENV_BIN.parent
        # one core, one compiler job (colcon-cmake gives ninja -j and -l of the cores it may use), the lowest
        # priority: the build runs on what the node tests leave idle. At normal priority with a job per core and
        # two more, it held LinuxCNC's bridge off for 300 ms and more: its tests failed on stream underruns and
        # a late FAULT while the build ran
        env = dict(os.environ, PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}", AMENT_PREFIX_PATH=str(venv),
                   CMAKE_PREFIX_PATH=str(venv))
        env.pop("MAKEFLAGS", None)
        one_core = ["taskset", "-c", str(max(os.sched_getaffinity(0)))] if shutil.which("taskset") else []
        cmd = [*one_core, "nice", "-n", "19", str(VENV_BIN / "colcon"), "--log-base", str(ws / "log"), "build",
               "--executor", "sequential", "--paths", str(ROOT), str(ROOT / "msg_defs"),
               "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
               "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF", "-G", "Ninja"]
        cls.workspace, cls.log = ws, ws / "colcon_build.log"
        cls.proc = subprocess.Popen(cmd, cwd=ws, env=env, stdout=open(cls.log, "w"), stderr=subprocess.STDOUT,
                                    text=True)

    @classmethod
    def clean(cls) -> None:
        _kill_and_remove(cls.proc, cls.workspace)

    @classmethod
    def install_space(cls, timeout: float = 300.0) -> Path:
        if cls.proc is None:
            cls.start()
        if cls.proc is None or cls.workspace is None or cls.log is None:
            pytest.fail("colcon is not in the venv: make setup installs it (requirements.txt)")
        rc = cls.proc.wait(timeout)
        assert rc == 0, cls.log.read_text()[-6000:]
        return cls.workspace / "install"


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


class _GlobalSpin:
    """spin_once of a node that is in no executor (the session's plain client node)."""

    def __init__(self, node: Any) -> None:
        self.node = node

    def spin_once(self, timeout_sec: float) -> None:
        import rclpy

        rclpy.spin_once(self.node, timeout_sec=timeout_sec)


def call_service(node: Any, cli: Any, req: Any, timeout: float = 10.0, *, idempotent: bool = True) -> Any:
    """Call a service the way the production clients do (hexapod_ros.nodes.common.call_service: wait
    until matched both ways; an idempotent request that gets no answer is sent again, at most twice,
    counted; any other request is sent once). The session fails past MAX_RETRIES retries in all."""
    from hexapod_ros.core.errors import ServiceUnanswered
    from hexapod_ros.nodes.common import call_service as production_call

    try:
        return production_call(node, _GlobalSpin(node), cli, req, timeout, idempotent=idempotent, wait=20.0,
                               answer_timeout=timeout)
    except ServiceUnanswered as exc:
        raise AssertionError(str(exc)) from None


MAX_RETRIES = 3  # in the whole session: a few lost answers right after discovery are DDS; more is a bug


@pytest.fixture(scope="session", autouse=True)
def _retries_are_counted() -> Iterator[None]:
    from hexapod_ros.nodes.common import CALL_STATS

    yield
    print(f"\nservice calls: {CALL_STATS.calls}, sent again: {CALL_STATS.retries}" +
          "".join(f"\n  {line}" for line in CALL_STATS.log))
    assert CALL_STATS.retries <= MAX_RETRIES, CALL_STATS.log


def wait_for(pred, timeout: float, step: float = 0.05) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return False


def rz_ry_rx(a: float, b: float, c: float) -> np.ndarray:
    """R = Rz(c) Ry(b) Rx(a), rad, composed from elementary rotations: the test oracle of the roll, pitch, yaw
    (ISO 9283's a, b, c about x, y, z; genhexkins' A, B, C)."""
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx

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

# One DDS domain per test session, traffic kept on this host (README "Tests"). Under pytest-xdist (`make test` runs
# `pytest -n 2`) each worker inherits the controller's domain and moves 22 on: the two workers, the background
# campaign (+45) and the cells test_node_cell starts on another domain (+50, mod 101) never share one.
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
#: this process's xdist worker ("gw0", "gw1"), or None when pytest runs in one process
WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if WORKER is not None:
    os.environ["ROS_DOMAIN_ID"] = str((int(os.environ["ROS_DOMAIN_ID"]) - 10 + 22 * int(WORKER[2:])) % 90 + 10)
#: the process that runs the session's background jobs (the campaign, the colcon build): the only one, or gw0
OWNER = WORKER in (None, "gw0")

# A test that starts nodes as processes and talks DDS carries the marker `node` (its module's
# `pytestmark = pytest.mark.node`, or its own decorator; `make test-fast` skips them); every other test is
# `core`. test_layout.py fails for a test that starts nodes without the marker (node_marking.py).


def pytest_configure(config: pytest.Config) -> None:
    if "HEXAPOD_TEST_SESSION" not in os.environ:  # the controller (or the one process): the workers inherit it
        import tempfile

        os.environ["HEXAPOD_TEST_SESSION"] = tempfile.mkdtemp(prefix="hexapod_test_session_")
        config.add_cleanup(lambda: __import__("shutil").rmtree(os.environ.pop("HEXAPOD_TEST_SESSION"),
                                                                ignore_errors=True))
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
        items.sort(key=lambda it: (it.get_closest_marker("node") is not None, exclusive(it),
                                   "campaign" in getattr(it, "fixturenames", ()) or "test_colcon.py" in it.nodeid))
        campaign = any("test_campaign.py" in it.nodeid for it in items)
        colcon = any("test_colcon.py" in it.nodeid for it in items)
        background = campaign and sum(it.get_closest_marker("core") is not None for it in items) >= 50
        for it in items:  # under xdist (--dist loadgroup) each group runs on one worker, in this order
            it.add_marker(pytest.mark.xdist_group(_group(it, core_together=background)))
        if background:
            # the campaign first, during the core tests (it moves the cell: it must not wait behind the build),
            # the colcon build when it has ended (test_colcon runs last with the campaign's tests)
            BackgroundCampaign.start_after(None, then=ColconBuild.start if colcon else None)
        elif colcon:
            ColconBuild.start()

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
        """Under xdist, a node test runs while the other worker runs another (MachineShare.shared); an exclusive
        one alone, from its first test to its module's cells stopped (MachineShare.exclusive)."""
        if WORKER is None or item.get_closest_marker("node") is None:
            yield
            return
        if exclusive(item):
            MachineShare.exclusive(item.nodeid)
            try:
                yield
            finally:
                if nextitem is None or not exclusive(nextitem):
                    MachineShare.release()
        else:
            MachineShare.shared(item.nodeid)
            try:
                yield
            finally:
                MachineShare.release()

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        if WORKER is not None and OWNER:  # another worker may still wait for them: their results are the session's
            BackgroundCampaign.result()
            ColconBuild.wait(600.0)
        ColconBuild.clean()
        BackgroundCampaign.clean()


def exclusive(item: pytest.Item) -> bool:
    """A node test that must have the machine to itself (under xdist): LinuxCNC's (its bridge and its stream run on
    this machine's clock: another cell starting on the other core held it off past its stream lead) and those that
    put a designed load on it (busy_core, and the campaign fixture when it runs the campaign itself: one core busy,
    and no more)."""
    fixtures = getattr(item, "fixturenames", ())
    return item.get_closest_marker("node") is not None and (
        runs_linuxcnc(item) or "busy_core" in fixtures or "campaign" in fixtures)


def runs_linuxcnc(item: pytest.Item) -> bool:
    """A test that starts LinuxCNC: on the linuxcnc driver (its parameter), in test_linuxcnc_machine, or the
    LinuxCNC driver's own (a test of LinuxCNC's faults on the simulated driver only skips)."""
    nodeid = item.nodeid.lower()
    return "[linuxcnc" in nodeid or "test_linuxcnc_machine.py" in nodeid or "linuxcnc_driver" in nodeid


def _group(item: pytest.Item, core_together: bool) -> str:
    """The xdist group: with the background campaign, the core tests in one (one worker, one core: the campaign's
    designed load); the LinuxCNC tests in one (LinuxCNC is one per machine; their cells are shared within each
    module); every other test with its module (its module's fixtures)."""
    if item.get_closest_marker("node") is None and core_together:
        return "core"
    if runs_linuxcnc(item):
        return "linuxcnc"
    return item.nodeid.split("::")[0]


def session_dir(name: str) -> Path:
    """A directory of this test session shared by its xdist workers (HEXAPOD_TEST_SESSION, made by the controller)."""
    d = Path(os.environ["HEXAPOD_TEST_SESSION"]) / name
    d.mkdir(parents=True, exist_ok=True)
    return d


class MachineShare:
    """Who runs on the machine now, across xdist workers: an flock on the session's machine.lock, shared by every
    node test, exclusive for `exclusive` tests and for the background campaign while it runs (it moves a cell under
    the core tests' one busy core: nothing else). A retry-free wait: a test waits as long as the holder needs."""

    fd: int | None = None
    mode: str = ""

    @classmethod
    def _take(cls, mode: str, what: str) -> None:
        import fcntl

        if cls.mode == mode:
            return
        cls.release()
        cls.fd = os.open(session_dir("locks") / "machine.lock", os.O_RDWR | os.O_CREAT, 0o600)
        t0 = time.monotonic()
        fcntl.flock(cls.fd, fcntl.LOCK_EX if mode == "exclusive" else fcntl.LOCK_SH)
        cls.mode = mode
        waited = time.monotonic() - t0
        if waited > 1.0:
            print(f"\n{what}: waited {waited:.1f} s for the machine ({mode})", file=sys.stderr)

    @classmethod
    def shared(cls, what: str) -> None:
        cls._take("shared", what)

    @classmethod
    def exclusive(cls, what: str) -> None:
        cls._take("exclusive", what)

    @classmethod
    def release(cls) -> None:
        if cls.fd is not None:
            os.close(cls.fd)  # closing the descriptor releases its lock
        cls.fd, cls.mode = None, ""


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


def _write_rc(directory: Path, rc: int) -> None:
    (directory / "rc.tmp").write_text(str(rc))
    (directory / "rc.tmp").rename(directory / "rc")  # whole or absent: another worker polls for it


def _read_rc(directory: Path, timeout: float) -> int | None:
    """The exit status a background job of the session wrote (in another worker too), waited for up to timeout s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if (directory / "rc").is_file():
            return int((directory / "rc").read_text())
        time.sleep(0.2)
    return None


class BackgroundCampaign:
    """test_campaign's recorded campaign, run during the core tests when the session has them.

    It moves the simulated cell for about 70 s of wall time at under half a core: in the node phase it
    was the slowest tenth of the suite. Started after the colcon build (never three loads at once), it
    runs while pytest keeps one core 100 % busy with the core tests: the same load the busy_core fixture
    puts on a campaign run in the module itself. It has a DDS domain of its own, so nothing of it is
    seen by a node test that starts before it ends (a slower machine). Under xdist the owner worker (gw0) runs it,
    holding the machine (MachineShare) so that only the core tests run beside it, and any worker reads its result
    from the session directory."""

    thread: Any = None
    proc: subprocess.Popen[str] | None = None
    bag_dir: Path | None = None
    started: float = 0.0
    expected: bool = False

    @staticmethod
    def domain() -> str:
        return str((int(os.environ["ROS_DOMAIN_ID"]) - 10 + 45) % 90 + 10)

    @classmethod
    def start_after(cls, first: subprocess.Popen[str] | None, then: Any = None) -> None:
        import threading

        if cls.expected:
            return
        cls.expected, cls.bag_dir, cls.started = True, session_dir("campaign"), time.monotonic()
        if not OWNER:
            return
        hold = None
        if WORKER is not None:  # the machine to the campaign and the core tests until it ends
            import fcntl

            hold = os.open(session_dir("locks") / "machine.lock", os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(hold, fcntl.LOCK_EX)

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
            rc = cls.proc.wait()
            _write_rc(cls.bag_dir, rc)
            if hold is not None:
                os.close(hold)
            if then is not None:
                then()

        cls.thread = threading.Thread(target=run, name="background-campaign", daemon=True)
        cls.thread.start()

    @classmethod
    def result(cls, timeout: float = 400.0) -> tuple[int, str, str, Path] | None:
        """(exit code, stdout, stderr, bag directory) of the background campaign, or None if the session
        did not start one."""
        if not cls.expected:
            return None
        assert cls.bag_dir is not None
        rc = _read_rc(cls.bag_dir, max(timeout - (time.monotonic() - cls.started), 1.0))
        if rc is None:
            if cls.proc is not None:
                cls.proc.kill()
            rc = -9
        return (rc, (cls.bag_dir / "campaign.stdout").read_text(), (cls.bag_dir / "campaign.stderr").read_text(),
                cls.bag_dir)

    @classmethod
    def clean(cls) -> None:
        _kill_and_remove(cls.proc, None)  # the directory goes with the session's (another worker may read it)


class ColconBuild:
    """`colcon build` of both packages into the session's workspace, started at collection (or when the background
    campaign has ended) by the owner process and awaited by test_colcon in any worker (it takes about a minute;
    other tests run meanwhile)."""

    proc: subprocess.Popen[str] | None = None
    workspace: Path | None = None
    log: Path | None = None
    expected: bool = False

    @classmethod
    def start(cls) -> None:
        import shutil
        import threading

        if cls.expected or shutil.which("colcon", path=str(VENV_BIN)) is None:
            return  # test_colcon says what is missing
        cls.expected = True
        ws = session_dir("colcon")
        cls.workspace, cls.log = ws, ws / "colcon_build.log"
        if not OWNER:
            return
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
        proc = cls.proc = subprocess.Popen(cmd, cwd=ws, env=env, stdout=open(cls.log, "w"), stderr=subprocess.STDOUT,
                                           text=True)
        threading.Thread(target=lambda: _write_rc(ws, proc.wait()), name="colcon-build", daemon=True).start()

    @classmethod
    def wait(cls, timeout: float) -> None:
        if cls.proc is not None:
            with __import__("contextlib").suppress(subprocess.TimeoutExpired):
                cls.proc.wait(timeout)

    @classmethod
    def clean(cls) -> None:
        _kill_and_remove(cls.proc, None)

    @classmethod
    def install_space(cls, timeout: float = 300.0) -> Path:
        if not cls.expected:
            cls.start()
        if not cls.expected or cls.workspace is None or cls.log is None:
            pytest.fail("colcon is not in the venv: make setup installs it (requirements.txt)")
        rc = _read_rc(cls.workspace, timeout)
        assert rc == 0, (cls.log.read_text()[-6000:] if cls.log.is_file() else f"colcon build: no result in {timeout} s")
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

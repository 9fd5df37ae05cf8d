"""`hexapod cell`: the simulated cell's nodes as separate processes, like a launch file.

Starts kinematics_server, workspace_guard, trajectory_planner and joint_driver_sim, each with
`--ros-args --params-file <cell config>` (every node reads its own section of one file), shows
their state once a second (driver state and servo rate, guard forwarding, planner action), and on
Ctrl-C (SIGINT) or SIGTERM stops them all: SIGINT to each, then SIGTERM and SIGKILL to any that
does not exit within its grace time. If a node dies on its own, the cell says which and why (the
tail of its log) and shuts the rest down, exit status 1.

The same cell on a ROS 2 install, one terminal per node:
    ros2 run hexapod_ros <node> --ros-args --params-file <share>/hexapod_ros/config/cell.yaml
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from hexapod_ros import names
from hexapod_ros.nodes.common import Lane, await_future, service_qos, wait_until_matched
from hexapod_ros.resources import config_dir

CELL_NODES = ("kinematics_server", "workspace_guard", "joint_driver_sim", "trajectory_planner")
#: every node executable of the project (a cell may run any of them)
ALL_NODES = (*CELL_NODES, "tracker_ingester", "calibration", "recorder", "operator_console", "joint_driver_linuxcnc")
#: the cell's joint driver per controller (`--controller`): the simulated drives, or LinuxCNC's
DRIVER_NODES = {"sim": "joint_driver_sim", "linuxcnc": "joint_driver_linuxcnc"}
CONTROLLERS = tuple(DRIVER_NODES)


def with_controller(nodes: tuple[str, ...], extra: dict[str, list[str]], controller: str
                    ) -> tuple[tuple[str, ...], dict[str, list[str]]]:
    """The nodes and their extra arguments with the driver of `controller` in place of joint_driver_sim."""
    from hexapod_ros.core.errors import RequestError

    if controller not in DRIVER_NODES:
        raise RequestError(f"--controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    driver = DRIVER_NODES[controller]
    if driver == "joint_driver_sim":
        return nodes, extra
    out = dict(extra)
    if "joint_driver_sim" in out:
        out[driver] = out.pop("joint_driver_sim") + out.get(driver, [])
    return tuple(driver if n == "joint_driver_sim" else n for n in nodes), out


def parse_nodes(text: str) -> tuple[str, ...]:
    """'--nodes a,b': the named nodes, in the order given; '' = the cell's four."""
    from hexapod_ros.core.errors import RequestError

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in ALL_NODES]
    if bad or len(set(names)) != len(names):
        raise RequestError(f"--nodes: {', '.join(bad) or 'a node named twice'} (known: {', '.join(ALL_NODES)})")
    return names or CELL_NODES


def node_command(name: str) -> list[str]:
    """The node executable next to this interpreter (the venv), else `python -m`."""
    cand = Path(sys.executable).parent / name
    return [str(cand)] if cand.exists() else [sys.executable, "-m", f"hexapod_ros.nodes.{name}"]


@dataclass
class CellProcess:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes] = field(repr=False)

    def tail(self, lines: int = 8) -> str:
        if not self.log.closed:
            self.log.flush()
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


def scope_discovery(prog: str) -> str:
    """DDS discovery of this command and every node it starts: this machine only (LOCALHOST) unless the
    user has set ROS_AUTOMATIC_DISCOVERY_RANGE (Jazzy's own default is SUBNET: anyone on the local network
    with the same ROS_DOMAIN_ID could enable the drives and send goals). Said once on stderr."""
    rng = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    if not rng:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = rng = "LOCALHOST"
        line = (f"{prog}: DDS discovery on this machine only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); for nodes on "
                "two hosts set ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (see docs/safety.md, Who can move the cell)")
    else:
        line = f"{prog}: DDS discovery range {rng} (ROS_AUTOMATIC_DISCOVERY_RANGE, as set)"
    print(line, file=sys.stderr, flush=True)
    return rng


def normalise_namespace(namespace: str) -> str:
    """'' or '/' = the root namespace; 'cell_a' -> '/cell_a'. A name ROS refuses is refused here."""
    import re

    from hexapod_ros.core.errors import ConfigurationError

    ns = "/" + namespace.strip().strip("/")
    if ns != "/" and not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", ns):
        raise ConfigurationError(f"namespace '{namespace}' is not a ROS namespace (letters, digits, _ and /)")
    return ns


class Cell:
    """The cell's processes. Use as a context manager: leaving it stops every node.

    namespace: every node of the cell runs in it (`-r __ns:=/cell_a`), and with it every topic,
    service and action name (`/cell_a/hexapod/joint_states`); '' = the root namespace."""

    def __init__(self, config: Path | None = None, log_dir: Path | None = None, nodes: tuple[str, ...] = CELL_NODES,
                 env: dict[str, str] | None = None, extra_args: dict[str, list[str]] | None = None,
                 namespace: str = "", controller: str = "sim", linuxcnc_wait: float = 0.0) -> None:
        """controller 'linuxcnc': the driver is joint_driver_linuxcnc, and the cell starts LinuxCNC with the
        driver configuration (in <log_dir>/linuxcnc) before its nodes, starts it again when a part of it is lost,
        and stops it after them. linuxcnc_wait: s to wait for another run's LinuxCNC to end (0: refuse at once)."""
        self.config = Path(config) if config else config_dir() / "cell.yaml"
        if not self.config.is_file():
            raise FileNotFoundError(f"cell config '{self.config}' not found")
        self.log_dir = Path(log_dir) if log_dir else Path(os.environ.get("HEXAPOD_LOG_DIR", "log")) / time.strftime(
            "cell-%Y%m%d-%H%M%S")
        self.nodes = nodes
        self.env = dict(env or os.environ)
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # see scope_discovery
        self.controller = controller
        self.nodes, self.extra = with_controller(nodes, extra_args or {}, controller)
        self.namespace = normalise_namespace(namespace)
        self.procs: list[CellProcess] = []
        self.linuxcnc: Any = None
        self.linuxcnc_wait = linuxcnc_wait
        self.linuxcnc_events: list[str] = []  # what the LinuxCNC supervisor did (lost, restarted)
        self._stopping = threading.Event()
        self._supervisor: threading.Thread | None = None

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.controller == "linuxcnc" and "joint_driver_linuxcnc" in self.nodes:
            self._start_linuxcnc()
            self._supervisor = threading.Thread(target=self._supervise_linuxcnc, name="linuxcnc-supervisor",
                                                daemon=True)
            self._supervisor.start()
        for name in self.nodes:
            path = self.log_dir / f"{name}.log"
            log = open(path, "wb")
            argv = [*node_command(name), "--ros-args", "--params-file", str(self.config), *self.extra.get(name, [])]
            if self.namespace != "/":
                argv += ["-r", f"__ns:={self.namespace}"]
            proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env)
            self.procs.append(CellProcess(name, proc, path, log))

    def _start_linuxcnc(self, start_lengths: list[float] | None = None) -> None:
        """LinuxCNC with the driver configuration over the nominal geometry's stroke, simulated drives powering
        up at `start_lengths` (6, m; None: mid-stroke), its stream guard stopping at the cell's leg acceleration
        (the planner's leg_acceleration in the cell parameters file)."""
        import numpy as np

        from hexapod_ros.core.controller.linuxcnc_driver_config import DriverLimits, linuxcnc_driver_config
        from hexapod_ros.core.model.geometry import load_geometry
        from hexapod_ros.linuxcnc.process import LinuxCnc

        out = self.log_dir / "linuxcnc"
        limits = DriverLimits(stall_deceleration=planner_leg_acceleration(self.config))
        start = None if start_lengths is None else np.asarray(start_lengths, dtype=np.float64)
        ini = linuxcnc_driver_config(load_geometry(config_dir() / "moog_5000e.yaml"), limits,
                                     start_lengths=start).write(out)
        self.linuxcnc = LinuxCnc(ini, out, lock_timeout=self.linuxcnc_wait)
        self.linuxcnc.start()

    def _supervise_linuxcnc(self) -> None:
        """While the cell runs: LinuxCNC watched every 0.2 s; when a part of it is lost (a process died), and once
        the driver has left its HAL (it declares the FAULT itself), LinuxCNC is started again with the simulated
        drives where the legs stood. The driver stays FAULT until its next enable connects to the new one."""
        from hexapod_ros.core.errors import HexapodError

        last: list[float] = []
        while not self._stopping.wait(0.2):
            lc = self.linuxcnc
            if lc is None:
                continue
            lost = lc.lost()
            if not lost:
                last = lc.drive_positions() or last
                continue
            print(f"hexapod cell: LinuxCNC lost: {lost}; starting it again (the driver stays FAULT until enabled)",
                  file=sys.stderr, flush=True)
            self.linuxcnc_events.append(f"lost: {lost}")
            released = driver_lock_free(5.0, self._stopping)
            last = legs_at_rest(lc, self._stopping) or last  # a stop the stream guard is making ends first
            if self._stopping.is_set():
                return
            try:
                lc.stop()
                self._start_linuxcnc(last or None)
            except HexapodError as exc:
                self.linuxcnc = None
                print(f"hexapod cell: LinuxCNC did not start again: {exc}", file=sys.stderr, flush=True)
                self.linuxcnc_events.append(f"not restarted: {exc}")
                return
            self.linuxcnc_events.append("restarted" + ("" if released else " (the driver had not left its HAL)"))
            print("hexapod cell: LinuxCNC is running again: enable the drives to go on", file=sys.stderr, flush=True)

    def dead(self) -> list[CellProcess]:
        return [p for p in self.procs if p.proc.poll() is not None]

    def stop(self, grace: float = 8.0) -> dict[str, int]:
        """SIGINT every node (the driver first stops its legs), then escalate. Returns exit codes."""
        self._stopping.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=10.0)
            self._supervisor = None
        for p in reversed(self.procs):
            if p.proc.poll() is None:
                p.proc.send_signal(signal.SIGINT)
        codes: dict[str, int] = {}
        deadline = time.monotonic() + grace
        for p in self.procs:
            try:
                p.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.proc.terminate()
                try:
                    p.proc.wait(2.0)
                except subprocess.TimeoutExpired:
                    p.proc.kill()
                    p.proc.wait()
            codes[p.name] = int(p.proc.returncode)
            p.log.close()
        if self.linuxcnc is not None:  # after the driver: LinuxCNC's shutdown signals every HAL component's process
            self.linuxcnc.stop()
            self.linuxcnc = None
        return codes

    def __enter__(self) -> Cell:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def planner_leg_acceleration(config: Path) -> float:
    """The planner's leg_acceleration (m/s^2) in a cell parameters file (0.5, the default, if it has none)."""
    import yaml

    try:
        data = yaml.safe_load(config.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return 0.5
    for key, value in data.items() if isinstance(data, dict) else ():
        if str(key).rsplit("/", 1)[-1] == "trajectory_planner" and isinstance(value, dict):
            v = (value.get("ros__parameters") or {}).get("leg_acceleration")
            if isinstance(v, (int, float)) and v > 0:
                return float(v)
    return 0.5


def legs_at_rest(lc: Any, stop: threading.Event, timeout: float = 5.0) -> list[float]:
    """The drives' positions once they no longer change (a stop LinuxCNC's stream guard is making has ended, or
    the servo thread is gone), m; [] when HAL does not answer. Waits at most `timeout` s."""
    last: list[float] = lc.drive_positions()
    end = time.monotonic() + timeout
    while last and time.monotonic() < end and not stop.wait(0.05):
        now: list[float] = lc.drive_positions()
        if not now or max(abs(a - b) for a, b in zip(now, last, strict=True)) < 1e-9:
            return now or last
        last = now
    return last


def driver_lock_free(timeout: float, stop: threading.Event) -> bool:
    """Wait until no joint_driver_linuxcnc holds its link to LinuxCNC (the driver lock is free): True, or False
    after `timeout` s."""
    import fcntl

    from hexapod_ros.linuxcnc.connection import DRIVER_LOCK

    end = time.monotonic() + timeout
    while True:
        try:
            with open(DRIVER_LOCK, "a+", encoding="utf-8") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                fcntl.flock(fh, fcntl.LOCK_UN)
            return True
        except BlockingIOError:
            if time.monotonic() > end or stop.wait(0.05):
                return False


class CellMonitor:
    """Subscribes to the nodes' state topics; `line()` is one status line."""

    def __init__(self, namespace: str = "/") -> None:
        import rclpy
        import rclpy.utilities
        from hexapod_interfaces.msg import DriverState, SafetyState
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        if not rclpy.utilities.ok():
            rclpy.init()
        self._lane = Lane(f"hexapod_cell_monitor_{os.getpid()}", namespace, "single")
        self.node = self._lane.node
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.driver: Any = None
        self.guard: Any = None
        self.node.create_subscription(DriverState, names.DRIVER_STATE, self._on_driver, latched)
        self.node.create_subscription(SafetyState, names.SAFETY_STATE, self._on_guard, latched)
        self._lane.start()

    def _on_driver(self, msg: Any) -> None:
        self.driver = msg

    def _on_guard(self, msg: Any) -> None:
        self.guard = msg

    def line(self) -> str:
        d, g = self.driver, self.guard
        if d is None:
            drv = "driver: (waiting)"
        else:
            drv = (f"driver: {d.state_name} ({d.lifecycle_state}), servo {d.servo_rate:.0f} Hz, jitter p99 "
                   f"{d.servo_period_jitter_p99 * 1e3:.2f} ms, tracking {max(abs(v) for v in d.tracking_error) * 1e3:.3f} mm"
                   + (f", FAULT: {d.fault}" if d.fault else ""))
        gd = "guard: (waiting)" if g is None else ("guard: forwarding" if g.forwarding else f"guard: STOPPED ({g.reason})")
        return f"{drv} | {gd}"

    def close(self) -> None:
        import rclpy.utilities

        self._lane.close()
        rclpy.utilities.try_shutdown()


def as_built_args(as_built: str) -> dict[str, list[str]]:
    """`--as-built FILE`: the simulated machine of the user's choice, checked here (a refusal names the
    file and the field) and handed to joint_driver_sim. {} for the default machine."""
    if not as_built:
        return {}
    from hexapod_ros.core.model.as_built import load_as_built

    path = Path(as_built).resolve()
    load_as_built(path, geometry_dir=config_dir())  # GeometryError with the reason
    return {"joint_driver_sim": ["-p", f"as_built_file:={path}"]}


def with_console(nodes: tuple[str, ...], console: bool) -> tuple[str, ...]:
    """`--console`: the operator console too (once)."""
    return (*nodes, "operator_console") if console and "operator_console" not in nodes else nodes


def console_url(cell: Cell, timeout: float = 20.0) -> str:
    """The console's address, as its log says it once it serves ('' if it does not within timeout)."""
    import re

    proc = next((p for p in cell.procs if p.name == "operator_console"), None)
    end = time.monotonic() + timeout
    while proc is not None and time.monotonic() < end and proc.proc.poll() is None:
        m = re.search(r"serving on (http://\S+)", proc.tail(40))
        if m:
            return m.group(1)
        time.sleep(0.1)
    return ""


def console_token(cell: Cell) -> str:
    """The token of a console bound off loopback, read from the 0600 file its log names ('' if none)."""
    import re

    proc = next((p for p in cell.procs if p.name == "operator_console"), None)
    m = re.search(r"commands need the token: in (\S+), mode 0600", proc.tail(40)) if proc is not None else None
    if m is None:
        return ""
    from hexapod_ros.core.config_file import read_private_text
    from hexapod_ros.core.errors import HexapodError

    try:
        return read_private_text(m.group(1), "token_file")
    except HexapodError:  # the file went away or was opened to others: the console's log names it
        return ""


def run_cell(config: str | None = None, enable: bool = False, status_period: float = 1.0,
             duration: float = 0.0, as_built: str = "", namespace: str = "", nodes: str = "",
             console: bool = False, controller: str = "sim", wait_for_linuxcnc: float = 0.0,
             tracker: str = "simulated", tracker_address: str = "") -> int:
    """The `hexapod cell` command. duration > 0 stops after that many seconds (for scripts). Exit status: 0
    stopped by Ctrl-C, SIGTERM or the duration; 1 a node died; 2 refused (a bad option, LinuxCNC in use); 130
    interrupted while starting."""
    import math

    from hexapod_ros.core.errors import HexapodError, RequestError

    scope_discovery("hexapod cell")
    try:
        if not (math.isfinite(wait_for_linuxcnc) and wait_for_linuxcnc >= 0):
            raise RequestError(f"--wait-for-linuxcnc must be a number of seconds >= 0, got {wait_for_linuxcnc}")
        cell = Cell(Path(config) if config else None,
                    extra_args=merge_args(as_built_args(as_built), tracker_args(tracker, tracker_address)),
                    namespace=namespace,
                    nodes=with_console(parse_nodes(nodes), console), controller=controller,
                    linuxcnc_wait=wait_for_linuxcnc)
    except (FileNotFoundError, HexapodError) as exc:
        print(f"hexapod cell: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        # the first Ctrl-C (or SIGTERM) ends whatever the cell is doing, at every stage: waiting for LinuxCNC,
        # starting nodes, running; the clean-up that follows ignores a second one
        stop.set()
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise KeyboardInterrupt

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    monitor = None
    code = 0
    started = False
    try:
        try:
            cell.start()
        except HexapodError as exc:
            print(f"hexapod cell: {exc}", file=sys.stderr)
            return 2
        started = True
        where = f" in namespace {cell.namespace}" if cell.namespace != "/" else ""
        print(f"hexapod cell: started {', '.join(cell.nodes)}{where} (config {cell.config}; logs in {cell.log_dir}). "
              "Ctrl-C stops all.", flush=True)
        if "operator_console" in cell.nodes:
            url = console_url(cell)
            print(f"hexapod cell: operator console at {url}" if url else
                  "hexapod cell: the operator console did not start (see its log)", flush=True)
            token = console_token(cell) if url else ""
            if token:  # shown once, on this terminal only (never in a log or on the bus)
                print(f"hexapod cell: commands off loopback need the token: {url}?token={token}", file=sys.stderr,
                      flush=True)
        monitor = CellMonitor(cell.namespace)
        t_end = time.monotonic() + duration if duration > 0 else float("inf")
        enabled = not enable
        while not stop.is_set() and time.monotonic() < t_end:
            dead = cell.dead()
            if dead:
                for p in dead:
                    print(f"hexapod cell: {p.name} exited with status {p.proc.returncode}; its log ends:\n{p.tail()}",
                          file=sys.stderr)
                code = 1
                break
            if not enabled and monitor.driver is not None and monitor.driver.lifecycle_state == "active":
                enabled = _enable_driver(monitor.node)
            print(monitor.line(), flush=True)
            stop.wait(status_period)
    except KeyboardInterrupt:
        if not started:
            print("hexapod cell: interrupted while starting: stopping what had started", file=sys.stderr, flush=True)
            code = 130
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if monitor is not None:
            monitor.close()
        codes = cell.stop()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        bad = {k: v for k, v in codes.items() if v not in (0, -signal.SIGINT, 130)}
        if started or codes:
            print("hexapod cell: all nodes stopped" + (f" (non-zero exits: {bad})" if bad else ""), flush=True)
    return code


def _enable_driver(node: Any) -> bool:
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, names.DRIVER_ENABLE, qos_profile=service_qos())
    if not wait_until_matched(node, client, 2.0):
        return False
    fut = client.call_async(Trigger.Request())
    await_future(fut, 3.0)  # the monitor's lane spins the node
    ok = bool(fut.done() and fut.result() is not None and fut.result().success)
    print(f"hexapod cell: enable drives: {fut.result().message if fut.done() and fut.result() else 'no answer'}",
          flush=True)
    return ok


def register(sub: Any) -> None:
    cell = sub.add_parser("cell", help="start the simulated cell's nodes (like a launch file); Ctrl-C stops all")
    cell.add_argument("--config", default=None, help="cell parameters file (default: config/cell.yaml)")
    cell.add_argument("--enable", action="store_true", help="enable the drives once the driver is active")
    cell.add_argument("--nodes", default="", help="comma-separated nodes to start (default: the cell's four); "
                      "a cell spread over two machines runs part of them on each")
    cell.add_argument("--namespace", default="", help="run every node (and every name) in this ROS namespace "
                      "(default: the root namespace)")
    cell.add_argument("--console", action="store_true", help="start the operator console too (a web page on "
                      "127.0.0.1:8080 by default; its address is printed)")
    cell.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (default: run until Ctrl-C)")
    cell.add_argument("--as-built", metavar="FILE", default="",
                      help="the simulated machine (format of config/as_built_sim.yaml; default: that file)")
    cell.add_argument("--controller", choices=CONTROLLERS, default="sim",
                      help="the joint driver: sim (simulated drives, default) or linuxcnc (LinuxCNC started with "
                           "the driver configuration, its simulated drives on the as-built machine)")
    add_linuxcnc_wait(cell)
    add_tracker_options(cell)
    cell.set_defaults(run=lambda a: run_cell(a.config, enable=a.enable, duration=a.duration, as_built=a.as_built,
                                                   namespace=a.namespace, nodes=a.nodes, console=a.console,
                                                   controller=a.controller, wait_for_linuxcnc=a.wait_for_linuxcnc,
                                                   tracker=a.tracker, tracker_address=a.tracker_address))


TRACKERS = ("simulated", "t2sa", "stream", "operator")


def add_tracker_options(parser: Any) -> None:
    """`--tracker` and `--tracker-address` of every command that starts the tracker ingester."""
    parser.add_argument("--tracker", choices=TRACKERS, default="simulated",
                        help="the tracker the calibration measures with: simulated (default), t2sa (SpatialAnalyzer's "
                             "T2SA interface at --tracker-address), stream (an adapter connecting to the ingester's "
                             "stream port, --tracker-address 127.0.0.1:PORT), operator (measured by hand, imported)")
    parser.add_argument("--tracker-address", default="", metavar="HOST:PORT",
                        help="t2sa: SA's T2SA interface; stream: where the ingester listens (the host must be local)")


def tracker_args(tracker: str, address: str) -> dict[str, list[str]]:
    """The node parameters of a `--tracker` choice (tracker_ingester's source, the calibration's request timeout)."""
    from hexapod_ros.core.errors import ConfigurationError
    from hexapod_ros.tracker.t2sa_client import parse_address

    if tracker not in TRACKERS:
        raise ConfigurationError(f"--tracker '{tracker}': one of {', '.join(TRACKERS)}")
    if tracker == "simulated":
        if address:
            raise ConfigurationError("--tracker-address is for --tracker t2sa or stream")
        return {}
    ing = ["-p", f"source:={tracker}"]
    cal: list[str] = []
    if tracker == "t2sa":
        if not address:
            raise ConfigurationError("--tracker t2sa needs --tracker-address HOST:PORT (SA's T2SA interface)")
        parse_address(address, "--tracker-address")
        ing += ["-p", f"t2sa_address:={address}"]
    elif tracker == "stream":
        if address:
            host, port = parse_address(address, "--tracker-address")
            if host not in ("127.0.0.1", "localhost"):
                raise ConfigurationError(f"--tracker-address {address}: the stream source listens on 127.0.0.1 only")
            ing += ["-p", f"stream_port:={port}"]
    else:  # operator: a pose takes the technician minutes; the step waits as long
        if address:
            raise ConfigurationError("--tracker-address is for --tracker t2sa or stream")
        cal += ["-p", "measure_timeout:=1800.0", "-p", "tracker_wait:=30.0"]
    return {"tracker_ingester": ing, **({"calibration": cal} if cal else {})}


def merge_args(a: dict[str, list[str]], b: dict[str, list[str]]) -> dict[str, list[str]]:
    out = {k: list(v) for k, v in a.items()}
    for k, v in b.items():
        out[k] = [*out.get(k, []), *v]
    return out


def add_linuxcnc_wait(parser: Any) -> None:
    """`--wait-for-linuxcnc S` of every command that can start LinuxCNC."""
    parser.add_argument("--wait-for-linuxcnc", metavar="S", type=float, default=0.0,
                        help="with --controller linuxcnc: wait up to S seconds for another run's LinuxCNC to end (one "
                             "LinuxCNC runs on a machine; default 0: refuse at once, naming the run that has it)")

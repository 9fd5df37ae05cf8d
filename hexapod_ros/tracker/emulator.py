"""The tracker emulator's protocol side (no rclpy): a T2SA server, and a stream adapter, answering from a
`measure(target) -> point in the tracker frame (m) | None (unknown target)` callback, with faults on request.

Faults (`--fault KIND:FIRST[-LAST]`: the measurements numbered FIRST to LAST, counted from 1 over the
emulator's life, or `unknown:<target>` for every measurement of one target):

    beam-lost   ERR-305 (T2SA) / `@id ERR <target> beam lost` (stream)
    busy        ERR-201: the instrument is busy (T2SA; the stream has no busy: an error line)
    not-ready   ERR-338 (T2SA) / an error line
    unknown     ERR-306 (T2SA) / an error line
    silent      no reply at all
    garbage     a line that is not the protocol
    drop        the connection closed instead of the reply
"""

from __future__ import annotations

import datetime as dt
import re
import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.metrology import stream_protocol, t2sa
from hexapod_ros.core.types import FloatArray

FAULT_KINDS = ("beam-lost", "busy", "not-ready", "unknown", "silent", "garbage", "drop")
_SPEC = re.compile(r"^([a-z-]+):(?:(\d+)(?:-(\d+))?|([A-Za-z0-9_.;-]+))$")
Measure = Callable[[str], "FloatArray | None"]


class NotReady(Exception):
    """The emulated instrument cannot measure now (no ground truth yet): ERR-338."""


@dataclass
class FaultPlan:
    ranges: list[tuple[str, int, int]] = field(default_factory=list)  # (kind, first, last)
    targets: dict[str, str] = field(default_factory=dict)  # target -> kind, every time
    count: int = 0  # measurements served
    lock: threading.Lock = field(default_factory=threading.Lock)

    @staticmethod
    def parse(specs: list[str]) -> FaultPlan:
        plan = FaultPlan()
        for spec in specs:
            m = _SPEC.match(spec.strip())
            if m is None or m.group(1) not in FAULT_KINDS:
                raise ConfigurationError(f"--fault '{spec}': KIND:FIRST[-LAST] or KIND:<target>, KIND one of "
                                         f"{', '.join(FAULT_KINDS)}")
            if m.group(4):
                plan.targets[m.group(4)] = m.group(1)
            else:
                first = int(m.group(2))
                last = int(m.group(3) or first)
                if first < 1 or last < first:
                    raise ConfigurationError(f"--fault '{spec}': FIRST >= 1 and LAST >= FIRST")
                plan.ranges.append((m.group(1), first, last))
        return plan

    def next(self, target: str) -> str:
        """The fault of the next measurement (of `target`), or ''."""
        with self.lock:
            self.count += 1
            n = self.count
        if target in self.targets:
            return self.targets[target]
        return next((k for k, a, b in self.ranges if a <= n <= b), "")


def _stamp() -> tuple[str, str]:
    now = dt.datetime.now(dt.UTC)
    return now.strftime("%m/%d/%Y"), now.strftime("%H:%M:%S.%f")[:-3]


def received_lines(conn: socket.socket, stop: threading.Event) -> Iterator[str]:
    """The lines a peer sends (decoded, stripped) until it closes the connection, it fails, or `stop` is set
    (looked at every 0.5 s)."""
    conn.settimeout(0.5)
    buf = b""
    while not stop.is_set():
        try:
            data = conn.recv(65536)
        except TimeoutError:
            continue
        except OSError:
            return
        if not data:
            return
        buf += data
        while b"\n" in buf:
            line, _, buf = buf.partition(b"\n")
            yield line.decode("utf-8", "replace").strip()


class T2saServer:
    """T2SA on 127.0.0.1:`port` (0: any free port; `.port` then says which)."""

    def __init__(self, measure: Measure, faults: FaultPlan, port: int = 0, host: str = "127.0.0.1",
                 log: Callable[[str], None] = print, ready: Callable[[], bool] | None = None) -> None:
        """`ready()`: the instrument can measure now (`?STAT` answers ERR-338 until it can); None: always."""
        self._measure, self._faults, self._log, self._ready = measure, faults, log, ready
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind((host, port))
        self._srv.listen(4)
        self._srv.settimeout(0.2)
        self.port = int(self._srv.getsockname()[1])
        self._stop = threading.Event()
        self.laser_on = False
        self._thread = threading.Thread(target=self._serve, daemon=True, name="t2sa-server")

    def start(self) -> T2saServer:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._srv.close()
        self._thread.join(timeout=2)

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _peer = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            threading.Thread(target=self._client, args=(conn,), daemon=True).start()

    def _client(self, conn: socket.socket) -> None:
        with conn:
            for line in received_lines(conn, self._stop):
                reply = self.answer(line)
                if reply is None:
                    continue
                if reply == "\0drop":
                    self._log("emulator: fault: connection dropped")
                    return
                try:
                    conn.sendall((reply + t2sa.EOL).encode())
                except OSError:
                    return

    def answer(self, cmd: str) -> str | None:
        """The reply line to one command (None: no reply; '\\0drop': close the connection)."""
        if cmd == "?STAT":
            if self._ready is not None and not self._ready():
                return "ERR-338 Instrument not ready"
            return "ACK-300 Instrument is connected"
        if cmd == "!LST:1":
            self.laser_on = True
            return "ACK-300 Tracker Interface Started: True"
        if cmd == "?LSTA":
            return "ACK-300 LON" if self.laser_on else "ACK-300 LOFF"
        for prefix in ("!SET_WORKING_FRAME:", "!MEAS_DRIFT:", "!2FACE_CHECK:"):
            if cmd.startswith(prefix):
                return f"ACK-300 {prefix[1:-1]} done"
        if not cmd.startswith("!MEAS_SINGLE_POINT:"):
            return t2sa.error_text(200, cmd)
        path = cmd.partition(":")[2]
        target = path.split(";")[-1]
        fault = self._faults.next(target)
        if fault:
            self._log(f"emulator: fault {fault} on {path}")
        if fault == "silent":
            return None
        if fault == "drop":
            return "\0drop"
        if fault == "garbage":
            return "\x15%%$ 12,,OK?"
        code = {"beam-lost": 305, "busy": 201, "not-ready": 338, "unknown": 306}.get(fault)
        if code is not None:
            return t2sa.error_text(code, path)
        if not self.laser_on:
            return t2sa.error_text(338, "laser off (!LST:1 first)")
        try:
            point = self._measure(target)
        except NotReady as exc:
            return t2sa.error_text(338, str(exc))
        if point is None:
            return t2sa.error_text(306, path)
        return t2sa.point_reply_text(target, np.asarray(point), *_stamp())


class StreamAdapter:
    """The stream source's adapter (docs/tracker.md): connects to the ingester's stream port, says ADAPTER, and
    answers each MEASURE request; reconnects when the connection drops."""

    def __init__(self, measure: Measure, faults: FaultPlan, address: tuple[str, int],
                 log: Callable[[str], None] = print) -> None:
        self._measure, self._faults, self._address, self._log = measure, faults, address, log
        self._stop = threading.Event()
        self.connected = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="stream-adapter")

    def start(self) -> StreamAdapter:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn = socket.create_connection(self._address, timeout=2.0)
            except OSError:
                self._stop.wait(0.5)
                continue
            with conn:
                try:
                    conn.sendall(f"{stream_protocol.HELLO} hexapod tracker-emulator\n".encode())
                except OSError:
                    continue
                self.connected.set()
                self._session(conn)
                self.connected.clear()

    def _session(self, conn: socket.socket) -> None:
        for line in received_lines(conn, self._stop):
            req = stream_protocol.parse_request(line)
            if req is None:
                continue  # the ingester's OK / ERR replies
            for out in self.answer(req):
                if out == "\0drop":
                    self._log("emulator: fault: connection dropped")
                    return
                try:
                    conn.sendall((out + "\n").encode())
                except OSError:
                    return

    def answer(self, req: stream_protocol.Request) -> list[str]:
        out = []
        for name in req.names:
            fault = ""
            shots = []
            for _ in range(req.repeats):
                fault = self._faults.next(name)
                if fault:
                    break
                try:
                    p = self._measure(name)
                except NotReady:
                    fault = "not-ready"
                    break
                if p is None:
                    fault = "unknown"
                    break
                shots.append(np.asarray(p))
            if fault:
                self._log(f"emulator: fault {fault} on {name}")
            if fault == "silent":
                continue
            if fault == "drop":
                out.append("\0drop")
                return out
            if fault == "garbage":
                out.append(f"@{req.request_id} {name}, 1o2, ,")
                continue
            if fault:
                why = {"beam-lost": "beam lost", "busy": "tracker busy", "not-ready": "instrument not ready",
                       "unknown": "unknown target"}[fault]
                out.append(stream_protocol.error_line(req.request_id, name, why))
                continue
            mean = np.mean(shots, axis=0) * 1e3
            out.append(stream_protocol.record_line(req.request_id, name, (mean[0], mean[1], mean[2])))
        return out

"""A client of SpatialAnalyzer's T2SA interface (core.metrology.t2sa for the protocol): measures named targets
for a MeasurementRequest, one command in flight.

Faults end as a failed target or a failed request, never a hang:
  ERR-305 (measurement of point failed: the beam lost)  retried up to `retries` times, then the target fails
  ERR-201 (busy)                                        waited for (`busy_wait` s between tries, at most
                                                        `busy_timeout` s), then the target fails
  ERR-338, ERR-306, any other ERR                       the target fails, naming it, the code and SA's message
  no reply in `read_timeout` s, a garbage reply         the target fails; the link is closed (a late reply would
                                                        be read as the next command's) and opened again
  the connection dropped                                reconnected once and the shot measured again; a second
                                                        drop in one step fails the request (LinkLost), naming
                                                        the step
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.errors import ConfigurationError, MetrologyError
from hexapod_ros.core.metrology import t2sa
from hexapod_ros.core.metrology.request import MeasurementRequest
from hexapod_ros.core.metrology.target_map import TargetMap


class LinkLost(MetrologyError):
    """The T2SA connection dropped twice in one step (or cannot be opened): the request fails."""


class _Dropped(Exception):
    pass


class _NoReply(Exception):
    pass


def parse_address(text: str, what: str = "t2sa_address") -> tuple[str, int]:
    host, sep, port = str(text).strip().rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigurationError(f"{what} '{text}' must be HOST:PORT (port 1-65535)")
    return host, int(port)


@dataclass
class T2saClient:
    address: str
    target_map: TargetMap = field(default_factory=TargetMap)
    read_timeout: float = 10.0
    retries: int = 2
    busy_wait: float = 0.5
    busy_timeout: float = 30.0
    connect_timeout: float = 5.0
    log: Callable[[str], None] = print

    def __post_init__(self) -> None:
        self._host, self._port = parse_address(self.address)
        self._sock: socket.socket | None = None
        self._buf = b""
        self._step = ""
        self._drops = 0
        self.commands = 0

    # ---------------------------------------------------------------- link
    def close(self) -> None:
        s, self._sock = self._sock, None
        self._buf = b""
        if s is not None:
            try:
                s.close()
            except OSError:
                pass

    def _open(self) -> None:
        self.close()
        try:
            s = socket.create_connection((self._host, self._port), timeout=self.connect_timeout)
        except OSError as exc:
            raise LinkLost(f"T2SA at {self.address}: cannot connect ({exc.strerror or exc})") from None
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = s
        # the laser on, and the instrument ready: what a session starts with
        rep = self._command_raw("!LST:1")
        if not rep.ok:
            self.close()
            raise LinkLost(f"T2SA at {self.address}: laser on (!LST:1) refused: {rep.describe()}")

    def _command_raw(self, text: str) -> t2sa.Reply:
        """Send one command, read its one reply. _Dropped on a closed connection, _NoReply after read_timeout,
        T2saProtocolError on garbage (the link is closed on both: it is out of step)."""
        s = self._sock
        if s is None:
            raise _Dropped("not connected")
        self.commands += 1
        try:
            s.sendall((text + t2sa.EOL).encode("ascii"))
        except OSError as exc:
            self.close()
            raise _Dropped(str(exc)) from None
        end = time.monotonic() + self.read_timeout
        while b"\n" not in self._buf:
            left = end - time.monotonic()
            if left <= 0:
                self.close()
                raise _NoReply(f"no reply to {text!r} in {self.read_timeout:g} s")
            s.settimeout(left)
            try:
                data = s.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                self.close()
                raise _Dropped(str(exc)) from None
            if not data:
                self.close()
                raise _Dropped("closed by SA")
            self._buf += data
            if len(self._buf) > 65536:
                self.close()
                raise t2sa.T2saProtocolError(f"a reply to {text!r} longer than 64 KiB without a line end")
        line, _, self._buf = self._buf.partition(b"\n")
        try:
            return t2sa.parse_reply(line.decode("utf-8", "replace"))
        except t2sa.T2saProtocolError:
            self.close()
            raise

    def _command(self, text: str) -> t2sa.Reply:
        """A command on a live link: (re)connects first; a drop reconnects once per step and repeats the command."""
        while True:
            if self._sock is None:
                self._open()
            try:
                return self._command_raw(text)
            except _Dropped as exc:
                self._drops += 1
                if self._drops > 1:
                    raise LinkLost(f"T2SA at {self.address}: the connection dropped a second time in step "
                                   f"'{self._step or '-'}' ({exc}); the step fails") from None
                self.log(f"T2SA at {self.address}: connection dropped ({exc}); reconnecting once")

    def status(self) -> str:
        rep = self._command("?STAT")
        return rep.describe()

    # ---------------------------------------------------------------- measuring
    def measure(self, req: MeasurementRequest, step: str = "") -> None:
        """Measure every pending target of `req`, `req.repeats` shots each (averaged), until done or its deadline.
        LinkLost when the link cannot go on (the request's pending targets then fail with it)."""
        if step != self._step:
            self._step, self._drops = step, 0
        for name in list(req.pending()):
            if req.aborted or time.monotonic() >= req.deadline:
                return
            self._measure_one(req, name)

    def _measure_one(self, req: MeasurementRequest, name: str) -> None:
        try:
            cmd = t2sa.measure_command(self.target_map.sa_point(name))
        except MetrologyError as exc:
            req.fail(name, str(exc))
            return
        shots: list[np.ndarray] = []
        lost = busy = 0
        busy_since: float | None = None
        notes: list[str] = []
        while len(shots) < req.repeats:
            if time.monotonic() >= req.deadline:
                req.fail(name, f"the request's time ({req.timeout:g} s) ran out after {len(shots)} of {req.repeats} "
                               "shots")
                return
            try:
                rep = self._command(cmd)
            except _NoReply as exc:
                req.fail(name, f"T2SA: {exc}")
                return
            except t2sa.T2saProtocolError as exc:
                req.fail(name, f"T2SA: garbage reply to {cmd!r}: {exc}")
                return
            if rep.ok:
                try:
                    shots.append(t2sa.parse_point(rep).position)
                except t2sa.T2saProtocolError as exc:
                    req.fail(name, f"T2SA: {exc}")
                    return
                busy_since = None
                continue
            if rep.code in t2sa.RETRY_CODES:
                lost += 1
                if lost > self.retries:
                    req.fail(name, f"T2SA {rep.describe()} ({rep.meaning}) after {self.retries} retries")
                    return
                continue
            if rep.code in t2sa.WAIT_CODES:
                now = time.monotonic()
                busy_since = now if busy_since is None else busy_since
                busy += 1
                if now - busy_since > self.busy_timeout:
                    req.fail(name, f"T2SA busy (ERR-201) for {now - busy_since:.1f} s, more than {self.busy_timeout:g} s")
                    return
                time.sleep(min(self.busy_wait, max(req.deadline - now, 0.0)))
                continue
            req.fail(name, f"T2SA {rep.describe()} ({rep.meaning}) measuring {name} as {cmd.partition(':')[2]}")
            return
        if lost:
            notes.append(f"{lost} beam lost (ERR-305) retried")
        if busy:
            notes.append(f"{busy} busy (ERR-201) waited")
        req.offer(name, np.mean(shots, axis=0), None, None, len(shots), "; ".join(notes))

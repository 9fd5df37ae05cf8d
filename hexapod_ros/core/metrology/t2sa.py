"""SpatialAnalyzer's T2SA interface: the commands and replies, as text (no I/O; pure functions).

T2SA (New River Kinematics) is the TCP interface through which a cell's software asks SpatialAnalyzer
(SA) to measure with whatever tracker SA drives (Leica, FARO, API). One command in flight; each command
and each reply is one line ending in CR LF. Replies are `ACK-<nnn> <body>` or `ERR-<nnn> <message>`
(the public client, lsst-ts/ts_lasertracker, parses them with `(ACK|ERR)-(\\d\\d\\d) +(.*)`).

    !MEAS_SINGLE_POINT:<collection>;<group>;<target>
        ACK-300 Single Point Measurement <target> result <x>,<y>,<z> <date> <time> <True|False>
        (x, y, z in mm in SA's working frame: here the tracker's frame, which the registration fits)
    ?STAT                    ACK-300 Instrument is connected        (busy: ERR-201 ...)
    !LST:1                   ACK-300 Tracker Interface Started: True
    ?LSTA                    ACK-300 LON | LOFF | WARM, <s> seconds
    !SET_WORKING_FRAME:<f>   !MEAS_DRIFT:<group>   !2FACE_CHECK:<group>

A T2SA reply carries no uncertainty: the client's tracker model (core.metrology.tracker) gives it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import MetrologyError
from hexapod_ros.core.types import FloatArray

EOL = "\r\n"
#: the error codes of the interface (the public client's list)
ERROR_CODES = {
    200: "command rejected",
    201: "busy",
    305: "measurement of point failed",
    306: "point group or target name not found",
    314: "working frame not found",
    338: "instrument not ready",
    341: "not connected to SA",
}
BUSY = 201
MEASUREMENT_FAILED = 305
#: codes a measurement is retried on (the beam lost: the operator or the tracker finds it again), and waited on
RETRY_CODES = frozenset({MEASUREMENT_FAILED})
WAIT_CODES = frozenset({BUSY})

_REPLY = re.compile(r"^(ACK|ERR)-(\d\d\d) +(.*)$")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_POINT = re.compile(rf"^Single Point Measurement +(.*?) +result +({_NUMBER}) *, *({_NUMBER}) *, *({_NUMBER})"
                    r"(?: +(\S+) +(\S+))?(?: +(True|False))?\s*$")
#: a name SA accepts in a point path: no separator and no line break
_NAME = re.compile(r"^[^;\r\n:]+$")


class T2saProtocolError(MetrologyError):
    """A reply that is not T2SA (garbage on the line, a truncated reply): the link is out of step."""


@dataclass(frozen=True)
class Reply:
    ok: bool  # ACK
    code: int
    body: str

    @property
    def meaning(self) -> str:
        return ERROR_CODES.get(self.code, "unknown code")

    def describe(self) -> str:
        return f"{'ACK' if self.ok else 'ERR'}-{self.code:03d} {self.body}".rstrip()


@dataclass(frozen=True)
class PointPath:
    """Where SA keeps a point: collection, group and target ('A;HEXAPOD;leg_1_ball')."""

    collection: str
    group: str
    target: str

    def text(self) -> str:
        return f"{self.collection};{self.group};{self.target}"

    @staticmethod
    def parse(text: str, collection: str = "A", group: str = "HEXAPOD") -> PointPath:
        """'C;G;T', 'G;T' or 'T' (the missing parts from the defaults)."""
        parts = [p.strip() for p in text.strip().split(";")]
        if not 1 <= len(parts) <= 3 or not all(parts):
            raise MetrologyError(f"SA point '{text}': expected collection;group;target, group;target or target")
        if len(parts) == 1:
            return PointPath(collection, group, parts[0])
        if len(parts) == 2:
            return PointPath(collection, parts[0], parts[1])
        return PointPath(*parts)


def parse_reply(line: str) -> Reply:
    """One reply line (CR LF stripped or not); T2saProtocolError when it is not T2SA."""
    text = line.rstrip("\r\n")
    m = _REPLY.match(text)
    if m is None:
        shown = text if len(text) <= 80 else text[:77] + "..."
        raise T2saProtocolError(f"not a T2SA reply (ACK-nnn or ERR-nnn): {shown!r}")
    return Reply(m.group(1) == "ACK", int(m.group(2)), m.group(3).strip())


def measure_command(path: PointPath) -> str:
    for part, value in (("collection", path.collection), ("group", path.group), ("target", path.target)):
        if not _NAME.match(value):
            raise MetrologyError(f"SA point {part} '{value}' holds ';', ':' or a line break")
    return f"!MEAS_SINGLE_POINT:{path.text()}"


@dataclass(frozen=True)
class PointReply:
    target: str
    position: FloatArray  # (3,) m, SA's working frame
    stamp: str  # '<date> <time>' as SA gave it, or ''
    flag: bool | None  # the reply's last field (True|False), None when absent


def parse_point(reply: Reply) -> PointReply:
    """The point of a MEAS_SINGLE_POINT ACK, converted from mm to m; T2saProtocolError when the body is not one."""
    m = _POINT.match(reply.body)
    if not reply.ok or m is None:
        raise T2saProtocolError(f"not a single-point measurement reply: {reply.describe()!r}")
    xyz = np.array([float(m.group(k)) for k in (2, 3, 4)]) * 1e-3
    if not np.all(np.isfinite(xyz)):
        raise T2saProtocolError(f"single-point reply with a non-finite coordinate: {reply.describe()!r}")
    stamp = f"{m.group(5)} {m.group(6)}" if m.group(5) else ""
    flag = None if m.group(7) is None else m.group(7) == "True"
    return PointReply(m.group(1), xyz, stamp, flag)


def point_reply_text(target: str, position_m: FloatArray, date: str, clock: str) -> str:
    """The ACK body SA gives for a measured point (for the emulator): mm with 4 decimals (0.1 um)."""
    x, y, z = (float(v) * 1e3 for v in position_m)
    return f"ACK-300 Single Point Measurement {target} result {x:.4f},{y:.4f},{z:.4f} {date} {clock} True"


def error_text(code: int, detail: str = "") -> str:
    meaning = ERROR_CODES.get(code, "error")
    return f"ERR-{code:03d} {meaning[0].upper()}{meaning[1:]}" + (f": {detail}" if detail else "")

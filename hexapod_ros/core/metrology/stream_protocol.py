"""The stream source's requests: the ingester asks a connected adapter to measure (docs/tracker.md).

The stream source is a TCP server (the ingester's `stream_port`) taking point records, one per line
(core.metrology.pointfile: `name, x, y, z[, sx, sy, sz][, time]`, mm unless `# units:` says otherwise),
each answered `OK` or `ERR ...`. Made two-way for measurement on request:

    adapter -> ingester   ADAPTER <description>                 I measure on request (answered OK adapter)
    ingester -> adapter   MEASURE <id> <repeats> <target> ...   measure these targets, `repeats` shots each
    adapter -> ingester   @<id> <record>                        the result for one target, today's record format
    adapter -> ingester   @<id> ERR <target> <message>          that target failed (the message says why)

Each target of a request is answered once, by a record or an error line, in any order. A record without a tag
is published as today (streamed points) and answers no request. The ingester answers every line it is sent
(`OK`, `ERR ...`); an adapter reads past them to the next MEASURE.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hexapod_ros.core.errors import RequestError

_TAG = re.compile(r"^@(\d{1,18})\s+(.*)$")
_NAME = re.compile(r"^[A-Za-z0-9_.:;\-]+$")
HELLO = "ADAPTER"
REQUEST = "MEASURE"


@dataclass(frozen=True)
class Request:
    request_id: int
    repeats: int
    names: list[str]


def request_line(request_id: int, repeats: int, names: list[str]) -> str:
    bad = [n for n in names if not _NAME.match(n)]
    if bad:
        raise RequestError(f"target names {bad} cannot go on a stream request line (letters, digits, _ . : ; - only)")
    return f"{REQUEST} {int(request_id)} {max(1, int(repeats))} " + " ".join(names)


def parse_request(line: str) -> Request | None:
    """A MEASURE line (the adapter's side), else None."""
    parts = line.split()
    if len(parts) < 4 or parts[0] != REQUEST or not parts[1].isdigit() or not parts[2].isdigit():
        return None
    return Request(int(parts[1]), int(parts[2]), parts[3:])


@dataclass(frozen=True)
class Tagged:
    request_id: int
    record: str  # the record, or '' for an error line
    error_target: str = ""
    error: str = ""


def parse_tagged(line: str) -> Tagged | None:
    """An `@<id> ...` line, else None (an untagged record or a directive)."""
    m = _TAG.match(line.strip())
    if m is None:
        return None
    rest = m.group(2).strip()
    parts = rest.split(None, 2)
    if parts and parts[0] == "ERR":
        return Tagged(int(m.group(1)), "", parts[1] if len(parts) > 1 else "", parts[2] if len(parts) > 2 else "failed")
    return Tagged(int(m.group(1)), rest)


def record_line(request_id: int, name: str, xyz_mm: tuple[float, float, float],
                sigma_mm: tuple[float, float, float] | None = None) -> str:
    x, y, z = xyz_mm
    rec = f"{name}, {x:.4f}, {y:.4f}, {z:.4f}"
    if sigma_mm is not None:
        rec += ", " + ", ".join(f"{s:.5f}" for s in sigma_mm)
    return f"@{int(request_id)} {rec}"


def error_line(request_id: int, name: str, message: str) -> str:
    return f"@{int(request_id)} ERR {name} {' '.join(message.split())}"

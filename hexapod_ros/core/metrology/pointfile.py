"""Point lists as metrology software exports them (SpatialAnalyzer, PolyWorks, Metrolog style).

Format (documented in docs/nodes.md, tracker_ingester):

    # comments start with '#' or '//'; blank lines are ignored
    # units: mm                 directive: mm | m | cm | in (default mm); or in the header, x[mm]
    name, x, y, z, sx, sy, sz, time      optional header row (no numbers, known column names); without
                                          one the columns are
    leg1_ball_p01, 1012.331, 127.004, 310.552, 0.008, 0.008, 0.012, 12.250
                                          name x y z [sx sy sz] [time]
    Delimiters: comma, semicolon, tab or whitespace (detected per line). Standard deviations in the
    same unit as the coordinates; time in seconds.

Parsing never stops at a bad row: good rows are kept, each bad row gives an error naming the line,
the field and the value. A file-level problem (unknown unit, no x/y/z column) is fatal.
The same records arrive over the live TCP stream, one per line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.errors import MetrologyError, PointFileError
from hexapod_ros.core.metrology.t2sa import PointPath
from hexapod_ros.core.metrology.target_map import TargetMap
from hexapod_ros.core.types import FloatArray

UNITS = {"mm": 1e-3, "m": 1.0, "cm": 1e-2, "in": 0.0254, "inch": 0.0254}
_ALIASES = {
    "name": ("name", "point", "id", "label", "target"),
    "x": ("x",), "y": ("y",), "z": ("z",),
    "sx": ("sx", "sigma_x", "std_x", "ux", "dx_sigma", "sdx"),
    "sy": ("sy", "sigma_y", "std_y", "uy", "dy_sigma", "sdy"),
    "sz": ("sz", "sigma_z", "std_z", "uz", "dz_sigma", "sdz"),
    "time": ("time", "t", "timestamp", "stamp"),
}
_DEFAULT_COLUMNS = ("name", "x", "y", "z", "sx", "sy", "sz", "time")



@dataclass(frozen=True)
class PointFileRow:
    """One good row of a tracker point file or stream line, as read (a measurement recorded in a campaign is
    core.calibration.data.PointRecord: stamped, in the base frame, with its covariance)."""

    name: str
    position: FloatArray  # (3,) m
    sigma: FloatArray | None  # (3,) m, or None when the file gives none
    time: float | None  # s
    line: int


@dataclass
class ParseResult:
    records: list[PointFileRow] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    unit: str = "mm"


def _split(line: str) -> list[str]:
    """Fields of one line: ';', tab or ',' when the line has one (in that order), else whitespace."""
    for d in (";", "\t", ","):
        if d in line:
            return [f.strip() for f in line.split(d)]
    return line.split()


_UNIT_IN_HEADER = re.compile(r"^\s*([a-z_]+)\s*[\[(]\s*([a-z]+)\s*[\])]\s*$")


def parse_points(text: str, source: str = "points", default_unit: str = "mm", target_map: TargetMap | None = None
                 ) -> ParseResult:
    """Parse a point list or an SA export; see the module docstring for the format. target_map: SA points
    named otherwise in the cell (core.metrology.target_map), applied to SA rows and to the name column."""
    out = ParseResult(unit=default_unit)
    unit = default_unit
    content: list[tuple[int, str]] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if is_comment(line):
            unit = unit_directive(line) or unit
            continue
        content.append((no, line))
    columns: list[str] = list(_DEFAULT_COLUMNS)
    if content:
        first = _split(content[0][1])
        if _is_header(first):
            columns = []
            for f in first:
                key = f.strip().lower()
                m = _UNIT_IN_HEADER.match(key)
                if m:
                    key, unit = m.group(1), m.group(2)
                canon = next((c for c, names in _ALIASES.items() if key in names), None)
                columns.append(canon or f"?{key}")
            content = content[1:]
            for need in ("x", "y", "z"):
                if need not in columns:
                    raise PointFileError(f"{source}: the header has no '{need}' column (columns: {first})")
            if "name" not in columns:
                raise PointFileError(f"{source}: the header has no name column (name, point, id); columns: {first}")
    if unit not in UNITS:
        raise PointFileError(f"{source}: unknown unit '{unit}' (known: {', '.join(UNITS)})")
    out.unit = unit
    scale = UNITS[unit]
    seen: dict[str, int] = {}
    idx = {c: columns.index(c) for c in columns if not c.startswith("?")}
    header = columns != list(_DEFAULT_COLUMNS)
    for no, line in content:
        fields = _split(line)
        where = f"{source} line {no}"
        if not header and len(fields) >= 5 and not _is_number(fields[1]):
            row = _sa_row(fields, scale, where, target_map)
            if isinstance(row, str):
                out.errors.append(row)
            elif row.name in seen:
                out.errors.append(f"{where}: duplicate point name '{row.name}' (first on line {seen[row.name]}); "
                                  "kept the first")
            else:
                seen[row.name] = no
                out.records.append(PointFileRow(row.name, row.position, row.sigma, row.time, no))
            continue
        n_need = max(idx["name"], idx["x"], idx["y"], idx["z"]) + 1
        if len(fields) < n_need:
            out.errors.append(f"{where}: {len(fields)} fields, need at least {n_need} (name, x, y, z): '{line}'")
            continue
        name = fields[idx["name"]]
        if not name:
            out.errors.append(f"{where}: empty point name")
            continue
        try:
            xyz = np.array([_number(fields[idx[c]], c) for c in ("x", "y", "z")]) * scale
            sig = None
            if all(c in idx and idx[c] < len(fields) and fields[idx[c]] != "" for c in ("sx", "sy", "sz")):
                sig = np.array([_number(fields[idx[c]], c) for c in ("sx", "sy", "sz")]) * scale
                if np.any(sig < 0):
                    raise PointFileError(f"standard deviations must be >= 0, got {sig / scale}")
            t = None
            if "time" in idx and idx["time"] < len(fields) and fields[idx["time"]] != "":
                t = _number(fields[idx["time"]], "time")
        except PointFileError as exc:
            out.errors.append(f"{where} ({name}): {exc}")
            continue
        if target_map is not None:
            name = target_map.cell_name(None, None, name) if ";" not in name else _mapped(name, target_map)
        if name in seen:
            out.errors.append(f"{where}: duplicate point name '{name}' (first on line {seen[name]}); kept the first")
            continue
        seen[name] = no
        out.records.append(PointFileRow(name, xyz, sig, t, no))
    return out


def is_comment(line: str) -> bool:
    return line.startswith("#") or line.startswith("//")


def unit_directive(line: str) -> str | None:
    """The unit of a comment line `# units: mm` (any case, '#' or '//', ':' or '='), else None."""
    m = re.match(r"(?i)units?\s*[:=]\s*(\S+)", line.lstrip("#/").strip())
    return m.group(1).lower() if m else None


class PointStream:
    """The live TCP stream's lines, one record each: bytes in, records and one reply per line out.

    A connection may send `# units: ...` directives and one header row (it then names the columns of
    the rows after it); lines longer than `max_line` bytes are refused without being buffered; a last
    record without its newline is taken when the connection closes. Buffering is linear in the data.
    Every line but comments gets one reply: `OK`, `OK header: ...` or `ERR <line>: <why>`; a
    refused `# units:` directive gets its ERR.
    """

    def __init__(self, default_unit: str = "mm", max_line: int = 65536,
                 line_hook: Callable[[str], tuple[list[PointFileRow], str] | None] | None = None) -> None:
        self.line_hook = line_hook  # sees each decoded line first: its answer (records, reply), or None to parse it
        self.unit = default_unit
        self.max_line = max_line
        self.header: str | None = None
        self.lines = 0
        self._buf = bytearray()
        self._skipping = False  # inside an over-long line, until its newline

    def feed(self, data: bytes) -> list[tuple[list[PointFileRow], str]]:
        """(records, reply) for every line completed by `data`."""
        out: list[tuple[list[PointFileRow], str]] = []
        start = 0
        while True:
            nl = data.find(b"\n", start)
            if nl < 0:
                break
            piece = data[start:nl]
            start = nl + 1
            if self._skipping:
                self._skipping = False
                self._buf.clear()
                continue
            if len(self._buf) + len(piece) > self.max_line:
                self._buf.clear()
                self.lines += 1
                out.append(([], f"ERR line {self.lines}: longer than {self.max_line} bytes; discarded"))
                continue
            self._buf += piece
            out.append(self._line(bytes(self._buf)))
            self._buf.clear()
        rest = data[start:]
        if self._skipping:
            return out
        if len(self._buf) + len(rest) > self.max_line:
            self._buf.clear()
            self._skipping = True
            self.lines += 1
            out.append(([], f"ERR line {self.lines}: longer than {self.max_line} bytes without a newline; "
                            "discarded up to its newline"))
        else:
            self._buf += rest
        return out

    def close(self) -> list[tuple[list[PointFileRow], str]]:
        """At disconnect: the last line if it had no newline."""
        if self._skipping or not self._buf.strip():
            self._buf.clear()
            return []
        last = self._line(bytes(self._buf))
        self._buf.clear()
        return [last]

    def _line(self, raw: bytes) -> tuple[list[PointFileRow], str]:
        self.lines += 1
        where = f"stream line {self.lines}"
        try:
            line = raw.decode("utf-8").strip()
        except UnicodeDecodeError as exc:
            return [], f"ERR {where}: not UTF-8 text (byte {exc.start})"
        if not line:
            return [], ""
        if self.line_hook is not None:
            hooked = self.line_hook(line)
            if hooked is not None:
                return hooked
        if is_comment(line):
            unit = unit_directive(line)
            if unit is None:
                return [], ""
            if unit not in UNITS:
                return [], f"ERR {where}: unknown unit '{unit}' (known: {', '.join(UNITS)}); still {self.unit}"
            self.unit = unit
            return [], ""  # comments and directives get no reply; a refused directive does
        if _is_header(_split(line)):
            try:
                parse_points(line + "\n", source=where, default_unit=self.unit)
            except PointFileError as exc:
                return [], f"ERR {exc}"
            self.header = line
            return [], f"OK header: {line}"
        text = (self.header + "\n" + line) if self.header else line
        try:
            res = parse_points(text, source=where, default_unit=self.unit)
        except PointFileError as exc:
            return [], f"ERR {exc}"
        if res.records:
            return res.records, "OK"
        return [], "ERR " + "; ".join(e.replace(f"{where} line 2", where).replace(f"{where} line 1", where)
                                      for e in res.errors)


def _column_key(field: str) -> str:
    key = field.strip().lower()
    m = _UNIT_IN_HEADER.match(key)
    return m.group(1) if m else key


def _is_header(fields: list[str]) -> bool:
    """A header row, decided by content: no number among its fields after the first (where the
    coordinates of a data row stand) and at least one known column name. A data row with a typo in a
    coordinate (`p1,1o0,2,3`) still has numbers there: it is a data row, refused alone."""
    if len(fields) < 2 or any(_is_number(f) for f in fields[1:]):
        return False
    return any(_column_key(f) in names for f in fields for names in _ALIASES.values())


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _number(s: str, column: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise PointFileError(f"column {column}: '{s}' is not a number") from None
    if not math.isfinite(v):
        raise PointFileError(f"column {column}: '{s}' is not finite")
    return v


# ---------------------------------------------------------------- SpatialAnalyzer's ASCII export
_DATE = re.compile(r"^(\d{4})[-/.](\d{1,2})[-/.](\d{1,2})(?:[T ](\d{1,2}):(\d{2}):(\d{2}(?:\.\d*)?))?$|"
                   r"^(\d{1,2})/(\d{1,2})/(\d{4})$")
_CLOCK = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2}(?:\.\d*)?)$")


def _mapped(text: str, target_map: TargetMap) -> str:
    try:
        p = PointPath.parse(text, target_map.collection, target_map.group)
    except MetrologyError:
        return text
    return target_map.cell_name(p.collection, p.group, p.target)


def _sa_time(tokens: list[str]) -> float | None:
    """Seconds since the epoch (UTC) of SA's date and time tokens ('2026/12/25 10:01:02.5', '12/25/2026 10:01:02',
    '2026-12-25T10:01:02'); None when there are none; PointFileError when they are not a date."""
    import datetime as dt

    if not tokens:
        return None
    text = " ".join(tokens)
    m = _DATE.match(tokens[0])
    clock = _CLOCK.match(tokens[1]) if len(tokens) > 1 else None
    if m is None or len(tokens) > 2 or (len(tokens) == 2 and clock is None):
        raise PointFileError(f"time stamp '{text}' is not a date and time (YYYY/MM/DD hh:mm:ss, MM/DD/YYYY hh:mm:ss "
                             "or ISO 8601)")
    if m.group(1):
        y, mo, d = int(m.group(1)), int(m.group(2)), int(m.group(3))
    else:
        mo, d, y = int(m.group(7)), int(m.group(8)), int(m.group(9))
    hh, mm, ss = (int(m.group(4)), int(m.group(5)), float(m.group(6))) if m.group(4) else (0, 0, 0.0)
    if clock is not None:
        hh, mm, ss = int(clock.group(1)), int(clock.group(2)), float(clock.group(3))
    try:
        t = dt.datetime(y, mo, d, hh, mm, int(ss), tzinfo=dt.UTC)
    except ValueError as exc:
        raise PointFileError(f"time stamp '{text}': {exc}") from None
    return t.timestamp() + (ss - int(ss))


def _sa_row(fields: list[str], scale: float, where: str, target_map: TargetMap | None) -> PointFileRow | str:
    """One row of SA's ASCII export: `[Collection] [Group] Target X Y Z [u | ux uy uz] [date time]`; a
    PointFileRow (line 0), or the error naming the line and the field."""
    i = next((k for k, f in enumerate(fields) if _is_number(f)), len(fields))
    names, rest = fields[:i], fields[i:]
    if not 1 <= len(names) <= 3 or len(rest) < 3:
        return (f"{where}: an SA row is [collection] [group] target x y z [uncertainty] [date time]; got "
                f"{len(names)} name fields and {len(rest)} after them: '{' '.join(fields)}'")
    coll = names[0] if len(names) == 3 else None
    group = names[-2] if len(names) >= 2 else None
    target = names[-1]
    name = target_map.cell_name(coll, group, target) if target_map is not None else target
    try:
        xyz = np.array([_number(rest[k], c) for k, c in enumerate(("x", "y", "z"))]) * scale
        more = rest[3:]
        nums = []
        while more and _is_number(more[0]) and not _DATE.match(more[0]):
            nums.append(_number(more.pop(0), "uncertainty"))
        if len(nums) not in (0, 1, 3):
            raise PointFileError(f"{len(nums)} uncertainty columns: an SA row has none, one (each axis) or three "
                                 "(ux uy uz)")
        sig = None
        if nums:
            sig = np.array(nums * 3 if len(nums) == 1 else nums) * scale
            if np.any(sig < 0):
                raise PointFileError(f"uncertainties must be >= 0, got {nums}")
        t = _sa_time(more)
    except PointFileError as exc:
        return f"{where} ({name}): {exc}"
    return PointFileRow(name, xyz, sig, t, 0)

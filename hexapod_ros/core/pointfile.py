"""Point lists as metrology software exports them (SpatialAnalyzer, PolyWorks, Metrolog style).

Format (documented in the README):

    # comments start with '#' or '//'; blank lines are ignored
    # units: mm                 directive: mm | m | cm | in (default mm); or in the header, x[mm]
    name, x, y, z, sx, sy, sz, time      optional header row; without one the columns are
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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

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


class PointFileError(ValueError):
    """A file that cannot be read at all (unknown unit, no coordinate columns)."""


@dataclass(frozen=True)
class PointRecord:
    name: str
    position: FloatArray  # (3,) m
    sigma: FloatArray | None  # (3,) m, or None when the file gives none
    time: float | None  # s
    line: int


@dataclass
class ParseResult:
    records: list[PointRecord] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    unit: str = "mm"


def _split(line: str) -> list[str]:
    """Fields of one line: ';', tab or ',' when the line has one (in that order), else whitespace."""
    for d in (";", "\t", ","):
        if d in line:
            return [f.strip() for f in line.split(d)]
    return line.split()


_UNIT_IN_HEADER = re.compile(r"^\s*([a-z_]+)\s*[\[(]\s*([a-z]+)\s*[\])]\s*$")


def parse_points(text: str, source: str = "points", default_unit: str = "mm") -> ParseResult:
    """Parse a point list; see the module docstring for the format."""
    out = ParseResult(unit=default_unit)
    unit = default_unit
    content: list[tuple[int, str]] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#") or line.startswith("//"):
            body = line.lstrip("#/").strip()
            m = re.match(r"(?i)units?\s*[:=]\s*(\S+)", body)
            if m:
                unit = m.group(1).lower()
            continue
        content.append((no, line))
    columns: list[str] = list(_DEFAULT_COLUMNS)
    if content:
        first = _split(content[0][1])
        if first and not _is_number(first[1] if len(first) > 1 else "x"):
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
    for no, line in content:
        fields = _split(line)
        where = f"{source} line {no}"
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
                    raise ValueError(f"standard deviations must be >= 0, got {sig / scale}")
            t = None
            if "time" in idx and idx["time"] < len(fields) and fields[idx["time"]] != "":
                t = _number(fields[idx["time"]], "time")
        except ValueError as exc:
            out.errors.append(f"{where} ({name}): {exc}")
            continue
        if name in seen:
            out.errors.append(f"{where}: duplicate point name '{name}' (first on line {seen[name]}); kept the first")
            continue
        seen[name] = no
        out.records.append(PointRecord(name, xyz, sig, t, no))
    return out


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
        raise ValueError(f"column {column}: '{s}' is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"column {column}: '{s}' is not finite")
    return v

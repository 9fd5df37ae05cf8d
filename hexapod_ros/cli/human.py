"""Figures for people: a step's summary as one line, each number with its unit and the digits that mean something.

The JSON (`--json`, the step's event) keeps full precision; this is only what the terminal shows. A key's unit
is its suffix (`_mm`, `_deg`, `_s`, `_percent`, `_um`), the SI-to-human rule of the project: mm to 0.1 µm,
degrees to 0.001 deg, seconds to 0.1 s; a number without a unit keeps 4 significant digits."""

from __future__ import annotations

from typing import Any

#: key suffix -> (unit shown, format of one number)
UNITS: dict[str, tuple[str, str]] = {"_mm": ("mm", ".4f"), "_um": ("µm", ".1f"), "_deg": ("deg", ".3f"),
                                     "_s": ("s", ".1f"), "_percent": ("%", ".1f")}


def _number(v: float, fmt: str) -> str:
    return format(v, fmt) if isinstance(v, float) else str(v)


def figure(key: str, value: Any) -> str:
    """'name value unit' for one summary entry (lists of numbers joined by commas)."""
    name, unit, fmt = key, "", ".4g"
    for suffix, (u, f) in UNITS.items():
        if key.endswith(suffix):
            name, unit, fmt = key[: -len(suffix)], u, f
            break
    name = name.replace("_", " ")
    if isinstance(value, bool) or value is None or isinstance(value, str):
        text = str(value)
    elif isinstance(value, (int, float)):
        text = _number(value, fmt)
    elif isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        text = ", ".join(_number(v, fmt) for v in value)
    elif isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        text = ", ".join(value)
    elif isinstance(value, dict):  # a group of figures: each by the same rule, in parentheses
        return f"{name} (" + ", ".join(figure(str(k), v) for k, v in value.items()) + ")"
    else:
        text = str(value)
    return f"{name} {text}" + (f" {unit}" if unit else "")


def summary_line(summary: dict[str, Any], skip: tuple[str, ...] = ("step", "layout")) -> str:
    """A step's summary as one line: 'poses 9, measurements 27, sweep share 0.3'."""
    return ", ".join(figure(k, v) for k, v in summary.items() if k not in skip)

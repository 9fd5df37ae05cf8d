"""A node's parameters, each declared once: name, type (the default's), default, unit, description, bounds, and when it
is read. Declaration (nodes.parameters), validation, the `--help` listing, live updates and the tables of docs/nodes.md
all come from one `ParamTable`; no rclpy here.

When a parameter is read:
  live       settable at run time (checked, then applied by the node: a driver's gains and limits at rest)
  configure  read when a lifecycle node configures (or a plain node starts); a change while configured is refused
  start      fixed at start-up (read-only to `ros2 param set`: topic names, the seal's key file)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from hexapod_ros.core.errors import ConfigurationError

When = Literal["live", "configure", "start"]
Value = bool | int | float | str | tuple[float, ...] | tuple[str, ...]


def _kind(value: Value) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if value and all(isinstance(v, str) for v in value):
        return "string[]"
    return "float[]"


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. `low`/`high` bound a number (each element of a float list), both inclusive; `length` is a float
    list's required length; `unit` is SI ('' for none)."""

    name: str
    default: Value
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    when: When = "configure"
    length: int | None = None
    choices: tuple[str, ...] = ()  # a string's allowed values (none: any)

    def __post_init__(self) -> None:
        if isinstance(self.default, tuple) and not self.default:
            raise ConfigurationError(f"{self.name}: a list parameter needs a non-empty default (its element type)")
        if self.when not in ("live", "configure", "start"):
            raise ConfigurationError(f"{self.name}: when must be live, configure or start, got {self.when!r}")
        if self.default is not None and self.check(self.default):
            raise ConfigurationError(f"{self.name}: its own default is refused: {self.check(self.default)}")

    @property
    def kind(self) -> str:
        """'bool', 'int', 'float', 'string', 'float[]' or 'string[]' (the default's type)."""
        return _kind(self.default)

    def bounds_text(self) -> str:
        """'[lo, hi]', '>= lo', '<= hi' or '' (with the unit)."""
        unit = f" {self.unit}" if self.unit else ""
        if self.choices:
            return " | ".join(self.choices)
        if self.low is not None and self.high is not None:
            return f"[{self.low:g}, {self.high:g}]{unit}"
        if self.low is not None:
            return f">= {self.low:g}{unit}"
        if self.high is not None:
            return f"<= {self.high:g}{unit}"
        return ""

    def check(self, value: Any) -> str:
        """'' when `value` is a valid value of this parameter, else why not (naming the parameter and the value)."""
        kind = self.kind
        shown = repr(value)
        if kind == "bool":
            ok = isinstance(value, bool)
        elif kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif kind == "float":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        elif kind == "string":
            ok = isinstance(value, str)
        elif kind == "string[]":
            ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
        else:
            ok = isinstance(value, (list, tuple)) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            return f"{self.name} must be of type {kind}, got {shown}"
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {', '.join(repr(c) for c in self.choices)}, got {shown}"
        numbers: list[float] = []
        if kind in ("int", "float"):
            numbers = [float(value)]
        elif kind == "float[]":
            numbers = [float(v) for v in value]
            if self.length is not None and len(numbers) != self.length:
                return f"{self.name} must have {self.length} values{f' ({self.unit})' if self.unit else ''}, got {shown}"
        for v in numbers:
            if kind != "int" and not math.isfinite(v):
                bounds = self.bounds_text()
                return f"{self.name} must be {('in ' if bounds.startswith('[') else '') + bounds or 'finite'}, got {shown}"
            if (self.low is not None and v < self.low) or (self.high is not None and v > self.high):
                bounds = self.bounds_text()
                return f"{self.name} must be {'in ' if bounds.startswith('[') else ''}{bounds}, got {shown}"
        return ""


class ParamTable:
    """A node's parameters in declaration order."""

    def __init__(self, node: str, specs: Iterable[ParamSpec]) -> None:
        self.node = node
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self._by_name = {s.name: s for s in self.specs}
        if len(self._by_name) != len(self.specs):
            dup = sorted({s.name for s in self.specs if sum(t.name == s.name for t in self.specs) > 1})
            raise ConfigurationError(f"{node}: parameters declared twice: {', '.join(dup)}")

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> ParamSpec:
        return self._by_name[name]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    def named(self, when: When) -> tuple[str, ...]:
        """The names read `when` ('live', 'configure' or 'start')."""
        return tuple(s.name for s in self.specs if s.when == when)

    def check(self, name: str, value: Any) -> str:
        """'' when `name` = `value` is valid here, else why not."""
        spec = self._by_name.get(name)
        if spec is None:
            return f"{name}: not a parameter of {self.node}"
        return spec.check(value)

    def validated(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """`values` (every name of the table), each checked; the first refusal raises ConfigurationError. Float
        parameters come back as float, float lists as tuples."""
        out: dict[str, Any] = {}
        for spec in self.specs:
            if spec.name not in values:
                raise ConfigurationError(f"{self.node}: parameter {spec.name} missing")
            v = values[spec.name]
            why = spec.check(v)
            if why:
                raise ConfigurationError(why)
            if spec.kind == "float":
                v = float(v)
            elif spec.kind == "float[]":
                v = tuple(float(x) for x in v)
            elif spec.kind == "string[]":
                v = tuple(str(x) for x in v)
            out[spec.name] = v
        return out

    def listing(self) -> str:
        """The `--help` text: one block per parameter."""
        lines = [f"{self.node}: parameters (--ros-args -p NAME:=VALUE; SI units)", ""]
        for s in self.specs:
            default = list(s.default) if isinstance(s.default, tuple) else s.default
            head = f"  {s.name} ({s.kind}{', ' + s.unit if s.unit else ''}) = {default!r}"
            extra = [x for x in (s.bounds_text(), _WHEN_TEXT[s.when]) if x]
            lines.append(head + ("   " + "; ".join(extra) if extra else ""))
            lines.append(f"      {s.description}")
        return "\n".join(lines) + "\n"

    def markdown(self) -> str:
        """The table docs/nodes.md carries for this node."""
        rows = ["| parameter | type | default | unit | bounds | read | description |", "|---|---|---|---|---|---|---|"]
        for s in self.specs:
            default = list(s.default) if isinstance(s.default, tuple) else s.default
            shown = f"`{default!r}`" if not isinstance(default, str) else (f"`'{default}'`" if default else "`''`")
            rows.append(f"| `{s.name}` | {s.kind} | {shown} | {s.unit} | {s.bounds_text()} | {s.when} | "
                        f"{s.description.replace('|', '/')} |")
        return "\n".join(rows) + "\n"


_WHEN_TEXT = {"live": "settable at run time", "configure": "read at configure", "start": "fixed at start-up"}

"""Reading the project's YAML files (geometries, calibrated models, as-built cells): one loader, one
error family. Every failure to read or parse a file (missing, unreadable, not UTF-8, not YAML, too
large) is a `GeometryError` naming the file, never another exception."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hexapod_ros.core.bounded_file import read_bounded_text
from hexapod_ros.core.errors import GeometryError

T = TypeVar("T")
MAX_FILE_BYTES = 16 * 2**20  # a geometry is a few kB; a larger file is a mistake, not a machine


class _PlainLoader(yaml.SafeLoader):  # type: ignore[misc]
    """YAML without aliases: an alias (`*name`) is refused where it stands. A project file never needs
    one, and nested aliases expand a few hundred bytes into billions of nodes (the "billion laughs")."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            mark = ev.start_mark
            raise GeometryError(f"YAML alias '*{ev.anchor}' at line {mark.line + 1}, column {mark.column + 1}: "
                                "aliases are not accepted in the project's files (write the value out)")
        return super().compose_node(parent, index)


def read_yaml_file(path: str | Path, what: str) -> Any:
    """The YAML content of the regular file at `path` (`what` names the kind of file in errors), read
    through the bounded reader (core.bounded_file) and parsed without aliases."""
    p = Path(path)
    text = read_bounded_text(p, MAX_FILE_BYTES, what, GeometryError)
    try:
        return yaml.load(text, Loader=_PlainLoader)
    except GeometryError as exc:
        raise GeometryError(f"{what} '{p}': {exc}") from None
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" (line {where.line + 1}, column {where.column + 1})" if where is not None else ""
        problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
        raise GeometryError(f"{what} '{p}' is not valid YAML{at}: {problem}") from None
    except RecursionError:
        raise GeometryError(f"{what} '{p}': YAML nested too deeply") from None


def parse_guarded(parse: Callable[[Any], T], data: Any, where: str) -> T:
    """`parse(data)`, with any Python error of a malformed structure (a list where a mapping stands, a
    word where a number stands) turned into a GeometryError naming `where`; the parsers name the
    field themselves where they check it, this is the net under them."""
    try:
        return parse(data)
    except GeometryError:
        raise
    except (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError) as exc:
        raise GeometryError(f"{where}: malformed content ({type(exc).__name__}: {exc})") from None

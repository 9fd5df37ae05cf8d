"""Reading the project's YAML files (geometries, calibrated models, as-built cells): one loader, one
error family. Every failure to read or parse a file (missing, unreadable, not UTF-8, not YAML, too
large) is a `GeometryError` naming the file, never another exception."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hexapod_ros.core.errors import GeometryError

T = TypeVar("T")
MAX_FILE_BYTES = 16 * 2**20  # a geometry is a few kB; a larger file is a mistake, not a machine


def read_yaml_file(path: str | Path, what: str) -> Any:
    """The YAML content of the file at `path` (`what` names the kind of file in errors)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if p.is_dir():
            raise GeometryError(f"cannot read {what} '{p}': it is a directory")
        if size > MAX_FILE_BYTES:
            raise GeometryError(f"{what} '{p}' is {size / 2**20:.1f} MiB; a {what} is at most "
                                f"{MAX_FILE_BYTES // 2**20} MiB")
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise GeometryError(f"cannot read {what} '{p}': {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise GeometryError(f"{what} '{p}' is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                            "is it a binary file?") from None
    try:
        return yaml.safe_load(text)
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

"""Reading the project's YAML files (geometries, calibrated models, as-built cells): one loader, one
error family. Every failure to read or parse a file (missing, unreadable, not UTF-8, not YAML, too
large) is a `GeometryError` naming the file, never another exception."""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hexapod_ros.core.errors import GeometryError, HexapodError

T = TypeVar("T")
MAX_FILE_BYTES = 16 * 2**20  # a geometry is a few kB; a larger file is a mistake, not a machine


# Reading a user's file without trusting it: a regular file only, through a bounded reader. A size
# from stat is no bound (/dev/zero, a FIFO or a /proc file read 0 and never end).
CHUNK = 1 << 16


def read_bounded(path: str | Path, limit: int, what: str, error: type[HexapodError]) -> bytes:
    """The bytes of the regular file at `path`, at most `limit` of them; else `error` naming the file.

    The file is opened without blocking (a FIFO with no writer would hold the open forever) and checked
    on the open descriptor (no swap between the check and the read)."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"cannot read {what} '{p}': {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"cannot read {what} '{p}': it is a directory")
        if not stat.S_ISREG(st.st_mode):
            kind = ("a character device" if stat.S_ISCHR(st.st_mode) else "a block device" if stat.S_ISBLK(st.st_mode)
                    else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                    else "not a regular file")
            raise error(f"cannot read {what} '{p}': it is {kind}, not a regular file")
        if st.st_size > limit:
            raise error(f"{what} '{p}' is {st.st_size / 2**20:.1f} MiB; a {what} is at most {limit / 2**20:.1f} MiB")
        os.set_blocking(fd, True)
        parts: list[bytes] = []
        got = 0
        while True:
            chunk = os.read(fd, min(CHUNK, limit + 1 - got))
            if not chunk:
                break
            parts.append(chunk)
            got += len(chunk)
            if got > limit:
                raise error(f"{what} '{p}' goes on past {limit / 2**20:.1f} MiB (its size read {st.st_size} bytes): "
                            f"a {what} is at most {limit / 2**20:.1f} MiB")
        return b"".join(parts)
    except OSError as exc:
        raise error(f"cannot read {what} '{p}': {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def read_bounded_text(path: str | Path, limit: int, what: str, error: type[HexapodError], hint: str = "") -> str:
    """`read_bounded` decoded as UTF-8; a file that is not UTF-8 is `error` naming the byte."""
    data = read_bounded(path, limit, what, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} '{Path(path)}' is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                    + (hint or "is it a binary file?")) from None


def private_dir() -> Path:
    """Where the project keeps a cell's secrets: $ROS_HOME/hexapod_ros ($ROS_HOME defaults to ~/.ros, as
    ROS's logging does)."""
    home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return Path(home) / "hexapod_ros"


def create_private_file(path: str | Path, text: str) -> Path:
    """Write `text` to a new file at `path` that only its owner may read (0600, its folder 0700); an
    existing file is kept. Atomic: written to a file of its own and linked into place, so a process
    reading at the same moment finds the whole text or no file."""
    import secrets

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    if p.exists():
        return p
    tmp = p.with_name(f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        try:
            os.link(tmp, p)
        except FileExistsError:
            pass
    finally:
        tmp.unlink(missing_ok=True)
    return p


def read_private_text(path: str | Path, field: str, limit: int = 4096) -> str:
    """The text (stripped) of a secret's file: a regular file no one but its owner may read, at most
    `limit` bytes; else ConfigurationError naming `field` and the file."""
    from hexapod_ros.core.errors import ConfigurationError

    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise ConfigurationError(f"{field} '{p}': cannot read it ({exc.strerror or exc})") from None
    if stat.S_ISREG(st.st_mode) and st.st_mode & 0o077:
        raise ConfigurationError(f"{field} '{p}' has mode {stat.S_IMODE(st.st_mode):04o}: others may read the "
                                 "secret; make it 0600 (chmod 600)")
    return read_bounded_text(p, limit, field, ConfigurationError).strip()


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

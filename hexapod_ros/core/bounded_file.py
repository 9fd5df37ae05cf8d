"""Reading a user's file without trusting it: a regular file only, read through a bounded reader.

A file's size as `stat` reports it is no bound: `/dev/zero`, a FIFO or a file under /proc read 0 and
never end, and a file can grow while it is read. Every file the project reads on a user's word (a
geometry, a model, an as-built cell, a tracker export) goes through `read_bounded`: refused unless it
is a regular file, and refused as soon as more than `limit` bytes have come, whatever the size said.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from hexapod_ros.core.errors import HexapodError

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

"""rosbag2 bags (metadata version 9, MCAP storage) written and read with rosbags, no rclpy.

Writing: `BagWriter` takes serialized CDR messages as they arrive from rclpy (raw subscriptions)
and writes them with rosbags' MCAP writer. Our own message types (hexapod_interfaces) are
registered from their .msg files so that every reader finds their definitions in the file. Each
MCAP chunk (about 1 MiB) is flushed to disk when it closes, so after a crash (SIGKILL, power loss)
every message up to the last complete chunk survives; `recover()` rebuilds such a bag (no
metadata.yaml, no MCAP summary) into a readable one.

Reading: `read_messages()` with rosbags' AnyReader and the same type store.
"""

from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

CUSTOM_PACKAGE = "hexapod_interfaces"


class BagError(ValueError):
    """A bag that cannot be written or read; the message says which and why."""


def interface_msg_dirs() -> list[Path]:
    """Directories holding hexapod_interfaces' .msg files: the source tree, then install prefixes."""
    import sys

    cands = [Path(__file__).resolve().parent.parent.parent / "msg_defs" / "msg"]
    prefixes = [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), os.environ.get("VIRTUAL_ENV", ""), sys.prefix]
    cands += [Path(p) / "share" / CUSTOM_PACKAGE / "msg" for p in prefixes if p]
    return [d for d in cands if d.is_dir()]


def make_typestore() -> Any:
    """ROS 2 Jazzy types plus hexapod_interfaces' messages."""
    store = get_typestore(Stores.ROS2_JAZZY)
    dirs = interface_msg_dirs()
    if not dirs:
        raise BagError(f"cannot find the {CUSTOM_PACKAGE} .msg files (msg_defs/msg or <prefix>/share)")
    types: dict[str, Any] = {}
    for f in sorted(dirs[0].glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(encoding="utf-8"), f"{CUSTOM_PACKAGE}/msg/{f.stem}"))
    store.register(types)
    return store


@dataclass
class _Conn:
    conn: Any
    count: int = 0


class BagWriter:
    """One bag directory `path` (must not exist). Use as a context manager or call close()."""

    def __init__(self, path: Path, typestore: Any | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"bag directory '{self.path}' already exists; choose a new run id")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.store = typestore if typestore is not None else make_typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._conns: dict[str, _Conn] = {}
        self._chunks = 0
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, offered_qos_yaml: str = "") -> None:
        """Declare a topic once, with its ROS type name (pkg/msg/Type) and the offered QoS."""
        if topic in self._conns:
            return
        if msgtype not in self.store.fielddefs:
            raise BagError(f"topic {topic}: message type {msgtype} unknown to the bag's type store")
        kwargs: dict[str, Any] = {"typestore": self.store}
        if offered_qos_yaml:
            kwargs["offered_qos_profiles"] = offered_qos_yaml
        conn = self.writer.add_connection(topic, msgtype, **kwargs)
        self._conns[topic] = _Conn(conn)

    def write(self, topic: str, timestamp_ns: int, cdr: bytes) -> None:
        c = self._conns.get(topic)
        if c is None:
            raise BagError(f"topic {topic} was not added to the bag")
        self.writer.write(c.conn, int(timestamp_ns), cdr)
        c.count += 1
        storage = getattr(self.writer, "storage", None)
        chunks = len(getattr(storage, "chunks", []))
        if chunks != self._chunks:  # a chunk was just completed: push it to disk
            self._chunks = chunks
            bio = getattr(storage, "bio", None)
            if bio is not None:
                bio.flush()
                os.fsync(bio.fileno())

    @property
    def counts(self) -> dict[str, int]:
        return {t: c.count for t, c in self._conns.items()}

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_messages(path: Path, topics: list[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, timestamp ns, deserialized message) in time order, with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader

    store = make_typestore()
    try:
        with AnyReader([Path(path)], default_typestore=store) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, t, raw in reader.messages(connections=conns):
                yield conn.topic, t, reader.deserialize(raw, conn.msgtype)
    except Exception as exc:  # rosbags raises several types; the caller gets one
        if isinstance(exc, BagError):
            raise
        raise BagError(f"cannot read bag '{path}': {exc}") from exc


def recover(path: Path) -> tuple[Path, int]:
    """Rebuild a bag cut short (no metadata.yaml, MCAP without summary, possibly a torn last chunk)
    into `<path>-recovered`: every message of every complete chunk, with its channel and schema.
    Returns (new path, messages recovered)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"no .mcap file in '{path}'")
    out = path.with_name(path.name + "-recovered")
    if out.exists():
        shutil.rmtree(out)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    store = make_typestore()
    n = 0
    with BagWriter(out, store) as w:
        for f in files:
            with open(f, "rb") as fh:
                try:
                    for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                        if isinstance(rec, Schema):
                            schemas[rec.id] = rec
                        elif isinstance(rec, Channel):
                            channels[rec.id] = rec
                            sch = schemas.get(rec.schema_id)
                            if sch is not None:
                                w.add_topic(rec.topic, sch.name)
                        elif isinstance(rec, Message) and rec.channel_id in channels:
                            w.write(channels[rec.channel_id].topic, rec.log_time, rec.data)
                            n += 1
                except (McapError, EOFError, ValueError, OSError, AssertionError, struct.error):
                    pass  # the torn end of the file: everything before it is kept
    return out, n

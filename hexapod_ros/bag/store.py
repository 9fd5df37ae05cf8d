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
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hexapod_ros.core.errors import BagError

CUSTOM_PACKAGE = "hexapod_interfaces"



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


#: the chunk compressions a recording can have: "zstd" (the default: a campaign with the pose test is about
#: 10 MB of chunks uncompressed) or "none"; every reader here (rosbags, mcap, core's record scan) reads both
CHUNK_COMPRESSIONS = ("zstd", "none")


class BagWriter:
    """One bag directory `path` (must not exist). Use as a context manager or call close().

    Chunks close at `chunk_bytes` (rosbags' 1 MiB of records) or when the open one is `chunk_seconds` old
    (at the next write or `flush_due()`), whichever comes first; each closed chunk is compressed
    (`compression`), carries the CRC-32 of its uncompressed records and is pushed to disk (fsync), and
    every chunk repeats the schema and channel definitions, so a crash loses at most about `chunk_seconds`
    and a damaged chunk only itself."""

    def __init__(self, path: Path, typestore: Any | None = None, chunk_seconds: float = 1.0,
                 clock: Callable[[], float] = time.monotonic, compression: str = "zstd") -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"bag directory '{self.path}' already exists; choose a new run id")
        if not (0.0 < chunk_seconds < 3600.0):
            raise BagError(f"chunk_seconds must be in (0, 3600) s, got {chunk_seconds}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.store = typestore if typestore is not None else make_typestore()
        if compression not in CHUNK_COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(CHUNK_COMPRESSIONS)}, got '{compression}'")
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":  # each MCAP chunk compressed (rosbag2's MCAP presets do the same)
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.compression = compression
        self.writer.open()
        self.chunk_seconds = chunk_seconds
        self._clock = clock  # s, monotonic: the age of the open chunk
        self._conns: dict[str, _Conn] = {}
        self._chunk_opened: float | None = None  # monotonic time of the open chunk's first message
        self.chunks_closed = 0
        storage = getattr(self.writer, "storage", None)
        if storage is None or not hasattr(storage, "close_chunk"):
            raise BagError("this rosbags' MCAP writer has no chunk API (rosbags 0.11 expected)")
        self._storage: Any = storage
        self._close_chunk_plain = self._storage.close_chunk
        self._storage.close_chunk = self._close_chunk  # also used by the writer's own close()
        self.closed = False

    def _close_chunk(self) -> None:
        """rosbags' close_chunk, then: the CRC-32 of the chunk's records written into its header (rosbags
        writes 0: no check), the chunk pushed to disk, and the definitions repeated in the next chunk."""
        from rosbags.rosbag2.storage_mcap import write_channel, write_schema

        st = self._storage
        records = st.chunk.bio.getvalue()
        crc = zlib.crc32(records)
        start = st.bio.tell()
        self._close_chunk_plain()
        end = st.bio.tell()
        # the chunk record just written starts at `start` (rosbags' layout; the tests read the CRC back
        # with the mcap library): opcode, record length, start/end time, uncompressed size, then the CRC
        st.bio.seek(start + 1 + 8 + 24)
        st.bio.write(struct.pack("<I", crc))
        st.bio.seek(end)
        st.bio.flush()
        os.fsync(st.bio.fileno())
        self.chunks_closed += 1
        self._chunk_opened = None
        for schema in st.schemas:
            write_schema(st.chunk.bio, schema)
        for channel in st.channels:
            write_channel(st.chunk.bio, channel, st.schemas)

    def flush_due(self) -> bool:
        """Close the open chunk if it is `chunk_seconds` old (call it from a timer: a recording with
        few messages still reaches the disk); True when a chunk was closed."""
        if self.closed or self._chunk_opened is None:
            return False
        if self._clock() - self._chunk_opened < self.chunk_seconds:
            return False
        self._storage.close_chunk()
        return True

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
        self.writer.write(c.conn, int(timestamp_ns), cdr)  # closes the chunk itself at 1 MiB
        c.count += 1
        if self._chunk_opened is None:
            if self._storage.chunk.msgs:  # this message opened a chunk
                self._chunk_opened = self._clock()
        else:
            self.flush_due()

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


def recover(path: Path) -> tuple[Path, int, list[Any]]:
    """Rebuild a bag cut short or damaged (no metadata.yaml, MCAP without summary, a torn last chunk,
    damaged chunks) into `<path>-recovered`: every message of every whole chunk (bag.mcap_scan), with
    its topic and type. Returns (new path, messages recovered, the scan reports saying what could not
    be read)."""
    from hexapod_ros.core.errors import McapScanError

    from .mcap_scan import scan_bag

    path = Path(path)
    out = path.with_name(path.name + "-recovered")
    try:
        scans = list(scan_bag(path))
    except McapScanError as exc:
        raise BagError(str(exc)) from None
    if out.exists():
        shutil.rmtree(out)
    store = make_typestore()
    n = 0
    with BagWriter(out, store) as w:
        for messages, _report in scans:
            for m in messages:
                try:
                    w.add_topic(m.topic, m.msgtype)
                except BagError:
                    continue  # a type this store does not know: counted as not recovered
                w.write(m.topic, m.log_time, m.data)
                n += 1
    return out, n, [r for _m, r in scans]

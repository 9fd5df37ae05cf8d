"""Reading what is whole in a damaged or cut MCAP file, chunk by chunk, and saying what was not.

A bag of the recorder is a sequence of chunks (about one a second), each with the CRC of its
records and the definitions of every channel (so that each stands alone). This scanner walks the
file record by record; a chunk whose length, decompression or CRC fails is skipped with a note
naming its byte offset and the reason, and the scan finds the next chunk whose CRC holds (so one
damaged chunk costs that chunk, not the rest of the file); a file cut short keeps every complete
chunk before the cut. Messages come out in log-time order with their topic and type, as bytes.

Bags written before chunk CRCs (CRC field 0) cannot have damage detected inside a chunk; the
report says so, and the readers of ours skip a chunk whose messages do not decode.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from hexapod_ros.core.errors import McapScanError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_DATA_END = 0x0F
KNOWN_OPS = set(range(0x01, 0x11))
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")



@dataclass
class ChunkNote:
    offset: int  # byte offset of the chunk record in the file
    reason: str


@dataclass
class ScanReport:
    """What a scan read and what it could not."""

    file: str
    size: int = 0
    chunks_read: int = 0
    chunks_without_crc: int = 0
    skipped: list[ChunkNote] = field(default_factory=list)  # damaged chunks and unreadable stretches
    torn_tail_bytes: int = 0  # bytes after the last whole record (a file cut short)
    summary_present: bool = False
    messages: int = 0
    undecodable: list[ChunkNote] = field(default_factory=list)  # chunks dropped by a reader: messages did not decode

    @property
    def damaged(self) -> bool:
        return bool(self.skipped or self.torn_tail_bytes or self.undecodable)

    def describe(self) -> str:
        parts = [f"{self.file}: {self.messages} messages from {self.chunks_read} whole chunks"]
        for n in self.skipped:
            parts.append(f"skipped bytes from {n.offset}: {n.reason}")
        for n in self.undecodable:
            parts.append(f"dropped chunk at byte {n.offset}: {n.reason}")
        if self.torn_tail_bytes:
            parts.append(f"the last {self.torn_tail_bytes} bytes are a torn record (file cut short)")
        if self.chunks_without_crc:
            parts.append(f"{self.chunks_without_crc} chunks carry no CRC: damage inside them cannot be detected")
        return "; ".join(parts)


@dataclass(frozen=True)
class RawMessage:
    topic: str
    msgtype: str
    log_time: int  # ns
    data: bytes
    chunk_offset: int  # -1 outside chunks


class _Body:
    """Bounds-checked reading of one record's body."""

    def __init__(self, buf: bytes | memoryview, start: int = 0, end: int | None = None) -> None:
        self.buf, self.pos, self.end = buf, start, len(buf) if end is None else end

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > self.end:
            raise McapScanError(f"record field of {n} bytes runs past its record")
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def u16(self) -> int:
        return int(_U16.unpack(self.take(2))[0])

    def u32(self) -> int:
        return int(_U32.unpack(self.take(4))[0])

    def u64(self) -> int:
        return int(_U64.unpack(self.take(8))[0])

    def string(self) -> str:
        return self.take(self.u32()).decode("utf-8")


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return bytes(lz4.frame.decompress(data))
    raise McapScanError(f"unknown chunk compression '{compression}'")


class _Scan:
    def __init__(self, buf: bytes, report: ScanReport) -> None:
        self.buf, self.report = buf, report
        self.schemas: dict[int, str] = {}  # schema id -> type name
        self.channels: dict[int, tuple[str, int]] = {}  # channel id -> (topic, schema id)
        self.pending: list[tuple[int, int, bytes, int]] = []  # (channel id, log time, data, chunk offset)

    def _chunk(self, at: int, length: int) -> tuple[list[tuple[int, bytes]], bool] | str:
        """The inner records of the chunk record at `at`, or why not."""
        try:
            b = _Body(self.buf, at + 9, at + 9 + length)
            b.u64(), b.u64()  # message start / end time
            usize, crc = b.u64(), b.u32()
            compression = b.string()
            data = b.take(b.u64())
            if usize > 1 << 31:
                return f"uncompressed size {usize} is implausible"
            raw = _decompress(data, compression, usize)
        except (McapScanError, ValueError, UnicodeDecodeError, struct.error, RuntimeError, OSError) as exc:
            return f"chunk record unreadable ({exc})"
        except Exception as exc:  # zstandard/lz4 raise their own error types
            return f"chunk does not decompress ({type(exc).__name__}: {exc})"
        if len(raw) != usize:
            return f"chunk decompresses to {len(raw)} bytes, its header says {usize}"
        if crc and zlib.crc32(raw) != crc:
            return "chunk CRC mismatch (the data were damaged after writing)"
        inner: list[tuple[int, bytes]] = []
        pos = 0
        while pos < len(raw):
            if pos + 9 > len(raw):
                return "chunk's last inner record is torn"
            op = raw[pos]
            n = _U64.unpack_from(raw, pos + 1)[0]
            if op not in KNOWN_OPS or pos + 9 + n > len(raw):
                return f"inner record at chunk byte {pos} is malformed (opcode 0x{op:02x}, length {n})"
            inner.append((op, raw[pos + 9:pos + 9 + n]))
            pos += 9 + n
        return inner, crc != 0

    def _definition(self, op: int, body: bytes) -> None:
        b = _Body(body)
        if op == OP_SCHEMA:
            sid = b.u16()
            self.schemas[sid] = b.string()
        elif op == OP_CHANNEL:
            cid, sid = b.u16(), b.u16()
            self.channels[cid] = (b.string(), sid)

    def _message(self, body: bytes, chunk_offset: int) -> None:
        b = _Body(body)
        cid, _seq, log_time, _pub = b.u16(), b.u32(), b.u64(), b.u64()
        self.pending.append((cid, log_time, bytes(body[b.pos:]), chunk_offset))

    def _resync(self, start: int) -> int:
        """The offset of the next chunk record at or after `start` whose CRC holds, or the start of the
        summary (data-end record), or the end of the file."""
        buf = self.buf
        at = start
        while True:
            at = buf.find(b"\x06", at)
            if at < 0 or at + 9 > len(buf):
                end = buf.find(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", start)
                return end if end >= 0 else len(buf)
            n = _U64.unpack_from(buf, at + 1)[0]
            if at + 9 + n <= len(buf):
                got = self._chunk(at, n)
                if not isinstance(got, str) and got[1]:  # a CRC-checked chunk: a real record boundary
                    return at
            at += 1

    def run(self) -> None:
        buf, rep = self.buf, self.report
        pos = len(MAGIC)
        while pos < len(buf):
            if pos + 9 > len(buf):
                rep.torn_tail_bytes = len(buf) - pos
                return
            op = buf[pos]
            n = _U64.unpack_from(buf, pos + 1)[0]
            if op not in KNOWN_OPS:
                nxt = self._resync(pos + 1)
                rep.skipped.append(ChunkNote(pos, f"{nxt - pos} bytes unreadable (no record starts here)"))
                pos = nxt
                continue
            if pos + 9 + n > len(buf):
                if op == OP_CHUNK or n > len(buf):
                    nxt = self._resync(pos + 1)
                    if nxt >= len(buf):
                        rep.torn_tail_bytes = len(buf) - pos
                        return
                    rep.skipped.append(ChunkNote(pos, f"record length {n} runs past the end of the file"))
                    pos = nxt
                    continue
                rep.torn_tail_bytes = len(buf) - pos
                return
            if op == OP_CHUNK:
                got = self._chunk(pos, n)
                if isinstance(got, str):
                    nxt = pos + 9 + n
                    # a damaged length field sends the walk astray: find the next sound chunk instead
                    if nxt < len(buf) and (buf[nxt] not in KNOWN_OPS or nxt + 9 > len(buf)):
                        nxt = self._resync(pos + 1)
                    rep.skipped.append(ChunkNote(pos, got))
                    pos = nxt
                    continue
                inner, has_crc = got
                rep.chunks_read += 1
                rep.chunks_without_crc += 0 if has_crc else 1
                try:
                    for iop, body in inner:
                        if iop in (OP_SCHEMA, OP_CHANNEL):
                            self._definition(iop, body)
                        elif iop == OP_MESSAGE:
                            self._message(body, pos)
                except (McapScanError, ValueError, UnicodeDecodeError, struct.error) as exc:
                    rep.chunks_read -= 1
                    self.pending = [m for m in self.pending if m[3] != pos]
                    rep.skipped.append(ChunkNote(pos, f"chunk records unreadable ({exc})"))
            elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                try:
                    body = bytes(buf[pos + 9:pos + 9 + n])
                    if op == OP_MESSAGE:
                        self._message(body, -1)
                    else:
                        self._definition(op, body)
                except (McapScanError, ValueError, UnicodeDecodeError, struct.error) as exc:
                    rep.skipped.append(ChunkNote(pos, f"record unreadable ({exc})"))
            elif op == OP_DATA_END:
                rep.summary_present = True
            elif op == OP_FOOTER:
                return
            pos += 9 + n


def scan(path: str | Path) -> tuple[list[RawMessage], ScanReport]:
    """Every message in the whole chunks (and unchunked records) of one MCAP file, in log-time order,
    and the report of what could not be read."""
    p = Path(path)
    try:
        buf = p.read_bytes()
    except OSError as exc:
        raise McapScanError(f"cannot read '{p}': {exc.strerror or exc}") from None
    if not buf.startswith(MAGIC):
        raise McapScanError(f"'{p}' is not an MCAP file (no MCAP magic at its start)")
    report = ScanReport(str(p), size=len(buf))
    sc = _Scan(buf, report)
    sc.run()
    out: list[RawMessage] = []
    orphans = 0
    for cid, t, data, chunk in sc.pending:
        ch = sc.channels.get(cid)
        typ = sc.schemas.get(ch[1]) if ch else None
        if ch is None or typ is None:
            orphans += 1
            continue
        out.append(RawMessage(ch[0], typ, t, data, chunk))
    if orphans:
        report.skipped.append(ChunkNote(-1, f"{orphans} messages whose channel definition was lost"))
    out.sort(key=lambda m: m.log_time)
    report.messages = len(out)
    return out, report


def scan_bag(path: str | Path) -> Iterator[tuple[list[RawMessage], ScanReport]]:
    """scan() of every .mcap file of a bag directory (or of one .mcap file)."""
    p = Path(path)
    files = sorted(p.glob("*.mcap")) if p.is_dir() else [p]
    if not files:
        raise McapScanError(f"no .mcap file in '{p}'")
    for f in files:
        yield scan(f)

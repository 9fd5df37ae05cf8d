"""Damaged and cut bags (issue 12 §3-4): chunk CRCs written and checked, chunks closed by time, a
damaged chunk skipped by name, a cut bag keeping what came before the cut, nothing silently wrong.

The oracles are the mcap library's own record reader (chunks, their CRCs, their messages) and the
intact bag's records: no reading of a damaged bag may return a record the intact bag does not hold."""

from __future__ import annotations

import json
import subprocess
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zstandard

from conftest import VENV_BIN
from hexapod_ros.bag.campaign_reader import read_campaign
from hexapod_ros.bag.store import BagWriter, make_typestore, read_messages, recover
from hexapod_ros.core.errors import BagError

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "bags" / "sample-campaign"


class FakeClock:
    """The writer's chunk clock, advanced by the test."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _calibration_end_ns() -> int:
    """The sample's time when its pose test starts: before it, the five calibration steps (about 600
    events and measurements; the ISO tests' thousands of continuous samples after it add nothing here)."""
    return int(next(e.stamp for e in read_campaign(SAMPLE).events if e.step == "pose_test") * 1e9)


def _sample_messages() -> int:
    end = _calibration_end_ns()
    return sum(1 for _topic, t, _raw in read_messages(SAMPLE, ["/hexapod/calibration/events", "/tracker/measurements"])
               if t < end)


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample campaign's events and measurements of its calibration steps re-recorded by our writer,
    40 ms of chunk clock a message: about 25 chunks."""
    from rosbags.highlevel import AnyReader

    out = tmp_path_factory.mktemp("bags") / "chunked"
    clock = FakeClock()
    store = make_typestore()
    end = _calibration_end_ns()
    with AnyReader([SAMPLE], default_typestore=store) as reader, BagWriter(out, store, 1.0, clock) as w:
        conns = [c for c in reader.connections if c.topic in ("/hexapod/calibration/events", "/tracker/measurements")]
        for conn, t, raw in reader.messages(connections=conns):
            if t >= end:
                break
            w.add_topic(conn.topic, conn.msgtype)
            w.write(conn.topic, t, raw)
            clock.t += 0.04
    return out


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def _chunks(data: bytes) -> list[tuple[Any, list[Any]]]:
    """(Chunk, its records) of every chunk the mcap library reads in order, up to the first damage."""
    import io

    from mcap.reader import breakup_chunk
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    out = []
    try:
        for rec in StreamReader(io.BytesIO(data), emit_chunks=True).records:
            if isinstance(rec, Chunk):
                out.append((rec, breakup_chunk(rec)))
    except Exception:  # the torn end
        pass
    return out


def _raw_records(bag: Path) -> tuple[set[tuple[Any, ...]], set[tuple[Any, ...]], list[str]]:
    """The event and measurement records the campaign reader takes from a bag (before they are
    grouped into poses), hashable, and its notes on damage."""
    from hexapod_ros.bag.campaign_reader import _records, _scanned_messages

    messages, notes, _info = _scanned_messages(bag)
    events, points, _temps, _n = _records(iter(messages))
    ev = {(e.stamp, e.step, e.event, e.index, e.label, e.commanded_position.tobytes(), e.commanded_rotation.tobytes(),
           e.commanded_legs.tobytes()) for e in events}
    pts = {(p.stamp, p.name, p.point.tobytes(), p.covariance.tobytes()) for p in points}
    return ev, pts, notes


def test_every_chunk_has_its_crc_and_its_definitions_and_both_readers_read_it(chunked: Path) -> None:
    from mcap.reader import make_reader
    from mcap.records import Channel, Message, Schema
    from mcap_ros2.decoder import DecoderFactory

    data = _mcap(chunked).read_bytes()
    chunks = _chunks(data)
    assert len(chunks) >= 8, len(chunks)  # closed by time: ~1 s of the run each
    for chunk, records in chunks:
        assert chunk.compression == "zstd" and chunk.uncompressed_size > len(chunk.data)  # the default: compressed
        raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        assert chunk.uncompressed_crc != 0 and chunk.uncompressed_crc == zlib.crc32(raw)  # of the records
        assert any(isinstance(r, Schema) for r in records) and any(isinstance(r, Channel) for r in records)
    n_chunked = sum(isinstance(r, Message) for _c, rs in chunks for r in rs)
    n_sample = _sample_messages()
    assert n_chunked == n_sample == sum(1 for _ in read_messages(chunked))  # rosbags checks the CRCs
    with open(_mcap(chunked), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert sum(1 for _ in reader.iter_decoded_messages()) == n_sample


def test_the_recorder_closes_chunks_by_time() -> None:
    """A slow trickle of messages still reaches the disk within about chunk_seconds."""
    import tempfile

    clock = FakeClock()
    with tempfile.TemporaryDirectory() as d:
        w = BagWriter(Path(d) / "b", clock=clock, chunk_seconds=1.0)
        w.add_topic("/x", "std_msgs/msg/String")
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String

        w.write("/x", 1, serialize_message(String(data="a")))
        assert not w.flush_due() and w.chunks_closed == 0
        clock.t = 1.01
        assert w.flush_due() and w.chunks_closed == 1  # the timer's call, no message needed
        data = _mcap(Path(d) / "b").read_bytes()
        assert len(_chunks(data)) == 1  # on disk while the bag is still open
        w.close()


@pytest.mark.parametrize("share", [0.10, 0.50, 0.90])
def test_a_cut_bag_keeps_what_came_before_the_cut(chunked: Path, tmp_path: Path, share: float) -> None:
    intact = read_campaign(chunked)
    data = _mcap(chunked).read_bytes()
    cut_dir = tmp_path / f"cut{int(share * 100)}"
    cut_dir.mkdir()
    (cut_dir / "cut.mcap").write_bytes(data[: int(len(data) * share)])
    whole = _chunks(data[: int(len(data) * share)])
    end_time = max(c.message_end_time for c, _ in whole)
    n_whole = sum(1 for _c, rs in whole for r in rs if type(r).__name__ == "Message")
    got = read_campaign(cut_dir)
    assert got.partial and "torn" in got.warnings[0]
    # every step the intact campaign completed before the last whole chunk's end is complete here
    from rosbags.highlevel import AnyReader

    done_before = set()
    with AnyReader([chunked], default_typestore=make_typestore()) as r:
        conns = [c for c in r.connections if c.topic == "/hexapod/calibration/events"]
        for conn, t, raw in r.messages(connections=conns):
            ev = r.deserialize(raw, conn.msgtype)
            if ev.event == "completed" and t <= end_time:
                done_before.add(ev.step)
    assert done_before <= set(got.steps_completed) <= set(intact.steps_completed)
    # recovery: exactly the messages of the whole chunks, counted by the mcap library
    _out, n, reports = recover(cut_dir)
    assert n == n_whole and reports[0].torn_tail_bytes > 0
    cli = subprocess.run([str(VENV_BIN / "hexapod"), "bag-recover", str(cut_dir), "--json"], capture_output=True,
                         text=True, timeout=120)
    assert cli.returncode == 0 and json.loads(cli.stdout)["messages"] == n_whole


def test_a_torn_compressed_chunk_at_any_byte_or_a_flipped_byte_anywhere_recovers_the_whole_chunks(
        chunked: Path, tmp_path: Path) -> None:
    """Issue 36 §5: a recovery once failed with a KeyError after a SIGKILL (60 kills of benchmarks/bench_reliability.py
    did not reproduce it; the benchmark now keeps any bag it cannot recover). The shape first suspected, a zstd chunk
    torn anywhere in it: the bag cut at 150 places in its last two chunks and at 30 places before, and one byte
    flipped at 40 places. Every recovery either recovers or says why as a BagError (never another exception); a
    cut one recovers exactly the messages of the whole chunks before the cut (the mcap library's count)."""
    from hexapod_ros.core.errors import BagError

    data = _mcap(chunked).read_bytes()
    whole = _chunks(data)
    assert len(whole) >= 4 and all(c.compression == "zstd" for c, _ in whole)
    ends = [data.rfind(c.data) + len(c.data) for c, _ in whole]  # each chunk's last byte + 1
    starts = [data.rfind(c.data) for c, _ in whole]
    span = ends[-1] + 40 - (starts[-2] - 40)
    cuts = sorted(set(range(starts[-2] - 40, ends[-1] + 40, max(1, span // 150)))
                  | set(range(16, starts[-2], max(1, starts[-2] // 30))))
    rng = np.random.default_rng(36)
    flips = sorted(int(k) for k in rng.integers(8, len(data), 40))
    for kind, at in [("cut", c) for c in cuts] + [("flip", f) for f in flips]:
        d = tmp_path / f"{kind}{at}"
        d.mkdir()
        torn = data[:at] if kind == "cut" else data[:at] + bytes([data[at] ^ 0x5A]) + data[at + 1:]
        (d / "b.mcap").write_bytes(torn)
        try:
            _out, n, _reports = recover(d)
        except BagError:
            continue
        if kind == "cut":
            expected = sum(1 for _c, rs in _chunks(torn) for r in rs if type(r).__name__ == "Message")
            assert n == expected, (at, n, expected)


def test_nothing_recovered_is_a_failure(tmp_path: Path, chunked: Path) -> None:
    d = tmp_path / "stub"
    d.mkdir()
    (d / "stub.mcap").write_bytes(_mcap(chunked).read_bytes()[:40])
    cli = subprocess.run([str(VENV_BIN / "hexapod"), "bag-recover", str(d)], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 1 and "recovered 0 messages" in cli.stdout
    with pytest.raises(BagError, match="no readable calibration events"):
        read_campaign(d)


def _flip(data: bytes, pos: int, mask: int) -> bytes:
    b = bytearray(data)
    b[pos] ^= mask
    return bytes(b)


@pytest.mark.parametrize("kind", ["bit", "byte"])
def test_damage_is_skipped_by_name_and_never_silently_changes_a_result(chunked: Path, tmp_path: Path,
                                                                       kind: str) -> None:
    """25 single-bit flips, then 25 whole-byte flips, anywhere in the data: every reading is the
    intact records or a named, partial subset of them; never a changed record, never a traceback."""
    ev0, pts0, notes0 = _raw_records(chunked)
    assert not notes0 and len(ev0) > 50 and len(pts0) > 100
    data = _mcap(chunked).read_bytes()
    rng = np.random.default_rng(12 if kind == "bit" else 13)
    summary_start = data.rfind(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")
    d = tmp_path / "flip"
    d.mkdir()
    found = 0
    for _ in range(25):
        pos = int(rng.integers(8, summary_start))
        mask = 1 << int(rng.integers(0, 8)) if kind == "bit" else 0xFF
        (d / "flip.mcap").write_bytes(_flip(data, pos, mask))
        ev, pts, notes = _raw_records(d)
        assert ev <= ev0 and pts <= pts0, f"flip at byte {pos} changed a record"
        if (ev, pts) != (ev0, pts0):
            assert notes, f"flip at byte {pos} lost records without a word"
            found += 1
        try:
            got = read_campaign(d)
        except BagError:
            continue
        assert got.partial == bool(notes)
    assert found >= 20  # almost every flip lands in a chunk's records: each is found by its CRC


def test_calibrate_on_a_damaged_bag_is_partial_with_the_damage_named(chunked: Path, tmp_path: Path) -> None:
    data = _mcap(chunked).read_bytes()
    d = tmp_path / "damaged"
    d.mkdir()
    (d / "damaged.mcap").write_bytes(_flip(data, len(data) // 2, 0x10))
    res = subprocess.run([str(VENV_BIN / "hexapod"), "calibrate", str(d), "--out", str(tmp_path / "m.yaml"),
                          "--report", str(tmp_path / "rep")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 3, res.stderr
    assert "Traceback" not in res.stderr and "CRC mismatch" in res.stdout


def test_bag_recover_of_what_is_not_a_bag_is_bad_input(tmp_path: Path) -> None:
    """Issue 12 §12: `hexapod bag-recover` exit 2 with one line for a missing path or a file that is no MCAP."""
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk.mcap").write_bytes(b"not a bag" * 50)
    for target in (tmp_path / "missing", junk, tmp_path):
        res = subprocess.run([str(VENV_BIN / "hexapod"), "bag-recover", str(target)], capture_output=True, text=True,
                             timeout=60)
        assert res.returncode == 2, (target, res.returncode, res.stdout, res.stderr)
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1

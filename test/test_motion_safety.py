"""Issue 25: one motion at a time and STOP (core.motion.arbiter), the guard's seal (core.motion.seal), and
the loaders against files that never end (core.bounded_file, core.config_file).

Oracles: streams built here in closed form (a line in leg space at a known speed), HMAC recomputed with
hashlib, and the files' own nature (a character device, a FIFO, an alias bomb)."""

from __future__ import annotations

import hashlib
import hmac
import os
import resource
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.errors import ConfigurationError, GeometryError, PointFileError
from hexapod_ros.core.motion.arbiter import ArbiterLimits, MotionArbiter
from hexapod_ros.core.motion.seal import (
    CHANNEL_SEGMENT,
    CHANNEL_SETPOINT,
    Sealer,
    Verifier,
    create_key,
    load_key,
    segment_content,
    setpoint_content,
)

X0 = np.full(6, 1.397)


def line(t: np.ndarray, speed: float, direction: np.ndarray) -> np.ndarray:
    """Leg lengths (N, 6) of a stream moving at `speed` m/s along `direction` (6,) from X0."""
    return X0 + speed * t[:, None] * direction[None, :]


def test_one_stream_passes_and_a_second_interleaved_one_is_refused() -> None:
    arb = MotionArbiter()
    dt = 0.02
    t = np.arange(50) * dt
    a = line(t, 0.01, np.ones(6) / np.sqrt(6))  # jog 1: 10 mm/s
    b = line(t + 0.005, 0.01, np.eye(6)[2])  # jog 2 on another axis, 5 ms later
    b[:, 0] += 2e-3  # started 2 mm away
    taken_a = taken_b = 0
    for k in range(t.size):
        ok, _ = arb.offer_setpoint(t[k], t[k] + 0.1, a[k])
        taken_a += ok
        ok, why = arb.offer_setpoint(t[k] + 0.005, t[k] + 0.105, b[k])
        taken_b += ok
        if not ok:
            assert "second setpoint stream" in why
    assert (taken_a, taken_b) == (50, 0)
    assert arb.refused == 50 and arb.motion(t[-1]) == "stream"


def test_stop_refuses_the_stream_until_it_falls_silent_then_a_new_motion_moves() -> None:
    arb = MotionArbiter(ArbiterLimits(stream_gap=0.5))
    t = np.arange(100) * 0.02
    x = line(t, 0.01, np.eye(6)[0])
    for k in range(40):
        assert arb.offer_setpoint(t[k], t[k], x[k])[0]
    arb.stop(t[39] + 0.001, "operator")
    assert arb.stops == 1 and arb.motion(t[40]) == ""
    for k in range(40, 100):  # the stream ignores STOP and goes on: every setpoint refused
        ok, why = arb.offer_setpoint(t[k], t[k], x[k])
        assert not ok and "STOP" in why
    # silence, then a new motion from where the legs are
    t_new = t[-1] + 0.6
    assert arb.offer_setpoint(t_new, t_new, x[39])[0]
    assert arb.stream_live(t_new)


def test_trajectories_one_at_a_time_and_a_stopped_one_never_resumes() -> None:
    arb = MotionArbiter()
    assert arb.offer_segment(0.0, 7, 2.0)[0]
    assert arb.offer_segment(0.5, 7, 4.0)[0]  # its next segment
    ok, why = arb.offer_segment(0.6, 8, 3.0)
    assert not ok and "trajectory 7 is executing" in why
    ok, why = arb.offer_setpoint(0.7, 0.8, X0)
    assert not ok and "trajectory 7" in why
    arb.stop(1.0, "driver STOPPING")
    ok, why = arb.offer_segment(1.1, 7, 5.0)
    assert not ok and "stopped" in why
    assert arb.offer_segment(1.2, 9, 3.0)[0]  # a new goal after STOP
    arb2 = MotionArbiter()
    assert arb2.offer_setpoint(0.0, 0.2, X0)[0]  # stamped ahead: still due
    ok, why = arb2.offer_segment(0.1, 3, 1.0)
    assert not ok and "setpoint stream" in why
    assert arb2.offer_segment(0.7, 3, 1.0)[0]  # the stream has ended


def test_crossing_streams_never_reach_the_driver_as_a_jump() -> None:
    """Two jogs that cross (one passes through the other's positions): whatever is forwarded is one
    motion: no sample off the forwarded stream by more than max_jump, no speed change beyond the limit."""
    lim = ArbiterLimits()
    arb = MotionArbiter(lim)
    t = np.arange(100) * 0.02
    d = np.ones(6) / np.sqrt(6)
    a, b = line(t, 0.01, d), line(t + 0.005, 0.01, -d) + 4e-3
    fwd: list[tuple[float, np.ndarray]] = []
    for k in range(t.size):
        for stamp, x in ((t[k] + 0.1, a[k]), (t[k] + 0.105, b[k])):
            if arb.offer_setpoint(stamp - 0.1, stamp, x)[0]:
                fwd.append((stamp, x))
    ts = np.array([f[0] for f in fwd])
    xs = np.array([f[1] for f in fwd])
    v = np.diff(xs, axis=0) / np.diff(ts)[:, None]
    assert np.all(np.abs(np.diff(v, axis=0)) <= lim.max_velocity_change + 1e-9)
    assert len(fwd) >= 95  # one of them goes on


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.0, 0.049), rate=st.floats(20.0, 250.0), jump=st.floats(1.2e-3, 0.02),
       leg=st.integers(0, 5))
def test_a_coherent_stream_always_passes_and_a_jump_beyond_the_limit_never(speed: float, rate: float, jump: float,
                                                                          leg: int) -> None:
    """The limit where it binds: a line at any speed a stream may start at from rest (below
    max_velocity_change) and any rate is one motion; the same line with one sample
    displaced by more than max_jump (1 mm) on one leg is refused at that sample, and the line goes on."""
    arb = MotionArbiter()
    speed = min(speed, 0.99e-3 * rate)  # and its first step from rest within max_jump
    t = np.arange(30) / rate
    x = line(t, speed, np.eye(6)[leg])
    for k in range(15):
        assert arb.offer_setpoint(t[k], t[k], x[k])[0], k
    bad = x[15].copy()
    bad[leg] += jump
    assert not arb.offer_setpoint(t[15], t[15], bad)[0]
    for k in range(16, 30):
        assert arb.offer_setpoint(t[k], t[k], x[k])[0], k


# ---------------------------------------------------------------- the seal
def _key(tmp_path: Path) -> bytes:
    return load_key(create_key(tmp_path / "k" / "cell.key"))


def test_seal_round_trip_and_its_oracle(tmp_path: Path) -> None:
    key = _key(tmp_path)
    s, v = Sealer(key), Verifier(key)
    content = setpoint_content(12, 34, [1.4] * 6)
    counter, mac = s.seal(CHANNEL_SETPOINT, content)
    oracle = hmac.new(key, CHANNEL_SETPOINT + b"\0" + struct.pack("<Q", counter) + content, hashlib.sha256).digest()
    assert mac == oracle
    assert v.check(CHANNEL_SETPOINT, counter, mac, content) == ""
    assert "replayed" in v.check(CHANNEL_SETPOINT, counter, mac, content)  # the same again
    assert "unsealed" in v.check(CHANNEL_SETPOINT, counter + 1, bytes(32), content)
    altered = setpoint_content(12, 34, [1.4] * 5 + [1.45])
    c2, m2 = s.seal(CHANNEL_SETPOINT, content)
    assert "wrongly sealed" in v.check(CHANNEL_SETPOINT, c2, m2, altered)
    assert "wrongly sealed" in v.check(CHANNEL_SEGMENT, c2, m2, content)  # not valid on another channel
    other = Sealer(load_key(create_key(tmp_path / "other.key")))
    c3, m3 = other.seal(CHANNEL_SETPOINT, content)
    assert "wrongly sealed" in v.check(CHANNEL_SETPOINT, c3, m3, content)
    assert v.refused == 5
    old = time.time_ns() - int(60e9)
    stale = hmac.new(key, CHANNEL_SEGMENT + b"\0" + struct.pack("<Q", old) + content, hashlib.sha256).digest()
    assert "stale" in Verifier(key).check(CHANNEL_SEGMENT, old, stale, content)


def test_a_forged_seal_is_refused_whichever_byte_is_wrong_and_whatever_its_length(tmp_path: Path) -> None:
    """Issue 36 §3: every byte of the tag counts (a mutation comparing its first 4 bytes passed every test): a tag
    with one bit flipped in any of its 32 bytes, the first and the last among them, is refused; so are a tag cut
    short by one byte or by half, and the true tag with a byte added. The true tag, fresh, passes after all."""
    key = _key(tmp_path)
    s, v = Sealer(key), Verifier(key)
    content = setpoint_content(12, 34, [1.4] * 6)
    counter, mac = s.seal(CHANNEL_SETPOINT, content)
    assert len(mac) == 32
    for i in range(32):
        for bit in (0x01, 0x80):
            forged = bytearray(mac)
            forged[i] ^= bit
            why = v.check(CHANNEL_SETPOINT, counter, bytes(forged), content)
            assert why and ("wrongly sealed" in why or "unsealed" in why), (i, bit, why)
    for bad in (mac[:-1], mac[:16], mac[1:], mac + b"\0", mac + mac[:1], b""):
        assert v.check(CHANNEL_SETPOINT, counter, bad, content), len(bad)
    assert v.refused == 64 + 6
    assert v.check(CHANNEL_SETPOINT, counter, mac, content) == ""  # nothing forged was taken as the last counter


def test_segment_content_covers_every_field() -> None:
    base = dict(trajectory_id=5, sequence=2, mode=0, last=False, sec=10, nanosec=20,
                joint_names=[f"leg_{i}" for i in range(1, 7)], times=np.array([0.0, 0.01]),
                positions=np.full((2, 6), 1.4), velocities=np.zeros((2, 6)))
    ref = segment_content(**base)  # type: ignore[arg-type]
    for field, value in (("trajectory_id", 6), ("sequence", 3), ("mode", 1), ("last", True), ("sec", 11),
                         ("nanosec", 21), ("times", np.array([0.0, 0.02])), ("positions", np.full((2, 6), 1.41)),
                         ("velocities", np.full((2, 6), 0.01)),
                         ("joint_names", [f"leg_{i}" for i in (2, 1, 3, 4, 5, 6)])):
        assert segment_content(**{**base, field: value}) != ref, field  # type: ignore[arg-type]


def test_key_file_only_its_owner_may_read_and_concurrent_creation_gives_one_key(tmp_path: Path) -> None:
    path = tmp_path / "cell.key"
    keys: list[bytes] = []
    threads = [threading.Thread(target=lambda: keys.append(load_key(path))) for _ in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(set(keys)) == 1 and len(keys[0]) == 32
    assert (path.stat().st_mode & 0o777) == 0o600
    os.chmod(path, 0o644)
    with pytest.raises(ConfigurationError, match="others may read"):
        load_key(path)
    empty = tmp_path / "empty.key"
    empty.touch(mode=0o600)
    with pytest.raises(ConfigurationError, match="no secret"):
        load_key(empty)


# ---------------------------------------------------------------- files that never end
def _alias_bomb(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, levels):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def test_geometry_loader_refuses_aliases_endless_and_irregular_files(tmp_path: Path) -> None:
    from hexapod_ros.core.model.as_built import load_as_built
    from hexapod_ros.core.model.calibrated_model import load_calibrated
    from hexapod_ros.core.model.geometry import load_geometry

    nominal = (Path(__file__).parent.parent / "config" / "moog_5000e.yaml").read_text()
    bomb_name = tmp_path / "bomb_name.yaml"
    bomb_name.write_text(_alias_bomb() + nominal.replace("name:", "name: *a8\nold_name:", 1))
    bomb_min = tmp_path / "bomb_min.yaml"
    bomb_min.write_text(_alias_bomb() + "leg_length: {min: *a8}\n")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    rss0 = _rss_mb()
    for path, words in ((bomb_name, "alias"), (bomb_min, "alias"), ("/dev/zero", "character device"),
                        (fifo, "FIFO"), (tmp_path, "directory")):
        for loader in (load_geometry, load_calibrated, load_as_built):
            t0 = time.monotonic()
            with pytest.raises(GeometryError, match=words):
                loader(path)  # type: ignore[operator]
            assert time.monotonic() - t0 < 1.0, (path, loader)
    assert _rss_mb() - rss0 < 200.0


def test_bounded_reader_stops_at_its_limit_whatever_the_size_says(tmp_path: Path) -> None:
    from hexapod_ros.core.config_file import read_bounded, read_bounded_text

    big = tmp_path / "big.txt"
    big.write_bytes(b"x" * 5000)
    assert len(read_bounded(big, 5000, "file", PointFileError)) == 5000
    with pytest.raises(PointFileError, match="MiB"):
        read_bounded(big, 4999, "file", PointFileError)
    with pytest.raises(PointFileError, match="not UTF-8"):
        (tmp_path / "bin").write_bytes(b"\xff\xfe\x00")
        read_bounded_text(tmp_path / "bin", 100, "file", PointFileError)
    with pytest.raises(PointFileError, match="character device"):
        read_bounded("/dev/zero", 1 << 20, "point file", PointFileError)
    # /proc files report size 0 and are read to their end, within the limit
    assert read_bounded("/proc/self/status", 1 << 20, "file", PointFileError)


def test_cli_takes_negative_numbers_in_scientific_notation() -> None:
    from hexapod_ros.cli.app import build_parser

    args = build_parser().parse_args(["ik", "-1e-3", "0", "1176.9", "-2.5E+0", "0", "0"])
    assert [float(v) for v in (args.x, args.phi)] == [-1e-3, -2.5]

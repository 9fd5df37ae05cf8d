"""nodes.wire: the hot topics written and read as CDR bytes, against rclpy's own (de)serialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.nodes.wire import JointStateReader, JointStateWire, PoseStampedWire

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
six = st.lists(floats, min_size=6, max_size=6)
frames = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\x00"), max_size=40)
stamps = st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1))


def _js(frame: str, names: list[str], sec: int, nsec: int, p: list[float], v: list[float], e: list[float]) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id, m.name = frame, names
    m.position, m.velocity, m.effort = p, v, e
    return m


def _same(a: list[float], b: list[float]) -> bool:
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b, strict=True))


@given(frames, stamps, six, six, six)
def test_the_written_joint_state_reads_back_as_rclpys_serialisation_does(frame, stamp, p, v, e) -> None:  # type: ignore[no-untyped-def]
    wire = JointStateWire(LEG_NAMES, frame)
    ours = wire.write(stamp[0], stamp[1], np.array(p), np.array(v), np.array(e))
    ref = bytes(serialize_message(_js(frame, list(LEG_NAMES), *stamp, p, v, e)))
    assert len(ours) == len(ref)
    back = deserialize_message(ours, JointState)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == stamp
    assert back.header.frame_id == frame and list(back.name) == list(LEG_NAMES)
    assert _same(list(back.position), p) and _same(list(back.velocity), v) and _same(list(back.effort), e)
    # byte for byte except CDR's alignment padding, which the serialiser does not always zero
    pad = _padding(ref)
    assert all(a == b for k, (a, b) in enumerate(zip(ours, ref, strict=True)) if k not in pad)


def _padding(buf: bytes) -> set[int]:
    """Offsets of the alignment padding of a serialised JointState (little-endian CDR, alignment
    relative to the payload after the 4-byte encapsulation header), by walking its layout."""
    import struct

    pad: set[int] = set()
    pos = 4

    def align(n: int) -> None:
        nonlocal pos
        while (pos - 4) % n:
            pad.add(pos)
            pos += 1

    def u32() -> int:
        nonlocal pos
        align(4)
        (v,) = struct.unpack_from("<I", buf, pos)
        pos += 4
        return int(v)

    u32()
    u32()  # stamp
    n = u32()
    pos += n  # frame_id (with its NUL)
    for _ in range(u32()):  # names
        n = u32()
        pos += n
    for _ in range(3):  # position, velocity, effort
        n = u32()
        if n:
            align(8)
        pos += 8 * n
    assert pos == len(buf)
    return pad


@given(frames, stamps, six)
def test_the_reader_gives_what_rclpy_gives_on_both_paths(frame, stamp, p) -> None:  # type: ignore[no-untyped-def]
    reader = JointStateReader(LEG_NAMES)
    data = bytes(serialize_message(_js(frame, list(LEG_NAMES), *stamp, p, [0.0] * 6, [0.0] * 6)))
    for _ in range(2):  # the first through rclpy (layout learnt), the second on the fast path
        sec, nsec, names, pos = reader.read(data)
        assert (sec, nsec, names) == (stamp[0], stamp[1], list(LEG_NAMES))
        assert _same(pos.tolist(), p)
    assert (reader.slow, reader.fast) == (1, 1)


@given(frames, stamps, six, st.binary(min_size=64, max_size=64))
def test_the_fast_path_takes_a_message_whatever_its_padding_bytes_hold(frame, stamp, p, noise) -> None:  # type: ignore[no-untyped-def]
    """rclpy's serialiser does not always zero CDR's alignment padding (after frame_id: seen to differ between two
    serialisations of one message, which sent this reader down the slow path now and then): the fast path compares
    every other byte."""
    reader = JointStateReader(LEG_NAMES)
    data = bytearray(serialize_message(_js(frame, list(LEG_NAMES), *stamp, p, [0.0] * 6, [0.0] * 6)))
    reader.read(bytes(data))  # learnt
    for k, at in enumerate(sorted(_padding(bytes(data)))):
        data[at] = noise[k % len(noise)]
    sec, nsec, names, pos = reader.read(bytes(data))
    assert (reader.slow, reader.fast) == (1, 1)
    assert (sec, nsec, names) == (stamp[0], stamp[1], list(LEG_NAMES)) and _same(pos.tolist(), p)
    at = bytes(data).index(b"leg_1")  # a byte that is not padding: a joint's name
    data[at + 4] = ord("9")
    assert reader.read(bytes(data))[2][0] == "leg_9" and reader.slow == 2  # not this layout: read by rclpy


@given(st.permutations(list(LEG_NAMES)), st.integers(0, 6), six)
def test_other_layouts_take_rclpys_path_and_keep_their_order(names, n_vel, p) -> None:  # type: ignore[no-untyped-def]
    reader = JointStateReader(LEG_NAMES)
    reader.read(bytes(serialize_message(_js("hexapod_base", list(LEG_NAMES), 1, 2, [1.0] * 6, [0.0] * 6, [0.0] * 6))))
    data = bytes(serialize_message(_js("hexapod_base", names, 3, 4, p, [0.5] * n_vel, [])))
    sec, nsec, got_names, pos = reader.read(data)
    assert (sec, nsec, got_names) == (3, 4, names)
    assert _same(pos.tolist(), p)


def test_a_changed_frame_or_a_short_message_is_not_read_on_the_fast_path() -> None:
    reader = JointStateReader(LEG_NAMES)
    base = bytes(serialize_message(_js("hexapod_base", list(LEG_NAMES), 1, 2, [1.0] * 6, [0.0] * 6, [0.0] * 6)))
    reader.read(base)
    other = bytes(serialize_message(_js("hexapod_bass", list(LEG_NAMES), 1, 2, [2.0] * 6, [0.0] * 6, [0.0] * 6)))
    assert reader.read(other)[3].tolist() == [2.0] * 6
    assert reader.slow == 2
    with pytest.raises(RequestError, match="not a sensor_msgs/JointState"):
        reader.read(base[:-20])


@given(st.binary(max_size=300))
def test_garbage_is_a_value_error_never_a_crash(data: bytes) -> None:
    reader = JointStateReader(LEG_NAMES)
    try:
        _sec, _nsec, names, pos = reader.read(data)
    except RequestError as exc:
        assert "joint_states" in str(exc)
    else:  # some byte strings are valid JointStates: then they read as rclpy reads them
        ref = deserialize_message(data, JointState)
        assert names == list(ref.name) and _same(pos.tolist(), list(ref.position))


@given(frames, stamps, st.lists(floats, min_size=7, max_size=7))
def test_the_written_pose_reads_back_as_rclpys_serialisation_does(frame, stamp, v) -> None:  # type: ignore[no-untyped-def]
    m = PoseStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame
    p, o = m.pose.position, m.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = v
    ours = PoseStampedWire(frame).write(stamp[0], stamp[1], np.array(v[:3]), np.array(v[3:]))
    ref = bytes(serialize_message(m))
    # equal byte for byte except the alignment padding after the frame id (CDR leaves its value unspecified:
    # rclpy's holds stale bytes, and so does our template taken from it): 4 encapsulation, 4 sec, 4 nanosec,
    # 4 length, the string and its NUL, then padding to the doubles' 8-byte alignment (from after the
    # encapsulation)
    pad_start = 16 + len(frame.encode()) + 1
    pad_end = 4 + -(-(pad_start - 4) // 8) * 8
    assert len(ours) == len(ref) == pad_end + 7 * 8
    assert ours[:pad_start] == ref[:pad_start] and ours[pad_end:] == ref[pad_end:]
    back = deserialize_message(ours, PoseStamped)
    bp, bo = back.pose.position, back.pose.orientation
    assert back.header.frame_id == frame and (back.header.stamp.sec, back.header.stamp.nanosec) == stamp
    assert _same([bp.x, bp.y, bp.z, bo.x, bo.y, bo.z, bo.w], v)

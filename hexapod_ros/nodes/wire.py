"""The cell's two hot topics as bytes: JointState of the six legs and PoseStamped, written and read in
their CDR form directly (issue 11).

rclpy converts every message between Python objects and C structures, and that conversion is most of
what a 100 Hz topic costs a Python node. The joint states and the platform pose have a fixed layout
once their frame and joint names are fixed, so this module serialises one template message with
rclpy, finds where the stamp and the numbers sit in it, and afterwards only patches those bytes.
Every layout is checked at construction: random messages written this way must read back through
rclpy as written; one that does not raises `WireLayoutError` and the caller uses plain messages.
(The bytes are not compared with a fresh serialisation: CDR alignment padding is not always zeroed
by the serialiser.) Reading takes the fast path only for a message whose bytes are the template's
around the numbers (same frame, same names in the same order, same array sizes, same padding);
anything else is deserialised by rclpy.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from numpy.typing import ArrayLike
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from hexapod_ros.core.errors import RequestError, WireLayoutError
from hexapod_ros.core.types import FloatArray

_CDR_LE = b"\x00\x01"  # encapsulation: plain CDR, little endian
_STAMP = struct.Struct("<iI")
_SEC_MARK, _NSEC_MARK = 0x1A2B3C4D, 0x5E6F7A1B


def _marker(k: int) -> float:
    """A double whose 8 bytes are all non-zero and differ from marker k' != k."""
    return 1.0 + (k + 1) * 0.0123456789012345


def _find_once(buf: bytes, pattern: bytes, what: str) -> int:
    at = buf.find(pattern)
    if at < 0 or buf.find(pattern, at + 1) >= 0:
        raise WireLayoutError(f"{what}: not found exactly once in the serialised template")
    return at


def _stamp_offset(buf: bytes) -> int:
    at = _find_once(buf, _STAMP.pack(_SEC_MARK, _NSEC_MARK), "header.stamp")
    if buf[:2] != _CDR_LE:
        raise WireLayoutError(f"encapsulation {buf[:4].hex()} is not little-endian CDR")
    return at


def _joint_state_padding(buf: bytes) -> set[int]:
    """Offsets of the alignment padding in a serialised JointState (little-endian CDR: alignment relative to the
    payload after the 4-byte encapsulation header): bytes the serialiser does not always zero (the ones after
    frame_id were seen to differ between two serialisations of one message)."""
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
    n = u32()  # (read before `pos +=`: u32 moves pos)
    pos += n  # frame_id (with its NUL)
    for _ in range(u32()):  # names
        n = u32()
        pos += n
    for _ in range(3):  # position, velocity, effort
        n = u32()
        if n:
            align(8)
        pos += 8 * n
    if pos != len(buf):
        raise WireLayoutError(f"JointState's layout: {len(buf)} bytes, the walk ends at {pos}")
    return pad


def _compared_ranges(size: int, skip: set[int]) -> list[tuple[int, int]]:
    """[start, end) ranges covering [0, size) except the offsets in `skip`."""
    out: list[tuple[int, int]] = []
    start = None
    for k in range(size):
        if k in skip:
            if start is not None:
                out.append((start, k))
                start = None
        elif start is None:
            start = k
    if start is not None:
        out.append((start, size))
    return out


class JointStateWire:
    """sensor_msgs/JointState with fixed `names` and `frame_id` and n positions, velocities and efforts."""

    def __init__(self, names: Sequence[str], frame_id: str) -> None:
        self.names, self.frame_id, self.n = tuple(names), frame_id, len(names)
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = _SEC_MARK, _NSEC_MARK
        msg.header.frame_id = frame_id
        msg.name = list(self.names)
        n = self.n
        msg.position = [_marker(k) for k in range(n)]
        msg.velocity = [_marker(n + k) for k in range(n)]
        msg.effort = [_marker(2 * n + k) for k in range(n)]
        tmpl = bytes(serialize_message(msg))
        self._stamp = _stamp_offset(tmpl)
        self._pos, self._vel, self._eff = (_find_once(tmpl, struct.pack("<d", _marker(j * n)), f"{field}[0]")
                                           for j, field in enumerate(("position", "velocity", "effort")))
        if not (self._pos + 8 * n <= self._vel and self._vel + 8 * n <= self._eff and self._eff + 8 * n == len(tmpl)):
            raise WireLayoutError("position, velocity and effort are not three consecutive arrays at the end")
        self._template = bytearray(tmpl)
        self.size = len(tmpl)
        # what read() compares: everything before the positions but the stamp and CDR's padding
        skip = _joint_state_padding(tmpl) | set(range(self._stamp, self._stamp + 8))
        self._header = [(a, b, bytes(tmpl[a:b])) for a, b in _compared_ranges(self._pos, skip)]
        self._self_check()

    def _self_check(self) -> None:
        rng = np.random.default_rng(7)
        for _ in range(3):
            p, v, f = (rng.normal(size=self.n) for _ in range(3))
            sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.header.frame_id, msg.name = self.frame_id, list(self.names)
            msg.position, msg.velocity, msg.effort = p.tolist(), v.tolist(), f.tolist()
            back = deserialize_message(self.write(sec, nsec, p, v, f), JointState)
            if (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id, list(back.name),
                    list(back.position), list(back.velocity), list(back.effort)) != (
                    sec, nsec, self.frame_id, list(self.names), p.tolist(), v.tolist(), f.tolist()):
                raise WireLayoutError("the patched template does not read back as the message written")

    def write(self, sec: int, nanosec: int, position: ArrayLike, velocity: ArrayLike, effort: ArrayLike) -> bytes:
        """The serialised message: stamp sec/nanosec, position, velocity, effort (n,) each."""
        buf = self._template
        _STAMP.pack_into(buf, self._stamp, sec, nanosec)
        n8 = 8 * self.n
        buf[self._pos:self._pos + n8] = np.ascontiguousarray(position, dtype="<f8").tobytes()
        buf[self._vel:self._vel + n8] = np.ascontiguousarray(velocity, dtype="<f8").tobytes()
        buf[self._eff:self._eff + n8] = np.ascontiguousarray(effort, dtype="<f8").tobytes()
        return bytes(buf)

    def read(self, data: bytes) -> tuple[int, int, FloatArray] | None:
        """(sec, nanosec, positions (n,)) of serialised `data` if it has this layout, else None."""
        if len(data) != self.size:
            return None
        for a, b, expected in self._header:  # every byte but the stamp and the padding (its contents vary)
            if data[a:b] != expected:
                return None
        sec, nsec = _STAMP.unpack_from(data, self._stamp)
        return sec, nsec, np.frombuffer(data, dtype="<f8", count=self.n, offset=self._pos).copy()


class JointStateReader:
    """Reads serialised sensor_msgs/JointState: the layouts seen before on the fast path, anything else
    through rclpy. Learns the layout of a message that names exactly `names` in order with n values in
    each array (at most `max_layouts` frames)."""

    def __init__(self, names: Sequence[str], max_layouts: int = 4) -> None:
        self.names = tuple(names)
        self._wires: list[JointStateWire] = []
        self._max = max_layouts
        self.fast, self.slow = 0, 0

    def read(self, data: bytes) -> tuple[int, int, list[str], FloatArray]:
        """(sec, nanosec, joint names, positions) of one message. RequestError if `data` is not a JointState."""
        for w in self._wires:
            got = w.read(data)
            if got is not None:
                self.fast += 1
                return got[0], got[1], list(w.names), got[2]
        self.slow += 1
        try:
            msg = deserialize_message(data, JointState)
        except Exception as exc:  # rclpy raises its own error types for malformed CDR
            raise RequestError(f"joint_states: not a sensor_msgs/JointState ({type(exc).__name__}: {exc})") from exc
        n = len(self.names)
        if (tuple(msg.name) == self.names and len(msg.position) == len(msg.velocity) == len(msg.effort) == n
                and len(self._wires) < self._max):
            try:
                self._wires.append(JointStateWire(self.names, msg.header.frame_id))
            except WireLayoutError:
                self._max = 0  # this rclpy lays messages out otherwise: rclpy it is, from now on
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, list(msg.name),
                np.asarray(msg.position, dtype=np.float64))


class PoseStampedWire:
    """geometry_msgs/PoseStamped with a fixed frame_id."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = _SEC_MARK, _NSEC_MARK
        msg.header.frame_id = frame_id
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = (_marker(k) for k in range(7))
        tmpl = bytes(serialize_message(msg))
        self._stamp = _stamp_offset(tmpl)
        self._pose = _find_once(tmpl, struct.pack("<d", _marker(0)), "pose.position.x")
        if self._pose + 56 != len(tmpl) or tmpl[self._pose:] != struct.pack("<7d", *(_marker(k) for k in range(7))):
            raise WireLayoutError("pose: not seven consecutive doubles at the end")
        self._template = bytearray(tmpl)
        rng = np.random.default_rng(8)
        v = rng.normal(size=7)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 34
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(x) for x in v)
        back = deserialize_message(self.write(12, 34, v[:3], v[3:]), PoseStamped)
        bp, bo = back.pose.position, back.pose.orientation
        if (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id,
                [bp.x, bp.y, bp.z, bo.x, bo.y, bo.z, bo.w]) != (12, 34, frame_id, v.tolist()):
            raise WireLayoutError("the patched template does not read back as the message written")

    def write(self, sec: int, nanosec: int, position: ArrayLike, quaternion_xyzw: ArrayLike) -> bytes:
        """The serialised message: stamp, position (3,) m, orientation quaternion (x, y, z, w)."""
        buf = self._template
        _STAMP.pack_into(buf, self._stamp, sec, nanosec)
        buf[self._pose:self._pose + 24] = np.ascontiguousarray(position, dtype="<f8").tobytes()
        buf[self._pose + 24:self._pose + 56] = np.ascontiguousarray(quaternion_xyzw, dtype="<f8").tobytes()
        return bytes(buf)

"""The guard's seal: the driver executes only what the workspace guard passed.

The Fast DDS of the ROS wheels has no DDS security, so any node on the domain can publish on the
driver's topics. The guard therefore seals every command it forwards (a jog setpoint, a trajectory
segment) with an HMAC-SHA256 over the command's content, a channel name and a counter, keyed by a
per-cell secret in a file that only its owner may read (mode 0600); the driver reads the same file and
refuses a command whose seal is missing or wrong, or whose counter is not after the last one it took on
that channel (a replay), saying why and counting it.

The counter is the guard's wall clock in nanoseconds, forced strictly increasing: a restarted guard goes
on above its old counters, and a replayed capture is always behind. A driver that has just started takes
no counter older than `max_age` s (a capture from before its start).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hexapod_ros.core.config_file import create_private_file, private_dir, read_private_text
from hexapod_ros.core.errors import ConfigurationError

KEY_BYTES = 32
SEAL_BYTES = 32
CHANNEL_SETPOINT = b"hexapod/driver/command"
CHANNEL_SEGMENT = b"hexapod/driver/trajectory"


def default_key_path(namespace: str = "/") -> Path:
    """private_dir()/cell_seal.key, one per cell namespace (cell_seal_<ns>.key)."""
    ns = namespace.strip("/").replace("/", "_")
    return private_dir() / (f"cell_seal_{ns}.key" if ns else "cell_seal.key")


def create_key(path: str | Path) -> Path:
    """Write a fresh secret to `path` (mode 0600, atomically); an existing file is kept."""
    return create_private_file(path, secrets.token_hex(KEY_BYTES) + "\n")


def load_key(path: str | Path, namespace: str = "/", create: bool = True) -> bytes:
    """The cell's secret from `path` ('' = default_key_path(namespace)); created (0600) when absent and
    `create`. Refused when others may read it, or when it is not a secret of this format."""
    p = Path(path) if str(path) else default_key_path(namespace)
    if create and not p.exists():
        create_key(p)
    text = read_private_text(p, "seal_key_file", 4 * KEY_BYTES + 2)
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) < 16:
        raise ConfigurationError(f"seal_key_file '{p}' holds no secret (expected at least 32 hex digits)")
    return key


def setpoint_content(sec: int, nanosec: int, positions: Sequence[float]) -> bytes:
    return struct.pack("<iI6d", int(sec), int(nanosec), *[float(v) for v in positions])


def segment_content(trajectory_id: int, sequence: int, mode: int, last: bool, sec: int, nanosec: int,
                    joint_names: Sequence[str], times: np.ndarray, positions: np.ndarray,
                    velocities: np.ndarray) -> bytes:
    """Canonical bytes of a leg trajectory segment: times (N,) s, positions and velocities (N, 6)."""
    head = struct.pack("<QIB?iI", int(trajectory_id), int(sequence), int(mode), bool(last), int(sec), int(nanosec))
    names = "\0".join(joint_names).encode()
    return (head + struct.pack("<I", len(names)) + names + np.ascontiguousarray(times, dtype="<f8").tobytes()
            + np.ascontiguousarray(positions, dtype="<f8").tobytes()
            + np.ascontiguousarray(velocities, dtype="<f8").tobytes())


def _mac(key: bytes, channel: bytes, counter: int, content: bytes) -> bytes:
    return hmac.new(key, channel + b"\0" + struct.pack("<Q", counter) + content, hashlib.sha256).digest()


@dataclass
class Sealer:
    """The guard's side: seal(channel, content) -> (counter, seal)."""

    key: bytes
    _last: int = 0

    def seal(self, channel: bytes, content: bytes) -> tuple[int, bytes]:
        self._last = max(self._last + 1, time.time_ns())
        return self._last, _mac(self.key, channel, self._last, content)


@dataclass
class Verifier:
    """The driver's side: check(channel, counter, seal, content) -> '' or why refused."""

    key: bytes
    max_age: float = 30.0  # s: the oldest counter a driver takes as its first on a channel
    refused: int = 0
    _last: dict[bytes, int] = field(default_factory=dict)

    def check(self, channel: bytes, counter: int, seal: bytes, content: bytes) -> str:
        name = channel.decode()
        why = ""
        if len(seal) != SEAL_BYTES or not any(seal):
            why = f"unsealed command on {name}: the driver executes only what the workspace guard passed"
        elif not hmac.compare_digest(_mac(self.key, channel, int(counter), content), bytes(seal)):
            why = (f"wrongly sealed command on {name} (not from this cell's workspace guard, or altered): "
                   "refused")
        else:
            last = self._last.get(channel)
            if last is None and counter < time.time_ns() - int(self.max_age * 1e9):
                why = f"stale seal on {name} (counter {(time.time_ns() - counter) * 1e-9:.1f} s old): a replay? refused"
            elif last is not None and counter <= last:
                why = f"replayed command on {name} (seal counter {counter} not after {last}): refused"
        if why:
            self.refused += 1
            return why
        self._last[channel] = int(counter)
        return ""

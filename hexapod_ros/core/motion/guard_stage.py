"""The guard's stage in the motion chain, without ROS: a setpoint or a trajectory segment in platform
poses is checked against the workspace guard's rules and converted to actuator commands, all or nothing.

`GuardStage` binds the model that converts and the rules that check (one geometry for both, swapped
together). The node (nodes/workspace_guard) only unpacks messages, arbitrates between streams, seals and
publishes what this module passed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.cell_model import CellModel
from hexapod_ros.core.model.orientation import quaternion_to_matrix
from hexapod_ros.core.motion.guard import Guard
from hexapod_ros.core.types import FloatArray
from hexapod_ros.core.violation_bits import VIOLATION_INVALID

#: how far from 1 a segment's quaternion norm may be (float32 round trips, hand-written messages)
SEGMENT_QUATERNION_TOLERANCE = 1e-3


@dataclass(frozen=True)
class CheckedSetpoint:
    """One pose through the guard: passed with its actuator command, or refused with the reasons."""

    ok: bool
    violations: int  # Violation bits (0 when ok)
    reason: str  # '; '-joined reasons ('' when ok)
    command: FloatArray  # (6,) actuator lengths, m (NaN when refused)


@dataclass(frozen=True)
class CheckedSegment:
    """A trajectory segment through the guard: every sample passed, with the actuator commands and their
    rates, or the whole segment refused at its first bad sample (nothing of it is forwarded)."""

    ok: bool
    violations: int
    reason: str
    commands: FloatArray  # (N, 6) actuator lengths, m ((0, 6) when refused)
    command_rates: FloatArray  # (N, 6) actuator rates, m/s
    bad_sample: int = -1  # the first refused sample (-1: none, or the segment is malformed)
    bad_pose: tuple[FloatArray, FloatArray] | None = None  # its position (3,) m and rotation (3, 3)


def _refused_segment(bits: int, reason: str, k: int = -1,
                     pose: tuple[FloatArray, FloatArray] | None = None) -> CheckedSegment:
    return CheckedSegment(False, bits, reason, np.zeros((0, 6)), np.zeros((0, 6)), k, pose)


@dataclass(frozen=True)
class GuardStage:
    """The geometry in force at the guard: the model that converts and the rules that check, always together."""

    model: CellModel
    guard: Guard

    def setpoint(self, position: FloatArray, rotation: FloatArray) -> CheckedSetpoint:
        """Check one pose p (3,) m, R (3, 3) (the compiled single-pose path) and convert it."""
        res = self.guard.check(np.asarray(position)[None], np.asarray(rotation)[None])
        if not bool(res.ok[0]):
            return CheckedSetpoint(False, int(res.violations[0]), "; ".join(res.reasons(0)), np.full(6, np.nan))
        return CheckedSetpoint(True, 0, "", self.model.command(res.lengths[0]))

    def segment(self, name: str, times: FloatArray, positions: FloatArray, quaternions: FloatArray,
                twists: FloatArray) -> CheckedSegment:
        """Check a segment sample by sample and convert it to leg space.

        times (N,) s from the segment's stamp, strictly increasing; positions (N, 3) m; quaternions (N, 4)
        (x, y, z, w), unit; twists (N, 6) [v (m/s); w (rad/s)] of the platform in the base frame. The leg
        rates are J [v; w] in real lengths, carried through the actuator correction's linear part.
        `name` labels the reasons ('trajectory 7 segment 3')."""
        try:
            tf, p, quat, tw = self._arrays(name, times, positions, quaternions, twists)
        except RequestError as exc:
            return _refused_segment(VIOLATION_INVALID, str(exc))
        r = quaternion_to_matrix(quat)
        res = self.guard.check_batch(p, r)
        bad = np.flatnonzero(~res.ok)
        if bad.size:
            k = int(bad[0])
            why = f"{name}: sample {k} at t = {tf[k]:.3f} s: " + "; ".join(res.reasons(k))
            return _refused_segment(int(res.violations[k]), why, k, (p[k], r[k]))
        real = res.lengths
        rate = np.einsum("nij,nj->ni", self.model.kin.jacobian(p, r), tw)  # leg rates J [v; w], real lengths
        cmd = self.model.command(real)
        cmd_rate = self.model.command(real + rate) - cmd  # the correction is affine: its linear part
        return CheckedSegment(True, 0, "", cmd, cmd_rate)

    @staticmethod
    def _arrays(name: str, times: FloatArray, positions: FloatArray, quaternions: FloatArray, twists: FloatArray
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        tf = np.asarray(times, dtype=np.float64).reshape(-1)
        p = np.asarray(positions, dtype=np.float64)
        quat = np.asarray(quaternions, dtype=np.float64)
        tw = np.asarray(twists, dtype=np.float64)
        n = p.shape[0] if p.ndim == 2 else 0
        if n == 0 or p.shape != (n, 3) or quat.shape != (n, 4) or tw.shape != (n, 6) or tf.shape != (n,):
            raise RequestError(f"{name}: need as many time_from_start values and twists as poses, got "
                               f"{tf.size}, {tw.shape[0] if tw.ndim == 2 else tw.size} and {n}")
        if not np.all(np.isfinite(tf)) or np.any(np.diff(tf) <= 0):
            raise RequestError(f"{name}: time_from_start must be finite and increasing")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(quat)) and np.all(np.isfinite(tw))):
            raise RequestError(f"{name}: poses and twists must be finite")
        norms = np.linalg.norm(quat, axis=1)
        if np.any(np.abs(norms - 1.0) > SEGMENT_QUATERNION_TOLERANCE):
            k = int(np.argmax(np.abs(norms - 1.0)))
            raise RequestError(f"{name}: poses[{k}].orientation is not a unit quaternion (norm {norms[k]:.6g})")
        return tf, p, quat, tw

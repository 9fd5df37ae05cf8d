"""Jogging the platform (the paper's Fig. 15 screen): axes in the base, work or tool frame, rotations
about the pivot point (the tool centre point), and the stream profile that runs a jog.

A jog is a path s -> pose(s) from the pose at its start, s in m (translation) or rad (rotation):
  translation along the unit axis u (base coordinates):  p(s) = p0 + s u,            R(s) = R0
  rotation about the unit axis u through the pivot c:    p(s) = c + E(s) (p0 - c),   R(s) = E(s) R0,
                                                         E(s) = exp(s [u]x)
The axis is the frame's x, y or z: the base frame's own, the work frame's (its rotation applied) or the
tool frame's (the platform's and the tool's rotations applied, at the start of the jog). The pivot is the
TCP: c = p0 + R0 t_tool. The guard checks the sampled path before the jog runs (how far it may go and
why not further); the profile then stops at that distance, or sooner when the operator lets go.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.orientation import rotation_vector_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.types import FloatArray

FRAMES = ("base", "work", "tool")
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class JogAxis:
    """One jog axis resolved in the base frame at the start of a jog."""

    angular: bool  # True: a rotation about `direction` through `pivot`; False: a translation along it
    direction: FloatArray  # (3,) unit, base frame
    pivot: FloatArray  # (3,) m, base frame (the TCP at the start of the jog)


def resolve_axis(frame: str, axis: str, rotation: FloatArray, position: FloatArray, work: Rigid,
                 tool: Rigid) -> JogAxis:
    """The jog axis `axis` (x, y, z, rx, ry, rz) of `frame` (base, work, tool) for the platform at
    (position (3,), rotation (3, 3)) in the base frame; work: work frame in the base frame; tool: tool
    frame in the platform frame."""
    if frame not in FRAMES:
        raise RequestError(f"frame must be one of {', '.join(FRAMES)}, got '{frame}'")
    if axis not in AXES:
        raise RequestError(f"axis must be one of {', '.join(AXES)}, got '{axis}'")
    r = np.asarray(rotation, dtype=np.float64)
    p = np.asarray(position, dtype=np.float64)
    k = AXES.index(axis) % 3
    e = np.eye(3)[k]
    if frame == "base":
        d = e
    elif frame == "work":
        d = work.rotation @ e
    else:
        d = r @ tool.rotation @ e
    pivot = p + r @ tool.translation
    return JogAxis(axis.startswith("r"), d / np.linalg.norm(d), pivot)


def jog_poses(axis: JogAxis, position: FloatArray, rotation: FloatArray, s: FloatArray
              ) -> tuple[FloatArray, FloatArray]:
    """Platform poses along the jog: positions (N, 3) m and rotations (N, 3, 3) at distances s (N,)."""
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))
    p0 = np.asarray(position, dtype=np.float64)
    r0 = np.asarray(rotation, dtype=np.float64)
    if not axis.angular:
        return p0 + s[:, None] * axis.direction, np.broadcast_to(r0, (len(s), 3, 3)).copy()
    e = rotation_vector_to_matrix(s[:, None] * axis.direction)  # (N, 3, 3)
    return axis.pivot + e @ (p0 - axis.pivot), e @ r0


def jog_samples(distance: float, spacing: float) -> FloatArray:
    """Distances 0 < s_1 < ... <= |distance| (signed like distance) at most `spacing` apart: the path the
    guard checks before a jog."""
    if not np.isfinite(distance) or distance == 0.0:
        raise RequestError(f"jog distance must be finite and non-zero, got {distance}")
    if not spacing > 0:
        raise RequestError(f"jog sample spacing must be > 0, got {spacing}")
    n = max(1, int(np.ceil(abs(distance) / spacing)))
    out: FloatArray = np.linspace(0.0, distance, n + 1)[1:]
    return out


@dataclass(frozen=True)
class JogProfile:
    """Speed and acceleration of a jog along its path (m/s and m/s^2, or rad/s and rad/s^2)."""

    speed: float
    acceleration: float

    def __post_init__(self) -> None:
        for name in ("speed", "acceleration"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise RequestError(f"jog {name} must be finite and > 0, got {v}")

    def advance(self, s: float, v: float, dt: float, limit: float, held: bool) -> tuple[float, float]:
        """One stream period: (s, v) -> (s', v'), 0 <= s <= limit (limit >= 0, distance the guard
        allows), v >= 0. While `held`, accelerate towards `speed`; otherwise (or near the limit)
        decelerate, never past the limit: v' <= sqrt(2 a (limit - s')), so the jog stops at the limit."""
        a = self.acceleration
        room = max(limit - s, 0.0)
        v_cap = float(np.sqrt(2.0 * a * room))
        target = min(self.speed, v_cap) if held else 0.0
        v_new = min(v + a * dt, target) if v < target else max(v - a * dt, target)
        s_new = min(s + 0.5 * (v + v_new) * dt, limit)
        if s_new >= limit:
            v_new = 0.0
        return s_new, max(v_new, 0.0)

    def step_time(self, distance: float) -> float:
        """Duration (s) of a step of |distance| at this profile (trapezoid or triangle)."""
        d = abs(distance)
        a, v = self.acceleration, self.speed
        if d <= v * v / a:
            return float(2.0 * np.sqrt(d / a))
        return float(d / v + v / a)

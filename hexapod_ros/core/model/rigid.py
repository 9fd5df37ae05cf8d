"""Frames of a hexapod cell: base, work (user) frame, platform and tool (pivot point, TCP).

All transforms are rigid (position (N, 3) m, rotation (N, 3, 3)); the commercial-controller
convention (PI, Symétrie): the *work frame* is given as a pose in the base frame, the *tool frame*
(origin = pivot point / tool centre point) as a pose in the platform frame. A path is planned for
the TCP; rotations therefore turn about the pivot point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.errors import GeometryError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Frame:
    """A rigid transform: position (3,) m and rotation (3, 3) of a child frame in its parent."""

    position: FloatArray = field(default_factory=lambda: np.zeros(3))
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=np.float64)
        r = np.asarray(self.rotation, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise GeometryError(f"frame position must be 3 finite numbers (m), got {p.tolist()}")
        if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.allclose(r.T @ r, np.eye(3), atol=1e-6) \
                or np.linalg.det(r) < 0:
            raise GeometryError("frame rotation must be a proper rotation matrix")

    def apply(self, position: FloatArray, rotation: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Express poses (N, 3), (N, 3, 3) given in this frame in the parent frame."""
        return position @ self.rotation.T + self.position, self.rotation @ rotation

    def inverse_apply(self, position: FloatArray, rotation: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Express poses given in the parent frame in this frame."""
        return (position - self.position) @ self.rotation, self.rotation.T @ rotation


def tcp_to_platform(tcp_p: FloatArray, tcp_r: FloatArray, tool: Frame) -> tuple[FloatArray, FloatArray]:
    """Platform poses (N, 3), (N, 3, 3) (base frame) for TCP poses, tool = TCP in the platform frame."""
    r_plat = tcp_r @ tool.rotation.T
    p_plat = tcp_p - np.einsum("nij,j->ni", r_plat, tool.position)
    return p_plat, r_plat


def platform_to_tcp(plat_p: FloatArray, plat_r: FloatArray, tool: Frame) -> tuple[FloatArray, FloatArray]:
    """TCP poses (base frame) of platform poses."""
    return plat_p + np.einsum("nij,j->ni", plat_r, tool.position), plat_r @ tool.rotation

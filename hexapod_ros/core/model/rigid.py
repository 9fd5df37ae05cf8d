"""The one rigid transform of the project, and the frames of a hexapod cell built from it.

`Rigid(rotation, translation)` maps coordinates of a child frame into its parent:
x_parent = rotation @ x_child + translation (SI). It is every frame of the cell:

- the *work frame* (a pose in the base frame) and the *tool frame* (origin = pivot point / tool
  centre point, a pose in the platform frame), the commercial-controller convention (PI, Symétrie):
  a path is planned for the TCP, so rotations turn about the pivot point;
- the laser tracker's station (tracker frame -> base frame);
- the calibration's frames (nest frame -> calibrated base frame, reflector frame -> platform frame).

`fit_rigid` is the one least-squares fit (Kabsch with the reflection guard) and `fit_rigid_batch`
its vectorised form over many point sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.types import FloatArray

#: how far from orthonormal a rotation may be (numerical noise of a fit or of a file's digits)
ROTATION_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Rigid:
    """x_parent = rotation @ x_child + translation; rotation (3, 3) proper, translation (3,) m."""

    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise GeometryError(f"a rigid transform's translation must be 3 finite numbers (m), got {t.tolist()}")
        # a rotation's elements are within [-1, 1]: looked at before r.T @ r, which overflows on a junk file's 1e300
        if r.shape != (3, 3) or not np.all(np.isfinite(r)) or np.abs(r).max() > 1.0 + ROTATION_TOLERANCE \
                or not np.allclose(r.T @ r, np.eye(3), atol=ROTATION_TOLERANCE) or np.linalg.det(r) < 0:
            raise GeometryError(f"a rigid transform's rotation must be a proper rotation matrix, got {r.tolist()}")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @staticmethod
    def identity() -> Rigid:
        return Rigid()

    # ------------------------------------------------------------------ points, rotations, poses
    def apply(self, points: FloatArray) -> FloatArray:
        """Points (..., 3) of the child frame in the parent frame."""
        return np.asarray(np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation)

    def apply_inverse(self, points: FloatArray) -> FloatArray:
        """Points (..., 3) of the parent frame in the child frame."""
        return np.asarray((np.asarray(points, dtype=np.float64) - self.translation) @ self.rotation)

    def apply_rotation(self, rotations: FloatArray) -> FloatArray:
        """Orientations (..., 3, 3) of a body given in the child frame, in the parent frame."""
        return np.asarray(np.einsum("ij,...jk->...ik", self.rotation, rotations))

    def apply_covariance(self, covariances: FloatArray) -> FloatArray:
        """Point covariances (..., 3, 3) of the child frame in the parent frame: R C R^T."""
        return np.asarray(self.rotation @ np.asarray(covariances) @ self.rotation.T)

    def apply_pose(self, position: FloatArray, rotation: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Poses (N, 3), (N, 3, 3) given in the child frame, in the parent frame."""
        return self.apply(position), self.apply_rotation(rotation)

    def apply_pose_inverse(self, position: FloatArray, rotation: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Poses given in the parent frame, in the child frame."""
        return self.apply_inverse(position), np.asarray(np.einsum("ji,...jk->...ik", self.rotation, rotation))

    # ------------------------------------------------------------------ algebra
    def inverse(self) -> Rigid:
        rt = self.rotation.T
        return Rigid(rt, -rt @ self.translation)

    def compose(self, inner: Rigid) -> Rigid:
        """self after inner: x -> self(inner(x))."""
        return Rigid(self.rotation @ inner.rotation, self.rotation @ inner.translation + self.translation)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, list[float] | list[list[float]]]:
        """For YAML: translation in mm, rotation matrix (row-major)."""
        return {"translation_mm": (self.translation * 1e3).tolist(), "rotation": self.rotation.tolist()}

    @staticmethod
    def from_dict(data: dict[str, object]) -> Rigid:
        try:
            rot = np.asarray(data["rotation"], dtype=np.float64)
            tr = np.asarray(data["translation_mm"], dtype=np.float64) * 1e-3
        except (KeyError, TypeError, ValueError) as exc:
            raise GeometryError(f"a frame needs 'rotation' (3x3) and 'translation_mm' (3 values): {exc}") from None
        if rot.shape != (3, 3) or tr.shape != (3,):
            raise GeometryError(f"a frame needs a 3x3 rotation and 3 translation_mm values, got {data}")
        return Rigid(rot, tr)


def fit_rigid(points_from: FloatArray, points_to: FloatArray) -> Rigid:
    """Least-squares rigid transform (Kabsch, reflection guarded) with points_to ~ R points_from + t,
    points (K, 3), K >= 3 not collinear."""
    a = np.asarray(points_from, dtype=np.float64)
    b = np.asarray(points_to, dtype=np.float64)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return Rigid(rot, cb - rot @ ca)


def fit_rigid_batch(points_from: FloatArray, points_to: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Kabsch for many point sets at once: from (K, 3) shared or (N, K, 3), to (N, K, 3) ->
    rotations (N, 3, 3), translations (N, 3)."""
    b = np.asarray(points_to, dtype=np.float64)
    a = np.broadcast_to(np.asarray(points_from, dtype=np.float64), b.shape)
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    h = np.einsum("nki,nkj->nij", a - ca[:, None], b - cb[:, None])
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, 1, 2)))
    d[d == 0] = 1.0
    fix = np.tile(np.eye(3), (len(b), 1, 1))
    fix[:, 2, 2] = d
    rot = v @ fix @ np.swapaxes(u, 1, 2)
    return rot, cb - np.einsum("nij,nj->ni", rot, ca)


def tcp_to_platform(tcp_p: FloatArray, tcp_r: FloatArray, tool: Rigid) -> tuple[FloatArray, FloatArray]:
    """Platform poses (N, 3), (N, 3, 3) (base frame) for TCP poses, tool = TCP in the platform frame."""
    r_plat = tcp_r @ tool.rotation.T
    p_plat = tcp_p - np.einsum("nij,j->ni", r_plat, tool.translation)
    return p_plat, r_plat


def platform_to_tcp(plat_p: FloatArray, plat_r: FloatArray, tool: Rigid) -> tuple[FloatArray, FloatArray]:
    """TCP poses (base frame) of platform poses."""
    return plat_p + np.einsum("nij,j->ni", plat_r, tool.translation), plat_r @ tool.rotation

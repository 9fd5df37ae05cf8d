"""Rigid transforms and the paper's frame definitions from measured joint centres (§3.1).

The base frame of the calibrated model follows the paper: the optimal plane of the six measured
base joint centres (least squares) is made to coincide with the nominal plane, their barycentre G
with the nominal barycentre, and the remaining rotation about the normal is fixed by the line from
G to the midpoint of two joint centres (projected on the plane), made to coincide with the same
line of the nominal joints. The platform frame is defined the same way from the platform joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.orientation import rotation_vector_to_matrix

FloatArray = NDArray[np.float64]

#: the two joints whose midpoint fixes the rotation about the plane normal (legs 1 and 2)
MIDPOINT_PAIR = (0, 1)


@dataclass(frozen=True)
class Rigid:
    """x_to = rotation @ x_from + translation (SI)."""

    rotation: FloatArray  # (3, 3)
    translation: FloatArray  # (3,)

    @staticmethod
    def identity() -> Rigid:
        return Rigid(np.eye(3), np.zeros(3))

    def apply(self, points: FloatArray) -> FloatArray:
        """Points (..., 3) -> (..., 3)."""
        return np.asarray(np.asarray(points) @ self.rotation.T + self.translation)

    def apply_rotation(self, rotations: FloatArray) -> FloatArray:
        """Rotations (..., 3, 3) of a body, expressed in the `to` frame."""
        return np.asarray(np.einsum("ij,...jk->...ik", self.rotation, rotations))

    def inverse(self) -> Rigid:
        rt = self.rotation.T
        return Rigid(rt, -rt @ self.translation)

    def compose(self, inner: Rigid) -> Rigid:
        """self after inner: x -> self(inner(x))."""
        return Rigid(self.rotation @ inner.rotation, self.rotation @ inner.translation + self.translation)

    def to_dict(self) -> dict[str, list[float] | list[list[float]]]:
        """For YAML: translation in mm, rotation matrix (row-major)."""
        return {"translation_mm": (self.translation * 1e3).tolist(), "rotation": self.rotation.tolist()}

    @staticmethod
    def from_dict(data: dict[str, object]) -> Rigid:
        rot = np.asarray(data["rotation"], dtype=np.float64)
        tr = np.asarray(data["translation_mm"], dtype=np.float64) * 1e-3
        if rot.shape != (3, 3) or tr.shape != (3,) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise GeometryError(f"a frame needs a 3x3 rotation and 3 translation_mm values, got {data}")
        return Rigid(rot, tr)


def fit_rigid(points_from: FloatArray, points_to: FloatArray) -> Rigid:
    """Least-squares rigid transform (Kabsch, reflection guarded) with points_to ~ R points_from + t."""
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


def best_fit_plane(points: FloatArray, up: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Optimal plane (least squared distances) of points (N, 3): (barycentre (3,), unit normal (3,)),
    the normal oriented along `up` (default +z)."""
    x = np.asarray(points, dtype=np.float64)
    g = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - g)
    n = vt[2]
    ref = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    return g, (n if n @ ref >= 0 else -n)


def _rotation_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """The least rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    s = float(np.linalg.norm(v))
    ang = float(np.arctan2(s, a @ b))
    if s < 1e-15:  # parallel or opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return rotation_vector_to_matrix(ang * axis / np.linalg.norm(axis))
    return rotation_vector_to_matrix(ang * v / s)


def paper_frame(measured: FloatArray, nominal: FloatArray, up: FloatArray | None = None,
                pair: tuple[int, int] = MIDPOINT_PAIR) -> Rigid:
    """The transform from the measurement frame to the frame the paper defines (§3.1) from the six
    measured joint centres (6, 3): plane onto the nominal plane, barycentre onto the nominal
    barycentre, the line G -> midpoint(pair) onto its nominal counterpart. `up` orients the measured
    plane's normal (default +z of the measurement frame)."""
    m = np.asarray(measured, dtype=np.float64)
    q = np.asarray(nominal, dtype=np.float64)
    g, n = best_fit_plane(m, up)
    gq, nq = best_fit_plane(q)
    r1 = _rotation_between(n, nq)

    def in_plane(v: FloatArray, normal: FloatArray) -> FloatArray:
        w = v - (v @ normal) * normal
        return np.asarray(w / np.linalg.norm(w))

    i, j = pair
    v_meas = in_plane(r1 @ (0.5 * (m[i] + m[j]) - g), nq)
    v_nom = in_plane(0.5 * (q[i] + q[j]) - gq, nq)
    ang = np.arctan2(np.cross(v_meas, v_nom) @ nq, v_meas @ v_nom)
    rot = rotation_vector_to_matrix(ang * nq) @ r1
    return Rigid(rot, gq - rot @ g)

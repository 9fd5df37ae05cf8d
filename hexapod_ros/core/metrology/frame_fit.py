"""The paper's frame definitions from measured joint centres (§3.1).

The base frame of the calibrated model follows the paper: the optimal plane of the six measured
base joint centres (least squares) is made to coincide with the nominal plane, their barycentre G
with the nominal barycentre, and the remaining rotation about the normal is fixed by the line from
G to the midpoint of two joint centres (projected on the plane), made to coincide with the same
line of the nominal joints. The platform frame is defined the same way from the platform joints.
"""

from __future__ import annotations

import numpy as np

from hexapod_ros.core.model.orientation import rotation_vector_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.types import FloatArray

#: the two joints whose midpoint fixes the rotation about the plane normal (legs 1 and 2)
MIDPOINT_PAIR = (0, 1)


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

"""Tilt-and-Torsion (T&T) angles, eq. (1) of Blaise, Bonev et al. 2010.

    R(phi, theta, sigma) = Rz(phi) Ry(theta) Rz(sigma - phi)

phi is the azimuth (direction of the tilt), theta the tilt (angle between the platform z axis and the
base z axis), sigma the torsion (rotation about the platform z axis). With sigma = 0 the platform tilts
by theta about the horizontal axis at azimuth phi + 90 deg.

Canonical ranges (paper §2.1): phi in (-pi, pi], theta in [0, pi), sigma in (-pi, pi].
{phi +- pi, -theta, sigma} is the same orientation. At theta = 0 the azimuth is undefined
(R = Rz(sigma)); the canonical form then takes phi = 0, so no NaN ever appears.

Everything is vectorised: angles of shape (N,) (or scalars) give matrices of shape (N, 3, 3)
and quaternions of shape (N, 4) in ROS order (x, y, z, w). Angles are in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.types import FloatArray

#: Below this |sin(theta)| the azimuth is numerically undefined and set to 0 (the orientation then
#: moves by at most 2e-15 rad; hypothesis found that 1e-12 moved it measurably).
AZIMUTH_DEGENERACY_SIN = 1e-15


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to (-pi, pi]. Shape preserved."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi)
    out: FloatArray = np.where(w <= -np.pi, w + 2.0 * np.pi, w)
    return out


def canonical_tt(phi: ArrayLike, theta: ArrayLike, sigma: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bring T&T angles to the canonical ranges phi in (-pi, pi], theta in [0, pi), sigma in (-pi, pi].

    Uses {phi +- pi, -theta, sigma} == {phi, theta, sigma} for negative tilts, and theta -> theta - 2 pi
    periodicity. The tilt theta = pi (platform upside down) is a representational singularity and is
    rejected with RequestError. At theta == 0 the azimuth is set to 0.
    """
    phi_a, theta_a, sigma_a = np.broadcast_arrays(
        np.asarray(phi, dtype=np.float64), np.asarray(theta, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    )
    th = wrap_angle(theta_a)  # (-pi, pi]
    neg = th < 0.0
    ph = np.where(neg, phi_a + np.pi, phi_a)
    th = np.abs(th)
    if np.any(th >= np.pi):
        raise RequestError("tilt theta = 180 deg is the representational singularity of T&T angles")
    ph = np.where(np.sin(th) < AZIMUTH_DEGENERACY_SIN, 0.0, wrap_angle(ph))
    return ph, th, wrap_angle(sigma_a)


def tt_to_matrix(phi: ArrayLike, theta: ArrayLike, sigma: ArrayLike) -> FloatArray:
    """Rotation matrices of eq. (1). Angles (N,) or scalars -> (N, 3, 3) (or (3, 3) for scalars)."""
    phi_a, theta_a, sigma_a = np.broadcast_arrays(
        np.asarray(phi, dtype=np.float64), np.asarray(theta, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    )
    cp, sp = np.cos(phi_a), np.sin(phi_a)
    ct, st = np.cos(theta_a), np.sin(theta_a)
    psi = sigma_a - phi_a
    cs, ss = np.cos(psi), np.sin(psi)
    r = np.empty((*phi_a.shape, 3, 3))
    r[..., 0, 0] = cp * ct * cs - sp * ss
    r[..., 0, 1] = -cp * ct * ss - sp * cs
    r[..., 0, 2] = cp * st
    r[..., 1, 0] = sp * ct * cs + cp * ss
    r[..., 1, 1] = -sp * ct * ss + cp * cs
    r[..., 1, 2] = sp * st
    r[..., 2, 0] = -st * cs
    r[..., 2, 1] = st * ss
    r[..., 2, 2] = ct
    return r


def matrix_to_tt(r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Canonical T&T angles of rotation matrices (N, 3, 3) (or (3, 3)) -> three arrays (N,).

    theta = atan2(sqrt(r02^2 + r12^2), r22); phi = atan2(r12, r02);
    sigma = atan2(r10 - r01, r00 + r11), which stays exact at theta = 0 where phi is undefined.
    """
    m = np.asarray(r, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise RequestError(f"rotation matrices must have shape (..., 3, 3), got {m.shape}")
    s_theta = np.hypot(m[..., 0, 2], m[..., 1, 2])
    theta = np.arctan2(s_theta, m[..., 2, 2])
    if np.any(theta >= np.pi - 1e-12):
        raise RequestError("tilt theta = 180 deg is the representational singularity of T&T angles")
    phi = np.where(s_theta < AZIMUTH_DEGENERACY_SIN, 0.0, np.arctan2(m[..., 1, 2], m[..., 0, 2]))
    sigma = np.arctan2(m[..., 1, 0] - m[..., 0, 1], m[..., 0, 0] + m[..., 1, 1])
    return wrap_angle(phi), theta, wrap_angle(sigma)


def tt_to_quaternion(phi: ArrayLike, theta: ArrayLike, sigma: ArrayLike) -> FloatArray:
    """Unit quaternions (x, y, z, w) of eq. (1). Angles (N,) -> (N, 4).

    Closed form of q = qz(phi) qy(theta) qz(sigma - phi):
    w = cos(theta/2) cos(sigma/2), x = -sin(theta/2) sin(phi - sigma/2),
    y = sin(theta/2) cos(phi - sigma/2), z = cos(theta/2) sin(sigma/2). w >= 0 is not enforced.
    """
    phi_a, theta_a, sigma_a = np.broadcast_arrays(
        np.asarray(phi, dtype=np.float64), np.asarray(theta, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    )
    ch, sh = np.cos(theta_a / 2.0), np.sin(theta_a / 2.0)
    d = phi_a - sigma_a / 2.0
    q = np.empty((*phi_a.shape, 4))
    q[..., 0] = -sh * np.sin(d)
    q[..., 1] = sh * np.cos(d)
    q[..., 2] = ch * np.sin(sigma_a / 2.0)
    q[..., 3] = ch * np.cos(sigma_a / 2.0)
    return q


def normalise_quaternion(q: ArrayLike, *, field: str = "orientation") -> FloatArray:
    """Normalise quaternions (N, 4) (x, y, z, w); a non-finite or near-zero one raises RequestError naming `field`."""
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape[-1] != 4:
        raise RequestError(f"{field}: a quaternion has 4 components (x, y, z, w), got shape {qa.shape}")
    if not np.all(np.isfinite(qa)):
        raise RequestError(f"{field}: quaternion has non-finite components {qa.tolist()}")
    n = np.linalg.norm(qa, axis=-1, keepdims=True)
    if np.any(n < 1e-6):
        raise RequestError(f"{field}: quaternion norm {float(np.min(n)):.3g} is too small to define a rotation")
    out: FloatArray = qa / n
    return out


def quaternion_to_tt(q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Canonical T&T angles of quaternions (N, 4) in (x, y, z, w) order (normalised here)."""
    qa = normalise_quaternion(q)
    x, y, z, w = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    sh = np.hypot(x, y)
    ch = np.hypot(z, w)
    theta = 2.0 * np.arctan2(sh, ch)
    if np.any(theta >= np.pi - 1e-12):
        raise RequestError("tilt theta = 180 deg is the representational singularity of T&T angles")
    half_sigma = np.arctan2(z, w)
    sigma = 2.0 * half_sigma
    phi = np.where(np.sin(theta) < AZIMUTH_DEGENERACY_SIN, 0.0, half_sigma + np.arctan2(-x, y))
    return wrap_angle(phi), theta, wrap_angle(sigma)


def quaternion_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices (N, 3, 3) of quaternions (N, 4) (x, y, z, w), normalised here."""
    qa = normalise_quaternion(q)
    x, y, z, w = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    r = np.empty((*qa.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quaternion(r: ArrayLike) -> FloatArray:
    """Unit quaternions (N, 4) (x, y, z, w), w >= 0, of rotation matrices (N, 3, 3).

    Shepperd's method: the largest of the four squared components is taken first, so the result is
    accurate for every rotation.
    """
    m = np.asarray(r, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    # case w largest
    s = np.sqrt(np.maximum(1.0 + cand[np.arange(len(k)), k] * 2.0 - tr, 1e-300)) * 2.0  # 4*|largest component|
    i0 = k == 0
    q[i0, 3] = 0.25 * s[i0]
    q[i0, 0] = (m[i0, 2, 1] - m[i0, 1, 2]) / s[i0]
    q[i0, 1] = (m[i0, 0, 2] - m[i0, 2, 0]) / s[i0]
    q[i0, 2] = (m[i0, 1, 0] - m[i0, 0, 1]) / s[i0]
    i1 = k == 1
    q[i1, 0] = 0.25 * s[i1]
    q[i1, 3] = (m[i1, 2, 1] - m[i1, 1, 2]) / s[i1]
    q[i1, 1] = (m[i1, 0, 1] + m[i1, 1, 0]) / s[i1]
    q[i1, 2] = (m[i1, 0, 2] + m[i1, 2, 0]) / s[i1]
    i2 = k == 2
    q[i2, 1] = 0.25 * s[i2]
    q[i2, 3] = (m[i2, 0, 2] - m[i2, 2, 0]) / s[i2]
    q[i2, 0] = (m[i2, 0, 1] + m[i2, 1, 0]) / s[i2]
    q[i2, 2] = (m[i2, 1, 2] + m[i2, 2, 1]) / s[i2]
    i3 = k == 3
    q[i3, 2] = 0.25 * s[i3]
    q[i3, 3] = (m[i3, 1, 0] - m[i3, 0, 1]) / s[i3]
    q[i3, 0] = (m[i3, 0, 2] + m[i3, 2, 0]) / s[i3]
    q[i3, 1] = (m[i3, 1, 2] + m[i3, 2, 1]) / s[i3]
    q *= np.where(q[:, 3:4] < 0.0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape((*shape, 4))


def rotation_vector_to_matrix(w: ArrayLike) -> FloatArray:
    """Rodrigues' formula: rotation vectors (N, 3) (axis * angle, rad) -> (N, 3, 3)."""
    wa = np.asarray(w, dtype=np.float64)
    th2 = np.einsum("...i,...i->...", wa, wa)
    th = np.sqrt(th2)
    small = th2 < 1e-16
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = wa[..., 0], wa[..., 1], wa[..., 2]
    r = np.empty((*wa.shape[:-1], 3, 3))
    r[..., 0, 0] = 1.0 - b * (y * y + z * z)
    r[..., 0, 1] = -a * z + b * x * y
    r[..., 0, 2] = a * y + b * x * z
    r[..., 1, 0] = a * z + b * x * y
    r[..., 1, 1] = 1.0 - b * (x * x + z * z)
    r[..., 1, 2] = -a * x + b * y * z
    r[..., 2, 0] = -a * y + b * x * z
    r[..., 2, 1] = a * x + b * y * z
    r[..., 2, 2] = 1.0 - b * (x * x + y * y)
    return r


def rotation_angle_between(r1: ArrayLike, r2: ArrayLike) -> FloatArray:
    """Angle (rad) of the rotation r1^T r2, for matrices (N, 3, 3). Accurate for small angles."""
    a = np.asarray(r1, dtype=np.float64)
    b = np.asarray(r2, dtype=np.float64)
    d = np.swapaxes(a, -1, -2) @ b
    # sin from the skew part, cos from the trace: atan2 keeps precision near 0 and pi.
    sx = d[..., 2, 1] - d[..., 1, 2]
    sy = d[..., 0, 2] - d[..., 2, 0]
    sz = d[..., 1, 0] - d[..., 0, 1]
    s = 0.5 * np.sqrt(sx * sx + sy * sy + sz * sz)
    c = 0.5 * (d[..., 0, 0] + d[..., 1, 1] + d[..., 2, 2] - 1.0)
    return np.arctan2(s, c)


def matrix_to_rotation_vector(r: ArrayLike) -> FloatArray:
    """Rotation vectors (N, 3) (axis * angle, angle in [0, pi]) of rotation matrices (N, 3, 3);
    the inverse of rotation_vector_to_matrix, through the quaternion (accurate near 0)."""
    q = matrix_to_quaternion(r)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return np.asarray(v * scale[..., None])


def rpy_to_matrix(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> FloatArray:
    """Rotation matrices (N, 3, 3) of roll, pitch, yaw (N,), rad: R = Rz(yaw) Ry(pitch) Rx(roll), fixed axes
    (LinuxCNC's A, B, C as genhexkins and posemath's pmRpyMatConvert define them)."""
    r, p, y = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (roll, pitch, yaw))
    sr, cr, sp, cp, sy, cy = np.sin(r), np.cos(r), np.sin(p), np.cos(p), np.sin(y), np.cos(y)
    m = np.empty((r.shape[0], 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = -sp, cp * sr, cp * cr
    return m


def matrix_to_rpy(r: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Roll, pitch, yaw (N,), rad, of rotation matrices (N, 3, 3) (rpy_to_matrix's inverse; pitch in
    [-pi/2, pi/2], roll and yaw in (-pi, pi])."""
    m = np.asarray(r, dtype=np.float64).reshape(-1, 3, 3)
    pitch = np.arctan2(-m[:, 2, 0], np.hypot(m[:, 0, 0], m[:, 1, 0]))
    roll = np.arctan2(m[:, 2, 1], m[:, 2, 2])
    yaw = np.arctan2(m[:, 1, 0], m[:, 0, 0])
    return roll, pitch, yaw

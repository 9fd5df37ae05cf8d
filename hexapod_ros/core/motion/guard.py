"""Workspace guard rules: every setpoint checked against the machine's real limits, with reasons.

Limit tiers (bit values match CheckPose.srv):
  stroke            rho_min_i <= |l_i| <= rho_max_i
  base joint angle  angle between leg i and its base Cardan joint's axis <= cone half-angle
  platform joint    angle between leg i and its platform joint's axis (moving with the platform)
  leg interference  distance between the axes of any two legs >= leg diameter (legs as cylinders)
  singularity       sigma_min of the length-normalised Jacobian >= margin
  envelope          optional user envelope: vertical cylinder (centre, radius, z range) and max tilt
All checks are vectorised over poses (N,). Joint axes default to each leg's direction at home
(the neutral position of a Cardan joint); the defaults of the cone half-angles are stated in
`GuardLimits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntFlag
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hexapod_ros.core import violation_bits
from hexapod_ros.core.errors import ConfigurationError, GeometryError, RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import matrix_to_tt, rotation_vector_to_matrix
from hexapod_ros.core.types import FloatArray

if TYPE_CHECKING:
    from hexapod_ros.core import kernels
else:
    from hexapod_ros.core.compiled import kernels  # numba loads at the first kernel call


class Violation(IntFlag):
    """Bitfield of violated limit tiers (the bits of core.kernels, checked against CheckPose.srv by test_guard)."""

    NONE = 0
    INVALID = violation_bits.VIOLATION_INVALID
    STROKE_MIN = violation_bits.VIOLATION_STROKE_MIN
    STROKE_MAX = violation_bits.VIOLATION_STROKE_MAX
    BASE_JOINT_ANGLE = violation_bits.VIOLATION_BASE_JOINT_ANGLE
    PLATFORM_JOINT_ANGLE = violation_bits.VIOLATION_PLATFORM_JOINT_ANGLE
    LEG_INTERFERENCE = violation_bits.VIOLATION_LEG_INTERFERENCE
    SINGULARITY = violation_bits.VIOLATION_SINGULARITY
    ENVELOPE = violation_bits.VIOLATION_ENVELOPE


@dataclass(frozen=True)
class Envelope:
    """User envelope: a vertical cylinder (base frame) and a largest tilt (the paper's proposal:
    plan inside the inscribed cylinder of the maximum tilt workspace for that tilt)."""

    centre_xy: tuple[float, float]
    radius: float
    z_min: float
    z_max: float
    max_tilt: float  # rad

    def __post_init__(self) -> None:
        vals = [*self.centre_xy, self.radius, self.z_min, self.z_max, self.max_tilt]
        if not all(np.isfinite(vals)) or self.radius <= 0 or self.z_min >= self.z_max or not 0 <= self.max_tilt < np.pi:
            raise ConfigurationError(f"envelope: need finite radius > 0, z_min < z_max, 0 <= max_tilt < 180 deg; got {self}")


@dataclass(frozen=True)
class GuardLimits:
    """Configurable limits beyond the stroke (which comes from the geometry).

    Defaults: Cardan joint cone half-angle 40 deg at base and platform (a typical motion-base
    U-joint range), leg diameter 0.15 m, smallest singular value 0.05 of the normalised Jacobian.
    """

    base_joint_half_angle: float = float(np.radians(40.0))
    platform_joint_half_angle: float = float(np.radians(40.0))
    leg_diameter: float = 0.15
    min_singular_value: float = 0.05
    envelope: Envelope | None = None
    base_joint_axes: FloatArray | None = field(default=None, compare=False)  # (6, 3) unit, base frame
    platform_joint_axes: FloatArray | None = field(default=None, compare=False)  # (6, 3) unit, platform frame

    def __post_init__(self) -> None:
        for name in ("base_joint_half_angle", "platform_joint_half_angle"):
            v = getattr(self, name)
            if not np.isfinite(v) or not 0 < v <= np.pi:
                raise ConfigurationError(f"{name} must be in (0, 180] deg, got {np.degrees(v)} deg")
        if not np.isfinite(self.leg_diameter) or self.leg_diameter < 0:
            raise ConfigurationError(f"leg_diameter must be >= 0 m, got {self.leg_diameter}")
        if not np.isfinite(self.min_singular_value) or self.min_singular_value < 0:
            raise ConfigurationError(f"min_singular_value must be >= 0, got {self.min_singular_value}")


#: the guard's limits as the workspace_guard node's parameters name them (SI: rad, m), in one place: the guard
#: node takes its limits through guard_limits_from, and whatever plans motions for it (the calibration node, an
#: offline campaign) reads the same parameters through it, so that planning never assumes other limits
GUARD_LIMIT_PARAMETERS: tuple[str, ...] = (
    "base_joint_half_angle", "platform_joint_half_angle", "leg_diameter", "min_singular_value", "envelope_enabled",
    "envelope_centre_xy", "envelope_radius", "envelope_z_min", "envelope_z_max", "envelope_max_tilt")

#: the envelope's parameter defaults (the guard node's: used while envelope_enabled is false)
ENVELOPE_DEFAULTS: dict[str, object] = {"envelope_enabled": False, "envelope_centre_xy": [0.0, 0.0],
                                        "envelope_radius": 0.1, "envelope_z_min": 1.1, "envelope_z_max": 1.25,
                                        "envelope_max_tilt": 0.1745}


def guard_limit_defaults() -> dict[str, object]:
    """Every name of GUARD_LIMIT_PARAMETERS with its default value (the guard node declares these)."""
    d = GuardLimits()
    return {"base_joint_half_angle": d.base_joint_half_angle, "platform_joint_half_angle": d.platform_joint_half_angle,
            "leg_diameter": d.leg_diameter, "min_singular_value": d.min_singular_value, **ENVELOPE_DEFAULTS}


def guard_limits_from(values: dict[str, object]) -> GuardLimits:
    """GuardLimits from the guard's parameters (names of GUARD_LIMIT_PARAMETERS; a name absent takes its
    default). A value of the wrong kind is a ConfigurationError naming the parameter and the value."""
    unknown = sorted(set(values) - set(GUARD_LIMIT_PARAMETERS))
    if unknown:
        raise ConfigurationError(f"guard limits: unknown parameter(s) {', '.join(unknown)}")
    v = {**guard_limit_defaults(), **values}

    def number(name: str) -> float:
        x = v[name]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            raise ConfigurationError(f"{name} must be a finite number (SI), got {x!r}")
        return float(x)

    env = None
    enabled = v["envelope_enabled"]
    if not isinstance(enabled, bool):
        raise ConfigurationError(f"envelope_enabled must be true or false, got {enabled!r}")
    if enabled:
        raw = v["envelope_centre_xy"]
        cxy = [] if isinstance(raw, (str, bytes)) or not hasattr(raw, "__iter__") else list(raw)
        if len(cxy) != 2 or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(float(c)) for c in cxy):
            raise ConfigurationError(f"envelope_centre_xy must have 2 finite values (m), got {raw!r}")
        env = Envelope((float(cxy[0]), float(cxy[1])), number("envelope_radius"), number("envelope_z_min"),
                       number("envelope_z_max"), number("envelope_max_tilt"))
    return GuardLimits(base_joint_half_angle=number("base_joint_half_angle"),
                       platform_joint_half_angle=number("platform_joint_half_angle"),
                       leg_diameter=number("leg_diameter"), min_singular_value=number("min_singular_value"),
                       envelope=env)


@dataclass(frozen=True)
class GuardResult:
    """Checks of N poses.

    Attributes:
        ok: (N,) no limit violated.
        violations: (N,) Violation bitfield.
        lengths, stroke_margin: (N, 6), m.
        base_angle, platform_angle: (N, 6) joint angles, rad; joint_angle_margin (N, 6), rad.
        leg_clearance: (N,) smallest distance between leg axes minus the diameter, m; closest_pair (N, 2).
        min_singular_value: (N,).
        envelope_margin: (N,) m (inf without envelope).
        margin: (N,) distance-type margin to the nearest limit (stroke, clearance, envelope), m.
    """

    ok: NDArray[np.bool_]
    violations: NDArray[np.int64]
    lengths: FloatArray
    stroke_margin: FloatArray
    base_angle: FloatArray
    platform_angle: FloatArray
    joint_angle_margin: FloatArray
    leg_clearance: FloatArray
    closest_pair: NDArray[np.int64]
    min_singular_value: FloatArray
    envelope_margin: FloatArray
    margin: FloatArray

    def reasons(self, k: int = 0) -> list[str]:
        """Human-readable violations of pose k (SI units)."""
        v = Violation(int(self.violations[k]))
        out: list[str] = []
        if Violation.INVALID in v:
            return [f"invalid pose (non-finite values, or a position beyond {POSITION_LIMIT:.0f} m)"]
        for i in range(6):
            if self.stroke_margin[k, i] < 0:
                out.append(f"{LEG_NAMES[i]} stroke: length {self.lengths[k, i]:.6f} m outside limits by "
                           f"{-self.stroke_margin[k, i] * 1e3:.3f} mm")
        for i in range(6):
            if self.joint_angle_margin[k, i] < 0:
                out.append(f"{LEG_NAMES[i]} joint angle: base {np.degrees(self.base_angle[k, i]):.2f} deg, platform "
                           f"{np.degrees(self.platform_angle[k, i]):.2f} deg beyond the joint cone")
        if Violation.LEG_INTERFERENCE in v:
            a, b = self.closest_pair[k]
            out.append(f"{LEG_NAMES[a]} and {LEG_NAMES[b]} interfere: axes {self.leg_clearance[k] * 1e3:.1f} mm "
                       "closer than one leg diameter")
        if Violation.SINGULARITY in v:
            out.append(f"singularity margin: sigma_min {self.min_singular_value[k]:.4f} below the limit")
        if Violation.ENVELOPE in v:
            out.append(f"outside the user envelope by {-self.envelope_margin[k] * 1e3:.3f} mm (or tilt beyond it)")
        return out


def segment_distances(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
    """Smallest distance between segments p0-p1 and q0-q1, all (N, 3) -> (N,) (clamped closest points)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    den = a * e - b * b
    s = np.where(den > 1e-18, np.clip((b * f - c * e) / np.where(den > 1e-18, den, 1.0), 0, 1), 0.0)
    t = (b * s + f) / e
    # clamp t, then recompute s for the clamped t
    t_c = np.clip(t, 0, 1)
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = t_c
    diff = (p0 + d1 * s[:, None]) - (q0 + d2 * t[:, None])
    out: FloatArray = np.linalg.norm(diff, axis=1)
    return out


PAIRS = np.array([(i, j) for i in range(6) for j in range(i + 1, 6)])
# a position farther than this from the base origin is not a pose of any hexapod (and its squared leg
# lengths would overflow to inf at 1e154 m): INVALID, with finite margins, instead of NaN arithmetic
POSITION_LIMIT = 1.0e3  # m


class Guard:
    """The guard's rules for one geometry (limits follow the geometry when another is loaded)."""

    def __init__(self, kin: Kinematics, limits: GuardLimits | None = None) -> None:
        self.kin = kin
        lim = limits or GuardLimits()
        home = kin.inverse(kin.home_position, kin.home_rotation)
        u_home = home.unit_vectors[0]
        if lim.base_joint_axes is None:
            lim = replace(lim, base_joint_axes=u_home.copy())
        if lim.platform_joint_axes is None:
            lim = replace(lim, platform_joint_axes=(kin.home_rotation.T @ u_home.T).T)
        for name in ("base_joint_axes", "platform_joint_axes"):
            ax = np.asarray(getattr(lim, name), dtype=np.float64)
            if ax.shape != (6, 3) or not np.all(np.isfinite(ax)) or np.any(np.linalg.norm(ax, axis=1) < 1e-9):
                raise GeometryError(f"{name} must be six finite non-zero 3-vectors")
            object.__setattr__(lim, name, ax / np.linalg.norm(ax, axis=1, keepdims=True))
        self.limits = lim
        g = kin.geometry
        e = lim.envelope
        self._one_args = (np.ascontiguousarray(g.base_joints, dtype=np.float64),
                          np.ascontiguousarray(g.platform_joints, dtype=np.float64),
                          np.ascontiguousarray(g.stroke_min, dtype=np.float64),
                          np.ascontiguousarray(g.stroke_max, dtype=np.float64),
                          np.ascontiguousarray(lim.base_joint_axes), np.ascontiguousarray(lim.platform_joint_axes),
                          np.array([lim.base_joint_half_angle, lim.platform_joint_half_angle, lim.leg_diameter,
                                    lim.min_singular_value]), float(kin.length_scale),
                          np.array([0.0] * 7 if e is None else [1.0, e.centre_xy[0], e.centre_xy[1], e.radius, e.z_min,
                                                                e.z_max, e.max_tilt]))

    def check(self, position: FloatArray, rotation: FloatArray) -> GuardResult:
        """Check poses p (N, 3), R (N, 3, 3). One pose (a jog setpoint, a service call) goes through
        the compiled twin of these rules (core.kernels.guard_check_one); `check_batch` is the numpy path."""
        p = np.asarray(position, dtype=np.float64)
        r = np.asarray(rotation, dtype=np.float64)
        if (p.size == 3 and r.size == 9 and all(map(math.isfinite, p.ravel().tolist() + r.ravel().tolist()))
                and max(map(abs, p.ravel().tolist())) <= POSITION_LIMIT):
            return self._check_one(p.reshape(3), r.reshape(3, 3))
        return self.check_batch(p, r)

    def _check_one(self, p: FloatArray, r: FloatArray) -> GuardResult:
        out6, out = np.empty((5, 6)), np.empty(5)  # C-contiguous: the kernel's compiled (cached) signature
        bits = kernels.guard_check_one(np.ascontiguousarray(p), np.ascontiguousarray(r), *self._one_args, out6, out)
        k = int(out[1])
        return GuardResult(np.array([bits == 0]), np.array([bits], dtype=np.int64), out6[0:1], out6[1:2], out6[2:3],
                           out6[3:4], out6[4:5], out[0:1], PAIRS[k : k + 1], out[2:3], out[3:4], out[4:5])

    def check_batch(self, position: FloatArray, rotation: FloatArray) -> GuardResult:
        """Check poses p (N, 3), R (N, 3, 3), vectorised in numpy."""
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
        n = p.shape[0]
        invalid = ~(np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(r.reshape(n, 9)), axis=1)
                    & np.all(np.abs(np.nan_to_num(p)) <= POSITION_LIMIT, axis=1))
        p = np.where(invalid[:, None], self.kin.home_position, p)
        r = np.where(invalid[:, None, None], self.kin.home_rotation, r)
        lim = self.limits
        g = self.kin.geometry
        ik = self.kin.inverse(p, r)
        viol = np.where(invalid, Violation.INVALID, 0).astype(np.int64)
        viol |= np.where(np.any(ik.lengths < g.stroke_min, axis=1), Violation.STROKE_MIN, 0)
        viol |= np.where(np.any(ik.lengths > g.stroke_max, axis=1), Violation.STROKE_MAX, 0)
        u = ik.unit_vectors
        assert lim.base_joint_axes is not None and lim.platform_joint_axes is not None
        cos_b = np.einsum("nik,ik->ni", u, lim.base_joint_axes)
        axes_p = np.einsum("nkj,ij->nik", r, lim.platform_joint_axes)  # platform joint axes in the base frame
        cos_p = np.einsum("nik,nik->ni", u, axes_p)
        ang_b = np.arccos(np.clip(cos_b, -1, 1))
        ang_p = np.arccos(np.clip(cos_p, -1, 1))
        ja_margin = np.minimum(lim.base_joint_half_angle - ang_b, lim.platform_joint_half_angle - ang_p)
        viol |= np.where(np.any(ang_b > lim.base_joint_half_angle, axis=1), Violation.BASE_JOINT_ANGLE, 0)
        viol |= np.where(np.any(ang_p > lim.platform_joint_half_angle, axis=1), Violation.PLATFORM_JOINT_ANGLE, 0)
        a = g.base_joints
        b_world = p[:, None, :] + np.einsum("nkj,ij->nik", r, g.platform_joints)  # B_i in the base frame
        npair = len(PAIRS)
        dist = segment_distances(np.broadcast_to(a[PAIRS[:, 0]], (n, npair, 3)).reshape(-1, 3),
                                 b_world[:, PAIRS[:, 0]].reshape(-1, 3),
                                 np.broadcast_to(a[PAIRS[:, 1]], (n, npair, 3)).reshape(-1, 3),
                                 b_world[:, PAIRS[:, 1]].reshape(-1, 3)).reshape(n, npair)
        k = np.argmin(dist, axis=1)
        clearance = dist[np.arange(n), k] - lim.leg_diameter
        viol |= np.where(clearance < 0, Violation.LEG_INTERFERENCE, 0)
        sm = self.kin.singularity_of(self.kin.jacobian_of(ik, p))
        viol |= np.where(sm.min_singular_value < lim.min_singular_value, Violation.SINGULARITY, 0)
        env_margin = np.full(n, np.inf)
        if lim.envelope is not None:
            e = lim.envelope
            rad = e.radius - np.hypot(p[:, 0] - e.centre_xy[0], p[:, 1] - e.centre_xy[1])
            env_margin = np.minimum(rad, np.minimum(p[:, 2] - e.z_min, e.z_max - p[:, 2]))
            _, tilt, _ = matrix_to_tt(r)
            env_bad = (env_margin < 0) | (tilt > e.max_tilt)
            viol |= np.where(env_bad, Violation.ENVELOPE, 0)
        margin = np.minimum(np.minimum(ik.stroke_margin.min(axis=1), clearance), env_margin)
        margin = np.where(invalid, -np.inf, margin)  # the other figures are those of home, stand-ins
        viol = np.where(invalid, Violation.INVALID, viol)
        return GuardResult(viol == 0, viol, ik.lengths, ik.stroke_margin, ang_b, ang_p, ja_margin, clearance,
                           PAIRS[k], sm.min_singular_value, env_margin, margin)

    def check_trajectory(self, times: FloatArray, position: FloatArray, rotation: FloatArray
                         ) -> tuple[bool, float, float, int]:
        """Check a timed path (N samples). Returns (ok, first violating time (nan if none),
        fraction of the duration executable before it, index of the first violating sample (-1))."""
        t = np.asarray(times, dtype=np.float64)
        if t.ndim != 1 or len(t) < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise RequestError("times must be a non-empty, finite, non-decreasing sequence (s)")
        res = self.check(position, rotation)
        bad = np.flatnonzero(~res.ok)
        if not bad.size:
            return True, float("nan"), 1.0, -1
        k = int(bad[0])
        span = t[-1] - t[0]
        frac = 0.0 if k == 0 else ((t[k - 1] - t[0]) / span if span > 0 else 0.0)
        return False, float(t[k]), float(frac), k

    def furthest_along(self, position: FloatArray, rotation: FloatArray, direction: FloatArray,
                       max_distance: float, step: float = 0.002, tolerance: float = 1e-5
                       ) -> tuple[float, FloatArray, FloatArray]:
        """Furthest valid pose along a twist direction from a valid start (PI's TRA? idea).

        direction: (6,) = [v (m per unit), w (rad per unit)]; the path is p + s v, exp(s [w]) R for
        s in [0, max_distance] along the normalised direction. The path is sampled every `step`
        and the first failing interval bisected to `tolerance`: every sample up to the returned s
        passes the guard (a violation narrower than `step` between two valid samples would not be
        seen; the guard still checks every setpoint). Returns (s, p, R).
        """
        d = np.asarray(direction, dtype=np.float64)
        if d.shape != (6,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise RequestError("direction must be 6 finite numbers, not all zero")
        if not np.isfinite(max_distance) or max_distance <= 0:
            raise RequestError(f"max_distance must be > 0, got {max_distance}")
        p0 = np.asarray(position, dtype=np.float64)
        r0 = np.asarray(rotation, dtype=np.float64)
        scale = float(np.linalg.norm(d))
        v, w = d[:3] / scale, d[3:] / scale

        def poses(s: FloatArray) -> tuple[FloatArray, FloatArray]:
            return p0 + s[:, None] * v, rotation_vector_to_matrix(s[:, None] * w) @ r0

        if not self.check(p0[None], r0[None]).ok[0]:
            return 0.0, p0, r0
        s = np.arange(1, int(np.ceil(max_distance / step)) + 1) * step
        s = np.minimum(s, max_distance)
        ok = self.check(*poses(s)).ok
        bad = np.flatnonzero(~ok)
        if not bad.size:
            pe, re = poses(np.array([max_distance]))
            return float(max_distance), pe[0], re[0]
        lo = 0.0 if bad[0] == 0 else float(s[bad[0] - 1])
        hi = float(s[bad[0]])
        while hi - lo > tolerance:
            mid = 0.5 * (lo + hi)
            if self.check(*poses(np.array([mid]))).ok[0]:
                lo = mid
            else:
                hi = mid
        pe, re = poses(np.array([lo]))
        return lo, pe[0], re[0]

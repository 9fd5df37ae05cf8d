"""Inverse and forward kinematics, Jacobian and singularity measures of a 6-6 hexapod.

Pose: position p of the platform frame origin P in the base frame (N, 3), m, and rotation
R of the platform frame (N, 3, 3). Leg i vector l_i = p + R b_i - a_i, length rho_i = |l_i|,
unit vector u_i = l_i / rho_i.

Jacobian (inverse-kinematic, "leg-rate") J (N, 6, 6), row i = [u_i^T, ((R b_i) x u_i)^T], so that
rho_dot = J [v; omega] with v the velocity of P and omega the platform angular velocity, both in
the base frame. It is also the matrix Newton's method inverts in forward kinematics: for a
small pose increment (dp, dw) (dw a rotation vector applied on the left, R <- exp([dw]x) R),
d rho = J [dp; dw] to first order, so Newton-Raphson with this J converges quadratically.

Singularity measures are computed on the length-normalised Jacobian
J_n = [u_i, (R b_i x u_i) / s] with s = mean |b_i| (the platform radius), which makes all columns
dimensionless; det J keeps its sign under that scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from hexapod_ros.core.errors import GeometryError, RequestError
from hexapod_ros.core.model.geometry import LEG_NAMES, HexapodGeometry
from hexapod_ros.core.model.orientation import matrix_to_tt, rotation_vector_to_matrix, tt_to_matrix
from hexapod_ros.core.types import BoolArray, FloatArray, IntArray

if TYPE_CHECKING:
    from hexapod_ros.core import kernels
else:
    from hexapod_ros.core.compiled import kernels  # numba loads at the first kernel call

#: FK stop rule: largest leg-length residual, m (1e-9 mm).
FK_TOLERANCE = 1e-12
#: FK iteration limit (LinuxCNC genhexkins uses 120).
FK_MAX_ITERATIONS = 30
#: Chunk of poses processed at once by the batch kernels (keeps temporaries in cache).
CHUNK = 4096
#: Up to this many simultaneous solves FK uses LAPACK per matrix instead of column-wise elimination.
SMALL_BATCH = 16
#: the float64 dtype, compared by identity on the single-pose paths (a byte-swapped or other dtype takes the batch path)
_FLOAT64 = np.dtype(np.float64)


def _contiguous(x: ArrayLike) -> FloatArray:
    """x as a C-contiguous float64 array, itself when it already is one (a single solve's arguments)."""
    if type(x) is np.ndarray and x.dtype is _FLOAT64 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64))


class FKStatus(IntEnum):
    """Outcome of a forward-kinematics solve (values match SolveFK.srv STATUS_*)."""

    CONVERGED = 0
    INVALID_INPUT = 1
    OUTSIDE_STROKE = 2
    MAX_ITERATIONS = 3
    DIVERGED = 4
    SINGULAR = 5
    WRONG_BRANCH = 6


class LegStatus(IntEnum):
    """Per-leg stroke status (values match SolveIK.srv STATUS_*)."""

    OK = 0
    BELOW_MIN_STROKE = 1
    ABOVE_MAX_STROKE = 2


@dataclass(frozen=True)
class IKResult:
    """Inverse kinematics of N poses.

    Attributes:
        leg_vectors: l_i = p + R b_i - a_i, (N, 6, 3), m.
        lengths: |l_i|, (N, 6), m.
        unit_vectors: u_i, (N, 6, 3).
        leg_status: LegStatus per leg, (N, 6).
        stroke_margin: signed distance to the nearest stroke end, (N, 6), m (negative = violated).
    """

    leg_vectors: FloatArray
    lengths: FloatArray
    unit_vectors: FloatArray
    leg_status: IntArray
    stroke_margin: FloatArray

    @property
    def reachable(self) -> BoolArray:
        """(N,) True where every leg is inside its stroke."""
        out: BoolArray = np.all(self.leg_status == LegStatus.OK, axis=1)
        return out


@dataclass(frozen=True)
class SingularityMeasures:
    """Singularity measures of N Jacobians (length-normalised, see module docstring).

    Attributes:
        det_sign: sign of det J, (N,) in {-1, 0, 1} (0 when sigma_min < 1e-12).
        min_singular_value: smallest singular value of J_n, (N,).
        condition_number: sigma_max / sigma_min of J_n, (N,) (inf when singular).
        length_scale: s used to normalise the angular columns, m.
    """

    det_sign: IntArray
    min_singular_value: FloatArray
    condition_number: FloatArray
    length_scale: float


@dataclass(frozen=True)
class FKResult:
    """Forward kinematics of N sets of leg lengths.

    Attributes:
        position: (N, 3), m (NaN where not success).
        rotation: (N, 3, 3) (NaN where not success).
        success: (N,).
        status: FKStatus per solve, (N,).
        iterations: Newton steps taken, (N,).
        residual: max_i |rho_i(pose) - rho_i| of the returned pose, (N,), m (of the last iterate on failure).
    """

    position: FloatArray
    rotation: FloatArray
    success: BoolArray
    status: IntArray
    iterations: IntArray
    residual: FloatArray

    @classmethod
    def _of(cls, position: FloatArray, rotation: FloatArray, success: BoolArray, status: IntArray,
            iterations: IntArray, residual: FloatArray) -> FKResult:
        """The same result as the constructor, without its frozen-dataclass field-by-field set-up (1.2 us of a 7 us
        single solve): the fields go into the instance's dict at once."""
        out = object.__new__(cls)
        out.__dict__.update(position=position, rotation=rotation, success=success, status=status,
                            iterations=iterations, residual=residual)
        return out

    def message(self, k: int = 0) -> str:
        """Human-readable outcome of solve k."""
        st = FKStatus(int(self.status[k]))
        res_mm = float(self.residual[k]) * 1e3
        return {
            FKStatus.CONVERGED: f"converged in {int(self.iterations[k])} iterations, residual {res_mm:.3g} mm",
            FKStatus.INVALID_INPUT: "leg lengths must be six finite positive numbers (m)",
            FKStatus.OUTSIDE_STROKE: "leg lengths outside the stroke limits",
            FKStatus.MAX_ITERATIONS: f"no convergence within {int(self.iterations[k])} iterations (residual {res_mm:.3g} mm)",
            FKStatus.DIVERGED: f"Newton iteration diverged (residual {res_mm:.3g} mm): no assembly near the seed",
            FKStatus.SINGULAR: "Jacobian singular along the iteration: no unique pose near the seed",
            FKStatus.WRONG_BRANCH: "converged to a different assembly mode (sign of det J differs from home)",
        }[st]


class Kinematics:
    """Kinematics of one geometry, with the precomputed matrices of the batch kernels.

    Construct once per geometry (cheap); every method is vectorised over poses.
    """

    def __init__(self, geometry: HexapodGeometry) -> None:
        self.geometry = geometry
        a = geometry.base_joints
        b = geometry.platform_joints
        self._a = a
        self._b = b
        self._a_c = np.ascontiguousarray(a, dtype=np.float64)
        self._b_c = np.ascontiguousarray(b, dtype=np.float64)
        self._stroke_min = np.ascontiguousarray(geometry.stroke_min, dtype=np.float64)
        self._stroke_max = np.ascontiguousarray(geometry.stroke_max, dtype=np.float64)
        self._run_away = 10.0 * float(np.max(geometry.stroke_max))
        # Batch kernel: leg components C (18, m), row 6k + i = component k of leg i, as one GEMM
        # C = W F with features F (13, m) = [R00 R01 R02 R10 ... R22, px, py, pz, 1] per pose:
        # C[6k + i] = sum_j R[k, j] b[i, j] + p[k] - a[i, k].
        w = np.zeros((18, 13))
        for k in range(3):
            for j in range(3):
                w[6 * k : 6 * k + 6, 3 * k + j] = b[:, j]
            w[6 * k : 6 * k + 6, 9 + k] = 1.0
            w[6 * k : 6 * k + 6, 12] = -a[:, k]
        self._w = w
        self.length_scale = geometry.platform_radius
        self._column_scale = np.array([1.0, 1.0, 1.0, self.length_scale, self.length_scale, self.length_scale])
        self._ref_position = np.asarray(geometry.level_assembly, dtype=np.float64)
        self.home_det_sign = 0  # set after home is found; 0 = no branch check yet
        self._precond = np.eye(6)
        self._precond_t = np.eye(6)
        self.home_position, self.home_rotation = self._find_home()
        self.home_det_sign = int(self.singularity(self.home_position, self.home_rotation).det_sign[0])
        if self.home_det_sign == 0:
            raise GeometryError(f"geometry '{geometry.name}': home pose is singular")
        # FK preconditioner H = J_home^-1 (see _solve_soa)
        self._precond = np.linalg.inv(self.jacobian(self.home_position, self.home_rotation)[0])
        self._precond_t = np.ascontiguousarray(self._precond.T)

    # ------------------------------------------------------------------ inverse kinematics
    def leg_lengths(self, position: ArrayLike, rotation: ArrayLike) -> FloatArray:
        """Leg lengths (N, 6), m, of poses p (N, 3), R (N, 3, 3). The fast path (no unit vectors); one pose
        given as float64 arrays p (3,), R (3, 3) goes straight into a compiled loop (about 1 us)."""
        if (type(position) is np.ndarray and position.shape == (3,) and type(rotation) is np.ndarray
                and rotation.shape == (3, 3) and position.dtype is _FLOAT64 and rotation.dtype is _FLOAT64
                and position.flags.c_contiguous and rotation.flags.c_contiguous):
            one = np.empty((1, 6))
            kernels.leg_lengths_one(position, rotation, self._a_c, self._b_c, one)
            return one
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        r9 = np.asarray(rotation, dtype=np.float64).reshape(-1, 9)
        if r9.shape[0] != p.shape[0]:
            raise RequestError(f"{p.shape[0]} positions but {r9.shape[0]} rotations")
        n = p.shape[0]
        out = np.empty((n, 6))
        feats, comp, sq = self._buffers(min(CHUNK, n))
        for s in range(0, n, CHUNK):
            e = min(s + CHUNK, n)
            m = e - s
            feats[:9, :m] = r9[s:e].T
            self._lengths_kernel(feats[:, :m], p[s:e], comp[:, :m], sq[:, :m], out[s:e])
        return out

    def leg_lengths_tt(self, position: ArrayLike, phi: ArrayLike, theta: ArrayLike, sigma: ArrayLike) -> FloatArray:
        """Leg lengths (N, 6), m, of poses given as position (N, 3) and T&T angles (N,), rad.

        Eq. (1) and the leg lengths in one compiled loop per pose (core.kernels.leg_lengths_tt);
        `leg_lengths_tt_numpy` is the vectorised numpy twin. One pose given as a float64 array (3,) and three
        floats goes straight into a compiled loop (about 1 us: core.kernels.leg_lengths_tt_one).
        """
        if (type(position) is np.ndarray and position.shape == (3,) and position.dtype is _FLOAT64
                and position.flags.c_contiguous and isinstance(phi, float) and isinstance(theta, float)
                and isinstance(sigma, float)):
            one = np.empty((1, 6))
            kernels.leg_lengths_tt_one(position, phi, theta, sigma, self._a_c, self._b_c, one)
            return one
        p = np.ascontiguousarray(np.asarray(position, dtype=np.float64).reshape(-1, 3))
        n = p.shape[0]
        ph = np.ascontiguousarray(np.broadcast_to(np.asarray(phi, dtype=np.float64), (n,)))
        th = np.ascontiguousarray(np.broadcast_to(np.asarray(theta, dtype=np.float64), (n,)))
        sg = np.ascontiguousarray(np.broadcast_to(np.asarray(sigma, dtype=np.float64), (n,)))
        out = np.empty((n, 6))
        kernels.leg_lengths_tt(p, ph, th, sg, self._a_c, self._b_c, out)
        return out

    def leg_lengths_tt_numpy(self, position: ArrayLike, phi: ArrayLike, theta: ArrayLike, sigma: ArrayLike
                             ) -> FloatArray:
        """leg_lengths_tt in numpy: eq. (1) row by row into the feature block of the GEMM kernel."""
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        n = p.shape[0]
        ph = np.broadcast_to(np.asarray(phi, dtype=np.float64), (n,))
        th = np.broadcast_to(np.asarray(theta, dtype=np.float64), (n,))
        sg = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (n,))
        out = np.empty((n, 6))
        feats, comp, sq = self._buffers(min(CHUNK, n))
        for s in range(0, n, CHUNK):
            e = min(s + CHUNK, n)
            m = e - s
            f = feats[:, :m]
            cp, sp = np.cos(ph[s:e]), np.sin(ph[s:e])
            ct, st = np.cos(th[s:e]), np.sin(th[s:e])
            psi = sg[s:e] - ph[s:e]
            cs, ss = np.cos(psi), np.sin(psi)
            ctcs = ct * cs
            ctss = ct * ss
            np.multiply(cp, ctcs, out=f[0])
            f[0] -= sp * ss
            np.multiply(cp, ctss, out=f[1])
            f[1] += sp * cs
            np.negative(f[1], out=f[1])
            np.multiply(cp, st, out=f[2])
            np.multiply(sp, ctcs, out=f[3])
            f[3] += cp * ss
            np.multiply(cp, cs, out=f[4])
            f[4] -= sp * ctss
            np.multiply(sp, st, out=f[5])
            np.multiply(st, cs, out=f[6])
            np.negative(f[6], out=f[6])
            np.multiply(st, ss, out=f[7])
            f[8] = ct
            self._lengths_kernel(f, p[s:e], comp[:, :m], sq[:, :m], out[s:e])
        return out

    def _buffers(self, m: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        feats = np.empty((13, m))
        feats[12] = 1.0
        return feats, np.empty((18, m)), np.empty((6, m))

    def _lengths_kernel(self, feats: FloatArray, p: FloatArray, comp: FloatArray, sq: FloatArray,
                        out: FloatArray) -> None:
        """feats (13, m) with rows 0..8 = R filled; p (m, 3) -> out (m, 6) leg lengths."""
        feats[9:12] = p.T
        np.matmul(self._w, feats, out=comp)
        np.multiply(comp, comp, out=comp)
        np.add(comp[0:6], comp[6:12], out=sq)
        sq += comp[12:18]
        np.sqrt(sq, out=sq)
        out[...] = sq.T

    def _legs(self, p: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """R b_i (N, 6, 3), leg vectors l_i (N, 6, 3) and lengths (N, 6) of poses p (N, 3), R (N, 3, 3)."""
        rb = np.einsum("nkj,ij->nik", r, self._b)
        legs = p[:, None, :] + rb - self._a[None]
        return rb, legs, np.sqrt(np.einsum("nik,nik->ni", legs, legs))

    def inverse(self, position: ArrayLike, rotation: ArrayLike) -> IKResult:
        """Full inverse kinematics of poses p (N, 3), R (N, 3, 3): leg vectors, lengths, units, status."""
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
        _, legs, lengths = self._legs(p, r)
        units = legs / lengths[:, :, None]
        g = self.geometry
        below = lengths < g.stroke_min
        above = lengths > g.stroke_max
        status = np.where(below, LegStatus.BELOW_MIN_STROKE, np.where(above, LegStatus.ABOVE_MAX_STROKE, LegStatus.OK))
        margin = np.minimum(lengths - g.stroke_min, g.stroke_max - lengths)
        return IKResult(legs, lengths, units, status.astype(np.int64), margin)

    # ------------------------------------------------------------------ Jacobian
    def jacobian(self, position: ArrayLike, rotation: ArrayLike) -> FloatArray:
        """Jacobian (N, 6, 6), rows [u_i, (R b_i) x u_i] (see module docstring)."""
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3)
        rb, legs, lengths = self._legs(p, r)
        return self._jacobian_rows(rb, legs / lengths[:, :, None])

    def jacobian_of(self, ik: IKResult, position: ArrayLike) -> FloatArray:
        """Jacobian (N, 6, 6) from an IK result of the same poses p (N, 3), without recomputing the legs."""
        p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        rb = ik.leg_vectors - p[:, None, :] + self._a[None]  # R b_i = l_i - p + a_i
        return self._jacobian_rows(rb, ik.unit_vectors)

    @staticmethod
    def _jacobian_rows(rb: FloatArray, u: FloatArray) -> FloatArray:
        jac = np.empty((*u.shape[:1], 6, 6))
        jac[:, :, :3] = u
        # (R b_i) x u_i by components: np.cross costs ~50 us of overhead per call, the servo-rate
        # guard check calls this for every setpoint
        ax, ay, az = rb[..., 0], rb[..., 1], rb[..., 2]
        ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
        jac[:, :, 3] = ay * uz - az * uy
        jac[:, :, 4] = az * ux - ax * uz
        jac[:, :, 5] = ax * uy - ay * ux
        return jac

    def singularity(self, position: ArrayLike, rotation: ArrayLike) -> SingularityMeasures:
        """Singularity measures of poses p (N, 3), R (N, 3, 3)."""
        return self.singularity_of(self.jacobian(position, rotation))

    def singularity_of(self, jac: FloatArray) -> SingularityMeasures:
        """Singularity measures of Jacobians (N, 6, 6)."""
        jn = jac.copy()
        jn[:, :, 3:] /= self.length_scale
        sv = np.linalg.svd(jn, compute_uv=False)
        smin = sv[:, -1]
        smax = sv[:, 0]
        with np.errstate(divide="ignore"):
            cond = np.where(smin > 0.0, smax / np.where(smin > 0.0, smin, 1.0), np.inf)
        sign = np.sign(np.linalg.det(jn)).astype(np.int64)
        sign = np.where(smin < 1e-12, 0, sign)
        return SingularityMeasures(sign, smin.astype(np.float64), cond.astype(np.float64), self.length_scale)

    # ------------------------------------------------------------------ forward kinematics
    def forward(
        self,
        lengths: ArrayLike,
        seed_position: ArrayLike | None = None,
        seed_rotation: ArrayLike | None = None,
        *,
        tolerance: float = FK_TOLERANCE,
        max_iterations: int = FK_MAX_ITERATIONS,
        check_stroke: bool = True,
        check_branch: bool = True,
        compiled: bool = True,
    ) -> FKResult:
        """Forward kinematics of leg lengths (N, 6) (or (6,)), m, by damped Newton-Raphson.

        Seeds: positions (N, 3) or (3,) and rotations (N, 3, 3) or (3, 3); home when omitted.
        Each solve stops when max_i |rho_i(pose) - rho_i| <= tolerance (m), measured on the pose it
        returns. A solve fails, with a status and NaN pose rather than a wrong pose, on: invalid
        input; lengths outside the stroke (check_stroke); no convergence within max_iterations;
        divergence (the residual does not decrease even after 8 step halvings, or the pose runs
        away); a singular Jacobian; or a converged pose whose det J sign differs from home (another
        assembly mode; check_branch).

        A single solve runs in the compiled kernel (core.kernels.fk_newton_one); compiled=False solves it in
        numpy by the same rules, loading no compiler (a short-lived process answering once: `hexapod fk`).
        """
        rho = np.asarray(lengths, dtype=np.float64)
        if compiled and (rho.shape == (6,) or rho.shape == (1, 6)):
            one = self._forward_one(rho.reshape(6), seed_position, seed_rotation, tolerance, max_iterations,
                                    check_stroke, check_branch)
            if one is not None:
                return one
        if rho.ndim == 1:
            rho = rho[None, :]
        if rho.ndim != 2 or rho.shape[1] != 6:
            raise RequestError(f"leg lengths must have shape (N, 6) or (6,), got {np.shape(lengths)}")
        n = rho.shape[0]
        p = np.broadcast_to(
            np.asarray(self.home_position if seed_position is None else seed_position, dtype=np.float64), (n, 3)
        )
        r = np.broadcast_to(
            np.asarray(self.home_rotation if seed_rotation is None else seed_rotation, dtype=np.float64), (n, 3, 3)
        ).reshape(n, 9)
        status = np.full(n, -1, dtype=np.int64)
        invalid = ~np.all(np.isfinite(rho) & (rho > 0.0), axis=1)
        invalid |= ~np.all(np.isfinite(p), axis=1) | ~np.all(np.isfinite(r), axis=1)
        status[invalid] = FKStatus.INVALID_INPUT
        if check_stroke:
            g = self.geometry
            # a tolerance-wide band so lengths reported exactly at a stroke end are accepted
            outside = ~invalid & np.any((rho < g.stroke_min - tolerance) | (rho > g.stroke_max + tolerance), axis=1)
            status[outside] = FKStatus.OUTSIDE_STROKE
        pos = np.full((n, 3), np.nan)
        rot = np.full((n, 9), np.nan)
        iters = np.zeros(n, dtype=np.int64)
        residual = np.full(n, np.nan)
        todo = np.flatnonzero(status < 0)
        if compiled and n == 1 and todo.size == 1:  # one solve (a servo-rate stream): small-array path, same rules
            st1, p1, r1, it1, res1 = kernels.fk_newton_one(
                np.ascontiguousarray(rho[0]), np.ascontiguousarray(p[0]), np.ascontiguousarray(r[0].reshape(3, 3)),
                self._a_c, self._b_c, self._column_scale, self._ref_position,
                10.0 * float(np.max(self.geometry.stroke_max)), float(tolerance), int(max_iterations),
                int(self.home_det_sign), bool(check_branch))
            status[0], iters[0], residual[0] = st1, it1, res1
            if st1 == FKStatus.CONVERGED:
                pos[0], rot[0] = p1, r1.ravel()
            todo = todo[:0]
        for s in range(0, todo.size, CHUNK):
            idx = todo[s : s + CHUNK]
            st, ps, rs, it, res = self._newton_soa(
                np.ascontiguousarray(rho[idx].T), np.ascontiguousarray(p[idx].T), np.ascontiguousarray(r[idx].T),
                tolerance, max_iterations, check_branch,
            )
            status[idx], iters[idx], residual[idx] = st, it, res
            good = st == FKStatus.CONVERGED
            pos[idx[good]] = ps.T[good]
            rot[idx[good]] = rs.T[good]
        success = status == FKStatus.CONVERGED
        return FKResult(pos, rot.reshape(n, 3, 3), success, status, iters, residual)

    def _forward_one(self, rho: FloatArray, seed_position: ArrayLike | None, seed_rotation: ArrayLike | None,
                     tolerance: float, max_iterations: int, check_stroke: bool, check_branch: bool) -> FKResult | None:
        """One solve (a joint state, a service call) with the rules of `forward`, straight into the compiled
        kernel: the array bookkeeping of the batch path costs ten times the solve. None when the seed is
        not a single pose (the batch path then broadcasts it)."""
        p0 = self.home_position if seed_position is None else _contiguous(seed_position)
        r0 = self.home_rotation if seed_rotation is None else _contiguous(seed_rotation)
        if p0.size != 3 or r0.size != 9:
            return None
        if p0.shape != (3,):
            p0 = p0.reshape(3)
        if r0.shape != (3, 3):
            r0 = r0.reshape(3, 3)
        p1, r1 = np.empty((1, 3)), np.empty((1, 3, 3))
        ok, counts, res = np.empty(1, dtype=np.bool_), np.empty(2, dtype=np.int64), np.empty(1)
        kernels.fk_solve_one(_contiguous(rho), p0, r0, self._fk_model(), float(tolerance), int(max_iterations),
                             bool(check_branch), bool(check_stroke), p1, r1, ok, counts, res)
        return FKResult._of(p1, r1, ok, counts[0:1], counts[1:2], res)

    def _fk_model(self) -> FloatArray:
        """The geometry and the solve's constants packed for kernels.fk_solve_one (6, 13), built once per home
        branch sign (the only one of them set after construction)."""
        packed = self.__dict__.get("_fk_packed")
        if packed is None or packed[1, 12] != self.home_det_sign:
            packed = np.zeros((6, 13))
            packed[:, 0:3], packed[:, 3:6], packed[:, 6] = self._a_c, self._b_c, self._column_scale
            packed[:, 7], packed[:, 8] = self._stroke_min, self._stroke_max
            packed[0, 9:12], packed[0, 12], packed[1, 12] = self._ref_position, self._run_away, self.home_det_sign
            self.__dict__["_fk_packed"] = packed
        out: FloatArray = packed
        return out

    # --- structure-of-arrays Newton kernel: every quantity is (rows, m), one column per solve ---
    def _eval_soa(self, p: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Leg components C (18, m) and lengths L (6, m) of poses p (3, m), R rows (9, m)."""
        m = p.shape[1]
        feats = np.empty((13, m))
        feats[:9] = r
        feats[9:12] = p
        feats[12] = 1.0
        c = self._w @ feats
        sq = c * c
        lengths = np.sqrt(sq[0:6] + sq[6:12] + sq[12:18])
        return c, lengths

    def _jacobian_soa(self, p: FloatArray, c: FloatArray, lengths: FloatArray) -> FloatArray:
        """Jacobian rows (6 legs, 6 cols, m) from leg components C (18, m) and lengths (6, m)."""
        a = self._a
        ux, uy, uz = c[0:6] / lengths, c[6:12] / lengths, c[12:18] / lengths
        bx = c[0:6] - p[0] + a[:, 0:1]  # R b_i = l_i - p + a_i
        by = c[6:12] - p[1] + a[:, 1:2]
        bz = c[12:18] - p[2] + a[:, 2:3]
        jac = np.empty((6, 6, p.shape[1]))
        jac[:, 0], jac[:, 1], jac[:, 2] = ux, uy, uz
        jac[:, 3] = by * uz - bz * uy
        jac[:, 4] = bz * ux - bx * uz
        jac[:, 5] = bx * uy - by * ux
        return jac

    def _solve_soa(self, jac: FloatArray, rhs: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """Solve J dx = rhs for every column: J (6, 6, m), rhs (6, m) -> dx (6, m), sign det J (m,), ok (m,).

        Right-preconditioned by H = J_home^-1 so the matrices are near identity and Gaussian
        elimination without pivoting is safe; columns whose pivots get small are redone with
        LAPACK (partial pivoting) and marked singular if that fails too.
        """
        m = rhs.shape[1]
        if m <= SMALL_BATCH:  # few solves: LAPACK per matrix beats the column-wise elimination
            jm = np.ascontiguousarray(jac.transpose(2, 0, 1))
            det = np.linalg.det(jm / self._column_scale)
            good = np.abs(det) > 1e-12
            dx = np.full((6, m), np.nan)
            if np.any(good):
                dx[:, good] = np.linalg.solve(jm[good], rhs.T[good][:, :, None])[:, :, 0].T
            return dx, np.sign(det), good & np.all(np.isfinite(dx), axis=0)
        a = np.matmul(self._precond_t, jac)  # (J H)[i, k] = sum_j J[i, j] H[j, k]
        b = rhs.copy()
        sign = np.full(m, float(self.home_det_sign) if self.home_det_sign else 1.0)
        min_pivot = np.full(m, np.inf)
        for k in range(6):
            piv = a[k, k].copy()
            sign *= np.sign(piv)
            np.minimum(min_pivot, np.abs(piv), out=min_pivot)
            piv[piv == 0.0] = 1.0
            f = a[k + 1 :, k] / piv
            a[k + 1 :, k:] -= f[:, None, :] * a[k, k:][None]
            b[k + 1 :] -= f * b[k]
        y = np.empty_like(b)
        for k in range(5, -1, -1):
            y[k] = (b[k] - np.einsum("jm,jm->m", a[k, k + 1 :], y[k + 1 :])) / np.where(a[k, k] == 0.0, 1.0, a[k, k])
        dx = self._precond @ y
        ok = (min_pivot > 1e-6) & np.all(np.isfinite(dx), axis=0)
        if not np.all(ok):
            for col in np.flatnonzero(~ok):
                jm = jac[:, :, col]
                try:
                    dx[:, col] = np.linalg.solve(jm, rhs[:, col])
                    d = np.linalg.det(jm / self._column_scale)
                    sign[col] = np.sign(d)
                    ok[col] = np.linalg.svd(jm, compute_uv=False)[-1] > 1e-9 and bool(np.all(np.isfinite(dx[:, col])))
                except np.linalg.LinAlgError:
                    ok[col] = False
        return dx, sign, ok

    @staticmethod
    def _rotate_soa(w: FloatArray, r: FloatArray) -> FloatArray:
        """exp([w]x) R for rotation vectors w (3, m) and rotations R rows (9, m) -> (9, m)."""
        e = rotation_vector_to_matrix(w.T).reshape(-1, 9).T  # (9, m)
        out = np.empty_like(r)
        for i in range(3):
            for j in range(3):
                out[3 * i + j] = e[3 * i] * r[j] + e[3 * i + 1] * r[3 + j] + e[3 * i + 2] * r[6 + j]
        return out

    def _eval_one(self, p: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """_legs for one pose p (3,), R (3, 3) on plain (6, 3) arrays (no batch broadcasting overhead)."""
        rb = self._b @ r.T  # (6, 3): R b_i
        legs = rb + (p - self._a)
        return rb, legs, np.sqrt(np.einsum("ij,ij->i", legs, legs))

    def _newton_one(
        self, rho: FloatArray, p: FloatArray, r: FloatArray, tol: float, max_iter: int, check_branch: bool
    ) -> tuple[int, FloatArray, FloatArray, int, float]:
        """The rules of _newton_soa for a single solve, on small numpy arrays: the numpy twin of the compiled
        core.kernels.fk_newton_one that forward() uses for one solve (the tests compare them)."""
        rb, legs, lengths = self._eval_one(p, r)
        res = float(np.max(np.abs(rho - lengths)))
        it = 0
        run_away = 10.0 * float(np.max(self.geometry.stroke_max))
        jac = np.empty((6, 6))
        while True:
            u = legs / lengths[:, None]
            jac[:, :3] = u
            jac[:, 3] = rb[:, 1] * u[:, 2] - rb[:, 2] * u[:, 1]
            jac[:, 4] = rb[:, 2] * u[:, 0] - rb[:, 0] * u[:, 2]
            jac[:, 5] = rb[:, 0] * u[:, 1] - rb[:, 1] * u[:, 0]
            det = float(np.linalg.det(jac / self._column_scale))
            if res <= tol:
                wrong = check_branch and self.home_det_sign != 0 and np.sign(det) != self.home_det_sign
                return int(FKStatus.WRONG_BRANCH if wrong else FKStatus.CONVERGED), p, r, it, res
            if it >= max_iter:
                return int(FKStatus.MAX_ITERATIONS), p, r, it, res
            if not abs(det) > 1e-12:
                return int(FKStatus.SINGULAR), p, r, it, res
            dx = np.linalg.solve(jac, rho - lengths)
            h = 1.0
            accepted = False
            for _ in range(9):
                tp = p + h * dx[:3]
                tr = _rotvec_matrix(h * float(dx[3]), h * float(dx[4]), h * float(dx[5])) @ r
                trb, tlegs, tl = self._eval_one(tp, tr)
                tres = float(np.max(np.abs(rho - tl)))
                if tres < res or tres <= tol:
                    accepted = True
                    break
                h *= 0.5
            it += 1
            if not accepted or not np.isfinite(tres) or np.linalg.norm(tp - self._ref_position) > run_away:
                return int(FKStatus.DIVERGED), p, r, it, res
            p, r, rb, legs, lengths, res = tp, tr, trb, tlegs, tl, tres

    def _newton_soa(
        self, rho: FloatArray, p: FloatArray, r: FloatArray, tol: float, max_iter: int, check_branch: bool
    ) -> tuple[IntArray, FloatArray, FloatArray, IntArray, FloatArray]:
        """Damped Newton on m solves at once: rho (6, m), seeds p (3, m), R (9, m)."""
        m = rho.shape[1]
        status = np.full(m, -1, dtype=np.int64)
        iters = np.zeros(m, dtype=np.int64)
        residual = np.full(m, np.inf)
        p_out = p.copy()
        r_out = r.copy()
        c, lengths = self._eval_soa(p, r)
        res = np.max(np.abs(rho - lengths), axis=0)
        act = np.arange(m)
        run_away = 10.0 * float(np.max(self.geometry.stroke_max))
        while act.size:
            jac = self._jacobian_soa(p, c, lengths)
            err = rho[:, act] - lengths
            dx, sign, ok = self._solve_soa(jac, err)
            done = res <= tol
            if np.any(done):
                wrong = done & (sign != self.home_det_sign) if check_branch else np.zeros_like(done)
                status[act[done]] = FKStatus.CONVERGED
                status[act[wrong]] = FKStatus.WRONG_BRANCH
            stop = ~done & (iters[act] >= max_iter)
            status[act[stop]] = FKStatus.MAX_ITERATIONS
            sing = ~done & ~stop & ~ok
            status[act[sing]] = FKStatus.SINGULAR
            fin = done | stop | sing
            if np.any(fin):
                fi = act[fin]
                p_out[:, fi], r_out[:, fi], residual[fi] = p[:, fin], r[:, fin], res[fin]
                keep = ~fin
                act, p, r, res, dx = act[keep], p[:, keep], r[:, keep], res[keep], dx[:, keep]
                if not act.size:
                    break
            # full Newton step, then halve the step where the residual did not decrease
            h = np.ones(act.size)
            tp = p + dx[:3]
            tr = self._rotate_soa(dx[3:], r)
            tc, tl = self._eval_soa(tp, tr)
            tres = np.max(np.abs(rho[:, act] - tl), axis=0)
            bad = ~((tres < res) | (tres <= tol))
            for _ in range(8):
                if not np.any(bad):
                    break
                bi = np.flatnonzero(bad)
                h[bi] *= 0.5
                tp[:, bi] = p[:, bi] + h[bi] * dx[:3, bi]
                tr[:, bi] = self._rotate_soa(h[bi] * dx[3:, bi], r[:, bi])
                tc[:, bi], tl[:, bi] = self._eval_soa(tp[:, bi], tr[:, bi])
                tres[bi] = np.max(np.abs(rho[:, act[bi]] - tl[:, bi]), axis=0)
                bad[bi] = ~((tres[bi] < res[bi]) | (tres[bi] <= tol))
            iters[act] += 1
            bad |= ~np.isfinite(tres) | (np.linalg.norm(tp - self._ref_position[:, None], axis=0) > run_away)
            if np.any(bad):
                bi = act[bad]
                status[bi] = FKStatus.DIVERGED
                p_out[:, bi], r_out[:, bi], residual[bi] = p[:, bad], r[:, bad], res[bad]
                keep = ~bad
                act, tp, tr, tc, tl, tres = act[keep], tp[:, keep], tr[:, keep], tc[:, keep], tl[:, keep], tres[keep]
            p, r, c, lengths, res = tp, tr, tc, tl, tres
        return status, p_out, r_out, iters, residual

    def _find_home(self) -> tuple[FloatArray, FloatArray]:
        """Home: the pose with every leg at mid-stroke, found from the level assembly of the loader."""
        g = self.geometry
        # the numpy solve of the batch path (forward's rules, without the stroke and branch checks): building a
        # Kinematics loads no compiler (`hexapod ik` needs none)
        rho = np.asarray(g.stroke_mid, dtype=np.float64).reshape(6, 1)
        if not np.all(np.isfinite(rho) & (rho > 0.0)):
            raise GeometryError(f"geometry '{g.name}': mid-stroke leg lengths are not positive numbers: {rho.ravel()}")
        st, ps, rs, it, res = self._newton_soa(np.ascontiguousarray(rho),
                                               np.asarray(g.level_assembly, dtype=np.float64).reshape(3, 1),
                                               np.eye(3).reshape(9, 1), FK_TOLERANCE, 100, False)
        if st[0] != FKStatus.CONVERGED:
            out = FKResult(np.full((1, 3), np.nan), np.full((1, 3, 3), np.nan), np.array([False]), st, it, res)
            raise GeometryError(f"geometry '{g.name}': no pose with all legs at mid-stroke near the level assembly "
                                f"({out.message()})")
        return ps[:, 0].copy(), rs[:, 0].reshape(3, 3).copy()

    # ------------------------------------------------------------------ helpers
    def violations(self, ik: IKResult, k: int = 0) -> list[str]:
        """Human-readable stroke violations of pose k."""
        g = self.geometry
        out = []
        for i in range(6):
            st = ik.leg_status[k, i]
            if st == LegStatus.BELOW_MIN_STROKE:
                out.append(f"{LEG_NAMES[i]} stroke: {ik.lengths[k, i]:.6f} m < min {g.stroke_min[i]:.6f} m")
            elif st == LegStatus.ABOVE_MAX_STROKE:
                out.append(f"{LEG_NAMES[i]} stroke: {ik.lengths[k, i]:.6f} m > max {g.stroke_max[i]:.6f} m")
        return out


def _rotvec_matrix(x: float, y: float, z: float) -> FloatArray:
    """Rodrigues' formula for one rotation vector (rad), in scalar arithmetic (no array overhead)."""
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.array([
        [1.0 - b * (y * y + z * z), -a * z + b * x * y, a * y + b * x * z],
        [a * z + b * x * y, 1.0 - b * (x * x + z * z), -a * x + b * y * z],
        [-a * y + b * x * z, a * x + b * y * z, 1.0 - b * (x * x + y * y)],
    ])


def pose_from_tt(x: ArrayLike, y: ArrayLike, z: ArrayLike, phi: ArrayLike, theta: ArrayLike,
                 sigma: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Positions (N, 3) and rotations (N, 3, 3) from coordinates (m) and T&T angles (rad)."""
    p = np.stack(np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, y, z))), axis=-1)
    r = tt_to_matrix(np.atleast_1d(phi), np.atleast_1d(theta), np.atleast_1d(sigma))
    return p, np.broadcast_to(r, (*p.shape[:-1], 3, 3)).copy()


def pose_to_tt(position: ArrayLike, rotation: ArrayLike) -> FloatArray:
    """(N, 6) array [x, y, z, phi, theta, sigma] (m, rad) of poses p (N, 3), R (N, 3, 3)."""
    p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    phi, theta, sigma = matrix_to_tt(np.asarray(rotation, dtype=np.float64).reshape(-1, 3, 3))
    return np.column_stack([p, phi, theta, sigma])

"""Compiled kernels (numba, cached on disk) for the work the nodes do on every message and every servo
period: one actuator-bank servo period, one forward-kinematics solve, one guard check, batch IK from
T&T angles. Each is the plain-loop twin of a numpy routine elsewhere in core/ (same rules, same
statuses); the tests hold each against its numpy counterpart.

Why: a single-pose solve in numpy is dominated by call overhead (hundreds of microseconds for a few
thousand flops), and the simulated servo steps 1000 times a second. `make setup` compiles these once
(numba's on-disk cache), so a node pays no compile time at start-up.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.types import BoolArray, FloatArray, IntArray

# the guard's violation bits (core.violation_bits) are module globals here: numba reads them as compile-time constants
from hexapod_ros.core.violation_bits import (
    VIOLATION_BASE_JOINT_ANGLE,
    VIOLATION_ENVELOPE,
    VIOLATION_LEG_INTERFERENCE,
    VIOLATION_PLATFORM_JOINT_ANGLE,
    VIOLATION_SINGULARITY,
    VIOLATION_STROKE_MAX,
    VIOLATION_STROKE_MIN,
)

# FKStatus values (kinematics.FKStatus), repeated here so the kernel has no Python enum
_CONVERGED, _INVALID_INPUT, _OUTSIDE_STROKE, _MAX_ITERATIONS, _DIVERGED, _SINGULAR, _WRONG_BRANCH = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True, fastmath=False)
def encoder_length(x: float, length_map: FloatArray, i: int) -> float:
    """The controller-unit length leg i's encoder reads at real length x: the inverse of
    real = offset + (1 + gain) c + amplitude sin(2 pi c / period + phase), length_map (5, 6) rows offset,
    gain, amplitude, period, phase (core.model.as_built.ActuatorErrors). Newton from the linear solution
    (monotonic: the as-built file keeps 2 pi amplitude / period below 1 + gain)."""
    off, g, amp = length_map[0, i], length_map[1, i], length_map[2, i]
    c = (x - off) / (1.0 + g)
    if amp != 0.0:
        k, ph = 2.0 * math.pi / length_map[3, i], length_map[4, i]
        for _ in range(5):
            c -= (off + (1.0 + g) * c + amp * math.sin(k * c + ph) - x) / ((1.0 + g) + amp * k * math.cos(k * c + ph))
    return float(c)


@njit(cache=True, fastmath=False)
def rod_settle(rod: FloatArray, i: int, x0: float, x1: float, nsub: int, h: float, length_map: FloatArray) -> None:
    """Leg i's rod over one servo period in which its nut went from x0 to x1 (linearly over the nsub
    substeps of h s), in place in rod (3, 6) (rows: length, velocity, rest length; see `actuator_step`).

    rest' = play operator of half-width lost_motion / 2 on the nut. Without settling (omega 0) the rod
    is at rest there. With it the rod is the leg's share of the platform on the leg's axial spring,
    with structural damping on the spring and the Coulomb friction a of its guide and seals (stiction
    equal to it) on the rod's own motion:

        r'' = omega^2 (rest - r) + 2 zeta omega (rest' - r') - a sign(r')

    stuck (r' = 0) while |omega^2 (rest - r) + 2 zeta omega rest'| <= a: a ringing rod stops anywhere within
    a / omega^2 of its rest length, and sooner the larger a is. Semi-implicit Euler per substep."""
    half = 0.5 * length_map[5, i]
    w = length_map[6, i]
    if w == 0.0:
        rod[2, i] = min(max(rod[2, i], x1 - half), x1 + half)
        rod[0, i], rod[1, i] = rod[2, i], 0.0
        return
    zeta, fa = length_map[7, i], length_map[8, i]
    r, u, p = rod[0, i], rod[1, i], rod[2, i]
    for s in range(nsub):
        xs = x0 + (x1 - x0) * (s + 1) / nsub
        p_new = min(max(p, xs - half), xs + half)
        pdot = (p_new - p) / h
        p = p_new
        f = w * w * (p - r) + 2.0 * zeta * w * (pdot - u)
        if u == 0.0:
            if abs(f) <= fa:
                continue
            u = (f - fa * math.copysign(1.0, f)) * h
        else:
            u_new = u + (f - fa * math.copysign(1.0, u)) * h
            u = 0.0 if u_new * u < 0.0 else u_new
        r += u * h
    rod[0, i], rod[1, i], rod[2, i] = r, u, p


@njit(cache=True, fastmath=False)
def actuator_step(x: FloatArray, v: FloatArray, force: FloatArray, integral: FloatArray, measured: FloatArray,
                  measured_velocity: FloatArray, at_hard_stop: NDArray[np.bool_], x_d: FloatArray, v_d: FloatArray,
                  a_d: FloatArray, load: FloatArray, servo_on: bool, noise: FloatArray, params: FloatArray,
                  length_map: FloatArray, stop_min: FloatArray, stop_max: FloatArray, rod: FloatArray) -> None:
    """One servo period of the six actuators, in place (see core.sim.actuator for the model).

    params: [m_eff, Kp, Kv, Ki, v_max, F_max, c_viscous, F_coulomb, v_coulomb, dt, substeps,
    encoder_resolution]; noise (6,) encoder noise of this period, m; length_map (9, 6): `encoder_length`'s
    rows, then the lost motion (m), then the settling: omega (rad/s), zeta, guide friction (m/s^2).
    rod (3, 6): the rod's length, its velocity and its rest length. The rest length follows the nut x
    within the lost motion (a play operator: backlash and the screw's friction wind-up); the rod, which
    carries the joint, is that rest length when omega is 0, else a mass on a spring to it
    (`rod_settle`)."""
    m, kp, kv, ki, vmax, fmax = params[0], params[1], params[2], params[3], params[4], params[5]
    c, fc, vc, dt, nsub, res = params[6], params[7], params[8], params[9], int(params[10]), params[11]
    h = dt / nsub
    for i in range(6):
        x0 = x[i]
        if servo_on:
            v_ref = v_d[i] + kp * (x_d[i] - measured[i])
            if v_ref > vmax:
                v_ref = vmax
            elif v_ref < -vmax:
                v_ref = -vmax
            ev = v_ref - measured_velocity[i]
            f_cmd = m * a_d[i] + c * v_d[i] + kv * ev + ki * integral[i]
            saturated = abs(f_cmd) >= fmax
            if not (saturated and np.sign(ev) == np.sign(f_cmd)):
                integral[i] += ev * dt
            f = min(max(f_cmd, -fmax), fmax)
            force[i] = f
            xi, vi = x[i], v[i]
            for _ in range(nsub):
                acc = (f - load[i] - c * vi - fc * math.tanh(vi / vc)) / m
                vi = vi + acc * h
                xi = xi + vi * h
            hit = False
            if xi < stop_min[i]:
                xi, vi, hit = stop_min[i], 0.0, True
            elif xi > stop_max[i]:
                xi, vi, hit = stop_max[i], 0.0, True
            x[i], v[i], at_hard_stop[i] = xi, vi, hit
        else:
            v[i] = 0.0
            force[i] = 0.0
            integral[i] = 0.0
            at_hard_stop[i] = False
        rod_settle(rod, i, x0, x[i], nsub, h, length_map)
        prev = measured[i]
        ideal = encoder_length(x[i], length_map, i) + noise[i]
        measured[i] = np.round(ideal / res) * res
        measured_velocity[i] = (measured[i] - prev) / dt


@njit(cache=True)
def actuator_steps(x: FloatArray, v: FloatArray, force: FloatArray, integral: FloatArray, measured: FloatArray,
                   measured_velocity: FloatArray, at_hard_stop: NDArray[np.bool_], x_d: FloatArray, v_d: FloatArray,
                   a_d: FloatArray, load: FloatArray, servo_on: bool, noise: FloatArray, params: FloatArray,
                   length_map: FloatArray, stop_min: FloatArray, stop_max: FloatArray, rod: FloatArray,
                   measured_out: FloatArray, velocity_out: FloatArray, force_out: FloatArray,
                   error_out: FloatArray) -> int:
    """n servo periods in a row: desired x_d, v_d, a_d and noise (n, 6), one period each (actuator_step).
    Before each period the tracking error max |x_d - measured| goes to error_out (n,); after it the
    encoder, its velocity and the forces go to the *_out arrays (n, 6). Stops after the first period
    that ends at a hard stop; returns the number of periods run."""
    n: int = x_d.shape[0]
    for k in range(n):
        e = 0.0
        for i in range(6):
            e = max(e, abs(x_d[k, i] - measured[i]))
        error_out[k] = e
        actuator_step(x, v, force, integral, measured, measured_velocity, at_hard_stop, x_d[k], v_d[k], a_d[k], load,
                      servo_on, noise[k], params, length_map, stop_min, stop_max, rod)
        for i in range(6):
            measured_out[k, i] = measured[i]
            velocity_out[k, i] = measured_velocity[i]
            force_out[k, i] = force[i]
        hit = False
        for i in range(6):
            hit = hit or at_hard_stop[i]
        if hit:
            return k + 1
    return n


@njit(cache=True)
def _lu_solve6(m: FloatArray, rhs: FloatArray, x: FloatArray) -> float:
    """Solve m x = rhs for a 6 x 6 m by Gaussian elimination with partial pivoting (m and rhs are
    not modified); returns det m (0.0 when a pivot vanishes: x is then undefined)."""
    a = m.copy()
    b = rhs.copy()
    det = 1.0
    for k in range(6):
        piv = k
        big = abs(a[k, k])
        for i in range(k + 1, 6):
            if abs(a[i, k]) > big:
                big, piv = abs(a[i, k]), i
        if big == 0.0:
            return 0.0
        if piv != k:
            for j in range(6):
                a[k, j], a[piv, j] = a[piv, j], a[k, j]
            b[k], b[piv] = b[piv], b[k]
            det = -det
        det *= a[k, k]
        for i in range(k + 1, 6):
            f = a[i, k] / a[k, k]
            if f != 0.0:
                for j in range(k, 6):
                    a[i, j] -= f * a[k, j]
                b[i] -= f * b[k]
    for k in range(5, -1, -1):
        s = b[k]
        for j in range(k + 1, 6):
            s -= a[k, j] * x[j]
        x[k] = s / a[k, k]
    return det


@njit(cache=True)
def _min_singular_value6(m: FloatArray) -> float:
    """Smallest singular value of a 6 x 6 matrix by one-sided (Hestenes) Jacobi: the columns are
    rotated until orthogonal, the singular values are then their norms (accurate for small ones too)."""
    a = m.copy()
    for _sweep in range(60):
        off = 0.0
        for i in range(5):
            for j in range(i + 1, 6):
                alpha = beta = gamma = 0.0
                for k in range(6):
                    alpha += a[k, i] * a[k, i]
                    beta += a[k, j] * a[k, j]
                    gamma += a[k, i] * a[k, j]
                if gamma == 0.0:
                    continue
                off = max(off, abs(gamma) / math.sqrt(alpha * beta))
                zeta = (beta - alpha) / (2.0 * gamma)
                t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(6):
                    ai, aj = a[k, i], a[k, j]
                    a[k, i] = c * ai - s * aj
                    a[k, j] = s * ai + c * aj
        if off < 1e-15:
            break
    smin = np.inf
    for j in range(6):
        n = 0.0
        for k in range(6):
            n += a[k, j] * a[k, j]
        smin = min(smin, math.sqrt(n))
    return smin


@njit(cache=True)
def _legs_one(p: FloatArray, r: FloatArray, a: FloatArray, b: FloatArray, rb: FloatArray, legs: FloatArray,
              lengths: FloatArray) -> None:
    for i in range(6):
        for k in range(3):
            s = r[k, 0] * b[i, 0] + r[k, 1] * b[i, 1] + r[k, 2] * b[i, 2]
            rb[i, k] = s
            legs[i, k] = s + p[k] - a[i, k]
        lengths[i] = math.sqrt(legs[i, 0] ** 2 + legs[i, 1] ** 2 + legs[i, 2] ** 2)


@njit(cache=True)
def _jacobian_one(rb: FloatArray, legs: FloatArray, lengths: FloatArray, jac: FloatArray) -> None:
    for i in range(6):
        ux, uy, uz = legs[i, 0] / lengths[i], legs[i, 1] / lengths[i], legs[i, 2] / lengths[i]
        jac[i, 0], jac[i, 1], jac[i, 2] = ux, uy, uz
        jac[i, 3] = rb[i, 1] * uz - rb[i, 2] * uy
        jac[i, 4] = rb[i, 2] * ux - rb[i, 0] * uz
        jac[i, 5] = rb[i, 0] * uy - rb[i, 1] * ux


@njit(cache=True)
def _rotvec(x: float, y: float, z: float, out: FloatArray) -> None:
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[0, 1] = -a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[1, 0] = a * z + b * x * y
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[1, 2] = -a * x + b * y * z
    out[2, 0] = -a * y + b * x * z
    out[2, 1] = a * x + b * y * z
    out[2, 2] = 1.0 - b * (x * x + y * y)


@njit(cache=True)
def fk_newton_one(rho: FloatArray, p0: FloatArray, r0: FloatArray, a: FloatArray, b: FloatArray,
                  column_scale: FloatArray, ref_position: FloatArray, run_away: float, tol: float, max_iter: int,
                  home_det_sign: int, check_branch: bool) -> tuple[int, FloatArray, FloatArray, int, float]:
    """Damped Newton-Raphson for one set of leg lengths rho (6,) from the seed (p0 (3,), R0 (3, 3)):
    the rules of Kinematics._newton_one (status, pose, iterations, residual of the returned pose)."""
    p = p0.copy()
    r = r0.copy()
    rb = np.empty((6, 3))
    legs = np.empty((6, 3))
    lengths = np.empty(6)
    jac = np.empty((6, 6))
    e = np.empty((3, 3))
    dx = np.empty(6)
    err = np.empty(6)
    scale = 1.0
    for j in range(6):
        scale *= column_scale[j]
    _legs_one(p, r, a, b, rb, legs, lengths)
    res = 0.0
    for i in range(6):
        res = max(res, abs(rho[i] - lengths[i]))
    it = 0
    tp = np.empty(3)
    trb = np.empty((6, 3))
    tlegs = np.empty((6, 3))
    tl = np.empty(6)
    tr = np.empty((3, 3))
    while True:
        _jacobian_one(rb, legs, lengths, jac)
        for i in range(6):
            err[i] = rho[i] - lengths[i]
        det = _lu_solve6(jac, err, dx) / scale  # det of the length-normalised Jacobian, and the Newton step
        if res <= tol:
            sgn = 1 if det > 0 else (-1 if det < 0 else 0)
            wrong = check_branch and home_det_sign != 0 and sgn != home_det_sign
            return (_WRONG_BRANCH if wrong else _CONVERGED), p, r, it, res
        if it >= max_iter:
            return _MAX_ITERATIONS, p, r, it, res
        if not abs(det) > 1e-12:
            return _SINGULAR, p, r, it, res
        h = 1.0
        accepted = False
        tres = np.inf
        for _ in range(9):
            for k in range(3):
                tp[k] = p[k] + h * dx[k]
            _rotvec(h * dx[3], h * dx[4], h * dx[5], e)
            for i in range(3):
                for j in range(3):
                    tr[i, j] = e[i, 0] * r[0, j] + e[i, 1] * r[1, j] + e[i, 2] * r[2, j]
            _legs_one(tp, tr, a, b, trb, tlegs, tl)
            tres = 0.0
            for i in range(6):
                tres = max(tres, abs(rho[i] - tl[i]))
            if tres < res or tres <= tol:
                accepted = True
                break
            h *= 0.5
        it += 1
        dist = math.sqrt((tp[0] - ref_position[0]) ** 2 + (tp[1] - ref_position[1]) ** 2
                         + (tp[2] - ref_position[2]) ** 2)
        if not accepted or not np.isfinite(tres) or dist > run_away:
            return _DIVERGED, p, r, it, res
        p[:] = tp
        r[:, :] = tr
        rb[:, :] = trb
        legs[:, :] = tlegs
        lengths[:] = tl
        res = tres


@njit(cache=True)
def leg_lengths_tt(p: FloatArray, phi: FloatArray, theta: FloatArray, sigma: FloatArray, a: FloatArray,
                   b: FloatArray, out: FloatArray) -> None:
    """Leg lengths out (N, 6) of positions p (N, 3) and T&T angles (N,) (eq. 1), one plain loop."""
    for n in range(p.shape[0]):
        cp, sp = math.cos(phi[n]), math.sin(phi[n])
        ct, st = math.cos(theta[n]), math.sin(theta[n])
        psi = sigma[n] - phi[n]
        cs, ss = math.cos(psi), math.sin(psi)
        r00 = cp * ct * cs - sp * ss
        r01 = -cp * ct * ss - sp * cs
        r02 = cp * st
        r10 = sp * ct * cs + cp * ss
        r11 = -sp * ct * ss + cp * cs
        r12 = sp * st
        r20 = -st * cs
        r21 = st * ss
        r22 = ct
        px, py, pz = p[n, 0], p[n, 1], p[n, 2]
        for i in range(6):
            bx, by, bz = b[i, 0], b[i, 1], b[i, 2]
            lx = r00 * bx + r01 * by + r02 * bz + px - a[i, 0]
            ly = r10 * bx + r11 * by + r12 * bz + py - a[i, 1]
            lz = r20 * bx + r21 * by + r22 * bz + pz - a[i, 2]
            out[n, i] = math.sqrt(lx * lx + ly * ly + lz * lz)


@njit(cache=True)
def fk_solve_one(rho: FloatArray, p0: FloatArray, r0: FloatArray, model: FloatArray, tol: float, max_iter: int,
                 check_branch: bool, check_stroke: bool, p_out: FloatArray, r_out: FloatArray, ok_out: BoolArray,
                 counts_out: IntArray, residual_out: FloatArray) -> None:
    """One forward solve with every rule of Kinematics.forward (the input checks included), for a single call's
    speed: rho (6,) from the seed p0 (3,), R0 (3, 3); the pose into p_out (1, 3), r_out (1, 3, 3) (NaN unless
    converged). `model` (6, 13): a_i, b_i, the Jacobian's column scale, stroke min and max per leg, the reference
    position (row 0, columns 9-11), the run-away distance (row 0, column 12) and home's det J sign (row 1, column
    12), packed by Kinematics (few arguments: numba checks each one at every call). Into ok_out (1,) whether it
    converged, counts_out (2,) the status and the iterations, residual_out (1,) the residual (NaN when the input
    was refused)."""
    refused = -1
    for i in range(6):
        if not (math.isfinite(rho[i]) and rho[i] > 0.0):
            refused = _INVALID_INPUT
    for j in range(3):
        if not math.isfinite(p0[j]):
            refused = _INVALID_INPUT
        for k in range(3):
            if not math.isfinite(r0[j, k]):
                refused = _INVALID_INPUT
    if refused < 0 and check_stroke:
        for i in range(6):
            if rho[i] < model[i, 7] - tol or rho[i] > model[i, 8] + tol:
                refused = _OUTSIDE_STROKE
    p_out[:] = np.nan
    r_out[:] = np.nan
    if refused >= 0:
        ok_out[0], counts_out[0], counts_out[1], residual_out[0] = False, refused, 0, np.nan
        return
    a = np.ascontiguousarray(model[:, 0:3])
    b = np.ascontiguousarray(model[:, 3:6])
    column_scale = np.ascontiguousarray(model[:, 6])
    ref_position = np.ascontiguousarray(model[0, 9:12])
    st, p, r, it, res = fk_newton_one(rho, p0, r0, a, b, column_scale, ref_position, model[0, 12], tol, max_iter,
                                      int(model[1, 12]), check_branch)
    if st == _CONVERGED:
        p_out[0, :] = p
        r_out[0, :, :] = r
    ok_out[0], counts_out[0], counts_out[1], residual_out[0] = st == _CONVERGED, st, it, res


@njit(cache=True)
def leg_lengths_tt_one(p: FloatArray, phi: float, theta: float, sigma: float, a: FloatArray, b: FloatArray,
                       out: FloatArray) -> None:
    """Leg lengths out (1, 6) of one position p (3,) and its T&T angles (rad): leg_lengths_tt without the
    arrays around one pose (a scripted loop, one request), eq. (1) as there."""
    cp, sp = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    psi = sigma - phi
    cs, ss = math.cos(psi), math.sin(psi)
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = cp * ct * cs - sp * ss, -cp * ct * ss - sp * cs, cp * st
    r[1, 0], r[1, 1], r[1, 2] = sp * ct * cs + cp * ss, -sp * ct * ss + cp * cs, sp * st
    r[2, 0], r[2, 1], r[2, 2] = -st * cs, st * ss, ct
    leg_lengths_one(p, r, a, b, out)


@njit(cache=True)
def leg_lengths_one(p: FloatArray, r: FloatArray, a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """Leg lengths out (1, 6) of one pose p (3,), R (3, 3): |p + R b_i - a_i|, one plain loop."""
    px, py, pz = p[0], p[1], p[2]
    for i in range(6):
        bx, by, bz = b[i, 0], b[i, 1], b[i, 2]
        lx = r[0, 0] * bx + r[0, 1] * by + r[0, 2] * bz + px - a[i, 0]
        ly = r[1, 0] * bx + r[1, 1] * by + r[1, 2] * bz + py - a[i, 1]
        lz = r[2, 0] * bx + r[2, 1] * by + r[2, 2] * bz + pz - a[i, 2]
        out[0, i] = math.sqrt(lx * lx + ly * ly + lz * lz)


@njit(cache=True)
def _segment_distance(p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray) -> float:
    """Smallest distance between segments p0-p1 and q0-q1 (3,): guard.segment_distances for one pair."""
    d1 = p1 - p0
    d2 = q1 - q0
    rr = p0 - q0
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    f = d2[0] * rr[0] + d2[1] * rr[1] + d2[2] * rr[2]
    c = d1[0] * rr[0] + d1[1] * rr[1] + d1[2] * rr[2]
    bb = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    den = a * e - bb * bb
    s = min(max((bb * f - c * e) / den, 0.0), 1.0) if den > 1e-18 else 0.0
    t = (bb * s + f) / e
    if t < 0:
        s = min(max(-c / a, 0.0), 1.0)
    elif t > 1:
        s = min(max((bb - c) / a, 0.0), 1.0)
    t = min(max(t, 0.0), 1.0)
    dx = p0[0] + d1[0] * s - q0[0] - d2[0] * t
    dy = p0[1] + d1[1] * s - q0[1] - d2[1] * t
    dz = p0[2] + d1[2] * s - q0[2] - d2[2] * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True)
def guard_check_one(p: FloatArray, r: FloatArray, a: FloatArray, b: FloatArray, stroke_min: FloatArray,
                    stroke_max: FloatArray, base_axes: FloatArray, platform_axes: FloatArray, limits: FloatArray,
                    length_scale: float, envelope: FloatArray, out6: FloatArray, out: FloatArray) -> int:
    """Guard.check for one pose p (3,), R (3, 3), with the same rules and bits. limits: [base half-angle,
    platform half-angle, leg diameter, min singular value]; envelope: [enabled, cx, cy, radius, z_min,
    z_max, max_tilt]. Fills out6 (5, 6) = lengths, stroke margin, base angle, platform angle, joint angle
    margin; out (5,) = clearance, closest pair index, sigma_min, envelope margin, margin. Returns the bits."""
    rb = np.empty((6, 3))
    legs = np.empty((6, 3))
    lengths = np.empty(6)
    _legs_one(p, r, a, b, rb, legs, lengths)
    viol = 0
    smargin = np.inf
    for i in range(6):
        out6[0, i] = lengths[i]
        sm = min(lengths[i] - stroke_min[i], stroke_max[i] - lengths[i])
        out6[1, i] = sm
        smargin = min(smargin, sm)
        if lengths[i] < stroke_min[i]:
            viol |= VIOLATION_STROKE_MIN
        if lengths[i] > stroke_max[i]:
            viol |= VIOLATION_STROKE_MAX
        ux, uy, uz = legs[i, 0] / lengths[i], legs[i, 1] / lengths[i], legs[i, 2] / lengths[i]
        cb = ux * base_axes[i, 0] + uy * base_axes[i, 1] + uz * base_axes[i, 2]
        axp = np.empty(3)
        for k in range(3):
            axp[k] = r[k, 0] * platform_axes[i, 0] + r[k, 1] * platform_axes[i, 1] + r[k, 2] * platform_axes[i, 2]
        cpl = ux * axp[0] + uy * axp[1] + uz * axp[2]
        ang_b = math.acos(min(max(cb, -1.0), 1.0))
        ang_p = math.acos(min(max(cpl, -1.0), 1.0))
        out6[2, i], out6[3, i] = ang_b, ang_p
        out6[4, i] = min(limits[0] - ang_b, limits[1] - ang_p)
        if ang_b > limits[0]:
            viol |= VIOLATION_BASE_JOINT_ANGLE
        if ang_p > limits[1]:
            viol |= VIOLATION_PLATFORM_JOINT_ANGLE
    bw = np.empty((6, 3))
    for i in range(6):
        for k in range(3):
            bw[i, k] = p[k] + rb[i, k]
    best = np.inf
    best_k = 0
    k = 0
    for i in range(6):
        for j in range(i + 1, 6):
            d = _segment_distance(a[i], bw[i], a[j], bw[j])
            if d < best:
                best, best_k = d, k
            k += 1
    clearance = best - limits[2]
    if clearance < 0:
        viol |= VIOLATION_LEG_INTERFERENCE
    jac = np.empty((6, 6))
    _jacobian_one(rb, legs, lengths, jac)
    for i in range(6):
        for j in range(3, 6):
            jac[i, j] /= length_scale
    smin = _min_singular_value6(jac)
    if smin < limits[3]:
        viol |= VIOLATION_SINGULARITY
    env_margin = np.inf
    if envelope[0] > 0.5:
        rad = envelope[3] - math.hypot(p[0] - envelope[1], p[1] - envelope[2])
        env_margin = min(rad, min(p[2] - envelope[4], envelope[5] - p[2]))
        tilt = math.atan2(math.hypot(r[0, 2], r[1, 2]), r[2, 2])
        if env_margin < 0 or tilt > envelope[6]:
            viol |= VIOLATION_ENVELOPE
    out[0], out[1], out[2], out[3] = clearance, best_k, smin, env_margin
    out[4] = min(min(smargin, clearance), env_margin)
    return viol


#: every kernel a node may call in its servo or message path, by name (warm_up's argument)
KERNELS = ("leg_lengths_tt", "leg_lengths_tt_one", "leg_lengths_one", "actuator_step", "actuator_steps",
           "fk_newton_one", "fk_solve_one", "guard_check_one")


def warm_up(*names: str) -> None:
    """Compile (or load from the cache) the named kernels (every one when none is named) once, on a small
    regular hexapod: `make setup` calls this for all of them, a node at start-up for the ones it calls."""
    unknown = set(names) - set(KERNELS)
    if unknown:
        raise RequestError(f"warm_up: no kernel named {sorted(unknown)} (the kernels: {', '.join(KERNELS)})")
    want = set(names or KERNELS)
    z6 = np.zeros(6)
    eye = np.eye(3)
    ang = np.radians([0.0, 60.0, 120.0, 180.0, 240.0, 300.0]) + 0.2 * np.array([1, -1, 1, -1, 1, -1])
    a = np.ascontiguousarray(np.column_stack([np.cos(ang), np.sin(ang), z6]))
    b = np.ascontiguousarray(np.column_stack([0.8 * np.cos(ang + 0.5), 0.8 * np.sin(ang + 0.5), z6]))
    p = np.array([0.0, 0.0, 1.0])
    rho = np.ones((1, 6))
    # offset, gain, periodic, period, phase, play, settling omega, zeta, friction
    lmap = np.vstack([z6, z6, z6 + 1e-6, z6 + 0.01, z6, z6 + 1e-6, z6 + 60.0, z6 + 0.02, z6 + 0.1])
    if "leg_lengths_tt" in want:
        leg_lengths_tt(p[None].copy(), np.zeros(1), np.zeros(1), np.zeros(1), a, b, rho)
    if "leg_lengths_tt_one" in want:
        leg_lengths_tt_one(p, 0.0, 0.0, 0.0, a, b, rho)
    if "leg_lengths_one" in want:
        leg_lengths_one(p, eye, a, b, rho)
    if "actuator_step" in want:
        actuator_step(z6.copy(), z6.copy(), z6.copy(), z6.copy(), z6.copy(), z6.copy(), np.zeros(6, dtype=np.bool_),
                      z6, z6, z6, z6, True, z6, np.array([1.0, 1, 1, 1, 1, 1, 1, 1, 1, 1e-3, 2, 1e-6]), lmap, z6 - 1,
                      z6 + 1, np.zeros((3, 6)))
    if "fk_newton_one" in want:
        fk_newton_one(rho[0] + 0.01, p, eye, a, b, np.ones(6), p, 10.0, 1e-12, 30, 0, True)
    if "fk_solve_one" in want:
        model = np.zeros((6, 13))
        model[:, 0:3], model[:, 3:6], model[:, 6], model[:, 8], model[0, 9:12], model[0, 12] = a, b, 1.0, 2.0, p, 10.0
        fk_solve_one(rho[0] + 0.01, p, eye, model, 1e-12, 30, True, True, np.empty((1, 3)), np.empty((1, 3, 3)),
                     np.empty(1, dtype=np.bool_), np.empty(2, dtype=np.int64), np.empty(1))
    if "actuator_steps" in want:
        z16 = np.zeros((1, 6))
        actuator_steps(z6.copy(), z6.copy(), z6.copy(), z6.copy(), z6.copy(), z6.copy(), np.zeros(6, dtype=np.bool_),
                       z16, z16, z16, z6, True, z16, np.array([1.0, 1, 1, 1, 1, 1, 1, 1, 1, 1e-3, 2, 1e-6]), lmap,
                       z6 - 1, z6 + 1, np.zeros((3, 6)), z16.copy(), z16.copy(), z16.copy(), np.zeros(1))
    if "guard_check_one" in want:
        guard_check_one(p, eye, a, b, z6, z6 + 2, a, a, np.ones(4), 1.0, np.zeros(7), np.zeros((5, 6)),
                        np.zeros(5))

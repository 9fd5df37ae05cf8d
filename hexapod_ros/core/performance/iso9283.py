"""ISO 9283:1998 performance criteria of a manipulator, by the standard's formulas (SI units). Section
numbers are the standard's: §7.2 AP and RP, §7.3 vAP, §7.4 AD and RD, §7.5 stabilisation time, §7.6
overshoot, §7.7 drift; §8.2 AT, §8.3 RT, §8.5 cornering, §8.6 path velocity.

Orientation: the standard's a, b, c, the rotations about the base frame's x, y, z (roll, pitch, yaw as in
ISO 9787: R = Rz(c) Ry(b) Rx(a)). A deviation of orientation is a_j - a_c (wrapped to +-180 deg), likewise b, c.

Pose characteristics (§7): n attained poses of one commanded pose, each approached from the same direction
(the cycle P1 -> P5 -> P4 -> P3 -> P2).
  barycentre        x̄ = (1/n) Σ x_j (likewise y, z)
  AP (accuracy)     AP_p = |x̄ - x_c| (the position's distance), AP_x = x̄ - x_c (signed), ...; orientation:
                    AP_a = ā - a_c, AP_b = b̄ - b_c, AP_c = c̄ - c_c (§7.2.1)
  RP (repeatability) RP_l = l̄ + 3 S_l, l_j = |x_j - x̄|, S_l = sqrt(Σ (l_j - l̄)^2 / (n - 1));
                    RP_a = 3 S_a, S_a = sqrt(Σ (a_j - ā)^2 / (n - 1)) (likewise b, c) (§7.2.2)
  vAP (§7.3)        the pose approached n times from each of three orthogonal directions: the largest
                    distance between the three directions' barycentres, vAP_p = max_{h,k} |x̄_h - x̄_k|;
                    orientation vAP_a = max_{h,k} |ā_h - ā_k| (likewise b, c)
  AD, RD (distance, §7.4) between two commanded poses: D_j = |P1_j - P2_j|, D_c = |P1_c - P2_c|;
                    AD_p = D̄ - D_c, RD_p = 3 sqrt(Σ (D_j - D̄)^2 / (n - 1)); per axis (§7.4.1, §7.4.2) with the
                    signed components D_xj = x1_j - x2_j, D_cx = x1_c - x2_c: AD_x = D̄_x - D_cx, RD_x = 3 S_Dx
  stabilisation     (§7.5) the time from the first entry into the limit band (radius `band` around the
                    attained pose) until the pose stays in it; overshoot (§7.6): after that first entry, the
                    largest excursion past the attained pose along the direction the motion entered the band
                    (0 for an approach that creeps in)
  drift             dAP = |AP(first cycles) - AP(last cycles)|, dRP likewise (§7.7)
Path characteristics (§8): n attained paths of one commanded path.
  AT_p = max over the path's points i of |x̄_i - x_ci|, x̄_i the barycentre of the attained paths where
         they cross the plane normal to the commanded path at point i (§8.2)
  RT_p = max_i (l̄_i + 3 S_li), l_ij = |x_ij - x̄_i| (§8.3)
  corner deviation CR: the attained path's least distance to the commanded corner point; corner
         overshoot CO: its largest excursion beyond the outgoing segment's line, on the side the
         incoming motion was heading (§8.5)
  AV = (v̄ - v_c) / v_c, RV = 3 S_v / v_c, FV = max_j (v_max,j - v_min,j): v_j the mean path speed of
         cycle j over the steady part, v̄ their mean, S_v their standard deviation (fractions; x 100 %) (§8.6)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.model.orientation import matrix_to_rpy
from hexapod_ros.core.types import FloatArray


def _sd(values: FloatArray, axis: int = 0) -> FloatArray:
    """Sample standard deviation (n - 1 in the denominator, as the standard writes it)."""
    out: FloatArray = np.std(values, axis=axis, ddof=1)
    return out


def _cluster(points: FloatArray, field: str, min_n: int = 2) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < min_n or not np.all(np.isfinite(p)):
        raise RequestError(f"{field} must be at least {min_n} finite positions (n, 3) in m, got shape {p.shape}")
    return p


@dataclass(frozen=True)
class PoseCharacteristics:
    """One commanded pose's accuracy and repeatability (m, rad)."""

    n: int
    barycentre: FloatArray  # (3,) m
    ap_p: float  # m
    ap_xyz: FloatArray  # (3,) m
    rp_l: float  # m, l̄ + 3 S_l
    l_mean: float  # m
    l_sd: float  # m
    ap_abc: FloatArray | None = None  # (3,) rad
    rp_abc: FloatArray | None = None  # (3,) rad, 3 S_a, 3 S_b, 3 S_c


def abc_angles(rotations: FloatArray) -> FloatArray:
    """The standard's orientation angles a, b, c (N, 3), rad, of rotations (N, 3, 3): about the base frame's
    x, y, z, R = Rz(c) Ry(b) Rx(a)."""
    a, b, c = matrix_to_rpy(np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3))
    return np.stack([a, b, c], axis=1)


def abc_deviation(commanded_rotation: FloatArray, attained_rotations: FloatArray) -> FloatArray:
    """a_j - a_c, b_j - b_c, c_j - c_c (n, 3), rad, wrapped to (-pi, pi], of attained rotations (n, 3, 3)
    from the commanded one (3, 3)."""
    d = abc_angles(attained_rotations) - abc_angles(np.asarray(commanded_rotation)[None])
    out: FloatArray = (d + np.pi) % (2 * np.pi) - np.pi
    return out


def multidirectional_variation(barycentres: FloatArray, mean_abc: FloatArray | None = None
                               ) -> tuple[float, FloatArray | None]:
    """vAP (§7.3) of the barycentres (3, 3) of one pose approached from three orthogonal directions (one row
    each), m: max_{h,k} |x̄_h - x̄_k|; with the directions' mean a, b, c (3, 3) rad, vAP_a, vAP_b, vAP_c =
    max_{h,k} |ā_h - ā_k| (likewise b, c)."""
    b = np.asarray(barycentres, dtype=np.float64)
    if b.shape != (3, 3) or not np.all(np.isfinite(b)):
        raise RequestError(f"vAP needs the barycentres of three directions (3, 3) in m, got shape {b.shape}")
    vap = float(max(np.linalg.norm(b[h] - b[k]) for h in range(3) for k in range(h + 1, 3)))
    vabc = None
    if mean_abc is not None:
        m = np.asarray(mean_abc, dtype=np.float64).reshape(3, 3)
        vabc = np.max(np.abs(m[:, None, :] - m[None, :, :]), axis=(0, 1))
    return vap, vabc


def pose_characteristics(commanded: FloatArray, attained: FloatArray, commanded_rotation: FloatArray | None = None,
                         attained_rotations: FloatArray | None = None) -> PoseCharacteristics:
    """AP and RP of attained positions (n, 3) (and rotations (n, 3, 3)) of one commanded pose."""
    c = np.asarray(commanded, dtype=np.float64).reshape(3)
    p = _cluster(attained, "attained")
    bary = p.mean(axis=0)
    dist = np.linalg.norm(p - bary, axis=1)
    l_mean, l_sd = float(dist.mean()), float(_sd(dist))
    ap_abc = rp_abc = None
    if commanded_rotation is not None and attained_rotations is not None:
        rc = np.asarray(commanded_rotation, dtype=np.float64).reshape(3, 3)
        ra = np.asarray(attained_rotations, dtype=np.float64)
        if ra.shape != (len(p), 3, 3):
            raise RequestError(f"attained_rotations must be ({len(p)}, 3, 3), got {ra.shape}")
        dev = abc_deviation(rc, ra)  # (n, 3): a_j - a_c, b_j - b_c, c_j - c_c
        ap_abc, rp_abc = dev.mean(axis=0), 3.0 * _sd(dev)
    return PoseCharacteristics(len(p), bary, float(np.linalg.norm(bary - c)), bary - c, l_mean + 3.0 * l_sd,
                               l_mean, l_sd, ap_abc, rp_abc)


@dataclass(frozen=True)
class DistanceCharacteristics:
    ad_p: float  # m, D̄ - D_c
    ad_xyz: FloatArray  # (3,) m
    rd_p: float  # m, 3 S_D
    rd_xyz: FloatArray  # (3,) m


def distance_characteristics(commanded_1: FloatArray, commanded_2: FloatArray, attained_1: FloatArray,
                             attained_2: FloatArray) -> DistanceCharacteristics:
    """AD and RD between two commanded positions, attained (n, 3) each, cycle by cycle (§7.3)."""
    a1, a2 = _cluster(attained_1, "attained_1"), _cluster(attained_2, "attained_2")
    if a1.shape != a2.shape:
        raise RequestError(f"attained_1 and attained_2 must pair cycle by cycle, got {a1.shape} and {a2.shape}")
    dc = np.asarray(commanded_1, dtype=np.float64) - np.asarray(commanded_2, dtype=np.float64)
    dj = a1 - a2  # (n, 3)
    d = np.linalg.norm(dj, axis=1)
    return DistanceCharacteristics(float(d.mean() - np.linalg.norm(dc)), dj.mean(axis=0) - dc,
                                   float(3.0 * _sd(d)), 3.0 * _sd(dj))


@dataclass(frozen=True)
class Stabilisation:
    time: float  # s from the first entry into the band until the pose stays in it (nan: never settles)
    overshoot: float  # m, largest excursion past the attained pose (along the entry direction) after the first entry
    attained: FloatArray  # (3,) m


def stabilisation(times: FloatArray, positions: FloatArray, band: float, attained: FloatArray | None = None,
                  settled_samples: int = 10) -> Stabilisation:
    """Pose stabilisation time and overshoot (§7.5) of a continuously measured approach.

    times (m,) s increasing, positions (m, 3); the attained pose is the mean of the last
    `settled_samples` unless given; band (m) is the limit band's radius."""
    t = np.asarray(times, dtype=np.float64)
    p = _cluster(positions, "positions", settled_samples)
    if t.shape != (len(p),) or np.any(np.diff(t) <= 0):
        raise RequestError("times must be increasing, one per position")
    if not (np.isfinite(band) and band > 0):
        raise RequestError(f"band must be > 0 m, got {band}")
    final = p[-settled_samples:].mean(axis=0) if attained is None else np.asarray(attained, dtype=np.float64)
    dist = np.linalg.norm(p - final, axis=1)
    inside = dist <= band
    if not inside.any():
        return Stabilisation(float("nan"), float("nan"), final)
    first = int(np.argmax(inside))
    # overshoot: how far the motion carries past the attained pose, along the direction it entered the band
    before = p[first - 1] if first > 0 else p[0]
    u = final - before
    n = float(np.linalg.norm(u))
    beyond = (p[first:] - final) @ (u / n) if n > 0 else dist[first:]
    overshoot = float(max(0.0, float(beyond.max())))
    outside_after = np.flatnonzero(~inside[first:])
    settle = first + (int(outside_after[-1]) + 1 if outside_after.size else 0)
    if settle >= len(p):
        return Stabilisation(float("nan"), overshoot, final)
    return Stabilisation(float(t[settle] - t[first]), overshoot, final)


@dataclass(frozen=True)
class Drift:
    d_ap: float  # m, |AP first - AP last|
    d_rp: float  # m, |RP first - RP last|
    ap: FloatArray  # (G,) AP_p of each group of cycles, m
    rp: FloatArray  # (G,) RP_l of each group, m


def pose_drift(commanded: FloatArray, attained: FloatArray, group: int) -> Drift:
    """Drift of AP and RP (§7.6) over attained positions (n, 3) in time order, in groups of `group`
    consecutive cycles (>= 2 each; a last incomplete group is left out)."""
    p = _cluster(attained, "attained", 2 * group)
    if group < 2:
        raise RequestError(f"group must be >= 2 cycles, got {group}")
    g = len(p) // group
    chars = [pose_characteristics(commanded, p[k * group:(k + 1) * group]) for k in range(g)]
    ap = np.array([c.ap_p for c in chars])
    rp = np.array([c.rp_l for c in chars])
    return Drift(float(abs(ap[0] - ap[-1])), float(abs(rp[0] - rp[-1])), ap, rp)


# ---------------------------------------------------------------------------------------- paths
def _tangents(path: FloatArray) -> FloatArray:
    d = np.gradient(path, axis=0)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    if np.any(n == 0):
        raise RequestError("the commanded path must not repeat a point")
    out: FloatArray = d / n
    return out


def crossings(commanded: FloatArray, attained: FloatArray, tangents: FloatArray | None = None) -> FloatArray:
    """Where one attained path (M, 3) crosses the plane normal to the commanded path (K, 3) at each of its
    points: (K, 3), NaN where it does not cross (the crossing nearest to the point). tangents (K, 3):
    the commanded path's directions (default: finite differences of its points, one-sided at the ends)."""
    c = np.asarray(commanded, dtype=np.float64)
    a = np.asarray(attained, dtype=np.float64)
    tan = _tangents(c) if tangents is None else np.asarray(tangents, dtype=np.float64)
    tan = tan / np.linalg.norm(tan, axis=1, keepdims=True)
    s = np.einsum("kmj,kj->km", a[None] - c[:, None], tan)  # signed distance of every sample to each plane
    behind = s <= 0.0
    change = behind[:, :-1] != behind[:, 1:]  # (K, M - 1): segment m crosses plane k (never 0 / 0 below)
    out = np.full((len(c), 3), np.nan)
    k_idx, m_idx = np.nonzero(change)
    if not k_idx.size:
        return out
    w = s[k_idx, m_idx] / (s[k_idx, m_idx] - s[k_idx, m_idx + 1])
    pts = a[m_idx] + w[:, None] * (a[m_idx + 1] - a[m_idx])
    d = np.linalg.norm(pts - c[k_idx], axis=1)
    order = np.lexsort((d, k_idx))  # per plane, the nearest crossing first
    first = np.ones(order.size, dtype=bool)
    first[1:] = k_idx[order][1:] != k_idx[order][:-1]
    sel = order[first]
    out[k_idx[sel]] = pts[sel]
    return out


@dataclass(frozen=True)
class PathCharacteristics:
    at_p: float  # m
    rt_p: float  # m
    deviation: FloatArray  # (K,) m, |x̄_i - x_ci| along the path
    repeatability: FloatArray  # (K_used,) m, l̄_i + 3 S_li along the path
    cycles: int
    #: (K,) which of the commanded path's points were measured: a point whose normal plane some attained path
    #: does not cross (it ends before it, or starts after it) has no barycentre and is left out
    used: FloatArray | None = None

    def left_out(self) -> dict[str, int]:
        """How many of the commanded points were left out, where: {'start': n, 'middle': n, 'end': n}."""
        if self.used is None or bool(np.all(self.used)):
            return {}
        u = np.asarray(self.used, dtype=bool)
        first, last = int(np.argmax(u)), len(u) - 1 - int(np.argmax(u[::-1]))
        out = {"start": first, "middle": int(np.count_nonzero(~u[first:last + 1])), "end": len(u) - 1 - last}
        return {k: v for k, v in out.items() if v}


def path_characteristics(commanded: FloatArray, attained_paths: list[FloatArray],
                         tangents: FloatArray | None = None) -> PathCharacteristics:
    """AT and RT (§8.2, §8.3) of n >= 2 attained paths of one commanded path (K, 3) (dense points; its
    tangents (K, 3) when known, see `crossings`). The maxima are over the points whose normal plane every
    attained path crosses (`used`); the others have no barycentre (`PathCharacteristics.left_out`)."""
    if len(attained_paths) < 2:
        raise RequestError(f"path characteristics need at least 2 attained paths, got {len(attained_paths)}")
    c = np.asarray(commanded, dtype=np.float64)
    x = np.stack([crossings(c, a, tangents) for a in attained_paths])  # (n, K, 3)
    ok = np.all(np.isfinite(x), axis=(0, 2))
    if not ok.any():
        raise RequestError("no attained path crosses the commanded path's normal planes")
    x, c = x[:, ok], c[ok]
    bary = x.mean(axis=0)
    dev = np.linalg.norm(bary - c, axis=1)
    dist = np.linalg.norm(x - bary[None], axis=2)
    rep = dist.mean(axis=0) + 3.0 * _sd(dist)
    return PathCharacteristics(float(dev.max()), float(rep.max()), dev, rep, len(attained_paths), ok)


@dataclass(frozen=True)
class Corner:
    cr: float  # m, least distance of the attained path to the commanded corner point
    co: float  # m, largest excursion beyond the outgoing segment in the incoming direction (>= 0)


def corner_characteristics(incoming_start: FloatArray, corner: FloatArray, outgoing_end: FloatArray,
                           attained: FloatArray) -> Corner:
    """Corner deviation CR and overshoot CO (§8.5) of an attained path (M, 3) through a commanded corner
    (incoming_start -> corner -> outgoing_end). CO: over the attained points alongside the outgoing
    segment, the largest distance beyond its line on the side the incoming motion was heading (a path
    that rounds the corner stays on the inner side: CO = 0)."""
    a = _cluster(attained, "attained")
    k = np.asarray(corner, dtype=np.float64)
    u_in = k - np.asarray(incoming_start, dtype=np.float64)
    u_out = np.asarray(outgoing_end, dtype=np.float64) - k
    length = float(np.linalg.norm(u_out))
    if length == 0 or np.linalg.norm(u_in) == 0:
        raise RequestError("the incoming and outgoing segments must have a length")
    u_out /= length
    n = u_in - (u_in @ u_out) * u_out
    if np.linalg.norm(n) < 1e-12 * np.linalg.norm(u_in):
        raise RequestError("the incoming and outgoing segments are parallel: no corner")
    n /= np.linalg.norm(n)
    cr = float(np.linalg.norm(a - k, axis=1).min())
    along = (a - k) @ u_out
    beside = (along > 0) & (along <= length)
    co = float(max(0.0, float(((a[beside] - k) @ n).max()))) if beside.any() else 0.0
    return Corner(cr, co)


@dataclass(frozen=True)
class PathVelocity:
    av: float  # (v̄ - v_c) / v_c
    rv: float  # 3 S_v / v_c
    fv: float  # m/s, the largest speed fluctuation within one cycle
    mean_speeds: FloatArray  # (n,) m/s


def path_velocity(commanded_speed: float, speeds: list[FloatArray]) -> PathVelocity:
    """AV, RV, FV (§8.6) from each cycle's path speed samples (m/s) over the steady part of the path."""
    if not (np.isfinite(commanded_speed) and commanded_speed > 0):
        raise RequestError(f"commanded_speed must be > 0 m/s, got {commanded_speed}")
    if len(speeds) < 2 or any(len(v) < 2 for v in speeds):
        raise RequestError("path velocity needs at least 2 cycles of at least 2 speed samples each")
    v = np.array([float(np.mean(s)) for s in speeds])
    fv = max(float(np.max(s) - np.min(s)) for s in speeds)
    return PathVelocity(float((v.mean() - commanded_speed) / commanded_speed),
                        float(3.0 * _sd(v) / commanded_speed), fv, v)


# ---------------------------------------------------------------------------------------- the test cube
def cube_test_positions(centre: FloatArray, side: float) -> FloatArray:
    """P1..P5 (5, 3) m of §6.8: P1 at the centre of the cube, P2..P5 on the diagonal plane through two
    opposite vertical edges (C1, C2, C7, C8 of the standard's figure), each 0.1 L from an end of the
    plane's diagonals (L = side * sqrt(3), the diagonal's length), P2 low, P3 and P4 high, P5 low."""
    if not (np.isfinite(side) and side > 0):
        raise RequestError(f"cube side must be > 0 m, got {side}")
    c = np.asarray(centre, dtype=np.float64).reshape(3)
    h = side / 2
    corners = np.array([[-h, -h, -h], [h, h, -h], [h, h, h], [-h, -h, h]])  # the diagonal plane's corners
    # from each corner 0.1 L along the diagonal towards the centre: the corner is L / 2 from it
    pts = corners * (1.0 - 0.2)
    order = [1, 2, 3, 0]  # P2 .. P5 in the standard's order around the plane
    return np.vstack([c, c + pts[order]])

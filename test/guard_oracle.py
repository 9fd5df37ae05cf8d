"""An independent reimplementation of the guard's tiers, one pose and one leg at a time (issue 12 §10):
joint angles from the leg vectors, segment-segment distances by the interior critical point or the
endpoint cases, sigma_min by SVD of the length-normalised Jacobian built row by row. And poses
bisected onto each tier's threshold from both sides."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix

TIERS = ("base_angle", "platform_angle", "clearance", "sigma_min")


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = float(np.dot(p - a, d) / np.dot(d, d))
    t = min(1.0, max(0.0, t))
    return float(np.linalg.norm(p - (a + t * d)))


def segment_distance(a1: np.ndarray, b1: np.ndarray, a2: np.ndarray, b2: np.ndarray) -> float:
    """Closest distance of segments a1-b1 and a2-b2: the interior critical point of |P(s) - Q(t)|^2
    when it lies in the unit square, else the least of the four endpoint-to-segment distances."""
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    a, e, b = float(d1 @ d1), float(d2 @ d2), float(d1 @ d2)
    c, f = float(d1 @ r), float(d2 @ r)
    den = a * e - b * b
    cands = []
    if den > 1e-14 * a * e:
        s = (b * f - c * e) / den
        t = (a * f - b * c) / den
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            cands.append(float(np.linalg.norm(a1 + s * d1 - a2 - t * d2)))
    cands += [_point_segment(a1, a2, b2), _point_segment(b1, a2, b2), _point_segment(a2, a1, b1),
              _point_segment(b2, a1, b1)]
    return min(cands)


class Oracle:
    """The tiers' values of one pose for a geometry, from first principles."""

    def __init__(self, kin: Kinematics) -> None:
        g = kin.geometry
        self.a, self.b = g.base_joints.copy(), g.platform_joints.copy()
        self.stroke = (g.stroke_min.copy(), g.stroke_max.copy())
        # the joints' cone axes: the leg directions at home (base frame, and platform frame)
        p0, r0 = kin.home_position, kin.home_rotation
        self.axis_b, self.axis_p = [], []
        for i in range(6):
            leg = p0 + r0 @ self.b[i] - self.a[i]
            u = leg / math.sqrt(float(leg @ leg))
            self.axis_b.append(u)
            self.axis_p.append(r0.T @ u)
        self.scale = kin.length_scale  # the rule's normalising length (platform radius), a constant of the rule

    def values(self, p: np.ndarray, r: np.ndarray, only: str | None = None) -> dict[str, float]:
        """Every tier's value of the pose and whether it is in the stroke; `only`: that tier alone (and
        in_stroke), the others skipped (the clearance's 15 segment distances are most of the cost)."""
        legs, units, tops = [], [], []
        for i in range(6):
            top = p + r @ self.b[i]
            leg = top - self.a[i]
            n = math.sqrt(float(leg @ leg))
            legs.append(n)
            units.append(leg / n)
            tops.append(top)
        out = {"in_stroke": float(all(self.stroke[0][i] <= legs[i] <= self.stroke[1][i] for i in range(6)))}
        if only in (None, "base_angle"):
            out["base_angle"] = max(math.acos(max(-1.0, min(1.0, float(units[i] @ self.axis_b[i])))) for i in range(6))
        if only in (None, "platform_angle"):
            out["platform_angle"] = max(math.acos(max(-1.0, min(1.0, float(units[i] @ (r @ self.axis_p[i])))))
                                        for i in range(6))
        if only in (None, "clearance"):
            out["clearance"] = min(segment_distance(self.a[i], tops[i], self.a[j], tops[j])
                                   for i in range(6) for j in range(i + 1, 6))
        if only in (None, "sigma_min"):
            jac = np.zeros((6, 6))
            for i in range(6):
                jac[i, :3] = units[i]
                jac[i, 3:] = np.cross(r @ self.b[i], units[i]) / self.scale
            out["sigma_min"] = float(np.linalg.svd(jac, compute_uv=False)[-1])
        return out


def violates(tier: str, value: float, limit: float) -> bool:
    """The tier's rule: angles and sigma_min by their limits, clearance against the leg diameter."""
    if tier in ("base_angle", "platform_angle"):
        return value > limit
    return value < limit  # clearance < leg diameter, sigma_min < margin


def random_poses(kin: Kinematics, n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    while len(out) < n:
        p = kin.home_position + rng.uniform([-0.2, -0.2, -0.05], [0.2, 0.2, 0.25])
        r = tt_to_matrix(rng.uniform(-math.pi, math.pi), rng.uniform(0.0, math.radians(25)),
                         rng.uniform(-math.radians(20), math.radians(20))).reshape(3, 3)
        out.append((p, r))
    return out


def pose_between(u: float, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Position linearly, rotation along the geodesic from a to b (u in [0, 1])."""
    from scipy.spatial.transform import Rotation

    rel = Rotation.from_matrix(a[1].T @ b[1]).as_rotvec()
    return (1 - u) * a[0] + u * b[0], a[1] @ Rotation.from_rotvec(u * rel).as_matrix()


def boundary_pairs(oracle: Oracle, tier: str, limit: float, poses: list[tuple[np.ndarray, np.ndarray]],
                   n: int, tol: float, vals: list[dict[str, float]] | None = None
                   ) -> list[tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """Up to n (just inside, just outside) pose pairs of the tier's threshold, bisected until the
    tier's value is within `tol` of the limit on each side; every pose within the stroke. `vals`: the
    poses' oracle values when the caller has them already."""
    if vals is None:
        vals = [oracle.values(p, r, tier) for p, r in poses]
    good = [k for k, v in enumerate(vals) if v["in_stroke"] and not violates(tier, v[tier], limit)]
    bad = [k for k, v in enumerate(vals) if v["in_stroke"] and violates(tier, v[tier], limit)]
    out = []
    for gk, bk in zip(good, bad, strict=False):
        lo, hi = 0.0, 1.0  # lo inside, hi outside
        vin, vout = vals[gk][tier], vals[bk][tier]
        ok = True
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            v = oracle.values(*pose_between(mid, poses[gk], poses[bk]), tier)
            if not v["in_stroke"]:
                ok = False
                break
            if violates(tier, v[tier], limit):
                hi, vout = mid, v[tier]
            else:
                lo, vin = mid, v[tier]
            if abs(vin - limit) < tol and abs(vout - limit) < tol:
                break
        if ok:  # lo and hi are poses the bisection evaluated within the stroke (or the two ends, both inside)
            out.append((pose_between(lo, poses[gk], poses[bk]), pose_between(hi, poses[gk], poses[bk])))
        if len(out) >= n:
            break
    return out


def crossing_legs_kinematics(nominal: Any) -> Kinematics:
    """A 6-6 whose neighbouring legs pass close to each other mid-span (base pairs 50 deg apart,
    platform joints paired across them), so that leg interference binds over the workspace: on the
    MOOG 5000E the closest legs are always two that meet near a base joint pair, 254 mm apart, and
    the interference tier can only trip with legs over 254 mm thick."""
    from hexapod_ros.core.model.geometry import make_geometry

    c = np.radians(np.repeat([0.0, 120.0, 240.0], 2))
    sgn = np.tile([-1.0, 1.0], 3)
    ang_b = c + sgn * np.radians(25.0)
    ang_p = np.roll(c + np.radians(60.0) - sgn * np.radians(35.0), 1)
    a = np.column_stack([np.cos(ang_b), np.sin(ang_b), np.zeros(6)])
    b = np.column_stack([0.6 * np.cos(ang_p), 0.6 * np.sin(ang_p), np.zeros(6)])
    return Kinematics(make_geometry("crossing legs (test)", a, b, nominal.stroke_min, nominal.stroke_max))


def threshold_case(kin: Kinematics, tier: str, seed: int, n_poses: int = 3000, n_pairs: int = 40) -> dict[str, Any]:
    """A tier's fuzz case: the geometry it binds on, random in-stroke poses and their oracle values, a
    limit where it binds (halfway between two neighbouring values near the median: a limit on a value
    many poses share would test the rounding of an equality), and poses bisected onto it."""
    if tier == "clearance":
        kin = crossing_legs_kinematics(kin.geometry)
    oracle = Oracle(kin)
    poses = random_poses(kin, n_poses, np.random.default_rng(seed))
    vals = [oracle.values(p, r, tier) for p, r in poses]
    inside = [k for k, v in enumerate(vals) if v["in_stroke"]]
    v_sorted = np.sort([vals[k][tier] for k in inside])
    m = len(v_sorted) // 2
    gaps = [j for j in range(len(v_sorted) - 1) if v_sorted[j + 1] - v_sorted[j] > 1e-6]
    j = min(gaps, key=lambda j: abs(j - m))
    limit = float(0.5 * (v_sorted[j] + v_sorted[j + 1]))
    pairs = boundary_pairs(oracle, tier, limit, [poses[k] for k in inside], n_pairs, 1e-9, [vals[k] for k in inside])
    return {"kin": kin, "oracle": oracle, "limit": limit, "poses": [poses[k] for k in inside],
            "values": [vals[k][tier] for k in inside], "pairs": pairs}

"""ISO 9283 formulas on hand-made data whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from conftest import rz_ry_rx
from hexapod_ros.core.errors import RequestError
from hexapod_ros.core.performance.iso9283 import (
    corner_characteristics,
    crossings,
    cube_test_positions,
    distance_characteristics,
    multidirectional_variation,
    path_characteristics,
    path_velocity,
    pose_characteristics,
    pose_drift,
    stabilisation,
)


def test_a_cluster_with_a_known_barycentre_and_spread() -> None:
    """Six points at +-r on the axes around a barycentre offset by o from the command: AP = |o|,
    l_j = r for all (S_l = 0), RP = r; then two shells r1, r2 (three points each): l̄ and S_l known."""
    c = np.array([0.1, -0.2, 1.2])
    o = np.array([3e-5, -4e-5, 12e-5])  # |o| = 13e-5
    r = 7e-6
    pts = c + o + r * np.vstack([np.eye(3), -np.eye(3)])
    pc = pose_characteristics(c, pts)
    assert pc.ap_p == pytest.approx(13e-5, rel=1e-9) and np.allclose(pc.ap_xyz, o)
    assert pc.rp_l == pytest.approx(r, rel=1e-9) and pc.l_sd == pytest.approx(0.0, abs=1e-15)
    r1, r2 = 2e-6, 6e-6
    shells = c + np.vstack([r1 * np.eye(3), -r1 * np.eye(3), r2 * np.eye(3), -r2 * np.eye(3)])
    pc = pose_characteristics(c, shells)
    dist = np.array([r1] * 6 + [r2] * 6)
    sd = math.sqrt(((dist - dist.mean()) ** 2).sum() / 11)
    assert pc.l_mean == pytest.approx(4e-6) and pc.l_sd == pytest.approx(sd) and pc.rp_l == pytest.approx(4e-6 + 3 * sd)



def test_orientation_accuracy_and_repeatability_in_the_standards_a_b_c() -> None:
    """AP_a = ā - a_c, RP_a = 3 S_a (n - 1) on the angles about x, y, z (§7.2), at a commanded orientation far
    from level (where a rotation vector's components would differ from a, b, c at second order)."""
    abc_c = np.array([0.2, -0.1, 0.3])
    dev = np.array([[1e-3, 0, 0], [-1e-3, 0, 0], [0, 2e-3, 0], [0, -2e-3, 0]]) + np.array([0, 0, 5e-4])
    rc = rz_ry_rx(*abc_c)
    ra = np.array([rz_ry_rx(*(abc_c + d)) for d in dev])
    pc = pose_characteristics(np.zeros(3), np.zeros((4, 3)) + 1e-9 * np.arange(12).reshape(4, 3), rc, ra)
    assert pc.ap_abc is not None and pc.rp_abc is not None
    assert np.allclose(pc.ap_abc, [0, 0, 5e-4], atol=1e-12)
    assert pc.rp_abc == pytest.approx([3 * math.sqrt(2e-6 / 3), 3 * math.sqrt(8e-6 / 3), 0.0], abs=1e-12)


def test_multidirectional_pose_accuracy_variation() -> None:
    """vAP (§7.3): the largest distance between the three directions' barycentres, and per angle the largest
    difference of the directions' means."""
    bary = np.array([[0.0, 0.0, 1.0], [3e-5, 4e-5, 1.0], [0.0, 0.0, 1.0 + 1e-5]])
    abc = np.array([[0.0, 1e-4, 0.0], [2e-4, 0.0, 0.0], [-1e-4, 0.0, 3e-4]])
    vap, vabc = multidirectional_variation(bary, abc)
    assert vap == pytest.approx(math.sqrt(9e-10 + 16e-10 + 1e-10))
    assert vabc is not None and vabc == pytest.approx([3e-4, 1e-4, 3e-4])
    with pytest.raises(RequestError, match="three directions"):
        multidirectional_variation(bary[:2])


def test_distance_accuracy_and_repeatability() -> None:
    c1, c2 = np.array([0.0, 0.0, 1.2]), np.array([0.1, 0.0, 1.2])
    n = 4
    e = np.array([1e-5, -1e-5, 1e-5, -1e-5])  # the second pose's x alternates around +2e-5
    a1 = np.tile(c1, (n, 1))
    a2 = np.tile(c2, (n, 1)) + np.outer(2e-5 + e, [1, 0, 0])
    dc = distance_characteristics(c1, c2, a1, a2)
    assert dc.ad_p == pytest.approx(2e-5, rel=1e-6)
    assert dc.ad_xyz[0] == pytest.approx(-2e-5, rel=1e-6)  # D_x = x1 - x2, signed
    assert dc.rd_p == pytest.approx(3 * np.std(e, ddof=1), rel=1e-6)
    with pytest.raises(RequestError, match="pair cycle by cycle"):
        distance_characteristics(c1, c2, a1, a2[:3])


def test_stabilisation_time_and_overshoot_of_a_damped_approach() -> None:
    """x(t) = A e^(-t / tau) cos(w t) towards 0: enters the band |x| <= b first when the envelope's
    cosine first brings it in, leaves it while the envelope exceeds b; the oracle is a plain loop."""
    t = np.arange(0, 2.0, 1e-4)
    a, tau, w, b = 1e-3, 0.2, 30.0, 2e-5
    x = a * np.exp(-t / tau) * np.cos(w * t)
    pos = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    st_ = stabilisation(t, pos, b, attained=np.zeros(3))
    first = next(i for i in range(len(t)) if abs(x[i]) <= b)
    last_out = max(i for i in range(len(t)) if abs(x[i]) > b)
    assert st_.time == pytest.approx(t[last_out + 1] - t[first], abs=1e-9)
    # past the pose in the direction it came in (x decreasing): the deepest trough after the first entry
    assert st_.overshoot == pytest.approx(max(-x[first:]), rel=1e-9)
    creep = stabilisation(t, np.abs(pos), b, attained=np.zeros(3))  # never crosses to the far side
    assert creep.overshoot == 0.0
    never = stabilisation(t, pos + 1.0, b, attained=np.zeros(3))
    assert math.isnan(never.time)


def test_drift_of_accuracy_and_repeatability() -> None:
    c = np.zeros(3)
    cycles = np.array([[0, 0, 1e-6 * k] for k in range(30)])  # a linear drift of 1 um per cycle in z
    d = pose_drift(c, cycles, 10)
    assert d.ap.shape == (3,) and d.ap == pytest.approx([4.5e-6, 14.5e-6, 24.5e-6])
    assert d.d_ap == pytest.approx(20e-6) and d.d_rp == pytest.approx(0.0, abs=1e-15)


def test_path_accuracy_and_repeatability_of_an_offset_line() -> None:
    """Attained lines offset by (0, d, 0) with cycles at +-e in z: AT = d, RT = e + 3 S (S = 0 here)."""
    s = np.linspace(0, 0.2, 41)
    cmd = np.stack([s, np.zeros_like(s), np.full_like(s, 1.2)], axis=1)
    d, e = 3e-5, 1e-5
    fine = np.linspace(-0.01, 0.21, 2001)
    paths = [np.stack([fine, np.full_like(fine, d), np.full_like(fine, 1.2 + sgn * e)], axis=1) for sgn in (1, -1, 1, -1)]
    pc = path_characteristics(cmd, paths)
    assert pc.at_p == pytest.approx(d, rel=1e-6) and pc.rt_p == pytest.approx(e, rel=1e-6)
    assert pc.deviation.shape == (41,)


def test_points_whose_normal_plane_an_attained_path_does_not_reach_are_counted_as_left_out() -> None:
    """Issue 29 §2: attained lines that stop 7 mm before the commanded end (and one that starts 3 mm late)
    leave the last points and the first one without a crossing: counted, and where."""
    s = np.linspace(0, 0.2, 41)  # a point every 5 mm
    cmd = np.stack([s, np.zeros_like(s), np.full_like(s, 1.2)], axis=1)
    paths = [np.stack([x, np.zeros_like(x), np.full_like(x, 1.2)], axis=1)
             for x in (np.linspace(0.003, 0.193, 500), np.linspace(-0.01, 0.193, 500))]
    pc = path_characteristics(cmd, paths)
    assert pc.used is not None and int(np.count_nonzero(pc.used)) == 41 - 1 - 2
    assert pc.left_out() == {"start": 1, "end": 2}
    assert pc.deviation.shape == (38,)


def test_path_repeatability_of_a_known_spread_pins_the_three_and_the_n_minus_1() -> None:
    """Four attained lines offset in z by z_i (1 + 5 s) along the commanded line x = s (s in [0, 0.2] m), so the
    spread grows along the path. Closed form at each point: the distances to the barycentre are
    |z_i - mean z| (1 + 5 s) = (2.5, 1.5, 0.5, 3.5) (1 + 5 s) x 10 um, their mean 20 um (1 + 5 s), their sample
    deviation (n - 1 = 3) sqrt(5 / 3) 10 um (1 + 5 s): RT = (20 + 3 sqrt(5 / 3) 10) um (1 + 5 s), largest at the
    end (a factor 2). With n in the denominator it would be 53.5 um at the start, with 2 S 45.8 um."""
    s = np.linspace(0, 0.2, 41)
    cmd = np.stack([s, np.zeros_like(s), np.full_like(s, 1.2)], axis=1)
    d = 4e-5
    z = np.array([0.0, 1.0, 3.0, 6.0]) * 1e-5
    fine = np.linspace(-0.01, 0.21, 4001)
    paths = [np.stack([fine, np.full_like(fine, d), 1.2 + zi * (1 + 5 * fine)], axis=1) for zi in z]
    pc = path_characteristics(cmd, paths)
    rt_start = 20e-6 + 3 * math.sqrt(5 / 3) * 10e-6
    assert pc.repeatability == pytest.approx(rt_start * (1 + 5 * s), rel=1e-6)
    assert pc.rt_p == pytest.approx(2 * rt_start, rel=1e-6)
    # the barycentre's offset: (0, d, mean z (1 + 5 s)); AT at the end
    assert pc.at_p == pytest.approx(math.hypot(d, 2.5e-5 * 2), rel=1e-6)


@given(st.floats(-0.5, 0.5), st.floats(0.001, 0.05))
def test_crossings_of_a_circle_with_the_normal_planes(phase: float, off: float) -> None:
    """A commanded circle and an attained concentric circle of radius R + off: every crossing is at
    radius R + off on the commanded point's radial line."""
    r = 0.1
    u = np.linspace(0, 1.5, 40) + phase
    cmd = np.stack([r * np.cos(u), r * np.sin(u), np.zeros_like(u)], axis=1)
    v = np.linspace(-0.2, 1.9, 3000) + phase
    att = np.stack([(r + off) * np.cos(v), (r + off) * np.sin(v), np.zeros_like(v)], axis=1)
    tangents = np.stack([-np.sin(u), np.cos(u), np.zeros_like(u)], axis=1)
    x = crossings(cmd, att, tangents)  # with the exact tangents: on the radial line, at radius R + off
    assert np.allclose(np.linalg.norm(x[:, :2], axis=1), r + off, rtol=1e-5)
    assert np.allclose(np.arctan2(x[:, 1], x[:, 0]), np.arctan2(cmd[:, 1], cmd[:, 0]), atol=1e-5)
    y = crossings(cmd, att)[1:-1]  # finite-difference tangents: central inside, second order
    assert np.allclose(np.arctan2(y[:, 1], y[:, 0]), np.arctan2(cmd[1:-1, 1], cmd[1:-1, 0]), atol=1e-3)


def test_corner_deviation_and_overshoot() -> None:
    """In along +x to the corner K, out along +y. The attained path rounds it with a quarter circle of
    radius rho tangent to both (centre K + (-rho, rho)): CR = rho (sqrt 2 - 1), no overshoot; then a
    path that overshoots the corner by h in x before settling on the outgoing line: CO = h."""
    rho, h = 2e-3, 5e-5
    k = np.array([0.1, 0.0, 1.2])
    approach = np.stack([np.linspace(-0.05, -rho, 100), np.zeros(100), np.zeros(100)], axis=1)
    a = np.linspace(0, np.pi / 2, 400)
    arc = np.stack([-rho + rho * np.sin(a), rho - rho * np.cos(a), np.zeros_like(a)], axis=1)
    leave = np.stack([np.zeros(100), np.linspace(rho, 0.05, 100), np.zeros(100)], axis=1)
    start, end = k + np.array([-0.05, 0.0, 0.0]), k + np.array([0.0, 0.05, 0.0])
    cc = corner_characteristics(start, k, end, np.vstack([approach, arc, leave]) + k)
    assert cc.cr == pytest.approx(rho * (math.sqrt(2) - 1), rel=1e-4) and cc.co == 0.0
    y = np.linspace(0, 0.05, 500)
    over = np.stack([h * np.exp(-y / 0.005) * np.cos(y / 0.002), y, np.zeros_like(y)], axis=1)
    sharp = np.vstack([np.stack([np.linspace(-0.05, 0, 100), np.zeros(100), np.zeros(100)], axis=1), over[1:]])
    cc = corner_characteristics(start, k, end, sharp + k)
    assert cc.cr == pytest.approx(0.0, abs=1e-12)
    assert cc.co == pytest.approx(max(over[1:, 0]), rel=1e-9) and cc.co < h  # after the corner
    with pytest.raises(RequestError, match="parallel"):
        corner_characteristics(k - 1, k, k + 1, sharp)


def test_path_velocity_accuracy_repeatability_and_fluctuation() -> None:
    vc = 0.05
    means = np.array([0.049, 0.051, 0.050, 0.048])
    speeds = [m + 0.001 * np.sin(np.linspace(0, 6, 50)) * (j + 1) for j, m in enumerate(means)]
    pv = path_velocity(vc, speeds)
    assert pv.av == pytest.approx((np.mean([s.mean() for s in speeds]) - vc) / vc)
    assert pv.rv == pytest.approx(3 * np.std([s.mean() for s in speeds], ddof=1) / vc)
    assert pv.fv == pytest.approx(max(s.max() - s.min() for s in speeds))


def test_the_cube_positions_lie_on_its_diagonal_plane_a_tenth_of_the_diagonal_in() -> None:
    c, side = np.array([0.0, 0.0, 1.25]), 0.2
    p = cube_test_positions(c, side)
    assert np.allclose(p[0], c)
    diag = side * math.sqrt(3)
    corners = c + side / 2 * np.array([[1, 1, -1], [1, 1, 1], [-1, -1, 1], [-1, -1, -1]])
    for q, k in zip(p[1:], corners, strict=True):
        assert np.linalg.norm(q - k) == pytest.approx(0.1 * diag)
    normal = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)  # the plane x = y through the centre
    assert np.allclose((p - c) @ normal, 0.0)

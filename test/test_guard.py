"""Guard rules: every tier trips with its reason; fuzz near the boundary with zero false accepts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hexapod_ros.core.errors import ConfigurationError, RequestError
from hexapod_ros.core.model.geometry import make_geometry
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.motion.guard import Envelope, Guard, GuardLimits, Violation, segment_distances


@pytest.fixture(scope="module")
def guard(kin: Kinematics) -> Guard:
    return Guard(kin)


def independent_lengths(kin: Kinematics, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    g = kin.geometry
    return np.stack([np.linalg.norm(p + r @ g.platform_joints[i] - g.base_joints[i], axis=-1) for i in range(6)], axis=1)


def test_home_is_valid(guard: Guard, kin: Kinematics) -> None:
    res = guard.check(kin.home_position[None], kin.home_rotation[None])
    assert res.ok[0] and res.violations[0] == 0 and res.reasons(0) == []
    assert res.margin[0] > 0 and np.all(res.base_angle[0] < 1e-9)


def test_fuzz_near_the_boundary_zero_false_accepts(guard: Guard, kin: Kinematics) -> None:
    """10^5 poses, each scaled so that some leg sits within +-2 mm of a stroke end."""
    rng = np.random.default_rng(0)
    n = 100_000
    g = kin.geometry
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.35, n), rng.uniform(-0.35, 0.35, n))
    # bisect the distance along d at which the first leg leaves its stroke
    lo, hi = np.zeros(n), np.full(n, 0.8)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lm = independent_lengths(kin, kin.home_position + mid[:, None] * d, r)
        inside = np.all((lm >= g.stroke_min) & (lm <= g.stroke_max), axis=1)
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    s = lo + rng.uniform(-2e-3, 2e-3, n)
    p = kin.home_position + s[:, None] * d
    res = guard.check(p, r)
    lengths = independent_lengths(kin, p, r)
    in_stroke = np.all((lengths >= g.stroke_min) & (lengths <= g.stroke_max), axis=1)
    assert not np.any(res.ok & ~in_stroke), "guard accepted a pose outside the stroke"
    assert 0.2 < res.ok.mean() < 0.8  # really near the boundary: about half on each side
    # the other tiers independently: joint angles from the leg directions at home
    u = (p[:, None, :] + np.einsum("nkj,ij->nik", r, g.platform_joints) - g.base_joints) / lengths[:, :, None]
    axes = guard.limits.base_joint_axes
    ang = np.degrees(np.arccos(np.clip(np.einsum("nik,ik->ni", u, axes), -1, 1)))
    assert not np.any(res.ok & np.any(ang > 40.0 + 1e-9, axis=1))


def test_each_tier_trips_with_its_reason(kin: Kinematics) -> None:
    p0, r0 = kin.home_position[None], kin.home_rotation[None]
    # stroke
    res = Guard(kin).check(p0 + np.array([0, 0, 0.4]), r0)
    assert res.violations[0] & Violation.STROKE_MAX and "stroke" in res.reasons(0)[0]
    # joint angles: a 2 deg cone, tilted platform
    tight = Guard(kin, GuardLimits(base_joint_half_angle=np.radians(2), platform_joint_half_angle=np.radians(2)))
    res = tight.check(p0 + np.array([0.1, 0, 0]), r0)
    assert res.violations[0] & Violation.BASE_JOINT_ANGLE and any("joint angle" in x for x in res.reasons(0))
    # leg interference: legs as 0.3 m cylinders (paired legs are 0.254 m apart at their joints)
    fat = Guard(kin, GuardLimits(leg_diameter=0.3))
    res = fat.check(p0, r0)
    assert res.violations[0] & Violation.LEG_INTERFERENCE and "interfere" in res.reasons(0)[0]
    # singularity margin above what any pose has
    res = Guard(kin, GuardLimits(min_singular_value=2.0)).check(p0, r0)
    assert res.violations[0] & Violation.SINGULARITY
    # envelope: a 50 mm cylinder around home, 5 deg tilt
    env = Envelope((0.0, 0.0), 0.05, 1.15, 1.2, np.radians(5))
    eg = Guard(kin, GuardLimits(envelope=env))
    assert eg.check(p0, r0).ok[0]
    assert eg.check(p0 + np.array([0.06, 0, 0]), r0).violations[0] & Violation.ENVELOPE
    assert eg.check(p0, tt_to_matrix(0.0, np.radians(6), 0.0)[None]).violations[0] & Violation.ENVELOPE
    # invalid
    res = Guard(kin).check(np.array([[np.nan, 0, 1.2]]), r0)
    assert res.violations[0] == Violation.INVALID and not res.ok[0]


def test_segment_distance_against_sampling() -> None:
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = (rng.normal(size=(300, 3)) for _ in range(4))
    d = segment_distances(p0, p1, q0, q1)
    s = np.linspace(0, 1, 1001)
    for k in range(0, 300, 7):
        a = p0[k] + s[:, None] * (p1[k] - p0[k])
        b = q0[k] + s[:, None] * (q1[k] - q0[k])
        brute = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
        assert d[k] <= brute + 1e-12 and brute - d[k] < 5e-3


def test_trajectory_check(guard: Guard, kin: Kinematics) -> None:
    t = np.linspace(0, 2.0, 201)
    p = kin.home_position + np.outer(t / 2.0, [0, 0, 0.4])  # rises 0.4 m: leaves the stroke near 0.29 m
    r = np.broadcast_to(kin.home_rotation, (len(t), 3, 3))
    ok, t_bad, frac, k = guard.check_trajectory(t, p, r)
    assert not ok and 1.4 < t_bad < 1.5 and 0.7 < frac < 0.75 and k > 0
    assert guard.check_trajectory(t[:100], p[:100], r[:100])[0]
    with pytest.raises(RequestError, match="non-decreasing"):
        guard.check_trajectory(t[::-1], p, r)


def test_furthest_along(guard: Guard, kin: Kinematics) -> None:
    s, pe, re = guard.furthest_along(kin.home_position, kin.home_rotation, np.array([0, 0, 1.0, 0, 0, 0]), 1.0)
    assert 0.28 < s < 0.30
    assert guard.check(pe[None], re[None]).ok[0]
    assert not guard.check((pe + np.array([0, 0, 1e-4]))[None], re[None]).ok[0]
    # rotation direction: about x
    s2, _, r2 = guard.furthest_along(kin.home_position, kin.home_rotation, np.array([0, 0, 0, 1.0, 0, 0]), 1.0)
    assert 0.05 < s2 < 1.0 and guard.check(kin.home_position[None], r2[None]).ok[0]
    with pytest.raises(RequestError, match="direction"):
        guard.furthest_along(kin.home_position, kin.home_rotation, np.zeros(6), 1.0)


def test_limits_follow_the_geometry(kin: Kinematics) -> None:
    g = kin.geometry
    shorter = make_geometry("short stroke", g.base_joints, g.platform_joints, g.stroke_min, g.stroke_max - 0.1)
    p = kin.home_position[None] + [0, 0, 0.22]
    assert Guard(kin).check(p, kin.home_rotation[None]).ok[0]
    assert not Guard(Kinematics(shorter)).check(p, kin.home_rotation[None]).ok[0]


def test_bad_limits_refused() -> None:
    with pytest.raises(ConfigurationError, match="leg_diameter"):
        GuardLimits(leg_diameter=-1.0)
    with pytest.raises(ConfigurationError, match="base_joint_half_angle"):
        GuardLimits(base_joint_half_angle=float("nan"))
    with pytest.raises(ConfigurationError, match="envelope"):
        Envelope((0.0, 0.0), -1.0, 1.0, 1.2, 0.1)
    assert replace(GuardLimits(), leg_diameter=0.2).leg_diameter == 0.2


def test_the_compiled_single_pose_check_is_the_batch_check(kin: Kinematics) -> None:
    """Guard.check of one pose runs core.kernels.guard_check_one; every field must equal the numpy
    batch check's, on poses that trip every tier (with an envelope, and without)."""
    rng = np.random.default_rng(21)
    n = 1500
    p = kin.home_position + rng.uniform(-0.35, 0.35, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 0.7, n), rng.uniform(-0.8, 0.8, n))
    probe = Guard(kin).check_batch(p, r)  # limits set where they bind: about half of the poses trip each
    smin = float(np.median(probe.min_singular_value))
    diameter = float(np.median(probe.leg_clearance)) + GuardLimits().leg_diameter
    for env in (None, Envelope((0.01, -0.02), 0.15, 1.05, 1.3, 0.2)):
        g = Guard(kin, GuardLimits(envelope=env, min_singular_value=smin, leg_diameter=diameter))
        batch = g.check_batch(p, r)
        seen = 0
        for k in range(n):
            one = g.check(p[k], r[k])
            seen |= int(one.violations[0])
            assert one.violations[0] == batch.violations[k] and one.ok[0] == batch.ok[k]
            for f in ("lengths", "stroke_margin", "base_angle", "platform_angle", "joint_angle_margin", "leg_clearance",
                      "min_singular_value", "envelope_margin", "margin"):
                assert np.allclose(getattr(one, f)[0], getattr(batch, f)[k], rtol=1e-9, atol=1e-9), (f, k)
        assert seen & 2 and seen & 4 and seen & 8 and seen & 16 and seen & 32 and seen & 64  # every tier tripped
        if env is not None:
            assert seen & 128


@pytest.mark.parametrize("z", [1e300, -1e300, 1e154, 1.0e3 + 1e-9, -2e3])
def test_a_pose_beyond_any_machine_is_invalid_with_a_finite_story(guard: Guard, z: float) -> None:
    """Issue 12 §9: at 1e300 m the leg lengths overflow; the guard says INVALID with margin -inf,
    never NaN, by the single-pose path and the batch path alike."""
    p = np.array([0.0, 0.0, z])
    for res in (guard.check(p, np.eye(3)), guard.check_batch(p, np.eye(3)),
                guard.check(np.array([z, 0.0, 1.2]), np.eye(3))):
        assert not res.ok[0] and res.violations[0] == Violation.INVALID
        assert res.margin[0] == -np.inf
        assert "beyond 1000 m" in res.reasons(0)[0]
    assert guard.check(np.array([0.0, 0.0, 1.2]), np.eye(3)).ok[0]


TIER_BITS = {"base_angle": Violation.BASE_JOINT_ANGLE, "platform_angle": Violation.PLATFORM_JOINT_ANGLE,
             "clearance": Violation.LEG_INTERFERENCE, "sigma_min": Violation.SINGULARITY}


def tier_limits(tier: str, limit: float) -> GuardLimits:
    """The tier under test at `limit`, the other tiers out of the way."""
    lim = GuardLimits(base_joint_half_angle=np.radians(89.0), platform_joint_half_angle=np.radians(89.0),
                      leg_diameter=0.0, min_singular_value=0.0)
    field = {"base_angle": "base_joint_half_angle", "platform_angle": "platform_joint_half_angle",
             "clearance": "leg_diameter", "sigma_min": "min_singular_value"}[tier]
    return replace(lim, **{field: limit})


@pytest.mark.parametrize("tier", ["base_angle", "platform_angle", "clearance", "sigma_min"])
def test_every_tier_is_fuzzed_where_it_binds_against_an_independent_oracle(kin: Kinematics, tier: str) -> None:
    """Issue 12 §10: each tier's limit set at the median of its value over random in-stroke poses (so it
    binds for half of them), then poses bisected onto the threshold from both sides (within 1e-9 of
    it). Against the plain-loop oracle (test/guard_oracle.py): false accepts 0, false rejects 0 outside
    a 1e-9 band, by the batch path and by the compiled single-pose path."""
    from guard_oracle import threshold_case, violates

    case = threshold_case(kin, tier, {"base_angle": 1, "platform_angle": 2, "clearance": 3, "sigma_min": 4}[tier])
    kin, limit, poses, values, pairs = case["kin"], case["limit"], case["poses"], case["values"], case["pairs"]
    assert len(poses) > 300
    g = Guard(kin, tier_limits(tier, limit))
    bit = TIER_BITS[tier]
    p = np.array([q[0] for q in poses])
    r = np.array([q[1] for q in poses])
    batch = g.check_batch(p, r)
    fa = fr = 0
    for j, v in enumerate(values):
        if abs(v - limit) < 1e-9:
            continue
        want = violates(tier, v, limit)
        got = bool(batch.violations[j] & bit)
        fa += int(want and not got)
        fr += int(got and not want)
        if j % 10 == 0:  # the compiled path on every tenth
            one = g.check(p[j], r[j])
            assert bool(one.violations[0] & bit) == got
    assert len(pairs) >= 20, len(pairs)
    for (pin, rin), (pout, rout) in pairs:
        for res in (g.check(pin, rin), g.check_batch(pin, rin)):
            fr += int(bool(res.violations[0] & bit))
        for res in (g.check(pout, rout), g.check_batch(pout, rout)):
            fa += int(not res.violations[0] & bit)
    print(f"{tier}: limit {limit:.6g}, {len(poses)} random poses and {len(pairs)} threshold pairs: "
          f"false accepts {fa}, false rejects {fr}")
    assert fa == 0 and fr == 0


def test_the_violation_bits_are_the_interfaces() -> None:
    """Issue 28 §3: the guard's tier bits are defined once in core (kernels, Violation built from them); here they
    are checked against CheckPose.srv's constants, which every DDS client reads."""
    from hexapod_interfaces.srv import CheckPose

    names = [m for m in Violation.__members__ if m != "NONE"]
    assert names and all(getattr(CheckPose.Response, f"VIOLATION_{m}") == int(Violation[m]) for m in names)
    interface = {k[len("VIOLATION_"):] for k in dir(CheckPose.Response) if k.startswith("VIOLATION_")}
    assert interface == set(names)

"""Issue 28 §1: one owner for the guard's limits. The guard node takes its limits from its parameters through
core.motion.guard.guard_limits_from, and the campaign plans with the same limits (the calibration node reads
the guard node's parameters; test_campaign.py runs that over DDS). Here: the helper, and campaign planning
under a 25 deg cone and a user envelope, judged by the plain-loop oracle of test/guard_oracle.py and the
envelope's own geometry, not by the guard under test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.calibration import campaign
from hexapod_ros.core.errors import ConfigurationError
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.motion.guard import (
    GUARD_LIMIT_PARAMETERS,
    Envelope,
    Guard,
    GuardLimits,
    guard_limit_defaults,
    guard_limits_from,
)

CONE = math.radians(25.0)


def test_the_defaults_are_the_guards_and_every_limit_has_its_parameter() -> None:
    assert set(guard_limit_defaults()) == set(GUARD_LIMIT_PARAMETERS)
    assert guard_limits_from({}) == GuardLimits()
    lim = guard_limits_from({"base_joint_half_angle": CONE, "envelope_enabled": True, "envelope_centre_xy": (0.01, 0.0),
                             "envelope_radius": 0.08})
    assert lim.base_joint_half_angle == CONE and lim.platform_joint_half_angle == GuardLimits().platform_joint_half_angle
    assert lim.envelope == Envelope((0.01, 0.0), 0.08, 1.1, 1.25, 0.1745)


@pytest.mark.parametrize(("name", "value"), [("envelope_radius", "wide"), ("leg_diameter", float("nan")),
                                             ("envelope_centre_xy", [0.0, 0.0, 1.0]), ("envelope_enabled", 1),
                                             ("min_singular_value", True), ("envelope_max_tilt", None)])
def test_a_bad_value_is_refused_naming_the_parameter(name: str, value: object) -> None:
    with pytest.raises(ConfigurationError, match=name):
        guard_limits_from({"envelope_enabled": True, name: value})


def test_an_unknown_name_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="envelope_raduis"):
        guard_limits_from({"envelope_raduis": 0.1})


def _inside(env: Envelope, p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N,) poses inside the envelope by its definition: the vertical cylinder and the platform normal's tilt."""
    rho = np.hypot(p[:, 0] - env.centre_xy[0], p[:, 1] - env.centre_xy[1])
    tilt = np.arccos(np.clip(r[:, 2, 2], -1.0, 1.0))
    return (rho <= env.radius + 1e-12) & (p[:, 2] >= env.z_min - 1e-12) & (p[:, 2] <= env.z_max + 1e-12) & (
        tilt <= env.max_tilt + 1e-12)


@settings(max_examples=12, deadline=None)
@given(cx=st.floats(-0.03, 0.03), cy=st.floats(-0.03, 0.03), radius=st.floats(0.05, 0.2),
       max_tilt=st.floats(0.05, 0.3))
def test_campaign_poses_planned_under_a_cone_and_an_envelope_stay_inside_both(
        kin: Kinematics, cx: float, cy: float, radius: float, max_tilt: float) -> None:
    """Every pose the sweeps and the validation plan under a 25 deg cone and an envelope around home lies inside
    the envelope and within the cone (the oracle's joint angles); the actuators' fixed stroke levels either pass
    or are named by refused_poses before anything moves."""
    from guard_oracle import Oracle

    env = Envelope((cx, cy), radius, 0.9, 1.45, max_tilt)
    guard = Guard(kin, GuardLimits(base_joint_half_angle=CONE, platform_joint_half_angle=CONE, envelope=env))
    oracle = Oracle(kin)
    for plan in (campaign.base_joint_poses(guard), campaign.platform_joint_poses(guard),
                 campaign.validation_poses(guard, 8)):
        assert campaign.refused_poses(guard, plan) == []
        assert _inside(env, plan.positions, plan.rotations).all()
        for p, r in zip(plan.positions, plan.rotations, strict=True):
            v = oracle.values(p, r)
            assert v["in_stroke"] and v["base_angle"] <= CONE + 1e-9 and v["platform_angle"] <= CONE + 1e-9
    act = campaign.actuator_poses(guard)
    outside = ~_inside(env, act.positions, act.rotations)
    assert len(campaign.refused_poses(guard, act)) == int(outside.sum())


def test_planned_with_the_default_limits_the_sweeps_leave_the_envelope(kin: Kinematics) -> None:
    """What §1 fixes: a campaign planned with GuardLimits() under a guard that has an envelope plans poses the
    guard refuses (the calibration node did so before it read the guard's limits)."""
    env = Envelope((0.0, 0.0), 0.08, 0.9, 1.45, 0.12)
    guard = Guard(kin, GuardLimits(envelope=env))
    plan = campaign.base_joint_poses(Guard(kin))
    assert not _inside(env, plan.positions, plan.rotations).all()
    assert len(campaign.refused_poses(guard, plan)) == 8  # every translation; the centre passes
    assert all("envelope" in why for why in campaign.refused_poses(guard, plan))

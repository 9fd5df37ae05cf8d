"""The operator console's core: jog paths and profile, signals and CSV, access, the view."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hexapod_ros.core.console.access import AccessPolicy, is_loopback
from hexapod_ros.core.console.jog import JogProfile, jog_poses, jog_samples, resolve_axis
from hexapod_ros.core.console.signals import SIGNALS, SignalRing, SignalStore, to_csv
from hexapod_ros.core.console.view import PlatformView
from hexapod_ros.core.errors import AccessError, ConfigurationError, RequestError
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import rotation_angle_between, tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid

angles = st.floats(-0.3, 0.3)
coords = st.floats(-0.2, 0.2)


def _rot(a: float, b: float, c: float) -> np.ndarray:
    return tt_to_matrix(a, b, c).reshape(3, 3)


@given(angles, angles, angles, coords, coords, coords, st.sampled_from(["rx", "ry", "rz"]),
       st.sampled_from(["base", "work", "tool"]), st.floats(-0.2, 0.2))
def test_a_rotation_jog_turns_about_the_pivot_and_by_its_angle(phi: float, theta: float, sigma: float, tx: float,
                                                               ty: float, tz: float, axis: str, frame: str,
                                                               s: float) -> None:
    p0 = np.array([0.01, -0.02, 1.18])
    r0 = _rot(phi, theta, sigma)
    tool = Rigid(_rot(0.1, 0.05, -0.2), np.array([tx, ty, tz]))
    work = Rigid(_rot(-0.4, 0.1, 0.3), np.array([0.1, 0.0, 0.5]))
    ax = resolve_axis(frame, axis, r0, p0, work, tool)
    pos, rot = jog_poses(ax, p0, r0, np.array([s]))
    # the pivot (TCP) does not move: the plain formula p + R t of the tool frame
    assert np.allclose(pos[0] + rot[0] @ tool.translation, p0 + r0 @ tool.translation, atol=1e-12)
    assert math.isclose(float(rotation_angle_between(r0[None], rot)[0]), abs(s), abs_tol=1e-9)
    # the rotation axis is the frame's axis: R(s) R0^T leaves it fixed
    k = "xyz".index(axis[1])
    expect = {"base": np.eye(3)[k], "work": work.rotation[:, k], "tool": (r0 @ tool.rotation)[:, k]}[frame]
    assert np.allclose((rot[0] @ r0.T) @ expect, expect, atol=1e-12)


@given(angles, angles, angles, st.sampled_from(["x", "y", "z"]), st.sampled_from(["base", "work", "tool"]),
       st.floats(-0.1, 0.1))
def test_a_translation_jog_moves_along_the_frame_axis_without_turning(phi: float, theta: float, sigma: float,
                                                                      axis: str, frame: str, s: float) -> None:
    p0 = np.array([0.0, 0.0, 1.2])
    r0 = _rot(phi, theta, sigma)
    tool = Rigid(_rot(0.0, 0.3, 0.0), np.array([0.0, 0.0, 0.1]))
    work = Rigid(_rot(0.5, 0.0, 0.0), np.zeros(3))
    pos, rot = jog_poses(resolve_axis(frame, axis, r0, p0, work, tool), p0, r0, np.array([s]))
    k = "xyz".index(axis)
    u = {"base": np.eye(3)[k], "work": work.rotation[:, k], "tool": (r0 @ tool.rotation)[:, k]}[frame]
    assert np.allclose(pos[0], p0 + s * u, atol=1e-12)
    assert np.allclose(rot[0], r0)


def test_jog_axes_and_frames_are_checked() -> None:
    with pytest.raises(RequestError, match="frame must be one of"):
        resolve_axis("world", "x", np.eye(3), np.zeros(3), Rigid(), Rigid())
    with pytest.raises(RequestError, match="axis must be one of"):
        resolve_axis("base", "w", np.eye(3), np.zeros(3), Rigid(), Rigid())
    with pytest.raises(RequestError, match="jog distance"):
        jog_samples(0.0, 1e-3)
    s = jog_samples(-0.0105, 1e-3)
    assert s[-1] == -0.0105 and len(s) == 11 and np.all(np.abs(np.diff(np.r_[0.0, s])) <= 1e-3 + 1e-15)


@given(st.floats(0.001, 0.1), st.floats(0.01, 1.0), st.floats(0.0, 0.2), st.integers(1, 400))
def test_the_jog_profile_never_passes_its_limit_nor_its_speed_and_acceleration(speed: float, acc: float, limit: float,
                                                                               release_after: int) -> None:
    prof = JogProfile(speed, acc)
    dt = 0.02
    s = v = 0.0
    for k in range(3000):
        held = k < release_after
        s2, v2 = prof.advance(s, v, dt, limit, held)
        assert 0.0 <= s2 <= limit + 1e-15 and s2 >= s - 1e-15
        assert v2 <= speed + 1e-12
        assert abs(v2 - v) <= acc * dt + 1e-12 or s2 >= limit  # the final stop at the limit may snap to 0
        s, v = s2, v2
        if not held and v == 0.0:
            break
    assert v == 0.0


def test_a_held_step_reaches_its_distance_in_the_closed_form_time() -> None:
    """The discrete profile converges on the trapezoid / triangle of the closed form as the period
    shrinks (it arrives a little early: a period's lag in the deceleration, ending in the snap at the limit)."""
    def duration(prof: JogProfile, d: float, dt: float) -> float:
        s, v, t = 0.0, 0.0, 0.0
        while s < d and t < 100:
            s, v = prof.advance(s, v, dt, d, True)
            t += dt
        assert s == d
        return t

    for speed, acc, d in ((0.01, 0.05, 0.005), (0.01, 0.05, 0.0005), (0.02, 0.1, 0.1)):
        prof = JogProfile(speed, acc)
        exact = prof.step_time(d)
        errors = [abs(duration(prof, d, dt) - exact) for dt in (4e-3, 1e-3, 1e-4)]
        assert errors[2] < 0.03 * exact and errors[2] <= errors[0]


def test_a_signal_ring_keeps_the_newest_samples_in_time_order() -> None:
    ring = SignalRing(2, 50)
    plain: list[tuple[float, list[float]]] = []
    for k in range(137):
        ring.append(0.01 * k, np.array([k, -k]))
        plain.append((0.01 * k, [k, -k]))
    t, v = ring.window(0.5, 1.2)
    kept = [x for x in plain[-50:] if 0.5 <= x[0] <= 1.2]
    assert np.allclose(t, [x[0] for x in kept]) and np.allclose(v, [x[1] for x in kept])
    assert ring.latest() is not None and ring.latest()[0] == pytest.approx(1.36)  # type: ignore[index]


def test_the_csv_of_a_window_reads_back_with_its_units() -> None:
    store = SignalStore(100)
    for k in range(10):
        store.append("leg_lengths", 100.0 + 0.01 * k, np.full(6, 1.397 + 1e-4 * k))
        store.append("platform_pose", 100.0 + 0.05 * k, np.array([0.0, 0.001 * k, 1.177, 0.0, 0.0, 0.0]))
    text = to_csv(store.window(["leg_lengths", "platform_pose"], 100.02, 100.3))
    # one table (issue 25 §4): a time column and one column per quantity with its unit
    rows = list(csv.DictReader(io.StringIO(text)))
    head = text.splitlines()[0].split(",")
    assert head == ["time_s", *[f"leg_lengths.leg_{i}_m" for i in range(1, 7)],
                    "platform_pose.x_m", "platform_pose.y_m", "platform_pose.z_m", "platform_pose.phi_rad",
                    "platform_pose.theta_rad", "platform_pose.sigma_rad"]
    legs = [r for r in rows if r["leg_lengths.leg_1_m"]]
    assert len(legs) == 8 and float(legs[0]["leg_lengths.leg_3_m"]) == pytest.approx(1.3972)
    pose = [r for r in rows if r["platform_pose.y_m"]]
    assert [float(r["time_s"]) for r in pose] == pytest.approx([100.05, 100.1, 100.15, 100.2, 100.25, 100.3])
    assert [float(r["platform_pose.y_m"]) for r in pose] == pytest.approx([0.001 * k for k in range(1, 7)])
    # the stamps both have (100.05, 100.1, ...) are one row with both filled
    both = [r for r in rows if r["leg_lengths.leg_1_m"] and r["platform_pose.x_m"]]
    assert [float(r["time_s"]) for r in both] == pytest.approx([100.05])
    assert len(rows) == len({r["time_s"] for r in rows}) == 8 + 6 - 1
    with pytest.raises(RequestError, match="unknown 'legs'"):
        store.window(["legs"], 0, 1)
    with pytest.raises(RequestError, match="end >= start"):
        store.window(["servo"], 2, 1)
    assert set(SIGNALS) == {"leg_lengths", "tracking_error", "motor_force", "platform_pose", "servo"}


def test_access_needs_a_token_off_loopback_and_read_only_refuses_everything() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost") and is_loopback("127.0.0.2")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.1.2.3") and not is_loopback("::")
    with pytest.raises(ConfigurationError, match="host must be"):
        is_loopback("my host")
    local = AccessPolicy.make("127.0.0.1", "", False)
    local.check_command("enable", None)
    remote = AccessPolicy.make("0.0.0.0", "a-long-enough-token", False)
    with pytest.raises(AccessError, match="needs its token"):
        remote.check_command("enable", None)
    with pytest.raises(AccessError, match="wrong token"):
        remote.check_command("enable", "a-long-enough-tokem")
    remote.check_command("enable", "a-long-enough-token")
    drawn = AccessPolicy.make("0.0.0.0", "", False)
    assert len(drawn.token) >= 20
    with pytest.raises(AccessError, match="read-only"):
        AccessPolicy.make("127.0.0.1", "", True).check_command("jog_step", None)
    with pytest.raises(ConfigurationError, match="at least 12"):
        AccessPolicy.make("0.0.0.0", "short", False)


def test_the_view_places_the_joints_where_the_legs_say(kin: Kinematics) -> None:
    view = PlatformView(kin, lambda x: x)
    p = np.array([0.02, -0.01, 1.25])
    r = _rot(0.3, 0.05, -0.02)
    legs = kin.leg_lengths(p[None], r[None])[0]
    snap = view.snapshot(legs)
    pose = snap["pose"]
    assert isinstance(pose, dict) and np.allclose(pose["position_m"], p, atol=1e-9)
    b = np.array(snap["platform_joints_m"])
    a = np.array(snap["base_joints_m"])
    assert np.allclose(np.linalg.norm(b - a, axis=1), legs, atol=1e-9)  # joint to joint = the leg
    g = kin.geometry
    assert np.allclose(snap["stroke_used"], (legs - g.stroke_min) / (g.stroke_max - g.stroke_min))
    out = view.snapshot(np.full(6, 2.0))  # beyond the stroke: no pose, still the legs
    assert out["pose"] is None and out["legs_m"] == [2.0] * 6

"""Cartesian planner: geometry of each path type, limits on the sampled stream, stops, refusals."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_ros.core.errors import PlanningError
from hexapod_ros.core.model.kinematics import Kinematics
from hexapod_ros.core.model.orientation import rotation_angle_between, tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid, platform_to_tcp, tcp_to_platform
from hexapod_ros.core.motion.trajectory import MotionLimits, PathPlanner, PathType, TimedPath, profile_samples

LIM = MotionLimits()
DT = 0.002


def _independent_peaks(path: TimedPath) -> dict[str, float]:
    """Finite differences of the sampled stream, computed here without the planner's own check."""
    dt = path.dt
    p = path.tcp_position
    v = np.gradient(p, dt, axis=0)
    a = np.diff(p, 2, axis=0) / dt**2
    j = np.diff(p, 3, axis=0) / dt**3
    ang = rotation_angle_between(path.tcp_rotation[:-1], path.tcp_rotation[1:]) / dt
    legs = path.leg_lengths
    lv = np.diff(legs, axis=0) / dt
    la = np.diff(legs, 2, axis=0) / dt**2
    return {"v": float(np.linalg.norm(v, axis=1).max()), "a": float(np.linalg.norm(a, axis=1).max()),
            "j": float(np.linalg.norm(j, axis=1).max()), "w": float(ang.max()),
            "lv": float(np.abs(lv).max()), "la": float(np.abs(la).max())}


def _assert_within(path: TimedPath, lim: MotionLimits, tol: float = 1.01) -> None:
    pk = _independent_peaks(path)
    assert pk["v"] <= lim.linear_velocity * tol, pk
    assert pk["a"] <= lim.linear_acceleration * tol, pk
    assert pk["j"] <= lim.linear_jerk * tol, pk
    assert pk["w"] <= lim.angular_velocity * tol, pk
    assert pk["lv"] <= lim.leg_velocity * tol, pk
    assert pk["la"] <= lim.leg_acceleration * tol, pk


@pytest.fixture(scope="module")
def planner(kin: Kinematics) -> PathPlanner:
    return PathPlanner(kin, DT)


def _waypoints(kin: Kinematics, n: int, seed: int, reach: float = 0.06, tilt_deg: float = 4.0
               ) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = kin.home_position + rng.uniform(-reach, reach, (n, 3))
    r = tt_to_matrix(rng.uniform(-np.pi, np.pi, n), np.radians(rng.uniform(0, tilt_deg, n)),
                     np.radians(rng.uniform(-2, 2, n)))
    return p, r


@pytest.mark.parametrize("ptype", list(PathType))
def test_every_path_type_reaches_its_goal_within_all_limits(planner: PathPlanner, kin: Kinematics,
                                                            ptype: PathType) -> None:
    wp, wr = _waypoints(kin, 4, seed=int(ptype))
    path = planner.plan(ptype, kin.home_position, kin.home_rotation, wp, wr, LIM, blend_radius=0.01)
    assert np.allclose(path.tcp_position[0], kin.home_position, atol=1e-9)
    assert np.linalg.norm(path.tcp_position[-1] - wp[-1]) < 1e-7
    assert float(rotation_angle_between(path.tcp_rotation[-1], wr[-1])) < 1e-7
    _assert_within(path, LIM)
    # starts and ends at rest
    v = np.linalg.norm(np.diff(path.tcp_position, axis=0), axis=1) / DT
    assert v[0] < 1e-3 and v[-1] < 1e-3
    assert path.progress[0] == 0.0 and path.progress[-1] == pytest.approx(1.0)
    assert np.all(np.diff(path.progress) >= -1e-12)


def _distance_to_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    t = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.asarray(np.linalg.norm(x - (a + t[:, None] * (b - a)), axis=1))


def test_linear_segments_are_straight_and_blends_stay_near_the_corner(planner: PathPlanner, kin: Kinematics) -> None:
    p0 = kin.home_position
    corner = p0 + np.array([0.08, 0.0, 0.0])
    end = corner + 0.08 * np.array([np.cos(0.5), np.sin(0.5), 0.0])  # a 29 deg change of direction
    rr = np.stack([kin.home_rotation] * 2)
    sharp = planner.plan(PathType.LINEAR, p0, kin.home_rotation, np.stack([corner, end]), rr, LIM)
    # every sample lies on one of the two lines; the corner is reached, at rest
    d_poly = np.minimum(_distance_to_segment(sharp.tcp_position, p0, corner),
                        _distance_to_segment(sharp.tcp_position, corner, end))
    assert d_poly.max() < 1e-9
    k = int(np.argmin(np.linalg.norm(sharp.tcp_position - corner, axis=1)))
    assert np.linalg.norm(sharp.tcp_position[k] - corner) < 1e-6
    blend = 0.02
    smooth = planner.plan(PathType.LINEAR, p0, kin.home_rotation, np.stack([corner, end]), rr, LIM, blend_radius=blend)
    assert smooth.duration < sharp.duration - 0.2  # look-ahead: the corner is passed at speed
    d = np.linalg.norm(smooth.tcp_position - corner, axis=1)
    k = int(np.argmin(d))
    speed = np.linalg.norm(smooth.tcp_position[k + 1] - smooth.tcp_position[k - 1]) / (2 * DT)
    assert speed > 0.8 * LIM.linear_velocity
    dev = np.minimum(_distance_to_segment(smooth.tcp_position, p0, corner),
                     _distance_to_segment(smooth.tcp_position, corner, end))
    assert dev.max() < blend  # the blend stays near the corner
    assert np.linalg.norm(smooth.tcp_position[-1] - end) < 1e-9
    _assert_within(smooth, LIM)


def test_arc_lies_on_the_circle_through_start_via_end(planner: PathPlanner, kin: Kinematics) -> None:
    p0 = kin.home_position
    via = p0 + np.array([0.05, 0.05, 0.0])
    end = p0 + np.array([0.1, 0.0, 0.02])
    path = planner.plan(PathType.CIRCULAR, p0, kin.home_rotation, np.stack([via, end]),
                        np.stack([kin.home_rotation] * 2), LIM)
    pts = path.tcp_position
    a, b = via - p0, end - p0
    n = np.cross(a, b)
    centre = p0 + (a @ a * np.cross(b, n) + b @ b * np.cross(n, a)) / (2 * n @ n)
    r = np.linalg.norm(pts - centre, axis=1)
    assert np.ptp(r) < 1e-9
    assert np.abs((pts - p0) @ (n / np.linalg.norm(n))).max() < 1e-9  # in the plane of the three points
    assert np.linalg.norm(pts - via, axis=1).min() < 1e-4  # passes through the via point (sampled)


def test_spline_passes_through_every_waypoint(planner: PathPlanner, kin: Kinematics) -> None:
    wp, wr = _waypoints(kin, 5, seed=11)
    path = planner.plan(PathType.SPLINE, kin.home_position, kin.home_rotation, wp, wr, LIM)
    for p in wp:
        assert np.linalg.norm(path.tcp_position - p, axis=1).min() < 1e-4


def test_point_to_point_moves_legs_on_a_straight_line(planner: PathPlanner, kin: Kinematics) -> None:
    wp, wr = _waypoints(kin, 1, seed=5)
    path = planner.plan(PathType.POINT_TO_POINT, kin.home_position, kin.home_rotation, wp, wr, LIM)
    legs = path.leg_lengths
    d = legs[-1] - legs[0]
    frac = (legs - legs[0]) @ d / (d @ d)
    assert np.abs(legs - (legs[0] + frac[:, None] * d)).max() < 1e-9
    _assert_within(path, LIM)


def test_rotation_about_the_pivot_keeps_the_tcp_still(kin: Kinematics) -> None:
    tool = Rigid(np.eye(3), np.array([0.0, 0.0, 0.3]))
    planner = PathPlanner(kin, DT, tool)
    tcp_p, tcp_r = platform_to_tcp(kin.home_position[None], kin.home_rotation[None], tool)
    target_r = tt_to_matrix(0.3, np.radians(5.0), 0.0)
    path = planner.plan(PathType.LINEAR, tcp_p[0], tcp_r[0], tcp_p, target_r, LIM)
    assert np.abs(path.tcp_position - tcp_p[0]).max() < 1e-9
    # the platform origin swings on a sphere about the pivot
    arm = np.linalg.norm(path.platform_position - tcp_p[0], axis=1)
    assert np.ptp(arm) < 1e-9 and np.ptp(path.platform_position[:, 0]) > 0.01
    pp, pr = tcp_to_platform(path.tcp_position, path.tcp_rotation, tool)
    assert np.allclose(pp, path.platform_position) and np.allclose(pr, path.platform_rotation)


def test_stop_decelerates_on_the_path_within_limits(planner: PathPlanner, kin: Kinematics) -> None:
    end = kin.home_position + np.array([0.1, 0.0, 0.0])
    path = planner.plan(PathType.LINEAR, kin.home_position, kin.home_rotation, end[None], kin.home_rotation[None], LIM)
    t_cancel = 0.5 * path.duration
    stop = planner.stop_from(path, t_cancel)
    assert stop.tcp_position[0] == pytest.approx(path.tcp_position[round(t_cancel / DT)], abs=1e-6)
    # stays on the straight line, comes to rest before the goal, within the limits
    assert np.abs(stop.tcp_position[:, 1:] - kin.home_position[1:]).max() < 1e-9
    v = np.linalg.norm(np.diff(stop.tcp_position, axis=0), axis=1) / DT
    assert v[-1] < 1e-4 and stop.tcp_position[-1, 0] < end[0]
    assert np.all(np.diff(v) <= 1e-9)  # monotonic deceleration
    _assert_within(stop, LIM)


def test_profile_samples_match_ruckig() -> None:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.1], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.2], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5], [1.0], [4.0]
    traj = ruckig.Trajectory(1)
    otg.calculate(inp, traj)
    t = np.linspace(0, traj.duration, 97)
    p, v, a, _ = profile_samples(traj, t)
    ref = np.array([[x[0] for x in traj.at_time(float(tt))] for tt in t])
    assert np.allclose(p, ref[:, 0], atol=1e-12) and np.allclose(v, ref[:, 1], atol=1e-12)
    assert np.allclose(a, ref[:, 2], atol=1e-12)


@settings(max_examples=40)
@given(st.integers(0, 10_000), st.sampled_from([PathType.LINEAR, PathType.SPLINE]), st.floats(0.0, 0.02))
def test_random_paths_hold_their_limits(kin: Kinematics, seed: int, ptype: PathType, blend: float) -> None:
    planner = PathPlanner(kin, DT)
    wp, wr = _waypoints(kin, 3, seed, reach=0.04, tilt_deg=3.0)
    path = planner.plan(ptype, kin.home_position, kin.home_rotation, wp, wr, LIM, blend_radius=blend)
    assert np.linalg.norm(path.tcp_position[-1] - wp[-1]) < 1e-7
    _assert_within(path, LIM, tol=1.02)


@pytest.mark.parametrize(("change", "needle"), [
    (lambda w: (w[0] * np.nan, w[1]), "finite"),
    (lambda w: (w[0][:0], w[1][:0]), "at least one waypoint"),
    (lambda w: (np.stack([w[2]] * 2), np.stack([w[3]] * 2)), "zero-length"),
])
def test_bad_waypoints_are_refused_with_the_reason(planner: PathPlanner, kin: Kinematics, change, needle) -> None:  # type: ignore[no-untyped-def]
    wp, wr = _waypoints(kin, 2, seed=3)
    p, r = change((wp, wr, kin.home_position, kin.home_rotation))
    with pytest.raises(PlanningError, match=needle):
        planner.plan(PathType.LINEAR, kin.home_position, kin.home_rotation, p, r, LIM)


def test_bad_limits_and_arcs_are_refused(planner: PathPlanner, kin: Kinematics) -> None:
    with pytest.raises(PlanningError, match="linear_velocity"):
        MotionLimits(linear_velocity=-1.0)
    with pytest.raises(PlanningError, match="linear_jerk"):
        MotionLimits(linear_jerk=float("nan"))
    p0 = kin.home_position
    rr = np.stack([kin.home_rotation] * 2)
    with pytest.raises(PlanningError, match="collinear"):
        line = np.stack([p0 + np.array([0.01, 0, 0]), p0 + np.array([0.02, 0, 0])])
        planner.plan(PathType.CIRCULAR, p0, kin.home_rotation, line, rr, LIM)
    with pytest.raises(PlanningError, match="pairs"):
        planner.plan(PathType.CIRCULAR, p0, kin.home_rotation, (p0 + np.array([0.01, 0, 0]))[None], rr[:1], LIM)
    with pytest.raises(PlanningError, match="blend_radius"):
        planner.plan(PathType.LINEAR, p0, kin.home_rotation, (p0 + np.array([0.01, 0, 0]))[None], rr[:1], LIM, blend_radius=-1)


@given(st.floats(0.0, 20.0, allow_nan=False), st.sampled_from([0.001, 0.002, 0.005, 0.01]))
def test_sample_times_increase_strictly_and_end_on_the_duration(duration: float, dt: float) -> None:
    """What the driver requires of every segment: strictly increasing times, no gap above dt. The
    oracle is a plain loop over the grid."""
    from hexapod_ros.core.motion.trajectory import sample_times

    t = sample_times(duration, dt)
    assert t[0] == 0.0 and t[-1] == duration
    assert np.all(np.diff(t) > 0) and np.all(np.diff(t) <= dt * (1 + 1e-9))
    expected = [0.0]  # the grid points before the end (a point within 1e-6 dt of it is the end), then the end
    k = 1
    while k * dt < duration - 1e-6 * dt:
        expected.append(k * dt)
        k += 1
    if duration > 0:
        expected.append(duration)
    assert len(t) == len(expected) and np.allclose(t, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("dz_mm", [1.0, 5.0, 7.0, 10.0, 14.0, 20.0, 28.0])
def test_short_moves_have_strictly_increasing_sample_times(planner: PathPlanner, kin: Kinematics, dz_mm: float) -> None:
    """A 20 mm move of 0.700 s once gave 72 samples with the last two equal, and the driver refused it."""
    p = kin.home_position + np.array([0.0, 0.0, dz_mm * 1e-3])
    for ptype in (PathType.LINEAR, PathType.POINT_TO_POINT):
        path = planner.plan(ptype, kin.home_position, kin.home_rotation, p[None], kin.home_rotation[None], LIM)
        assert np.all(np.diff(path.times) > 0), (ptype, path.times[-3:])
        assert path.times[-1] == pytest.approx(path.duration)


def test_a_duration_on_the_grid_gives_no_duplicate_end() -> None:
    """Durations that are a whole number of periods as floats compute them (k * dt): the old
    sampling took ceil(k * dt / dt) = k + 1 for some k and repeated the end sample."""
    from hexapod_ros.core.motion.trajectory import sample_times

    for dt in (0.01, 0.002, 0.001):
        for k in range(1, 3000):
            t = sample_times(k * dt, dt)
            assert t.size == k + 1 and np.all(np.diff(t) > 0), (dt, k, t[-3:])


def test_a_path_has_no_length_only_when_every_waypoint_is_the_start(kin: Kinematics) -> None:
    """Issue 36 §2: the zero-length test the planner node answers at once (a goal already reached), both sides of
    its threshold, in position and in orientation; the planner itself refuses such a path with the reason."""
    from hexapod_ros.core.motion.trajectory import ZERO_LENGTH, is_zero_length, path_points

    p0, r0 = kin.home_position, kin.home_rotation
    same = path_points(p0, r0, np.stack([p0, p0]), np.stack([r0, r0]))
    assert same.shape == (3, 6) and np.abs(same[1:] - same[0]).max() == 0.0 and is_zero_length(same)
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = 0.5 * ZERO_LENGTH
        assert is_zero_length(path_points(p0, r0, (p0 + d)[None], r0[None]))
        d[axis] = 2.0 * ZERO_LENGTH
        assert not is_zero_length(path_points(p0, r0, (p0 + d)[None], r0[None]))
        turn = tt_to_matrix(np.array([0.0]), np.array([2.0 * ZERO_LENGTH]), np.array([0.0]))[0] @ r0
        assert not is_zero_length(path_points(p0, r0, p0[None], turn[None]))  # a rotation alone is a path
    # a path that comes back to the start is no zero-length path: it moves in between
    away = p0 + np.array([0.01, 0.0, 0.0])
    assert not is_zero_length(path_points(p0, r0, np.stack([away, p0]), np.stack([r0, r0])))
    with pytest.raises(PlanningError, match="zero-length"):
        PathPlanner(kin, DT).plan(PathType.LINEAR, p0, r0, p0[None], r0[None], LIM)

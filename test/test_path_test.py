"""The ISO 9283 path test's analysis (core.performance.path_test) on hand-made recordings whose answers
are known by construction: a straight path run with a known constant offset, a known per-cycle spread
and a known speed error; a corner cut at a known distance with a known overshoot; the same motion seen
through one reflector or a six-degree-of-freedom target; a recording cut short.

The oracles are the construction itself (offsets, speeds), not the formulas of the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import rz_ry_rx
from hexapod_ros.core.calibration.data import EventRecord, PointRecord, assemble_campaign
from hexapod_ros.core.errors import CalibrationError
from hexapod_ros.core.model.calibrated_model import ActuatorCorrection, CalibratedModel
from hexapod_ros.core.model.geometry import HexapodGeometry
from hexapod_ros.core.model.orientation import tt_to_matrix
from hexapod_ros.core.model.rigid import Rigid
from hexapod_ros.core.performance.path_test import (
    LABEL,
    PATHS,
    iso_test_paths,
    path_spec,
    path_speeds,
    path_test_characteristics,
)
from hexapod_ros.core.performance.pose_test import IsoTestCube

REFL = np.array([[0.30, 0.05, 0.02], [-0.12, 0.28, 0.02], [-0.15, -0.26, 0.03]])  # platform frame, m
RATE = 100.0  # Hz, the tracker's continuous rate
ROT = tt_to_matrix(0.4, 0.02, 0.01).reshape(3, 3)  # a commanded orientation that is not the identity


def _model(nominal: HexapodGeometry, frame: Rigid | None = None) -> CalibratedModel:
    return CalibratedModel(nominal, ActuatorCorrection.none(), frame or Rigid(), REFL.copy())


def _events(label: str, start: np.ndarray, waypoints: np.ndarray, t0: float, t1: float) -> list[EventRecord]:
    ev = [EventRecord(t0, "path_test", "path_started", 1, label, start, ROT, np.zeros(6))]
    ev += [EventRecord(t0 + 1e-4 * (k + 1), "path_test", "path_waypoint", 1, label, w, ROT, np.zeros(6))
           for k, w in enumerate(waypoints)]
    return [*ev, EventRecord(t1, "path_test", "path_done", 1, label, waypoints[-1], ROT, np.zeros(6))]


def _samples(times: np.ndarray, tcp: np.ndarray, names: tuple[str, ...], frame: Rigid, rng: np.random.Generator,
             noise: float, rot: np.ndarray = ROT) -> list[PointRecord]:
    """The tracker's continuous samples of the reflectors on a platform at tcp (M, 3) with rotation rot, in
    the nest frame (the model's base frame maps it to its base frame)."""
    inv = frame.inverse()
    out = []
    for t, p in zip(times, tcp, strict=True):
        for j, name in enumerate(names):
            x = p + rot @ REFL[j] + rng.normal(0.0, noise, 3)
            out.append(PointRecord(float(t), name, inv.apply(x[None])[0], np.eye(3) * noise**2, "continuous"))
    return out


def _line_run(a: np.ndarray, b: np.ndarray, speed: float, offset: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and TCP positions at RATE: 0.3 s at rest at a + offset, a -> b at `speed` (m/s), 0.3 s at rest."""
    length = float(np.linalg.norm(b - a))
    dur = length / speed
    t = t0 + np.arange(0.0, dur + 0.6, 1.0 / RATE)
    s = np.clip((t - t0 - 0.3) / dur, 0.0, 1.0)[:, None]
    return t, a + s * (b - a) + offset


def _abc(r: np.ndarray) -> np.ndarray:
    """The standard's a, b, c (rad) of R = Rz(c) Ry(b) Rx(a), written out."""
    return np.array([math.atan2(r[2, 1], r[2, 2]), -math.asin(r[2, 0]), math.atan2(r[1, 0], r[0, 0])])



@pytest.mark.parametrize("six_dof", [True, False])
def test_a_straight_path_gives_its_offset_spread_and_speed_error(nominal: HexapodGeometry, six_dof: bool) -> None:
    rng = np.random.default_rng(3)
    frame = Rigid(tt_to_matrix(0.3, 0.01, -0.2).reshape(3, 3), np.array([0.2, -0.1, 0.05]))
    a, b = np.array([0.12, 0.12, 1.05]), np.array([-0.12, -0.12, 1.30])
    t_hat = (b - a) / np.linalg.norm(b - a)
    n_hat = np.cross(t_hat, [0.0, 0.0, 1.0])
    n_hat /= np.linalg.norm(n_hat)
    d = np.array([0.05e-3, -0.03e-3, 0.02e-3])  # the constant error of every cycle
    d_perp = d - (d @ t_hat) * t_hat
    eps = 0.01e-3  # each cycle off by +-eps across the path, alternately
    v_c, v_true = 0.15, 0.153  # commanded and true speed: AV = +2 %
    events, points = [], []
    names = ("platform_reflector_1", "platform_reflector_2", "platform_reflector_3") if six_dof \
        else ("platform_reflector_1",)
    t0 = 100.0
    cycles = 4
    for c in range(1, cycles + 1):
        off = d + (eps if c % 2 else -eps) * n_hat
        t, tcp = _line_run(a, b, v_true, off, t0)
        label = f"linear 100% cycle {c} at {v_c * 1e3:g} mm/s"
        assert LABEL.match(label)
        events += _events(label, a, b[None], t[0] - 0.01, t[-1] + 0.01)
        # the 6-DoF target also sees the orientation: the standard's c (about z) off by a constant 0.01 deg,
        # and a (about x) by +-0.002 deg, alternately, from ROT's own a, b, c (R = Rz(c) Ry(b) Rx(a))
        rot = rz_ry_rx(*_abc(ROT) + np.radians([0.002 if c % 2 else -0.002, 0.0, 0.01])) if six_dof else ROT
        points += _samples(t, tcp, names, frame, rng, 0.05e-6, rot)  # the tracker at 0.05 um: the construction shows
        t0 = t[-1] + 5.0
    data = assemble_campaign(events, points, "hand-made")
    assert data.poses == [] and len(data.continuous) == len(points)  # continuous samples are no pose's
    res = path_test_characteristics(data, _model(nominal, frame))
    row = res.rows[("linear", 100.0)]
    assert row["cycles"] == cycles
    assert row["at_mm"] == pytest.approx(np.linalg.norm(d_perp) * 1e3, abs=3e-4)  # the offset across the path
    assert row["rt_mm"] == pytest.approx(eps * 1e3, abs=5e-4)  # l_j = eps for every cycle, S_l = 0
    # every point is accounted for: used, or left out with a warning that says where and why
    assert row["points_used"] + sum(row["points_left_out"].values()) == row["points_total"] >= 100
    assert bool(row["points_left_out"]) == any("commanded points" in w for w in res.warnings), res.warnings
    assert row["av_percent"] == pytest.approx(2.0, abs=0.05)
    assert abs(row["rv_percent"]) < 0.05 and row["fv_mm_s"] < 0.2
    assert res.measured_point.startswith("TCP") == six_dof
    if six_dof:  # AT_c the constant 0.01 deg, RT_a 3 S of +-0.002 deg over 4 cycles (S = 0.002 sqrt(4/3))
        assert row["at_abc_deg"] == pytest.approx([0.0, 0.0, 0.01], abs=2e-5)
        assert row["rt_abc_deg"][0] == pytest.approx(3 * 0.002 * math.sqrt(4 / 3), rel=0.02)
    else:
        assert "at_abc_deg" not in row  # one reflector does not measure orientation


def test_a_corner_gives_its_cut_and_its_overshoot(nominal: HexapodGeometry) -> None:
    """The attained path cuts the corner (a quarter circle of radius rho from the incoming to the
    outgoing line: its least distance to the corner is rho (sqrt 2 - 1)) on one cycle, and on another
    runs past the corner by delta in the incoming direction before turning back (CO = delta)."""
    p5, p2, p3 = np.array([-0.15, -0.15, 1.05]), np.array([0.15, 0.15, 1.05]), np.array([0.15, 0.15, 1.30])
    u_in = (p2 - p5) / np.linalg.norm(p2 - p5)
    ez = np.array([0.0, 0.0, 1.0])
    rho, delta = 2e-3, 0.3e-3
    # cycle 1: straight in, quarter circle of radius rho tangent to both lines, straight up
    centre = p2 - rho * u_in + rho * ez
    ang = np.linspace(0.0, np.pi / 2, 51)  # 45 deg sampled: the point nearest the corner
    arc = centre + rho * (np.sin(ang)[:, None] * u_in - np.cos(ang)[:, None] * ez)
    run1 = np.vstack([p5 + np.linspace(0, 1, 200)[:-1, None] * (arc[0] - p5), arc,
                      arc[-1] + np.linspace(0, 1, 120)[1:, None] * (p3 - arc[-1])])
    # cycle 2: through the corner, up with a bump of delta beyond the outgoing line, then back onto it
    up = np.linspace(0.0, 1.0, 200)[:, None]
    bump = delta * np.sin(np.clip(up * 10, 0, 1) * np.pi)  # out and back within the first tenth
    run2 = np.vstack([p5 + np.linspace(0, 1, 200)[:-1, None] * (p2 - p5), p2 + up * (p3 - p2) + bump * u_in])
    assert np.linalg.norm(arc - p2, axis=1).min() == pytest.approx(rho * (math.sqrt(2) - 1), rel=1e-3)
    events, points = [], []
    rng = np.random.default_rng(1)
    t0 = 10.0
    for c, run in enumerate((run1, run2), start=1):
        t = t0 + np.arange(len(run)) / RATE
        label = f"corner 50% cycle {c} at 75 mm/s"
        events += _events(label, p5, np.array([p2, p3]), t[0] - 0.01, t[-1] + 0.01)
        points += _samples(t, run, ("platform_reflector_1", "platform_reflector_2", "platform_reflector_3"), Rigid(),
                           rng, 0.0)
        t0 = t[-1] + 3.0
    res = path_test_characteristics(assemble_campaign(events, points), _model(nominal))
    row = res.rows[("corner", 50.0)]
    assert row["cr_mm"] == pytest.approx(rho * (math.sqrt(2) - 1) * 1e3, rel=0.02)  # the worse cycle: the cut
    assert row["co_mm"] == pytest.approx(delta * 1e3, rel=0.02)  # the worse cycle: the bump
    assert "at_mm" in row and "av_percent" not in row  # velocity characteristics are the linear path's


def test_a_cut_recording_keeps_the_complete_traversals_and_says_what_it_left(nominal: HexapodGeometry) -> None:
    a, b = np.array([0.1, 0.0, 1.1]), np.array([-0.1, 0.0, 1.2])
    events, points = [], []
    rng = np.random.default_rng(2)
    t0 = 0.0
    for c in (1, 2, 3):
        t, tcp = _line_run(a, b, 0.015, np.zeros(3), t0)
        label = f"linear 10% cycle {c} at 15 mm/s"
        ev = _events(label, a, b[None], t[0] - 0.01, t[-1] + 0.01)
        events += ev if c < 3 else ev[:-1]  # the third never ends: the bag was cut
        points += _samples(t if c < 3 else t[: len(t) // 2], tcp if c < 3 else tcp[: len(t) // 2],
                           ("platform_reflector_1",), Rigid(), rng, 1e-6)
        t0 = t[-1] + 2.0
    res = path_test_characteristics(assemble_campaign(events, points), _model(nominal))
    assert res.rows[("linear", 10.0)]["cycles"] == 2
    assert any("cycle 3" in w and "cut short" in w for w in res.warnings)
    with pytest.raises(CalibrationError, match="no complete traversal"):
        path_test_characteristics(assemble_campaign(events[:2], points), _model(nominal))


def test_the_test_paths_lie_in_the_cubes_diagonal_plane() -> None:
    c = np.array([0.0, 0.0, 1.18])
    side = 0.3
    h = 0.8 * side / 2
    pos = c + np.array([[0, 0, 0], [h, h, -h], [h, h, h], [-h, -h, h], [-h, -h, -h]])
    paths = {p.name: p for p in iso_test_paths(IsoTestCube(c, side, pos), PATHS)}
    normal = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)  # the plane through the vertical edges' diagonal
    for spec in paths.values():
        assert np.abs((spec.commanded - c) @ normal).max() < 1e-12
        assert np.allclose(np.linalg.norm(spec.tangents, axis=1), 1.0)
    assert paths["linear"].length == pytest.approx(np.linalg.norm(pos[3] - pos[1]))
    circ = paths["circle"]
    assert np.allclose(np.linalg.norm(circ.commanded - c, axis=1), 0.4 * side)
    assert circ.length == pytest.approx(2 * math.pi * 0.4 * side, rel=1e-3)
    assert paths["corner"].corner is not None and np.allclose(paths["corner"].corner[1], pos[1])
    # a circle rebuilt from its recorded waypoints is the same circle
    again = path_spec("circle", circ.start, circ.waypoints)
    assert np.allclose(again.commanded, circ.commanded)


def test_path_speeds_of_uniform_motion() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    x = np.outer(t, [0.03, 0.04, 0.0])  # 50 mm/s
    ts, v = path_speeds(t, x)
    assert len(ts) > 150 and np.allclose(v, 0.05)


def test_pose_stabilisation_and_overshoot_of_a_damped_approach(nominal: HexapodGeometry) -> None:
    """A pose-test approach followed in continuous mode: the platform arrives along x and rings about the
    attained pose (a damped oscillation of 0.3 mm, 2 Hz, 0.15 s time constant). The stabilisation time,
    the time after the 'attained pose' signal and the overshoot (past the pose, along the direction of
    entry) are computed here by a plain loop over the samples, from the definitions."""
    from hexapod_ros.core.performance.pose_test import stabilisation_characteristics

    rate, band = 50.0, 0.1e-3
    final = np.array([0.05, -0.02, 1.15])
    t = np.arange(0.0, 3.0, 1.0 / rate)
    t_arrive = 1.0  # the motion reaches the pose (the planner's signal) here, then rings
    x = np.where(t < t_arrive, -5e-3 * (1.0 - t / t_arrive),
                 0.3e-3 * np.exp(-(t - t_arrive) / 0.15) * np.cos(2 * np.pi * 2.0 * (t - t_arrive)))
    tcp = final + np.outer(x, [1.0, 0.0, 0.0])
    t0 = 50.0
    label = "P3 cycle 1"
    events = [EventRecord(t0 - 0.01, "pose_test", "approach_started", 1, label, final, ROT, np.zeros(6)),
              EventRecord(t0 + t_arrive, "pose_test", "pose_reached", 1, label, final, ROT, np.zeros(6)),
              EventRecord(t0 + t[-1] + 0.01, "pose_test", "measured", 1, f"{label}: 3 targets", final, ROT,
                          np.zeros(6))]
    points = _samples(t0 + t, tcp, ("platform_reflector_1", "platform_reflector_2", "platform_reflector_3"), Rigid(),
                      np.random.default_rng(0), 0.0)
    res = stabilisation_characteristics(assemble_campaign(events, points), _model(nominal), band)
    row = res["poses"]["P3"]
    # the oracle: a plain loop; the attained pose is the mean of the last 10 samples (the ringing has died)
    att = tcp[-10:].mean(axis=0)
    d = [float(np.linalg.norm(p - att)) for p in tcp]
    first = next(k for k in range(len(d)) if d[k] <= band)
    last_out = max([k for k in range(first, len(d)) if d[k] > band], default=first - 1)
    settle = last_out + 1
    assert row["approaches"] == 1 and row["never_settled"] == 0
    assert row["stabilisation_s_max"] == pytest.approx(t[settle] - t[first], abs=1e-9)
    assert row["after_signal_s_max"] == pytest.approx(t[settle] - t_arrive, abs=1e-6)
    # past the pose along the entry direction (+x here): the largest x beyond the attained pose after the entry
    assert row["overshoot_mm_max"] == pytest.approx(max(tcp[first:, 0] - att[0]) * 1e3, rel=1e-6)
    assert 0.2 < row["overshoot_mm_max"] < 0.31 and row["stabilisation_s_max"] > 0.1

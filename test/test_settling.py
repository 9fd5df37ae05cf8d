"""Friction-dependent settling of the simulated legs (as-built `settling`, issue 16).

Each rod is the leg's share of the platform on the leg's axial spring, with structural damping and the
Coulomb friction of its guide (core.kernels.rod_settle). Oracles written here from the mechanics, not
from the code under test:

- a free oscillator with Coulomb friction and no damping (the textbook closed form): it rings at
  omega, each half cycle loses 2 F / k of amplitude, and it sticks at the first turning point within
  F / k of its rest length;
- a viscously damped one: its turning points decay by exp(-zeta pi / sqrt(1 - zeta^2)) a half cycle;
- an approach that ends with a jerk: with friction the ring dies in (A0 - band) / (4 F / k) cycles,
  sooner the larger the friction (the ISO 9283 stabilisation time measures it), and the rod rests
  within F / k of where its nut stopped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import ruckig
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import CONFIG
from hexapod_ros.core.errors import GeometryError
from hexapod_ros.core.model.as_built import ActuatorErrors, load_as_built
from hexapod_ros.core.performance.iso9283 import stabilisation
from hexapod_ros.core.sim.actuator import ActuatorBank, ActuatorParams

LEG_MASS = 2500.0 / 6.0  # kg: the default platform's share per leg
DT = 0.001


def _bank(frequency: float, zeta: float, friction: float, play: float = 0.0, start: float = 1.3) -> ActuatorBank:
    rows = np.vstack([np.full(6, 2 * np.pi * frequency), np.full(6, zeta), np.full(6, friction / LEG_MASS)])
    return ActuatorBank(ActuatorParams(encoder_noise=0.0), ActuatorErrors(np.zeros(6), np.zeros(6)), np.full(6, 1.0),
                        np.full(6, 2.0), np.full(6, start), DT, lost_motion=np.full(6, play), settling=rows)


def _free_decay(bank: ActuatorBank, a0: float, seconds: float) -> np.ndarray:
    """The rods released from rest a0 from their rest lengths, brakes holding the nuts: (n,) leg 1's
    rod minus its rest length."""
    bank.rod_state[0] = bank.rod_state[2] + a0
    bank.rod_state[1] = 0.0
    out = []
    for _ in range(round(seconds / DT)):
        bank.step(bank.x, np.zeros(6), np.zeros(6), np.zeros(6), False)
        out.append(bank.rod_state[0, 0] - bank.rod_state[2, 0])
    return np.asarray(out)


def _turning_indices(e: np.ndarray) -> np.ndarray:
    """Indices where e's slope changes sign or stops (the ring's turning points), in order."""
    d = np.diff(e)
    return np.array([k for k in range(1, len(d)) if d[k - 1] * d[k] < 0 or (d[k - 1] != 0 and d[k] == 0)])


def _turning_points(e: np.ndarray) -> np.ndarray:
    return e[_turning_indices(e)]


def test_coulomb_friction_rings_down_linearly_and_sticks_within_its_band() -> None:
    f, friction, a0 = 6.0, 40.0, 0.5e-3
    k = LEG_MASS * (2 * np.pi * f) ** 2
    delta = friction / k  # 23 um
    e = _free_decay(_bank(f, 0.0, friction), a0, 2.0)
    peaks = _turning_points(e)
    # closed form: |turning point n| = a0 - 2 n delta, alternating sign; it moves on from each one
    # outside the band and sticks at the first one inside it
    n_expected = int(np.ceil((a0 - delta) / (2 * delta)))
    expected = np.array([(-1) ** n * (a0 - 2 * n * delta) for n in range(1, n_expected + 1)])
    assert len(peaks) >= n_expected
    assert np.allclose(peaks[:n_expected], expected, atol=0.5e-6), (peaks[:n_expected] * 1e6, expected * 1e6)
    # it sticks at the first turning point within the band and stays there
    assert abs(e[-1]) <= delta + 1e-9 and np.all(e[-100:] == e[-1])
    assert abs(e[-1] - expected[-1]) < 0.5e-6
    # it rings at the mode's frequency (friction does not change it): half cycles of pi / omega
    half = np.diff(np.concatenate([[-1], _turning_indices(e)[:n_expected]])) * DT
    assert np.allclose(half, 0.5 / f, atol=1.5 * DT), half


def test_structural_damping_decays_exponentially_without_friction() -> None:
    f, zeta, a0 = 8.0, 0.03, 0.3e-3
    e = _free_decay(_bank(f, zeta, 0.0), a0, 1.5)
    peaks = np.abs(_turning_points(e))[:8]
    ratio = peaks[1:] / peaks[:-1]
    assert np.allclose(ratio, np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rtol=0.01), ratio


@settings(max_examples=15, deadline=None)
@given(st.floats(2.0, 60.0), st.floats(0.0, 0.3), st.floats(0.0, 300.0), st.floats(0.0, 0.05e-3),
       st.floats(-0.02, 0.02))
def test_the_compiled_rods_are_their_numpy_twin(frequency: float, zeta: float, friction: float, play: float,
                                                 dist: float) -> None:
    a, b = _bank(frequency, zeta, friction, play), _bank(frequency, zeta, friction, play)
    x_d = 1.3 + dist * np.minimum(np.arange(400) / 200.0, 1.0)
    v_d = np.gradient(x_d, DT)
    for k in range(400):
        args = (np.full(6, x_d[k]), np.full(6, v_d[k]), np.zeros(6), np.zeros(6), k < 300)
        a.step(*args)
        b.step_reference(*args)
    assert np.allclose(a.rod_state, b.rod_state, atol=1e-12, rtol=0), (a.rod_state - b.rod_state)


def _approach(frequency: float, zeta: float, friction: float, v: float, a: float, j: float, dist: float = 0.05,
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """A leg move of dist at v, a, j (ruckig, as the planner's point-to-point); (times (n,), rod (n,),
    end of the profile)."""
    bank = _bank(frequency, zeta, friction)
    otg, inp, traj = ruckig.Ruckig(1), ruckig.InputParameter(1), ruckig.Trajectory(1)
    inp.current_position, inp.target_position = [1.3], [1.3 + dist]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    otg.calculate(inp, traj)
    n = int((traj.duration + 1.0) / DT)
    t = np.arange(n) * DT
    rod = np.empty(n)
    for k in range(n):
        p, vel, acc = traj.at_time(min(t[k], traj.duration))
        bank.step(np.full(6, p[0]), np.full(6, vel[0]), np.full(6, acc[0]), np.zeros(6), True)
        rod[k] = bank.rod[0]
    return t, rod, traj.duration


def _stabilisation_closed_form(a0: float, delta: float, band: float, omega: float) -> float:
    """ISO 9283's stabilisation time (first entry into the band until it stays) of a Coulomb-damped
    oscillator released at a0 > band from rest: half cycle n runs from turning point a_n = a0 - 2 n delta
    about the friction's equilibrium -/+ delta as e = +-(delta + (a_n - delta) cos(omega tau)); the
    motion enters the band in the first half cycle and leaves it for the last time in the half cycle
    that starts from the last turning point outside it."""
    first = np.arccos((band - delta) / (a0 - delta)) / omega
    n = int(np.ceil((a0 - band) / (2 * delta))) - 1  # the last turning point outside the band
    a_n = a0 - 2 * n * delta
    last = n * np.pi / omega + np.arccos((band - delta) / (a_n - delta)) / omega
    return float(last - first)


def test_stabilisation_time_falls_with_friction() -> None:
    """The ring left by an approach dies by 4 F / k a cycle with the guide's friction F: ISO 9283's
    stabilisation time (band 0.1 mm) of a 1 mm ring on a 6 Hz mode falls as F grows, as the closed form
    gives it, and the rod then rests within F / k of its nut. Without friction, 1 % of structural
    damping alone takes far longer."""
    f, band, a0 = 6.0, 0.1e-3, 1e-3
    omega = 2 * np.pi * f
    k = LEG_MASS * omega**2
    times = {}
    for friction in (20.0, 40.0, 80.0):
        e = _free_decay(_bank(f, 0.0, friction), a0, 3.0)
        t = np.arange(1, len(e) + 1) * DT
        st_ = stabilisation(t, np.column_stack([e, 0 * e, 0 * e]), band, attained=np.zeros(3))
        expected = _stabilisation_closed_form(a0, friction / k, band, omega)
        assert abs(st_.time - expected) < 4 * DT, (friction, st_.time, expected)  # 1 ms samples at both ends
        assert st_.overshoot == pytest.approx(a0 - 2 * friction / k, abs=1e-6)  # the first swing past rest
        times[friction] = st_.time
    assert times[20.0] > times[40.0] > times[80.0] > 0.1
    e = _free_decay(_bank(f, 0.01, 0.0), a0, 3.0)
    t = np.arange(1, len(e) + 1) * DT
    damped = stabilisation(t, np.column_stack([e, 0 * e, 0 * e]), band, attained=np.zeros(3)).time
    assert np.isnan(damped) or damped > 2 * times[20.0]  # ln(10) / (zeta omega) = 6 s


def test_a_hard_approach_rings_and_the_planners_profile_does_not() -> None:
    """A 6 Hz mode after a 50 mm move at 0.2 m/s, 2 m/s^2, 200 m/s^3 rings by millimetres (about twice
    the quasi-static a / omega^2 = 1.4 mm). The default machine (as_built_sim.yaml: 25 Hz, 3 %, 10 N)
    after the planner's point-to-point profile (0.1 m/s, 0.5 m/s^2, 5 m/s^3, config/cell.yaml) stays
    within a few micrometres: below what the tracker resolves."""
    t, rod, t_end = _approach(6.0, 0.01, 20.0, 0.2, 2.0, 200.0)
    ring = np.abs(rod[t >= t_end] - 1.35).max()
    assert ring > 0.5 * 2.0 / (2 * np.pi * 6.0) ** 2
    cell = load_as_built(CONFIG / "as_built_sim.yaml")
    s = cell.settling
    assert s is not None
    t, rod, t_end = _approach(float(s.frequency[0]), float(s.damping_ratio[0]), float(s.guide_friction[0]),
                              0.1, 0.5, 5.0)
    after = np.abs(rod[t >= t_end] - 1.35)
    assert after.max() < 5e-6 and after[-1] <= s.friction_band[0] + 1e-9, after.max()


def test_settling_keys_are_checked(tmp_path: Path) -> None:
    text = (CONFIG / "as_built_sim.yaml").read_text()
    start = text.index("settling:")
    end = text.index("\n", text.index("guide_friction_n", start))
    bad = tmp_path / "bad.yaml"
    for replacement, match in (
            ("settling: {frequency_hz: 0.1, damping_ratio: 0.02, guide_friction_n: 20}", r"settling\.frequency_hz"),
            ("settling: {frequency_hz: 20, damping_ratio: -1, guide_friction_n: 20}", r"settling\.damping_ratio"),
            ("settling: {frequency_hz: 20, damping_ratio: 0.02, guide_friction_n: .nan}", r"settling\.guide_friction_n"),
            ("settling: {frequency_hz: 20, damping_ratio: 0.02}", r"settling: expected a mapping with exactly"),
            ("settling: 12", r"settling: expected a mapping"),
            ("settling: {frequency_hz: {leg_1: 20}, damping_ratio: 0.02, guide_friction_n: 20}",
             r"settling\.frequency_hz: missing")):
        bad.write_text(text[:start] + replacement + text[end:])
        with pytest.raises(GeometryError, match=match):
            load_as_built(bad, CONFIG / "moog_5000e.yaml")
    massless = text.replace("platform_mass_kg: 2500.0", "platform_mass_kg: 0.0")
    bad.write_text(massless)
    with pytest.raises(GeometryError, match="platform_mass_kg > 0"):
        load_as_built(bad, CONFIG / "moog_5000e.yaml")
    # absent: rigid rods
    bad.write_text(text[:start] + text[end + 1:])
    assert load_as_built(bad, CONFIG / "moog_5000e.yaml").settling is None
